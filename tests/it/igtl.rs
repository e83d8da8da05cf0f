//! OpenIGTLink against an independent implementation, `pyigtl` (PyPI): TRANSFORM, STRING,
//! POLYDATA and IMAGE each way, compared bit-exact. `.ci/run` installs pyigtl in a venv and points
//! CAMREG_PYTHON at it; elsewhere the tests skip when no Python with pyigtl is found.

use crate::common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::{camreg, s};

fn python() -> Option<String> {
    common::python_with("pyigtl, numpy")
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

const MATRIX: [[f64; 4]; 4] = [
    [0.36, -0.48, 0.8, 12.25],
    [0.8, 0.6, 0.0, -310.7],
    [-0.48, 0.64, 0.6, 1234.5678],
    [0.0, 0.0, 0.0, 1.0],
];
/// ASCII: pyigtl 0.3 fails to send non-ASCII text (it catches the wrong exception); camreg's
/// UTF-8 STRING is read by it (the camreg → pyigtl test sends one).
const TEXT: &str = "registered: TRE 0.84 mm";
const UTF8_TEXT: &str = "registered — TRE 0.84 mm ✓";

/// The matrix as the protocol carries it: every entry rounded to f32.
fn as_sent() -> [[f64; 4]; 4] {
    MATRIX.map(|r| r.map(|v| v as f32 as f64))
}

/// `camreg igtl listen` on `port` for `count` messages within `timeout_s`, into `out`.
fn listen(port: &str, count: &str, timeout_s: &str, out: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_camreg"));
    c.args([
        "igtl",
        "listen",
        "--port",
        port,
        "--count",
        count,
        "--timeout-s",
        timeout_s,
        "--out",
        s(out),
        "-q",
    ]);
    c
}

/// A pyigtl client script: connects to camreg on `port`, runs `sends`, closes.
fn pyigtl_client(port: &str, sends: &str) -> String {
    format!(
        r#"
import time, numpy as np, pyigtl
c = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port={port})
t0 = time.time()
while not c.is_connected() and time.time() - t0 < 20:
    time.sleep(0.05)
assert c.is_connected(), "no connection"
{sends}
time.sleep(0.5)
c.stop()
"#
    )
}

#[test]
fn pyigtl_sends_to_camreg() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("messages.jsonl");
    let port = free_port().to_string();
    let mut listener = listen(&port, "2", "30", &out).spawn().unwrap();
    let sends = format!(
        r#"m = np.array({matrix:?})
c.send_message(pyigtl.TransformMessage(m, device_name="FromPy"), wait=True)
c.send_message(pyigtl.StringMessage({text:?}, device_name="TextPy"), wait=True)
"#,
        matrix = MATRIX,
        text = TEXT,
    );
    let script = pyigtl_client(&port, &sends);
    let o = Command::new(&py).args(["-c", &script]).output().unwrap();
    assert!(
        o.status.success(),
        "python: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let status = listener.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let lines = common::read_json_lines(&out);
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["type"], "TRANSFORM");
    assert_eq!(lines[0]["device"], "FromPy");
    let m: [[f64; 4]; 4] = serde_json::from_value(lines[0]["matrix"].clone()).unwrap();
    assert_eq!(m, as_sent(), "matrix not bit-exact");
    assert_eq!(lines[1]["type"], "STRING");
    assert_eq!(lines[1]["string"], TEXT);
}

/// A pyigtl server in a Python child: `prelude` first, then it collects two messages by device
/// name into `got` and prints the JSON that `collect` puts in `out`.
struct PyigtlServer {
    child: std::process::Child,
    lines: std::io::Lines<BufReader<std::process::ChildStdout>>,
}

