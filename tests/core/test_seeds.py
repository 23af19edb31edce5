"""Rollout seed ranges: what tuning may use never meets what reports are computed on."""

from mmhub.evaluation import EVAL_SEED, SEED_SPAN, TUNING_SEED, seed_range


def test_tuning_and_reporting_seed_ranges_never_overlap():
    reporting = range(EVAL_SEED, EVAL_SEED + SEED_SPAN)
    tuning = range(TUNING_SEED, TUNING_SEED + SEED_SPAN)
    assert reporting.stop <= tuning.start or tuning.stop <= reporting.start
    assert seed_range(EVAL_SEED, 30) == "reporting" and seed_range(TUNING_SEED + 5, 8) == "tuning"
    assert seed_range(EVAL_SEED + SEED_SPAN - 5, 10) == "other", "a run that spills out of a range is neither"
    assert seed_range(0) == "other"
