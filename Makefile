# The two commands of the README: `make demo` and `make test`. Both create the
# virtual environment and install the pinned dependencies first.
VENV      ?= .venv
PYTHON    ?= python3
BIN       := $(VENV)/bin
STAMP     := $(VENV)/.installed-stamp
NATIVE    := $(wildcard native/*.cpp native/*.hpp) native/CMakeLists.txt
# What the compiled numerics are built with (pinned in constraints.txt); installed first so
# that the package builds in the venv itself (no second copy of pin in an isolated build env);
# wheel: the venv's setuptools needs it to build the sdist-only pins (empy) without isolation.
BUILD_DEPS := wheel scikit-build-core nanobind pin cmeel-eigen cmeel-urdfdom-headers cmake ninja
SCENARIO  ?= config/scenarios/collision_reaction.yaml
DEMO_BAG  ?= bags/demo_collision_reaction
# Foxglove's TypeScript decoders for tests/test_bag_compat.py (Node optional: the test skips).
TS_DECODERS := tests/ts_decoders
TS_STAMP  := $(TS_DECODERS)/node_modules/.package-lock.json

# DDS must never leave loopback (nodes also default to it; this covers everything else).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: demo test install bench clean

install: $(STAMP) $(TS_STAMP)

$(STAMP): pyproject.toml constraints.txt $(NATIVE)
	@command -v c++ >/dev/null 2>&1 || { echo "make: no C++ compiler (c++) found: install Debian's build-essential (apt install build-essential)" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==26.3
	$(BIN)/python -m pip install --quiet -c constraints.txt $(BUILD_DEPS)
	@echo "building the compiled numerics (native/, a few minutes the first time) ..."
	$(BIN)/python -m pip install --quiet --no-build-isolation -c constraints.txt -e '.[test]'
	touch $@

$(TS_STAMP): $(TS_DECODERS)/package-lock.json
	@if command -v npm >/dev/null 2>&1; then npm ci --prefix $(TS_DECODERS) --silent --no-audit --no-fund; \
	else echo "make: no npm: the Foxglove TypeScript decoder test will be skipped"; fi

demo: $(STAMP)
	@echo "make demo: the paper's collision-handling scenario through the whole graph"
	rm -rf $(DEMO_BAG) $(DEMO_BAG)_analysis
	$(BIN)/freeflyer launch $(SCENARIO) --bag $(DEMO_BAG)
	$(BIN)/freeflyer analyze $(DEMO_BAG) --out $(DEMO_BAG)_analysis
	@echo "report: $(DEMO_BAG)_analysis/report.md"

# Two pytest workers (pytest-xdist), a test file per worker at a time: the module fixtures
# (a launched run) are made once, each worker claims a ROS domain of its own (conftest.py).
PYTEST_JOBS ?= 2

test: $(STAMP) $(TS_STAMP)
	$(BIN)/python -m pytest -n $(PYTEST_JOBS) --dist loadfile $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python bench/plant.py

clean:
	rm -rf $(VENV) .pytest_cache build
