# compass_dmoc -- `make test` and `make reproduce` set everything up from a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
EXTRAS ?= ros,colcon,dask,test
OUT    ?= results
LINT   := $(wildcard compass_dmoc tests bench examples ros2_node)

.PHONY: all test reproduce bench lint install clean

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

# ROS traffic stays on loopback, and each run gets its own DDS domain so that two runs
# on one machine cannot cross-talk.
test: lint
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( $$$$ % 200 + 10 ))} \
		$(VENV)/bin/pytest -q

reproduce: $(STAMP)
	$(VENV)/bin/compass-dmoc reproduce --out $(OUT)

# Benchmarks need IPOPT for cyipopt (Debian's coinor-libipopt-dev) and CasADi.
bench: $(STAMP)
	@command -v pkg-config >/dev/null && pkg-config --exists ipopt || \
		( (apt-get update -qq && apt-get install -y -qq coinor-libipopt-dev pkg-config) >/dev/null )
	$(PY) -m pip install --quiet -e ".[bench]" cyipopt
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV) results .mypy_cache .ruff_cache .pytest_cache
