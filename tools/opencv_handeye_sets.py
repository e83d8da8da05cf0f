#!/usr/bin/env python3
"""OpenCV's calibrateHandEye on camreg's own synthetic hand-eye sets, so the accuracy test
compares both on the very same data (tests/data/opencv_handeye_synthetic.json).

  CAMREG_WRITE_SETS=target/handeye_sets.json cargo test --release --test it -- --ignored calibration::write_synthetic
  python3 tools/opencv_handeye_sets.py target/handeye_sets.json tests/data/opencv_handeye_synthetic.json
"""
import json
import statistics
import sys

import cv2
import numpy as np

sets = json.load(open(sys.argv[1]))
methods = {'tsai': cv2.CALIB_HAND_EYE_TSAI, 'park': cv2.CALIB_HAND_EYE_PARK,
           'horaud': cv2.CALIB_HAND_EYE_HORAUD, 'andreff': cv2.CALIB_HAND_EYE_ANDREFF,
           'daniilidis': cv2.CALIB_HAND_EYE_DANIILIDIS}
out = {'opencv': cv2.__version__, 'sets': len(sets), 'methods': {}}
for name, m in methods.items():
    rot, tra = [], []
    for s in sets:
        F = [np.array(t) for t in s['T_base_flange']]
        C = [np.array(t) for t in s['T_cam_target']]
        R, t = cv2.calibrateHandEye([f[:3, :3] for f in F], [f[:3, 3] for f in F],
                                    [c[:3, :3] for c in C], [c[:3, 3] for c in C], method=m)
        X = np.array(s['X'])
        c = np.clip((np.trace(R.T @ X[:3, :3]) - 1) / 2, -1, 1)
        rot.append(float(np.degrees(np.arccos(c))))
        tra.append(float(np.linalg.norm(t.ravel() - X[:3, 3])))
    out['methods'][name] = {'rot_err_deg_median': statistics.median(rot), 'trans_err_mm_median': statistics.median(tra),
                            'rot_err_deg_max': max(rot), 'trans_err_mm_max': max(tra)}
json.dump(out, open(sys.argv[2], 'w'), indent=1)
print(json.dumps(out, indent=1))
