//! `eval tracking`: the tracker on simulated sequences scored against the truth of every
//! frame. Five sequences from one station: a still head (jitter, false `moved`), breathing-like
//! oscillation, slow drift, a step (its delay to `moved`) and a hand passing in front (`lost`
//! or accurate, never a wrong pose as `tracking`). The tracker starts from the true rest pose
//! (the registration is not what is judged here); the rate and latency are the tracker's own
//! (frame in to report out), not the simulator's rendering.

use serde::Serialize;

use crate::geometry::pose::{Base, Ct};
use crate::geometry::{Iso3, Pose};
use crate::sim::motion::{Breathing, HeadMotion, Occluder, Sequence, Step};
use crate::sim::rgbd::RgbdParams;
use crate::track::source::SimFrames;
use crate::track::{displacement, largest, latency_quantiles, State, TrackParams, Tracker};
use crate::Result;

/// A frame whose true displacement is this close to the tolerance (mm) is neither a false nor
/// a missed `moved`: the jitter the tracker is allowed (0.05 mm) decides it either way.
pub const AT_TOLERANCE_MM: f64 = 0.05;

/// The experiment's set-up.
#[derive(Debug, Clone, Copy)]
pub struct TrackingEvalParams {
    /// Depth noise, image size, scene and seed of every sequence (the station is
    /// `capture.distance_mm` from the head).
    pub capture: RgbdParams,
    pub track: TrackParams,
    /// Frames of the still sequence, and of each moving one.
    pub still_frames: usize,
    pub frames: usize,
    pub fps: f64,
}

impl Default for TrackingEvalParams {
    fn default() -> Self {
        TrackingEvalParams {
            capture: RgbdParams {
                distance_mm: 450.0,
                ..Default::default()
            },
            track: TrackParams::default(),
            still_frames: 3000,
            frames: 300,
            fps: 30.0,
        }
    }
}

/// One frame as scored.
#[derive(Debug, Clone, Serialize)]
pub struct ScoredFrame {
    pub t_s: f64,
    pub state: State,
    /// The largest target displacement from the first frame, true and tracked (mm; the
    /// tracked one is 0 when lost).
    pub true_displacement_mm: f64,
    pub tracked_displacement_mm: f64,
    /// The largest target error of the tracked pose against the truth (mm; NaN when lost).
    pub error_mm: f64,
    pub occluded: f64,
    pub latency_ms: f64,
    /// Why the tracker said `lost` or `moved`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// One sequence's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceResult {
    pub name: String,
    pub motion: String,
    pub frames: usize,
    /// RMS and largest per-frame target error of the frames not lost (mm).
    pub error_rms_mm: f64,
    pub error_max_mm: f64,
    /// Each target's spread about its mean over the frames, RMS (mm), and the rotation's
    /// (degrees, frame to frame / √2), on sequences whose head stays still.
    pub jitter_mm: Option<f64>,
    pub jitter_deg: Option<f64>,
    pub tracking: usize,
    pub moved: usize,
    pub lost: usize,
    /// `moved` where the truth moved less than the tolerance, `tracking` where it moved more
    /// (neither within [`AT_TOLERANCE_MM`] of it), and `tracking` with a pose off by more than
    /// the tolerance.
    pub false_moved: usize,
    pub missed_moved: usize,
    pub wrong_tracking: usize,
    /// Frames from the first one after the step to the first `moved` (0: on it).
    pub step_delay_frames: Option<usize>,
    /// Frames per second of the tracker's own time, and its latency median, 95 %, 99 %, max.
    pub rate_fps: f64,
    pub latency_ms: [f64; 4],
    pub series: Vec<ScoredFrame>,
}

/// The whole experiment.
#[derive(Debug, Clone, Serialize)]
pub struct TrackingEval {
    pub tolerance_mm: f64,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub sequences: Vec<SequenceResult>,
}

/// The five sequences of the experiment: name, motion, frame count.
pub fn sequences(p: &TrackingEvalParams) -> Vec<(&'static str, HeadMotion, usize)> {
    let d = p.capture.distance_mm;
    let span = p.frames as f64 / p.fps;
    vec![
        ("still", HeadMotion::default(), p.still_frames),
        (
            "breathing 1 mm",
            HeadMotion {
                breathing: Some(Breathing {
                    amplitude_mm: 1.0,
                    period_s: 4.0,
                    direction: [0.0, 0.3, 1.0],
                }),
                ..Default::default()
            },
            p.frames,
        ),
        (
            "drift 1 mm/min",
            HeadMotion {
                drift_mm_per_min: [0.6, 0.8, 0.0],
                ..Default::default()
            },
            p.frames,
        ),
        (
            "step 2 mm / 1°",
            HeadMotion {
                step: Some(Step {
                    at_s: span / 2.0,
                    translation_mm: [1.2, -1.0, 1.2],
                    rotation_deg: [0.6, 0.0, 0.8],
                }),
                ..Default::default()
            },
            p.frames,
        ),
        (
            "hand in front",
            HeadMotion {
                occluder: Some(Occluder {
                    from_s: span * 0.2,
                    to_s: span * 0.8,
                    radius_mm: 55.0,
                    standoff_mm: 0.45 * d,
                }),
                ..Default::default()
            },
            p.frames,
        ),
    ]
}

