#!/usr/bin/env bash
# Whole-head registration, camreg against Open3D's FPFH + RANSAC + ICP, on the same simulated
# RGB-D captures (fused clouds, CT skins extracted from the synthesised CTs), in one sitting.
#   tools/bench_head_registration.sh [OUT_DIR] [VENV] [THREADS]
# Prints a Markdown table and keeps the JSON lines in OUT_DIR/results.jsonl. The peers come from
# PyPI (../shared/anchors/requirements.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-head}
venv=${2:-target/peers-venv}
threads=${3:-2}
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r ../shared/anchors/requirements.txt
fi
cargo build --release -q
camreg=./target/release/camreg
export RAYON_NUM_THREADS=$threads OMP_NUM_THREADS=$threads
mkdir -p "$out"
: > "$out/results.jsonl"
scenes=("supine:0:0" "supine:40:15" "prone:0:0" "prone:-35:-20"
        "left-lateral:0:0" "left-lateral:10:45" "right-lateral:0:0" "right-lateral:-10:-45")
for s in "${scenes[@]}"; do
  IFS=: read -r pos roll yaw <<< "$s"
  name="$pos${roll/#/_}${yaw/#/_}"
  d="$out/$name"
  if [ ! -f "$d/skin.ply" ]; then
    rm -rf "$d"
    $camreg simulate -q --rgbd --position "$pos" --roll-deg="$roll" --yaw-deg="$yaw" --out "$d/capture"
    $camreg reconstruct -q "$d/capture" --out "$d/cloud.ply"
    $camreg ct skin -q "$d/capture/ct.nii.gz" --out "$d/skin.ply"
  fi
  for m in mark global curvature; do
    $camreg register -q --cloud "$d/cloud.ply" --ct "$d/skin.ply" --position "$pos" --coarse $m \
      --out "$d/result-$m.json" --force > /dev/null || true
    python3 tools/score_head_registration.py --result "$d/result-$m.json" \
      --truth "$d/capture/truth.json" --targets "$d/capture/targets_ct.csv" --scene "$name" \
      >> "$out/results.jsonl"
  done
  "$venv/bin/python" tools/peer_head_registration.py --cloud "$d/cloud.ply" --skin "$d/skin.ply" \
    --truth "$d/capture/truth.json" --targets "$d/capture/targets_ct.csv" --scene "$name" \
    >> "$out/results.jsonl"
done
python3 - "$out/results.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
print('| scene | method | head pts | register s | CT prepare s | coarse TRE mm | fine TRE mm (max) | verdict |')
print('| --- | --- | --- | --- | --- | --- | --- | --- |')
for r in rows:
    who = r['lib'] + ' ' + r['method']
    pts = r.get('points_head', r.get('points_head_3mm'))
    print(f"| {r['scene']} | {who} | {pts} | {r['register_s']:.2f} | {r['ct_prepare_s']:.2f} | "
          f"{r['coarse_tre_mm']:.2f} | {r['fine_tre_mm']:.3f} ({r['fine_tre_max_mm']:.3f}) | {r.get('verdict', '')} |")
PY
