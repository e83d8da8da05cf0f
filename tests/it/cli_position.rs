//! `camreg position`: the flange goal from a registration, a tool calibration and a plan.

use crate::common;

use common::{camreg, expect_error, read_json, s, stderr};

fn write(p: &std::path::Path, v: serde_json::Value) {
    std::fs::write(p, v.to_string()).unwrap();
}

#[test]
fn position_puts_the_tool_on_the_planned_path() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (reg, tool, plan, cur, out) = (
        d.join("reg.json"),
        d.join("tool.json"),
        d.join("plan.json"),
        d.join("cur.json"),
        d.join("goal.json"),
    );
    // CT 400 mm in front of the base, turned 90° about z.
    write(
        &reg,
        serde_json::json!({"T_base_ct": [[0,-1,0,400],[1,0,0,0],[0,0,1,200],[0,0,0,1]], "verdict": "ok"}),
    );
    write(
        &tool,
        serde_json::json!({"T_flange_tool": [[1,0,0,0],[0,1,0,0],[0,0,1,150],[0,0,0,1]]}),
    );
    write(
        &plan,
        serde_json::json!({"entry_ct": [10.0, 20.0, 80.0], "target_ct": [10.0, 20.0, 30.0], "standoff_mm": 15.0}),
    );
    write(
        &cur,
        serde_json::json!({"T_base_flange": [[1,0,0,300],[0,-1,0,0],[0,0,-1,600],[0,0,0,1]]}),
    );
    let o = camreg(&[
        "position",
        "--registration",
        s(&reg),
        "--tool",
        s(&tool),
        "--plan",
        s(&plan),
        "--current",
        s(&cur),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let g = read_json(&out);
    let f = camreg::io::json::iso_from_value(&g["T_base_flange_goal"], "goal").unwrap();
    let tool_in_base = f * nalgebra::Translation3::new(0.0, 0.0, 150.0);
    // Target (10, 20, 30) in CT is (380, 10, 230) in base; the tool stops 15 mm short along −z_ct.
    let tip = tool_in_base.translation.vector;
    assert!(
        (tip - nalgebra::Vector3::new(380.0, 10.0, 245.0)).norm() < 1e-9,
        "{tip}"
    );
    let axis = tool_in_base.rotation * nalgebra::Vector3::z();
    assert!(
        (axis - nalgebra::Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "{axis}"
    );
    assert_eq!(g["reachable"], true);
    assert!(g["move"]["distance_mm"].as_f64().unwrap() > 0.0);
    // An unverified registration is refused; a degenerate plan is an error.
    write(
        &reg,
        serde_json::json!({"T_base_ct": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "verdict": "ambiguous"}),
    );
    let out2 = d.join("goal2.json");
    let args = [
        "position",
        "--registration",
        s(&reg),
        "--tool",
        s(&tool),
        "--plan",
        s(&plan),
        "--out",
        s(&out2),
    ];
    expect_error(&args, &out2, "refusing");
    write(
        &reg,
        serde_json::json!({"T_base_ct": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "verdict": "ok"}),
    );
    write(
        &plan,
        serde_json::json!({"entry_ct": [1.0, 1.0, 1.0], "target_ct": [1.0, 1.0, 1.0], "standoff_mm": 5.0}),
    );
    expect_error(&args, &out2, "coincide");
}

/// The safety gate (issue 16): no verdict, a fine stage that did not converge or a failed
/// anatomy check is refused by `position` and `igtl send` unless forced, and forcing is
/// recorded.
#[test]
fn acting_on_an_unverified_registration_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (reg, tool, plan) = (d.join("reg.json"), d.join("tool.json"), d.join("plan.json"));
    let eye = serde_json::json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]);
    write(&tool, serde_json::json!({ "T_flange_tool": eye }));
    write(
        &plan,
        serde_json::json!({"entry_ct": [0.0, 0.0, 50.0], "target_ct": [0.0, 0.0, 0.0], "standoff_mm": 10.0}),
    );
    for (k, (bad, says)) in [
        (serde_json::json!({ "T_base_ct": eye }), "no \"verdict\""),
        (
            serde_json::json!({"T_base_ct": eye, "verdict": "ok", "fine": {"converged": false, "verdict": "not_converged"}}),
            "did not converge",
        ),
        (
            serde_json::json!({"T_base_ct": eye, "verdict": "ok", "anatomy": {"verdict": "mirrored"}}),
            "mirrored",
        ),
        (
            serde_json::json!({"T_base_ct": eye, "verdict": "exceeds_tolerance"}),
            "exceeds_tolerance",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        write(&reg, bad);
        let out = d.join(format!("goal{k}.json"));
        let args = [
            "position",
            "--registration",
            s(&reg),
            "--tool",
            s(&tool),
            "--plan",
            s(&plan),
            "--out",
            s(&out),
        ];
        expect_error(&args, &out, says);
        expect_error(&args, &out, "--force-unverified");
        let mut forced = args.to_vec();
        forced.push("--force-unverified");
        let o = camreg(&forced);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(stderr(&o).contains("--force-unverified"), "{}", stderr(&o));
        assert_eq!(read_json(&out)["forced_unverified"], true);
        // igtl send of the same file refuses before connecting (nothing listens on the port)
        let o = camreg(&[
            "igtl",
            "send",
            "--port",
            "9",
            "--device",
            "Registration",
            "--transform",
            s(&reg),
            "--key",
            "T_base_ct",
        ]);
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains("refusing to send"), "{}", stderr(&o));
    }
}

