//! The hostile sweep (issue 16): every value option of every command that works on files is
//! given boundary values (zero, negative, huge, NaN, the largest integer) on top of a valid
//! invocation. Each run must end with exit 0, 1 or 2 — never a panic, an abort or a signal —
//! within the hang bound, and a run that fails (2) must leave its output unwritten. The options
//! are read from each command's own `--help`, so a new option is swept without a new test.

mod common;
use common::{s, stderr};

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const HOSTILE: &[&str] = &["0", "-1", "1e300", "nan", "18446744073709551615"];
/// Options that name outputs, the network or free text: not swept.
const SKIP: &[&str] = &[
    "out",
    "aligned-out",
    "inliers-out",
    "report",
    "stats",
    "host",
    "port",
    "igtl",
    "device",
    "string",
    "string-device",
    "init-key",
    "key",
];
/// A run still going after this is a hang (no timing is asserted below it).
const HANG: Duration = Duration::from_secs(120);

/// The value options `--name <VALUE>` of a command, from its help.
fn value_options(cmd: &[&str]) -> Vec<String> {
    let o = common::camreg(&[cmd, &["--help"]].concat());
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l
                .strip_prefix("-o, ")
                .or(l.strip_prefix("-q, "))
                .unwrap_or(l);
            let rest = l.strip_prefix("--")?;
            let (name, after) = rest.split_once(' ')?;
            after
                .trim_start()
                .starts_with('<')
                .then(|| name.to_string())
        })
        .filter(|n| !SKIP.contains(&n.as_str()))
        .collect()
}

