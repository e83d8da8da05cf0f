//! `camreg guide`: a local page that follows the robot's streamed flange pose and shows, live,
//! how far the tool still is from the plan; the readings also stream as Server-Sent Events.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;

use camreg::capture::robot::IgtlRobot;
use camreg::guide::page::{page, PageInfo, TOOL_LAYER};
use camreg::guide::{follow, FollowOptions, Guide, Tolerance};
use camreg::position::Plan;
use camreg::view::load::{scene_of, LoadOptions};
use camreg::view::page::PageOptions;
use camreg::view::serve;

pub const EXAMPLE: &str = "Example:
  camreg guide --registration out/result.json --tool tip.json --plan plan.json \\
      --robot 192.168.1.10:49001 --serve 127.0.0.1:8765

Open the printed address in a browser at the robot. GET /events streams every reading as
Server-Sent Events (one JSON object per `data:` line, \"kind\": \"reading\" or \"status\");
GET /state is the latest one. The guide only reads the robot's pose stream (TRANSFORM
--robot-device, mm); it never sends the robot anything, and it refuses a registration whose
verdict is not a consistent ok.";

/// The plan's colour on the guide page; the tool is red off the plan and green on it.
const PLAN_RGB: [u8; 3] = [40, 90, 220];

#[derive(Debug, Args)]
pub struct GuideArgs {
    #[command(flatten)]
    files: super::position::SetupFiles,
    /// The robot's OpenIGTLink server, HOST:PORT, streaming its flange pose.
    #[arg(long)]
    robot: String,
    /// Device name of the robot's pose stream.
    #[arg(long, default_value = "T_base_flange")]
    robot_device: String,
    /// Where to serve the page, HOST:PORT (port 0 picks one; loopback unless you name another).
    #[arg(long, default_value = "127.0.0.1:8765")]
    serve: String,
    /// In tolerance: the tool origin within this of the planned origin (mm)...
    #[arg(long, default_value_t = 1.0)]
    tolerance_mm: f64,
    /// ... and the tool axis within this of the planned axis (degrees).
    #[arg(long, default_value_t = 1.0)]
    tolerance_deg: f64,
    /// Reach box of the flange origin in the base frame: xmin,ymin,zmin,xmax,ymax,zmax (mm).
    #[arg(long)]
    reach_box: Option<String>,
    /// More to draw (CT volume or skin mesh, cloud, points) when the result does not name them.
    #[arg(long)]
    show: Vec<PathBuf>,
    /// Skin iso-level of CT volumes (HU).
    #[arg(long, default_value_t = -500.0, allow_negative_numbers = true)]
    skin_threshold: f32,
    /// Readings sent to each client per second at most (the latest one each time).
    #[arg(long, default_value_t = 30.0)]
    rate_hz: f64,
    /// The reading turns stale (the indicator grey) after this long without a pose (ms).
    #[arg(long, default_value_t = 500)]
    stale_ms: u64,
    /// Listen here (HOST:PORT) for `camreg track --igtl`: while the tracker says `moved` or
    /// `lost`, nothing is in tolerance, and the page says so at once.
    #[arg(long)]
    tracking: Option<String>,
    /// With --tracking: read against the tracked head when it says `moved` (logged).
    #[arg(long, requires = "tracking")]
    follow: bool,
}

