//! `camreg simulate` and `camreg reconstruct`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use camreg::capture::Capture;
use camreg::io;
use camreg::reconstruct::{fuse_rgbd, FusionParams};
use camreg::register::template::PatientPosition;
use camreg::sim::rgbd::{simulate_rgbd_with, Poses, RgbdParams};
use camreg::sim::scene::{MarkDrawing, Placement, SceneParams};

use super::Global;

pub const SIMULATE_EXAMPLE: &str = "Example:
  camreg simulate --rgbd --views 20 --seed 3 --out sim1
  camreg reconstruct sim1 --out sim1/head.ply

Writes a capture folder (manifest.json, rgb/, depth/, masks/ with --masks), truth.json
(\"T_base_ct\", \"T_flange_cam\", \"targets_base\"), targets_ct.csv (LPS), ct_skin.ply (the head
surface in CT) and ct.nii.gz (a CT synthesised from it). The head lies in --position (turned by
--roll-deg about its own axis and --yaw-deg about the vertical) on a table, in a head frame, with a
violet cross drawn on the template of that position (seed 002).";

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Output folder for the capture.
    #[arg(long, short)]
    out: PathBuf,
    #[command(flatten)]
    sim: SimSceneArgs,
    #[command(flatten)]
    sequence: SequenceArgs,
    /// Replace an earlier simulation in the folder.
    #[arg(long)]
    force: bool,
}

/// A tracking sequence instead of a capture: one station, the head moving (`--frames`).
#[derive(Debug, Args)]
pub struct SequenceArgs {
    /// Write this many depth frames from one station, the head moving as the options below
    /// say, with `truth.jsonl` (each frame's true T_base_ct): a stream for `camreg track`.
    #[arg(long)]
    frames: Option<usize>,
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Breathing-like oscillation: amplitude (mm, along base z) and period (s).
    #[arg(long, default_value_t = 0.0)]
    breathing_mm: f64,
    #[arg(long, default_value_t = 4.0)]
    breathing_period_s: f64,
    /// Slow drift along base x (mm per minute).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    drift_mm_per_min: f64,
    /// A sudden step at --step-at-s: a shift (mm, along base x) and a turn (degrees, about
    /// base z through the head centre).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    step_mm: f64,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    step_deg: f64,
    #[arg(long, default_value_t = 1.0)]
    step_at_s: f64,
    /// A hand (a ball of --occluder-radius-mm) passing between camera and head from this time
    /// to --occluder-to-s (s).
    #[arg(long)]
    occluder_from_s: Option<f64>,
    #[arg(long, default_value_t = 2.0)]
    occluder_to_s: f64,
    #[arg(long, default_value_t = 55.0)]
    occluder_radius_mm: f64,
}

impl SequenceArgs {
    /// The head motion the options describe, for a camera `distance_mm` from the head (the
    /// hand passes half-way between).
    pub fn motion(&self, distance_mm: f64) -> camreg::sim::motion::HeadMotion {
        use camreg::sim::motion::{Breathing, HeadMotion, Occluder, Step};
        HeadMotion {
            breathing: (self.breathing_mm != 0.0).then_some(Breathing {
                amplitude_mm: self.breathing_mm,
                period_s: self.breathing_period_s,
                direction: [0.0, 0.0, 1.0],
            }),
            drift_mm_per_min: [self.drift_mm_per_min, 0.0, 0.0],
            step: (self.step_mm != 0.0 || self.step_deg != 0.0).then_some(Step {
                at_s: self.step_at_s,
                translation_mm: [self.step_mm, 0.0, 0.0],
                rotation_deg: [0.0, 0.0, self.step_deg],
            }),
            occluder: self.occluder_from_s.map(|from_s| Occluder {
                from_s,
                to_s: self.occluder_to_s,
                radius_mm: self.occluder_radius_mm,
                standoff_mm: 0.5 * distance_mm,
            }),
        }
    }
}

