# Two entry points a new user needs (see README): `make run` and `make test`.
PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv run test lint clean bench

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found (need Python >= 3.11; set PY=...)"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	# MAVProxy, the real ground station of tests/test_gcs.py; --no-deps because its
	# declared GUI/map dependencies (opencv, vtk: ~220 MB) are not needed headless.
	$(BIN)/python -m pip install -q --no-deps 'mavproxy==1.8.75'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the thesis waypoint mission as a SIL pair, metrics, report and .rrd.
run: $(STAMP)
	$(BIN)/auvlog demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache
