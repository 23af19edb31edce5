# The two commands of the README: `make demo` and `make test`. Both set up first.
.PHONY: setup demo test test-slow lint bench

export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/mmhub demo

test: setup
	.venv/bin/python -m pytest -q -n auto --dist loadfile -m "slow or not slow"  # slow ones too; a file per worker

test-slow: setup
	.venv/bin/python -m pytest -q -m slow

lint: setup
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

bench: setup
	.venv/bin/python scripts/bench_dataset.py
