#!/usr/bin/env bash
# Board detection side by side in one sitting (BENCHMARKS.md, issue 17): OpenCV 5.1's
# findChessboardCorners + cornerSubPix on the 13 sample photos (left*.jpg, 2 threads) and its
# CharucoDetector.detectBoard on choriginal.jpg / chocclusion.jpg, then camreg's criterion
# figures for the same images (`cargo bench --bench calibration -- detect`).
#
#   PYTHON=venv/bin/python tools/detect_timing.sh [SHARED_DATA_DIR]   (opencv-python-headless)
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-python3}
data=${1:-../shared/data}
echo "== OpenCV"
"$py" tools/opencv_calib_timing.py "$data" | grep -E '"opencv"|detect_13'
"$py" tools/opencv_charuco_reference.py "$data" "$(mktemp)" --time
echo "== camreg"
cargo bench --bench calibration -- detect 2>&1 | grep -E '^calibration/detect|time:'