impl PyigtlServer {
    fn start(py: &str, port: u16, prelude: &str, collect: &str) -> PyigtlServer {
        let script = format!(
            r#"{prelude}
import base64, json, time, pyigtl
s = pyigtl.OpenIGTLinkServer(port={port}, local_server=True)
print("ready", flush=True)
got = {{}}
t0 = time.time()
while len(got) < 2 and time.time() - t0 < 30:
    for m in s.get_latest_messages():
        got[m.device_name] = m
    time.sleep(0.02)
{collect}
print(json.dumps(out), flush=True)
s.stop()
"#
        );
        let mut child = Command::new(py)
            .args(["-c", &script])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "ready");
        PyigtlServer { child, lines }
    }

    /// Runs `camreg args` until the server accepts it (it may still be binding), then returns
    /// what the server printed. pyigtl's server serves one connection: every message of a
    /// test goes on that one.
    fn result_after(mut self, args: &[&str]) -> serde_json::Value {
        let sent = (0..50).any(|_| {
            let ok = camreg(args).status.success();
            if !ok {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            ok
        });
        assert!(sent, "camreg could not send {args:?}");
        let Some(Ok(line)) = self.lines.next() else {
            let mut e = String::new();
            std::io::Read::read_to_string(&mut self.child.stderr.take().unwrap(), &mut e).unwrap();
            panic!("pyigtl printed no result: {e}");
        };
        self.child.wait().unwrap();
        serde_json::from_str(&line).unwrap()
    }
}

#[test]
fn camreg_sends_to_pyigtl() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let pyigtl = PyigtlServer::start(
        &py,
        port,
        "",
        r#"out = {"matrix": [[float(x) for x in row] for row in got["ToPy"].matrix], "string": got["TextToPy"].string}"#,
    );
    let t = dir.path().join("t.json");
    std::fs::write(&t, serde_json::json!({ "matrix": MATRIX }).to_string()).unwrap();
    let port = port.to_string();
    let args = [
        "igtl",
        "send",
        "--port",
        &port,
        "--device",
        "ToPy",
        "--transform",
        s(&t),
        "--string",
        UTF8_TEXT,
        "--string-device",
        "TextToPy",
    ];
    let result = pyigtl.result_after(&args);
    let m: [[f64; 4]; 4] = serde_json::from_value(result["matrix"].clone()).unwrap();
    assert_eq!(m, as_sent(), "matrix not bit-exact");
    assert_eq!(result["string"], UTF8_TEXT);
}

