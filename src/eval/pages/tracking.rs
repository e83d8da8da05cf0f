//! The page of `camreg eval tracking`.

use super::f3;
use crate::eval::report::{lines_svg, Report};
use crate::eval::tracking::TrackingEval;
use crate::Result;

/// Displacement against time per sequence (truth and tracked), and the table of figures.
pub fn tracking_page(e: &TrackingEval) -> Result<Report> {
    let mut rep = Report::new("camreg eval tracking: the tracker against the truth of every frame");
    rep.text(format!(
        "Simulated {}×{} depth frames at {} frames/s from one station, the head moving as each \
         sequence says; the tracker starts from the true rest pose and registers every frame \
         alone. Error: the largest target error of the tracked pose against the frame's truth. \
         Jitter: each target's spread over the still sequence. False moved: `moved` while the \
         truth moved less than the {} mm tolerance; missed: `tracking` while it moved more \
         (neither counted within 0.05 mm of it); \
         wrong tracking: `tracking` with a pose off by more than the tolerance. Rate and latency \
         are the tracker's own (frame in to report out).",
        e.width, e.height, e.fps, e.tolerance_mm
    ));
    let rows = e
        .sequences
        .iter()
        .map(|s| {
            vec![
                s.name.clone(),
                s.motion.clone(),
                s.frames.to_string(),
                f3(s.error_rms_mm),
                f3(s.error_max_mm),
                match (s.jitter_mm, s.jitter_deg) {
                    (Some(mm), Some(deg)) => format!("{mm:.4} / {deg:.4}"),
                    _ => "-".into(),
                },
                format!("{} / {} / {}", s.tracking, s.moved, s.lost),
                s.false_moved.to_string(),
                s.missed_moved.to_string(),
                s.wrong_tracking.to_string(),
                s.step_delay_frames.map_or("-".into(), |d| d.to_string()),
                format!("{:.0}", s.rate_fps),
                format!("{:.1} / {:.1}", s.latency_ms[0], s.latency_ms[1]),
            ]
        })
        .collect();
    rep.table(
        &[
            "sequence",
            "motion",
            "frames",
            "error RMS mm",
            "error max mm",
            "jitter mm / °",
            "tracking / moved / lost",
            "false moved",
            "missed moved",
            "wrong tracking",
            "step delay (frames)",
            "frames/s",
            "latency median / p95 ms",
        ],
        rows,
    );
    for s in &e.sequences {
        // a still sequence of thousands of frames is drawn thinned to about 600 points
        let step = s.series.len().div_ceil(600).max(1);
        let pts = |f: fn(&crate::eval::tracking::ScoredFrame) -> f64| -> Vec<(f64, f64)> {
            s.series
                .iter()
                .step_by(step)
                .map(|x| (x.t_s, f(x)))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        let lost: Vec<(f64, f64)> = s
            .series
            .iter()
            .step_by(step)
            .filter(|x| x.state == crate::track::State::Lost)
            .map(|x| (x.t_s, 0.0))
            .collect();
        let mut series = vec![
            ("true", pts(|x| x.true_displacement_mm)),
            ("tracked", pts(|x| x.tracked_displacement_mm)),
        ];
        if !lost.is_empty() {
            series.push(("lost", lost));
        }
        rep.heading(format!("{}: {}", s.name, s.motion));
        rep.verdict(s.line());
        rep.svg(
            "largest target displacement from the first frame (mm) against time (s)",
            lines_svg(&series, "s", "mm")?,
        );
    }
    Ok(rep)
}
