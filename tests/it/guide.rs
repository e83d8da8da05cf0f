//! `camreg guide` against a fake robot on loopback that streams its flange pose over OpenIGTLink
//! and moves from a start pose to the goal: at every pose the page (read from the DOM in
//! headless Chromium) and the event stream give `camreg position`'s move to 0.01 mm / 0.01°,
//! and the indicator is green exactly when the tool is within tolerance of the plan.

use crate::common;

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use camreg::geometry::Iso3;
use camreg::igtl::net::send;
use camreg::igtl::{Body, Message, Timestamp};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

use common::{camreg, read_json, s, stderr};

const TOOL_MM: f64 = 150.0;

fn write(p: &Path, v: serde_json::Value) {
    std::fs::write(p, v.to_string()).unwrap();
}

fn rows(t: &Iso3) -> serde_json::Value {
    serde_json::json!(t
        .to_homogeneous()
        .row_iter()
        .map(|r| r.iter().copied().collect::<Vec<f64>>())
        .collect::<Vec<_>>())
}

/// `camreg guide` on the files of [`set_up`] and a robot address, then `extra` options.
fn guide_args<'a>(
    files: &'a (PathBuf, PathBuf, PathBuf),
    robot: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut a = vec![
        "guide",
        "--registration",
        s(&files.0),
        "--tool",
        s(&files.1),
        "--plan",
        s(&files.2),
        "--robot",
        robot,
    ];
    a.extend_from_slice(extra);
    a
}

/// A registration whose verdict is `verdict` (CT 400 mm in front of the base, turned), a skin
/// it names, a tool 150 mm along the flange z axis and a plan from the vertex into the head.
fn set_up(d: &Path, verdict: &str) -> (PathBuf, PathBuf, PathBuf) {
    let skin = camreg::mesh::uv_sphere(camreg::geometry::Point3::new(0.0, 0.0, 0.0), 80.0, 24, 48);
    camreg::io::write_mesh(
        &d.join("skin.ply"),
        &skin,
        camreg::io::WriteOptions {
            force: true,
            ..Default::default()
        },
    )
    .unwrap();
    let (reg, tool, plan) = (
        d.join("result.json"),
        d.join("tool.json"),
        d.join("plan.json"),
    );
    let c = 0.04f64; // 0.2 mm rotation-free translation sigma, 0.2 mrad rotation
    write(
        &reg,
        serde_json::json!({
            "T_base_ct": [[0,-1,0,400],[1,0,0,0],[0,0,1,200],[0,0,0,1]],
            "verdict": verdict,
            "fine": {"converged": true, "verdict": "ok"},
            "ct": "skin.ply",
            "predicted_error": {"pose_covariance": {
                "convention": "test",
                "centre_ct": [0.0, 0.0, 0.0],
                "by_source": [["fit", [
                    [4e-8,0,0,0,0,0],[0,4e-8,0,0,0,0],[0,0,4e-8,0,0,0],
                    [0,0,0,c,0,0],[0,0,0,0,c,0],[0,0,0,0,0,c]]]]
            }}
        }),
    );
    write(
        &tool,
        serde_json::json!({"T_flange_tool": [[1,0,0,0],[0,1,0,0],[0,0,1,TOOL_MM],[0,0,0,1]]}),
    );
    write(
        &plan,
        serde_json::json!({"entry_ct": [10.0, 20.0, 80.0], "target_ct": [10.0, 20.0, 30.0], "standoff_mm": 15.0}),
    );
    (reg, tool, plan)
}

