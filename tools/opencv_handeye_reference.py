#!/usr/bin/env python3
"""OpenCV's calibrateCamera + calibrateHandEye on a RWHE-Calib data set, as the reference the
tests compare camreg with (tests/data/opencv_handeye_<name>.json).

Usage: python3 tools/opencv_handeye_reference.py DATASET_DIR COLS ROWS SQUARE_MM OUT.json
Needs opencv-python-headless and numpy (PyPI). Corners: findChessboardCornersSB; robot poses:
RobotPosesVec.txt (row-major T_base_flange, metres, converted to mm).
"""
import glob
import json
import sys

import cv2
import numpy as np

ds, cols, rows, sq, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
files = sorted(glob.glob(ds + '/images/im_*.png'))
objp = np.zeros((cols * rows, 3), np.float32)
objp[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * sq
O, I = [], []
for f in files:
    g = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
    ok, c = cv2.findChessboardCornersSB(g, (cols, rows))
    assert ok, f
    O.append(objp)
    I.append(c)
rms, K, d, r, t = cv2.calibrateCamera(O, I, g.shape[::-1], None, None)
P = np.loadtxt(ds + '/RobotPosesVec.txt').reshape(-1, 4, 4)
Rg = [p[:3, :3] for p in P]
tg = [p[:3, 3] * 1000.0 for p in P]
Rt = [cv2.Rodrigues(x)[0] for x in r]
tt = [x.ravel() for x in t]
res = {'opencv': cv2.__version__, 'dataset': ds.rstrip('/').split('/')[-1], 'rms_px': rms,
       'fx': K[0, 0], 'fy': K[1, 1], 'cx': K[0, 2], 'cy': K[1, 2], 'dist': d.ravel().tolist(), 'methods': {}}
for name, m in [('tsai', cv2.CALIB_HAND_EYE_TSAI), ('park', cv2.CALIB_HAND_EYE_PARK),
                ('horaud', cv2.CALIB_HAND_EYE_HORAUD), ('andreff', cv2.CALIB_HAND_EYE_ANDREFF),
                ('daniilidis', cv2.CALIB_HAND_EYE_DANIILIDIS)]:
    R, tv = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=m)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tv.ravel()
    res['methods'][name] = {'T_flange_cam': T.tolist()}
json.dump(res, open(out, 'w'), indent=1)
print(json.dumps({k: v for k, v in res.items() if k != 'methods'}))
