//! `camreg capture` (import a folder of images with poses) and `camreg presets` (plan poses).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use camreg::capture::manifest::Calibration;
use camreg::capture::robot::{drive, IgtlRobot, Settle};
use camreg::capture::timing::PairingOptions;
use camreg::capture::{import, plan};
use camreg::geometry::pose::{Cam, Flange};
use camreg::geometry::{Point3, Pose};
use camreg::io::{json, Unit};

pub const CAPTURE_EXAMPLE: &str = "Examples:
  camreg capture --backend files --images kuka_2/images --poses kuka_2/RobotPosesVec.txt \\
      --pose-unit m --camera camera.json --out cap
  camreg capture --backend files --images open3d-rgbd/color --depth open3d-rgbd/depth \\
      --camera open3d-rgbd/camera_primesense.json --poses open3d-rgbd/trajectory.log --out cap
  camreg capture --backend files --images tum/rgb.txt --depth tum/depth.txt \\
      --camera camera_info.yaml --poses tum/groundtruth.txt --out cap
  camreg capture --backend sim --rgbd --position prone --out cap
  camreg capture --backend sim --rgbd --presets presets.json --out cap
  camreg capture --backend sim --rgbd --presets presets.json --robot 192.168.1.10:49001 --out cap
  camreg capture --backend middlebury --par templeSparseRing/templeSR_par.txt --out temple
  camreg igtl listen --port 18944 --out poses.jsonl &   # the robot's pose stream, while
  rs-record -f rec.bag                                  # the RealSense records
  camreg capture --backend bag --bag rec.bag --poses poses.jsonl --hand-eye he.json --out cap