/// `camreg position` from flange pose `current`: the goal file.
fn position(
    d: &Path,
    k: usize,
    files: &(PathBuf, PathBuf, PathBuf),
    current: Option<&Iso3>,
) -> serde_json::Value {
    let out = d.join(format!("goal{k}.json"));
    let mut args = vec![
        "position".to_string(),
        "--registration".into(),
        s(&files.0).into(),
        "--tool".into(),
        s(&files.1).into(),
        "--plan".into(),
        s(&files.2).into(),
        "--out".into(),
        s(&out).into(),
    ];
    if let Some(c) = current {
        let cur = d.join(format!("current{k}.json"));
        write(&cur, serde_json::json!({ "T_base_flange": rows(c) }));
        args.extend(["--current".into(), s(&cur).to_string()]);
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = camreg(&a);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    read_json(&out)
}

fn iso(v: &serde_json::Value) -> Iso3 {
    camreg::io::json::iso_from_value(v, "test").unwrap()
}

/// The robot poses: from 40 mm and 20° off the goal towards it, then near it, inside and just
/// outside the tolerance by translation and by tilt, and at it.
fn poses(goal: &Iso3) -> Vec<Iso3> {
    let tool = Translation3::new(0.0, 0.0, TOOL_MM);
    let start = Iso3::from_parts(
        (goal.translation.vector + Vector3::new(30.0, -20.0, 18.0)).into(),
        UnitQuaternion::from_euler_angles(0.2, -0.25, 0.15) * goal.rotation,
    );
    let mut out: Vec<Iso3> = [0.0, 0.5, 0.9, 0.98]
        .iter()
        .map(|&f| start.lerp_slerp(goal, f))
        .collect();
    // the tool origin moved sideways in the tool frame, or tilted about the tool origin
    let tool_goal = goal * tool;
    let shifted = |x: f64, y: f64, z: f64| tool_goal * Translation3::new(x, y, z) * tool.inverse();
    let tilted = |deg: f64| {
        tool_goal * UnitQuaternion::from_euler_angles(deg.to_radians(), 0.0, 0.0) * tool.inverse()
    };
    out.extend([
        shifted(0.0, 1.3, 0.0),
        shifted(0.5, 0.5, 0.3),
        tilted(1.6),
        tilted(0.5),
        shifted(0.0, 0.0, -2.0),
        *goal,
    ]);
    out
}

/// The tool's offset from the planned tool pose: origin distance (mm) and axis angle (°).
fn tool_offset(flange: &Iso3, goal: &serde_json::Value) -> (f64, f64) {
    let tool = flange * Translation3::new(0.0, 0.0, TOOL_MM);
    let planned = iso(&goal["T_base_tool_goal"]);
    let d = (tool.translation.vector - planned.translation.vector).norm();
    let (a, b) = (
        tool.rotation * Vector3::z(),
        planned.rotation * Vector3::z(),
    );
    (d, a.cross(&b).norm().atan2(a.dot(&b)).to_degrees())
}

/// A fake robot: streams pose `k` (robot time k + 1 s) until the file `ack{k}` appears, then
/// the next; after the last it goes quiet until `ack-stale`, then hangs up.
fn fake_robot(l: TcpListener, poses: Vec<Iso3>, acks: PathBuf) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let (mut st, _) = l.accept().unwrap();
        let deadline = Instant::now() + Duration::from_secs(240);
        for (k, p) in poses.iter().enumerate() {
            let m: Vec<[f64; 4]> = p
                .to_homogeneous()
                .row_iter()
                .map(|r| [r[0], r[1], r[2], r[3]])
                .collect();
            let mut msg = Message::new("T_base_flange", Body::transform(&[m[0], m[1], m[2], m[3]]));
            msg.timestamp = Timestamp {
                seconds: k as u32 + 1,
                fraction: 0,
            };
            while !acks.join(format!("ack{k}")).exists() && Instant::now() < deadline {
                if send(&mut st, &msg).is_err() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        while !acks.join("ack-stale").exists() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        // hanging up ends the guide
    })
}

/// Starts `camreg guide` and returns it with the address it serves.
fn start_guide(args: &[&str]) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_camreg"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .trim_end_matches('/')
        .to_string();
    (child, url)
}