/// `igtl listen` that runs out of time before its `--count` says so on stderr, in one line,
/// and exits 1 (issue 21).
#[test]
fn a_listen_that_times_out_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("messages.jsonl");
    let port = free_port().to_string();
    let o = listen(&port, "3", "0.5", &out).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("0 of 3 messages") && err.contains("--timeout-s 0.5 ran out"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// A small RGB-D capture (3 views, 64×48) for the IMAGE tests.
fn small_capture(dir: &std::path::Path) -> std::path::PathBuf {
    common::simulate(
        &dir.join("cap"),
        &["--rgbd", "--views", "3", "--width", "64", "--height", "48"],
    )
}

/// POLYDATA and IMAGE from pyigtl reach camreg with their points, triangles and pixels
/// exact. (pyigtl 0.3 packs vertex cells in the wrong byte order and no attributes: it sends
/// points and polygons here.)
#[test]
fn pyigtl_sends_polydata_and_image_to_camreg() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("messages.jsonl");
    let port = free_port().to_string();
    let mut listener = listen(&port, "2", "30", &out).spawn().unwrap();
    let script = pyigtl_client(
        &port,
        r#"pts = np.array([[0, 0, 0], [10.25, 0, 0], [0, 20.5, -3.125], [7, 8, 9.0625]], dtype=np.float32)
polys = np.array([3, 0, 1, 2, 3, 1, 3, 2], dtype=np.uint32)
c.send_message(pyigtl.PolyDataMessage(points=pts, polygons=polys, device_name="MeshPy"), wait=True)
img = (np.arange(3 * 4 * 3) % 251).astype(np.uint8).reshape(1, 3, 4, 3)  # k, j, i, rgb
m = np.array([[0.5, 0, 0, 10], [0, 0.5, 0, 20], [0, 0, 2, 30], [0, 0, 0, 1]])
c.send_message(pyigtl.ImageMessage(img[:, :, :, :], ijk_to_world_matrix=m, device_name="ImgPy"), wait=True)
"#,
    );
    let o = Command::new(&py).args(["-c", &script]).output().unwrap();
    assert!(
        o.status.success(),
        "python: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(listener.wait().unwrap().code(), Some(0));
    let lines = common::read_json_lines(&out);
    assert_eq!(lines[0]["type"], "POLYDATA");
    let pts: Vec<[f32; 3]> = serde_json::from_value(lines[0]["points"].clone()).unwrap();
    assert_eq!(
        pts,
        vec![
            [0.0, 0.0, 0.0],
            [10.25, 0.0, 0.0],
            [0.0, 20.5, -3.125],
            [7.0, 8.0, 9.0625]
        ]
    );
    let polys: Vec<Vec<u32>> = serde_json::from_value(lines[0]["polygons"].clone()).unwrap();
    assert_eq!(polys, vec![vec![0, 1, 2], vec![1, 3, 2]]);
    assert_eq!(lines[1]["type"], "IMAGE");
    assert_eq!(lines[1]["size"], serde_json::json!([4, 3, 1]));
    assert_eq!(lines[1]["components"], 3);
    use base64::Engine as _;
    let px = base64::engine::general_purpose::STANDARD
        .decode(lines[1]["pixels_base64"].as_str().unwrap())
        .unwrap();
    let want: Vec<u8> = (0..36u32).map(|v| (v % 251) as u8).collect();
    assert_eq!(px, want);
    // the columns as sent, the centre of the 4×3×1 image: (1.5, 1, 0) mapped
    let m: Vec<f32> = serde_json::from_value(lines[1]["matrix"].clone()).unwrap();
    assert_eq!(
        m,
        vec![0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 2.0, 10.75, 20.5, 30.0]
    );
}

/// A POLYDATA unpack as the OpenIGTLink library lays the body out (points, cells, attributes),
/// patched into pyigtl for the test: pyigtl 0.3 does not register POLYDATA for receiving, and
/// its own `_unpack_content` indexes a `struct.Struct` and cannot run.
const PYIGTL_POLYDATA_UNPACK: &str = r#"
import struct, numpy as np, pyigtl
def _unpack(self, content):
    h = struct.unpack(">10I", content[:40]); at = 40
    self.points = np.frombuffer(content[at:at + 12 * h[0]], dtype=">f4").reshape(-1, 3); at += 12 * h[0]
    lists = []
    for k in range(4):
        size = h[2 + 2 * k]
        lists.append(np.frombuffer(content[at:at + size], dtype=">u4")); at += size
    self.vertices, self.lines, self.polygons, self.triangle_strips = lists
    heads = [struct.unpack(">BBI", content[at + 6 * i:at + 6 * i + 6]) for i in range(h[9])]; at += 6 * h[9]
    names, start = [], at
    for _ in heads:
        end = content.index(b"\0", at); names.append(content[at:end].decode()); at = end + 1
    at += (at - start) % 2
    self.attributes = {}
    for (kind, comps, n), name in zip(heads, names):
        count = n * (comps if kind & 0x0F == 0 else (9 if kind & 0x0F == 3 else 3))
        self.attributes[name] = np.frombuffer(content[at:at + 4 * count], dtype=">f4"); at += 4 * count
pyigtl.PolyDataMessage._unpack_content = _unpack
pyigtl.messages.message_type_to_class_constructor["POLYDATA"] = pyigtl.PolyDataMessage
"#;

/// camreg's POLYDATA (a cloud with its scalar) and IMAGE (a capture's colour frame) reach
/// pyigtl with identical points, scalar and pixels.
#[test]
fn camreg_sends_polydata_and_image_to_pyigtl() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    // a cloud with a named scalar, written by camreg itself
    let cloud = dir.path().join("cloud.ply");
    let pts: Vec<camreg::geometry::Point3> = (0..50)
        .map(|i| {
            camreg::geometry::Point3::new(i as f64 * 1.5, (i * i) as f64 * 0.25, -2.0 * i as f64)
        })
        .collect();
    let mut c = camreg::cloud::PointCloud::from_points(pts.clone());
    c.scalars = vec![(
        "distance_to_skin_mm".into(),
        (0..50).map(|i| i as f64 / 8.0).collect(),
    )];
    camreg::io::write_cloud(
        &cloud,
        &c,
        camreg::io::WriteOptions {
            ascii: false,
            force: false,
        },
    )
    .unwrap();
    let cap = small_capture(dir.path());
    let port = free_port();
    let pyigtl = PyigtlServer::start(
        &py,
        port,
        PYIGTL_POLYDATA_UNPACK,
        r#"p, i = got["Head"], got["Camera"]
out = {"points": p.points.astype(float).tolist(), "vertices": p.vertices.tolist(),
       "scalar": {k: v.astype(float).tolist() for k, v in p.attributes.items()},
       "shape": list(i.image.shape), "pixels": base64.b64encode(i.image.tobytes()).decode(),
       "ijk_to_world": i.ijk_to_world_matrix.tolist()}"#,
    );
    let port = port.to_string();
    let args = [
        "igtl",
        "send",
        "--port",
        &port,
        "--device",
        "Head",
        "--polydata",
        s(&cloud),
        "--image",
        s(&cap),
        "--frame",
        "1",
        "--image-device",
        "Camera",
    ];
    let r = pyigtl.result_after(&args);
    let got: Vec<[f64; 3]> = serde_json::from_value(r["points"].clone()).unwrap();
    let want: Vec<[f64; 3]> = pts
        .iter()
        .map(|p| [p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64])
        .collect();
    assert_eq!(got, want);
    // one vertex cell per point
    let v: Vec<u32> = serde_json::from_value(r["vertices"].clone()).unwrap();
    assert_eq!(v, (0..50u32).flat_map(|i| [1, i]).collect::<Vec<_>>());
    let sc: Vec<f64> = serde_json::from_value(r["scalar"]["distance_to_skin_mm"].clone()).unwrap();
    assert_eq!(sc, (0..50).map(|i| i as f64 / 8.0).collect::<Vec<_>>());
    // the colour frame, pixel for pixel, k × j × i × RGB
    let capture = camreg::capture::Capture::open(&cap).unwrap();
    let rgb = image::open(cap.join(capture.manifest.frames[1].rgb.as_ref().unwrap()))
        .unwrap()
        .to_rgb8();
    assert_eq!(r["shape"], serde_json::json!([1, 48, 64, 3]));
    use base64::Engine as _;
    let px = base64::engine::general_purpose::STANDARD
        .decode(r["pixels"].as_str().unwrap())
        .unwrap();
    assert_eq!(px, rgb.into_raw());
    // placed at the camera: the image's centre 300 mm along its optical axis
    let m: Vec<Vec<f64>> = serde_json::from_value(r["ijk_to_world"].clone()).unwrap();
    let cam = capture.base_from_cam(1).unwrap();
    let iso = cam.iso();
    let z = iso.rotation * nalgebra::Vector3::z();
    let centre = iso.translation.vector + z * 300.0;
    let pixel = 300.0 / capture.manifest.intrinsics.fx;
    let origin = centre - iso.rotation * nalgebra::Vector3::new(31.5 * pixel, 23.5 * pixel, 0.0);
    for k in 0..3 {
        assert!(
            (m[k][3] - origin[k]).abs() < 1e-3,
            "origin {k}: {} vs {}",
            m[k][3],
            origin[k]
        );
    }
}

