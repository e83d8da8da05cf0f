#!/usr/bin/env bash
# The long fuzzing run of issue 16: 10^6 mutated inputs per reader (about 20-40 min on 2 cores),
# its table written to FUZZING.md's "Latest run" section. CI runs the same harness with 1500.
#   tools/fuzz.sh [inputs-per-target] [seed]
set -euo pipefail
cd "$(dirname "$0")/.."
n="${1:-1000000}"
seed="${2:-1}"
out="$(mktemp)"
commit="$(git rev-parse --short HEAD)"
CAMREG_FUZZ_INPUTS="$n" CAMREG_FUZZ_SEED="$seed" CAMREG_FUZZ_REPORT="$out" \
  cargo test --test fuzz -- --nocapture
{
  sed '/^## Latest run/q' FUZZING.md
  echo
  echo "$(date -u +%Y-%m-%d), \`tools/fuzz.sh $n $seed\`, $(nproc) cores, commit $commit."
  echo
  cat "$out"
} > FUZZING.md.new
mv FUZZING.md.new FUZZING.md
echo "FUZZING.md updated"
