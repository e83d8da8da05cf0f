//! Tracking on simulated sequences with the truth of every frame: a still head's jitter, a
//! step found on the first frame after it, breathing followed within 0.1 mm, a hand in front
//! never reported as tracking with a wrong pose.

use camreg::geometry::pose::{Base, Ct};
use camreg::geometry::Pose;
use camreg::sim::motion::{Breathing, HeadMotion, Occluder, Sequence, Step};
use camreg::sim::rgbd::RgbdParams;
use camreg::track::source::SimFrames;
use camreg::track::{FrameReport, State, TrackParams, Tracker};

/// Tracks `frames` frames of `motion` at 15 frames/s (640 × 480, the simulator's default depth
/// noise), starting from the true pose; each report with the true pose of its frame.
fn track(motion: HeadMotion, frames: usize, seed: u64) -> Vec<(FrameReport, Pose<Base, Ct>)> {
    let p = RgbdParams {
        seed,
        distance_mm: 450.0,
        ..Default::default()
    };
    let seq = Sequence::new(&p, motion, frames, 15.0).unwrap();
    let mut tracker = Tracker::new(
        seq.head_ct(),
        seq.rest_base_from_ct(),
        seq.targets_ct(),
        seq.intrinsics,
        TrackParams::default(),
    )
    .unwrap();
    SimFrames::new(&seq)
        .map(|f| {
            let (frame, truth) = f.unwrap();
            (tracker.update(&frame).unwrap(), truth.base_from_ct)
        })
        .collect()
}

/// The largest target error (mm) of a report's pose against the truth.
fn error_mm(r: &FrameReport, truth: &Pose<Base, Ct>, targets: &[camreg::geometry::Point3]) -> f64 {
    let t = r.base_from_ct.expect("a pose");
    targets
        .iter()
        .map(|p| (t * p - truth.iso() * p).norm())
        .fold(0.0, f64::max)
}

fn targets() -> Vec<camreg::geometry::Point3> {
    let seq = Sequence::new(&RgbdParams::default(), HeadMotion::default(), 1, 15.0).unwrap();
    seq.targets_ct().to_vec()
}

#[test]
fn a_still_head_jitters_less_than_the_surface_guided_systems_figures() {
    let out = track(HeadMotion::default(), 45, 3);
    assert!(
        out.iter().all(|(r, _)| r.state == State::Tracking),
        "{:?}",
        out.iter()
            .map(|(r, _)| (r.state, r.reason.clone()))
            .collect::<Vec<_>>()
    );
    let ts = targets();
    // jitter: each target's spread about its mean position over the frames, RMS
    let poses: Vec<camreg::geometry::Iso3> =
        out.iter().map(|(r, _)| r.base_from_ct.unwrap()).collect();
    let (jitter, rot_rms) = camreg::eval::tracking::jitter(&poses, &ts);
    let worst = out
        .iter()
        .map(|(r, t)| error_mm(r, t, &ts))
        .fold(0.0, f64::max);
    eprintln!("still: jitter {jitter:.4} mm RMS, rotation {rot_rms:.4}°, worst error {worst:.3} mm, points {}, latency {:.1} ms", out[0].0.points, out.iter().map(|(r, _)| r.latency_ms).sum::<f64>() / out.len() as f64);
    assert!(jitter <= 0.05, "jitter {jitter} mm");
    assert!(rot_rms <= 0.04, "rotation jitter {rot_rms}°");
    assert!(worst < 0.3, "worst target error {worst} mm");
}

#[test]
fn a_step_is_moved_on_the_first_frame_after_it_and_breathing_is_followed() {
    let step = HeadMotion {
        step: Some(Step {
            at_s: 1.0,
            translation_mm: [1.2, -1.0, 1.2],
            rotation_deg: [0.6, 0.0, 0.8],
        }),
        ..Default::default()
    };
    let out = track(step, 30, 5);
    let first_after = out.iter().position(|(r, _)| r.t_s >= 1.0).unwrap();
    for (i, (r, _)) in out.iter().enumerate() {
        let want = if i < first_after {
            State::Tracking
        } else {
            State::Moved
        };
        assert_eq!(r.state, want, "frame {i} at {} s: {:?}", r.t_s, r.reason);
    }
    let ts = targets();
    let worst = out
        .iter()
        .map(|(r, t)| error_mm(r, t, &ts))
        .fold(0.0, f64::max);
    assert!(worst < 0.3, "worst target error across the step {worst} mm");

    let breathing = HeadMotion {
        breathing: Some(Breathing {
            amplitude_mm: 1.0,
            period_s: 2.0,
            direction: [0.0, 0.3, 1.0],
        }),
        drift_mm_per_min: [1.0, 0.0, 0.0],
        ..Default::default()
    };
    let out = track(breathing, 40, 6);
    let errs: Vec<f64> = out.iter().map(|(r, t)| error_mm(r, t, &ts)).collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    eprintln!("breathing: target error {rms:.4} mm RMS (max over targets per frame)");
    assert!(rms <= 0.1, "{rms} mm");
}

