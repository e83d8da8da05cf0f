//! `camreg calibrate`: board renderings, camera intrinsics, hand-eye, pose planning, the RGB-D
//! bracket target and pivot calibration.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use camreg::calib::handeye;
use camreg::calib::{self, Board, BoardView, IntrinsicsOptions};
use camreg::camera::Intrinsics;
use camreg::capture::import::read_pose_file;
use camreg::capture::manifest::Capture;
use camreg::geometry::pose::{Cam, Flange};
use camreg::geometry::{Iso3, Point3, Pose};
use camreg::io::{atomic_write, check_output, json as cjson, Unit};

use super::Global;

pub const EXAMPLE: &str = "Examples:
  camreg calibrate board calib-targets/chessboard-9x6-25mm.toml --out board.svg
  camreg calibrate intrinsics --board calib-targets/chessboard-9x6-25mm.toml \\
      --images 'data/opencv-chessboard/left*.jpg' --out camera.json";

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Render a board definition as a printable SVG (1:1, mm).
    Board(BoardArgs),
    /// Camera intrinsics (Zhang + bundle adjustment) from board images.
    Intrinsics(IntrinsicsArgs),
    /// Board corners found in each image (ids and pixels; ChArUco markers too) as JSON, to
    /// compare detectors or plot: {"images": [{"path", "corners": [{"id", "x", "y"}], "markers"}]}.
    Detect(DetectArgs),
    /// Eye-in-hand calibration T_flange_cam: five solvers compared, then refined.
    HandEye(HandEyeArgs),
    /// Propose calibration stations around a board, or diagnose a robot pose file.
    Plan(PlanArgs),
    /// Tip offset of a tool pivoted about a fixed point (poses T_base_tool, one per line).
    Pivot(PivotArgs),
    /// Pose of an angle bracket (three orthogonal faces) in a depth cloud: the RGB-D target.
    Bracket(BracketArgs),
}

