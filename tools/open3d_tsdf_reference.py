#!/usr/bin/env python3
"""Open3D's ScalableTSDFVolume on the Open3D RGB-D sample, as the peer of `camreg reconstruct
--fusion tsdf` (issue 17).

Integrates the five frames of ../shared/data/open3d-rgbd (colour, depth in mm, the
PrimeSense intrinsics, trajectory.log camera-to-world poses) with a voxel of VOXEL mm, a
truncation of TRUNC mm and a depth limit of DEPTH_MAX mm, extracts the surface points, and
writes every k-th of them (mm, world frame) to tests/data/open3d_tsdf_points.ply with the
settings and the total in tests/data/open3d_tsdf_points.json.

With --time it also times integrate + extract (best of --repeats) and camreg's
`reconstruct --fusion tsdf` on the same frames in the same run (BENCHMARKS.md).

  pip install open3d-cpu==0.19.0 numpy    # needs Debian's libusb-1.0-0; in 0.20.0
  # (open3d-cpu) ScalableTSDFVolume integrates nothing: every extraction is empty
  python tools/open3d_tsdf_reference.py [--time --camreg target/release/camreg]
"""

import argparse
import json
import os
import struct
import subprocess
import tempfile
import time

import numpy as np
import open3d as o3d

VOXEL = 4.0
TRUNC = 20.0
DEPTH_MAX = 1500.0
KEEP_EVERY = 8

here = os.path.dirname(os.path.abspath(__file__))
repo = os.path.dirname(here)
data = os.path.join(repo, "..", "shared", "data", "open3d-rgbd")


def poses():
    rows = open(os.path.join(data, "trajectory.log")).read().split("\n")
    out = []
    for i in range(0, len(rows) - 4, 5):
        if not rows[i].strip():
            continue
        m = np.array([[float(t) for t in rows[i + r].split()] for r in range(1, 5)])
        out.append(m)
    return out


def integrate():
    cam = o3d.io.read_pinhole_camera_intrinsic(os.path.join(data, "camera_primesense.json"))
    vol = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=VOXEL / 1000.0,
        sdf_trunc=TRUNC / 1000.0,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8,
    )
    for i, pose in enumerate(poses()):
        color = o3d.io.read_image(os.path.join(data, "color", f"{i:05}.jpg"))
        depth = o3d.io.read_image(os.path.join(data, "depth", f"{i:05}.png"))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color,
            depth,
            depth_scale=1000.0,
            depth_trunc=DEPTH_MAX / 1000.0,
            convert_rgb_to_intensity=False,
        )
        vol.integrate(rgbd, cam, np.linalg.inv(pose))
    return vol.extract_point_cloud()


def write_ply(path, pts):
    with open(path, "wb") as f:
        f.write(
            (
                "ply\nformat binary_little_endian 1.0\n"
                "comment Open3D 0.20 ScalableTSDFVolume surface points (mm), "
                "tools/open3d_tsdf_reference.py\n"
                f"element vertex {len(pts)}\n"
                "property float x\nproperty float y\nproperty float z\nend_header\n"
            ).encode()
        )
        for p in pts:
            f.write(struct.pack("<3f", *p))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--time", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--camreg", default=os.path.join(repo, "target", "release", "camreg"))
    a = ap.parse_args()
    pcd = integrate()
    pts = np.asarray(pcd.points) * 1000.0
    kept = pts[::KEEP_EVERY]
    out = os.path.join(repo, "tests", "data", "open3d_tsdf_points.ply")
    write_ply(out, kept)
    meta = {
        "open3d": o3d.__version__,
        "voxel_mm": VOXEL,
        "truncation_mm": TRUNC,
        "max_depth_mm": DEPTH_MAX,
        "points": int(len(pts)),
        "kept_every": KEEP_EVERY,
    }
    with open(out.replace(".ply", ".json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(f"{len(pts)} Open3D TSDF points, {len(kept)} written to {out}")
    if not a.time:
        return
    best = min(timed(integrate) for _ in range(a.repeats))
    print(f"Open3D ScalableTSDFVolume integrate+extract: {best * 1000:.1f} ms (best of {a.repeats})")
    with tempfile.TemporaryDirectory() as d:
        cap = os.path.join(d, "cap")
        subprocess.run(
            [a.camreg, "capture", "--backend", "files", "-q",
             "--images", os.path.join(data, "color"), "--depth", os.path.join(data, "depth"),
             "--camera", os.path.join(data, "camera_primesense.json"),
             "--poses", os.path.join(data, "trajectory.log"), "--out", cap],
            check=True, stdout=subprocess.DEVNULL)
        secs = []
        for r in range(a.repeats):
            st = os.path.join(d, f"st{r}.json")
            subprocess.run(
                [a.camreg, "reconstruct", cap, "--fusion", "tsdf", "--voxel-mm", str(VOXEL),
                 "--truncation-mm", str(TRUNC), "--max-depth-mm", str(DEPTH_MAX), "-q",
                 "--out", os.path.join(d, f"t{r}.ply"), "--stats", st],
                check=True, stdout=subprocess.DEVNULL)
            secs.append(json.load(open(st))["seconds"])
        print(f"camreg reconstruct --fusion tsdf: {min(secs) * 1000:.1f} ms (best of {a.repeats}, "
              "fusion only, as reported in --stats)")


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
