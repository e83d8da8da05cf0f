"""camreg from Python against the CLI on the same data (identical numbers) and against Open3D
and SimpleITK where both do the same job.

Needs the wheel installed, the CLI (``CAMREG_BIN``, default ``target/release/camreg``; CI gives
the test stage's ``target/debug/camreg``)
and the shared data (``CAMREG_SHARED_DATA``, default ``../shared/data`` beside the clone).
Under ``CI`` a missing peer fails instead of skipping.
"""

import json
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import camreg

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("CAMREG_BIN", ROOT / "target" / "release" / "camreg"))
DATA = Path(os.environ.get("CAMREG_SHARED_DATA", ROOT.parent / "shared" / "data"))
CI = "CI" in os.environ


def peer(name):
    """A peer module: skipped when absent, but a failure under CI."""
    if CI:
        return __import__(name)
    return pytest.importorskip(name)


def o3d_cloud(o3d, points):
    """An Open3D point cloud of an (N, 3) array, for the peer comparisons."""
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))


def cli(*args, ok=(0,)):
    if not BIN.exists():
        if CI:
            raise AssertionError(f"{BIN} is missing: build the CLI first")
        pytest.skip(f"{BIN} not built")
    r = subprocess.run([str(BIN), "-q", *map(str, args)], capture_output=True, text=True)
    assert r.returncode in ok, f"camreg {' '.join(map(str, args))}: {r.stderr}"
    return r


def data(*parts):
    p = DATA.joinpath(*parts)
    if not p.exists():
        if CI:
            raise AssertionError(f"shared data {p} is missing")
        pytest.skip(f"{p} missing")
    return p


def rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def rigid(r, t):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, t
    return m


def pose_error(a, b):
    """Rotation (degrees) and translation (mm) between two 4×4 transforms."""
    d = np.linalg.inv(a) @ b
    c = np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c)), np.linalg.norm(d[:3, 3])


def bun_conf(name):
    """T_world_scan (mm) of a Stanford scan from bun.conf (quaternion i j k r, inverted as
    the scanner stored it)."""
    for line in data("stanford-bunny-scans", "bun.conf").read_text().splitlines():
        f = line.split()
        if len(f) == 9 and f[0] == "bmesh" and f[1] == name:
            tx, ty, tz, qi, qj, qk, qr = map(float, f[2:])
            x, y, z, w = qi, qj, qk, qr
            r = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
                ]
            )
            return rigid(r.T, 1000 * np.array([tx, ty, tz]))
    raise AssertionError(f"{name} not in bun.conf")


@pytest.fixture(scope="module")
def bunny(tmp_path_factory):
    d = data("stanford-bunny-scans")
    src = camreg.read_cloud(d / "bun045.ply", unit="m")["points"]
    tgt = camreg.read_cloud(d / "bun000.ply", unit="m")["points"]
    truth = np.linalg.inv(bun_conf("bun000.ply")) @ bun_conf("bun045.ply")
    init = rigid(rot([0.3, 1, 0.2], 4.0), [3.0, -2.0, 2.5]) @ truth
    return d, src, tgt, truth, init


def test_align_on_the_bunny_pair_gives_the_cli_transform_and_the_truth(bunny, tmp_path):
    d, src, tgt, truth, init = bunny
    (tmp_path / "init.json").write_text(json.dumps({"T_target_source": init.tolist()}))
    out = tmp_path / "r.json"
    cli("align", "--source", d / "bun045.ply", "--target", d / "bun000.ply", "--unit", "m",
        "--init", tmp_path / "init.json", "--out", out)
    want = json.loads(out.read_text())
    r = camreg.align(src, tgt, init=init)
    assert isinstance(r, camreg.Registration)
    assert np.abs(r.T_target_source - np.array(want["T_target_source"])).max() <= 1e-9
    assert r.fitness == want["fitness"] and r.iterations == want["iterations"]
    assert r.inlier_rmse_mm == pytest.approx(want["inlier_rmse_mm"], rel=1e-12)
    assert r.converged == want["converged"]
    assert r.verdict == want["verdict"] == "ok"
    deg, mm = pose_error(r.T_target_source, truth)
    assert deg < 0.2 and mm < 0.5, (deg, mm)


