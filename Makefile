# hybrid-wbc — `make demo` and `make test` are all a fresh machine needs.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install demo test lint bench bench-tests clean

install: $(STAMP)

# Reinstall only when the dependency description changes.
$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

demo: install
	MUJOCO_GL=egl $(VENV)/bin/hwbc demo

# Two pytest workers (pytest-xdist): the suite is CPU-bound simulation and this machine has 2 cores.
# loadgroup: the tests of one xdist_group (the Ray backend's, which share one Ray instance) stay on one worker.
test: install
	MUJOCO_GL=egl $(PY) -m pytest -n 2 --dist loadgroup

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(PY) benchmarks/controllers.py --robot go2

# The wall-clock bounds that `make test` deselects (marker `benchmark`).
bench-tests: install
	MUJOCO_GL=egl $(PY) -m pytest -m benchmark

clean:
	rm -rf $(VENV) build *.egg-info
