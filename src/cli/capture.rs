//! `camreg capture` (import a folder of images with poses) and `camreg presets` (plan poses).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use camreg::camera::Intrinsics;
use camreg::capture::robot::{drive, IgtlRobot, Settle};
use camreg::capture::timing::PairingOptions;
use camreg::capture::{import, plan};
use camreg::geometry::pose::{Cam, Flange};
use camreg::geometry::{Point3, Pose};
use camreg::io::{json, Unit};

pub const CAPTURE_EXAMPLE: &str = "Examples:
  camreg capture --backend files --images kuka_2/images --poses kuka_2/RobotPosesVec.txt \\
      --pose-unit m --camera camera.json --out cap
  camreg capture --backend sim --rgbd --position prone --out cap
  camreg capture --backend sim --rgbd --presets presets.json --out cap
  camreg capture --backend sim --rgbd --presets presets.json --robot 192.168.1.10:49001 --out cap

camera.json: {\"width\", \"height\", \"fx\", \"fy\", \"cx\", \"cy\", \"distortion\": [k1, k2, p1, p2, k3]}.
Line i of the pose file (16 numbers, row-major T_base_flange) goes with the i-th image by name.

--backend sim drives the simulated robot as a real run would: through the presets of --presets
(a `camreg presets` file; the camera rides on the simulator's true hand-eye), or without it
through presets it plans around the simulated head with the hand-eye the robot side believes
(kept as presets.json in the capture). It writes what `camreg simulate` writes, truth included.
Live robots and cameras come as features.";

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Backend {
    /// A folder of images plus a pose file.
    Files,
    /// The simulator, driven through presets.
    Sim,
}

#[derive(Debug, Args)]
pub struct CaptureArgs {
    #[arg(long, value_enum)]
    backend: Backend,
    /// Folder of images (.png, .jpg, .bmp), taken in name order (files).
    #[arg(long, required_if_eq("backend", "files"))]
    images: Option<PathBuf>,
    /// Pose file: one row-major 4x4 T_base_flange per line (files); `-` to type them at a
    /// prompt, one per image (a robot guided by hand).
    #[arg(long, required_if_eq("backend", "files"))]
    poses: Option<PathBuf>,
    /// Unit of the pose translations.
    #[arg(long, value_enum, default_value = "mm")]
    pose_unit: Unit,
    /// Camera intrinsics (JSON; files).
    #[arg(long, required_if_eq("backend", "files"))]
    camera: Option<PathBuf>,
    /// Hand-eye calibration: a JSON file with "T_flange_cam" (mm).
    #[arg(long)]
    hand_eye: Option<PathBuf>,
    /// Presets to play (sim; a `camreg presets` file). Without, the sim plans its own.
    #[arg(long, conflicts_with_all = ["images", "poses", "camera"])]
    presets: Option<PathBuf>,
    /// Drive a robot through the presets over OpenIGTLink (HOST:PORT of its server): goals go
    /// out as TRANSFORM "Goal", its flange pose streams back as TRANSFORM (--robot-device, mm);
    /// each station is taken once the pose has settled near the goal (sim; needs --presets).
    #[arg(long, requires = "presets")]
    robot: Option<String>,
    /// Device name of the robot's pose stream.
    #[arg(long, default_value = "T_base_flange")]
    robot_device: String,
    /// Camera-to-robot clock offset (image time minus robot time, ms).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    latency_ms: f64,
    /// Flange poses farther than this from the base origin are not planned (sim, mm).
    #[arg(long, default_value_t = 850.0)]
    reach_mm: f64,
    #[command(flatten, next_help_heading = "Simulator (--backend sim)")]
    sim: super::sim::SimSceneArgs,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn capture(a: CaptureArgs, g: &super::Global) -> Result<i32> {
    use camreg::sim::rgbd::Poses;
    let (images, poses, camera) = match a.backend {
        Backend::Sim => {
            let p = a.sim.params()?;
            let poses = match (&a.presets, &a.robot) {
                (Some(path), Some(addr)) => {
                    let goals = plan::read(path)?.base_from_flange;
                    let (host, port) = addr
                        .rsplit_once(':')
                        .and_then(|(h, p)| Some((h, p.parse::<u16>().ok()?)))
                        .with_context(|| format!("--robot {addr}: expected HOST:PORT"))?;
                    let mut robot = IgtlRobot::connect(host, port, &a.robot_device)?;
                    let pb = camreg::progress::spinner("driving the robot", g.quiet);
                    let opts = PairingOptions {
                        latency_ns: (a.latency_ms * 1e6).round() as i64,
                        ..Default::default()
                    };
                    let (stations, warnings) =
                        drive(&mut robot, &goals, &Settle::default(), &opts)?;
                    robot.finish()?;
                    pb.finish_and_clear();
                    for w in warnings {
                        tracing::warn!("{w}");
                    }
                    Poses::Reported(stations)
                }
                (Some(path), None) => Poses::Play(plan::read(path)?.base_from_flange),
                (None, _) => Poses::Plan {
                    reach_mm: a.reach_mm,
                },
            };
            return super::sim::run_simulation(&a.out, &p, &poses, a.force, g);
        }
        Backend::Files => (
            a.images.expect("clap requires it"),
            a.poses.expect("clap requires it"),
            a.camera.expect("clap requires it"),
        ),
    };
    let text = std::fs::read_to_string(&camera)
        .with_context(|| format!("reading {}", camera.display()))?;
    let intr: Intrinsics = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a camera file", camera.display()))?;
    let x = a
        .hand_eye
        .as_ref()
        .map(|p| {
            json::read_transform(p, "T_flange_cam")
                .map(|iso| Pose::<Flange, Cam>::from_iso(iso).to_rows())
        })
        .transpose()?;
    let m = import::import(&images, &poses, a.pose_unit, intr, x, &a.out, a.force)?;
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
