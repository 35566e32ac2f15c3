# madpo: every target runs inside the project's virtual environment (.venv), made by `make install`.
PY      ?= .venv/bin/python
VENV    := .venv
BUDGET  ?= smoke
EXECUTOR ?= local
WORKERS ?= 2

.DEFAULT_GOAL := help
.PHONY: help install run test docs lint format bench-env bench-train bench-sweep bench-report bench-runlog bench-divergence bench-released-subset bench-startup bench-video profile-train reproduce-fig4 slurm-up slurm-down clean

help:  ## List the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-16s %s\n", $$1, $$2}'

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	# The CPU build of torch first: an unpinned torch would pull a CUDA build of several GB.
	$(VENV)/bin/pip install --quiet torch==2.13.0
	# compat: a path entry instead of setuptools' import finder, which costs every Python start ~30 ms
	$(VENV)/bin/pip install --quiet -e '.[dev]' --config-settings editable_mode=compat
	touch $@

install: $(VENV)/.installed  ## Create .venv and install madpo with its pinned dependencies

run: install  ## Install, then run the main job on its default: the demo sweep (HAPPO vs MADPO on HalfCheetah-6x1, 4 cells of 3e5 steps) and its report
	$(VENV)/bin/madpo sweep sweeps/demo.yaml --workers $(WORKERS)
	$(VENV)/bin/madpo report demo --iqm

test: install  ## Lint, format check, the documentation site (--strict: a broken link fails), the whole test suite
	$(VENV)/bin/ruff check madpo harness tests benchmarks
	$(VENV)/bin/ruff format --check madpo harness tests benchmarks
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir /tmp/madpo-site
	$(VENV)/bin/python -m pytest -q -n auto --dist loadfile --durations=20

docs: install  ## Build the documentation site from docs/ into site/ (mkdocs serve: live on 127.0.0.1:8000)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

lint: install  ## Fix lint and formatting in place
	$(VENV)/bin/ruff check --fix madpo harness tests benchmarks
	$(VENV)/bin/ruff format madpo harness tests benchmarks

bench-train: install  ## Training-loop env steps/s per algorithm on four robots, one core, vs HAPPO (and HAPPO plain vs the HARL preset)
	$(VENV)/bin/python benchmarks/bench_train.py

profile-train: install  ## Where a training iteration's time goes (py-spy), by phase and function; ALGO=happo SCENARIO=HalfCheetah-6x1
	$(VENV)/bin/python benchmarks/profile_train.py --algo $(or $(ALGO),happo) --env $(or $(SCENARIO),HalfCheetah-6x1)

bench-sweep: install  ## Sweep harness overhead vs a direct train_run (goal < 2 %), 2 workers vs 1 (goal >= 1.8x) (results/bench/sweep.json)
	$(VENV)/bin/python benchmarks/bench_sweep.py

bench-runlog: install  ## Run-log write/read throughput, read_run beside mcap's seeking reader
	$(VENV)/bin/python benchmarks/bench_runlog.py

bench-startup: install  ## Start-up of madpo --help, --version, status, ls, envs (goal <= 0.3 s each) beside python -c pass
	$(VENV)/bin/python benchmarks/bench_startup.py

bench-video: install  ## madpo eval --video frames/s at its default size: the original render settings beside today's (ratio)
	$(VENV)/bin/python benchmarks/bench_video.py

bench-env: install  ## Env steps/s: raw mj_step, gymnasium-robotics parallel_env, madpo vector env (results/bench/env.json)
	$(VENV)/bin/python benchmarks/bench_env.py

bench-divergence: install  ## Eq. 11 estimate at n = 250..2000 vs the 4000 batch: bias, spread, ms (results/bench/divergence.json)
	$(VENV)/bin/python benchmarks/bench_divergence.py

bench-released-subset: install  ## The released preset's divergence on 250..2000 samples vs the whole 4000 batch: bias, spread (results/bench/released_subset.json)
	$(VENV)/bin/python benchmarks/bench_released_subset.py

bench-report: install  ## madpo report --iqm over 250 synthetic MCAP runs x 500 points (goal <= 60 s), rliable side by side
	$(VENV)/bin/python benchmarks/bench_report.py

reproduce-fig4: install  ## Paper Fig. 4: sweeps/mujoco_main.yaml (BUDGET=smoke|short|paper, EXECUTOR=local|slurm), then its IQM report
	$(VENV)/bin/madpo sweep sweeps/mujoco_main.yaml --budget $(BUDGET) --executor $(EXECUTOR)
	$(VENV)/bin/madpo report mujoco_main --iqm

SLURM_DIR ?= /tmp/madpo-slurm
slurm-up: install  ## Local one-node Slurm cluster under SLURM_DIR (root; scripts/slurm_install.sh first); prints SLURM_CONF
	$(PY) tests/slurm_cluster.py up $(SLURM_DIR)

slurm-down:  ## Stop the cluster under SLURM_DIR by its recorded process ids
	$(PY) tests/slurm_cluster.py down $(SLURM_DIR)

clean:  ## Remove caches (keeps results/ and reports/)
	rm -rf .pytest_cache .ruff_cache $$(find . -name __pycache__ -not -path './.venv/*')
