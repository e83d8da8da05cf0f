//! `camreg eval`: evaluation of what the registration was used for.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use camreg::capture::import::read_pose_file;
use camreg::geometry::pose::{Base, Ct};
use camreg::geometry::{Iso3, Pose};
use camreg::io::json::{read_transform, write_json};
use camreg::io::Unit;
use camreg::metrics::{placement_error, DistanceStats};
use camreg::position::{tool_pose, Plan};

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Needle / trajectory placement errors e_p, e_v (seed 000) and e_t, e_r (seed 001) of
    /// measured tool poses against a plan in CT.
    Placement(PlacementArgs),
}

#[derive(Debug, Args)]
pub struct PlacementArgs {
    /// Registration result with "T_base_ct".
    #[arg(long)]
    registration: PathBuf,
    /// The plan (entry_ct, target_ct, standoff_mm), as for `camreg position`.
    #[arg(long)]
    plan: PathBuf,
    /// Measured tool poses: one row-major 4x4 T_base_tool per line.
    #[arg(long)]
    measured: PathBuf,
    #[arg(long, value_enum, default_value = "mm")]
    pose_unit: Unit,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn run(c: EvalCommand) -> Result<i32> {
    match c {
        EvalCommand::Placement(a) => placement(a),
    }
}

fn placement(a: PlacementArgs) -> Result<i32> {
    camreg::io::check_output(&a.out, a.force)?;
    let base_from_ct: Pose<Base, Ct> =
        Pose::from_iso(read_transform(&a.registration, "T_base_ct")?);
    let plan = super::position::read_plan(&a.plan)?;
    let Plan::Trajectory {
        entry,
        target,
        standoff_mm,
    } = plan
    else {
        anyhow::bail!(
            "{}: placement errors need entry_ct, target_ct and standoff_mm",
            a.plan.display()
        );
    };
    let measured: Vec<Iso3> = read_pose_file(&a.measured, a.pose_unit)
        .with_context(|| format!("reading {}", a.measured.display()))?
        .iter()
        .map(|p| *p.iso())
        .collect();
    let (entry_b, target_b) = (
        base_from_ct.transform_point(&entry),
        base_from_ct.transform_point(&target),
    );
    let mut rows = Vec::new();
    for m in &measured {
        // The planned frame takes the measured tool's spin, so only its axis counts.
        let hint = base_from_ct
            .inverse()
            .transform_vector(&(m.rotation * nalgebra::Vector3::x()));
        let planned = base_from_ct * tool_pose(&plan, Some(hint))?;
        rows.push(placement_error(
            planned.iso(),
            &entry_b,
            &target_b,
            standoff_mm,
            m,
        ));
    }
    // Mean, sd and max of each error, in the unit its name carries.
    let col = |f: fn(&camreg::metrics::PlacementError) -> f64| -> Result<serde_json::Value> {
        let s = DistanceStats::of(&rows.iter().map(f).collect::<Vec<_>>())?;
        Ok(json!({"mean": s.mean_mm, "sd": s.sd_mm, "max": s.max_mm, "count": s.count}))
    };
    let out = json!({
        "placements": rows,
        "e_p_mm": col(|r| r.e_p_mm)?,
        "e_v_deg": col(|r| r.e_v_deg)?,
        "e_t_mm": col(|r| r.e_t_mm)?,
        "e_r_deg": col(|r| r.e_r_deg)?,
        "entry_base": entry_b.coords.as_slice(),
        "target_base": target_b.coords.as_slice(),
        "standoff_mm": standoff_mm,
    });
    write_json(&a.out, &out, a.force)?;
    let mean = |f: fn(&camreg::metrics::PlacementError) -> f64| {
        rows.iter().map(f).sum::<f64>() / rows.len() as f64
    };
    println!(
        "{} placements: e_p {:.2} mm, e_v {:.2}°, e_t {:.2} mm, e_r {:.2}° (means) -> {}",
        rows.len(),
        mean(|r| r.e_p_mm),
        mean(|r| r.e_v_deg),
        mean(|r| r.e_t_mm),
        mean(|r| r.e_r_deg),
        a.out.display()
    );
    Ok(0)
}
