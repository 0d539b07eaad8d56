# exojax: `make install` sets up .venv; `make test` runs the CPU suite; `make tune` the paper's run.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test tune tune-hardware cohort compare methods render-deps bench lint format clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Test files spread over the cores (at most 4 workers), each file on one worker so that its
# module fixtures (compiled MJX programs, Z-N results) are built once.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --maxprocesses 4 --dist loadfile

tune: $(STAMP)
	$(BIN)/python -m exojax tune --config experiments/paper.toml --out runs/paper --backend auto $(TUNE_FLAGS)

# The paper's run in a loop like a robot's (experiments/hardware.toml: 1 kHz on a 1 ms step, one
# period of delay, a 19-bit encoder with noise, a torque-rate limit): runs/hardware/result.json,
# the summary line giving the gains' worst stability margins.
tune-hardware: $(STAMP)
	$(BIN)/python -m exojax tune --config experiments/hardware.toml --out runs/hardware --backend auto $(TUNE_FLAGS)

# A small cohort (experiments/cohort.toml): per-patient tunes, a robust set and a gain schedule,
# judged on held-out patients: runs/cohort/report.md. COHORT_FLAGS=--resume continues a killed one.
cohort: $(STAMP)
	PYTHONUNBUFFERED=1 $(BIN)/python -m exojax cohort --config experiments/cohort.toml \
	  --out runs/cohort $(COHORT_FLAGS)

# Offscreen rendering on a CPU: EGL through Mesa's llvmpipe (Debian/Ubuntu packages), installed
# only where missing. MUJOCO_GL=osmesa needs libosmesa6 instead.
RENDER_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
COMPARE_SEEDS ?= 3

render-deps:
	@if command -v dpkg-query >/dev/null 2>&1; then \
	  missing=$$(for p in $(RENDER_PACKAGES); do \
	    dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'ok installed' || echo $$p; done); \
	  if [ -n "$$missing" ]; then \
	    echo "installing $$missing"; \
	    $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq $$missing; \
	  fi; \
	else echo "render-deps: no dpkg here; install EGL (or OSMesa) for offscreen GL yourself"; fi

# Z-N vs PSO vs APSO at the paper's size (150 iterations x 30 particles), COMPARE_SEEDS seeds,
# with the gait rendered: runs/compare/report.md. COMPARE_FLAGS=--resume continues a killed one.
compare: $(STAMP) render-deps
	PYTHONUNBUFFERED=1 $(BIN)/python -m exojax.experiments.compare --config experiments/paper.toml \
	  --out runs/compare --seeds $(COMPARE_SEEDS) --render $(COMPARE_FLAGS)

# Which optimizer: Z-N, PSO, APSO, SPSO and CMA-ES at the paper's size on the paper's and the
# hardware problem, 10 paired seeds: runs/methods/report.md. Hours on a few cores: run it on a
# many-core host (or --backend mjx on a GPU). METHODS_FLAGS=--resume continues a killed one.
methods: $(STAMP)
	PYTHONUNBUFFERED=1 $(BIN)/python -m exojax.experiments.methods --out runs/methods \
	  --seeds 10 $(METHODS_FLAGS)

# MJX against the C engine at several batch sizes, and the paper-sized tune on each backend (on a
# machine without an accelerator: MJX at 30 and 256 only, the tune on the C engine only):
# runs/bench/results.json and throughput.png (GPU figures are kept in benchmarks/).
bench: $(STAMP)
	PYTHONUNBUFFERED=1 $(BIN)/python -m exojax.experiments.bench --out runs/bench $(BENCH_FLAGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) .jax_cache .pytest_cache .ruff_cache
