//! `camreg capture` (import a folder of images with poses) and `camreg presets` (plan poses).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use camreg::camera::Intrinsics;
use camreg::capture::{import, plan};
use camreg::geometry::pose::{Cam, Flange};
use camreg::geometry::{Point3, Pose};
use camreg::io::{json, Unit};

pub const CAPTURE_EXAMPLE: &str = "Example:
  camreg capture --backend files --images kuka_2/images --poses kuka_2/RobotPosesVec.txt \\
      --pose-unit m --camera camera.json --out cap

camera.json: {\"width\", \"height\", \"fx\", \"fy\", \"cx\", \"cy\", \"distortion\": [k1, k2, p1, p2, k3]}.
Line i of the pose file (16 numbers, row-major T_base_flange) goes with the i-th image by name.
The simulator is driven with `camreg simulate`; live robots and cameras come as features.";

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Backend {
    /// A folder of images plus a pose file.
    Files,
}

#[derive(Debug, Args)]
pub struct CaptureArgs {
    #[arg(long, value_enum)]
    backend: Backend,
    /// Folder of images (.png, .jpg, .bmp), taken in name order.
    #[arg(long)]
    images: PathBuf,
    /// Pose file: one row-major 4x4 T_base_flange per line.
    #[arg(long)]
    poses: PathBuf,
    /// Unit of the pose translations.
    #[arg(long, value_enum, default_value = "mm")]
    pose_unit: Unit,
    /// Camera intrinsics (JSON).
    #[arg(long)]
    camera: PathBuf,
    /// Hand-eye calibration: a JSON file with "T_flange_cam" (mm).
    #[arg(long)]
    hand_eye: Option<PathBuf>,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn capture(a: CaptureArgs) -> Result<i32> {
    let Backend::Files = a.backend;
    let text = std::fs::read_to_string(&a.camera)
        .with_context(|| format!("reading {}", a.camera.display()))?;
    let intr: Intrinsics = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a camera file", a.camera.display()))?;
    let x = a
        .hand_eye
        .as_ref()
        .map(|p| {
            json::read_transform(p, "T_flange_cam")
                .map(|iso| Pose::<Flange, Cam>::from_iso(iso).to_rows())
        })
        .transpose()?;
    let m = import::import(&a.images, &a.poses, a.pose_unit, intr, x, &a.out, a.force)?;
    println!(
        "capture {}: {} frames, poses taken as {}{}",
        a.out.display(),
        m.frames.len(),
        a.pose_unit.name(),
        if x.is_some() {
            ", with T_flange_cam"
        } else {
            ", no hand-eye yet"
        }
    );
    Ok(0)
}

#[derive(Debug, Args)]
pub struct PresetsArgs {
    /// Head centre in the base frame, x,y,z (mm).
    #[arg(long)]
    head_centre: String,
    /// Camera distance from the head centre (mm).
    #[arg(long, default_value_t = 350.0)]
    distance_mm: f64,
    #[arg(long, default_value_t = 20)]
    views: usize,
    /// Hand-eye calibration: a JSON file with "T_flange_cam" (mm).
    #[arg(long)]
    hand_eye: PathBuf,
    /// Flange poses farther than this from the base origin are dropped (mm).
    #[arg(long, default_value_t = 850.0)]
    reach_mm: f64,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn presets(a: PresetsArgs) -> Result<i32> {
    camreg::io::check_output(&a.out, a.force)?;
    let c = Point3::from(super::parse_numbers::<3>(&a.head_centre, "--head-centre")?);
    let x = Pose::<Flange, Cam>::from_iso(json::read_transform(&a.hand_eye, "T_flange_cam")?);
    let p = plan::plan(&c, a.distance_mm, a.views, &x, a.reach_mm)?;
    plan::write(&a.out, &p, &x, a.force)?;
    println!(
        "presets {}: {} of {} poses within the {} mm reach",
        a.out.display(),
        p.len(),
        a.views,
        a.reach_mm
    );
    Ok(0)
}
