"""The `mmhub` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from mmhub.errors import USER_ERRORS
from mmhub.parallel import EXECUTORS

os.environ.setdefault("SVT_LOG", "1")  # the AV1 encoder prints its whole config per episode otherwise

EVAL_SEED = 1_000_000  # = mmhub.evaluation.EVAL_SEED; not imported, so `--help` loads no torch


def _pairs(values: list[str] | None, flag: str) -> dict[str, str]:
    pairs = {}
    for item in values or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"mmhub: {flag} expects KEY=VALUE, got {item!r}")
        pairs[key] = value
    return pairs


def _at_least_one(text: str) -> int:
    """argparse type of a count that must be positive (a refusal exits with status 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


# flags kept as short forms of `--option KEY=VALUE` (each suite's options dataclass checks them)
OPTION_ALIASES = ("modality", "variation", "object", "target", "disturb")


def _suite_options(args) -> dict:
    """`--option KEY=VALUE` pairs, plus the alias flags that were given; typed by the suite."""
    options = _pairs(args.option, "--option")
    for name in OPTION_ALIASES:
        value = getattr(args, name, None)
        if value is not None and value is not False:
            options[name] = value
    return options


def cmd_collect(args) -> str:
    from mmhub.collect import collect

    options = _suite_options(args)
    if args.address is not None and args.executor != "ray":
        raise ValueError("--address names a Ray cluster; it needs --executor ray")
    root = collect(
        args.suite,
        args.episodes,
        args.root,
        seed=args.seed,
        workers=args.workers,
        resume=args.resume,
        append=args.append,
        options=options,
        executor=args.executor,
        address=args.address,
    )
    return f"dataset written to {root}"


def cmd_train(args) -> str | None:
    from mmhub.training import train

    run = train(
        args.family,
        args.dataset,
        args.out,
        overrides=_pairs(args.set, "--set"),
        resume=args.resume,
        where=_pairs(args.where, "--where"),
        endpoint=args.endpoint,
    )
    if int(os.environ.get("RANK", "0")) != 0:
        return None  # one of `accelerate launch`'s ranks: rank 0 reports for all
    return f"policy written to {run}"


def cmd_eval(args) -> str:
    from mmhub.evaluation import evaluate

    env_options = _suite_options(args)
    report = evaluate(
        args.run,
        args.out,
        dataset=args.dataset,
        env=args.env,
        episodes=args.episodes,
        endpoint=args.endpoint,
        env_options=env_options,
        overrides=_pairs(args.set, "--set"),
        seed=args.seed,
        workers=args.workers,
        reward=args.reward,
    )
    return f"report written to {report}"


def cmd_info(args) -> str:
    from mmhub.datasets.hub import resolve_dataset
    from mmhub.datasets.validation import dataset_info, format_info

    info = dataset_info(resolve_dataset(args.dataset))
    return json.dumps(info, indent=2) if args.json else format_info(info)


def cmd_validate(args) -> str:
    from mmhub.datasets.format import unfinished_write
    from mmhub.datasets.recorder import recover
    from mmhub.datasets.validation import repair_stats, validate_dataset

    root = Path(args.dataset)
    if args.repair:
        if recover(root):
            print(f"removed the unfinished episode write next to {root} (every finished episode is kept)")
        if repair_stats(root):
            print(f"rebuilt {root}/meta/stats.json from the per-episode statistics in meta/episodes")
    problems = validate_dataset(root)
    if problems:
        raise SystemExit("mmhub: dataset is damaged:\n  " + "\n  ".join(problems))
    leftover = unfinished_write(root)
    if leftover is not None:
        return (
            f"{root} is a valid mmhub dataset; {leftover.name} next to it holds an unfinished episode "
            "write (`--repair` or `collect --resume` removes it)"
        )
    return f"{root} is a valid mmhub dataset"


def cmd_compact(args) -> str:
    from mmhub.datasets.compaction import compact
    from mmhub.datasets.validation import check_dataset

    root = Path(args.dataset)
    check_dataset(root)  # a damaged dataset is refused as it is, never rewritten
    result = compact(root, progress=True)
    if not result.changed:
        return f"{root} is already compact ({result.files_after} files)"
    return f"compacted {root}: {result.files_before} files -> {result.files_after}"


def cmd_publish(args) -> str:
    from mmhub.datasets.hub import publish_dataset

    url = publish_dataset(
        args.dataset, args.repo_id, endpoint=args.endpoint, token=args.token, private=args.private
    )
    return f"dataset published to {url}"


def cmd_suites(args) -> str:
    from mmhub.registry import SUITES

    if args.options:
        suite = SUITES.get(args.options)
        lines = suite.options_class.describe() or ["(no options)"]
        return f"{args.options} options (--option KEY=VALUE):\n  " + "\n  ".join(lines)
    return "\n".join(f"{name}: {SUITES.get(name).schema.description}" for name in SUITES.names())


def cmd_policies(args) -> str:
    import importlib

    from mmhub.registry import POLICIES

    # a family's package docstring describes it; its modeling code (torch) is not imported
    def summary(name: str) -> str:
        package = POLICIES.module_path(name).rpartition(".")[0]
        return (importlib.import_module(package).__doc__ or "").strip().partition("\n")[0]

    return "\n".join(f"{name}: {summary(name)}" for name in POLICIES.names())


def cmd_demo(args) -> str:
    from mmhub.demo import run_demo

    return f"report written to {run_demo(Path(args.out), episodes=args.episodes)}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mmhub", description="Multimodal robot-learning data and training hub"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "collect",
        help="record expert demonstrations of a suite as a LeRobot dataset",
        description="Record expert demonstrations as a LeRobot dataset, one crash-safe transaction per "
        "episode: killed at any moment, the dataset holds every finished episode and nothing else.",
    )
    p.add_argument("suite")
    p.add_argument(
        "--episodes",
        type=_at_least_one,
        required=True,
        help="total episodes the dataset should hold (tabletop: sub-task episodes, the pick and the pour "
        "of each scene alternating; with --option subtask=views one scene per episode)",
    )
    p.add_argument(
        "--root",
        required=True,
        help="dataset folder to create (absent or empty), or to continue with --resume",
    )
    p.add_argument(
        "--workers",
        type=_at_least_one,
        default=None,
        help="simulation processes (default: one per core); with --executor ray and no --address, the "
        "CPUs of the local Ray cluster",
    )
    p.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="processes",
        help="where episodes are simulated: local processes, or Ray tasks (this process still writes, "
        "in episode order: the dataset is the same either way)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the cluster to join (e.g. ray://head:10001 or auto); default: start a "
        "local one for this collection",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="base seed of a new dataset or --append batch (default 0)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue after the last finished episode with the seed and options the dataset was recorded "
        "with; a different --seed or option is refused (use --append for new ones)",
    )
    p.add_argument(
        "--append",
        action="store_true",
        help="add episodes up to --episodes to an existing dataset, as a new batch with these options",
    )
    p.add_argument("--modality", default=None, help="teaching modality, where a suite has several")
    p.add_argument("--variation", action="store_true", help="vary the start pose, where a suite can")
    p.add_argument("--object", default=None, help="which object of the suite's set, where it has one")
    p.add_argument(
        "--option", action="append", metavar="KEY=VALUE", help="suite option (`mmhub suites --options SUITE`)"
    )
    p.set_defaults(handler=cmd_collect)

    p = sub.add_parser("train", help="train a policy family on a dataset")
    p.add_argument("family")
    p.add_argument("--dataset", required=True, help="local folder or Hub repo id")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field")
    p.add_argument(
        "--where",
        action="append",
        metavar="KEY=VALUE",
        help="train on episodes whose metadata match (VALUE may list alternatives: object=1,2)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the latest checkpoint with the run's config, episodes and split; only "
        "--set steps=N (more steps) and --set eval_every=N may change, other --set/--where are refused",
    )
    p.add_argument("--endpoint", default=None, help="Hub endpoint for repo ids")
    p.set_defaults(handler=cmd_train)

    p = sub.add_parser("eval", help="evaluate a trained policy offline and/or closed-loop")
    p.add_argument("run")
    p.add_argument("--dataset", default=None)
    p.add_argument("--env", default=None, help="suite to roll out in")
    p.add_argument("--episodes", "--trials", type=_at_least_one, default=10, help="rollouts (per condition)")
    p.add_argument("--variation", action="store_true", help="vary the start pose, where the suite can")
    p.add_argument("--object", default=None, help="only this object, where the suite has a set")
    p.add_argument("--target", type=float, default=None, help="target the policy must reach (slip: degrees)")
    p.add_argument(
        "--disturb",
        default=None,
        metavar="KIND@STEP:DURATION[,...]",
        help="disturbances in every rollout, where a suite has them (insertion: hold, pull_back, slow, fast)",
    )
    p.add_argument(
        "--option", action="append", metavar="KEY=VALUE", help="suite option (`mmhub suites --options SUITE`)"
    )
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a config field for this evaluation only"
    )
    p.add_argument("--seed", type=int, default=EVAL_SEED, help=f"first rollout seed (default {EVAL_SEED})")
    p.add_argument("--workers", type=_at_least_one, default=1, help="rollout processes")
    p.add_argument(
        "--reward",
        default=None,
        metavar="RUN",
        help="a reward model's run: score each rollout against its task",
    )
    p.add_argument("--out", required=True)
    p.add_argument("--endpoint", default=None)
    p.set_defaults(handler=cmd_eval)

    p = sub.add_parser("info", help="fps, episodes, frames and features of a dataset")
    p.add_argument("dataset")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_info)

    p = sub.add_parser("validate", help="check a dataset is intact (non-zero exit if not)")
    p.add_argument("dataset")
    p.add_argument(
        "--repair",
        action="store_true",
        help="remove what an interrupted episode write left next to the dataset; rebuild missing statistics",
    )
    p.set_defaults(handler=cmd_validate)

    p = sub.add_parser(
        "compact", help="pack a dataset's per-episode files into LeRobot's chunked files (collect does it)"
    )
    p.add_argument("dataset")
    p.set_defaults(handler=cmd_compact)

    p = sub.add_parser("publish", help="push a dataset and its card to a Hugging Face Hub")
    p.add_argument("dataset")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--endpoint", default=None, help="Hub endpoint (default: huggingface_hub's)")
    p.add_argument("--token", default=None)
    p.add_argument("--private", action="store_true")
    p.set_defaults(handler=cmd_publish)

    p = sub.add_parser("suites", help="list task suites, or one suite's options")
    p.add_argument("--options", metavar="SUITE", default=None, help="list the options of SUITE")
    p.set_defaults(handler=cmd_suites)
    sub.add_parser("policies", help="list policy families").set_defaults(handler=cmd_policies)

    p = sub.add_parser("demo", help="collect, train, evaluate and report on a small local default")
    p.add_argument("--out", default="outputs/demo")
    p.add_argument("--episodes", type=int, default=30)
    p.set_defaults(handler=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        message = args.handler(args)
        if message is not None:
            print(message)
    except USER_ERRORS as error:
        print(f"mmhub {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
