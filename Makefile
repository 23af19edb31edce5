# The two commands of the README: `make demo` and `make test`. Both set up first.
.PHONY: setup demo test test-slow lint bench

export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/mmhub demo

test: setup
	.venv/bin/python -m pytest -q -m "slow or not slow"  # slow end-to-end tests fit in CI: run them too

test-slow: setup
	.venv/bin/python -m pytest -q -m slow

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

bench: setup
	.venv/bin/python scripts/bench_dataset.py