#[test]
fn a_hand_in_front_of_the_head_is_lost_or_accurate_never_a_wrong_pose() {
    let hand = HeadMotion {
        occluder: Some(Occluder {
            from_s: 0.5,
            to_s: 2.5,
            radius_mm: 55.0,
            standoff_mm: 200.0,
        }),
        ..Default::default()
    };
    let out = track(hand, 45, 7);
    let ts = targets();
    let mut lost = 0;
    for (r, t) in &out {
        match r.state {
            State::Lost => {
                lost += 1;
                assert!(r.base_from_ct.is_none() && r.reason.is_some());
            }
            _ => {
                let e = error_mm(r, t, &ts);
                assert!(
                    e <= 1.0,
                    "frame {} reported {:?} {e} mm off",
                    r.frame,
                    r.state
                );
                assert_eq!(r.state, State::Tracking, "{:?}", r.reason);
            }
        }
    }
    assert!(
        lost > 0,
        "the hand covers the head's middle half-way: some frames are lost"
    );
    assert_eq!(
        out.last().unwrap().0.state,
        State::Tracking,
        "found again once the hand is gone"
    );
}

/// A simulated RGB-D capture registered by `camreg register`: (capture folder, result.json).
pub fn registered_head(d: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    use crate::common::{camreg, s, simulate, stderr};
    let sim = simulate(
        &d.join("sim"),
        &[
            "--rgbd", "--seed", "3", "--views", "12", "--width", "320", "--height", "240",
        ],
    );
    let result = d.join("result.json");
    let o = camreg(&[
        "register",
        "--capture",
        s(&sim),
        "--ct",
        s(&sim.join("ct.nii.gz")),
        "--targets",
        s(&sim.join("targets_ct.csv")),
        "--out",
        s(&result),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    (sim, result)
}

#[test]
fn camreg_track_follows_a_simulated_stream_and_names_the_step() {
    use crate::common::{camreg, read_json_lines, s, stderr};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (sim, result) = registered_head(d);
    let seq = d.join("seq");
    let o = camreg(&[
        "simulate",
        "--rgbd",
        "--frames",
        "24",
        "--fps",
        "30",
        "--width",
        "320",
        "--height",
        "240",
        "--step-mm",
        "1.5",
        "--step-deg",
        "0.4",
        "--step-at-s",
        "0.4",
        "--out",
        s(&seq),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let truth = read_json_lines(&seq.join("truth.jsonl"));
    assert_eq!(truth.len(), 24);
    let out = d.join("track.jsonl");
    let (ct, targets) = (sim.join("ct.nii.gz"), sim.join("targets_ct.csv"));
    let args = [
        "track",
        "--registration",
        s(&result),
        "--ct",
        s(&ct),
        "--targets",
        s(&targets),
        "--capture",
        s(&seq),
        "--out",
        s(&out),
        "-q",
    ];
    let o = camreg(&args);
    // a step is not ok: exit 1, every frame reported, the summary last
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let lines = read_json_lines(&out);
    assert_eq!(lines.len(), 25);
    let first_after = truth
        .iter()
        .position(|t| t["t_s"].as_f64().unwrap() >= 0.4)
        .unwrap();
    for (k, l) in lines[..24].iter().enumerate() {
        let want = if k < first_after { "tracking" } else { "moved" };
        assert_eq!(l["state"], want, "frame {k}: {l}");
        // the tracked pose against the truth of its frame, at the origin of CT and 80 mm off
        let tracked = camreg::io::json::iso_from_value(&l["T_base_ct"], "tracked").unwrap();
        let actual = camreg::io::json::iso_from_value(&truth[k]["T_base_ct"], "truth").unwrap();
        let (a, b) = (
            tracked.inverse() * actual,
            nalgebra::Point3::new(80.0, 0.0, 0.0),
        );
        assert!(
            (a * b - b).norm() < 1.0,
            "frame {k}: {:.3} mm off",
            (a * b - b).norm()
        );
    }
    let summary = &lines[24]["summary"];
    assert_eq!(summary["frames"], 24);
    assert_eq!(summary["first_moved"], first_after);
    assert!(String::from_utf8_lossy(&o.stdout).contains("24 frames"));
    // the output is not replaced unasked; an unverified registration is refused
    let o = camreg(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let bad = d.join("bad.json");
    let mut v = crate::common::read_json(&result);
    v["verdict"] = serde_json::json!("moved");
    std::fs::write(&bad, v.to_string()).unwrap();
    let out2 = d.join("t2.jsonl");
    crate::common::expect_error(
        &[
            "track",
            "--registration",
            s(&bad),
            "--ct",
            s(&sim.join("ct.nii.gz")),
            "--capture",
            s(&seq),
            "--out",
            s(&out2),
            "-q",
        ],
        &out2,
        "refusing to track the patient",
    );
}

#[test]
fn eval_tracking_scores_every_sequence_against_the_truth() {
    use crate::common::{camreg, read_json, s, stderr};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let o = camreg(&[
        "eval",
        "tracking",
        "--still-frames",
        "150",
        "--frames",
        "45",
        "--fps",
        "15",
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = read_json(&out.join("tracking.json"));
    let seqs = v["sequences"].as_array().unwrap();
    let by = |name: &str| {
        seqs.iter()
            .find(|x| x["name"].as_str().unwrap().starts_with(name))
            .unwrap()
    };
    let f = |x: &serde_json::Value, k: &str| x[k].as_f64().unwrap();
    let still = by("still");
    assert_eq!(still["frames"], 150);
    assert_eq!(
        (still["false_moved"].as_u64(), still["lost"].as_u64()),
        (Some(0), Some(0))
    );
    assert!(
        f(still, "jitter_mm") <= 0.05 && f(still, "jitter_deg") <= 0.04,
        "{still}"
    );
    for name in ["breathing", "drift"] {
        let x = by(name);
        assert!(f(x, "error_rms_mm") <= 0.1, "{name}: {x}");
        assert_eq!(
            (x["false_moved"].as_u64(), x["missed_moved"].as_u64()),
            (Some(0), Some(0)),
            "{name}"
        );
    }
    assert_eq!(by("step")["step_delay_frames"], 0);
    let hand = by("hand");
    assert_eq!(hand["wrong_tracking"], 0);
    assert!(hand["lost"].as_u64().unwrap() > 0);
    // a row a frame, the page with a plot a sequence
    let csv = std::fs::read_to_string(out.join("tracking.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 150 + 4 * 45);
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert_eq!(html.matches("<svg").count(), 5, "a plot per sequence");
}

/// Open3D's five real PrimeSense frames (1–2.7 m, the camera moving, its poses from Open3D's
/// own reconstruction) played as a stream, tracked against the surface of the first frame:
/// every frame found, none lost, and the scene where the poses put it.
#[test]
fn the_real_open3d_frames_track_against_their_own_first_frame() {
    use camreg::track::source::CaptureFrames;
    let Some(shared) = crate::common::shared_data() else {
        return;
    };
    let data = shared.join("open3d-rgbd");
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("cap");
    let o = crate::common::camreg(&[
        "capture",
        "--backend",
        "files",
        "--images",
        crate::common::s(&data.join("color")),
        "--depth",
        crate::common::s(&data.join("depth")),
        "--camera",
        crate::common::s(&data.join("camera_primesense.json")),
        "--poses",
        crate::common::s(&data.join("trajectory.log")),
        "--out",
        crate::common::s(&cap),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", crate::common::stderr(&o));
    let capture = camreg::capture::Capture::open(&cap).unwrap();
    let intrinsics = capture.manifest.intrinsics;
    let frames: Vec<_> = CaptureFrames::new(capture, false)
        .unwrap()
        .map(|f| f.unwrap())
        .collect();
    let surface = camreg::track::frame_surface(&frames[0], &intrinsics, 2, 0.02).unwrap();
    let targets = camreg::mesh::interior_points(&surface, 13);
    let params = TrackParams {
        // a room, not a head: a wider shell, and the poses' own error at 1–3 m in the tolerance
        shell_mm: 15.0,
        stride: 4,
        sample_mm: 2.0,
        max_correspondence_mm: 10.0,
        tolerance_mm: 10.0,
        max_rmse_mm: 5.0,
        min_fitness: 0.7,
        ..Default::default()
    };
    let mut tracker = Tracker::new(
        &surface,
        Pose::from_iso(camreg::geometry::Iso3::identity()),
        &targets,
        intrinsics,
        params,
    )
    .unwrap();
    let s = camreg::track::run(&mut tracker, frames.into_iter().map(Ok), |r| {
        eprintln!("frame {}: {} ({} points, fitness {:.3}, RMSE {:.2} mm, {:.2} mm from the first, {:.1} ms) {}", r.frame, r.state.name(), r.points, r.fitness, r.rmse_mm, r.max_displacement_mm, r.latency_ms, r.reason.clone().unwrap_or_default());
        Ok(())
    })
    .unwrap();
    eprintln!("{}", s.line());
    assert_eq!((s.frames, s.lost), (5, 0), "{}", s.line());
}
