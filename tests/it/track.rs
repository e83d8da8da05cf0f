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
            (tracker.update(&frame).unwrap(), truth)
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
    let mut ss = 0.0;
    for t in &ts {
        let ps: Vec<_> = poses.iter().map(|p| p * t).collect();
        let mean = ps
            .iter()
            .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
            / ps.len() as f64;
        ss += ps
            .iter()
            .map(|p| (p.coords - mean).norm_squared())
            .sum::<f64>()
            / ps.len() as f64;
    }
    let jitter = (ss / ts.len() as f64).sqrt();
    let rot: Vec<f64> = poses
        .windows(2)
        .map(|w| {
            (w[0].rotation.inverse() * w[1].rotation)
                .angle()
                .to_degrees()
        })
        .collect();
    let rot_rms = (rot.iter().map(|r| r * r).sum::<f64>() / rot.len() as f64).sqrt() / 2f64.sqrt();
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
