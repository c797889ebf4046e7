# Two commands on a fresh machine: `make demo` and `make test`. Everything else is optional.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
EXTRAS ?= test,hw

.PHONY: demo test bench study-bullet study-bullet-sensitivity study-search clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

# The paper's replication study in the kinematic simulator: tables on the terminal, CSVs and figures in out/paper.
demo: $(STAMP)
	$(VENV)/bin/gazefg study studies/paper.toml --out out/paper --overwrite

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) bench/decision.py --json out/bench/decision.json
	$(PY) bench/estimators.py --json out/bench/estimators.json
	$(PY) bench/bullet.py --json out/bench/bullet.json
	$(PY) bench/perception.py --json out/bench/perception.json
	$(PY) bench/robot_loop.py --json out/bench/robot_loop.json

# The replication in the pybullet world (rendered cameras, real marker detection): 8-18 min on two
# shared cores. Tables, CSVs and figures in out/paper-bullet, plus the detector table and an image strip.
study-bullet: $(STAMP)
	$(VENV)/bin/gazefg study studies/paper-bullet.toml --out out/paper-bullet --overwrite
	$(PY) studies/paper_bullet.py out/paper-bullet

# What separates the bullet study from the kinematic one: the detector's range (0.20 m codes) and
# the odometry (the commanded control, as in the kinematic world); prior-off only, ~3 min each.
study-bullet-sensitivity: $(STAMP)
	$(VENV)/bin/gazefg study studies/paper-bullet-small-markers.toml --out out/paper-bullet-small-markers --overwrite
	$(VENV)/bin/gazefg study studies/paper-bullet-commanded-odometry.toml --out out/paper-bullet-commanded-odometry --overwrite

# Search-aware gaze (docs/search.md): the joint particle belief with the full MI and the search-aware
# navigation against random gaze, and the paper's method on the same seed; about 1 h of CPU.
study-search: $(STAMP)
	$(VENV)/bin/gazefg study studies/search.toml --out out/search --overwrite
	$(VENV)/bin/gazefg study studies/search-baseline.toml --out out/search-baseline --overwrite
	$(PY) studies/search.py out/search out/search-baseline
	$(VENV)/bin/gazefg study studies/search-beyond.toml --out out/search-beyond --overwrite
	$(PY) studies/search.py out/search-beyond out/search-baseline

clean:
	rm -rf $(VENV) out build *.egg-info