/// Reads the event stream at `url` until it ends: the JSON of every event.
fn read_events(url: &str) -> std::thread::JoinHandle<Vec<serde_json::Value>> {
    let addr = url.trim_start_matches("http://").to_string();
    std::thread::spawn(move || {
        let mut st = TcpStream::connect(&addr).unwrap();
        st.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
        st.write_all(b"GET /events HTTP/1.1\r\nHost: camreg\r\nConnection: close\r\n\r\n")
            .unwrap();
        BufReader::new(st)
            .lines()
            .map_while(|l| l.ok())
            .filter_map(|l| {
                l.strip_prefix("data: ")
                    .map(|d| serde_json::from_str(d).unwrap())
            })
            .collect()
    })
}

#[test]
fn the_guide_follows_the_robot_to_the_goal_as_position_reckons_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let files = set_up(d, "ok");
    let goal = iso(&position(d, 99, &files, None)["T_base_flange_goal"]);
    let poses = poses(&goal);
    // what `camreg position` says from each pose, and whether the tool is within 1 mm / 1°
    let expected: Vec<(f64, f64, bool)> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let g = position(d, k, &files, Some(p));
            let (tip, angle) = tool_offset(p, &g);
            assert!(
                (tip - 1.0).abs() > 0.05 && (angle - 1.0).abs() > 0.05,
                "pose {k} is too near the tolerance to test: {tip} mm, {angle}°"
            );
            (
                g["move"]["distance_mm"].as_f64().unwrap(),
                g["move"]["rotation_deg"].as_f64().unwrap(),
                tip <= 1.0 && angle <= 1.0,
            )
        })
        .collect();
    let ins = expected.iter().filter(|e| e.2).count();
    assert!(ins >= 2 && ins < poses.len() - 3, "{expected:?}");

    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let robot = format!("127.0.0.1:{}", l.local_addr().unwrap().port());
    let acks = d.join("acks");
    std::fs::create_dir(&acks).unwrap();
    let robot_thread = fake_robot(l, poses.clone(), acks.clone());
    let (mut child, url) = start_guide(&guide_args(
        &files,
        &robot,
        &["--serve", "127.0.0.1:0", "--stale-ms", "400"],
    ));
    let events = read_events(&url);

    let field = |id: &str| format!("document.getElementById('{id}').textContent");
    let mut steps = vec![serde_json::json!({"wait": common::READY, "timeout": 60})];
    for k in 0..poses.len() {
        steps.push(serde_json::json!({"wait": format!(
            "window.camregGuide && camregGuide.last && Math.abs(camregGuide.last.robot_time_s - {}) < 1e-6",
            k + 1
        ), "timeout": 60}));
        steps.push(serde_json::json!({"eval": format!(
            "[{}, {}, document.getElementById('g-indicator').getAttribute('data-state'), \
              getComputedStyle(document.getElementById('g-indicator')).backgroundColor, {}, {}]",
            field("g-distance"), field("g-rotation"), field("g-tip"), field("g-angle")
        )}));
        if k == 0 || k == poses.len() - 1 {
            // the tool axis drawn red off the plan, green on it
            steps.push(serde_json::json!({"eval": "camregViews[0].canvas.scrollIntoView(); 0"}));
            steps.push(serde_json::json!({"sleep": 0.3}));
            steps.push(serde_json::json!({"eval": common::CANVAS_RECT}));
            steps.push(serde_json::json!({"screenshot": d.join(format!("shot{k}.png"))}));
        }
        steps.push(serde_json::json!({"touch": acks.join(format!("ack{k}"))}));
    }
    steps.push(serde_json::json!({"wait": "camregGuide.state === 'stale'", "timeout": 30}));
    steps.push(serde_json::json!({"eval": "getComputedStyle(document.getElementById('g-indicator')).backgroundColor"}));
    steps.push(serde_json::json!({"touch": acks.join("ack-stale")}));
    steps.push(serde_json::json!({"wait": "camregGuide.state === 'lost'", "timeout": 30}));
    let r = common::browse(
        &format!("{url}/"),
        (1200, 1000),
        serde_json::Value::Array(steps),
    );
    let Some(r) = r else {
        // no Chromium (outside CI): the stream alone, the robot told along as the page would
        for k in 0..poses.len() {
            std::thread::sleep(Duration::from_millis(300));
            std::fs::write(acks.join(format!("ack{k}")), "").unwrap();
        }
        std::thread::sleep(Duration::from_millis(800));
        std::fs::write(acks.join("ack-stale"), "").unwrap();
        robot_thread.join().unwrap();
        let _ = child.wait();
        return;
    };
    assert_eq!(r["errors"], serde_json::json!([]), "{r}");
    let green = "rgb(26, 158, 58)";
    // the DOM readings, one per pose; the scroll and canvas rectangle after the first and last
    let mut values = r["values"].as_array().unwrap().clone();
    let last = poses.len() - 1;
    let rect_last = values.remove(last + 4);
    values.remove(last + 3);
    let rect_first = values.remove(2);
    values.remove(1);
    for (k, rect) in [(0, &rect_first), (last, &rect_last)] {
        let shot = image::open(d.join(format!("shot{k}.png")))
            .unwrap()
            .to_rgb8();
        let (_, grey) = common::colour_counts(&shot, rect);
        let (mut red, mut green) = (0, 0);
        let px = |i: usize| rect[i].as_f64().unwrap().max(0.0) as u32;
        let (x0, y0) = (px(0), px(1));
        let (x1, y1) = (
            (x0 + px(2)).min(shot.width()),
            (y0 + px(3)).min(shot.height()),
        );
        for (_, _, p) in shot
            .enumerate_pixels()
            .filter(|(x, y, _)| (x0..x1).contains(x) && (y0..y1).contains(y))
        {
            let [r, g, b] = p.0.map(i32::from);
            red += usize::from(r > g + 80 && r > b + 80);
            green += usize::from(g > r + 60 && g > b + 40);
        }
        println!("pose {k}: {grey} skin pixels, tool {red} red, {green} green");
        assert!(grey > 1000, "pose {k}: no skin drawn");
        if expected[k].2 {
            assert!(
                green > 20 && red < green / 4,
                "pose {k}: the tool is not drawn green"
            );
        } else {
            assert!(
                red > 20 && green < red / 4,
                "pose {k}: the tool is not drawn red"
            );
        }
    }
    for (k, e) in expected.iter().enumerate() {
        let v = &values[k];
        let num = |i: usize| -> f64 { v[i].as_str().unwrap().parse().unwrap() };
        assert!(
            (num(0) - e.0).abs() <= 0.01,
            "pose {k}: page says {} mm, position {} mm",
            num(0),
            e.0
        );
        assert!(
            (num(1) - e.1).abs() <= 0.01,
            "pose {k}: page says {}°, position {}°",
            num(1),
            e.1
        );
        let state = v[2].as_str().unwrap();
        assert_eq!(
            state == "in",
            e.2,
            "pose {k}: indicator {state}, expected in tolerance {}: {v}",
            e.2
        );
        assert_eq!(
            v[3].as_str() == Some(green),
            e.2,
            "pose {k}: indicator colour {}",
            v[3]
        );
        println!(
            "pose {k}: move {:.2} mm {:.2}°, tool {} mm {}°, {state}",
            e.0, e.1, v[4], v[5]
        );
    }
    assert_ne!(
        values[poses.len()].as_str(),
        Some(green),
        "a stale reading stays green"
    );

    robot_thread.join().unwrap();
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "the guide ends when the robot hangs up");
    assert!(err.contains("closed the connection"), "{err}");

    // the stream: every reading of pose k carries position's numbers; it ends "lost"
    let events = events.join().unwrap();
    for (k, e) in expected.iter().enumerate() {
        let of_k: Vec<&serde_json::Value> = events
            .iter()
            .filter(|m| {
                m["kind"] == "reading" && m["robot_time_s"].as_f64() == Some(k as f64 + 1.0)
            })
            .collect();
        assert!(!of_k.is_empty(), "no event of pose {k}");
        for m in of_k {
            assert!(
                (m["distance_mm"].as_f64().unwrap() - e.0).abs() <= 0.01,
                "pose {k}: {m}"
            );
            assert!(
                (m["rotation_deg"].as_f64().unwrap() - e.1).abs() <= 0.01,
                "pose {k}: {m}"
            );
            assert_eq!(m["in_tolerance"].as_bool(), Some(e.2), "pose {k}: {m}");
            assert!(m["bound95_mm"].as_f64().unwrap() > 0.0, "{m}");
        }
    }
    assert!(events.iter().any(|m| m["state"] == "stale"));
    assert_eq!(events.last().unwrap()["state"], "lost");
}

