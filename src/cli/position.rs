//! `camreg position`: the flange goal pose for a plan in CT, from a registration result.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;

use camreg::geometry::pose::{Base, Ct, Flange, Tool};
use camreg::geometry::{Point3, Pose};
use camreg::io::json::{iso_from_value, read_transform, write_json};
use camreg::position::{goal, Plan, ReachBox};

pub const EXAMPLE: &str = "Example:
  camreg position --registration result.json --tool tip.json --plan plan.json \\
      --current flange.json --out goal.json

plan.json: {\"entry_ct\": [x,y,z], \"target_ct\": [x,y,z], \"standoff_mm\": d} or {\"T_ct_tool\": 4x4},
LPS mm; the tool's z axis runs from entry to target and its origin stops d short of the target.
tool.json holds \"T_flange_tool\" (e.g. from `camreg calibrate pivot`); flange.json \"T_base_flange\".";

/// The files a plan is reached from (`camreg position` and `camreg guide`).
#[derive(Debug, Args)]
pub struct SetupFiles {
    /// Registration result with "T_base_ct" and its verdict (from `camreg register`).
    #[arg(long)]
    pub registration: PathBuf,
    /// Tool calibration with "T_flange_tool".
    #[arg(long)]
    pub tool: PathBuf,
    /// The plan in CT (entry_ct, target_ct, standoff_mm).
    #[arg(long)]
    pub plan: PathBuf,
}

#[derive(Debug, Args)]
pub struct PositionArgs {
    #[command(flatten)]
    files: SetupFiles,
    /// Current flange pose with "T_base_flange" (for the move and to keep the tool's roll).
    #[arg(long)]
    current: Option<PathBuf>,
    /// Reach box of the flange origin in the base frame: xmin,ymin,zmin,xmax,ymax,zmax (mm).
    #[arg(long)]
    reach_box: Option<String>,
    /// Position even on a registration that is not a consistent `ok` (missing verdict, fine
    /// stage not converged, anatomy check failed): logged, and recorded in the goal file.
    #[arg(long, alias = "allow-unverified")]
    force_unverified: bool,
    /// A tracking stream (`camreg track --out`): position only while its last frame says
    /// `tracking`; refused when it says `moved` or `lost`.
    #[arg(long)]
    tracking: Option<PathBuf>,
    /// With --tracking: when it says `moved`, take its last tracked pose instead of the
    /// registration (logged, and recorded in the goal file).
    #[arg(long, requires = "tracking")]
    follow: bool,
    /// Also send the goal (and the registration) to 3D Slicer over OpenIGTLink: host:port.
    #[arg(long)]
    igtl: Option<String>,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

/// Reads a plan file (shared with `camreg eval placement`).
pub fn read_plan(path: &std::path::Path) -> Result<Plan> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    if let Some(t) = v.get("T_ct_tool") {
        return Ok(Plan::ToolPose(Pose::from_iso(iso_from_value(
            t,
            &format!("{} T_ct_tool", path.display()),
        )?)));
    }
    let point = |k: &str| -> Result<Point3> {
        let a: [f64; 3] = serde_json::from_value(v.get(k).cloned().unwrap_or_default())
            .with_context(|| format!("{}: \"{k}\" must be [x, y, z] (LPS mm)", path.display()))?;
        Ok(Point3::from(a))
    };
    let standoff_mm = v
        .get("standoff_mm")
        .and_then(|d| d.as_f64())
        .with_context(|| {
            format!(
                "{}: \"standoff_mm\" (a number) is needed with entry_ct/target_ct",
                path.display()
            )
        })?;
    Ok(Plan::Trajectory {
        entry: point("entry_ct")?,
        target: point("target_ct")?,
        standoff_mm,
    })
}

/// What positioning acts on: the checked registration, the tool, the plan and the error the
/// registration predicts at the plan's points (shared with `camreg guide`).
pub struct Setup {
    pub verdict: Option<String>,
    pub forced: bool,
    pub base_from_ct: Pose<Base, Ct>,
    pub flange_from_tool: Pose<Flange, Tool>,
    pub plan: Plan,
    pub predicted: Option<Vec<camreg::register::budget::TargetPrediction>>,
}

/// Reads and checks the registration (the safety gate, for `action`), the tool and the plan.
pub fn load_setup(files: &SetupFiles, action: &str, force_unverified: bool) -> Result<Setup> {
    let SetupFiles {
        registration,
        tool,
        plan,
    } = files;
    let reg = camreg::io::json::read_value(registration)?;
    let file = registration.display().to_string();
    let verdict = reg
        .get("verdict")
        .and_then(|v| v.as_str())
        .map(str::to_string);
    let forced = camreg::register::gate::require(&reg, &file, action, force_unverified)?;
    let base_from_ct = Pose::from_iso(read_transform(registration, "T_base_ct")?);
    let flange_from_tool = Pose::from_iso(read_transform(tool, "T_flange_tool")?);
    let plan = read_plan(plan)?;
    // the registration's error budget carried to the plan's own points
    let predicted = match reg
        .get("predicted_error")
        .and_then(|p| p.get("pose_covariance"))
    {
        Some(c) => {
            let c: camreg::register::budget::StoredCovariance = serde_json::from_value(c.clone())
                .with_context(|| {
                format!("{file}: predicted_error.pose_covariance is malformed")
            })?;
            Some(
                camreg::position::predicted_at_plan(&c, &plan)
                    .with_context(|| format!("{file}: predicted_error"))?,
            )
        }
        None => {
            tracing::warn!(
                "{file}: no error budget (predicted_error.pose_covariance); no predicted error at the plan"
            );
            None
        }
    };
    Ok(Setup {
        verdict,
        forced,
        base_from_ct,
        flange_from_tool,
        plan,
        predicted,
    })
}

/// `--reach-box` as a box, or the default.
pub fn reach_box(arg: Option<&str>) -> Result<ReachBox> {
    let Some(s) = arg else {
        return Ok(ReachBox::default());
    };
    let v: [f64; 6] = super::parse_numbers(s, "--reach-box")?;
    if (0..3).any(|i| v[i] >= v[i + 3]) {
        bail!("--reach-box: each min must be below its max");
    }
    Ok(ReachBox {
        min_mm: [v[0], v[1], v[2]],
        max_mm: [v[3], v[4], v[5]],
    })
}

pub fn run(a: PositionArgs) -> Result<i32> {
    camreg::io::check_output(&a.out, a.force)?;
    let Setup {
        verdict,
        forced,
        base_from_ct,
        flange_from_tool,
        plan,
        predicted,
    } = load_setup(&a.files, "position the robot", a.force_unverified)?;
    let followed = match &a.tracking {
        Some(t) => camreg::track::stream::require_still(
            &camreg::track::stream::latest(t)?,
            &t.display().to_string(),
            "position the robot",
            a.follow,
        )?,
        None => None,
    };
    let base_from_ct = followed.map_or(base_from_ct, Pose::from_iso);
    let current: Option<Pose<Base, Flange>> = a
        .current
        .as_ref()
        .map(|p| read_transform(p, "T_base_flange").map(Pose::from_iso))
        .transpose()?;
    let reach = reach_box(a.reach_box.as_deref())?;
    let g = goal(
        &base_from_ct,
        &flange_from_tool,
        &plan,
        current.as_ref(),
        &reach,
    )?;
    for t in predicted.iter().flatten() {
        println!(
            "predicted error at the {}: {:.3} mm RMS, 95 % bound {:.3} mm",
            t.name, t.predicted_mm, t.bound95_mm
        );
    }
    let out = json!({
        "predicted_error": predicted,
        "T_base_flange_goal": g.base_from_flange.to_rows(),
        "T_base_tool_goal": g.base_from_tool.to_rows(),
        "T_ct_tool": g.ct_from_tool.to_rows(),
        "move": g.movement,
        "reachable": g.reachable,
        "reach_box_mm": reach,
        "registration": a.files.registration,
        "registration_verdict": verdict,
        "forced_unverified": forced,
        "tracking": a.tracking,
        "followed_tracking": followed.is_some(),
    });
    write_json(&a.out, &out, a.force)?;
    let t = g.base_from_flange.iso().translation.vector;
    println!(
        "flange goal at ({:.2}, {:.2}, {:.2}) mm in base{}{} -> {}",
        t.x,
        t.y,
        t.z,
        g.movement
            .map(|m| format!(", move {:.1} mm and {:.2}°", m.distance_mm, m.rotation_deg))
            .unwrap_or_default(),
        if g.reachable {
            ""
        } else {
            ", OUTSIDE the reach box"
        },
        a.out.display()
    );
    if let Some(hp) = &a.igtl {
        let (host, port) = super::parse_host_port(hp, "--igtl")?;
        let mut s = camreg::igtl::net::connect(host, port, Duration::from_secs(5))?;
        use camreg::igtl::{net, Body, Message};
        net::send(
            &mut s,
            &Message::new("FlangeGoal", Body::transform(&g.base_from_flange.to_rows())),
        )?;
        // Slicer's patient space is RAS
        let ras = camreg::igtl::base_from_ras_rows(base_from_ct.iso());
        net::send(&mut s, &Message::new("CTToBase", Body::transform(&ras)))?;
        println!("sent FlangeGoal and CTToBase (RAS) to {hp}");
    }
    Ok(if g.reachable {
        0
    } else {
        super::not_ok(
            "position",
            "the goal flange position is outside the robot's reach box",
        )
    })
}