def test_align_point_to_plane_agrees_with_open3d(bunny):
    o3d = peer("open3d")
    _, src, tgt, _, init = bunny
    reg = o3d.pipelines.registration
    s = o3d_cloud(o3d, src)
    t = o3d_cloud(o3d, tgt)
    t.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    theirs = reg.registration_icp(
        s, t, 10.0, init, reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(1e-12, 1e-12, 200),
    )
    # the same job: no rejection beyond the 10 mm correspondence distance
    ours = camreg.align(src, tgt, init=init, rejection_factor=0, max_iterations=200,
                        target_normals=np.asarray(t.normals))
    deg, mm = pose_error(ours.T_target_source, theirs.transformation)
    assert deg < 0.05 and mm < 0.05, (deg, mm)
    assert abs(ours.fitness - theirs.fitness) < 0.005
    assert abs(ours.inlier_rmse_mm - theirs.inlier_rmse) < 0.005


def test_align_on_a_mesh_target_matches_the_cli(tmp_path):
    skin = data("head-scalp-fsaverage")
    mesh = skin / "fsaverage-head_mm.ply"
    v, f = camreg.ct_skin(mesh)
    rng = np.random.default_rng(3)
    pick = rng.choice(len(v), min(3000, len(v)), replace=False)
    t = rigid(rot([1, 0.2, 0.4], 3.0), [2.0, -1.5, 1.0])
    src = (v[pick] - t[:3, 3]) @ t[:3, :3]  # T⁻¹ · v: the source needs T to land
    camreg_src = tmp_path / "src.pcd"
    header = (f"VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {len(src)}\n"
              f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(src)}\nDATA ascii\n")
    camreg_src.write_text(header + "\n".join(" ".join(repr(float(c)) for c in p) for p in src))
    out = tmp_path / "r.json"
    cli("align", "--source", camreg_src, "--target", mesh, "--out", out)
    want = json.loads(out.read_text())
    r = camreg.align(src, v, target_triangles=f)
    assert np.abs(r.T_target_source - np.array(want["T_target_source"])).max() <= 1e-9
    deg, mm = pose_error(r.T_target_source, t)
    assert deg < 0.05 and mm < 0.1, (deg, mm)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = tmp_path_factory.mktemp("demo") / "demo"
    cli("demo", "--out", d)
    return d


def test_register_on_the_demo_capture_gives_the_cli_transform(demo, tmp_path):
    out = tmp_path / "r.json"
    cli("register", "--capture", demo, "--ct", demo / "ct.nii.gz", "--targets",
        demo / "targets_ct.csv", "--out", out, ok=(0, 1))
    want = json.loads(out.read_text())
    got = camreg.register(demo, None, demo / "ct.nii.gz", targets=demo / "targets_ct.csv")
    assert np.abs(got["T_base_ct"] - np.array(want["T_base_ct"])).max() <= 1e-9
    assert got["verdict"] == want["verdict"]
    for k, v in want["fine"].items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            assert got["fine"][k] == pytest.approx(v, rel=1e-9), k
        else:
            assert got["fine"][k] == v, k
    assert got["predicted_error"]["bound95_mm"] == pytest.approx(
        want["predicted_error"]["bound95_mm"], rel=1e-9)
    truth = np.array(json.loads((demo / "truth.json").read_text())["T_base_ct"])
    deg, mm = pose_error(got["T_base_ct"], truth)
    assert deg < 0.5 and mm < 1.5, (deg, mm)


