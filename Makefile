# Two entry points for a fresh clone: `make bench` (set up + main job) and
# `make test` (set up + tests). Everything installs into .venv/.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
# torch first, pinned: a looser spec would pull a multi-GB CUDA build. On Linux, PyTorch's own
# CPU index gives the CPU build: `make bench TORCH_INDEX=https://download.pytorch.org/whl/cpu`.
TORCH ?= torch==2.13.0
TORCH_INDEX ?=

.PHONY: setup setup-test bench paper test test-all lint docs microbench cleanrl-env clean

setup: $(STAMP)

setup-test: $(TEST_STAMP)

# What the main job needs, and no test extras.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(TORCH) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/pip install -q -e .
	touch $(STAMP)

# The test extras, and MinAtar (GPL-3.0, an optional extra) so that its integration is tested.
$(TEST_STAMP): $(STAMP) pyproject.toml
	$(BIN)/pip install -q -e '.[test,minatar]'
	touch $(TEST_STAMP)

# The main job: a small benchmark grid into results/perdpp.db (about 10 s, 45 s
# while numba compiles its kernels the first time), then its leaderboard page under
# results/leaderboards/ (the committed leaderboards/ are only written by an
# explicit --out leaderboards/).
bench: setup
	$(BIN)/perdpp bench --preset quick --workers 2
	$(BIN)/perdpp leaderboard --experiment quick

# The paper's experiment (3 maps x 3 agents x 20 seeds, 0-19), resumable: rerun to continue.
paper: setup
	$(BIN)/perdpp bench --preset paper --workers 2
	$(BIN)/perdpp leaderboard --experiment paper --out leaderboards/

test: setup-test
	$(BIN)/python -m pytest -q -m "not slow" --benchmark-disable

test-all: setup-test
	$(BIN)/python -m pytest -q --benchmark-disable

# ruff, at the version the lint extra pins: the rules and settings are pyproject.toml's [tool.ruff].
lint: setup
	$(BIN)/pip install -q -e '.[lint]'
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The documentation site (docs/, mkdocs.yml) into results/site; --strict fails on any warning (a broken
# link, a docstring the API reference cannot read).
docs: setup
	$(BIN)/pip install -q -e '.[docs]'
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

microbench: setup-test
	$(BIN)/python -m pytest -q tests/benchmarks --benchmark-only

# CleanRL's dqn.py needs an environment of its own (its pins: gymnasium 0.29, numpy 1) for
# `perdpp microbench cleanrl`; the CleanRL checkout itself is yours (PERDPP_CLEANRL names it).
cleanrl-env:
	$(PYTHON) -m venv .venv-cleanrl
	.venv-cleanrl/bin/pip install -q $(TORCH) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	.venv-cleanrl/bin/pip install -q 'gymnasium==0.29.1' 'numpy<2' 'tyro>=0.5.10' 'tensorboard>=2.10'

# Also the numba caches (*.nbi/*.nbc beside each kernel's module): stale after a kernel edit.
clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .benchmarks .hypothesis results/site
	find envs samplers agents bench integrations perdpp tests -name __pycache__ -type d -prune -exec rm -rf {} +