/// Runs camreg in `cwd`, killing it past the hang bound; `None` when it hung.
fn run(args: &[String], cwd: &Path) -> Option<std::process::Output> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_camreg"))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return Some(child.wait_with_output().unwrap());
        }
        if t.elapsed() > HANG {
            let _ = child.kill();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `base` with `--opt=value` set (replacing the base's own value); the `=` form lets clap take
/// a negative number as the value rather than as a flag.
fn with(base: &[String], opt: &str, value: &str) -> Vec<String> {
    let flag = format!("--{opt}");
    let mut a = base.to_vec();
    if let Some(i) = a.iter().position(|x| *x == flag) {
        a.drain(i..i + 2);
    }
    a.push(format!("{flag}={value}"));
    a
}

fn json(p: &Path, v: serde_json::Value) -> PathBuf {
    std::fs::write(p, serde_json::to_vec(&v).unwrap()).unwrap();
    p.to_path_buf()
}

#[test]
fn every_value_option_of_every_file_command_ends_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let case = d.join("case");
    let o = common::camreg(&[
        "bench-case",
        "--out",
        s(&case),
        "--head-points",
        "3000",
        "--ct-points",
        "6000",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cloud = case.join("intraop.ply");
    let mesh = case.join("ct_skin_mesh.ply");
    // a small CT: a box of soft tissue in air
    let mut data = vec![-1000.0f32; 24 * 24 * 20];
    for z in 4..16 {
        for y in 5..19 {
            for x in 5..19 {
                data[(z * 24 + y) * 24 + x] = 40.0;
            }
        }
    }
    let v = camreg::ct::Volume::from_affine(
        [24, 24, 20],
        &nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(2.0, 2.0, 2.5)),
        camreg::geometry::Point3::origin(),
        data,
        "sweep",
    )
    .unwrap();
    let ct = d.join("ct.nii");
    camreg::ct::nifti_write::write(&ct, &v, false).unwrap();
    let eye = serde_json::json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]);
    let reg = json(
        &d.join("reg.json"),
        serde_json::json!({"T_base_ct": [[0,-1,0,400],[1,0,0,0],[0,0,1,200],[0,0,0,1]], "verdict": "ok"}),
    );
    let tool = json(
        &d.join("tool.json"),
        serde_json::json!({"T_flange_tool": [[1,0,0,0],[0,1,0,0],[0,0,1,150],[0,0,0,1]]}),
    );
    let plan = json(
        &d.join("plan.json"),
        serde_json::json!({"entry_ct": [10.0, 20.0, 80.0], "target_ct": [10.0, 20.0, 30.0], "standoff_mm": 15.0}),
    );
    let hand_eye = json(
        &d.join("he.json"),
        serde_json::json!({ "T_flange_cam": eye }),
    );
    let board_pose = json(
        &d.join("board.json"),
        serde_json::json!({"T_base_target": [[1,0,0,600],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}),
    );
    let board =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("calib-targets/chessboard-9x6-25mm.toml");
    // an RGB and an RGB-D capture, small, for reconstruct's stereo and fusion options
    let (rgb, rgbd) = (d.join("rgb"), d.join("rgbd"));
    for (dir, extra) in [
        (
            &rgb,
            &["--width", "128", "--height", "96", "--views", "4"][..],
        ),
        (
            &rgbd,
            &["--rgbd", "--width", "64", "--height", "48", "--views", "3"][..],
        ),
    ] {
        let o = common::camreg(&[&["simulate", "--out", s(dir), "-q"][..], extra].concat());
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let out = |ext: &str| d.join(format!("out.{ext}"));
    let c = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let commands: Vec<(Vec<&str>, Vec<String>, PathBuf)> = vec![
        (vec!["cloud", "info"], c(&[s(&cloud)]), out("none")),
        (
            vec!["cloud", "downsample"],
            c(&[s(&cloud), "--leaf-mm", "2", "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "outliers"],
            c(&[
                s(&cloud),
                "--radius-mm",
                "3",
                "--min-neighbors",
                "3",
                "--out",
                s(&out("ply")),
            ]),
            out("ply"),
        ),
        (
            vec!["cloud", "outliers"],
            c(&[
                s(&cloud),
                "--k",
                "8",
                "--std-ratio",
                "2",
                "--out",
                s(&out("ply")),
            ]),
            out("ply"),
        ),
        (
            vec!["cloud", "normals"],
            c(&[s(&cloud), "--k", "10", "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "plane"],
            c(&[s(&cloud), "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "sphere"],
            c(&[s(&cloud), "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "cluster"],
            c(&[s(&cloud), "--tolerance-mm", "4", "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "crop"],
            c(&[s(&cloud), "--sphere", "0,0,0,500", "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["cloud", "convert"],
            c(&[s(&cloud), "--out", s(&out("pcd"))]),
            out("pcd"),
        ),
        (vec!["ct", "info"], c(&[s(&ct)]), out("none")),
        (
            vec!["ct", "skin"],
            c(&[s(&ct), "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["align"],
            c(&[
                "--source",
                s(&cloud),
                "--target",
                s(&mesh),
                "--init",
                s(&case.join("transform.json")),
                "--init-key",
                "T_init",
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["position"],
            c(&[
                "--registration",
                s(&reg),
                "--tool",
                s(&tool),
                "--plan",
                s(&plan),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["presets"],
            c(&[
                "--head-centre",
                "600,0,100",
                "--hand-eye",
                s(&hand_eye),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["calibrate", "board"],
            c(&[s(&board), "--out", s(&out("svg"))]),
            out("svg"),
        ),
        (
            vec!["calibrate", "plan"],
            c(&[
                "--board",
                s(&board),
                "--board-pose",
                s(&board_pose),
                "--hand-eye",
                s(&hand_eye),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["reconstruct"],
            c(&[s(&rgb), "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["reconstruct"],
            c(&[s(&rgbd), "--out", s(&out("ply"))]),
            out("ply"),
        ),
        (
            vec!["simulate"],
            c(&[
                "--out",
                s(&d.join("sim")),
                "--rgbd",
                "--views",
                "3",
                "--width",
                "64",
                "--height",
                "48",
            ]),
            d.join("sim/manifest.json"),
        ),
        (
            vec!["bench-case"],
            c(&[
                "--out",
                s(&d.join("case2")),
                "--head-points",
                "2000",
                "--ct-points",
                "4000",
            ]),
            d.join("case2/transform.json"),
        ),
    ];
    let mut runs = 0;
    let mut bad = Vec::new();
    for (cmd, base, output) in &commands {
        let base: Vec<String> = cmd
            .iter()
            .map(|x| x.to_string())
            .chain(base.iter().cloned())
            .chain(["-q".to_string()])
            .collect();
        // the base itself must work, or the sweep only tests one error path
        let o = run(&base, d).unwrap();
        assert!(
            matches!(o.status.code(), Some(0 | 1)),
            "{base:?}: {}",
            stderr(&o)
        );
        let _ = std::fs::remove_file(output);
        let _ = std::fs::remove_dir_all(d.join("case2"));
        let _ = std::fs::remove_dir_all(d.join("sim"));
        for opt in value_options(cmd) {
            for v in HOSTILE {
                let args = with(&base, &opt, v);
                runs += 1;
                let Some(o) = run(&args, d) else {
                    bad.push(format!("{args:?}: still running after {HANG:?}"));
                    continue;
                };
                let err = stderr(&o);
                match o.status.code() {
                    Some(0 | 1) => {}
                    Some(2) if output.exists() => {
                        bad.push(format!("{args:?}: failed but left {}", output.display()))
                    }
                    Some(2) => {}
                    code => bad.push(format!("{args:?}: exit {code:?}: {err}")),
                }
                if err.contains("panicked") {
                    bad.push(format!("{args:?}: {err}"));
                }
                let _ = std::fs::remove_file(output);
                let _ = std::fs::remove_dir_all(d.join("case2"));
                let _ = std::fs::remove_dir_all(d.join("sim"));
            }
        }
    }
    eprintln!("{runs} hostile runs");
    assert!(runs > 200, "only {runs} runs: is --help parsed?");
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