def test_register_of_an_array_cloud_matches_the_cli_on_its_file(demo, tmp_path):
    c = camreg.read_cloud(demo / "head.ply")
    assert c["colors"] is not None and c["colors"].dtype == np.uint8
    out = tmp_path / "r.json"
    cli("register", "--cloud", demo / "head.ply", "--uncertainty", demo / "manifest.json",
        "--ct", demo / "ct.nii.gz", "--position", "supine", "--out", out, ok=(0, 1))
    want = json.loads(out.read_text())
    got = camreg.register(c["points"], c["colors"], demo / "ct.nii.gz", position="supine",
                          normals=c["normals"], manifest=demo / "manifest.json")
    assert np.abs(got["T_base_ct"] - np.array(want["T_base_ct"])).max() <= 1e-9
    assert np.abs(got["T_ct_base"] @ got["T_base_ct"] - np.eye(4)).max() < 1e-9
    assert got["verdict"] == want["verdict"] and got["warnings"] == want["warnings"]
    assert [c["label"] for c in got["candidates"]] == [c["label"] for c in want["candidates"]]


def test_read_cloud_matches_open3d():
    o3d = peer("open3d")
    p = data("stanford-bunny-scans", "bun000.ply")
    theirs = np.asarray(o3d.io.read_point_cloud(str(p)).points)
    ours = camreg.read_cloud(p, unit="m")["points"]
    assert ours.shape == theirs.shape
    # the file declares float32: camreg keeps the float32 value, Open3D the decimal text's
    assert np.abs(ours / 1000 - theirs.astype(np.float32)).max() < 1e-15


def test_downsample_matches_the_cli_and_open3d(bunny, tmp_path):
    o3d = peer("open3d")
    d, src, *_ = bunny
    out = tmp_path / "d.ply"
    cli("cloud", "downsample", d / "bun045.ply", "--unit", "m", "--leaf-mm", "3", "--out", out)
    want = camreg.read_cloud(out)["points"]
    ours = camreg.downsample(src, 3.0)
    assert ours.shape == want.shape
    assert np.abs(ours - want).max() < 1e-4  # the CLI's PLY stores float32
    theirs = np.asarray(
        o3d_cloud(o3d, src).voxel_down_sample(3.0).points
    )
    # grids placed differently: counts close, every centroid within a leaf of one of theirs
    assert abs(len(ours) - len(theirs)) < 0.05 * len(theirs)
    tree = o3d.geometry.KDTreeFlann(o3d_cloud(o3d, theirs))
    far = [tree.search_knn_vector_3d(p, 1)[2][0] for p in ours]
    assert np.sqrt(max(far)) < 3.0 * np.sqrt(3)


def test_estimate_normals_matches_the_cli_and_open3d(bunny, tmp_path):
    o3d = peer("open3d")
    d, src, *_ = bunny
    out = tmp_path / "n.ply"
    cli("cloud", "normals", d / "bun045.ply", "--unit", "m", "--k", "20", "--out", out)
    want = camreg.read_cloud(out)["normals"]
    ours = camreg.estimate_normals(src, k=20)
    assert np.abs(ours - want).max() < 1e-6
    pc = o3d_cloud(o3d, src)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    dots = np.abs(np.sum(ours * np.asarray(pc.normals), axis=1))
    assert np.quantile(dots, 0.01) > 0.999
    # oriented toward a viewpoint: every normal faces it
    vp = src.mean(axis=0) + [0, 0, 1000]
    n = camreg.estimate_normals(src, k=20, viewpoint=vp)
    assert (np.sum(n * (vp - src), axis=1) >= 0).all()


