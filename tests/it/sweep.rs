//! The hostile sweep (issue 16): every value option of every command that works on files is
//! given boundary values (zero, negative, huge, NaN, the largest integer) on top of a valid
//! invocation. Each run must end with exit 0, 1 or 2 — never a panic, an abort or a signal —
//! within the hang bound, and a run that fails (2) must leave its output unwritten. The options
//! are read from each command's own `--help`, so a new option is swept without a new test.
//!
//! The default suite gives every option one of the five values, in turn (so each value meets a
//! fifth of the options and every option meets one), as two tests of half the commands each
//! that the harness runs side by side; the full sweep, every value on every
//! option, is `#[ignore]`d for its length and run by `tools/long_tests.sh`.

use crate::common;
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
/// Options that only seed a long run (eval positions; `demo`, whose only option is its seed, is
/// left out): a `u64` parse, and
/// each accepted value would repeat a run of many seconds.
const SEED_ONLY_SLOW: &[&str] = &["seed"];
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

/// A pose as the 16 row-major numbers of a pose-file line.
fn rows(p: &camreg::geometry::Iso3) -> String {
    let m = p.to_homogeneous();
    (0..4)
        .flat_map(|r| (0..4).map(move |c| format!("{:.9}", m[(r, c)])))
        .collect::<Vec<_>>()
        .join(" ")
}

/// A loopback port nobody listens on when this returns.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// A peer that accepts every connection and reads it to the end (for `igtl send`).
fn drain() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for c in l.incoming().flatten() {
            std::thread::spawn(move || {
                let _ = std::io::copy(&mut &c, &mut std::io::sink());
            });
        }
    });
    port
}

fn json(p: &Path, v: serde_json::Value) -> PathBuf {
    std::fs::write(p, serde_json::to_vec(&v).unwrap()).unwrap();
    p.to_path_buf()
}

/// Every option, one hostile value each, taken in turn: the commands in two parts of about equal
/// time (up to the simulator's `capture`, and the rest), two tests the harness runs side by side,
/// each option meeting the value it meets in one pass over all of them.
#[test]
fn every_value_option_of_every_file_command_ends_cleanly_first_half() {
    sweep(Values::OneEach, Some(0));
}

/// The other half of [`every_value_option_of_every_file_command_ends_cleanly_first_half`].
#[test]
fn every_value_option_of_every_file_command_ends_cleanly_second_half() {
    sweep(Values::OneEach, Some(1));
}

/// Every option with every hostile value.
#[test]
#[ignore = "full size (every value on every option, ≈ 5 min on 2 cores): tools/long_tests.sh"]
fn every_value_option_with_every_hostile_value_ends_cleanly() {
    sweep(Values::All, None);
}

/// How many of [`HOSTILE`] each option is given.
#[derive(Clone, Copy, PartialEq)]
enum Values {
    /// one, the next in turn from option to option
    OneEach,
    /// all of them
    All,
}

