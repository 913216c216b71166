.PHONY: setup test lint format bench smoke

setup:  ## fresh virtualenv with the CPU build of torch and the project (editable, dev extras)
	python3 -m venv .venv && .venv/bin/pip install torch==2.13.0 && .venv/bin/pip install -e ".[dev]"

test:
	.venv/bin/python -m pytest -q

lint:
	.venv/bin/ruff check . && .venv/bin/ruff format --check .

format:
	.venv/bin/ruff format . && .venv/bin/ruff check --fix .

bench:  ## every benchmark (run alone on the machine: parallel jobs distort the timings)
	.venv/bin/python -m benchmarks.bench_render
	.venv/bin/python -m benchmarks.bench_gwr
	.venv/bin/python -m benchmarks.bench_sfa
	.venv/bin/python -m benchmarks.bench_navigate

smoke:
	.venv/bin/navhrl debug=smoke
