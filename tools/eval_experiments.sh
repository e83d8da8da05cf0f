#!/usr/bin/env bash
# The experiments of seeds 002 and 003 through `camreg eval`, each into its own folder with
# JSON, CSV and an HTML report (index.html):
#   tools/eval_experiments.sh [OUT_DIR] [--quick]
# --quick runs them small (a few minutes); the full set is 002's sizes (8 placements, 100 mark
# variations per position, 8…28 views × 3 captures, the stereo's completeness over 80 views ×
# 10 subsets) and takes about 35 minutes on 2 cores (the completeness about 5 of them: 80 views
# × 3 subsets per size took 2 min 17 s in release).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/eval}
quick=${2:-}
cargo build --release -q
camreg=./target/release/camreg
if [ "$quick" = "--quick" ]; then
  $camreg eval positions --untilted --methods mark,global --out "$out/positions" --force
  $camreg eval stability --runs 10 --out "$out/stability" --force
  $camreg eval images --views 8,16,24 --repeats 2 --out "$out/images" --force
  $camreg eval representation --levels 0,1,5 --out "$out/representation" --force
  $camreg eval completeness --of 40 --views 8,16,24 --repeats 2 --out "$out/completeness" --force
else
  $camreg eval positions --methods mark,global,curvature --out "$out/positions" --force
  $camreg eval stability --runs 100 --out "$out/stability" --force
  $camreg eval images --views 8,12,16,20,24,28 --repeats 3 --out "$out/images" --force
  $camreg eval representation --levels 0,1,2,5 --out "$out/representation" --force
  $camreg eval completeness --of 80 --views 8,12,16,20,24,28 --repeats 10 --out "$out/completeness" --force
fi
echo "reports: $out/{positions,stability,images,representation,completeness}/index.html"