def test_segment_plane_agrees_with_open3d():
    o3d = peer("open3d")
    rng = np.random.default_rng(5)
    table = np.c_[rng.uniform(-300, 300, (4000, 2)), rng.normal(0, 0.3, 4000)]
    r = rot([0.2, 1, 0.1], 20)
    table = table @ r.T + [10, 20, 500]
    head = rng.normal(0, 60, (2000, 3)) + [0, 0, 650]
    pts = np.vstack([table, head])
    true_n, true_d = r[:, 2], -r[:, 2] @ [10, 20, 500]
    normal, d, inliers = camreg.segment_plane(pts, threshold_mm=1.0, seed=1)
    pc = o3d_cloud(o3d, pts)
    if hasattr(o3d.utility, "random"):
        o3d.utility.random.seed(1)
    (a, b, c, e), theirs = pc.segment_plane(1.0, 3, 1000)
    for n, dd in ((normal, d), (np.array([a, b, c]), e)):
        s = np.sign(n @ true_n)
        # 4000 points with 0.3 mm noise over 600 mm: the least-squares plane is that close
        assert np.degrees(np.arccos(min(1.0, s * n @ true_n))) < 0.01
        assert abs(s * dd - true_d) < 0.05
    # the inliers against the true plane's (3998): camreg refines its plane on them and finds
    # them all; Open3D keeps the points of its best three-point plane, which its random draw
    # tilts by a little (3952 to 4000 over draws and thread schedules)
    truth = np.count_nonzero(np.abs(pts @ true_n + true_d) <= 1.0)
    assert abs(len(inliers) - truth) <= 0.002 * truth, (len(inliers), truth)
    assert abs(len(theirs) - truth) < 0.03 * truth, (len(theirs), truth)
    assert np.array_equal(camreg.segment_plane(pts, 1.0, seed=1)[2], inliers)


def test_read_volume_matches_simpleitk(demo):
    sitk = peer("SimpleITK")
    data_, affine = camreg.read_volume(demo / "ct.nii.gz")
    img = sitk.ReadImage(str(demo / "ct.nii.gz"))
    want = sitk.GetArrayFromImage(img)
    assert data_.shape == want.shape and data_.dtype == np.float32
    assert np.array_equal(data_, want.astype(np.float32))
    ijk = np.array([[0, 0, 0], [5, 7, 3], [20, 11, 9]])
    for i in ijk:
        lps = np.array(img.TransformIndexToPhysicalPoint([int(x) for x in i]))
        # the NIfTI header holds the affine in float32, which the two round apart
        assert np.abs(affine @ np.r_[i, 1] - np.r_[lps, 1]).max() < 1e-5


def test_ct_skin_matches_the_cli(demo, tmp_path):
    out = tmp_path / "skin.ply"
    cli("ct", "skin", demo / "ct.nii.gz", "--out", out)
    v, f = camreg.ct_skin(demo / "ct.nii.gz")
    want = camreg.ct_skin(out)
    assert v.shape == want[0].shape and np.array_equal(f, want[1])
    assert np.abs(v - want[0]).max() < 1e-4


