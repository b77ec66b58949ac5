# compass_dmoc -- `make test` and `make reproduce` set everything up from a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
EXTRAS ?= ros,colcon,dask,test,docs
OUT    ?= results
DOCS   ?= docs/_build/html
LINT   := $(wildcard compass_dmoc tests bench examples ros2_node scripts)

.PHONY: all test docs reproduce bench lint install clean

all: test

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# Reinstall whenever the project's dependencies change.
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check $(LINT)
	$(VENV)/bin/ruff format --check $(LINT)
	$(VENV)/bin/mypy compass_dmoc
	$(VENV)/bin/lint-imports

# The API reference from the docstrings and the pages of docs/ (open $(DOCS)/index.html).
docs: $(STAMP)
	$(VENV)/bin/sphinx-build -q -b html docs $(DOCS)

# The docs are rebuilt from scratch with warnings as errors, so that a broken docstring
# fails. ROS traffic stays on loopback, and each run gets its own DDS domain so that two
# runs on one machine cannot cross-talk (tests/conftest.py gives each pytest-xdist worker
# its own domain after this one). One worker per core; a test file stays on one worker, so
# its module-scoped fixtures (expensive solves) are computed once.
test: lint
	$(VENV)/bin/sphinx-build -q -E -W --keep-going -b html docs $(DOCS)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 200 + 10 ))} \
		$(VENV)/bin/pytest -q -n auto --dist loadfile

reproduce: $(STAMP)
	$(VENV)/bin/compass-dmoc reproduce --out $(OUT)

# Benchmarks compare with IPOPT: cyipopt builds against Debian's coinor-libipopt-dev.
# bench/gait_solvers.py's default grid (18 cases) took 13 min on 2 cores under a load of ~1-6,
# most of it our SQP (at N = 96 five of its six solves stop at the 60 s CPU limit);
# `make bench GAIT_BENCH=--quick` runs N = 24 at one step-length floor (~10 s).
BENCH_DEBS := coinor-libipopt-dev liblapack-dev libblas-dev pkg-config
GAIT_BENCH ?=
bench: $(STAMP)
	@dpkg -s $(BENCH_DEBS) >/dev/null 2>&1 || \
		( apt-get update -qq && apt-get install -y -qq $(BENCH_DEBS) >/dev/null )
	$(PY) -m pip install --quiet -e ".[$(EXTRAS),bench]"
	$(PY) bench/dmoc_solvers.py --out bench/results
	$(PY) bench/node_sampling.py --out bench/results
	$(PY) bench/gait_solvers.py --out bench/results $(GAIT_BENCH)

clean:
	rm -rf $(VENV) results docs/_build .mypy_cache .ruff_cache .pytest_cache
