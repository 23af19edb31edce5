"""The detector's table: objects found with the right class at IoU >= 0.5 and mAP@0.5 on held-out
tabletop scenes under the default light and under `lighting=random` (the research's illumination
test), plus per-class accuracy. Neither test set shares a scene with the training data (their
seeds start at 2,000,000; collection's at 0). Writes metrics.json and report.md/html:

    .venv/bin/python scripts/eval_tabletop_detector.py --run runs/detector \\
        --test data/tabletop_test --lighting data/tabletop_test_lighting --out runs/detector/table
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
    parser.add_argument("--test", help="tabletop dataset of held-out scenes, default light")
    parser.add_argument("--lighting", help="the same scenes' seeds recorded with --option lighting=random")
    parser.add_argument("--out", default="outputs/detector_table")
    parser.add_argument("--smoke", action="store_true", help="2 episodes, 2 training steps: the code path")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            args.run, args.test, args.lighting = smoke_inputs(Path(tmp))
        elif not (args.run and args.test and args.lighting):
            parser.error("--run, --test and --lighting are required (or --smoke)")
        table(load_policy(args.run), Path(args.test), Path(args.lighting), Path(args.out))


def table(policy, test: Path, lighting: Path, out: Path) -> None:
    from mmhub.envs.tabletop.objects import get_class
    from mmhub.policies.detector.evaluation_detector import detection_metrics

    out.mkdir(parents=True, exist_ok=True)
    report = Report("Tabletop detector on held-out scenes")
    results = {
        name: detection_metrics(policy, held_out_frames(policy, root))
        for name, root in (("default light", test), ("lighting=random", lighting))
    }
    report.tables.append(
        Table(
            "Objects found with the right class (IoU >= 0.5, score >= threshold) and mAP@0.5",
            ["condition", "dataset", "objects", "found with class", "mAP@0.5"],
            [
                [
                    name,
                    root.name,
                    int(r["summary"]["objects"]),
                    r["summary"]["found_with_class"],
                    r["summary"]["mAP50"],
                ]
                for (name, r), root in zip(results.items(), (test, lighting), strict=True)
            ],
        )
    )
    default, random = results.values()
    report.tables.append(
        Table(
            "Per class: found with the right class (default light / random lighting)",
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
    report.metrics = {name: r["summary"] for name, r in results.items()}
    for name, r in results.items():
        print(
            f"{name:<16} objects {int(r['summary']['objects']):6d}  found with class "
            f"{r['summary']['found_with_class']:.3f}  mAP@0.5 {r['summary']['mAP50']:.3f}"
        )
    print(write_report(report, out))


def smoke_inputs(tmp: Path) -> tuple[Path, Path, Path]:
    from mmhub.collect import collect
    from mmhub.training import train

    data = tmp / "tabletop"
    collect("tabletop", 2, data, seed=0, workers=1, progress=False)
    run = train(
        "detector", data, tmp / "run", {"steps": "2", "eval_every": "2", "batch_size": "4"}, progress=False
    )
    return run, data, data


if __name__ == "__main__":
    main()