/// A malformed POLYDATA or IMAGE is refused with a message that names what is wrong.
#[test]
fn malformed_polydata_and_image_are_refused() {
    use camreg::igtl::{encode, Body, Image, Message, PolyData};
    let decode = |b: &[u8], max: u64| camreg::igtl::parse(b, max).map(|(m, _)| m);
    let p = PolyData::of(
        &[camreg::geometry::Point3::new(1.0, 2.0, 3.0); 3],
        &[[0, 1, 2]],
        None,
    );
    let bytes = encode(&Message::new("M", Body::PolyData(p.clone())));
    let back = decode(&bytes, camreg::igtl::DEFAULT_MAX_BODY).unwrap();
    assert_eq!(back.body, Body::PolyData(p));
    // an index past the points
    let bad = PolyData {
        polygons: vec![vec![0, 1, 7]],
        ..PolyData::of(&[camreg::geometry::Point3::origin(); 3], &[], None)
    };
    let e = decode(&encode(&Message::new("M", Body::PolyData(bad))), 1 << 20).unwrap_err();
    assert!(e.to_string().contains("index 7"), "{e}");
    // pixels short of what the header says
    let mut img = Image::frame(
        4,
        3,
        3,
        camreg::igtl::image::UINT8,
        vec![0; 36],
        &camreg::geometry::Iso3::identity(),
        1.0,
        100.0,
        camreg::igtl::image::RAS,
    );
    let ok = encode(&Message::new("I", Body::Image(img.clone())));
    assert_eq!(decode(&ok, 1 << 20).unwrap().body, Body::Image(img.clone()));
    img.data.truncate(30);
    let e = decode(&encode(&Message::new("I", Body::Image(img))), 1 << 20).unwrap_err();
    assert!(e.to_string().contains("pixel bytes"), "{e}");
}