#[test]
fn the_guide_refuses_a_registration_that_is_not_ok() {
    let dir = tempfile::tempdir().unwrap();
    let files = set_up(dir.path(), "ambiguous");
    let o = camreg(&guide_args(
        &files,
        "127.0.0.1:9",
        &["--serve", "127.0.0.1:0"],
    ));
    assert_ne!(o.status.code(), Some(0));
    assert!(
        stderr(&o).contains("refusing to guide the robot"),
        "{}",
        stderr(&o)
    );
    // an ok registration with no robot there: a clear error, not a hang
    let files = set_up(dir.path(), "ok");
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    drop(l);
    let robot = format!("127.0.0.1:{port}");
    let o = camreg(&guide_args(&files, &robot, &["--serve", "127.0.0.1:0"]));
    assert_ne!(o.status.code(), Some(0));
    assert!(
        stderr(&o).contains(&format!("127.0.0.1:{port}")),
        "{}",
        stderr(&o)
    );
    for (bad, says) in [
        (["--tolerance-mm", "0"], "0 mm"),
        (["--tolerance-deg", "nan"], "NaN°"),
        (["--rate-hz", "1e9"], "--rate-hz"),
    ] {
        let o = camreg(&guide_args(&files, "127.0.0.1:9", &bad));
        assert_ne!(o.status.code(), Some(0), "{bad:?}");
        assert!(stderr(&o).contains(says), "{bad:?}: {}", stderr(&o));
    }
}

