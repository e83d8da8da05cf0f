//! `camreg track`: follows the registered head in every new RGB-D frame.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;

use camreg::geometry::Pose;
use camreg::igtl::{net, Body, Message};
use camreg::io::json::read_transform;
use camreg::track::{source::CaptureFrames, State, TrackParams, Tracker};

use super::Global;

pub const EXAMPLE: &str = "Example:
  camreg simulate --rgbd --seed 3 --out sim && \\
  camreg register --capture sim --ct sim/ct.nii.gz --targets sim/targets_ct.csv --out result.json
  camreg simulate --rgbd --frames 150 --fps 30 --step-mm 2 --step-at-s 3 --out seq
  camreg track --registration result.json --ct sim/ct.nii.gz --targets sim/targets_ct.csv \\
      --capture seq --out track.jsonl --igtl localhost:18944

track.jsonl holds a line per frame: its time, state (tracking, moved, lost, with the reason),
T_base_ct (null when lost), each target's displacement from the first good frame (mm), head
points, fitness, RMSE, the frame's own predicted error and its latency; the last line is the
summary. With --igtl, each frame sends TRANSFORM CTToBase (RAS, as `position` does; not when
lost) and STRING TrackingState. Exit code 1 when a frame was moved or lost.";

#[derive(Debug, Args)]
pub struct TrackArgs {
    /// Registration result with "T_base_ct" and its verdict (from `camreg register`): the pose
    /// tracking starts from, through the safety gate.
    #[arg(long)]
    registration: PathBuf,
    /// Track even from a registration that is not a consistent `ok` (logged).
    #[arg(long)]
    force_unverified: bool,
    /// CT: a volume whose skin is extracted, or a skin mesh in LPS mm.
    #[arg(long)]
    ct: PathBuf,
    /// Skin iso-level for a CT volume (HU).
    #[arg(long, default_value_t = -500.0, allow_negative_numbers = true)]
    skin_threshold: f32,
    /// Targets in CT (CSV or Slicer .mrk.json); by default 13 points inside the skin.
    #[arg(long)]
    targets: Option<PathBuf>,
    /// The frames: an RGB-D capture folder played as a stream, in order.
    #[arg(long)]
    capture: PathBuf,
    /// Hand out each frame at its own time (t_ns) rather than as fast as it can be read.
    #[arg(long)]
    realtime: bool,
    /// A target displaced more than this from the first good frame is `moved` (mm).
    #[arg(long, default_value_t = 1.0)]
    tolerance_mm: f64,
    /// Send TRANSFORM CTToBase and STRING TrackingState per frame over OpenIGTLink: host:port.
    #[arg(long)]
    igtl: Option<String>,
    /// JSON lines, one per frame and the summary last (written whole at the end).
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn run(a: TrackArgs, g: &Global) -> Result<i32> {
    camreg::io::check_output(&a.out, a.force)?;
    let reg = camreg::io::json::read_value(&a.registration)?;
    let file = a.registration.display().to_string();
    camreg::register::gate::require(&reg, &file, "track the patient", a.force_unverified)?;
    let base_from_ct = Pose::from_iso(read_transform(&a.registration, "T_base_ct")?);
    let skin = super::register::ct_skin(&a.ct, a.skin_threshold)?;
    let targets: Vec<camreg::geometry::Point3> = match &a.targets {
        Some(t) => camreg::io::points::read_points(t)?
            .into_iter()
            .map(|p| p.position)
            .collect(),
        None => camreg::mesh::interior_points(&skin, 13),
    };
    let capture = camreg::capture::manifest::Capture::open(&a.capture)
        .with_context(|| format!("opening the stream {}", a.capture.display()))?;
    let frames = CaptureFrames::new(capture, a.realtime)?;
    let n = frames.len();
    let params = TrackParams {
        tolerance_mm: a.tolerance_mm,
        ..Default::default()
    };
    let mut tracker = Tracker::new(
        &skin,
        base_from_ct,
        &targets,
        frames.capture().manifest.intrinsics,
        params,
    )?;
    let mut igtl = match &a.igtl {
        Some(hp) => {
            let (host, port) = super::parse_host_port(hp, "--igtl")?;
            Some(net::connect(host, port, Duration::from_secs(5))?)
        }
        None => None,
    };
    let mut igtl_lost = None;
    let pb = camreg::progress::bar(n as u64, "tracking", g.quiet);
    let mut lines = Vec::with_capacity(n + 1);
    let summary = camreg::track::run(&mut tracker, frames, |r| {
        if let Some(s) = igtl.as_mut() {
            let sent = r
                .base_from_ct
                .as_ref()
                .map_or(Ok(()), |t| {
                    let ras = camreg::igtl::base_from_ras_rows(t);
                    net::send(s, &Message::new("CTToBase", Body::transform(&ras)))
                })
                .and_then(|()| {
                    net::send(
                        s,
                        &Message::new("TrackingState", Body::string(r.state.name())),
                    )
                });
            // a receiver that goes away does not stop the tracking (the file keeps every frame)
            if let Err(e) = sent {
                tracing::warn!(
                    "--igtl: sending frame {} failed ({e}); tracking goes on without it",
                    r.frame
                );
                igtl = None;
                igtl_lost = Some(r.frame);
            }
        }
        if r.state != State::Tracking {
            tracing::debug!(
                "frame {}: {} ({})",
                r.frame,
                r.state.name(),
                r.reason.as_deref().unwrap_or("")
            );
        }
        lines.push(
            serde_json::to_string(r)
                .map_err(|e| camreg::Error::invalid("report", e.to_string()))?,
        );
        pb.inc(1);
        Ok(())
    })?;
    pb.finish_and_clear();
    lines.push(serde_json::json!({ "summary": summary }).to_string());
    camreg::io::atomic_write(&a.out, a.force, |w| {
        for l in &lines {
            writeln!(w, "{l}").map_err(|e| camreg::Error::io("<output>", e))?;
        }
        Ok(())
    })?;
    println!("{}", summary.line());
    if let Some(o) = summary.start_offset_mm {
        println!("the first good frame lies {o:.2} mm from the registration (largest target)");
    }
    if let Some(k) = igtl_lost {
        println!("the OpenIGTLink receiver was lost at frame {k}: later frames were not sent");
    }
    println!("-> {}", a.out.display());
    Ok(if summary.moved + summary.lost == 0 {
        0
    } else {
        super::not_ok(
            "track",
            format!("{} frames moved, {} lost", summary.moved, summary.lost),
        )
    })
}
