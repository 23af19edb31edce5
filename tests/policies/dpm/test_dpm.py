"""The deep predictive model: its samples, model, Monte Carlo dropout, controller and reports."""

import json

import numpy as np
import pytest
import torch
from conftest import file_bytes
from mmhub.policies.dpm.processor_dpm import per_pad

from mmhub.cli import main
from mmhub.datasets import FrameTable, WindowedDataset
from mmhub.evaluation import evaluate
from mmhub.policy import Prediction, load_policy
from mmhub.training import train

TACTILE, ANGLE = "observation.tactile", "annotation.object_angle"


@pytest.fixture(scope="module")
def slip_dataset(recorded):
    """Three demonstrations with the marker (object 5): about 900 frames at 100 Hz."""
    return recorded("slip", 3, object="5")


@pytest.fixture(scope="module")
def dpm_run(slip_dataset, tmp_path_factory):
    overrides = {"steps": "30", "eval_every": "15", "batch_size": "64", "split": "[0.34, 0.33, 0.33]"}
    overrides["tune_trials"] = "0"  # the controller search is the CLI test's (rollouts take seconds)
    return train("dpm", slip_dataset, tmp_path_factory.mktemp("runs") / "dpm", overrides, progress=False)


def _windows(root, policy):
    table = FrameTable(root, keys=list(policy.config.windows()))
    return WindowedDataset(table, policy.config.windows(), pad=policy.config.pad_windows)


def test_samples_keep_windows_inside_episodes_drop_the_slope_and_balance_degrees(slip_dataset, dpm_run):
    policy = load_policy(dpm_run)
    everything = _windows(slip_dataset, policy)
    chosen = policy.select_samples(everything, "train")
    batch = chosen.get_batch(torch.arange(len(chosen)))
    assert not batch[f"{TACTILE}_is_pad"].any() and not batch[f"{ANGLE}_is_pad"].any()
    assert tuple(batch[TACTILE].shape[1:]) == (6, 58) and tuple(batch[ANGLE].shape[1:]) == (21, 1)
    current = batch[ANGLE][:, 0, 0].numpy()
    assert current.min() >= 13.0, "the 10-degree slope is not slip"
    counts = np.bincount(np.floor(current).astype(int))
    in_range = counts[13:176]
    assert in_range.max() == in_range[in_range > 0].min(), "every degree capped at the rarest one's count"
    all_current = everything.table.columns[ANGLE].reshape(-1)[everything.frames].numpy()
    assert len(chosen) < (all_current >= 13).sum(), "the slow early degrees had more samples"


def test_training_logs_losses_and_round_trips_through_safetensors(dpm_run, slip_dataset, tmp_path):
    records = [json.loads(line) for line in (dpm_run / "metrics.jsonl").read_text().splitlines()]
    assert {r["split"] for r in records} == {"train", "val"} and all("mae_deg" in r for r in records)
    policy = load_policy(dpm_run)
    window = _windows(slip_dataset, policy).get_batch(torch.tensor([200]))[TACTILE][0].numpy()
    first = policy.predict({TACTILE: window}).mean
    policy.save_pretrained(tmp_path / "copy")
    again = load_policy(tmp_path / "copy").predict({TACTILE: window}).mean
    assert torch.equal(first, again)
    assert first.shape == (21,)


def test_monte_carlo_dropout_spreads_and_deterministic_inference_does_not(dpm_run, slip_dataset):
    policy = load_policy(dpm_run)
    window = _windows(slip_dataset, policy).get_batch(torch.tensor([250]))[TACTILE][0].numpy()
    one, same = policy.predict({TACTILE: window}), policy.predict({TACTILE: window})
    assert torch.equal(one.mean, same.mean) and float(one.std.abs().max()) == 0
    draws = policy.predict({TACTILE: window}, samples=500)
    assert draws.samples.shape == (500, 21)
    assert float(draws.std.min()) > 0, "dropout stays on for the stochastic passes"
    with pytest.raises(ValueError, match="tactile window of shape"):
        policy.predict({TACTILE: window[0]})


def test_controller_closes_when_the_lookahead_prediction_reaches_the_target(dpm_run, monkeypatch):
    policy = load_policy(dpm_run)
    policy.config.lookahead, policy.config.confirm_steps = 19, 2
    plan = iter([40, 50, 60, 88, 91, 20, 20])  # the predicted angle 19 steps ahead, per call

    def fake_predict(observation, samples=1):
        angles = torch.zeros(21)
        angles[19] = next(plan)
        return Prediction(mean=angles)

    monkeypatch.setattr(policy, "predict", fake_predict)
    policy.reset()
    obs = {TACTILE: np.zeros(58, np.float32), "grip.loosened": np.float32(243), "goal.angle": np.float32(90)}
    actions = [float(policy.select_action(obs)[0]) for _ in range(12)]
    # 5 frames fill the window, 2 validate the grasp, then 60 and 88 keep it loose, 91 closes
    assert actions[:9] == [243.0] * 9 and actions[9:] == [255.0] * 3, actions
    with pytest.raises(KeyError, match="grip.loosened"):
        policy.select_action({TACTILE: np.zeros(58, np.float32)})


