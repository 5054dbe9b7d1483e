#!/bin/sh
# mutmut's test command for `make mutate` (docs/testing.md, "Mutation testing").
#
#     sh bench/mutate_runner.sh MODULE ERRORS_FILE PYTEST_COMMAND...
#
# mutmut 2.5 counts a mutant as killed when its test command exits 1, and as survived
# on any other exit. Only pytest's exit 1 (tests ran and one failed) is a kill here: a
# mutant that breaks an import or the collection makes pytest exit 2-5, which says
# nothing about the tests. Such a mutant is appended to ERRORS_FILE (the exit code and
# its diff against mutmut's MODULE.bak) and exits 0, so mutmut lists it as survived
# (never a kill) and the recipe reports the count. Without MODULE.bak (mutmut's baseline
# run of the unmutated tree) pytest's own exit passes through: a broken baseline fails.
#
# mutmut's own timeout (10x the baseline) kills this shell, not the pytest under it, and
# then waits for pytest to close its terminal: a mutant that loops forever (advance_leg's
# `index = 1`) hung a run for good. So pytest gets its own bound, MUTATE_TIMEOUT_S
# (default 600 s, above any baseline of `make mutate`'s test sets times 10 here); after
# it, `timeout` exits 124 and the mutant is logged as an error.
module=$1
errors=$2
shift 2
timeout -k 10 "${MUTATE_TIMEOUT_S:-600}" "$@"
rc=$?
if [ "$rc" -le 1 ] || [ ! -f "$module.bak" ]; then
  exit "$rc"
fi
{
  echo "=== pytest exit $rc (an error, not a kill)"
  diff -u "$module.bak" "$module"
} >>"$errors"
exit 0
