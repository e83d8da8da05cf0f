#!/usr/bin/env python3
"""Open3D's mark-free recipe for the job `camreg register` does, on the very same files: the
fused intra-operative cloud (base frame, mm), the CT skin mesh (LPS mm) and the simulation's
truth. Table by RANSAC plane, head as the largest DBSCAN cluster, FPFH + RANSAC on feature
matches (Open3D's checkers), then point-to-plane ICP (wide, then tight) against the skin's
vertices. Prints one JSON line: timings per stage (median of --repeat runs) and the TRE of the
coarse and the fine pose at the simulation's targets.

  peer_head_registration.py --cloud cloud.ply --skin skin.ply --truth truth.json \
      --targets targets_ct.csv [--scene NAME] [--seed 0] [--repeat 3]

Threads: set OMP_NUM_THREADS before calling (Open3D reads it when imported).
Needs open3d and numpy (../shared/anchors/requirements.txt).
"""
import argparse
import json
import time

import numpy as np
import open3d as o3d

from score_head_registration import read_targets  # the same CSV reader as the camreg side

reg = o3d.pipelines.registration
VOXEL = 3.0  # coarse leaf (mm), as camreg's default


def apply(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


def tre(T_base_ct_est, T_base_ct_true, targets_ct):
    d = np.linalg.norm(apply(T_base_ct_est, targets_ct) - apply(T_base_ct_true, targets_ct), axis=1)
    return float(d.mean()), float(d.max())


def prepare_ct(mesh):
    """The CT side, once per CT: 3 mm cloud with normals and FPFH, and the vertices with
    normals for ICP (camreg's PreparedCt does the same work)."""
    mesh.compute_vertex_normals()
    area = mesh.get_surface_area()
    samples = mesh.sample_points_uniformly(int(2 * area / VOXEL ** 2) + 100, use_triangle_normal=True)
    coarse = samples.voxel_down_sample(VOXEL)
    coarse.normalize_normals()
    feat = reg.compute_fpfh_feature(coarse, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * VOXEL, max_nn=100))
    fine = o3d.geometry.PointCloud(mesh.vertices)
    fine.normals = mesh.vertex_normals
    return coarse, feat, fine


def register(cloud, ct, seed):
    coarse_t, feat_t, fine_t = ct
    times = {}
    t = time.perf_counter()
    down = cloud.voxel_down_sample(VOXEL)
    plane, inl = down.segment_plane(distance_threshold=2.0, ransac_n=3, num_iterations=500)
    rest = down.select_by_index(inl, invert=True)
    labels = np.asarray(rest.cluster_dbscan(eps=2 * VOXEL, min_points=10))
    if labels.max() < 0:
        raise SystemExit('no cluster left after the table')
    largest = np.bincount(labels[labels >= 0]).argmax()
    head = rest.select_by_index(np.flatnonzero(labels == largest))
    head.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=20))
    pts, nrm = np.asarray(head.points), np.asarray(head.normals)
    flip = np.einsum('ij,ij->i', nrm, pts - pts.mean(axis=0)) < 0
    nrm[flip] *= -1
    head.normals = o3d.utility.Vector3dVector(nrm)
    times['clean'] = time.perf_counter() - t

    t = time.perf_counter()
    feat = reg.compute_fpfh_feature(head, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * VOXEL, max_nn=100))
    dist = 1.5 * VOXEL
    o3d.utility.random.seed(seed)
    g = reg.registration_ransac_based_on_feature_matching(
        head, coarse_t, feat, feat_t, True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    times['coarse'] = time.perf_counter() - t

    t = time.perf_counter()
    fine_src = cloud.voxel_down_sample(2.0)
    p2 = np.asarray(fine_src.points)
    keep = np.abs(p2 @ np.asarray(plane[:3]) + plane[3]) > 2.0
    lo, hi = pts.min(axis=0) - 2 * VOXEL, pts.max(axis=0) + 2 * VOXEL
    keep &= np.all((p2 >= lo) & (p2 <= hi), axis=1)
    fine_src = fine_src.select_by_index(np.flatnonzero(keep))
    crit = reg.ICPConvergenceCriteria(1e-7, 1e-7, 50)
    wide = reg.registration_icp(head, coarse_t, 4 * VOXEL, g.transformation,
                                reg.TransformationEstimationPointToPlane(), crit)
    fine = reg.registration_icp(fine_src, fine_t, 4.0, wide.transformation,
                                reg.TransformationEstimationPointToPlane(), crit)
    times['fine'] = time.perf_counter() - t
    return g, fine, times, len(pts), len(fine_src.points)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--cloud', required=True)
    ap.add_argument('--skin', required=True)
    ap.add_argument('--truth', required=True)
    ap.add_argument('--targets', required=True)
    ap.add_argument('--scene', default='')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--repeat', type=int, default=3)
    a = ap.parse_args()
    cloud = o3d.io.read_point_cloud(a.cloud)
    mesh = o3d.io.read_triangle_mesh(a.skin)
    T_true = np.array(json.load(open(a.truth))['T_base_ct'])
    targets = read_targets(a.targets)
    t = time.perf_counter()
    ct = prepare_ct(mesh)
    ct_s = time.perf_counter() - t
    runs = [register(cloud, ct, a.seed) for _ in range(max(1, a.repeat))]
    g, fine, _, n_head, n_fine = runs[0]
    med = {k: float(np.median([r[2][k] for r in runs])) for k in runs[0][2]}
    coarse_tre = tre(np.linalg.inv(g.transformation), T_true, targets)
    fine_tre = tre(np.linalg.inv(fine.transformation), T_true, targets)
    print(json.dumps({
        'lib': 'open3d ' + o3d.__version__, 'scene': a.scene, 'method': 'FPFH+RANSAC+ICP',
        'points_in': len(cloud.points), 'points_head_3mm': n_head, 'points_fine_2mm': n_fine,
        'ct_prepare_s': ct_s, 'stages_s': med, 'register_s': sum(med.values()),
        'coarse_tre_mm': coarse_tre[0], 'fine_tre_mm': fine_tre[0], 'fine_tre_max_mm': fine_tre[1],
        'ransac_fitness': g.fitness, 'fitness': fine.fitness, 'inlier_rmse_mm': fine.inlier_rmse,
    }))


if __name__ == '__main__':
    main()