def _run_on_law(policy, run_on: float, force_exponent: float) -> None:
    policy.config.run_on, policy.config.run_on_force_exponent = run_on, force_exponent
    policy.config.run_on_velocity_exponent = 1.5


def test_run_on_closes_earlier_the_faster_the_object_is_predicted_to_turn(dpm_run, monkeypatch):
    policy = load_policy(dpm_run)
    policy.config.confirm_steps = 1
    _run_on_law(policy, 10.0, 0.0)

    def closing_angle(speed: float) -> float:
        """The current predicted angle at which the gripper closes, when it is one degree more at
        every call and the object is predicted to turn on at `speed` deg/s."""
        current = []

        def fake_predict(observation, samples=1):
            current.append(40 + len(current))
            return Prediction(mean=current[-1] + speed * 0.01 * torch.arange(21.0))

        monkeypatch.setattr(policy, "predict", fake_predict)
        policy.reset()
        obs = {
            TACTILE: np.zeros(58, np.float32),
            "grip.loosened": np.float32(243),
            "goal.angle": np.float32(90),
        }
        while policy.select_action(obs)[0] < 255:
            pass
        return current[-1]

    # at 200 deg/s the object turns on 10 degrees after the close; at 20 deg/s, 10 * 0.1^1.5 = 0.3
    assert closing_angle(200.0) == 80 and closing_angle(20.0) == 90


def test_measured_velocity_comes_from_the_current_angle_estimates_not_the_forecast(dpm_run, monkeypatch):
    policy = load_policy(dpm_run)
    policy.config.confirm_steps = 1
    _run_on_law(policy, 10.0, 0.0)
    current = []

    def fake_predict(observation, samples=1):  # 2 degrees more at every 10 ms step: 200 deg/s
        current.append(40 + 2 * len(current))
        return Prediction(mean=torch.full((21,), float(current[-1])))  # a forecast standing still

    monkeypatch.setattr(policy, "predict", fake_predict)
    obs = {TACTILE: np.zeros(58, np.float32), "grip.loosened": np.float32(243), "goal.angle": np.float32(90)}

    def closing_angle(source: str) -> float:
        policy.config.velocity_source = source
        policy.reset()
        current.clear()
        while policy.select_action(obs)[0] < 255:
            pass
        return current[-1]

    # measured: 200 deg/s, 10 degrees of run-on, so it closes at 80; the forecast's 0 at 90
    assert closing_angle("measured") == 80 and closing_angle("forecast") == 90
    assert policy.velocity(np.zeros(21)) == 0.0, "the forecast's velocity"


def test_run_on_is_longer_under_the_firmer_squeeze_of_a_heavier_object(dpm_run):
    policy = load_policy(dpm_run)
    _run_on_law(policy, 10.0, 0.5)
    turning = 40 + 4.0 * torch.arange(21.0)  # 400 deg/s: 10 * 2^1.5 degrees of run-on at 10 N
    assert policy.stopping_angle(turning.numpy(), pad_force=10.0) == pytest.approx(40 + 10 * 2**1.5)
    at_40_newtons = policy.stopping_angle(turning.numpy(), pad_force=40.0)
    assert at_40_newtons == pytest.approx(40 + 20 * 2**1.5), "twice as far at 4x the squeeze"
    policy.config.run_on = 0.0
    assert policy.stopping_angle(turning.numpy(), pad_force=40.0) == pytest.approx(40.0), "not modelled"


def test_the_run_on_fit_recovers_the_law_the_closes_followed():
    from mmhub.policies.dpm.controller_search import fit_run_on

    rng = np.random.default_rng(0)
    speeds, forces = rng.uniform(100, 400, 30), rng.uniform(4, 40, 30)
    points = [
        {"velocity": v, "pad_force": f, "run_on": 4.0 * (v / 200) ** 1.5 * (f / 10) ** 0.6}
        for v, f in zip(speeds, forces, strict=True)
    ]
    law = fit_run_on(points, velocity_exponent=1.5, force_exponent=0.0)
    assert law["run_on"] == pytest.approx(4.0) and law["run_on_force_exponent"] == pytest.approx(0.6)
    assert law["closes"] == 30 and law["rms_log_error"] == pytest.approx(0.0, abs=1e-9)
    one_squeeze = [{**p, "pad_force": 10.0} for p in points]  # the force exponent is not measurable
    law = fit_run_on(one_squeeze, velocity_exponent=1.5, force_exponent=0.3)
    assert law["run_on_force_exponent"] == 0.3 and law["rms_log_error"] > 0
    assert fit_run_on([], 1.5, 0.3)["run_on"] == 0.0, "no close: no law"


