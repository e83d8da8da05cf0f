#!/usr/bin/env bash
# Side-by-side timing of camreg against Open3D and small_gicp on one synthetic head case, in one
# sitting (the machines drift, so only ratios taken back to back mean anything).
#   tools/bench_side_by_side.sh [CASE_DIR] [VENV]
# Needs ../shared/anchors (bench_peers.py) beside the repository; the peers come from PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
case_dir=${1:-target/bench-case}
venv=${2:-target/peers-venv}
anchors=../shared/anchors
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r "$anchors/requirements.txt"
fi
cargo build --release -q
[ -f "$case_dir/transform.json" ] || ./target/release/camreg bench-case --out "$case_dir" -q
cargo bench -q --bench peer_case -- --case "$case_dir" > "$case_dir/camreg.jsonl"
"$venv/bin/python" "$anchors/bench_peers.py" --case "$case_dir" \
  --only 'voxel_down_sample\[target,1|voxelgrid_sampling\[target,1|estimate_normals\[target|estimate_normals_covariances\[target|segment_plane|o3d.icp.p2l.conv|init' \
  > "$case_dir/peers.jsonl"
python3 tools/bench_table.py "$case_dir/camreg.jsonl" "$case_dir/peers.jsonl"
