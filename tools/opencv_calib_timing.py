#!/usr/bin/env python3
"""OpenCV's timings on the calibration data, to set beside camreg's in BENCHMARKS.md:
findChessboardCorners + cornerSubPix per image and calibrateCamera on the 13 OpenCV sample
images (9x6, 25 mm), calibrateHandEye (five methods) on kuka_2's 28 views. Median of 5 runs.

Usage: python3 tools/opencv_calib_timing.py SHARED_DATA_DIR   (needs opencv-python-headless)
"""
import glob
import json
import statistics
import sys
import time

import cv2
import numpy as np


def median_time(fn, runs=5):
    fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


data = sys.argv[1]
cv2.setNumThreads(2)
files = sorted(glob.glob(data + '/opencv-chessboard/left*.jpg'))
grays = [cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]
crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def detect_all():
    out = []
    for g in grays:
        ok, c = cv2.findChessboardCorners(g, (9, 6))
        if ok:
            out.append(cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit))
    return out


corners = detect_all()
objp = np.zeros((54, 3), np.float32)
objp[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 25.0
obj = [objp] * len(corners)
rec = {'opencv': cv2.__version__, 'threads': 2,
       'detect_13_vga_s': median_time(detect_all),
       'calibrateCamera_13_vga_s': median_time(lambda: cv2.calibrateCamera(obj, corners, (640, 480), None, None))}
rms, K, d, r, t = cv2.calibrateCamera(obj, corners, (640, 480), None, None)
rec['calibrateCamera_rms_px'] = rms

kfiles = sorted(glob.glob(data + '/handeye-kuka2-real/images/im_*.png'))
kobj = np.zeros((24 * 17, 3), np.float32)
kobj[:, :2] = np.mgrid[0:24, 0:17].T.reshape(-1, 2) * 15.0
kc = [cv2.findChessboardCornersSB(cv2.imread(f, cv2.IMREAD_GRAYSCALE), (24, 17))[1] for f in kfiles]
_, K, d, r, t = cv2.calibrateCamera([kobj] * len(kc), kc, (1920, 1200), None, None)
P = np.loadtxt(data + '/handeye-kuka2-real/RobotPosesVec.txt').reshape(-1, 4, 4)
Rg, tg = [p[:3, :3] for p in P], [p[:3, 3] * 1000.0 for p in P]
Rt, tt = [cv2.Rodrigues(x)[0] for x in r], [x.ravel() for x in t]
for name, m in [('TSAI', cv2.CALIB_HAND_EYE_TSAI), ('PARK', cv2.CALIB_HAND_EYE_PARK),
                ('HORAUD', cv2.CALIB_HAND_EYE_HORAUD), ('ANDREFF', cv2.CALIB_HAND_EYE_ANDREFF),
                ('DANIILIDIS', cv2.CALIB_HAND_EYE_DANIILIDIS)]:
    rec[f'calibrateHandEye_{name}_28_views_s'] = median_time(lambda: cv2.calibrateHandEye(Rg, tg, Rt, tt, method=m))
print(json.dumps(rec, indent=1))