def test_per_pad_input_sees_the_contact_shape_whatever_the_squeeze():
    rng = np.random.default_rng(0)
    window = torch.from_numpy(rng.uniform(0, 2, (6, 58))).float()
    squeezed = window.clone()
    squeezed[:, :28] *= 3.0  # pad a pressed three times as hard, its force changing as fast
    squeezed[:, 56] *= 3.0
    np.testing.assert_allclose(per_pad(squeezed), per_pad(window), rtol=1e-5)
    assert not torch.allclose(per_pad(window[:, torch.randperm(58)]), per_pad(window)), "the shape shows"
    np.testing.assert_allclose(per_pad(window)[:, :28].mean(-1), 1.0, rtol=1e-5)


def test_offline_report_has_error_boxes_and_monte_carlo_spread_per_target(dpm_run, slip_dataset, tmp_path):
    evaluate(dpm_run, tmp_path / "eval", dataset=slip_dataset, progress=False)
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())["offline"]
    assert metrics["samples"] > 0 and metrics["mae_deg"] > 0
    assert (tmp_path / "eval" / "error_by_target.png").stat().st_size > 0
    assert (tmp_path / "eval" / "mc_spread.png").stat().st_size > 0
    report = (tmp_path / "eval" / "report.md").read_text()
    assert "Monte Carlo dropout spread" in report and "| 80 |" in report


@pytest.mark.slow
def test_cli_collects_trains_and_evaluates_on_the_slip_suite(tmp_path, capsys):
    data, run, out = tmp_path / "slip", tmp_path / "dpm", tmp_path / "eval"
    assert main(["collect", "slip", "--episodes", "2", "--object", "5", "--root", str(data)]) == 0
    tuning = ["--set", "tune_trials=1", "--set", 'tune_velocity_sources=["forecast"]']
    assert (
        main(["train", "dpm", "--dataset", str(data), "--out", str(run), "--set", "steps=20", *tuning]) == 0
    )

    def tuning_records() -> tuple[list[dict], list[dict]]:
        records = list(map(json.loads, (run / "metrics.jsonl").read_text().splitlines()))
        tuned = [r for r in records if r["split"] == "controller"]
        return [r for r in tuned if r.get("fit")], [r for r in tuned if not r.get("fit")]

    def expected(fits: list[dict]) -> list[tuple[float, str]]:
        """No run-on model first, then the fitted law of each source whose rollouts closed."""
        return [(0.0, "forecast")] + [
            (float(f"{f['run_on']:.4g}"), f["velocity_source"]) for f in fits if f["closes"]
        ]

    fits, searched = tuning_records()
    assert [f["velocity_source"] for f in fits] == ["forecast"]
    assert all(len(f["points"]) == f["closes"] for f in fits)
    assert [(float(r["run_on"]), r["velocity_source"]) for r in searched] == expected(fits)
    assert all(r["conditions"] == [{"object": 5, "dynamic": False}] for r in searched)
    chosen = min(searched, key=lambda r: r["mean_abs_offset_deg"])
    assert [r["chosen"] for r in searched] == [r is chosen for r in searched]
    assert load_policy(run).config.run_on == float(chosen["run_on"]), "the chosen law is the run's"
    searched_once = (run / "metrics.jsonl").read_text()
    assert main(["train", "dpm", "--dataset", str(data), "--out", str(run), "--resume"]) == 0
    assert (run / "metrics.jsonl").read_text() == searched_once, "a finished run is not tuned again"
    more = ["--set", 'tune_velocity_sources=["forecast", "measured"]']
    assert main(["train", "dpm", "--dataset", str(data), "--out", str(run), "--resume", *more]) == 0
    fits_now, searched_now = tuning_records()
    fits_again, searched_again = fits_now[len(fits) :], searched_now[len(searched) :]
    assert [f["velocity_source"] for f in fits_again] == ["forecast", "measured"]
    assert [(float(r["run_on"]), r["velocity_source"]) for r in searched_again] == expected(fits_again), (
        "--resume with new tuning settings tunes the trained model again"
    )
    args = ["eval", str(run), "--env", "slip", "--target", "90", "--trials", "1", "--object", "5"]
    assert main([*args, "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["env_options"] == {"object": "5", "target": 90.0}
    assert metrics["rollouts"][0]["object"] == 5 and "angle" in metrics["rollouts"][0]
    assert set(metrics["per_object"]) == {"5"}
    assert (out / "offset_per_object.png").exists()
    assert json.loads((run / "config.json").read_text())["lookahead"] == 0, "the measured default"
    trained = file_bytes(run)
    assert main([*args, "--set", "lookahead=5", "--out", str(tmp_path / "ahead")]) == 0
    assert json.loads((tmp_path / "ahead" / "metrics.json").read_text())["config_overrides"] == {
        "lookahead": "5"
    }
    assert file_bytes(run) == trained, "an evaluation's --set leaves the run as trained"
