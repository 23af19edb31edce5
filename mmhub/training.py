"""`mmhub train`: one loop for every gradient family, `fit` for the closed-form ones.

Seeded; progress bar; metrics as JSON lines; checkpoints written to a fresh folder and then
pointed to by an atomically replaced `latest` file; resume from `latest` with the run's own config
(only its resumable fields, `steps` and `eval_every`, may change); the policy with the best
validation loss is exported to the run folder itself (`config.json` + `model.safetensors`), and a
run that could not export one ends in an error, never in a folder without a policy.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from accelerate.utils import send_to_device
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from mmhub.datasets.format import read_suite_info
from mmhub.datasets.hub import resolve_dataset
from mmhub.datasets.loading import (
    FrameTable,
    WindowedDataset,
    iterate_batches,
    select_episodes,
    split_episodes,
)
from mmhub.errors import CheckpointError, ConfigError, DatasetError, TrainingError
from mmhub.evaluation import evaluate_loss
from mmhub.policy import CONFIG_NAME, WEIGHTS_NAME, Policy, PolicyConfig, load_config, load_policy
from mmhub.registry import POLICIES
from mmhub.runs import (
    CHECKPOINTS,
    LATEST,
    STARTED_FORMAT,
    latest_checkpoint,
    log_metrics,
    read_metrics,
    read_run_info,
    write_run_info,
)

KEEP_CHECKPOINTS = 2
TUNED = "tuned"  # metrics split: the policy of this step was tuned after training (`Policy.tune`)


def learning_rate(config: PolicyConfig, step: int) -> float:
    """The rate at `step`: constant, or a cosine from `lr` to 0 over `steps` (from the step alone,
    so a resumed run continues the same curve)."""
    if config.lr_schedule == "cosine":
        return config.lr * 0.5 * (1 + math.cos(math.pi * min(step / config.steps, 1.0)))
    return config.lr


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


# --- optimiser state in safetensors (no pickle) ----------------------------------------------
def _save_optimizer(optimizer: torch.optim.Optimizer, directory: Path) -> None:
    state = optimizer.state_dict()
    tensors, scalars = {}, {}
    for pid, entries in state["state"].items():
        for name, value in entries.items():
            if torch.is_tensor(value):
                tensors[f"{pid}.{name}"] = value.contiguous()
            else:
                scalars[f"{pid}.{name}"] = value
    save_file(tensors, str(directory / "optimizer.safetensors"))
    (directory / "optimizer.json").write_text(
        json.dumps({"param_groups": state["param_groups"], "scalars": scalars})
    )


def _load_optimizer(optimizer: torch.optim.Optimizer, directory: Path) -> None:
    try:
        tensors = load_file(str(directory / "optimizer.safetensors"))
        payload = json.loads((directory / "optimizer.json").read_text())
        state: dict[int, dict[str, Any]] = {}
        for key, value in list(tensors.items()) + list(payload["scalars"].items()):
            pid, name = key.split(".", 1)
            state.setdefault(int(pid), {})[name] = value
        optimizer.load_state_dict({"state": state, "param_groups": payload["param_groups"]})
    except Exception as error:  # missing, truncated or not this optimizer's: the checkpoint is damaged
        message = f"{directory}: the optimizer state cannot be restored ({error}); {_OLDER}"
        raise CheckpointError(message) from error


_OLDER = "point checkpoints/latest at an older step-* folder, or start a new run"


def _training_state(checkpoint: Path) -> dict[str, Any]:
    """Step, best validation loss and RNG state of a checkpoint; a CheckpointError naming the file."""
    path = checkpoint / "training_state.json"
    try:
        state = json.loads(path.read_text())
        state = {
            "step": int(state["step"]),
            "best_val_loss": float(state["best_val_loss"]),
            "torch_rng": torch.tensor(state["rng"]["torch"], dtype=torch.uint8),
            "numpy_seed": int(state["rng"]["numpy_seed"]),
        }
        if state["torch_rng"].shape != torch.get_rng_state().shape:
            raise ValueError(f"a torch RNG state of {state['torch_rng'].numel()} bytes")
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, OverflowError) as error:
        raise CheckpointError(f"{path} is damaged ({type(error).__name__}: {error}); {_OLDER}") from error
    return state


def _save_checkpoint(run: Path, policy: Policy, optimizer, step: int, best: float) -> None:
    checkpoints = run / CHECKPOINTS
    target = checkpoints / f"step-{step:08d}"
    tmp = checkpoints / f".tmp-{step:08d}"
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    _save_optimizer(optimizer, tmp)
    rng = {"torch": torch.get_rng_state().tolist(), "numpy_seed": int(np.random.randint(2**31))}
    (tmp / "training_state.json").write_text(json.dumps({"step": step, "best_val_loss": best, "rng": rng}))
    shutil.rmtree(target, ignore_errors=True)
    os.rename(tmp, target)
    pointer = checkpoints / "latest.tmp"
    pointer.write_text(target.name)
    os.replace(pointer, checkpoints / LATEST)  # the commit point of this checkpoint
    for old in sorted(checkpoints.glob("step-*"))[:-KEEP_CHECKPOINTS]:
        shutil.rmtree(old)


def feature_shapes(table: FrameTable, keys: list[str]) -> dict[str, list[int]]:
    shapes = {}
    for key in keys:
        if key not in table.features:
            raise ValueError(f"dataset {table.root} has no feature {key!r}; it has {sorted(table.features)}")
        shape = list(table.features[key]["shape"])
        if table.features[key]["dtype"] in ("video", "image"):
            shape = [shape[2], shape[0], shape[1]]  # decoded frames are channel-first
        shapes[key] = shape
    return shapes


def _stats(table: FrameTable) -> dict[str, dict[str, np.ndarray]]:
    return {k: {s: np.asarray(v) for s, v in d.items()} for k, d in (table.meta.stats or {}).items()}


def train(
    family: str,
    dataset: str | Path,
    out: str | Path,
    overrides: dict[str, str] | None = None,
    resume: bool = False,
    where: dict[str, str] | None = None,
    endpoint: str | None = None,
    progress: bool = True,
) -> Path:
    """Train `family` on `dataset` into the run folder `out`; return `out`, which then holds a policy.

    `resume` continues from the latest checkpoint with the run's config, episodes and split; of
    `overrides`, only the config's resumable fields (`steps`, `eval_every`, a search's candidates)
    may change then, and anything else is refused (ConfigError) rather than ignored."""
    run = Path(out)
    policy_cls = POLICIES.get(family)
    if policy_cls.scripted:
        raise ConfigError(
            f"{family} is scripted and has nothing to train; "
            f"evaluate it by name: mmhub eval {family} --env ..."
        )
    checkpoint, splits, state = None, None, None
    if resume:
        checkpoint = latest_checkpoint(run)
        if checkpoint is None:
            raise FileNotFoundError(f"{run} has no checkpoint to resume from")
        config = load_config(checkpoint)
        if config.type != family:
            raise ConfigError(f"{run} is a {config.type} run; resume it with `mmhub train {config.type}`")
        state = _training_state(checkpoint)
        try:
            info = read_run_info(run)
        except ValueError as error:
            raise CheckpointError(f"{run / 'run.json'} is not valid JSON ({error})") from error
        splits = info.get("splits")  # the run's own split, even if the dataset grew since
        if not splits:
            raise CheckpointError(f"{run}: run.json has no episode split to resume with")
        if where and where != (info.get("where") or {}):
            raise ConfigError(
                f"--resume continues {run} on the episodes it was started with "
                f"(--where {info.get('where') or 'none'}); got --where {where}"
            )
        config = _resumed_config(run, config, overrides or {}, state["step"])
    elif (run / CONFIG_NAME).exists() or latest_checkpoint(run) is not None:
        raise FileExistsError(f"{run} already holds a run; pass --resume or choose another --out")
    root = resolve_dataset(dataset, endpoint=endpoint)
    if not resume:
        config_class = policy_cls.config_class
        suite_defaults = config_class.suite_defaults.get(read_suite_info(root)["suite"], {})
        config: PolicyConfig = config_class().with_overrides({**suite_defaults, **(overrides or {})})
    accelerator = _accelerator()  # data parallel when launched by `accelerate launch`, else 1 process
    main = accelerator.is_main_process
    accelerator.wait_for_everyone()  # every rank has checked the run folder before rank 0 writes to it
    seed_everything(config.seed)
    keys = list(config.windows())
    table = FrameTable(root, keys=keys)
    config.feature_shapes = {**feature_shapes(table, keys), **config.feature_shapes}
    if splits is None:
        chosen = select_episodes(root, where)
        if not chosen:
            raise ValueError(f"no episode of {root} matches {where}")
        positions = split_episodes(len(chosen), fractions=config.split, seed=config.seed)
        splits = {name: [chosen[i] for i in idx] for name, idx in positions.items()}
    started = time.strftime(STARTED_FORMAT)
    if not resume:
        config = policy_cls.complete_config(config, table, splits["train"])
    policy = policy_cls(config, stats=_stats(table))
    data = {
        name: policy.select_samples(
            WindowedDataset(table, config.windows(), eps, pad=config.pad_windows), name
        )
        for name, eps in splits.items()
    }
    if not len(data["train"]):
        raise DatasetError(
            f"no training samples: the {len(splits['train'])} training episodes of {root} hold no "
            f"window of {config.windows()} (pad_windows={config.pad_windows})"
        )
    # the run folder is written only now: a dataset or config the family refuses leaves nothing
    run.mkdir(parents=True, exist_ok=True)
    if not resume and main:
        write_run_info(
            run,
            {
                "family": family,
                "dataset": str(root),
                "suite": table.suite,
                "where": where,
                "splits": splits,
                "started": started,
            },
        )

    if config.closed_form:
        if main:  # a closed-form fit is one computation: rank 0 does it
            metrics = policy.fit(data["train"])
            log_metrics(run, {"step": 0, "split": "train", **metrics})
            policy.save_pretrained(run)
        accelerator.wait_for_everyone()
        return run

    optimizer = torch.optim.AdamW(policy.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    step, best = 0, float("inf")
    if checkpoint is not None:
        policy.load_state_dict(load_policy(checkpoint).state_dict())
        _load_optimizer(optimizer, checkpoint)
        step, best = state["step"], state["best_val_loss"]
        torch.set_rng_state(state["torch_rng"])
        np.random.seed(state["numpy_seed"])
    validation = data["val"] if len(data["val"]) else data["train"]
    model, optimizer = accelerator.prepare(policy, optimizer)  # `model`: DDP-wrapped across ranks
    shard = (accelerator.process_index, accelerator.num_processes)
    bar = tqdm(
        total=config.steps, initial=step, desc=f"train {family}", unit="step", disable=not (progress and main)
    )
    epoch = step // max(1, -(-len(data["train"]) // config.batch_size))
    while step < config.steps:
        for batch in iterate_batches(
            data["train"], config.batch_size, shuffle=True, seed=config.seed + epoch, shard=shard
        ):
            model.train()
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(config, step)
            losses = model(send_to_device(batch, accelerator.device))
            optimizer.zero_grad()
            accelerator.backward(losses["loss"])
            optimizer.step()
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{float(losses['loss'].detach()):.4f}", refresh=False)
            if step % config.eval_every == 0 or step == config.steps:
                train_losses = {k: float(accelerator.reduce(v.detach(), "mean")) for k, v in losses.items()}
                val = evaluate_loss(policy, validation, config.batch_size)  # the same on every rank
                if val["loss"] < best:
                    best = val["loss"]
                    if main:
                        policy.save_pretrained(run)  # best on validation is the run's policy
                if main:
                    log_metrics(run, {"step": step, "split": "train", **train_losses})
                    log_metrics(run, {"step": step, "split": "val", **val})
                    _save_checkpoint(run, policy, optimizer, step, best)
            if step >= config.steps:
                break
        epoch += 1
    bar.close()
    accelerator.wait_for_everyone()  # rank 0 has written the policy and the last checkpoint
    if not ((run / CONFIG_NAME).exists() and (run / WEIGHTS_NAME).exists()):
        records = read_metrics(run)
        last = records[-1] if records else {}
        raise TrainingError(
            f"{run}: no policy was written: the validation loss was never finite "
            f"(last: {last.get('loss')} at step {last.get('step')}); try a smaller lr"
        )
    if main:
        # a resume's overrides reach the search too (e.g. new candidates for the trained model)
        searched = (
            {k: v for k, v in (overrides or {}).items() if k in policy_cls.tune_fields()} if resume else {}
        )
        _tune_once(run, [table.episode_info[e] for e in splits["train"]], progress, searched)
    accelerator.wait_for_everyone()
    return run


def _tune_once(run: Path, train_episodes: list[dict], progress: bool, overrides: dict[str, str]) -> None:
    """The run's policy tuned by its family's search, unless that very policy was tuned already
    with the same search settings: a resumed run that found no better step keeps its search (and
    does not repeat minutes of rollouts), one that crashed mid-search searches again."""
    if _tuned(run, overrides):
        return
    policy = load_policy(run, overrides)
    policy.tune(run, train_episodes, progress)
    settings = type(policy).tune_settings(policy.config)
    log_metrics(run, {"split": TUNED, "step": _best_step(read_metrics(run)), "settings": settings})


def _best_step(records: list[dict]) -> int:
    """The step whose policy the run holds: the first lowest finite validation loss, as saved."""
    finite = [r for r in records if r.get("split") == "val" and math.isfinite(r.get("loss", math.nan))]
    return min(finite, key=lambda r: r["loss"])["step"] if finite else 0


def _tuned(run: Path, overrides: dict[str, str] | None = None) -> bool:
    """Whether the run's policy was tuned after training with its config's search settings (with
    `overrides`), or its config asks for no search."""
    config = load_config(run).with_overrides(overrides or {})
    family = POLICIES.get(config.type)
    if not family.tunes(config):
        return True
    records = read_metrics(run)
    best, settings = _best_step(records), family.tune_settings(config)
    return any(
        r.get("split") == TUNED and r.get("step") == best and r.get("settings", {}) == settings
        for r in records
    )


def _accelerator():
    """accelerate's view of this process: one of `accelerate launch`'s ranks (gloo on CPUs, NCCL on
    GPUs), or the only process when launched directly. Gradients are averaged across ranks, and
    each rank trains on its share of every batch (`iterate_batches(shard=...)`), so the batch and
    the loss curve are those of one process."""
    from accelerate import Accelerator

    # cpu=True where there is no GPU: accelerate then joins `accelerate launch --multi_gpu`'s ranks
    # over gloo instead of running each as a lone process
    return Accelerator(cpu=not torch.cuda.is_available())


def _resumed_config(run: Path, config: PolicyConfig, overrides: dict[str, str], step: int) -> PolicyConfig:
    """The run's config with the overrides a resume may apply; the others are refused by name."""
    allowed = config.resumable_fields()
    fixed = sorted(set(overrides) - set(allowed))
    if fixed:
        started = ", ".join(f"{k}={getattr(config, k)!r}" for k in fixed if hasattr(config, k))
        raise ConfigError(
            f"--resume continues {run} with the config it was started with ({started or 'no such field'}); "
            f"--set {', '.join(fixed)} cannot change on resume, only {', '.join(allowed)} can"
        )
    config = config.with_overrides(overrides)
    if "steps" in overrides and config.steps <= step:
        raise ConfigError(
            f"--set steps={config.steps}: {run} is already at step {step}; give more steps to go on"
        )
    return config


def run_finished(run: str | Path) -> bool:
    """Whether `run` holds a policy, has trained all the steps its config asks for and, where its
    family tunes the trained policy, tuned it."""
    run = Path(run)
    checkpoint = latest_checkpoint(run)
    if checkpoint is None or not (run / WEIGHTS_NAME).exists():
        return load_config(run).closed_form if (run / CONFIG_NAME).exists() else False
    steps = [r["step"] for r in read_metrics(run) if r.get("split") in ("train", "val")]
    return bool(steps) and max(steps) >= load_config(checkpoint).steps and _tuned(run)


def train_until_finished(
    family: str, dataset: str | Path, run: str | Path, overrides: dict[str, str] | None = None, **options: Any
) -> Path:
    """`run`, trained unless it is finished: a fresh run with `overrides`, or an interrupted one
    resumed from its last checkpoint with its own config (what evaluation scripts rerun to continue)."""
    run = Path(run)
    if run_finished(run):
        return run
    resume = latest_checkpoint(run) is not None
    return train(family, dataset, run, overrides={} if resume else overrides, resume=resume, **options)
