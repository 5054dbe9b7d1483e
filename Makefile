# Two entry points a new user needs (see README): `make run` and `make test`.
PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv run test test-fast lint clean bench reliability-doc viewer-deps

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found (need Python >= 3.11; set PY=...)"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e '.[test]'
	# MAVProxy, the real ground station of tests/test_gcs.py; --no-deps because its
	# declared GUI/map dependencies (opencv, vtk: ~220 MB) are not needed headless.
	$(BIN)/python -m pip install -q --no-deps 'mavproxy==1.8.75'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the thesis waypoint mission as a SIL pair, metrics, report and .rrd.
run: $(STAMP)
	$(BIN)/auvlog demo

test: $(STAMP) viewer-deps
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadscope --no-loadscope-reorder

# The native Rerun viewer of tests/test_rerun_spawn.py needs a virtual display and Mesa's
# Vulkan software driver: installed where this runs as root with apt (a fresh CI machine);
# elsewhere that test skips and says why.
viewer-deps:
	@if ! command -v Xvfb >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get update -qq && apt-get install -y -qq xvfb mesa-vulkan-drivers >/dev/null \
	  || echo "viewer-deps: apt-get failed; tests/test_rerun_spawn.py will skip, saying why"; fi

# The unit tests only: every test not marked e2e (no SIL processes), in about a minute.
test-fast: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not e2e"

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache

# docs/reliability.md from the numbers the reliability tests measure
reliability-doc: $(STAMP)
	rm -f .reliability.jsonl
	AUVLOG_RECORD=$(CURDIR)/.reliability.jsonl $(BIN)/python -m pytest -q \
	  tests/test_reliability.py tests/test_sil.py -k "reliability or kill or loss or fuzz or attacker or restarted"
	AUVLOG_RECORD=$(CURDIR)/.reliability.jsonl $(BIN)/python -m pytest -q tests/test_failsafe.py tests/test_hostile_inputs.py
	$(BIN)/python bench/bench_kill.py --kills 10 --record .reliability.jsonl
	$(BIN)/python bench/reliability_doc.py .reliability.jsonl > docs/reliability.md
	rm -f .reliability.jsonl
