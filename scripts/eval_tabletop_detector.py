"""The detector's table: objects found with the right class at IoU >= 0.5 and mAP@0.5 on held-out
tabletop scenes under the default light and under `lighting=random` (the research's illumination
test), per test set and pooled per condition, plus per-class accuracy (pooled). No test set shares
a scene with the training data (their seeds start at 2,000,000; collection's at 0 and 5,000,000).
Writes metrics.json and report.md/html:

    .venv/bin/python scripts/eval_tabletop_detector.py --run runs/detector \\
        --test data/tabletop_test data/tabletop_test_views \\
        --lighting data/tabletop_test_lighting data/tabletop_test_views_lighting --out runs/detector/table
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mmhub.datasets.loading import FrameTable
from mmhub.evaluation import evaluation_samples
from mmhub.policy import load_policy
from mmhub.reports import Report, Table, write_report


def held_out_frames(policy, root: Path):
    table = FrameTable(root, keys=list(policy.config.windows()))
    return evaluation_samples(policy, table, list(range(table.num_episodes)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", help="a trained detector run folder")
    parser.add_argument("--test", nargs="+", help="tabletop datasets of held-out scenes, default light")
    parser.add_argument(
        "--lighting", nargs="+", help="held-out datasets recorded with --option lighting=random"
    )
    parser.add_argument("--out", default="outputs/detector_table")
    parser.add_argument("--smoke", action="store_true", help="2 episodes, 2 training steps: the code path")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            run, data = smoke_inputs(Path(tmp))
            args.run, args.test, args.lighting = run, [data], [data]
        elif not (args.run and args.test and args.lighting):
            parser.error("--run, --test and --lighting are required (or --smoke)")
        conditions = {"default light": args.test, "lighting=random": args.lighting}
        table(
            load_policy(args.run),
            {name: [Path(p) for p in paths] for name, paths in conditions.items()},
            Path(args.out),
        )


def table(policy, conditions: dict[str, list[Path]], out: Path) -> None:
    from mmhub.envs.tabletop.objects import get_class
    from mmhub.policies.detector.evaluation_detector import Matches, match_detections, summarize

    out.mkdir(parents=True, exist_ok=True)
    report = Report("Tabletop detector on held-out scenes")
    rows, pooled = [], {}
    for name, roots in conditions.items():
        matches = [match_detections(policy, held_out_frames(policy, root)) for root in roots]
        parts = [(root.name, summarize(m)) for root, m in zip(roots, matches, strict=True)]
        pooled[name] = summarize(Matches.pooled(matches))
        if len(roots) > 1:
            parts.append(("all (pooled)", pooled[name]))
        for dataset, r in parts:
            summary = r["summary"]
            rows.append(
                [name, dataset, int(summary["objects"]), summary["found_with_class"], summary["mAP50"]]
            )
            print(
                f"{name:<16} {dataset:<24} objects {int(summary['objects']):6d}  found with class "
                f"{summary['found_with_class']:.3f}  mAP@0.5 {summary['mAP50']:.3f}"
            )
    report.tables.append(
        Table(
            "Objects found with the right class (IoU >= 0.5, score >= threshold) and mAP@0.5",
            ["condition", "dataset", "objects", "found with class", "mAP@0.5"],
            rows,
        )
    )
    default, random = pooled.values()
    report.tables.append(
        Table(
            "Per class, pooled over each condition's test sets: found with the right class",
            ["id", "class", "objects", "found (default)", "found (random)", "AP@0.5 (default)"],
            [
                [
                    c + 1,
                    get_class(c + 1).name,
                    int(default["count"][c]),
                    default["accuracy"][c],
                    random["accuracy"][c],
                    default["ap"][c],
                ]
                for c in range(policy.config.num_classes)
                if default["count"][c]
            ],
        )
    )
    report.metrics = {name: r["summary"] for name, r in pooled.items()}
    report.metrics["per_dataset"] = [
        dict(zip(("condition", "dataset", "objects", "found_with_class", "mAP50"), row, strict=True))
        for row in rows
    ]
    print(write_report(report, out))


def smoke_inputs(tmp: Path) -> tuple[Path, Path]:
    from mmhub.collect import collect
    from mmhub.training import train

    data = tmp / "tabletop"
    collect("tabletop", 2, data, seed=0, workers=1, progress=False)
    run = train(
        "detector", data, tmp / "run", {"steps": "2", "eval_every": "2", "batch_size": "4"}, progress=False
    )
    return run, data


if __name__ == "__main__":
    main()
