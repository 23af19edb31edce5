"""Every research script's `--smoke` run: the same code path on tiny counts, in a subprocess from
the repository root, writing only under pytest's temporary folders.

The selected scripts start together, two at a time (most of them simulate in one process, and
these machines have two cores), so the whole file takes about as long as its longest half."""

import json
import os
import re
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest
from mmhub.envs.insertion.disturbances import SAFE_FORCE

ROOT = Path(__file__).resolve().parents[2]
CALIBRATION = ROOT / "envs" / "slip" / "calibration.json"
CALIBRATION_BEFORE = CALIBRATION.read_bytes()  # read at collection, before any script runs
# script: its arguments besides --smoke ({out}: a fresh folder of its own); longest first
SCRIPTS = {
    "eval_insertion_table": ["--out", "{out}", "--tune", "1"],
    "eval_lang_visuomotor": ["--out", "{out}"],
    "eval_insertion_expert": ["--out", "{out}"],
    "calibrate_slip": ["--out", "{out}/calibration.json"],
    "bench_insertion": [],
    "bench_tabletop": [],
    "eval_tabletop_expert": ["--out", "{out}"],
    "eval_describe_expert": ["--out", "{out}"],
    "eval_captioner": ["--out", "{out}"],
    "bench_describe": [],
    "eval_reward": ["--out", "{out}"],
    "eval_slip": ["--out", "{out}"],
    "eval_tabletop_detector": ["--out", "{out}"],
    "bench_dpm": [],
    "bench_lang_visuomotor": ["--out", "{out}"],
    "bench_reward": [],
    "bench_captioner": [],
    "bench_compaction": [],
    "bench_collect": [],
    "bench_dataset": [],
}
# one BLAS / OpenMP thread per process: with two scripts and their workers sharing two cores,
# spinning BLAS threads can stall a worker for minutes
ENV = {
    "MUJOCO_GL": "egl",
    "HF_HUB_OFFLINE": "1",
    "SVT_LOG": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
}

pytestmark = pytest.mark.slow


def run_smoke(script: str, out: Path) -> tuple[Path, str]:
    args = [a.format(out=out) for a in SCRIPTS[script]]
    done = subprocess.run(
        [sys.executable, f"scripts/{script}.py", "--smoke", *args],
        cwd=ROOT,
        env={**os.environ, **ENV},
        capture_output=True,
        text=True,
        timeout=1200,
    )
    return out, f"exit {done.returncode}\n{done.stdout}{done.stderr}"


@pytest.fixture(scope="session")
def smoke_runs(request, tmp_path_factory):
    """The --smoke runs of the scripts whose tests are selected, started at the first request."""
    selected = [s for s in SCRIPTS if any(item.name == f"test_{s}" for item in request.session.items)]
    pool = ThreadPoolExecutor(max_workers=2)
    runs = {s: pool.submit(run_smoke, s, tmp_path_factory.mktemp(s)) for s in selected}
    yield runs
    pool.shutdown(cancel_futures=True)


def smoke(runs: dict[str, Future], script: str) -> tuple[Path, str]:
    """Wait for `script`'s run: its output folder and its stdout + stderr (it must exit 0)."""
    out, output = runs[script].result()
    assert output.startswith("exit 0\n"), f"{script} --smoke failed:\n{output[-4000:]}"
    return out, output


def numbers(output: str, pattern: str) -> list[float]:
    return [float(v) for v in re.findall(pattern, output)]


def test_bench_dataset(smoke_runs):
    _, output = smoke(smoke_runs, "bench_dataset")
    assert numbers(output, r"recorder: +([\d.]+) frames/s")[0] > 0
    ratios = numbers(output, r"ratio +([\d.]+)x")
    assert len(ratios) == 2 and all(r > 0 for r in ratios)


def test_bench_collect(smoke_runs):
    _, output = smoke(smoke_runs, "bench_collect")
    assert len(numbers(output, r"([\d.]+)x\n")) == 3
    assert "datasets identical across executors: yes" in output


def test_bench_compaction(smoke_runs):
    _, output = smoke(smoke_runs, "bench_compaction")
    files = numbers(output, r"ratio files ([\d.]+)x")
    assert len(files) == 1 and files[0] > 1  # a data, video and index file per episode, packed into one each
    assert len(numbers(output, r"open ([\d.]+)x")) == 1


