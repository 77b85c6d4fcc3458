# One command each: `make demo` runs the synthetic demo (track.py --demo --keep-viewer), `make test` all the
# tests, `make test-fast` all but the slow ones (servers, browsers, whole runs: seconds each), `make sample` a
# short recording folder of the synthetic scene to try the commands on (sample/), `make lint` runs ruff
# (check and format --check) and mypy (CI runs it before the tests).
# All create a local virtual environment in .venv; each installs only what it needs: handpin for the demo
# and the sample, plus the test tools for the tests, plus ruff and mypy for lint (one stamp file each; mypy
# checks the tests' optional packages too, so lint installs them).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
SAMPLE ?= sample

.PHONY: demo sample test test-fast lint install clean

$(VENV)/.runtime: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.test: $(VENV)/.runtime
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

$(VENV)/.lint: $(VENV)/.test
	$(PY) -m pip install --quiet -e '.[lint]'
	touch $@

install: $(VENV)/.runtime

demo: $(VENV)/.runtime
	$(PY) scripts/track.py --demo --keep-viewer

sample: $(VENV)/.runtime
	$(PY) scripts/render_scene.py --sample $(SAMPLE)

test: $(VENV)/.test
	$(PY) -m pytest -q

test-fast: $(VENV)/.test
	$(PY) -m pytest -q -m "not slow"

lint: $(VENV)/.lint
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) out $(SAMPLE) .pytest_cache
