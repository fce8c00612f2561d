# The two entry points of the README. Both create .venv on first use (torch pinned first, so pip
# takes the CPU build instead of pulling a multi-GB CUDA build), then do their job.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
EXTRAS ?= dev,ray,bench,video,tune

.PHONY: run test test-fast guard index architecture lint bench clean-venv

# constraints.txt: the versions the bit-for-bit guard was recorded with (tests/test_reproduction.py)
$(STAMP): pyproject.toml Makefile constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e ".[$(EXTRAS)]"
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m mbpge.main

test: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks project
	$(PY) -m pytest -q

# every recorded case of the bit-for-bit guard (make test replays one case per algorithm)
guard: $(STAMP)
	MBPGE_GUARD=full $(PY) -m pytest -q tests/test_reproduction.py

# results/README.md from each study's header (tests/test_index.py checks it)
index: $(STAMP)
	$(PY) -m project.index

# docs/architecture.md's drawing, from the code (tests/test_architecture.py checks it)
architecture: $(STAMP)
	$(PY) -m project.architecture

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(PY) benchmarks/sim_speed.py

clean-venv:
	rm -rf $(VENV)
