#!/usr/bin/env bash
# The full-size experiments whose short case the default suite runs: each is an `#[ignore]`d
# test in tests/it whose reason starts "full size" (BENCHMARKS.md, "CI and the test suite"). Runs them one
# after another with their output and each one's wall time; extra arguments go to the test
# harness (e.g. `--test-threads 1`).
#   tools/long_tests.sh [harness args…]
# The fuzzing's long run is tools/fuzz.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --locked --test it --no-run
# the ignored tests whose reason says they are the full size of a default test
mapfile -t tests < <(grep -rh -A1 '#\[ignore = "full size' tests/it |
  sed -n 's/.*fn \([a-z0-9_]*\)(.*/\1/p')
[ "${#tests[@]}" -gt 0 ] || { echo "no full-size tests found under tests/it" >&2; exit 1; }
status=0
for t in "${tests[@]}"; do
  start=$(date +%s)
  if cargo test --locked --test it -- --ignored --exact --nocapture "$@" "$(
    cargo test --locked --test it -- --ignored --list 2>/dev/null | sed -n "s/^\(.*::$t\): test$/\1/p")"; then
    echo "== $t: ok in $(( $(date +%s) - start )) s"
  else
    echo "== $t: FAILED after $(( $(date +%s) - start )) s"
    status=1
  fi
done
exit $status