#[test]
fn placement_errors_of_measured_poses() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (reg, plan, meas, out) = (
        d.join("reg.json"),
        d.join("plan.json"),
        d.join("measured.txt"),
        d.join("placement.json"),
    );
    write(
        &reg,
        serde_json::json!({"T_base_ct": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "verdict": "ok"}),
    );
    write(
        &plan,
        serde_json::json!({"entry_ct": [0.0, 0.0, 50.0], "target_ct": [0.0, 0.0, 0.0], "standoff_mm": 10.0}),
    );
    // The tool exactly on plan (z down, origin 10 mm above the target), then 1 mm off in x.
    std::fs::write(
        &meas,
        "1 0 0 0  0 -1 0 0  0 0 -1 10  0 0 0 1\n1 0 0 1  0 -1 0 0  0 0 -1 10  0 0 0 1\n",
    )
    .unwrap();
    let o = camreg(&[
        "eval",
        "placement",
        "--registration",
        s(&reg),
        "--plan",
        s(&plan),
        "--measured",
        s(&meas),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = read_json(&out);
    let p = r["placements"].as_array().unwrap();
    assert!(p[0]["e_p_mm"].as_f64().unwrap() < 1e-9 && p[0]["e_v_deg"].as_f64().unwrap() < 1e-9);
    assert!(
        (p[1]["e_p_mm"].as_f64().unwrap() - 1.0).abs() < 1e-9
            && (p[1]["e_t_mm"].as_f64().unwrap() - 1.0).abs() < 1e-9
    );
    assert!((r["e_p_mm"]["max"].as_f64().unwrap() - 1.0).abs() < 1e-9);
}

#[test]
fn positioning_honours_the_tracking_stream() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (reg, tool, plan, track) = (
        d.join("reg.json"),
        d.join("tool.json"),
        d.join("plan.json"),
        d.join("track.jsonl"),
    );
    let registered =
        serde_json::json!([[0, -1, 0, 400], [1, 0, 0, 0], [0, 0, 1, 200], [0, 0, 0, 1]]);
    write(
        &reg,
        serde_json::json!({"T_base_ct": registered, "verdict": "ok"}),
    );
    write(
        &tool,
        serde_json::json!({"T_flange_tool": [[1,0,0,0],[0,1,0,0],[0,0,1,150],[0,0,0,1]]}),
    );
    write(
        &plan,
        serde_json::json!({"entry_ct": [10.0, 20.0, 80.0], "target_ct": [10.0, 20.0, 30.0], "standoff_mm": 15.0}),
    );
    // the head moved 3 mm along base x since the registration
    let moved = serde_json::json!([[0, -1, 0, 403], [1, 0, 0, 0], [0, 0, 1, 200], [0, 0, 0, 1]]);
    let line = |k: usize, state: &str, t: &serde_json::Value| {
        serde_json::json!({"frame": k, "t_s": k as f64 / 30.0, "state": state, "reason": "a target moved 3.00 mm (tolerance 1 mm)", "T_base_ct": t, "max_displacement_mm": 3.0}).to_string()
    };
    let stream = |lines: &[String]| std::fs::write(&track, lines.join("\n")).unwrap();
    let args = |out: &std::path::Path, follow: bool| {
        let mut v = vec![
            "position".to_string(),
            "--registration".into(),
            s(&reg).into(),
            "--tool".into(),
            s(&tool).into(),
            "--plan".into(),
            s(&plan).into(),
            "--tracking".into(),
            s(&track).into(),
            "--out".into(),
            s(out).into(),
        ];
        if follow {
            v.push("--follow".into());
        }
        v
    };
    let run = |a: Vec<String>| camreg(&a.iter().map(String::as_str).collect::<Vec<_>>());
    // still tracking: the registration's goal
    stream(&[line(0, "tracking", &registered)]);
    let out = d.join("g1.json");
    let o = run(args(&out, false));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(read_json(&out)["followed_tracking"], false);
    // moved: refused, nothing written; followed: the goal moves with the head, logged
    stream(&[line(0, "tracking", &registered), line(1, "moved", &moved)]);
    let out = d.join("g2.json");
    let a = args(&out, false);
    expect_error(
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
        &out,
        "says the patient moved at frame 1",
    );
    let o = run(args(&out, true));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--follow: taking the tracked pose of frame 1"),
        "{}",
        stderr(&o)
    );
    let g1 = read_json(&d.join("g1.json"));
    let g2 = read_json(&out);
    assert_eq!(g2["followed_tracking"], true);
    let x = |g: &serde_json::Value| g["T_base_flange_goal"][0][3].as_f64().unwrap();
    assert!(
        (x(&g2) - x(&g1) - 3.0).abs() < 1e-9,
        "{} {}",
        x(&g1),
        x(&g2)
    );
    // lost: refused even when following
    stream(&[line(0, "tracking", &registered), serde_json::json!({"frame": 1, "state": "lost", "reason": "the head is hidden", "T_base_ct": null}).to_string()]);
    let out = d.join("g3.json");
    let a = args(&out, true);
    expect_error(
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
        &out,
        "has lost the head at frame 1",
    );
}
