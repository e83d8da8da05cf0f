//! OpenIGTLink against an independent implementation, `pyigtl` (PyPI): a TRANSFORM and a STRING
//! each way, compared bit-exact. `.ci/run` installs pyigtl in a venv and points
//! CAMREG_PYTHON at it; elsewhere the tests skip when no Python with pyigtl is found.

mod common;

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

#[test]
fn pyigtl_sends_to_camreg() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("messages.jsonl");
    let port = free_port().to_string();
    let mut listener = listen(&port, "2", "30", &out).spawn().unwrap();
    let script = format!(
        r#"
import sys, time, numpy as np, pyigtl
c = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port={port})
t0 = time.time()
while not c.is_connected() and time.time() - t0 < 20:
    time.sleep(0.05)
assert c.is_connected(), "no connection"
m = np.array({matrix:?})
c.send_message(pyigtl.TransformMessage(m, device_name="FromPy"), wait=True)
c.send_message(pyigtl.StringMessage({text:?}, device_name="TextPy"), wait=True)
time.sleep(0.5)
c.stop()
"#,
        matrix = MATRIX,
        text = TEXT,
    );
    let o = Command::new(&py).args(["-c", &script]).output().unwrap();
    assert!(
        o.status.success(),
        "python: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let status = listener.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["type"], "TRANSFORM");
    assert_eq!(lines[0]["device"], "FromPy");
    let m: [[f64; 4]; 4] = serde_json::from_value(lines[0]["matrix"].clone()).unwrap();
    assert_eq!(m, as_sent(), "matrix not bit-exact");
    assert_eq!(lines[1]["type"], "STRING");
    assert_eq!(lines[1]["string"], TEXT);
}

#[test]
fn camreg_sends_to_pyigtl() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let script = format!(
        r#"
import json, time, pyigtl
s = pyigtl.OpenIGTLinkServer(port={port}, local_server=True)
print("ready", flush=True)
got = {{}}
t0 = time.time()
while len(got) < 2 and time.time() - t0 < 30:
    for m in s.get_latest_messages():
        got[m.device_name] = m
    time.sleep(0.02)
out = {{"matrix": [[float(x) for x in row] for row in got["ToPy"].matrix], "string": got["TextToPy"].string}}
print(json.dumps(out), flush=True)
s.stop()
"#
    );
    let mut server = Command::new(&py)
        .args(["-c", &script])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(server.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let t = dir.path().join("t.json");
    std::fs::write(&t, serde_json::json!({ "matrix": MATRIX }).to_string()).unwrap();
    let port = port.to_string();
    // pyigtl's server serves one connection: both messages go on one.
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
    let mut ok = false;
    for _ in 0..50 {
        let o = camreg(&args);
        if o.status.success() {
            ok = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(ok, "camreg could not send {args:?}");
    let result: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    server.wait().unwrap();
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
