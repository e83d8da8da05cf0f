#!/usr/bin/env python3
"""Scores a `camreg register` result against a simulation's truth: TRE of the coarse and the
fine pose at the targets, and the registration's own timings. Prints one JSON line.

  score_head_registration.py --result result.json --truth truth.json --targets targets_ct.csv \
      [--scene NAME] [--method NAME]

Plain Python, no packages needed.
"""
import argparse
import json
import math


def read_targets(path):
    pts = []
    for line in open(path):
        line = line.strip()
        if not line or line.startswith('#') or line.startswith('name'):
            continue
        pts.append([float(v) for v in line.split(',')[1:4]])
    return pts


def apply(T, p):
    return [sum(T[r][c] * p[c] for c in range(3)) + T[r][3] for r in range(3)]


def invert(T):
    R = [[T[c][r] for c in range(3)] for r in range(3)]
    t = [-sum(R[r][c] * T[c][3] for c in range(3)) for r in range(3)]
    return [R[0] + [t[0]], R[1] + [t[1]], R[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def tre(T_base_ct_est, T_base_ct_true, targets):
    d = [math.dist(apply(T_base_ct_est, p), apply(T_base_ct_true, p)) for p in targets]
    return sum(d) / len(d), max(d)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--result', required=True)
    ap.add_argument('--truth', required=True)
    ap.add_argument('--targets', required=True)
    ap.add_argument('--scene', default='')
    ap.add_argument('--method', default='')
    a = ap.parse_args()
    r = json.load(open(a.result))
    truth = json.load(open(a.truth))['T_base_ct']
    targets = read_targets(a.targets)
    timings = dict(r['timings_s'])
    ct_s = timings.pop('ct_prepare', 0.0)
    coarse = tre(invert(r['T_ct_base_coarse']), truth, targets)
    fine = tre(r['T_base_ct'], truth, targets)
    print(json.dumps({
        'lib': 'camreg', 'scene': a.scene, 'method': a.method or r['coarse_method'],
        'points_in': r['points']['input'], 'points_head': r['points']['head'],
        'ct_prepare_s': ct_s, 'stages_s': timings, 'register_s': sum(timings.values()),
        'coarse_tre_mm': coarse[0], 'fine_tre_mm': fine[0], 'fine_tre_max_mm': fine[1],
        'verdict': r['verdict'], 'fitness': r['fine']['fitness'],
        'inlier_rmse_mm': r['fine']['inlier_rmse_mm'],
    }))


if __name__ == '__main__':
    main()