#[derive(Debug, Args)]
pub struct PivotArgs {
    /// Pose file: one row-major 4x4 T_base_tool (or T_base_flange) per line.
    #[arg(long)]
    poses: PathBuf,
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    pose_unit: Unit,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct BracketArgs {
    /// Depth cloud of the bracket in the camera frame (.ply, .pcd).
    #[arg(long)]
    cloud: PathBuf,
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    unit: Unit,
    /// Arm lengths x,y,z of the bracket (mm); they must differ.
    #[arg(long)]
    arms: String,
    /// RANSAC inlier distance (mm).
    #[arg(long, default_value_t = 1.0)]
    threshold_mm: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct HandEyeArgs {
    /// Board images with robot poses; or give --capture instead.
    #[arg(long, required_unless_present_any = ["capture", "target_poses"])]
    board: Option<PathBuf>,
    #[arg(long, num_args = 1..)]
    images: Vec<String>,
    /// Robot pose file: one row-major 4x4 T_base_flange per line, line i with image i.
    #[arg(long, conflicts_with = "capture")]
    robot_poses: Option<PathBuf>,
    /// Unit of the robot pose translations.
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    pose_unit: Unit,
    /// A capture folder of board images (its manifest gives the poses and the camera).
    #[arg(long)]
    capture: Option<PathBuf>,
    /// Target poses measured otherwise (e.g. `calibrate bracket`): one row-major 4x4
    /// T_cam_target per line (mm), line i with robot pose i; replaces --board/--images.
    #[arg(long, conflicts_with_all = ["capture", "images", "board"])]
    target_poses: Option<PathBuf>,
    /// Camera file (from `calibrate intrinsics`); without it the intrinsics are calibrated from
    /// the same images first.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Robot pose noise per axis assumed by the refinement: translation (mm)…
    #[arg(long, default_value_t = 0.2)]
    robot_sigma_mm: f64,
    /// …and rotation (degrees). Both 0 take the robot poses as exact.
    #[arg(long, default_value_t = 0.03)]
    robot_sigma_deg: f64,
    /// Refine the intrinsics with X and T_base_target (only with accurate robot poses).
    #[arg(long)]
    refine_intrinsics: bool,
    /// Tolerance on the 95 % error bound of T_flange_cam at the working distance (the median
    /// board distance, mm): above it the verdict is `uncertain` (exit code 1).
    #[arg(long, default_value_t = 2.0)]
    max_error_mm: f64,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Diagnose this robot pose file instead of planning.
    #[arg(long)]
    diagnose: Option<PathBuf>,
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    pose_unit: Unit,
    /// Board pose in the base frame: a JSON file with "T_base_target" (mm).
    #[arg(long, required_unless_present = "diagnose")]
    board_pose: Option<PathBuf>,
    /// Board definition (its centre is aimed at).
    #[arg(long, required_unless_present = "diagnose")]
    board: Option<PathBuf>,
    /// Approximate hand-eye: a JSON file with "T_flange_cam" (identity when absent).
    #[arg(long)]
    hand_eye: Option<PathBuf>,
    #[arg(long, default_value_t = 15)]
    stations: usize,
    #[arg(long, default_value_t = 400.0)]
    distance_mm: f64,
    #[arg(long, default_value_t = 30.0)]
    cone_deg: f64,
    #[arg(long, default_value_t = 1200.0)]
    max_reach_mm: f64,
    #[arg(long, short)]
    out: Option<PathBuf>,
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct BoardArgs {
    board: PathBuf,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

/// Board images, given as paths or quoted glob patterns.
#[derive(Debug, Args)]
pub struct Images {
    /// Board definition (calib-targets/*.toml).
    #[arg(long)]
    board: PathBuf,
    /// Images (paths or glob patterns; taken in name order).
    #[arg(long, num_args = 1.., required = true)]
    images: Vec<String>,
}

#[derive(Debug, Args)]
pub struct DetectArgs {
    #[command(flatten)]
    images: Images,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct IntrinsicsArgs {
    #[command(flatten)]
    images: Images,
    /// Keep fx = fy (OpenCV's CALIB_FIX_ASPECT_RATIO).
    #[arg(long)]
    fix_aspect_ratio: bool,
    /// Do not estimate k3.
    #[arg(long)]
    no_k3: bool,
    /// Do not estimate the tangential distortion p1, p2.
    #[arg(long)]
    no_tangential: bool,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn run(c: CalibrateCommand, g: &Global) -> Result<i32> {
    match c {
        CalibrateCommand::Board(a) => board_svg(a),
        CalibrateCommand::Intrinsics(a) => intrinsics(a, g),
        CalibrateCommand::Detect(a) => detect(a, g),
        CalibrateCommand::HandEye(a) => hand_eye(a, g),
        CalibrateCommand::Plan(a) => plan(a),
        CalibrateCommand::Pivot(a) => pivot(a),
        CalibrateCommand::Bracket(a) => bracket(a),
    }
}

fn board_svg(a: BoardArgs) -> Result<i32> {
    let b = Board::read(&a.board)?;
    let svg = b.to_svg()?;
    atomic_write(&a.out, a.force, |w| {
        std::io::Write::write_all(w, svg.as_bytes()).map_err(|e| camreg::Error::io(&a.out, e))
    })?;
    println!(
        "wrote {} ({}×{} inner corners, {} mm squares)",
        a.out.display(),
        b.cols(),
        b.rows(),
        b.square_mm
    );
    Ok(0)
}

/// `calibrate detect`: per image, the corner ids (OpenCV's numbering: row by row from the
/// board's origin) and pixels (pixel centres at integers), and the ChArUco marker ids. An image
/// without the board is listed with no corners and the reason.
fn detect(a: DetectArgs, g: &Global) -> Result<i32> {
    use rayon::prelude::*;
    check_output(&a.out, a.force)?;
    let board = Board::read(&a.images.board)?;
    let paths = expand_images(&a.images.images)?;
    let pb = camreg::progress::bar(paths.len() as u64, "detecting", g.quiet);
    let per_image: Vec<serde_json::Value> = paths
        .par_iter()
        .map(|p| {
            let what = p.display().to_string();
            let img = image::open(p)
                .map_err(|e| camreg::Error::format(p, format!("cannot read the image: {e}")))?
                .to_luma8();
            let found: camreg::Result<calib::detect::BoardCorners> =
                if board.kind == camreg::calib::BoardKind::Charuco {
                    calib::detect::charuco_corners(&img, &board, &what).map(|mut c| {
                        c.markers.sort_by_key(|m| m.id);
                        c
                    })
                } else {
                    // a chessboard's corners numbered row by row from its origin corner
                    calib::detect(&img, &board, &what).map(|v| {
                        let cols = board.cols() as f64;
                        let ids = v.board_mm.iter().map(|b| {
                            ((b.y / board.square_mm).round() * cols + (b.x / board.square_mm).round()) as u32
                        });
                        calib::detect::BoardCorners {
                            corners: ids.zip(v.image_px).collect(),
                            markers: Vec::new(),
                        }
                    })
                };
            pb.inc(1);
            let entry = match found {
                Ok(calib::detect::BoardCorners { corners, markers }) => json!({
                    "path": what,
                    "corners": corners.iter().map(|(id, p)| json!({"id": id, "x": p[0], "y": p[1]})).collect::<Vec<_>>(),
                    "markers": markers.iter().map(|m| m.id).collect::<Vec<_>>(),
                    "marker_corners": markers.iter().map(|m| json!({"id": m.id, "corners": m.corners, "corrected_bits": m.hamming})).collect::<Vec<_>>(),
                }),
                Err(e) => json!({"path": what, "corners": [], "markers": [], "error": e.to_string()}),
            };
            camreg::Result::Ok(entry)
        })
        .collect::<camreg::Result<_>>()?;
    pb.finish_and_clear();
    for e in &per_image {
        println!(
            "{}: {} corners, {} markers",
            e["path"].as_str().unwrap_or(""),
            e["corners"].as_array().map_or(0, Vec::len),
            e["markers"].as_array().map_or(0, Vec::len)
        );
    }
    cjson::write_json(
        &a.out,
        &json!({"board": a.images.board.display().to_string(), "images": per_image}),
        a.force,
    )?;
    Ok(0)
}

/// Expands the image arguments: globs in name order, plain paths as given.
pub fn expand_images(args: &[String]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for a in args {
        if a.contains(['*', '?', '[']) {
            let mut m: Vec<PathBuf> = glob::glob(a)
                .with_context(|| format!("bad glob pattern `{a}`"))?
                .filter_map(|p| p.ok())
                .collect();
            if m.is_empty() {
                bail!("no image matches `{a}`");
            }
            m.sort();
            out.extend(m);
        } else {
            let p = PathBuf::from(a);
            if !p.is_file() {
                bail!("{}: no such image", p.display());
            }
            out.push(p);
        }
    }
    Ok(out)
}

/// Detects the board in every image; images without it are reported and left out.
pub fn detect_all(
    board: &Path,
    paths: &[PathBuf],
    g: &Global,
) -> Result<(Board, Vec<Option<BoardView>>)> {
    let board = Board::read(board)?;
    let pb = camreg::progress::bar(paths.len() as u64, "detecting", g.quiet);
    let found = calib::detect::detect_files(paths, &board, &pb)?;
    pb.finish_and_clear();
    let mut views = Vec::new();
    for (p, r) in paths.iter().zip(found) {
        match r {
            Ok(v) => views.push(Some(v)),
            Err(e) => {
                tracing::warn!("{}: skipped: {e}", p.display());
                views.push(None);
            }
        }
    }
    let n = views.iter().flatten().count();
    tracing::info!("board found in {n} of {} images", paths.len());
    Ok((board, views))
}

fn name(p: &Path) -> String {
    p.display().to_string()
}

fn intrinsics(a: IntrinsicsArgs, g: &Global) -> Result<i32> {
    check_output(&a.out, a.force)?;
    let paths = expand_images(&a.images.images)?;
    let (_, views) = detect_all(&a.images.board, &paths, g)?;
    let (names, views): (Vec<String>, Vec<BoardView>) = paths
        .iter()
        .zip(views)
        .filter_map(|(p, v)| v.map(|v| (name(p), v)))
        .unzip();
    let opts = IntrinsicsOptions {
        fix_aspect_ratio: a.fix_aspect_ratio,
        k3: !a.no_k3,
        tangential: !a.no_tangential,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let r = calib::calibrate(&views, &names, &opts)?;
    let c = &r.camera;
    let out = json!({
        "width": c.width, "height": c.height,
        "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
        "dist": c.distortion,
        "uncertainty": intrinsics_uncertainty(&r.covariance),
        "rms_px": r.rms_px,
        "images": r.images,
        "coverage": r.coverage,
        "warnings": r.warnings,
        "solver": r.solver,
        "board": a.images.board,
        "time_s": t.elapsed().as_secs_f64(),
    });
    cjson::write_json(&a.out, &out, a.force)?;
    println!(
        "fx {:.2} fy {:.2} cx {:.2} cy {:.2}  dist [{}]  RMS {:.3} px over {} of {} images -> {}",
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        c.distortion
            .iter()
            .map(|d| format!("{d:.4}"))
            .collect::<Vec<_>>()
            .join(", "),
        r.rms_px,
        r.images.iter().filter(|i| i.used).count(),
        paths.len(),
        a.out.display()
    );
    Ok(0)
}

/// The `"uncertainty"` block of a camera file: the covariance and each parameter's sd.
fn intrinsics_uncertainty(cov: &[[f64; 9]; 9]) -> serde_json::Value {
    let order = camreg::uncertainty::INTRINSICS_ORDER;
    json!({
        "parameters": order,
        "covariance": cov,
        "sd": order.iter().enumerate().map(|(i, n)| (n.to_string(), json!(cov[i][i].max(0.0).sqrt()))).collect::<serde_json::Map<_, _>>(),
        "note": "from the bundle adjustment's normal equations, scaled by the residual variance; parameters held fixed have 0",
    })
}

/// A camera file (from `calibrate intrinsics`, or written by hand) and the covariance it
/// states, when it has one.
pub fn read_camera(
    path: &Path,
) -> Result<(
    Intrinsics,
    Option<camreg::uncertainty::IntrinsicsCovariance>,
)> {
    let c = camreg::capture::camera_file::read(path)?;
    tracing::debug!("{}: {} intrinsics", path.display(), c.format);
    Ok((c.intrinsics, c.covariance))
}

fn hand_eye(a: HandEyeArgs, g: &Global) -> Result<i32> {
    check_output(&a.out, a.force)?;
    if let Some(tp) = &a.target_poses {
        let rp = a
            .robot_poses
            .as_ref()
            .context("--target-poses needs --robot-poses")?;
        let robot: Vec<Iso3> = read_pose_file(rp, a.pose_unit)?
            .iter()
            .map(|p| *p.iso())
            .collect();
        let target: Vec<Iso3> = read_pose_file(tp, Unit::Mm)?
            .iter()
            .map(|p| *p.iso())
            .collect();
        if robot.len() != target.len() {
            bail!(
                "{} robot poses in {} but {} target poses in {}",
                robot.len(),
                rp.display(),
                target.len(),
                tp.display()
            );
        }
        let r = handeye::calibrate_poses(&robot, &target)?;
        return report_hand_eye(&a.out, a.force, &r, json!(null), None, 0.0);
    }
    let board_path = a.board.clone().context("--board is needed")?;
    let mut capture_cov = None;
    let (paths, poses, camera) = match &a.capture {
        Some(dir) => {
            let cap = Capture::open(dir)?;
            capture_cov = cap
                .manifest
                .uncertainty
                .as_ref()
                .and_then(|u| u.intrinsics.as_ref())
                .map(|k| k.covariance);
            let paths: Vec<PathBuf> = cap
                .manifest
                .frames
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    f.rgb
                        .as_ref()
                        .map(|r| dir.join(r))
                        .with_context(|| format!("{}: frame {i} has no image", dir.display()))
                })
                .collect::<Result<_>>()?;
            let poses: Vec<Iso3> = cap.base_from_flange.iter().map(|p| *p.iso()).collect();
            (paths, poses, Some(cap.manifest.intrinsics))
        }
        None => {
            let rp = a
                .robot_poses
                .as_ref()
                .context("give --robot-poses (or --capture)")?;
            if a.images.is_empty() {
                bail!("give --images (or --capture)");
            }
            let paths = expand_images(&a.images)?;
            let poses: Vec<Iso3> = read_pose_file(rp, a.pose_unit)?
                .iter()
                .map(|p| *p.iso())
                .collect();
            if poses.len() != paths.len() {
                bail!(
                    "{}: {} robot poses for {} images; line i of the pose file goes with image i",
                    rp.display(),
                    poses.len(),
                    paths.len()
                );
            }
            (paths, poses, None)
        }
    };
    let (_, views) = detect_all(&board_path, &paths, g)?;
    let names: Vec<String> = paths.iter().map(|p| name(p)).collect();
    let (camera, camera_cov) = match (&a.camera, camera) {
        (Some(p), _) => {
            let (c, k) = read_camera(p)?;
            (c, k.map(|k| k.covariance))
        }
        (None, Some(c)) => (c, capture_cov),
        (None, None) => {
            tracing::info!("no --camera: calibrating the intrinsics from the same images");
            let (n, v): (Vec<String>, Vec<BoardView>) = names
                .iter()
                .zip(&views)
                .filter_map(|(n, v)| v.clone().map(|v| (n.clone(), v)))
                .unzip();
            let r = calib::calibrate(&v, &n, &IntrinsicsOptions::default())?;
            (r.camera, Some(r.covariance))
        }
    };
    if camera_cov.is_none() {
        tracing::warn!(
            "the camera states no covariance: the hand-eye uncertainty leaves the intrinsics' out"
        );
    }
    let kept: Vec<usize> = (0..views.len()).filter(|&i| views[i].is_some()).collect();
    let station_poses: Vec<Iso3> = kept.iter().map(|&i| poses[i]).collect();
    let station_views: Vec<&BoardView> = views.iter().flatten().collect();
    let t = std::time::Instant::now();
    let opts = handeye::RefineOptions {
        robot_sigma_mm: a.robot_sigma_mm,
        robot_sigma_deg: a.robot_sigma_deg,
        tolerance_mm: a.max_error_mm,
        intrinsics: a.refine_intrinsics,
    };
    let r = handeye::calibrate_with(
        &station_poses,
        &station_views,
        &camera,
        camera_cov.as_ref(),
        &opts,
    )?;
    let elapsed = t.elapsed().as_secs_f64();
    let images = json!(names
        .iter()
        .zip(&views)
        .map(|(n, v)| json!({"image": n, "board_found": v.is_some()}))
        .collect::<Vec<_>>());
    report_hand_eye(&a.out, a.force, &r, images, Some(&camera), elapsed)
}

/// Writes the hand-eye result file and prints the comparison table.
fn report_hand_eye(
    out_path: &Path,
    force: bool,
    r: &handeye::HandEyeResult,
    images: serde_json::Value,
    camera: Option<&Intrinsics>,
    elapsed: f64,
) -> Result<i32> {
    let mut out = r.to_json()?;
    out["images"] = images;
    out["camera"] = json!(camera);
    out["time_s"] = json!(elapsed);
    cjson::write_json(out_path, &out, force)?;
    println!(
        "{:<11} {:>9} {:>9} {:>11} {:>11} {:>9}",
        "method", "rot °", "trans mm", "spread mm", "spread °", "reproj px"
    );
    for (n, m) in &r.methods {
        match m {
            Ok(m) => {
                let s = &m.residuals;
                println!(
                    "{n:<11} {:>9.4} {:>9.3} {:>11.3} {:>11.4} {:>9.3}",
                    s.rotation_deg,
                    s.translation_mm,
                    s.base_target_spread_mm,
                    s.base_target_spread_deg,
                    s.reprojection_px
                );
            }
            Err(e) => println!("{n:<11} failed: {e}"),
        }
    }
    if let Some(f) = &r.refinement {
        println!(
            "refined model: {:.3} px with robot-pose corrections of {:.3} mm / {:.4}° RMS (pixel noise {:.3} px)",
            f.model_reprojection_px, f.robot_correction_rms_mm, f.robot_correction_rms_deg, f.pixel_sigma_px
        );
    }
    if let Some(u) = &r.uncertainty {
        println!(
            "uncertainty (95 %): {:.3} mm / {:.4}° at the camera, {:.3} mm at {:.0} mm in front of it{}",
            u.translation_95_mm,
            u.rotation_95_deg,
            u.at_working_distance_95_mm,
            u.working_distance_mm,
            if u.inflation > 1.0 {
                format!(" (grown ×{:.1} in variance: {})", u.inflation, u.reasons.join("; "))
            } else {
                String::new()
            }
        );
    }
    let tv = r.flange_from_cam.translation.vector;
    println!(
        "recommended: {} — T_flange_cam t = ({:.2}, {:.2}, {:.2}) mm, {} stations; verdict: {} -> {}",
        r.recommended,
        tv.x,
        tv.y,
        tv.z,
        r.stations,
        r.verdict,
        out_path.display()
    );
    Ok(
        if r.verdict.starts_with("poor") || r.verdict.starts_with("uncertain") {
            super::not_ok("calibrate hand-eye", format!("verdict {}", r.verdict))
        } else {
            0
        },
    )
}

fn plan(a: PlanArgs) -> Result<i32> {
    if let Some(p) = &a.diagnose {
        let poses: Vec<Iso3> = read_pose_file(p, a.pose_unit)?
            .iter()
            .map(|p| *p.iso())
            .collect();
        let d = calib::plan::diagnose(&poses);
        println!(
            "{} stations: largest rotation {:.1}°, second-axis rotation {:.1}° RMS, axis spread {:.3}, translation condition {:.1}",
            d.stations, d.max_rotation_deg, d.second_axis_rotation_deg, d.axis_spread, d.translation_condition
        );
        for w in &d.warnings {
            println!("warning: {w}");
        }
        if let Some(out) = &a.out {
            cjson::write_json(out, &d, a.force)?;
        }
        return Ok(match &d.error {
            Some(e) => {
                eprintln!("error: {e}");
                1
            }
            None => 0,
        });
    }
    let out = a.out.as_ref().context("--out is needed for a plan")?;
    check_output(out, a.force)?;
    let board = Board::read(a.board.as_ref().context("--board is needed")?)?;
    let z = cjson::read_transform(
        a.board_pose.as_ref().context("--board-pose is needed")?,
        "T_base_target",
    )?;
    let x: Pose<Flange, Cam> = match &a.hand_eye {
        Some(p) => Pose::from_iso(cjson::read_transform(p, "T_flange_cam")?),
        None => Pose::identity(),
    };
    let centre = Point3::new(
        (board.cols() - 1) as f64 * board.square_mm / 2.0,
        (board.rows() - 1) as f64 * board.square_mm / 2.0,
        0.0,
    );
    let opts = calib::plan::PlanOptions {
        distance_mm: a.distance_mm,
        cone_deg: a.cone_deg,
        max_reach_mm: a.max_reach_mm,
        ..Default::default()
    };
    let (presets, d) = calib::plan::plan(&z, &centre, a.stations, &x, &opts)?;
    camreg::capture::plan::write(out, &presets, &x, a.force)?;
    println!(
        "{} stations -> {}: second-axis rotation {:.1}° RMS, translation condition {:.1}",
        presets.len(),
        out.display(),
        d.second_axis_rotation_deg,
        d.translation_condition
    );
    for w in &d.warnings {
        println!("warning: {w}");
    }
    Ok(0)
}

fn pivot(a: PivotArgs) -> Result<i32> {
    check_output(&a.out, a.force)?;
    let poses: Vec<Iso3> = read_pose_file(&a.poses, a.pose_unit)?
        .iter()
        .map(|p| *p.iso())
        .collect();
    let p = calib::pivot::pivot(&poses)?;
    let t = p.tip_tool_mm;
    let out = json!({
        "tip_tool_mm": t,
        "pivot_base_mm": p.pivot_base_mm,
        "T_flange_tool": [[1.0, 0.0, 0.0, t[0]], [0.0, 1.0, 0.0, t[1]], [0.0, 0.0, 1.0, t[2]], [0.0, 0.0, 0.0, 1.0]],
        "note": "pivoting fixes the tip, not the tool's axes: T_flange_tool carries the flange's orientation",
        "rms_mm": p.rms_mm,
        "max_mm": p.max_mm,
        "rotation_range_deg": p.rotation_range_deg,
        "poses": poses.len(),
        "warnings": p.warnings,
    });
    cjson::write_json(&a.out, &out, a.force)?;
    for w in &p.warnings {
        tracing::warn!("{w}");
    }
    println!(
        "tip ({:.2}, {:.2}, {:.2}) mm in the tool frame, pivot ({:.2}, {:.2}, {:.2}) mm; RMS {:.3} mm, max {:.3} mm over {} poses -> {}",
        t[0], t[1], t[2], p.pivot_base_mm[0], p.pivot_base_mm[1], p.pivot_base_mm[2], p.rms_mm, p.max_mm, poses.len(), a.out.display()
    );
    Ok(0)
}

fn bracket(a: BracketArgs) -> Result<i32> {
    check_output(&a.out, a.force)?;
    let arms: [f64; 3] = super::parse_numbers(&a.arms, "--arms")?;
    let cloud = super::read_cloud(&a.cloud, a.unit)?;
    cloud.validate(&a.cloud.display().to_string())?;
    let params = camreg::cloud::ransac::RansacParams {
        threshold_mm: a.threshold_mm,
        seed: a.seed,
        ..Default::default()
    };
    // The cloud is in the camera frame: the camera sits at its origin.
    let b = calib::bracket::bracket_pose(&cloud.points, arms, &Point3::origin(), &params)?;
    cjson::write_json(&a.out, &b, a.force)?;
    for w in &b.warnings {
        tracing::warn!("{w}");
    }
    let t = b.pose.translation.vector;
    println!(
        "bracket corner at ({:.2}, {:.2}, {:.2}) mm, arms {:.1} / {:.1} / {:.1} mm, planes RMS {:.3} mm, {:.2}° from orthogonal -> {}",
        t.x, t.y, t.z, b.arms_mm[0], b.arms_mm[1], b.arms_mm[2], b.plane_rms_mm, b.orthogonality_deg, a.out.display()
    );
    Ok(0)
}
