# make run   - set up .venv if missing and run the main job
# make test  - set up .venv (with test extras) if missing and run the test suite
# make bench - tracker speed benchmark (JSON under runs/)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: venv run test test-fast bench clean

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

test: $(STAMP)
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(PY) benchmarks/bench_tracker.py --json runs/bench_tracker.json

clean:
	rm -rf $(VENV) runs build *.egg-info