/// Runs every sequence; `progress` is told of each frame tracked.
pub fn run(p: &TrackingEvalParams, mut progress: impl FnMut()) -> Result<TrackingEval> {
    p.track.validate()?;
    let mut out = Vec::new();
    for (name, motion, frames) in sequences(p) {
        out.push(one(p, name, motion, frames, &mut progress)?);
    }
    Ok(TrackingEval {
        tolerance_mm: p.track.tolerance_mm,
        width: p.capture.width,
        height: p.capture.height,
        fps: p.fps,
        sequences: out,
    })
}

fn describe(m: &HeadMotion) -> String {
    let mut parts = Vec::new();
    if let Some(b) = &m.breathing {
        parts.push(format!(
            "oscillation {} mm, period {} s",
            b.amplitude_mm, b.period_s
        ));
    }
    let drift = crate::geometry::Vector3::from(m.drift_mm_per_min).norm();
    if drift > 0.0 {
        parts.push(format!("drift {drift:.1} mm/min"));
    }
    if let Some(s) = &m.step {
        parts.push(format!(
            "step {:.2} mm / {:.2}° at {} s",
            crate::geometry::Vector3::from(s.translation_mm).norm(),
            crate::geometry::Vector3::from(s.rotation_deg).norm(),
            s.at_s
        ));
    }
    if let Some(o) = &m.occluder {
        parts.push(format!(
            "a {} mm hand {:.0} mm in front, {:.1}–{:.1} s",
            o.radius_mm, o.standoff_mm, o.from_s, o.to_s
        ));
    }
    if parts.is_empty() {
        "still".into()
    } else {
        parts.join(", ")
    }
}

fn one(
    p: &TrackingEvalParams,
    name: &str,
    motion: HeadMotion,
    frames: usize,
    progress: &mut impl FnMut(),
) -> Result<SequenceResult> {
    let seq = Sequence::new(&p.capture, motion, frames, p.fps)?;
    let targets = seq.targets_ct().to_vec();
    let mut tracker = Tracker::new(
        seq.head_ct(),
        seq.rest_base_from_ct(),
        &targets,
        seq.intrinsics,
        p.track,
    )?;
    let tol = p.track.tolerance_mm;
    let mut series = Vec::with_capacity(frames);
    let mut poses: Vec<Iso3> = Vec::new();
    let mut first_truth: Option<Pose<Base, Ct>> = None;
    let (mut false_moved, mut missed_moved, mut wrong_tracking) = (0, 0, 0);
    for f in SimFrames::new(&seq) {
        let (frame, t) = f?;
        let (truth, occluded) = (t.base_from_ct, t.occluded);
        let r = tracker.update(&frame)?;
        let t0 = *first_truth.get_or_insert(truth);
        let true_d = largest(&displacement(&truth, &t0, &targets));
        let error_mm = r.base_from_ct.map_or(f64::NAN, |t| {
            largest(&displacement(&Pose::from_iso(t), &truth, &targets))
        });
        match r.state {
            State::Moved if true_d < tol - AT_TOLERANCE_MM => false_moved += 1,
            State::Tracking if true_d > tol + AT_TOLERANCE_MM => missed_moved += 1,
            _ => {}
        }
        if r.state == State::Tracking && error_mm > tol {
            wrong_tracking += 1;
        }
        if let Some(t) = r.base_from_ct {
            poses.push(t);
        }
        series.push(ScoredFrame {
            t_s: r.t_s,
            state: r.state,
            true_displacement_mm: true_d,
            tracked_displacement_mm: r.max_displacement_mm,
            error_mm,
            occluded,
            latency_ms: r.latency_ms,
            reason: r.reason.clone(),
        });
        progress();
    }
    let errs: Vec<f64> = series
        .iter()
        .map(|s| s.error_mm)
        .filter(|e| e.is_finite())
        .collect();
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let still = motion.breathing.is_none()
        && motion.step.is_none()
        && motion.drift_mm_per_min.iter().all(|&v| v == 0.0);
    let (jitter_mm, jitter_deg) = match still {
        true => {
            let (mm, deg) = jitter(&poses, &targets);
            (Some(mm), Some(deg))
        }
        false => (None, None),
    };
    let count = |s: State| series.iter().filter(|f| f.state == s).count();
    let step_delay_frames = motion.step.and_then(|st| {
        let after = series.iter().position(|f| f.t_s >= st.at_s)?;
        series[after..].iter().position(|f| f.state == State::Moved)
    });
    let mut lat: Vec<f64> = series.iter().map(|f| f.latency_ms).collect();
    let mean_ms = lat.iter().sum::<f64>() / lat.len().max(1) as f64;
    let latency_ms = latency_quantiles(&mut lat);
    Ok(SequenceResult {
        name: name.into(),
        motion: describe(&motion),
        frames,
        error_rms_mm: rms(&errs),
        error_max_mm: errs.iter().copied().fold(0.0, f64::max),
        jitter_mm,
        jitter_deg,
        tracking: count(State::Tracking),
        moved: count(State::Moved),
        lost: count(State::Lost),
        false_moved,
        missed_moved,
        wrong_tracking,
        step_delay_frames,
        rate_fps: 1000.0 / mean_ms.max(1e-9),
        latency_ms,
        series,
    })
}

