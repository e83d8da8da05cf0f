//! `camreg demo`: the whole job on a simulated head, scored against the truth.
//!
//! Today's pipeline: simulate a head surface case (the bundled fsaverage scalp as the CT skin,
//! an intra-operative cloud in the robot base frame with noise, table and outliers) → clean
//! (RANSAC table plane, statistical outliers) → point-to-plane ICP against the CT skin mesh
//! from a start 5° / 5 mm off → TRE at 13 internal targets and SRE, from the truth file.
//! Image simulation, reconstruction and mark-based coarse registration join as they land.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use camreg::cloud::outliers::statistical_inliers;
use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::io::{self, json::iso_rows, WriteOptions};
use camreg::mesh::Bvh;
use camreg::metrics::{sre, tre};
use camreg::register::{icp, IcpParams, MeshTarget, Verdict};
use camreg::sim::{surface_case, SurfaceCaseParams};

use super::Global;

pub const EXAMPLE: &str = "Example:
  camreg demo                    # writes camreg-demo/
  camreg demo --out run1 --seed 7

Leaves intraop.ply (base frame), ct_skin_mesh.ply, targets_ct.csv, truth.json and result.json
(\"T_base_ct\") in the folder, so anyone can re-score it. Exit code 1 when TRE ≥ 1.5 mm or the
registration verdict is not ok.";

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, short, default_value = "camreg-demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace the files of an earlier demo in the folder.
    #[arg(long)]
    force: bool,
}

pub fn run(a: DemoArgs, g: &Global) -> Result<i32> {
    let names = [
        "intraop.ply",
        "ct_skin_mesh.ply",
        "targets_ct.csv",
        "truth.json",
        "result.json",
    ];
    for f in names {
        io::check_output(&a.out.join(f), a.force)?;
    }
    let mut rows: Vec<(String, f64)> = Vec::new();
    let pb = camreg::progress::bar(4, "demo", g.quiet);

    let t = Instant::now();
    let case = surface_case(&SurfaceCaseParams {
        seed: a.seed,
        ..Default::default()
    })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let opts = WriteOptions {
        ascii: false,
        force: a.force,
    };
    io::write_cloud(&a.out.join("intraop.ply"), &case.intraop, opts)?;
    io::write_mesh(&a.out.join("ct_skin_mesh.ply"), &case.ct_mesh, opts)?;
    let base_from_ct_true = case.ct_from_intraop.inverse();
    let targets_base: Vec<_> = case
        .targets_ct
        .iter()
        .map(|p| base_from_ct_true * p)
        .collect();
    io::points::write_csv(
        &a.out.join("targets_ct.csv"),
        &io::points::numbered(&case.targets_ct),
        a.force,
    )?;
    let truth = json!({
        "T_base_ct": iso_rows(&base_from_ct_true),
        "targets_base": targets_base.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
        "noise_mm": 0.3,
        "seed": a.seed,
    });
    io::json::write_json(&a.out.join("truth.json"), &truth, a.force)?;
    rows.push(("simulate".into(), t.elapsed().as_secs_f64()));
    pb.inc(1);

    let t = Instant::now();
    let plane = ransac::<Plane>(
        &case.intraop.points,
        &RansacParams {
            threshold_mm: 1.5,
            iterations: 500,
            seed: a.seed,
        },
    )?;
    let mut keep = vec![true; case.intraop.len()];
    plane.inliers.iter().for_each(|&i| keep[i] = false);
    let no_table = case.intraop.filter(&keep);
    let head = no_table.select(&statistical_inliers(&no_table, 16, 2.0)?);
    rows.push(("clean".into(), t.elapsed().as_secs_f64()));
    pb.inc(1);

    let t = Instant::now();
    let target = MeshTarget::new(&case.ct_mesh)?;
    let reg = icp(
        &head.points,
        &target,
        &case.ct_from_intraop_init,
        &IcpParams::default(),
    )?;
    rows.push(("register".into(), t.elapsed().as_secs_f64()));
    pb.inc(1);

    // scoring uses the truth, never the registration's own estimate
    let t = Instant::now();
    let base_from_ct = reg.target_from_source.inverse();
    let tre = tre(&case.targets_ct, &targets_base, &base_from_ct)?;
    let sre = sre(
        &head.points,
        &Bvh::new(&case.ct_mesh)?,
        &reg.target_from_source,
        reg.max_correspondence_mm,
    )?;
    let result = json!({
        "T_base_ct": iso_rows(&base_from_ct),
        "T_ct_base": iso_rows(&reg.target_from_source),
        "fitness": reg.fitness,
        "inlier_rmse_mm": reg.inlier_rmse_mm,
        "iterations": reg.iterations,
        "converged": reg.converged,
        "verdict": reg.verdict,
        "score_against_truth": { "tre_rms_mm": tre.rms_mm, "tre_max_mm": tre.stats.max_mm, "sre_mm": sre },
    });
    io::json::write_json(&a.out.join("result.json"), &result, a.force)?;
    rows.push(("score".into(), t.elapsed().as_secs_f64()));
    pb.finish_and_clear();

    println!(
        "camreg demo (seed {}): simulated supine head, base frame → CT",
        a.seed
    );
    println!("  {:<10} {:>8}", "stage", "time s");
    for (s, secs) in &rows {
        println!("  {s:<10} {secs:>8.2}");
    }
    println!(
        "  points: {} captured, {} after cleaning (table and outliers removed)",
        case.intraop.len(),
        head.len()
    );
    println!(
        "  ICP: fitness {:.3}, inlier RMSE {:.3} mm, {} iterations, {}",
        reg.fitness,
        reg.inlier_rmse_mm,
        reg.iterations,
        reg.convergence()
    );
    println!(
        "  TRE (13 internal targets, vs truth): {:.3} mm RMS, {:.3} mm max",
        tre.rms_mm, tre.stats.max_mm
    );
    println!("  SRE: {:.3} mm", sre);
    println!("  verdict: {}", reg.verdict);
    println!("  files: {}", a.out.display());
    Ok(if reg.verdict == Verdict::Ok && tre.rms_mm < 1.5 {
        0
    } else {
        1
    })
}
