# Two entry points a new user needs (see README): `make run` and `make test`.
PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv run test test-fast lint clean bench reliability-doc viewer-deps mutate

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found (need Python >= 3.11; set PY=...)"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e '.[test]'
	# MAVProxy, the real ground station of tests/test_gcs.py; --no-deps because its
	# declared GUI/map dependencies (opencv, vtk: ~220 MB) are not needed headless.
	$(BIN)/python -m pip install -q --no-deps 'mavproxy==1.8.75'
	# The protobuf generator of auvlog/proto/regen.sh, so tests/test_mcap_schemas.py checks
	# the committed auvlog_pb2.py instead of skipping; --no-deps: its protobuf<6 pin would
	# downgrade the runtime (the generated code is the same for every runtime >= 5.27.2).
	$(BIN)/python -m pip install -q --no-deps 'grpcio-tools==1.66.2'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the thesis waypoint mission as a SIL pair, metrics, report and .rrd.
run: $(STAMP)
	$(BIN)/auvlog demo

test: $(STAMP) viewer-deps
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 3 --dist loadscope --no-loadscope-reorder

# The native Rerun viewer of tests/test_rerun_spawn.py needs a virtual display and Mesa's
# Vulkan software driver, the web viewer of tests/test_viewer_browser.py Debian's chromium
# (driven by Playwright's Python package, in the test extra; no `playwright install`):
# installed where this runs as root with apt (a fresh CI machine; the browser test takes
# 15-30 s); elsewhere those tests skip and say why.
viewer-deps:
	@if { ! command -v Xvfb >/dev/null || [ ! -x /usr/bin/chromium ]; } && [ "$$(id -u)" = 0 ] \
	  && command -v apt-get >/dev/null; then \
	  apt-get update -qq && apt-get install -y -qq xvfb mesa-vulkan-drivers chromium >/dev/null \
	  || echo "viewer-deps: apt-get failed; tests/test_rerun_spawn.py and" \
	    "tests/test_viewer_browser.py will skip, saying why"; fi

# The unit tests only: every test not marked e2e (no SIL processes), in about a minute.
test-fast: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not e2e"

# Mutation testing (docs/testing.md): a benchmark of the tests, not a CI gate (slow: one
# pytest run per mutant). Each module is mutated in place and checked with the fast tests
# that guard it; `$(BIN)/mutmut results` lists the survivors, `$(BIN)/mutmut show N` one.
# Needs a clean checkout of the module (mutmut restores it; do not edit meanwhile).
# MUTATE=smc runs one module; LINES=124-299 (with one module) only those of its lines.
# Only pytest's exit 1 (a test failed) counts as a kill: bench/mutate_runner.sh logs a
# mutant that makes pytest exit otherwise (2: collection error, 4: conftest import error)
# to mutate-<name>-errors.txt with its diff, mutmut lists it as survived, and the recipe
# prints the count: an import breakage is reported, neither a kill nor hidden.
# The observer line leaves out the two slowest tests (19 of its 28 s per mutant).
PYTEST_MUT = $(BIN)/python -m pytest -x -q -p no:cacheprovider -m 'not e2e'
MUT_smc = sim/control/smc.py|tests/test_smc.py -k 'not 50_random and not each_coefficient and not scipy'
MUT_guidance = sim/control/guidance.py|tests/test_guidance.py -k 'not mission_reaches and not rectangle'
MUT_observer = sim/control/observer.py|tests/test_observer.py tests/test_observer_design.py -k 'not fig4_18 and not campaign_of_50'
MUT_model = sim/vehicles/model.py|tests/test_model.py
MUT_wire = sim/wire.py|tests/test_wire_rounding.py tests/test_codec.py
MUT_rxcheck = auvlog/rxcheck.py|tests/test_rxcheck.py tests/test_steprx.py tests/test_link.py
MUT_record = auvlog/record.py|tests/test_record.py tests/test_frozen.py
MUT_metrics = replay/metrics/signals.py|tests/test_metrics.py tests/test_accumulate.py
MUT_panels = replay/panels.py|tests/test_rerun_values.py
MUT_heading = replay/metrics/heading.py|tests/test_metrics.py tests/test_accumulate.py
MUT_accumulate = replay/metrics/accumulate.py|tests/test_accumulate.py tests/test_metrics.py
MUTATE ?= smc guidance observer model wire rxcheck record metrics panels heading accumulate
mutate: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[mutate]'
	@for m in $(MUTATE); do \
	  spec="$$(make -s -f $(firstword $(MAKEFILE_LIST)) mut-spec-$$m)"; \
	  path="$${spec%%|*}"; tests="$${spec#*|}"; \
	  echo "=== mutate $$m: $$path ($$tests)"; \
	  rm -f .mutmut-cache .coverage "mutate-$$m-errors.txt"; cov=; \
	  if [ -n "$(LINES)" ]; then $(BIN)/python bench/mutate_lines.py "$$path" "$(LINES)" \
	    && cov=--use-coverage; fi; \
	  $(BIN)/mutmut run --paths-to-mutate "$$path" --no-progress $$cov \
	    --runner "sh bench/mutate_runner.sh $$path mutate-$$m-errors.txt $(PYTEST_MUT) $$tests" \
	    >/dev/null; \
	  $(BIN)/mutmut results | tee "mutate-$$m.txt"; \
	  n=$$(grep -c '^=== pytest exit' "mutate-$$m-errors.txt" 2>/dev/null); \
	  echo "errors (pytest exit not 0 or 1; listed as survived above, not killed):" \
	    "$${n:-0}$${n:+, in mutate-$$m-errors.txt}" | tee -a "mutate-$$m.txt"; \
	done

mut-spec-%:
	@echo "$(MUT_$*)"

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache

# docs/reliability.md from the numbers the reliability tests measure
reliability-doc: $(STAMP)
	rm -f .reliability.jsonl
	AUVLOG_RECORD=$(CURDIR)/.reliability.jsonl $(BIN)/python -m pytest -q \
	  tests/test_reliability.py tests/test_sil.py -k "reliability or kill or loss or fuzz or attacker or restarted"
	AUVLOG_RECORD=$(CURDIR)/.reliability.jsonl $(BIN)/python -m pytest -q tests/test_failsafe.py tests/test_hostile_inputs.py tests/test_input_files.py
	AUVLOG_RECORD=$(CURDIR)/.reliability.jsonl $(BIN)/python -m pytest -q tests/test_health.py -k hung
	$(BIN)/python bench/bench_kill.py --kills 10 --record .reliability.jsonl
	$(BIN)/python bench/bench_gcs_flood.py --record .reliability.jsonl
	$(BIN)/python bench/reliability_doc.py .reliability.jsonl > docs/reliability.md
	rm -f .reliability.jsonl