/// The sweep over every command, or over the first (`Some(0)`: up to the simulator's `capture`)
/// or the second part of them (`Some(1)`); the options of the commands left out still take their
/// turn of the values.
fn sweep(values: Values, half: Option<usize>) {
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
        common::simulate(dir, extra);
    }
    // a head capture that registers, for register's options
    let head = d.join("head");
    let o = common::camreg(&[
        "simulate",
        "--out",
        s(&head),
        "--rgbd",
        "--width",
        "160",
        "--height",
        "120",
        "--views",
        "6",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // a short tracking stream of the same head, and a registration of it (its true pose, ok)
    let stream = d.join("stream");
    let o = common::camreg(&[
        "simulate",
        "--out",
        s(&stream),
        "--rgbd",
        "--frames",
        "3",
        "--width",
        "160",
        "--height",
        "120",
        "--step-mm",
        "2",
        "--step-at-s",
        "0.05",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let tracked_reg = json(
        &d.join("tracked_reg.json"),
        serde_json::json!({
            "T_base_ct": common::read_json(&stream.join("truth.json"))["T_base_ct"],
            "verdict": "ok",
        }),
    );
    // hand-eye pose pairs, pivot poses and a bracket cloud for the other calibrations
    let set = camreg::sim::handeye::handeye_set(5, 12, 0.0, 0.0);
    let (robot, target) = (d.join("robot.txt"), d.join("target.txt"));
    let lines = |v: &[camreg::geometry::Iso3]| v.iter().map(rows).collect::<Vec<_>>().join("\n");
    std::fs::write(&robot, lines(&set.base_from_flange)).unwrap();
    std::fs::write(&target, lines(&set.cam_from_target)).unwrap();
    let pivot = d.join("pivot.txt");
    let tip = nalgebra::Vector3::new(2.0, -1.0, 120.0);
    let pivot_poses: Vec<_> = (0..10)
        .map(|i| {
            let r = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(
                0.3 * ((i % 3) as f64 - 1.0),
                0.25 * ((i % 4) as f64 - 1.5),
                0.4 * i as f64,
            ));
            camreg::geometry::Iso3::from_parts(
                (nalgebra::Vector3::new(500.0, 20.0, 100.0) - r * tip).into(),
                r,
            )
        })
        .collect();
    std::fs::write(&pivot, lines(&pivot_poses)).unwrap();
    let bracket = d.join("bracket.ply");
    let arms = [90.0, 60.0, 40.0];
    let mut pts = Vec::new();
    for face in 0..3 {
        let (a, b) = ((face + 1) % 3, (face + 2) % 3);
        for i in 0..30 {
            for j in 0..30 {
                let mut p = nalgebra::Vector3::new(10.0, -5.0, 500.0);
                p[a] += arms[a] * (i as f64 + 0.5) / 30.0;
                p[b] += arms[b] * (j as f64 + 0.5) / 30.0;
                pts.push(camreg::geometry::Point3::from(p));
            }
        }
    }
    camreg::io::write_cloud(
        &bracket,
        &camreg::cloud::PointCloud::from_points(pts),
        camreg::io::WriteOptions::default(),
    )
    .unwrap();
    let measured = d.join("measured.txt");
    std::fs::write(
        &measured,
        "1 0 0 400  0 -1 0 0  0 0 -1 210  0 0 0 1\n1 0 0 401  0 -1 0 0  0 0 -1 210  0 0 0 1\n",
    )
    .unwrap();
    // the small RGB-D capture as a folder import: its images, a pose file and a camera file
    let m = camreg::capture::Capture::open(&rgbd).unwrap();
    let poses = d.join("poses.txt");
    std::fs::write(
        &poses,
        lines(
            &m.base_from_flange
                .iter()
                .map(|p| *p.iso())
                .collect::<Vec<_>>(),
        ),
    )
    .unwrap();
    let camera = d.join("camera.json");
    std::fs::write(&camera, serde_json::to_vec(&m.manifest.intrinsics).unwrap()).unwrap();
    let sink = drain().to_string();
    let quiet_port = free_port().to_string();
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
        (
            vec!["capture"],
            c(&[
                "--backend",
                "sim",
                "--rgbd",
                "--views",
                "3",
                "--width",
                "64",
                "--height",
                "48",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/manifest.json"),
        ),
        (
            vec!["capture"],
            c(&[
                "--backend",
                "files",
                "--images",
                s(&rgbd.join("rgb")),
                "--depth",
                s(&rgbd.join("depth")),
                "--depth-unit-mm",
                "0.1",
                "--poses",
                s(&poses),
                "--camera",
                s(&camera),
                "--hand-eye",
                s(&hand_eye),
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/manifest.json"),
        ),
        (
            vec!["calibrate", "detect"],
            c(&[
                "--board",
                s(&Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("calib-targets/charuco-5x7-40mm-6x6.toml")),
                "--images",
                s(&rgb.join("rgb/000.png")),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["register"],
            c(&[
                "--capture",
                s(&head),
                "--ct",
                s(&head.join("ct_skin.ply")),
                "--targets",
                s(&head.join("targets_ct.csv")),
                "--truth",
                s(&head.join("truth.json")),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["calibrate", "hand-eye"],
            c(&[
                "--target-poses",
                s(&target),
                "--robot-poses",
                s(&robot),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["calibrate", "pivot"],
            c(&["--poses", s(&pivot), "--out", s(&out("json"))]),
            out("json"),
        ),
        (
            vec!["calibrate", "bracket"],
            c(&[
                "--cloud",
                s(&bracket),
                "--arms",
                "90,60,40",
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["igtl", "send"],
            c(&["--device", "d", "--string", "hi", "--port", &sink]),
            out("none"),
        ),
        (
            vec!["igtl", "listen"],
            c(&[
                "--port",
                &quiet_port,
                "--timeout-s",
                "0.2",
                "--out",
                s(&out("jsonl")),
            ]),
            out("jsonl"),
        ),
        (
            vec!["eval", "placement"],
            c(&[
                "--registration",
                s(&reg),
                "--plan",
                s(&plan),
                "--measured",
                s(&measured),
                "--out",
                s(&out("json")),
            ]),
            out("json"),
        ),
        (
            vec!["eval", "stability"],
            c(&[
                "--runs",
                "1",
                "--positions",
                "supine",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/stability.json"),
        ),
        (
            vec!["eval", "positions"],
            c(&[
                "--methods",
                "mark",
                "--untilted",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/positions.json"),
        ),
        (
            vec!["eval", "images"],
            c(&[
                "--views",
                "6",
                "--repeats",
                "1",
                "--width",
                "160",
                "--height",
                "120",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/images.json"),
        ),
        (
            vec!["eval", "representation"],
            c(&[
                "--levels",
                "1",
                "--width",
                "64",
                "--height",
                "48",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/representation.json"),
        ),
        (
            vec!["track"],
            c(&[
                "--registration",
                s(&tracked_reg),
                "--ct",
                s(&stream.join("ct_skin.ply")),
                "--targets",
                s(&stream.join("targets_ct.csv")),
                "--capture",
                s(&stream),
                "--out",
                s(&d.join("track.jsonl")),
            ]),
            d.join("track.jsonl"),
        ),
        (
            vec!["eval", "tracking"],
            c(&[
                "--still-frames",
                "2",
                "--frames",
                "2",
                "--width",
                "96",
                "--height",
                "72",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/tracking.json"),
        ),
        (
            vec!["eval", "error-budget"],
            c(&[
                "--runs",
                "1",
                "--width",
                "160",
                "--height",
                "120",
                "--out",
                s(&d.join("sim")),
            ]),
            d.join("sim/summary.json"),
        ),
    ];
    let mut runs = 0;
    let mut options = 0;
    let mut bad = Vec::new();
    // the two parts: the file commands, the simulator and its capture (≈ 35 s); the imports, the
    // calibrations, the network and the evaluations (≈ 33 s)
    let split = 1 + commands
        .iter()
        .position(|(cmd, _, _)| cmd[..] == ["capture"])
        .unwrap();
    for (k, (cmd, base, output)) in commands.iter().enumerate() {
        let slow = matches!(cmd[..], ["eval", "positions"]);
        let swept = |opt: &String| !(slow && SEED_ONLY_SLOW.contains(&opt.as_str()));
        if half.is_some_and(|h| (k >= split) != (h == 1)) {
            options += value_options(cmd).iter().filter(|o| swept(o)).count();
            continue;
        }
        let started = Instant::now();
        let runs_before = runs;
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
        for opt in value_options(cmd).into_iter().filter(|o| swept(o)) {
            let given: &[&str] = match values {
                Values::All => HOSTILE,
                Values::OneEach => std::slice::from_ref(&HOSTILE[options % HOSTILE.len()]),
            };
            options += 1;
            for v in given {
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
        eprintln!(
            "{}: {} hostile runs, {:.1} s",
            cmd.join(" "),
            runs - runs_before,
            started.elapsed().as_secs_f64()
        );
    }
    eprintln!("{runs} hostile runs over {options} options");
    assert!(options > 40, "only {options} options: is --help parsed?");
    if values == Values::All {
        assert_eq!(runs, options * HOSTILE.len());
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