/// A tracker on loopback speaking to the guide as `camreg track --igtl` does: `tracking` with
/// the registered pose, then after `wait` `moved` with the head shifted `shift_mm` along base x.
fn fake_tracker(
    port: u16,
    registered: Iso3,
    shift_mm: f64,
    acks: PathBuf,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut st = loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(50))
                }
                Err(e) => panic!("no guide listening for the tracker: {e}"),
            }
        };
        let say = |st: &mut TcpStream, state: &str, t: &Iso3| {
            let ras = camreg::igtl::base_from_ras_rows(t);
            send(st, &Message::new("CTToBase", Body::transform(&ras))).unwrap();
            send(st, &Message::new("TrackingState", Body::string(state))).unwrap();
        };
        // tracking until the guide has shown an in-tolerance reading, then moved
        while !acks.join("in").exists() && Instant::now() < deadline {
            say(&mut st, "tracking", &registered);
            std::thread::sleep(Duration::from_millis(30));
        }
        let moved = Translation3::new(shift_mm, 0.0, 0.0) * registered;
        while !acks.join("done").exists() && Instant::now() < deadline {
            say(&mut st, "moved", &moved);
            std::thread::sleep(Duration::from_millis(30));
        }
    })
}

#[test]
fn the_guide_shows_at_once_that_the_tracker_says_the_patient_moved() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let files = set_up(d, "ok");
    let goal = iso(&position(d, 0, &files, None)["T_base_flange_goal"]);
    let registered = iso(&read_json(&files.0)["T_base_ct"]);
    for follow in [false, true] {
        let acks = d.join(format!("acks-{follow}"));
        std::fs::create_dir(&acks).unwrap();
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let robot = format!("127.0.0.1:{}", l.local_addr().unwrap().port());
        // the robot holds the tool on the plan until the test is done
        let robot_thread = fake_robot(l, vec![goal], acks.clone());
        let tport = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let taddr = format!("127.0.0.1:{tport}");
        let mut extra = vec!["--serve", "127.0.0.1:0", "--tracking", &taddr];
        if follow {
            extra.push("--follow");
        }
        let (mut child, url) = start_guide(&guide_args(&files, &robot, &extra));
        let events = read_events(&url);
        let tracker = fake_tracker(tport, registered, 3.0, acks.clone());
        // wait for the in-tolerance reading under `tracking`, then for the move to be read
        // the latest reading (GET /state); a connection the server cut short is asked again
        let state = |url: &str| -> serde_json::Value {
            let get = || -> std::io::Result<String> {
                let mut st = TcpStream::connect(url.trim_start_matches("http://"))?;
                st.write_all(b"GET /state HTTP/1.1\r\nHost: camreg\r\nConnection: close\r\n\r\n")?;
                let mut body = String::new();
                std::io::Read::read_to_string(&mut st, &mut body)?;
                Ok(body)
            };
            get().ok().map_or(serde_json::Value::Null, |body| {
                let json = body.split("\r\n\r\n").nth(1).unwrap_or("null");
                serde_json::from_str(json).unwrap_or(serde_json::Value::Null)
            })
        };
        let deadline = Instant::now() + Duration::from_secs(60);
        let until = |f: &dyn Fn(&serde_json::Value) -> bool| loop {
            let s = state(&url);
            if f(&s) {
                return Some(s);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(30));
        };
        let mut fail = |what: &str| -> ! {
            let _ = child.kill();
            let mut e = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut e).unwrap();
            panic!("the guide never showed {what}: {e}");
        };
        if until(&|s| {
            s["kind"] == "reading" && s["tracking"] == "tracking" && s["in_tolerance"] == true
        })
        .is_none()
        {
            fail("an in-tolerance reading while tracking");
        }
        std::fs::write(acks.join("in"), "").unwrap();
        let Some(after) = until(&|s| s["kind"] == "reading" && s["tracking"] == "moved") else {
            fail("a reading after the move")
        };
        std::fs::write(acks.join("done"), "").unwrap();
        std::fs::write(acks.join("ack0"), "").unwrap();
        std::fs::write(acks.join("ack-stale"), "").unwrap();
        tracker.join().unwrap();
        robot_thread.join().unwrap();
        let _ = child.wait();
        let events = events.join().unwrap();
        // the feed says moved (its status, or a reading that carries it: a feed sends the
        // latest of each interval) and nothing after it is in tolerance
        let moved = |e: &serde_json::Value| {
            (e["kind"] == "status" && e["state"] == "moved") || e["tracking"] == "moved"
        };
        let at = events.iter().position(moved);
        let at = at.unwrap_or_else(|| panic!("no moved in {} events", events.len()));
        assert!(
            events[at..].iter().all(|e| e["in_tolerance"] != true),
            "{events:?}"
        );
        assert_eq!(after["in_tolerance"], false, "{after}");
        if follow {
            // read against the tracked head, 3 mm off the tool that stayed on the old plan
            assert_eq!(after["followed"], true);
            assert!(
                (after["tip_mm"].as_f64().unwrap() - 3.0).abs() < 0.01,
                "{after}"
            );
        } else {
            assert_eq!(after["followed"], false);
            assert!(after["tip_mm"].as_f64().unwrap() < 0.01, "{after}");
        }
    }
}
