"""Bad inputs and faults: each case of the hardening sweep, and SIGKILL at random moments of `collect`.

A refused command names what and where (exit status 2 for a user error) and leaves what was
written as it was; a killed recording leaves every finished episode readable by stock LeRobot, with
no repair step, and `--resume` completes it with the same frames as an uninterrupted run.

Kills happen in child processes forked from a server that has imported mmhub and LeRobot once
(multiprocessing's forkserver), so a kill costs no interpreter start-up.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import pickle
import random
import shutil
import signal
import time
from collections import Counter
from multiprocessing import forkserver
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import file_bytes

from mmhub.cli import main
from mmhub.collect import collect
from mmhub.datasets import DatasetError, FrameTable, open_lerobot
from mmhub.datasets.format import EPISODE_INFO, SUITE_INFO, staging_dir, unfinished_write
from mmhub.datasets.recorder import DatasetRecorder, recover
from mmhub.datasets.validation import validate_dataset
from mmhub.registry import SUITES
from mmhub.suite import Episode

FORKSERVER = mp.get_context("forkserver")
# imported once, by the server (Python 3.11's forkserver ignores sys.path, so not this module itself)
FORKSERVER.set_forkserver_preload(["pytest", "mmhub.cli", "mmhub.collect", "mmhub.envs.mountaincar.env"])


def episodes_done(root: Path) -> int:
    path = root / EPISODE_INFO
    return len(path.read_text().splitlines()) if path.exists() else 0


def stock(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/{root.name}", root=root, video_backend="pyav")


@pytest.fixture
def copy_of(tmp_path):
    """A private copy of a session dataset, to damage."""

    def make(source: Path, name: str = "ds") -> Path:
        root = tmp_path / name
        shutil.copytree(source, root)
        return root

    return make


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def train_args(dataset: Path, out: Path, *sets: str) -> list:
    args = ["train", "bc", "--dataset", dataset, "--out", out]
    for item in ("steps=2", "eval_every=1", *sets):
        args += ["--set", item]
    return args


# --- 1. deleted statistics ------------------------------------------------------------------------
def test_deleted_stats_are_refused_by_validate_and_train_and_repaired(mountaincar_dataset, copy_of, capsys):
    root = copy_of(mountaincar_dataset)
    original = json.loads((root / "meta" / "stats.json").read_text())
    (root / "meta" / "stats.json").unlink()
    with pytest.raises(SystemExit, match="stats.json is missing"):
        main(["validate", str(root)])
    code, _, err = run_cli(train_args(root, root.parent / "run"), capsys)
    assert code == 2 and "stats.json is missing" in err and "Traceback" not in err
    assert not (root.parent / "run").exists()
    (root / "meta" / "stats.json").write_text(json.dumps({"action": original["action"]}))  # incomplete
    assert any("no mean/std/min/max for 'observation.state'" in p for p in validate_dataset(root))

    code, out, _ = run_cli(["validate", root, "--repair"], capsys)
    assert code == 0 and "rebuilt" in out and "is a valid mmhub dataset" in out
    rebuilt = json.loads((root / "meta" / "stats.json").read_text())
    for key in ("observation.state", "action", "annotation.behaviour"):
        for stat in ("mean", "std", "min", "max"):
            np.testing.assert_allclose(rebuilt[key][stat], original[key][stat], rtol=1e-6, atol=1e-9)
    assert run_cli(train_args(root, root.parent / "run"), capsys)[0] == 0


# --- 2. kill -9 mid-write: nothing partial ever sits in the dataset -------------------------------
def _die_when(phase: str, root: Path, episodes: int) -> None:
    """collect() that SIGKILLs itself at `phase` (child process)."""
    import pyarrow.parquet as pq
    from lerobot.datasets import lerobot_dataset

    from mmhub.datasets import recorder

    def die_after(original):
        def wrapper(*args, **kwargs):
            result = original(*args, **kwargs)
            os.kill(os.getpid(), signal.SIGKILL)
            return result

        return wrapper

    if phase == "parquet":  # the data file has rows, no footer
        real = pq.ParquetWriter.write_table

        def write_then_die(self, table, *args, **kwargs):
            real(self, table, *args, **kwargs)
            if "/data/" in str(self.where):
                os.kill(os.getpid(), signal.SIGKILL)

        pq.ParquetWriter.write_table = write_then_die
    elif phase == "video":  # LeRobot's temporary video folder holds the encoded episode
        lerobot_dataset.encode_video_frames = die_after(lerobot_dataset.encode_video_frames)
    elif phase == "exchanged":  # the new version is in place, the old one not yet deleted
        recorder._exchange = die_after(recorder._exchange)
    elif phase == "between-renames":  # no atomic swap: root moved away, the new one not yet in
        recorder._exchange = lambda a, b: False
        real_rename = os.rename

        def rename_then_die(src, dst):
            real_rename(src, dst)
            if str(dst).endswith(".previous"):
                os.kill(os.getpid(), signal.SIGKILL)

        recorder.os.rename = rename_then_die
    collect("mountaincar", episodes, root, resume=True, workers=1, progress=False)


def _killed(target, *args) -> None:
    process = FORKSERVER.Process(target=target, args=args)
    process.start()
    process.join(300)
    assert process.exitcode == -signal.SIGKILL, f"the child ended with {process.exitcode}, not a SIGKILL"


@pytest.mark.parametrize("phase", ["parquet", "video", "exchanged"])
def test_a_kill_mid_write_leaves_every_finished_episode_readable_without_repair(
    phase, mountaincar_dataset, copy_of, capsys
):
    root = copy_of(mountaincar_dataset)
    before = file_bytes(root)
    _killed(_die_when, phase, root, 5)
    if phase == "exchanged":  # committed: episode 4 is in, the previous version is left beside it
        assert episodes_done(root) == 5 and unfinished_write(root) == staging_dir(root)
    else:
        assert file_bytes(root) == before  # byte for byte
        if phase == "parquet":
            staged = sorted(staging_dir(root).glob("data/*/*.parquet"))[-1]
            with pytest.raises(pa.ArrowException):  # the half-written file exists, only beside the dataset
                pq.ParquetFile(staged)
        else:
            assert any(p.name.startswith("tmp") for p in staging_dir(root).iterdir())
    dataset = stock(root)
    assert dataset.num_episodes == episodes_done(root)
    assert dataset[len(dataset) - 1]["observation.images.overview"].shape == (3, 96, 144)
    assert validate_dataset(root) == []
    code, out, _ = run_cli(["validate", root, "--repair"], capsys)
    assert code == 0 and "removed the unfinished episode write" in out
    assert unfinished_write(root) is None and not [p for p in root.iterdir() if p.name.startswith("tmp")]
    assert not (root / "images").exists()
    collect("mountaincar", 5, root, resume=True, workers=1, progress=False)
    assert validate_dataset(root) == [] and stock(root).num_episodes == 5


def test_a_kill_between_the_renames_of_a_commit_without_atomic_swap_is_undone(mountaincar_dataset, copy_of):
    root = copy_of(mountaincar_dataset)
    before = file_bytes(root)
    _killed(_die_when, "between-renames", root, 5)
    assert not root.exists()  # the one window the fallback has: README says so
    with pytest.raises(DatasetError, match=r"ds.previous holds its last version"):
        FrameTable(root)
    assert "puts it back" in validate_dataset(root)[0]
    assert recover(root) and file_bytes(root) == before and unfinished_write(root) is None


def test_without_an_atomic_swap_a_commit_is_two_renames(mountaincar_dataset, copy_of, monkeypatch):
    from mmhub.datasets import recorder

    root = copy_of(mountaincar_dataset)
    monkeypatch.setattr(recorder, "_exchange", lambda a, b: False)
    collect("mountaincar", 5, root, resume=True, workers=1, progress=False)
    assert stock(root).num_episodes == 5 and validate_dataset(root) == [] and unfinished_write(root) is None


# --- 3. config values are typed and ranged; a run that wrote no policy says so ---------------------
@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("steps=abc", "--set steps='abc': steps must be an integer"),
        ("steps=[1]", "steps must be an integer, got [1]"),
        ("lr=fast", "--set lr='fast': lr must be a finite number"),
        ("hidden_dims=5", "hidden_dims must be a list, got 5"),
        ('hidden_dims=[8, "x"]', "hidden_dims[1] must be an integer"),
        ("batch_size=0", "batch_size must be at least 1, got 0"),
        ("eval_every=0", "eval_every must be at least 1, got 0"),
        ("steps=1.5", "steps must be an integer, got 1.5"),
        ("steps=-5", "steps must be at least 1, got -5"),
        ("steps=true", "steps must be an integer, got True"),
        ("lr=0", "lr must be above 0"),
        ("split=[0.5, 0.5]", "split must be three fractions"),
        ("pad_windows=maybe", "pad_windows must be true or false"),
    ],
)
def test_bad_config_values_are_refused_before_anything_runs(
    setting, message, mountaincar_dataset, tmp_path, capsys
):
    code, out, err = run_cli(train_args(mountaincar_dataset, tmp_path / "run", setting), capsys)
    assert code == 2 and message in err and "policy written" not in out
    assert not (tmp_path / "run").exists()


def test_a_scripted_family_is_not_trained_and_loads_by_its_name(mountaincar_dataset, tmp_path, capsys):
    from mmhub.policy import load_policy

    code, _, err = run_cli(
        ["train", "oracle", "--dataset", str(mountaincar_dataset), "--out", str(tmp_path / "run")], capsys
    )
    assert code == 2 and "oracle is scripted and has nothing to train" in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()
    assert load_policy("oracle").name == "oracle"


def test_config_json_is_checked_on_load(tmp_path):
    from mmhub.policies.bc.configuration_bc import BCConfig

    from mmhub.errors import CheckpointError
    from mmhub.policy import load_config

    (tmp_path / "config.json").write_text(json.dumps({**BCConfig().to_dict(), "batch_size": -1}))
    with pytest.raises(CheckpointError, match=r"config.json: batch_size must be at least 1, got -1"):
        load_config(tmp_path)


def test_a_run_whose_validation_loss_is_never_finite_writes_no_policy_and_says_so(
    mountaincar_dataset, tmp_path, capsys
):
    code, out, err = run_cli(train_args(mountaincar_dataset, tmp_path / "run", "lr=1e30"), capsys)
    assert code == 2 and "no policy was written" in err and "policy written" not in out
    assert not (tmp_path / "run" / "model.safetensors").exists()


def test_train_resume_applies_more_steps_and_refuses_other_overrides(mountaincar_dataset, tmp_path, capsys):
    from mmhub.runs import read_metrics

    run = tmp_path / "run"
    assert run_cli(train_args(mountaincar_dataset, run, "steps=4", "eval_every=2"), capsys)[0] == 0
    resume = ["train", "bc", "--dataset", mountaincar_dataset, "--out", run, "--resume"]
    code, _, err = run_cli([*resume, "--set", "lr=0.5"], capsys)
    assert code == 2 and "--set lr cannot change on resume" in err and "lr=0.001" in err
    code, _, err = run_cli([*resume, "--set", "steps=3"], capsys)
    assert code == 2 and "already at step 4" in err
    code, _, err = run_cli([*resume, "--where", "behaviour=top"], capsys)
    assert code == 2 and "--where" in err
    assert [r["step"] for r in read_metrics(run) if r["split"] == "val"] == [2, 4]  # untouched
    code, out, _ = run_cli([*resume, "--set", "steps=8"], capsys)
    assert code == 0 and "policy written" in out
    assert [r["step"] for r in read_metrics(run) if r["split"] == "val"] == [2, 4, 6, 8]


def test_collect_resume_refuses_another_seed_or_option(mountaincar_dataset, copy_of, capsys):
    root = copy_of(mountaincar_dataset)
    before = file_bytes(root)
    code, _, err = run_cli(
        ["collect", "mountaincar", "--episodes", 6, "--root", root, "--resume", "--seed", 5], capsys
    )
    assert code == 2 and "--seed 5 (recorded with 0)" in err and "--append" in err
    # an option conflict, on a dataset that says it holds slip demonstrations of object 2
    info = json.loads((root / SUITE_INFO).read_text())
    slip = {**info, "suite": "slip", "collect": {"seed": 0, "options": {"object": 2, "dynamic": False}}}
    (root / SUITE_INFO).write_text(json.dumps(slip))
    code, _, err = run_cli(
        ["collect", "slip", "--episodes", 6, "--root", root, "--resume", "--object", 1], capsys
    )
    assert code == 2 and "object=1 (recorded with 2)" in err
    (root / SUITE_INFO).write_text(before[SUITE_INFO].decode())
    assert file_bytes(root) == before


# --- 4. a refused append leaves no batch behind -----------------------------------------------------
def test_a_refused_or_failed_append_records_no_batch(mountaincar_dataset, copy_of, capsys, monkeypatch):
    root = copy_of(mountaincar_dataset)
    before = file_bytes(root)
    append = ["collect", "mountaincar", "--root", root, "--append", "--workers", 1]
    code, _, err = run_cli([*append, "--episodes", 5, "--variation"], capsys)
    assert code == 2 and "take no options; got ['variation']" in err
    code, _, err = run_cli([*append, "--episodes", 4], capsys)
    assert code == 2 and "already holds 4 episodes" in err
    assert file_bytes(root) == before

    suite = type(SUITES.get("mountaincar")())

    def broken(self, seed, options):
        raise RuntimeError("the expert fell over")

    monkeypatch.setattr(suite, "run_expert", broken)
    with pytest.raises(RuntimeError, match="fell over"):
        collect("mountaincar", 5, root, append=True, seed=3, workers=1, progress=False)
    assert file_bytes(root) == before  # the batch was to be written with its first episode
    monkeypatch.undo()
    collect("mountaincar", 5, root, resume=True, workers=1, progress=False)
    assert (
        episodes_done(root) == 5 and "appended" not in json.loads((root / SUITE_INFO).read_text())["collect"]
    )


# --- 5. publishing offline ------------------------------------------------------------------------
def test_publish_offline_is_a_clear_error(mountaincar_dataset, monkeypatch, capsys):
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    argv = ["publish", mountaincar_dataset, "--repo-id", "org/mc", "--endpoint", "http://127.0.0.1:9"]
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and "HF_HUB_OFFLINE is set" in err and "org/mc" in err


# --- 6. episode metadata may not overwrite what the recorder sets ----------------------------------
def _mountaincar_episode(seed: int) -> Episode:
    return SUITES.get("mountaincar")().record_episode(seed)


def test_reserved_or_non_json_metadata_is_refused_and_nothing_written(mountaincar_dataset, copy_of):
    root = copy_of(mountaincar_dataset)
    before = file_bytes(root)
    schema = SUITES.get("mountaincar").schema
    episode = _mountaincar_episode(7)
    for metadata, message in (
        ({"episode_index": 0}, r"episode 4: metadata keys \['episode_index'\] are reserved"),
        ({"suite": "other"}, r"metadata keys \['suite'\] are reserved"),
        ({"peak": np.float32(1.5)}, "episode 4: metadata 'peak' is a float32"),
        ({"trace": np.zeros(3)}, "episode 4: metadata 'trace' is a ndarray"),
        ({"score": float("nan")}, "episode 4: metadata 'score' is a float"),
    ):
        recorder = DatasetRecorder(root, schema, resume=True)
        with pytest.raises(ValueError, match=message):
            recorder.append(Episode(episode.frames, {**episode.metadata, **metadata}))
    assert file_bytes(root) == before and unfinished_write(root) is None


def test_episode_records_out_of_order_are_refused_by_validate_and_train(mountaincar_dataset, copy_of, capsys):
    root = copy_of(mountaincar_dataset)
    lines = (root / EPISODE_INFO).read_text().splitlines()
    lines[2] = json.dumps({**json.loads(lines[2]), "episode_index": 9})
    (root / EPISODE_INFO).write_text("\n".join(lines) + "\n")
    assert "mmhub_episodes.jsonl, line 3: episode_index is 9, expected 2" in validate_dataset(root)[0]
    code, _, err = run_cli(train_args(root, root.parent / "run"), capsys)
    assert code == 2 and "line 3: episode_index is 9" in err


# --- 7. messages that name the file and the cause -------------------------------------------------
def test_garbage_info_json_is_named(mountaincar_dataset, copy_of, capsys):
    root = copy_of(mountaincar_dataset)
    (root / "meta" / "info.json").write_text("garbage")
    assert "meta/info.json is not valid JSON" in validate_dataset(root)[0]
    code, _, err = run_cli(train_args(root, root.parent / "run"), capsys)
    assert code == 2 and "meta/info.json is not valid JSON" in err


def test_missing_lerobot_metadata_never_turns_into_a_hub_request(mountaincar_dataset, copy_of):
    root = copy_of(mountaincar_dataset)
    (root / "meta" / "tasks.parquet").unlink()
    problems = validate_dataset(root)
    assert problems == [f"{root}: meta/tasks.parquet is missing"]


def test_garbage_training_state_is_named_on_resume(mountaincar_dataset, tmp_path, capsys):
    from mmhub.runs import latest_checkpoint

    run = tmp_path / "run"
    assert run_cli(train_args(mountaincar_dataset, run), capsys)[0] == 0
    (latest_checkpoint(run) / "training_state.json").write_text("{garbage")
    argv = ["train", "bc", "--dataset", mountaincar_dataset, "--out", run, "--resume", "--set", "steps=4"]
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and "step-00000002/training_state.json is damaged" in err


def test_validate_on_an_empty_folder_says_what_is_missing(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as exit_:
        main(["validate", str(tmp_path / "empty")])
    assert "meta/info.json is missing" in str(exit_.value.code)
    assert "huggingface" not in str(exit_.value.code).lower()


@pytest.mark.parametrize("count", ["0", "-3", "two"])
def test_collect_needs_a_positive_episode_count(count, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["collect", "mountaincar", "--episodes", count, "--root", str(tmp_path / "ds")])
    assert exit_.value.code == 2 and "--episodes" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()
    with pytest.raises(ValueError, match="--episodes must be at least 1, got 0"):
        collect("mountaincar", 0, tmp_path / "ds", progress=False)


@pytest.mark.parametrize("resume", [False, True])
def test_an_existing_empty_folder_is_a_valid_root(resume, tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    collect("mountaincar", 1, root, resume=resume, workers=1, progress=False)
    assert validate_dataset(root) == [] and stock(root).num_episodes == 1


def test_a_deleted_video_is_refused_by_train_and_eval(mountaincar_dataset, copy_of, tmp_path, capsys):
    run = tmp_path / "run"
    assert run_cli(train_args(mountaincar_dataset, run), capsys)[0] == 0
    root = copy_of(mountaincar_dataset, "damaged")
    (video,) = (root / "videos").rglob("*.mp4")  # a collection ends compacted: one file for all
    video.unlink()
    code, _, err = run_cli(train_args(root, tmp_path / "run2"), capsys)
    assert code == 2 and f"{video}: missing video of episode 0" in err
    code, _, err = run_cli(["eval", run, "--dataset", root, "--out", tmp_path / "eval"], capsys)
    assert code == 2 and f"{video}: missing video of episode 0" in err
    with pytest.raises(DatasetError, match="missing video"):
        open_lerobot(root)


def test_a_stray_data_file_is_flagged(mountaincar_dataset, copy_of):
    root = copy_of(mountaincar_dataset)
    (root / "data" / "chunk-000" / "file-009.parquet").write_bytes(b"PAR1")  # what old recorders left
    assert any("no episode refers to" in p for p in validate_dataset(root))


# --- randomized SIGKILL across the recorder's phases ----------------------------------------------
KILLS = 20
KILL_EPISODES = 4  # = the session's `mountaincar_dataset`, the uninterrupted reference
# where a collection's time goes, in order (`stage` and `exchange` from its second episode on)
PHASES = (
    "simulate",
    "stage",
    "frames",
    "parquet",
    "encode",
    "finalize",
    "metadata",
    "commit",
    "exchange",
    "compact",
)


@pytest.fixture(scope="module")
def expert_replay(tmp_path_factory) -> Path:
    """The kill test's expert episodes, simulated once: a victim replays them (checking each job's
    seed), so its time goes to the recorder, which is what the kills are aimed at."""
    from mmhub.collect import episode_seed

    forkserver.ensure_running()  # the server imports mmhub while the episodes are simulated
    suite = SUITES.get("mountaincar")()
    episodes = {episode_seed(0, i): suite.record_episode(episode_seed(0, i)) for i in range(KILL_EPISODES)}
    path = tmp_path_factory.mktemp("replay") / "episodes.pickle"
    path.write_bytes(pickle.dumps(episodes))
    return path


def _reporting_victim(root: Path, replay: Path, target: str, hold: bool, conn) -> None:
    """collect() that tells the parent each time it enters a phase; at its first entry into
    `target` it waits there if `hold` (so the kill lands exactly at the phase's start)."""
    import pyarrow.parquet as pq
    from lerobot.datasets import lerobot_dataset

    import mmhub.collect
    from mmhub.datasets import recorder

    episodes = pickle.loads(replay.read_bytes())

    def reporting(phase, original, static=False):
        def wrapper(*args, **kwargs):
            conn.send(phase)
            if phase == target and hold:
                time.sleep(600)
            return original(*args, **kwargs)

        return staticmethod(wrapper) if static else wrapper

    def replayed(job):
        _suite, index, seed, _options = job
        return index, episodes[seed]

    patches = {
        "stage": (recorder, "stage"),
        "frames": (recorder.DatasetRecorder, "_add_and_save"),
        "encode": (lerobot_dataset, "encode_video_frames"),
        "finalize": (lerobot_dataset.LeRobotDataset, "finalize"),
        "metadata": (recorder, "write_json_atomic"),
        "commit": (recorder, "commit"),
        "exchange": (recorder, "_exchange"),
        "compact": (mmhub.collect, "compact"),
    }
    for phase, (owner, name) in patches.items():
        setattr(owner, name, reporting(phase, getattr(owner, name), static=name == "_add_and_save"))
    mmhub.collect._record = reporting("simulate", replayed)
    writer = pq.ParquetWriter.write_table
    data_writer = reporting("parquet", writer)
    pq.ParquetWriter.write_table = lambda self, *a, **k: (
        data_writer(self, *a, **k) if "/data/" in str(self.where) else writer(self, *a, **k)
    )
    collect("mountaincar", KILL_EPISODES, root, resume=True, workers=1, progress=False)
    conn.send("done")


def _kill_at(root: Path, replay: Path, target: str, delay: float | None) -> str | None:
    """Run a victim until it enters `target`, wait `delay` seconds (None: hold it there), SIGKILL
    it; return the last phase it entered, or None if it finished first."""
    receive, send = FORKSERVER.Pipe(duplex=False)
    victim = FORKSERVER.Process(target=_reporting_victim, args=(root, replay, target, delay is None, send))
    victim.start()
    send.close()
    last = None
    try:
        while True:
            assert receive.poll(120), f"the victim went quiet in phase {last}"
            try:
                last = receive.recv()
            except EOFError:  # it ended without saying "done": a crash
                break
            if last == "done":
                victim.join(60)
                return None
            if last == target:
                time.sleep(delay or 0.05)  # held: long enough to be sure it is waiting there
                while receive.poll(0):
                    last = receive.recv()  # the phases it entered meanwhile
                break
    finally:
        if victim.is_alive():
            os.kill(victim.pid, signal.SIGKILL)
        victim.join(60)
        receive.close()
    assert victim.exitcode == -signal.SIGKILL, f"the victim ended with {victim.exitcode} in phase {last}"
    return last


def _assert_finished_episodes_open(root: Path, committed: int) -> int:
    """Stock LeRobot opens every finished episode, without a repair step; return how many there are."""
    done = episodes_done(root)
    assert done >= committed, f"{committed - done} finished episodes were lost"
    if done == 0:
        assert not root.exists(), "a dataset without a finished episode is visible"
        return 0
    dataset = stock(root)
    assert dataset.num_episodes == done and len(dataset) == dataset.meta.total_frames
    last = dataset[len(dataset) - 1]
    assert int(last["episode_index"]) == done - 1 and last["observation.images.overview"].shape == (
        3,
        96,
        144,
    )
    assert validate_dataset(root) == []
    assert not [p for p in root.iterdir() if p.name.startswith(("tmp", "images", ".mmhub"))]
    return done


def _assert_same_as_uninterrupted(root: Path, reference: Path) -> None:
    got, want = file_bytes(root), file_bytes(reference)
    assert got.keys() == want.keys()
    for name in want:  # the same frames, and here even the same bytes (one file per episode)
        if name.startswith(("data/", "videos/")) or name == EPISODE_INFO:
            assert got[name] == want[name], name
    a, b = FrameTable(root), FrameTable(reference)
    for key in ("observation.state", "action", "annotation.behaviour", "annotation.progress"):
        np.testing.assert_array_equal(a.columns[key].numpy(), b.columns[key].numpy())


@pytest.mark.slow
def test_random_kills_never_cost_a_finished_episode(expert_replay, mountaincar_dataset, tmp_path):
    rng = random.Random(20240611)  # the kill moments, reproducibly
    # one kill exactly at the start of each phase, the others a random time after a random phase's
    # start, in the first episode a victim (a resumed collection) reaches that phase
    plan = [(phase, None) for phase in PHASES]
    plan += [(rng.choice(PHASES), rng.uniform(0, 0.5)) for _ in range(KILLS - len(plan))]
    rng.shuffle(plan)
    started, landed, rounds, committed = time.monotonic(), Counter(), 0, 0
    root = tmp_path / "round-0"
    for target, delay in plan:
        while (last := _kill_at(root, expert_replay, target, delay)) is None:  # it finished first
            _assert_same_as_uninterrupted(root, mountaincar_dataset)
            rounds += 1
            root, committed = tmp_path / f"round-{rounds}", 0
        landed[last] += 1
        committed = _assert_finished_episodes_open(root, committed)
    collect("mountaincar", KILL_EPISODES, root, resume=True, workers=1, progress=False)  # simulates
    _assert_same_as_uninterrupted(root, mountaincar_dataset)
    assert set(landed) == set(PHASES), landed
    elapsed = time.monotonic() - started
    print(
        f"{KILLS} kills in {elapsed:.0f} s ({rounds} collections finished first), last phase: {dict(landed)}"
    )
