# make run   - set up .venv if missing and run the main job
# make test  - set up .venv (with test extras) if missing and run the test suite
# make bench - tracker speed benchmark (JSON under runs/)
# make test-floors - a second venv, .venv-floors, with every dependency at pyproject.toml's lower
#              bound (.ci/floor_constraints.py writes the pins), and the fast tests on it
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: venv run test test-fast test-floors bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml constraints.txt
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet -c constraints.txt torch==2.13.0
	$(PIP) install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/statrack fly --sim --scenario demo --tracker demo --seconds 120 --report runs/demo/report.json \
		--record runs/demo/flight.mcap --video runs/demo/overlay.mp4 --plot runs/demo/flight.png

# Two workers (pytest-xdist): much of the suite waits on simulators and subprocesses, and two
# workers overlap those waits; the few tests that time a wall-clock reaction (marker `realtime`)
# run alone afterwards. TEST_WORKERS=1 runs the suite in one process.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m "not realtime" --durations=20
	$(PY) -m pytest -q -m realtime

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# The floors venv is made anew whenever pyproject.toml changes, so nothing newer is left in it.
FLOORS := .venv-floors
FLOORS_STAMP := $(FLOORS)/.installed
# Left out of its run: torch-only training and compute-path tests (the same torch 2.13.0 as in
# .venv, where `make test` runs them); kept: every test that reaches the other dependencies, and
# the MAVSDK flights (marked slow), the only tests of the mavsdk package.
FLOORS_SKIP := test_weight_averaging test_training_validation test_int8_path test_grid_training test_fast_path
FLOORS_MAVSDK := tests/test_sim_mavsdk.py "tests/test_fly_sim.py::test_truth_tracker_follows_through_mavsdk"

$(FLOORS_STAMP): pyproject.toml .ci/floor_constraints.py
	rm -rf $(FLOORS)
	$(PYTHON) -m venv $(FLOORS)
	$(FLOORS)/bin/pip install --quiet --upgrade pip
	$(FLOORS)/bin/python .ci/floor_constraints.py > $(FLOORS)/constraints-floors.txt
	$(FLOORS)/bin/pip install --quiet -c $(FLOORS)/constraints-floors.txt torch==2.13.0
	$(FLOORS)/bin/pip install --quiet -c $(FLOORS)/constraints-floors.txt -e '.[test]'
	touch $(FLOORS_STAMP)

test-floors: $(FLOORS_STAMP)
	$(FLOORS)/bin/python -m pytest -q -m "not slow" $(foreach t,$(FLOORS_SKIP),--ignore=tests/$(t).py)
	$(FLOORS)/bin/python -m pytest -q $(FLOORS_MAVSDK)

bench: $(STAMP)
	$(PY) benchmarks/bench_tracker.py --json runs/bench_tracker.json

clean:
	rm -rf $(VENV) $(FLOORS) runs build *.egg-info