def test_calibrate_hand_eye_recovers_the_truth_and_matches_the_cli(tmp_path):
    rng = np.random.default_rng(11)
    x = rigid(rot([0.3, -0.5, 1], 35), [40.0, -12.0, 85.0])  # T_flange_cam
    base_target = rigid(rot([1, 0, 0], 180), [600.0, 50.0, 0.0])
    flange, cam = [], []
    for i in range(12):
        f = rigid(rot(rng.normal(size=3), rng.uniform(10, 40)), rng.uniform(-150, 150, 3))
        f[:3, 3] += [550, 0, 450]
        flange.append(f)
        cam.append(np.linalg.inv(f @ x) @ base_target)
    flange, cam = np.array(flange), np.array(cam)
    r = camreg.calibrate_hand_eye(flange, cam)
    deg, mm = pose_error(r["T_flange_cam"], x)
    assert deg < 1e-5 and mm < 1e-5, (deg, mm)
    for name, p in (("robot.txt", flange), ("target.txt", cam)):
        (tmp_path / name).write_text("\n".join(" ".join(repr(float(v)) for v in m.ravel()) for m in p))
    out = tmp_path / "he.json"
    cli("calibrate", "hand-eye", "--robot-poses", tmp_path / "robot.txt", "--pose-unit", "mm",
        "--target-poses", tmp_path / "target.txt", "--out", out, ok=(0, 1))
    want = json.loads(out.read_text())
    assert np.abs(r["T_flange_cam"] - np.array(want["T_flange_cam"])).max() <= 1e-9
    assert r["recommended"] == want["recommended"] and r["verdict"] == want["verdict"]
    assert set(r["methods"]) == set(want["methods"]) == {
        "tsai", "park", "horaud", "daniilidis", "andreff"}
    tsai = camreg.calibrate_hand_eye(flange, cam, method="tsai")
    assert tsai["recommended"] == "tsai"
    assert np.abs(tsai["T_flange_cam"] - np.array(want["methods"]["tsai"]["T_flange_cam"])).max() <= 1e-9


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda p: camreg.align(p[:, :2], p), "N×3"),
        (lambda p: camreg.align(np.where(np.arange(300)[:, None] == 7, np.nan, p), p), "non-finite"),
        (lambda p: camreg.align(np.zeros((0, 3)), p), "at least 1"),
        (lambda p: camreg.align(p, p, method="point-to-line"), "point-to-plane"),
        (lambda p: camreg.align(p, p, init=np.diag([1, 1, -1, 1.0])), "orthonormal"),
        (lambda p: camreg.align(p, p, init=np.eye(3)), "4×4"),
        (lambda p: camreg.align(p, p, max_correspondence_mm=-1), "max_correspondence_mm"),
        (lambda p: camreg.align(p, p, target_triangles=[[0, 1, 999]]), "vertex 999"),
        (lambda p: camreg.align(p, p, target_normals=np.zeros((300, 3))), "unit normals"),
        (lambda p: camreg.align("cloud.ply", p), "not an array"),
        (lambda p: camreg.downsample(p, 0.0), "leaf"),
        (lambda p: camreg.estimate_normals(p, k=0), "k"),
        (lambda p: camreg.segment_plane(p[:2]), "at least 3"),
        (lambda p: camreg.read_cloud("x.ply", unit="inch"), "unit"),
        (lambda p: camreg.register(p, np.zeros((3, 3), np.uint8), "ct.nii.gz"), "colors"),
        (lambda p: camreg.register(p, None, "ct.nii.gz", position="sideways"), "supine"),
        (lambda p: camreg.register(p, None, "ct.nii.gz", max_tre_mm=float("nan")), "max_tre_mm"),
        (lambda p: camreg.calibrate_hand_eye(np.eye(4), np.eye(4)), "N×4×4"),
        (lambda p: camreg.calibrate_hand_eye(np.array([np.eye(4)] * 4), np.array([np.eye(4)] * 4),
                                             method="magic"), "tsai"),
    ],
)
def test_bad_arguments_raise_a_clear_value_error(call, message):
    p = np.random.default_rng(0).normal(size=(300, 3)) * 20
    with pytest.raises(ValueError, match=message):
        call(p)


def test_missing_files_raise_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.ply"):
        camreg.read_cloud(tmp_path / "nope.ply")
    with pytest.raises(FileNotFoundError, match="nope.nii"):
        camreg.read_volume(tmp_path / "nope.nii")


def test_long_calls_release_the_gil(bunny):
    _, src, tgt, _, init = bunny
    ticks = []
    t = threading.Thread(
        target=lambda: camreg.align(src, tgt, init=init, rejection_factor=0, max_iterations=200)
    )
    t.start()
    while t.is_alive():
        ticks.append(1)  # runs only while the worker has let go of the GIL
        t.join(0.001)
    # holding the GIL through the call would leave this thread a tick or two at most
    assert len(ticks) > 10, len(ticks)


def test_docstrings_and_stubs_are_there():
    for name in camreg.__all__:
        if name != "__version__":
            assert getattr(camreg, name).__doc__, name
    stub = Path(camreg.__file__).with_name("_camreg.pyi")
    assert stub.exists() and "def align" in stub.read_text()
    assert Path(camreg.__file__).with_name("py.typed").exists()