def test_bench_dpm(smoke_runs):
    _, output = smoke(smoke_runs, "bench_dpm")
    assert "model: untrained" in output
    assert numbers(output, r"simulation step \(baseline\): ([\d.]+) ms")[0] > 0
    assert numbers(output, r"\(([\d.]+)x slower unbatched\)")[0] > 0


def test_eval_describe_expert(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_describe_expert")
    report = (out / "report.md").read_text()
    assert "| task | left arm | right arm | success % |" in report and "| pick |" in report
    rates = json.loads((out / "metrics.json").read_text())["success_rate"]
    assert set(rates) == {"pick"} and 0 <= rates["pick"] <= 1


def test_eval_captioner(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_captioner")
    report = (out / "report.md").read_text()
    assert "Table 5.1" in report and "Table 5.2" in report and "good against failed picks" in report
    metrics = json.loads((out / "metrics.json").read_text())
    rows = {"both", "images", "joints", "transformer", "unpaired", "no_paraphrases", "no_hue"}
    rows |= {"no_white_balance", "class_words"}
    assert set(metrics["table_5_1"]) == rows and set(metrics["training_seconds"]) == rows
    assert set(metrics["tuning_lighting"]) == set(metrics["tuning_pairs"]) == rows
    assert "Tuning collection, lighting=random" in report
    assert set(metrics["table_5_2"]) == {"both", "no_white_balance", "class_words"}
    assert 0 <= metrics["table_5_2"]["no_white_balance"]["lighting"]["features/all"] <= 1
    assert 0 <= metrics["table_5_1"]["both"]["features/all"] <= 1
    assert (out / "word_distributions.png").exists() and (out / "feature_spread.png").exists()


def test_bench_captioner(smoke_runs):
    _, output = smoke(smoke_runs, "bench_captioner")
    greedy = numbers(output, r"greedy decoding \(baseline\): ([\d.]+) ms")
    ratios = numbers(output, r"\(([\d.]+)x greedy\)")
    assert len(greedy) == 1 and greedy[0] > 0 and len(ratios) == 2


def test_bench_describe(smoke_runs):
    _, output = smoke(smoke_runs, "bench_describe")
    row = re.search(r"pick +(\d+) +([\d.]+) +([\d.]+) +([\d.]+)x +(\d+)", output)
    assert row and int(row[1]) > 10 and float(row[4]) > 0 and int(row[5]) > 0


def test_eval_lang_visuomotor(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_lang_visuomotor")
    report = (out / "report.md").read_text()
    for table in ("4.1", "4.2", "4.3"):
        assert f"Table {table} shape" in report
    assert "| row | Pick | Pour | Seq | Dtc | PIn | QDif | Dst | MAE |" in report
    assert "LeRobot ACT" in report and "Full RNN" in report and "ground-truth detections" in report
    for figure in ("attention.png", "future.png", "data_size.png", "training.png"):
        assert (out / figure).stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    expected = {"ours | test words", "ours | free-form", "act | test words", "ours_gt | training words"}
    assert expected <= set(metrics["cells"])
    assert "Grounding: the attention's peak on the target" in report and "Grounding by test word" in report
    grounding = metrics["grounding"]
    assert "act" not in grounding and set(grounding["ours"]) == {"train", "test", "free_form"}
    assert "| ours: the target among the detections |" in report  # a detector's misses, apart
    ceilings = [v for columns in metrics["grounding_ceiling"].values() for v in columns.values()]
    assert ceilings and all(0 < v <= 1 for v in ceilings)


def test_bench_lang_visuomotor(smoke_runs):
    out, output = smoke(smoke_runs, "bench_lang_visuomotor")
    assert "model: untrained" in output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["goal_samples"] == 250 and {"1", "250"} <= set(map(str, metrics["samples"]))


def test_eval_reward(smoke_runs):
    out, output = smoke(smoke_runs, "eval_reward")
    report = (out / "report.md").read_text()
    assert "Table 6.1: reward of a 'top' description against each behaviour" in report
    for row in (
        "1 Full model",
        "2 MSE",
        "3 No routing",
        "4 Verbal generalization",
        "5 Motion generalization",
    ):
        assert row in report
    assert "Sarsa(lambda) on MountainCar-v0" in report
    for figure in ("separation_full.png", "separation_verbal.png", "sarsa_curves.png"):
        assert (out / figure).stat().st_size > 0
    assert "1b The research's loss alone" in report
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["sarsa"]) == {"learned", "sparse", "calibration", "tuning"}
    assert metrics["sarsa"]["calibration"] in {"episodes", "prefixes"}  # chosen on tuning seeds
    assert set(metrics["sarsa"]["tuning"]) == {"episodes", "prefixes"}
    detection = metrics["success_detection"]
    assert set(detection) == {f"{m} {s}" for m in ("full", "eq_6_3") for s in ("tuning", "reporting")}
    assert all(d["rollouts"] == 3 for d in detection.values())  # one per behaviour
    assert "Success detection" in report
    assert set(metrics["training"]) == {"full", "eq_6_3", "mse", "no_routing", "learned_language"}


def test_bench_reward(smoke_runs):
    _, output = smoke(smoke_runs, "bench_reward")
    assert "model: untrained" in output
    assert numbers(output, r"one at a time \(baseline\): ([\d.]+) rewards/s")[0] > 0
    assert numbers(output, r"rewards/s \(([\d.]+)x\)")[0] > 0


def test_bench_insertion(smoke_runs):
    _, output = smoke(smoke_runs, "bench_insertion")
    hold = numbers(output, r"([\d.]+) steps/s +\( *[\d.]+x bare joint\)")
    episodes = numbers(output, r"([\d.]+) steps/s +\( *[\d.]+x bare env.step\)")
    assert len(hold) == 6 and len(episodes) == 3 and all(r > 0 for r in hold + episodes)


def test_bench_tabletop(smoke_runs):
    _, output = smoke(smoke_runs, "bench_tabletop")
    ratios = numbers(output, r" [\d.]+ +([\d.]+)\n")
    assert len(ratios) == 5 and ratios[0] == 1.0 and all(r > 0 for r in ratios)
    assert numbers(output, r"with the default workers: (\d+) tasks/hour")[0] > 0


def test_eval_tabletop_expert(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_tabletop_expert")
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 <= metrics["pick_success_rate"] <= 1.0 and 0.0 <= metrics["pour_success_rate"] <= 1.0
    assert set(metrics["tabletop"]) >= {"Pick", "Pour", "Dtc", "PIn", "QDif"}
    assert "| Pick | Pour | Seq | Dtc | PIn | QDif | Dst |" in (out / "report.md").read_text()


def test_calibrate_slip(smoke_runs):
    out, output = smoke(smoke_runs, "calibrate_slip")
    assert f"calibration written to {out / 'calibration.json'}" in output
    from mmhub.envs.slip.objects import read_calibration

    calibrated = json.loads((out / "calibration.json").read_text())["objects"]
    assert list(calibrated) == ["1"]  # the grid search reproduces the suite's stored loosening:
    assert calibrated["1"]["loosening_units"] == read_calibration()[1]
    trials = calibrated["1"]["trials"]  # the last opening slips past 90 degrees within 7 s, none before
    assert all(t["seconds_to_90"] is None for t in trials[:-1]) and trials[-1]["seconds_to_90"] < 7
    assert CALIBRATION.read_bytes() == CALIBRATION_BEFORE, "--smoke must not touch the suite's calibration"


def test_eval_insertion_expert(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_insertion_expert")
    metrics = json.loads((out / "metrics.json").read_text())
    for cell in ("teleop_fixed", "teleop_varied", "kinesthetic_fixed", "kinesthetic_varied"):
        assert 0.0 <= metrics[f"success_rate_{cell}"] <= 1.0 and metrics[f"mean_steps_{cell}"] > 0
    assert (out / "wrenches.png").stat().st_size > 0
    assert "Expert success" in (out / "report.md").read_text()
    slips = metrics["grasp_slip_force_n"]
    assert len(slips) == 6 and min(slips.values()) > SAFE_FORCE, (
        "the safe force is below every direction's slip"
    )
    stiffness = metrics["bracket_stiffness_n_per_m"]
    assert set(stiffness) == {"x", "y", "z"} and all(v > 0 for v in stiffness.values())


def test_eval_insertion_table(smoke_runs):
    out, _ = smoke(smoke_runs, "eval_insertion_table")
    metrics = json.loads((out / "metrics.json").read_text())
    assert [row["row"] for row in metrics["rows"]] == [2, 14, 16, 17]
    assert [row["disturb"] for row in metrics["rows"]] == ["", "", "", "hold@60:40"], "17: BIP held"
    assert all(len(row["attempts"]) == 1 for row in metrics["rows"])
    assert 0.0 <= metrics["success_rate"] <= 1.0
    timing = metrics["filter_update_ms"]
    assert timing["ensemble"] > 0 and timing["dense"] > 0 and timing["observed_dims"] == 45
    assert set(metrics["phase_traces"]) == {
        "undisturbed",
        "held 2 s (hold@60:40)",
        "pulled back 1.5 s (pull_back@60:30)",
        "slowed 3 s (slow@40:60)",
        "hurried 1.5 s (fast@40:30)",
    }
    assert len(metrics["spatial_final_mean_bip_teleop_ft_17_contact"]) == 3
    for figure in ("temporal_conditioning.png", "spatial_conditioning.png", "interaction_force.png"):
        assert (out / figure).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "Task success (1 attempts per row, reporting seeds 1,000,000-1,000,000" in report
    assert "uses 2,000,000-2,999,999, which no reported row uses" in report
    assert set(metrics["tuning"]) == {"bip_teleop_ft_17", "bip_kin_17"}
    for tuning in metrics["tuning"].values():
        assert tuning["seeds"] == [2_000_000, 2_000_000] and len(tuning["grid"]) == 2
        assert tuning["chosen"] in [
            {k: v for k, v in cell.items() if k != "successes"} for cell in tuning["grid"]
        ]
    # 4 table cells, 2 models x 2 grid cells x 2 conditions of tuning
    assert len(list((out / "attempts").glob("*.json"))) == 4 + 2 * 2 * 2, "every chunk kept for --resume"


def test_eval_slip(smoke_runs):
    from mmhub.policies.dpm.configuration_dpm import DPMConfig

    out, _ = smoke(smoke_runs, "eval_slip")
    lookahead = json.loads((out / "lookahead.json").read_text())
    assert [c["lookahead"] for c in lookahead["curve"]] == ["0", "19"]
    for run in ("dpm", "dpm_two", "dpm_static"):
        config = json.loads((out / run / "config.json").read_text())
        assert config["lookahead"] == DPMConfig().lookahead, "the curve must not rewrite the run's config"
        searched = [json.loads(line) for line in (out / run / "metrics.jsonl").read_text().splitlines()]
        chosen = [r for r in searched if r["split"] == "controller" and r.get("chosen")]
        assert [(float(r["run_on"]), r["velocity_source"]) for r in chosen] == [
            (config["run_on"], config["velocity_source"])
        ], "training chose the run's run-on law"
        for variant in ("static", "dynamic"):
            final = json.loads((out / "objects" / run / variant / "metrics.json").read_text())
            assert final["config_overrides"] == {} and list(final["per_object"]) == ["1"]
            assert final["env_options"].get("dynamic", False) == (variant == "dynamic")

    def tuned_on(run: str) -> set[tuple[int, bool]]:
        records = [json.loads(line) for line in (out / run / "metrics.jsonl").read_text().splitlines()]
        assert records[-1]["split"] == "tuned" and "settings" in records[-1], "the search is marked done"
        searched = next(r for r in reversed(records) if r["split"] == "controller")
        return {(c["object"], c["dynamic"]) for c in searched["conditions"]}

    tuned_on = {run: tuned_on(run) for run in ("dpm", "dpm_two", "dpm_static")}
    # each run is tuned in its training split's conditions (a few smoke episodes: some of them)
    assert tuned_on["dpm_static"] <= {(1, False), (2, False)}, "the research's static slips only"
    assert tuned_on["dpm_two"] <= {(o, d) for o in (1, 2) for d in (False, True)}, "its two objects"
    assert tuned_on["dpm"] <= {(o, d) for o in (1, 2, 9, 10) for d in (False, True)}
    splits = json.loads((out / "dpm" / "run.json").read_text())["splits"]
    assert len(sum(splits.values(), [])) == 8, "dpm: every object, 1 2 9 10, static and dynamic"
    assert json.loads((out / "offline" / "metrics.json").read_text())["offline"]["mae_deg"] >= 0
    report = (out / "report.md").read_text()
    assert "## Lookahead curve" in report and "## Run-on law" in report and "### dynamic" in report
    assert "| `dpm_two`, dynamic |" in report, "the two-object result beside the four-object one"
    assert "| `dpm_static` | no run-on" in report, "every run's tuning candidates"


def test_eval_tabletop_detector(smoke_runs):
    out, output = smoke(smoke_runs, "eval_tabletop_detector")
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"default light", "lighting=random"} <= set(metrics)
    rows = metrics["per_dataset"]
    assert [r["condition"] for r in rows] == ["default light", "lighting=random"]
    assert all(0.0 <= r["found_with_class"] <= 1.0 and r["objects"] > 0 for r in rows)
    assert "Per class, pooled" in (out / "report.md").read_text()