#[test]
fn camreg_track_streams_the_tracked_pose_and_state_to_pyigtl() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, result) = crate::track::registered_head(d);
    let seq = d.join("seq");
    let o = camreg(&[
        "simulate",
        "--rgbd",
        "--frames",
        "12",
        "--width",
        "320",
        "--height",
        "240",
        "--out",
        s(&seq),
        "-q",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let port = free_port();
    let pyigtl = PyigtlServer::start(
        &py,
        port,
        "",
        r#"out = {"matrix": [[float(x) for x in row] for row in got["CTToBase"].matrix], "string": got["TrackingState"].string}"#,
    );
    let out = d.join("track.jsonl");
    let hp = format!("127.0.0.1:{port}");
    let result = pyigtl.result_after(&[
        "track",
        "--registration",
        s(&result),
        "--ct",
        s(&sim.join("ct.nii.gz")),
        "--capture",
        s(&seq),
        "--igtl",
        &hp,
        "--out",
        s(&out),
        "--force",
        "-q",
    ]);
    assert_eq!(result["string"], "tracking");
    // the matrix is one frame's T_base_ct in Slicer's RAS, as the protocol's f32 carries it
    let m: [[f64; 4]; 4] = serde_json::from_value(result["matrix"].clone()).unwrap();
    let lines = common::read_json_lines(&out);
    let off: Vec<f64> = lines[..lines.len() - 1]
        .iter()
        .map(|l| {
            let t = camreg::io::json::iso_from_value(&l["T_base_ct"], "tracked").unwrap();
            let ras = camreg::igtl::base_from_ras_rows(&t);
            ras.iter()
                .flatten()
                .zip(m.iter().flatten())
                .map(|(a, b)| ((*a as f32) as f64 - *b).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    // as f32 carries them (pyigtl rounds its own way in the last bits of a float64)
    assert!(
        off.iter().any(|&d| d < 1e-9),
        "{m:?} is no frame's pose: {off:?}"
    );
}