/// The simulated scene and camera, shared by `camreg simulate` and `camreg capture --backend sim`.
#[derive(Debug, Args)]
pub struct SimSceneArgs {
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 20)]
    views: usize,
    /// Also render 16-bit depth (an RGB-D capture).
    #[arg(long)]
    rgbd: bool,
    /// Also write each view's mask of the head (masks/, a perfect segmentation), which the
    /// stereo honours as PMVS2 does its optional masks.
    #[arg(long)]
    masks: bool,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// How the patient lies (left-lateral: on the left side, right ear up).
    #[arg(long, value_parser = crate::cli::choice::<PatientPosition>(), default_value = "supine")]
    position: PatientPosition,
    /// Head turned about its own S–I axis (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    roll_deg: f64,
    /// Patient turned about the vertical (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    yaw_deg: f64,
    /// No drawn mark (for the mark-free methods).
    #[arg(long)]
    no_mark: bool,
    /// No head frame around the head.
    #[arg(long)]
    no_frame: bool,
    /// Voxel size of the synthesised CT, mm (seed 002's scans: 0.5,0.5,0.8).
    #[arg(long, value_delimiter = ',', default_values_t = [1.0, 1.0, 1.5])]
    ct_spacing: Vec<f64>,
    /// Error of each recorded flange pose: sd of its translation (mm) and rotation (degrees).
    #[arg(long, default_value_t = 0.1)]
    robot_noise_mm: f64,
    #[arg(long, default_value_t = 0.02)]
    robot_noise_deg: f64,
    /// The robot accuracy the manifest states (sd per axis, mm and degrees): by default the
    /// noise put in (--robot-noise-mm/deg); for a real robot or a Middlebury set's camera poses
    /// (capture --backend files, bag, realsense, middlebury) nothing unless given, and the
    /// registration assumes 0.2 mm / 0.03° and says so.
    #[arg(long)]
    pub robot_accuracy_mm: Option<f64>,
    #[arg(long)]
    pub robot_accuracy_deg: Option<f64>,
    /// Hand-eye error of the T_flange_cam written to the manifest (a fixed offset of this size,
    /// mm and degrees; recorded as its covariance, size/√3 per axis).
    #[arg(long, default_value_t = 0.3)]
    hand_eye_error_mm: f64,
    #[arg(long, default_value_t = 0.05)]
    hand_eye_error_deg: f64,
    /// Intrinsics error of the camera written to the manifest: focal lengths too long by this
    /// fraction (e.g. 0.002), principal point off by this many pixels; recorded as their sd.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    focal_error: f64,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    principal_point_error_px: f64,
    /// Depth-scale bias of the depth images (relative, e.g. 0.002; recorded as its sd).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    depth_scale_error: f64,
    /// Depth error model (RGB-D): `gaussian` (sd growing with z², flying pixels) or `d4xx`, a
    /// RealSense D4xx-style active stereo pair: disparity noise and 1/32 px steps, edge
    /// fattening, holes on dark or grazing surfaces, the invalid band at the left edge.
    #[arg(long, value_enum, default_value = "gaussian")]
    depth_model: DepthModelArg,
    /// Stereo baseline of the d4xx model (mm; 50 for a D435/D455, 18 for a D405).
    #[arg(long, default_value_t = 50.0)]
    stereo_baseline_mm: f64,
    /// The patient moves during the capture: from this view on (0-based, capture order) the
    /// head is displaced by --motion-mm and turned by --motion-deg about its centre.
    #[arg(long)]
    moves_at_view: Option<usize>,
    /// The head's shift (x,y,z, base frame, mm) and turn (rotation vector, degrees) when it moves.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0], allow_negative_numbers = true, requires = "moves_at_view")]
    motion_mm: Vec<f64>,
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0], allow_negative_numbers = true, requires = "moves_at_view")]
    motion_deg: Vec<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DepthModelArg {
    Gaussian,
    D4xx,
}