camera.json: {\"width\", \"height\", \"fx\", \"fy\", \"cx\", \"cy\", \"distortion\": [k1, k2, p1, p2, k3]}.
Line i of the pose file (16 numbers, row-major T_base_flange) goes with the i-th image by name.

--backend sim drives the simulated robot as a real run would: through the presets of --presets
(a `camreg presets` file; the camera rides on the simulator's true hand-eye), or without it
through presets it plans around the simulated head with the hand-eye the robot side believes
(kept as presets.json in the capture). It writes what `camreg simulate` writes, truth included.

--backend bag reads colour, depth and camera info from a ROS bag (the RealSense recorder's
topics or realsense-ros's; depth from its own imager is aligned to colour with the recorded
extrinsics) and keeps one frame per robot station: frames taken while the flange moved (within
200 ms of mid-exposure, by the pose log, after --latency-ms) are dropped.
Live robots and cameras come as features.";

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Backend {
    /// A folder of images plus a pose file.
    Files,
    /// The simulator, driven through presets.
    Sim,
    /// A ROS bag recording (RealSense SDK recorder or realsense-ros layout) with a timed pose
    /// log or a pose topic.
    Bag,
    /// A live Intel RealSense (feature `realsense`) on a robot driven through --presets.
    Realsense,
    /// A Middlebury multi-view stereo set (`*_par.txt`, metres) as an RGB capture (mm).
    Middlebury,
}

#[derive(Debug, Args)]
pub struct CaptureArgs {
    #[arg(long, value_enum)]
    backend: Backend,
    /// Colour frames (files): a folder of images (.png, .jpg, .bmp) taken in name order, TUM's
    /// rgb.txt, or a file pairing colour with depth (TUM's associations, Open3D's rgbd.match).
    #[arg(long, required_if_eq("backend", "files"))]
    images: Option<PathBuf>,
    /// Depth frames (files; RGB-D): a folder of 16-bit PNGs paired with --images by name (or by
    /// timestamp names), or TUM's depth.txt paired by time (within 20 ms).
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Segmentation masks (files): a folder with one grey image per colour image, named as it
    /// is (`NAME.png` for `NAME.jpg`), above 127 on the object; the stereo makes no patch where a
    /// mask says background, as PMVS2 does with its optional masks.
    #[arg(long)]
    mask_dir: Option<PathBuf>,
    /// Layout of --poses (files) [default: told from the file: `.log` Open3D, 8 numbers a line
    /// TUM, 16 camreg].
    #[arg(long, value_parser = crate::cli::choice::<camreg::capture::trajectory::PoseFormat>())]
    pose_format: Option<camreg::capture::trajectory::PoseFormat>,
    /// Pose file (files): one row-major 4x4 T_base_flange per line; Open3D's trajectory.log or
    /// TUM's groundtruth.txt (camera poses T_world_cam; flange poses through --hand-eye, else the
    /// camera is the flange); `-` to type them at a prompt, one per image (a robot guided by
    /// hand). With --backend bag: a timed pose log, what `camreg igtl listen` wrote (.jsonl) or
    /// lines of seconds and 16 numbers.
    #[arg(long, required_if_eq("backend", "files"))]
    poses: Option<PathBuf>,
    /// Unit of the pose translations [default: mm; m for --pose-topic, Open3D and TUM files].
    #[arg(long, value_parser = crate::cli::choice::<Unit>())]
    pose_unit: Option<Unit>,
    /// The Middlebury camera file, `NAME_par.txt` beside its images (middlebury).
    #[arg(long, required_if_eq("backend", "middlebury"))]
    par: Option<PathBuf>,
    /// The ROS bag recording (bag).
    #[arg(long, required_if_eq("backend", "bag"))]
    bag: Option<PathBuf>,
    /// Flange poses from this geometry_msgs/PoseStamped or TransformStamped topic of the bag
    /// (T_base_flange) instead of --poses.
    #[arg(long, conflicts_with = "poses")]
    pose_topic: Option<String>,
    /// Colour and depth image topics of the bag (found by name when not given).
    #[arg(long)]
    color_topic: Option<String>,
    #[arg(long)]
    depth_topic: Option<String>,
    /// Millimetres per depth count (bag: default the recorded `Depth Units` option, else 1;
    /// files: default 0.2 for TUM lists (5000 per metre), else 1).
    #[arg(long)]
    depth_unit_mm: Option<f64>,
    /// Keep every frame taken while the robot stood still, not one per station (bag).
    #[arg(long)]
    all_frames: bool,
    /// RealSense to use (realsense; the only one connected when not given).
    #[arg(long)]
    serial: Option<String>,
    /// RealSense colour and depth stream, WIDTHxHEIGHT@FPS (realsense).
    #[arg(long, default_value = "1280x720@30")]
    stream: String,
    /// Camera intrinsics (files): camreg's camera JSON, Open3D's PinholeCameraIntrinsic JSON or
    /// a ROS CameraInfo YAML (calibration file or message). With bag and middlebury, whose
    /// images bring their own camera: a `calibrate` output of that same camera, for its
    /// "uncertainty" (the covariance the registration's error budget takes).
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
    /// Depth-scale uncertainty recorded in the manifest (relative sd; RGB-D captures). The
    /// robot's stated accuracy is --robot-accuracy-mm/deg; the hand-eye and camera covariances
    /// come from the --hand-eye and --camera files' "uncertainty". What is not given is not
    /// written: the registration assumes camreg's documented default for it and names it.
    #[arg(long)]
    depth_scale_sd: Option<f64>,
    #[command(flatten, next_help_heading = "Simulator (--backend sim)")]
    sim: super::sim::SimSceneArgs,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

/// `--latency-ms` as nanoseconds: finite and within a minute (a clock offset larger than that
/// pairs every image with the wrong pose).
fn latency_ns(ms: f64) -> camreg::Result<i64> {
    if ms.is_finite() && ms.abs() <= 60_000.0 {
        Ok((ms * 1e6).round() as i64)
    } else {
        Err(camreg::Error::param(
            "latency-ms",
            ms,
            "must be a clock offset between -60000 and 60000 ms",
        ))
    }
}

pub fn capture(a: CaptureArgs, g: &super::Global) -> Result<i32> {
    use camreg::sim::rgbd::Poses;
    let (images, poses, camera) = match a.backend {
        Backend::Sim => {
            let p = a.sim.params()?;
            let poses = match (&a.presets, &a.robot) {
                (Some(path), Some(addr)) => {
                    let goals = plan::read(path)?.base_from_flange;
                    let (host, port) = super::parse_host_port(addr, "--robot")?;
                    let mut robot = IgtlRobot::connect(host, port, &a.robot_device)?;
                    let pb = camreg::progress::spinner("driving the robot", g.quiet);
                    let opts = PairingOptions {
                        latency_ns: latency_ns(a.latency_ms)?,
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
        Backend::Bag => return capture_bag(a, g),
        Backend::Realsense => return capture_realsense(a, g),
        Backend::Middlebury => return capture_middlebury(&a),
        Backend::Files => (
            a.images.clone().context("--backend files needs --images")?,
            a.poses.clone().context("--backend files needs --poses")?,
            a.camera.clone().context("--backend files needs --camera")?,
        ),
    };
    refuse_unusable(
        "files",
        &[
            (
                a.depth_scale_sd.is_some() && a.depth.is_none(),
                "--depth-scale-sd without --depth: colour frames have no depth scale",
            ),
            (a.par.is_some(), "--par (that is --backend middlebury)"),
            (a.bag.is_some(), "--bag (that is --backend bag)"),
        ],
    )?;
    let (intr, camera_cov) = super::calibrate::read_camera(&camera)?;
    let cal = calibration(&a, camera_cov)?;
    let spec = import::FilesImport {
        images,
        depth: a.depth.clone(),
        depth_unit_mm: a.depth_unit_mm,
        masks: a.mask_dir.clone(),
        poses,
        pose_format: a.pose_format,
        pose_unit: a.pose_unit,
        intrinsics: intr,
        calibration: cal,
    };
    let done = import::import(&spec, &a.out, a.force)?;
    let m = &done.manifest;
    println!(
        "capture {}: {} {} frames{}",
        a.out.display(),
        m.frames.len(),
        if m.is_rgbd() { "RGB-D" } else { "RGB" },
        if m.flange_from_cam.is_some() {
            ", with T_flange_cam"
        } else {
            ", no hand-eye yet"
        }
    );
    for line in done
        .statements
        .iter()
        .cloned()
        .chain(statements(m.uncertainty.as_ref(), m.is_rgbd()))
    {
        println!("  {line}");
    }
    Ok(0)
}

/// The hand-eye (the --hand-eye file's "T_flange_cam") and what a real capture states its
/// sources are known to within: the robot accuracy flags, the hand-eye file's and the camera's
/// covariances (`camera_cov`), the depth-scale sd (kept for RGB-D captures only); only what was
/// given.
fn calibration(
    a: &CaptureArgs,
    camera_cov: Option<camreg::uncertainty::IntrinsicsCovariance>,
) -> Result<Calibration> {
    use camreg::uncertainty::{CaptureUncertainty, PoseCovariance};
    let (flange_from_cam, hand_eye) = match &a.hand_eye {
        Some(p) => {
            let v = json::read_value(p)?;
            let x = Pose::<Flange, Cam>::from_iso(json::transform_of(&v, p, "T_flange_cam")?);
            let cov = match v.get("uncertainty").filter(|u| !u.is_null()) {
                Some(u) => Some(
                    serde_json::from_value::<PoseCovariance>(u.clone()).with_context(|| {
                        format!("{}: \"uncertainty\" has no 6×6 \"covariance\"", p.display())
                    })?,
                ),
                None => {
                    tracing::warn!(
                        "{}: no \"uncertainty\": the registration will assume the hand-eye's",
                        p.display()
                    );
                    None
                }
            };
            (Some(x.to_rows()), cov)
        }
        None => (None, None),
    };
    let u = CaptureUncertainty {
        robot: stated_robot(a),
        hand_eye,
        intrinsics: camera_cov,
        depth_scale_sd: a.depth_scale_sd,
    };
    u.validate("capture flags")?;
    Ok(Calibration {
        flange_from_cam,
        uncertainty: Some(u),
    })
}

/// The robot's accuracy as the flags state it: `None` when neither is given (the registration
/// then assumes camreg's default and names it); one given alone takes the other's default.
fn stated_robot(a: &CaptureArgs) -> Option<camreg::uncertainty::RobotAccuracy> {
    use camreg::uncertainty::{defaults, RobotAccuracy};
    match (a.sim.robot_accuracy_mm, a.sim.robot_accuracy_deg) {
        (None, None) => None,
        (mm, deg) => Some(RobotAccuracy {
            translation_mm: mm.unwrap_or(defaults::ROBOT_MM),
            rotation_deg: deg.unwrap_or(defaults::ROBOT_DEG),
        }),
    }
}

/// What a capture's manifest states of each source, in words, and what the registration will
/// assume instead.
fn statements(u: Option<&camreg::uncertainty::CaptureUncertainty>, rgbd: bool) -> Vec<String> {
    use camreg::uncertainty::defaults;
    let u = u.cloned().unwrap_or_default();
    let mut said = vec![match &u.robot {
        Some(r) => format!(
            "robot pose accuracy: {} mm / {}° per axis, as stated",
            r.translation_mm, r.rotation_deg
        ),
        None => format!(
            "robot pose accuracy: not stated (--robot-accuracy-mm/deg); the registration assumes {} mm / {}°",
            defaults::ROBOT_MM,
            defaults::ROBOT_DEG
        ),
    }];
    said.push(match &u.hand_eye {
        Some(h) if h.covariance.iter().flatten().all(|c| *c == 0.0) => {
            "hand-eye: stated exact".into()
        }
        Some(_) => "hand-eye covariance: from --hand-eye".into(),
        None => format!(
            "hand-eye covariance: not stated; the registration assumes {} mm / {}°",
            defaults::HAND_EYE_MM,
            defaults::HAND_EYE_DEG
        ),
    });
    said.push(match &u.intrinsics {
        Some(_) => "intrinsics covariance: from --camera".into(),
        None => format!(
            "intrinsics covariance: not stated; the registration assumes focal lengths {} %, principal point {} px",
            100.0 * defaults::FOCAL_REL,
            defaults::PRINCIPAL_PX
        ),
    });
    if rgbd {
        said.push(match u.depth_scale_sd {
            Some(s) => format!("depth scale: {s} (relative sd), as stated"),
            None => format!(
                "depth scale: not stated (--depth-scale-sd); the registration assumes {}",
                defaults::DEPTH_SCALE
            ),
        });
    }
    said
}

/// The first of `given` (an option set, its name and why) that the backend cannot use, as the
/// error that refuses it.
fn refuse_unusable(backend: &str, given: &[(bool, &str)]) -> Result<()> {
    match given.iter().find(|(set, _)| *set) {
        Some((_, what)) => anyhow::bail!("--backend {backend} cannot use {what}"),
        None => Ok(()),
    }
}

/// `--camera` where the images bring their own camera (bag, middlebury): a `calibrate` output of
/// that camera, read for its covariance; the camera it describes is returned to be checked
/// against the images' own.
fn covariance_camera(
    path: Option<&std::path::Path>,
    backend: &str,
    whose: &str,
) -> Result<(
    Option<camreg::camera::Intrinsics>,
    Option<camreg::uncertainty::IntrinsicsCovariance>,
)> {
    let Some(path) = path else {
        return Ok((None, None));
    };
    let (k, cov) = super::calibrate::read_camera(path)?;
    let cov = cov.with_context(|| {
        format!(
            "{}: no \"uncertainty\": with --backend {backend} the camera file only states the covariance of {whose}",
            path.display()
        )
    })?;
    Ok((Some(k), Some(cov)))
}

/// A Middlebury set: its poses are camera poses, with no hand-eye of their own; the pose
/// accuracy and the camera's covariance are stated when given, else assumed and said so.
fn capture_middlebury(a: &CaptureArgs) -> Result<i32> {
    let par = a.par.as_ref().context("--backend middlebury needs --par")?;
    refuse_unusable(
        "middlebury",
        &[
            (
                a.hand_eye.is_some(),
                "--hand-eye: the set's poses are camera poses (T_flange_cam is the identity; a pose's error is all in --robot-accuracy-mm/deg)",
            ),
            (
                a.depth_scale_sd.is_some(),
                "--depth-scale-sd: a Middlebury set has no depth",
            ),
            (a.depth.is_some(), "--depth: a Middlebury set has no depth"),
            (
                a.images.is_some() || a.poses.is_some(),
                "--images/--poses: the images and their poses are the par file's",
            ),
            (
                a.mask_dir.is_some(),
                "--mask-dir: import the set with --backend files to give masks",
            ),
        ],
    )?;
    let (camera, intrinsics_cov) =
        covariance_camera(a.camera.as_deref(), "middlebury", "the set's camera")?;
    let u = camreg::capture::middlebury::stated_uncertainty(stated_robot(a), intrinsics_cov);
    let m = camreg::capture::middlebury::import_par(par, &a.out, &u, camera.as_ref(), a.force)?;
    println!(
        "capture {}: {} calibrated RGB views of {}×{} from {} (camera poses: T_flange_cam = I)",
        a.out.display(),
        m.frames.len(),
        m.intrinsics.width,
        m.intrinsics.height,
        par.display()
    );
    for line in statements(m.uncertainty.as_ref(), false) {
        println!("  {line}");
    }
    Ok(0)
}

fn capture_bag(a: CaptureArgs, g: &super::Global) -> Result<i32> {
    use camreg::capture::bag::{import_bag, BagOptions, PoseSource};
    let bag = a.bag.as_ref().context("--backend bag needs --bag")?;
    let poses = match (&a.poses, &a.pose_topic) {
        (Some(log), None) => PoseSource::Log(camreg::capture::timing::read_pose_log(
            log,
            a.pose_unit.unwrap_or(Unit::Mm),
            &a.robot_device,
        )?),
        (None, Some(topic)) => PoseSource::Topic {
            topic: topic.clone(),
            to_mm: a.pose_unit.unwrap_or(Unit::M).to_mm(),
        },
        _ => anyhow::bail!(
            "--backend bag needs the flange poses: --poses LOG (a timed pose log) or --pose-topic TOPIC"
        ),
    };
    if let Some(u) = a.depth_unit_mm {
        if !(u.is_finite() && u > 0.0) {
            anyhow::bail!("--depth-unit-mm must be positive, got {u}");
        }
    }
    let opts = BagOptions {
        color_topic: a.color_topic.clone(),
        depth_topic: a.depth_topic.clone(),
        depth_unit_mm: a.depth_unit_mm,
        all_frames: a.all_frames,
        pairing: PairingOptions {
            latency_ns: latency_ns(a.latency_ms)?,
            ..Default::default()
        },
        ..Default::default()
    };
    let (camera, camera_cov) =
        covariance_camera(a.camera.as_deref(), "bag", "the bag's colour camera")?;
    let opts = BagOptions { camera, ..opts };
    let cal = calibration(&a, camera_cov)?;
    let x = cal.flange_from_cam;
    let (m, summary) = import_bag(bag, &poses, &opts, &cal, &a.out, a.force, g.quiet)?;
    if a.depth_scale_sd.is_some() && !m.is_rgbd() {
        tracing::warn!(
            "--depth-scale-sd not written: the bag gave colour frames only (no depth topic)"
        );
    }
    tracing::info!("bag import: {}", serde_json::to_string(&summary)?);
    println!(
        "capture {}: {} frames ({} stations) of {} on {}{}; dropped {} while the robot moved, {} \
         without a robot pose, {} without depth{}",
        a.out.display(),
        m.frames.len(),
        summary.stations,
        summary.color_frames,
        summary.color_topic,
        summary
            .depth_topic
            .as_ref()
            .map(|d| format!(
                " with depth {d}{}",
                if summary.depth_aligned_here {
                    " (aligned to colour here)"
                } else {
                    ""
                }
            ))
            .unwrap_or_default(),
        summary.skipped_moving,
        summary.skipped_no_pose,
        summary.skipped_no_depth,
        if x.is_some() {
            ", with T_flange_cam"
        } else {
            ", no hand-eye yet"
        }
    );
    for line in statements(m.uncertainty.as_ref(), m.is_rgbd()) {
        println!("  {line}");
    }
    Ok(0)
}

#[cfg(not(feature = "realsense"))]
fn capture_realsense(_: CaptureArgs, _: &super::Global) -> Result<i32> {
    anyhow::bail!(
        "this camreg was built without the `realsense` feature: rebuild with `cargo build \
         --release --features realsense` (needs Intel's librealsense2 >= 2.54; see the README)"
    )
}

#[cfg(feature = "realsense")]
fn capture_realsense(a: CaptureArgs, g: &super::Global) -> Result<i32> {
    use camreg::capture::realsense::RealSense;
    use camreg::capture::robot::drive_with_camera;
    use camreg::capture::{manifest, Frame, Manifest, Provenance};
    let (Some(presets), Some(addr)) = (&a.presets, &a.robot) else {
        anyhow::bail!(
            "--backend realsense drives a robot: give --presets FILE and --robot HOST:PORT"
        );
    };
    let goals = plan::read(presets)?.base_from_flange;
    let (w, rest) = a.stream.split_once('x').unwrap_or(("", ""));
    let (h, fps) = rest.split_once('@').unwrap_or(("", ""));
    let (Ok(w), Ok(h), Ok(fps)) = (w.parse::<usize>(), h.parse::<usize>(), fps.parse::<usize>())
    else {
        anyhow::bail!(
            "--stream {}: expected WIDTHxHEIGHT@FPS, e.g. 1280x720@30",
            a.stream
        );
    };
    camreg::io::check_output(&a.out.join("manifest.json"), a.force)?;
    let cal = calibration(&a, None)?;
    let mut camera = RealSense::open(a.serial.as_deref(), w, h, fps)?;
    let (host, port) = super::parse_host_port(addr, "--robot")?;
    let mut robot = IgtlRobot::connect(host, port, &a.robot_device)?;
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(a.out.join(sub))?;
    }
    let opts = PairingOptions {
        latency_ns: latency_ns(a.latency_ms)?,
        ..Default::default()
    };
    let pb = camreg::progress::bar(goals.len() as u64, "stations", g.quiet);
    let (out, force) = (a.out.clone(), a.force);
    let (shots, warnings) =
        drive_with_camera(&mut robot, &goals, &Settle::default(), &opts, |i| {
            // a few frames for auto-exposure after the move
            let shot = camera.grab(5)?;
            let (rn, dn) = (format!("rgb/{i:03}.png"), format!("depth/{i:03}.png"));
            camreg::io::save_png(&out.join(&rn), |p| shot.rgb.save(p), force)?;
            camreg::io::save_png(&out.join(&dn), |p| shot.depth.save(p), force)?;
            pb.inc(1);
            Ok((shot.t_ns, (rn, dn, camera.depth_unit_mm)))
        })?;
    robot.finish()?;
    pb.finish_and_clear();
    for w in &warnings {
        tracing::warn!("{w}");
    }
    let mut m = Manifest::new(
        camera.intrinsics,
        Provenance {
            source: format!("realsense {} {}", camera.device.name, camera.device.serial),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: None,
            notes: format!("firmware {}, robot {addr}", camera.device.firmware),
        },
    );
    for (station, (rn, dn, unit)) in shots {
        m.frames.push(Frame {
            rgb: Some(rn),
            depth: Some(dn),
            depth_unit_mm: Some(unit),
            mask: None,
            base_from_flange: station.pose.to_rows(),
            t_ns: station.t_ns.max(0) as u64,
        });
    }
    cal.apply(&mut m);
    manifest::write(&a.out, &m, a.force)?;
    println!(
        "capture {}: {} RGB-D frames from {}",
        a.out.display(),
        m.frames.len(),
        camera.device.name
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