pub fn run(a: GuideArgs) -> Result<i32> {
    if !(a.rate_hz.is_finite() && (0.1..=1000.0).contains(&a.rate_hz)) {
        bail!("--rate-hz {}: expected 0.1 to 1000", a.rate_hz);
    }
    if !(10..=60_000).contains(&a.stale_ms) {
        bail!("--stale-ms {}: expected 10 to 60000", a.stale_ms);
    }
    let tolerance = Tolerance::new(a.tolerance_mm, a.tolerance_deg)?;
    let setup = super::position::load_setup(&a.files, "guide the robot", false)?;
    let reach = super::position::reach_box(a.reach_box.as_deref())?;
    let (robot_host, robot_port) = super::parse_host_port(&a.robot, "--robot")?;
    let predicted = setup.predicted.as_ref().and_then(|p| p.last().cloned());
    let guide = Guide {
        base_from_ct: setup.base_from_ct,
        flange_from_tool: setup.flange_from_tool,
        plan: setup.plan.clone(),
        reach,
        tolerance,
        predicted,
    };

    // the scene: what the result names (cloud, CT) and --show, the plan, and the tool
    let mut inputs = vec![a.files.registration.clone()];
    inputs.extend(a.show.iter().cloned());
    let mut scene = scene_of(
        &inputs,
        &LoadOptions {
            unit: camreg::io::Unit::Mm,
            skin_threshold: a.skin_threshold,
        },
    )
    .context("reading what to draw")?;
    if !scene
        .layers
        .iter()
        .any(|l| matches!(l.shape, camreg::view::Shape::Mesh { .. }))
    {
        tracing::warn!(
            "no CT skin to draw: {} names no CT; pass it with --show ct.nii.gz",
            a.files.registration.display()
        );
    }
    let (entry, target) = setup.plan.path();
    scene.trajectory("plan", entry, target);
    // the plan blue, so that green means only "the tool is in tolerance"
    for l in scene
        .layers
        .iter_mut()
        .filter(|l| l.name.starts_with("plan"))
    {
        if let camreg::view::Shape::Lines { rgb, .. } | camreg::view::Shape::Markers { rgb, .. } =
            &mut l.shape
        {
            *rgb = PLAN_RGB;
        }
    }
    // until the first pose, the tool is drawn on the plan, grey
    let planned = camreg::position::tool_pose(&setup.plan, None)?;
    let o = camreg::geometry::Point3::from(planned.iso().translation.vector);
    let z = planned.transform_vector(&camreg::geometry::Vector3::z());
    let ahead_mm = match &setup.plan {
        Plan::Trajectory { standoff_mm, .. } => *standoff_mm,
        Plan::ToolPose(_) => 0.0,
    };
    scene.lines(
        TOOL_LAYER,
        vec![[o - z * 100.0, o], [o, o + z * ahead_mm]],
        [120, 120, 120],
    );
    for l in scene.layers.iter_mut() {
        if let camreg::view::Shape::Points { full, .. } = &mut l.shape {
            *full = None;
        }
    }
    let mut notes = vec![
        format!(
            "registration {} (verdict {})",
            a.files.registration.display(),
            setup.verdict.as_deref().unwrap_or("none")
        ),
        format!("plan {}, tool {}", a.files.plan.display(), a.files.tool.display()),
        format!(
            "robot {} (device {}); in tolerance: tool origin within {} mm and axis within {}° of the plan",
            a.robot, a.robot_device, tolerance.mm, tolerance.deg
        ),
        "In the view the plan is blue and the tool axis red, turning green in tolerance.".into(),
    ];
    if let Some(p) = &guide.predicted {
        notes.push(format!(
            "the registration predicts {:.2} mm RMS, {:.2} mm at 95 %, at the {}",
            p.predicted_mm, p.bound95_mm, p.name
        ));
    }
    let html = page(
        &PageInfo {
            title: "camreg guide".into(),
            notes,
            ahead_mm,
        },
        &scene,
        &PageOptions::default(),
    )?;

    let tracking_listener = match &a.tracking {
        Some(hp) => {
            let l = std::net::TcpListener::bind(hp)
                .with_context(|| format!("--tracking {hp}: cannot listen there"))?;
            Some(l)
        }
        None => None,
    };
    let mut robot = IgtlRobot::connect(robot_host, robot_port, &a.robot_device)?;
    let server = Arc::new(serve::bind(&a.serve)?);
    let mut site = serve::Site::default();
    site.body("/", "text/html; charset=utf-8", html.into_bytes());
    let feed = serve::Feed::default();
    {
        let (server, feed) = (server.clone(), feed.clone());
        let interval = Duration::from_secs_f64(1.0 / a.rate_hz);
        std::thread::spawn(move || {
            serve::serve_with_feed(server, site, feed, "/events", "/state", interval)
        });
    }
    println!(
        "guiding at {}/ (events at /events; Ctrl-C to stop)",
        serve::url_of(&server)
    );
    if let Some(l) = &tracking_listener {
        tracing::info!(
            "listening for the tracker at {} (camreg track --igtl){}",
            l.local_addr().map_or("?".into(), |a| a.to_string()),
            if a.follow {
                "; following a moved head"
            } else {
                ""
            }
        );
    }
    use std::io::Write;
    std::io::stdout().flush().ok();
    let opts = FollowOptions {
        stale_after: Duration::from_millis(a.stale_ms),
        follow_tracking: a.follow,
    };
    let tracked = tracking_listener.map(|l| {
        let shared = Arc::new(std::sync::Mutex::new(
            camreg::guide::tracking::Tracked::default(),
        ));
        let (s, f) = (shared.clone(), feed.clone());
        std::thread::spawn(move || camreg::guide::tracking::watch(l, s, f));
        shared
    });
    let err = match follow(&mut robot, &guide, &feed, &opts, tracked.as_deref()) {
        Ok(()) => return Ok(0),
        Err(e) => e,
    };
    // let the clients read the "lost" status before the process ends
    std::thread::sleep(Duration::from_millis(300));
    Err(anyhow::Error::new(err).context("following the robot"))
}