impl SimSceneArgs {
    pub fn params(&self) -> Result<RgbdParams> {
        if !(self.stereo_baseline_mm.is_finite()
            && (1.0..=500.0).contains(&self.stereo_baseline_mm))
        {
            anyhow::bail!(
                "--stereo-baseline-mm must be between 1 and 500 mm, got {}",
                self.stereo_baseline_mm
            );
        }
        let depth_model = match self.depth_model {
            DepthModelArg::Gaussian => camreg::sim::rgbd::DepthModel::Gaussian,
            DepthModelArg::D4xx => {
                camreg::sim::rgbd::DepthModel::D4xx(camreg::sim::rgbd::D4xxParams {
                    baseline_mm: self.stereo_baseline_mm,
                    ..Default::default()
                })
            }
        };
        if self.ct_spacing.len() != 3
            || self
                .ct_spacing
                .iter()
                .any(|s| !(s.is_finite() && *s >= 0.05))
        {
            anyhow::bail!(
                "--ct-spacing takes three voxel sizes of at least 0.05 mm, e.g. 0.5,0.5,0.8; got {:?}",
                self.ct_spacing
            );
        }
        let robot_accuracy_mm = self.robot_accuracy_mm.unwrap_or(self.robot_noise_mm);
        let robot_accuracy_deg = self.robot_accuracy_deg.unwrap_or(self.robot_noise_deg);
        for (name, v) in [
            ("--robot-noise-mm", self.robot_noise_mm),
            ("--robot-noise-deg", self.robot_noise_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                anyhow::bail!("{name} must be a non-negative number, got {v}");
            }
        }
        let three = |name: &str, v: &[f64]| -> Result<[f64; 3]> {
            match v {
                [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
                _ => anyhow::bail!("{name} takes three finite numbers x,y,z; got {v:?}"),
            }
        };
        let patient_motion = match self.moves_at_view {
            Some(k) => {
                if k == 0 || k >= self.views {
                    anyhow::bail!(
                        "--moves-at-view must name a view after the first and before the last (1–{}), got {k}",
                        self.views.saturating_sub(1)
                    );
                }
                Some(camreg::sim::rgbd::PatientMotion {
                    from_view: k,
                    translation_mm: three("--motion-mm", &self.motion_mm)?,
                    rotation_deg: three("--motion-deg", &self.motion_deg)?,
                })
            }
            None => None,
        };
        Ok(RgbdParams {
            depth_model,
            patient_motion,
            robot_noise_mm: self.robot_noise_mm,
            robot_noise_deg: self.robot_noise_deg,
            robot_accuracy_mm,
            robot_accuracy_deg,
            hand_eye_error_mm: self.hand_eye_error_mm,
            hand_eye_error_deg: self.hand_eye_error_deg,
            focal_error_rel: self.focal_error,
            principal_point_error_px: self.principal_point_error_px,
            depth_scale_error: self.depth_scale_error,
            views: self.views,
            width: self.width,
            height: self.height,
            depth: self.rgbd,
            masks: self.masks,
            seed: self.seed,
            ct_spacing_mm: [self.ct_spacing[0], self.ct_spacing[1], self.ct_spacing[2]],
            scene: SceneParams {
                placement: Placement {
                    position: self.position,
                    roll_deg: self.roll_deg,
                    yaw_deg: self.yaw_deg,
                },
                mark: (!self.no_mark).then(MarkDrawing::default),
                head_frame: !self.no_frame,
                ..Default::default()
            },
            ..Default::default()
        })
    }
}

pub fn simulate(a: SimulateArgs, g: &Global) -> Result<i32> {
    let p = a.sim.params()?;
    match a.sequence.frames {
        Some(n) => simulate_sequence(&a.out, &p, &a.sequence, n, a.force, g),
        None => run_simulation(&a.out, &p, &Poses::Arcs, a.force, g),
    }
}

/// A tracking sequence of `n` frames into `out`, all or none.
fn simulate_sequence(
    out: &std::path::Path,
    p: &RgbdParams,
    s: &SequenceArgs,
    n: usize,
    force: bool,
    g: &Global,
) -> Result<i32> {
    if !p.depth {
        anyhow::bail!("--frames simulates a depth stream for tracking: add --rgbd");
    }
    for f in [
        "manifest.json",
        "truth.jsonl",
        "truth.json",
        "ct.nii.gz",
        "targets_ct.csv",
        "ct_skin.ply",
    ] {
        io::check_output(&out.join(f), force)?;
    }
    let t = Instant::now();
    let seq = camreg::sim::motion::Sequence::new(p, s.motion(p.distance_mm), n, s.fps)?;
    let pb = camreg::progress::bar(n as u64, "rendering frames", g.quiet);
    io::all_or_nothing(|| camreg::sim::motion::write_sequence(out, &seq, force, |_| pb.inc(1)))?;
    pb.finish_and_clear();
    println!(
        "simulated {n} depth frames of {}×{} at {} frames/s in {:.2} s into {}",
        p.width,
        p.height,
        s.fps,
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(0)
}

/// Simulates into `out` (refusing to overwrite without `force`), writes the truth, reports.
pub fn run_simulation(
    out: &std::path::Path,
    p: &RgbdParams,
    poses: &Poses,
    force: bool,
    g: &Global,
) -> Result<i32> {
    let mut outputs = vec![
        "manifest.json",
        "ct.nii.gz",
        "truth.json",
        "targets_ct.csv",
        "ct_skin.ply",
    ];
    if matches!(poses, Poses::Plan { .. }) {
        outputs.push("presets.json");
    }
    for f in outputs {
        io::check_output(&out.join(f), force)?;
    }
    let t = Instant::now();
    let pb = camreg::progress::spinner("rendering", g.quiet);
    // the capture and its truth, all or none
    let truth = io::all_or_nothing(|| {
        let truth = simulate_rgbd_with(out, p, poses, force)?;
        truth.write(out, p, force)?;
        camreg::Result::Ok(truth)
    })?;
    pb.finish_and_clear();
    println!(
        "simulated {} {} views of {}×{} in {:.2} s into {}",
        truth.base_from_cam.len(),
        if p.depth { "RGB-D" } else { "RGB" },
        p.width,
        p.height,
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(0)
}

/// Multi-view stereo of an RGB capture.
fn reconstruct_rgb(a: &ReconstructArgs, capture: &Capture, g: &Global) -> Result<i32> {
    use camreg::reconstruct::mvs::{reconstruct_with_views, MvsParams};
    if a.min_depth_mm.is_some()
        || a.max_depth_mm.is_some()
        || a.min_support.is_some()
        || a.truncation_mm.is_some()
        || a.fusion != Fusion::Leaves
    {
        tracing::warn!(
            "--fusion, --min-depth-mm, --max-depth-mm, --min-support and --truncation-mm are depth fusion's: {} is an RGB capture, they are not used",
            a.capture.display()
        );
    }
    if let Some(s) = &a.stats {
        io::check_output(s, a.force)?;
    }
    if let Some(r) = &a.report {
        io::check_output(&r.join("index.html"), a.force)?;
    }
    let p = MvsParams {
        level: a.level,
        cell: a.csize,
        threshold: a.threshold,
        window: a.wsize,
        min_images: a.min_images,
        max_angle_deg: a.max_angle,
        two_view: a.two_view_baseline,
        mls_neighbours: a.mls_neighbours,
        ..Default::default()
    };
    p.check()?;
    let ink = match a.paint.as_str() {
        "none" => None,
        c => Some(camreg::register::mark::MarkColour::parse(c).context("--paint")?),
    };
    camreg::limits::check_count("threads", a.threads, 0, camreg::limits::MAX_THREADS)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build()
        .context("starting the worker threads")?;
    let t = Instant::now();
    let pb = camreg::progress::spinner("multi-view stereo", g.quiet);
    let (cloud, _, stats) = pool.install(|| match &ink {
        Some(k) => reconstruct_with_views(capture, &p, Some(&|c| k.matches(c))),
        None => reconstruct_with_views(capture, &p, None),
    })?;
    pb.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    if cloud.is_empty() {
        anyhow::bail!(
            "{}: multi-view stereo found no photo-consistent patch ({} features, {} seeds): \
             check the poses, the hand-eye calibration and the texture",
            a.capture.display(),
            stats.features,
            stats.seeds
        );
    }
    // every output, or none of them
    camreg::io::all_or_nothing(|| {
        write_cloud_and_stats(a, &cloud, serde_json::json!({"params": p, "stats": stats}))?;
        if let Some(dir) = &a.report {
            let cameras = (0..capture.manifest.frames.len())
                .map(|i| capture.base_from_cam(i).map(|x| *x.iso()))
                .collect::<camreg::Result<Vec<_>>>()?;
            let notes = [format!(
                "{} at level {}, csize {}, threshold {}, wsize {}, min images {}{}",
                a.capture.display(),
                p.level,
                p.cell,
                p.threshold,
                p.window,
                p.min_images,
                match stats.masked_views {
                    0 => String::new(),
                    n => format!("; segmentation masks on {n} views"),
                }
            )];
            let page = camreg::eval::pages::stereo_page(
                &cloud,
                &stats,
                &cameras,
                &capture.manifest.intrinsics,
                &notes,
            )?;
            let path = page.write(dir, a.force)?;
            println!("report: {}", path.display());
        }
        let median = stats.median_consistency();
        for &v in &stats.suspect_views {
            tracing::warn!(
                "view {v}: only {:.0} % of the patches it should see are photo-consistent in it \
             (median {:.0} %): its pose or image is suspect",
                100.0 * stats.view_consistency[v],
                100.0 * median
            );
        }
        println!(
        "stereo of {} views{} at level {}: {} features, {} seeds, patches per round {:?} → {:?}{}, \
         {} points{} in {secs:.2} s: {}{}",
        stats.views,
        match stats.masked_views {
            0 => String::new(),
            n => format!(" ({n} with masks)"),
        },
        p.level,
        stats.features,
        stats.seeds,
        stats.expanded,
        stats.filtered,
        two_view_summary(&stats, p.two_view),
        cloud.len(),
        match stats.painted {
            0 => String::new(),
            n => format!(" ({n} of them ink pixels painted on the surface)"),
        },
        a.out.display(),
        if stats.suspect_views.is_empty() {
            String::new()
        } else {
            format!("; suspect views {:?}", stats.suspect_views)
        }
    );
        Ok(0)
    })
}

/// The two-view round as the summary line tells it: its baseline, or why it was left out.
fn two_view_summary(
    stats: &camreg::reconstruct::mvs::MvsStats,
    asked: camreg::reconstruct::mvs::TwoView,
) -> String {
    let agreement = stats.pose_agreement_px.map_or(
        "too few pairs to tell how well the views agree".into(),
        |e| format!("nine pairs of views in ten agree within {e:.2} px"),
    );
    match (stats.two_view_baseline_deg, asked) {
        (Some(b), _) => format!(" (two-view round at {b:.0}°; {agreement})"),
        (None, camreg::reconstruct::mvs::TwoView::Auto) => {
            format!(" (no two-view round: {agreement})")
        }
        (None, _) => String::new(),
    }
}

/// TSDF fusion of an RGB-D capture (`--fusion tsdf`).
fn reconstruct_tsdf(a: &ReconstructArgs, capture: &Capture, g: &Global) -> Result<i32> {
    use camreg::reconstruct::{fuse_tsdf, TsdfParams};
    if a.min_support.is_some() {
        tracing::warn!("--min-support is leaf fusion's: not used by --fusion tsdf");
    }
    let d = TsdfParams::default();
    let p = TsdfParams {
        voxel_mm: a.voxel_mm,
        truncation_mm: a
            .truncation_mm
            .unwrap_or(camreg::reconstruct::tsdf::TRUNCATION_VOXELS * a.voxel_mm),
        min_depth_mm: a.min_depth_mm.unwrap_or(d.min_depth_mm),
        max_depth_mm: a.max_depth_mm.unwrap_or(d.max_depth_mm),
        ..d
    };
    p.validate()?;
    if let Some(s) = &a.stats {
        io::check_output(s, a.force)?;
    }
    let t = Instant::now();
    let pb = camreg::progress::spinner("fusing depth (TSDF)", g.quiet);
    let (cloud, stats) = fuse_tsdf(capture, &p)?;
    pb.finish_and_clear();
    let fuse_s = t.elapsed().as_secs_f64();
    if cloud.is_empty() {
        anyhow::bail!(
            "the TSDF of {} has no surface: no two neighbouring voxels seen on both sides of one ({} voxels observed); check the poses, or use a larger --truncation-mm",
            a.capture.display(),
            stats.voxels_observed
        );
    }
    io::all_or_nothing(|| {
        write_cloud_and_stats(
            a,
            &cloud,
            serde_json::json!({
                "method": "tsdf",
                "tsdf": p,
                "stats": stats,
                "frames": capture.manifest.frames.len(),
                "points": cloud.len(),
                "seconds": fuse_s,
            }),
        )
    })?;
    println!(
        "fused {} frames by TSDF ({} mm voxels, {} mm truncation, depth {}–{} mm) into {} surface points in {fuse_s:.2} s: {}",
        capture.manifest.frames.len(),
        p.voxel_mm,
        p.truncation_mm,
        p.min_depth_mm,
        p.max_depth_mm,
        cloud.len(),
        a.out.display()
    );
    Ok(0)
}

/// The reconstructed cloud to `--out` and, when asked, `stats` to `--stats` (inside the
/// caller's `all_or_nothing`).
fn write_cloud_and_stats(
    a: &ReconstructArgs,
    cloud: &camreg::cloud::PointCloud,
    stats: serde_json::Value,
) -> camreg::Result<()> {
    io::write_cloud(
        &a.out,
        cloud,
        io::WriteOptions {
            ascii: false,
            force: a.force,
        },
    )?;
    if let Some(s) = &a.stats {
        io::json::write_json(s, &stats, a.force)?;
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct ReconstructArgs {
    /// Capture folder (with manifest.json).
    capture: PathBuf,
    /// Output cloud (.ply or .pcd), base frame, mm, with colours and normals.
    #[arg(long, short)]
    out: PathBuf,
    /// Leaf size of the fused cloud, or the TSDF voxel with `--fusion tsdf` (mm; RGB-D).
    #[arg(long, default_value_t = 1.0)]
    voxel_mm: f64,
    /// Depth range fused (mm; RGB-D): nearer and farther pixels are ignored [default: 100 and
    /// 1500].
    #[arg(long)]
    min_depth_mm: Option<f64>,
    #[arg(long)]
    max_depth_mm: Option<f64>,
    /// Support a leaf needs (RGB-D, leaf fusion): pixels behind it, each counted for the
    /// leaves its footprint covers (so near the camera this many pixels, far from it one)
    /// [default: 2].
    #[arg(long)]
    min_support: Option<usize>,
    /// How depth is fused (RGB-D): `leaves` averages the pixels falling in each voxel; `tsdf`
    /// averages truncated signed distances along the rays and reads the surface back from the
    /// volume (smoother on noisy real depth).
    #[arg(long, value_enum, default_value_t = Fusion::Leaves)]
    fusion: Fusion,
    /// Truncation of the signed distance (mm; `--fusion tsdf`) [default: 4 voxels].
    #[arg(long)]
    truncation_mm: Option<f64>,
    /// Multi-view stereo (RGB captures), PMVS's knobs: pyramid level (0 full, 1 half, …).
    #[arg(long, default_value_t = 1)]
    level: u32,
    /// Threads (0: all cores). The output is the same for any number.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Cell size in pixels at the level (PMVS `csize`).
    #[arg(long, default_value_t = 2)]
    csize: usize,
    /// Smallest NCC for a view to see a patch (PMVS `threshold`).
    #[arg(long, default_value_t = 0.7)]
    threshold: f64,
    /// Patch grid samples per side (PMVS `wsize`).
    #[arg(long, default_value_t = 7)]
    wsize: usize,
    /// Views that must see a patch (PMVS `minImageNum`).
    #[arg(long, default_value_t = 3)]
    min_images: usize,
    /// Largest angle between a patch's normal and a view that sees it (degrees).
    #[arg(long, default_value_t = 60.0)]
    max_angle: f64,
    /// A last round in which two views at least this far apart (degrees) make the patches no
    /// third view sees: `auto` measures how well the capture's pairs of views agree and picks
    /// the baseline (or leaves the round out under pose noise), `off`, or a baseline in degrees.
    #[arg(long, default_value = "auto")]
    two_view_baseline: camreg::reconstruct::mvs::TwoView,
    /// Patches each finished patch's quadric is fitted to (moving least squares: the patches'
    /// depth noise averaged out); 0 for the raw patches.
    #[arg(long, default_value_t = 24)]
    mls_neighbours: usize,
    /// Paint the pixels of a drawn mark's colour (violet, purple, blue, green or #RRGGBB; `none`
    /// for none) onto the stereo's surface at pixel resolution, as `register --capture` does: its
    /// lines are narrower than the stereo's cells (RGB).
    #[arg(long, default_value = "violet")]
    paint: String,
    /// Write the stereo's statistics (patches per round, seconds per stage, per-view
    /// consistency) as JSON.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Write a report (DIR/index.html) of the stereo: pictures of the cloud, per-view
    /// consistency, patches per round and seconds per stage (RGB captures).
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    #[arg(long)]
    force: bool,
}

/// Depth fusion method of `reconstruct`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Fusion {
    Leaves,
    Tsdf,
}

pub fn reconstruct(a: ReconstructArgs, g: &Global) -> Result<i32> {
    io::check_output(&a.out, a.force)?;
    io::format_of(&a.out)?;
    let capture = Capture::open(&a.capture)
        .with_context(|| format!("opening capture {}", a.capture.display()))?;
    if !capture.manifest.is_rgbd() {
        return reconstruct_rgb(&a, &capture, g);
    }
    if a.report.is_some() {
        anyhow::bail!("--report is written for the multi-view stereo of RGB captures; {} is RGB-D (use --stats for the fusion's figures)", a.capture.display());
    }
    if a.fusion == Fusion::Tsdf {
        return reconstruct_tsdf(&a, &capture, g);
    }
    if a.truncation_mm.is_some() {
        tracing::warn!("--truncation-mm is the TSDF's (--fusion tsdf): not used by leaf fusion");
    }
    let d = FusionParams::default();
    let p = FusionParams {
        voxel_mm: a.voxel_mm,
        min_depth_mm: a.min_depth_mm.unwrap_or(d.min_depth_mm),
        max_depth_mm: a.max_depth_mm.unwrap_or(d.max_depth_mm),
        min_support: a.min_support.unwrap_or(d.min_support),
        ..d
    };
    p.validate()?;
    if let Some(s) = &a.stats {
        io::check_output(s, a.force)?;
    }
    let t = Instant::now();
    let pb = camreg::progress::spinner("fusing depth", g.quiet);
    let cloud = fuse_rgbd(&capture, &p)?;
    pb.finish_and_clear();
    let fuse_s = t.elapsed().as_secs_f64();
    io::all_or_nothing(|| {
        write_cloud_and_stats(
            &a,
            &cloud,
            serde_json::json!({
                "method": "leaves",
                "fusion": p,
                "frames": capture.manifest.frames.len(),
                "points": cloud.len(),
                "seconds": fuse_s,
            }),
        )
    })?;
    println!(
        "fused {} frames into {} points ({} mm leaves, depth {}–{} mm) in {fuse_s:.2} s: {}",
        capture.manifest.frames.len(),
        cloud.len(),
        p.voxel_mm,
        p.min_depth_mm,
        p.max_depth_mm,
        a.out.display()
    );
    Ok(0)
}