/// Each target's spread about its mean position over `poses`, RMS (mm), and the frame-to-frame
/// rotation change's RMS over √2 (degrees): a still head's jitter.
pub fn jitter(poses: &[Iso3], targets: &[crate::geometry::Point3]) -> (f64, f64) {
    if poses.len() < 2 || targets.is_empty() {
        return (0.0, 0.0);
    }
    let n = poses.len() as f64;
    let mut ss = 0.0;
    for t in targets {
        let ps: Vec<_> = poses.iter().map(|p| p * t).collect();
        let mean = ps
            .iter()
            .fold(crate::geometry::Vector3::zeros(), |a, p| a + p.coords)
            / n;
        ss += ps
            .iter()
            .map(|p| (p.coords - mean).norm_squared())
            .sum::<f64>()
            / n;
    }
    let steps: Vec<f64> = poses
        .windows(2)
        .map(|w| {
            (w[0].rotation.inverse() * w[1].rotation)
                .angle()
                .to_degrees()
        })
        .collect();
    let deg = (steps.iter().map(|r| r * r).sum::<f64>() / steps.len() as f64).sqrt() / 2f64.sqrt();
    ((ss / targets.len() as f64).sqrt(), deg)
}

impl SequenceResult {
    /// One line for a person.
    pub fn line(&self) -> String {
        format!(
            "{:<15} {:>5} frames: error {:.3} mm RMS ({:.3} max){}, {} tracking / {} moved / {} lost, false moved {}, missed {}, wrong tracking {}{}, {:.0} frames/s, latency p95 {:.1} ms",
            self.name,
            self.frames,
            self.error_rms_mm,
            self.error_max_mm,
            match (self.jitter_mm, self.jitter_deg) {
                (Some(mm), Some(deg)) => format!(", jitter {mm:.4} mm / {deg:.4}°"),
                _ => String::new(),
            },
            self.tracking,
            self.moved,
            self.lost,
            self.false_moved,
            self.missed_moved,
            self.wrong_tracking,
            self.step_delay_frames
                .map_or(String::new(), |d| format!(", step found {d} frames late")),
            self.rate_fps,
            self.latency_ms[1],
        )
    }
}

/// Writes `tracking.json` (the figures and every frame), `tracking.csv` (a row per frame) and
/// the page into `dir`, all or none; existing results are refused unless `force`.
pub fn write(dir: &std::path::Path, e: &TrackingEval, force: bool) -> Result<()> {
    for n in ["tracking.json", "tracking.csv", "index.html"] {
        crate::io::check_output(&dir.join(n), force)?;
    }
    crate::io::all_or_nothing(|| {
        crate::io::json::write_json(&dir.join("tracking.json"), e, force)?;
        crate::io::atomic_write(&dir.join("tracking.csv"), force, |w| {
            let io = |e| crate::Error::io("<output>", e);
            writeln!(
                w,
                "sequence,frame,t_s,state,true_displacement_mm,tracked_displacement_mm,error_mm,occluded,latency_ms"
            )
            .map_err(io)?;
            for s in &e.sequences {
                for (k, f) in s.series.iter().enumerate() {
                    writeln!(
                        w,
                        "{},{k},{:.4},{},{:.5},{:.5},{},{:.3},{:.3}",
                        s.name,
                        f.t_s,
                        f.state.name(),
                        f.true_displacement_mm,
                        f.tracked_displacement_mm,
                        if f.error_mm.is_finite() {
                            format!("{:.5}", f.error_mm)
                        } else {
                            String::new()
                        },
                        f.occluded,
                        f.latency_ms
                    )
                    .map_err(io)?;
                }
            }
            Ok(())
        })?;
        super::pages::tracking_page(e)?.write(dir, force)?;
        Ok(())
    })
}
