#!/usr/bin/env python3
"""OpenCV's CharucoDetector on the tutorial ChArUco photos, as the reference the tests compare
camreg's `calibrate detect` with (tests/data/opencv_charuco_detections.json): per image the
corner ids and pixels, the marker ids and marker corners, in the layout `camreg calibrate
detect` writes. With --time, also OpenCV's median time per image (for BENCHMARKS.md).

Usage: python3 tools/opencv_charuco_reference.py SHARED_DATA_DIR OUT.json [--time]
Needs opencv-python-headless (PyPI). Board: 5 x 7 squares, 40 mm / 20 mm, DICT_6X6_250.
"""
import json
import statistics
import sys
import time

import cv2

data, out = sys.argv[1], sys.argv[2]
dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, dictionary)
detector = cv2.aruco.CharucoDetector(board)
images = []
for name in ["choriginal.jpg", "chocclusion.jpg"]:
    grey = cv2.imread(f"{data}/opencv-charuco/{name}", cv2.IMREAD_GRAYSCALE)
    cc, ci, mc, mi = detector.detectBoard(grey)
    corners = [] if ci is None else [
        {"id": int(i), "x": float(c.ravel()[0]), "y": float(c.ravel()[1])}
        for c, i in zip(cc, ci.ravel())
    ]
    markers = [] if mi is None else [
        {"id": int(i), "corners": c.reshape(4, 2).tolist()} for c, i in zip(mc, mi.ravel())
    ]
    entry = {
        "path": name,
        "corners": sorted(corners, key=lambda c: c["id"]),
        "markers": sorted(m["id"] for m in markers),
        "marker_corners": sorted(markers, key=lambda m: m["id"]),
    }
    if "--time" in sys.argv:
        ts = []
        for _ in range(21):
            t0 = time.perf_counter()
            detector.detectBoard(grey)
            ts.append(time.perf_counter() - t0)
        entry["median_ms"] = 1000 * statistics.median(ts)
    images.append(entry)
    print(name, len(corners), "corners", entry["markers"], entry.get("median_ms", ""))
json.dump({"written_by": f"OpenCV {cv2.__version__} CharucoDetector (defaults)", "images": images},
          open(out, "w"), indent=1)
