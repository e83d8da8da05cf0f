//! `camreg demo`: the whole job on a simulated head, scored against the truth.
//!
//! Simulate an RGB-D capture of a supine head on a table from 20 robot poses on two arcs →
//! reconstruct (depth fusion in the base frame) → extract the skin of the synthesised CT volume →
//! register it (table removal,
//! mark-free global search, point-to-plane ICP) → TRE at 13 internal targets and SRE, with the
//! TRE computed from `truth.json`, never from the registration's own estimate.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;

use camreg::geometry::Point3;
use camreg::io::{self, WriteOptions};
use camreg::metrics::tre;
use camreg::register::pipeline::PipelineParams;
use camreg::register::run::{self, Scan};
use camreg::sim::rgbd::{simulate_rgbd, RgbdParams};

use super::Global;

pub const EXAMPLE: &str = "Example:
  camreg demo                    # writes camreg-demo/
  camreg demo --out run1 --seed 7

Leaves the capture (manifest.json, rgb/, depth/), truth.json, targets_ct.csv, ct.nii.gz (the
synthesised CT), ct_skin.ply (the true surface), head.ply (the reconstruction) and result.json (\"T_base_ct\") in the folder, so anyone can
re-score it. Exit code 1 when TRE ≥ 1.5 mm or the verdict is not ok.";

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
    for f in [
        "manifest.json",
        "ct.nii.gz",
        "truth.json",
        "targets_ct.csv",
        "ct_skin.ply",
        "head.ply",
        "result.json",
        "report/index.html",
    ] {
        io::check_output(&a.out.join(f), a.force)?;
    }
    let mut rows: Vec<(&str, f64)> = Vec::new();
    let pb = camreg::progress::bar(4, "demo", g.quiet);
    let t0 = Instant::now();

    let t = Instant::now();
    let params = RgbdParams {
        seed: a.seed,
        ..Default::default()
    };
    let truth = simulate_rgbd(&a.out, &params, a.force)?;
    truth.write(&a.out, &params, a.force)?;
    rows.push(("simulate", t.elapsed().as_secs_f64()));
    pb.inc(1);

    let scan = Scan::of_capture(&a.out, true, &Default::default())?;
    rows.push(("reconstruct", scan.reconstruct_s));
    pb.inc(1);

    // the CT as a user would have it: the volume file, its skin extracted at −500 HU
    let t = Instant::now();
    let skin = super::register::ct_skin(&a.out.join("ct.nii.gz"), -500.0)?;
    rows.push(("CT skin", t.elapsed().as_secs_f64()));
    let targets = io::points::read_csv(&a.out.join("targets_ct.csv"))?;
    let targets_ct: Vec<Point3> = targets.iter().map(|n| n.position).collect();
    let t = Instant::now();
    let outcome = run::register(
        &scan,
        &skin,
        Some(&targets),
        &PipelineParams {
            seed: a.seed,
            position: Some(params.scene.placement.position),
            ..Default::default()
        },
        2.0,
    )?;
    let (reg, budget, cloud) = (&outcome.registration, outcome.budget.as_ref(), &scan.cloud);
    rows.push(("register", t.elapsed().as_secs_f64()));
    pb.inc(1);

    // score from the files, as anyone re-scoring the folder would
    let truth_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.out.join("truth.json"))?)?;
    let targets_base: Vec<Point3> = truth_json["targets_base"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter_map(|p| Some(Point3::new(p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    let base_from_ct = reg.ct_from_base.inverse();
    let tre = tre(&targets_ct, &targets_base, &base_from_ct)?;
    // the inputs beside it, so `camreg view DIR` shows the registration
    let extra = serde_json::json!({
        "cloud": "head.ply",
        "ct": "ct.nii.gz",
        "score_against_truth": { "tre_rms_mm": tre.rms_mm, "tre_max_mm": tre.stats.max_mm, "tre_per_target_mm": tre.per_target_mm },
    });
    // every output, or none of them
    camreg::io::all_or_nothing(|| {
        io::write_cloud(
            &a.out.join("head.ply"),
            cloud,
            WriteOptions {
                ascii: false,
                force: a.force,
            },
        )?;
        io::json::write_json(
            &a.out.join("result.json"),
            &run::result_json(&outcome, extra),
            a.force,
        )?;
        let cx = camreg::eval::pages::Context {
            truth: Some((targets_ct.as_slice(), *truth.base_from_ct.iso())),
            cameras: truth.cameras(),
            budget,
            targets: Vec::new(),
            plan: None,
            notes: vec![format!(
                "camreg demo, seed {}: a simulated RGB-D capture of a supine head, 20 views",
                a.seed
            )],
        };
        let report = camreg::eval::pages::registration_page(cloud, &skin, reg, &cx)?
            .write(&a.out.join("report"), a.force)?;
        pb.finish_and_clear();

        println!(
            "camreg demo (seed {}): RGB-D capture of a supine head, 20 views → CT registration",
            a.seed
        );
        println!("  {:<12} {:>7}", "stage", "time s");
        for (s, secs) in &rows {
            println!("  {s:<12} {secs:>7.2}");
        }
        println!("  {:<12} {:>7.2}", "total", t0.elapsed().as_secs_f64());
        println!(
            "  cloud: {} points, {} on the head after table removal",
            cloud.len(),
            reg.points_head
        );
        println!(
        "  registration: fitness {:.3}, inlier RMSE {:.3} mm, {} iterations, {}, {} coarse candidate(s)",
        reg.fine.fitness,
        reg.fine.inlier_rmse_mm,
        reg.fine.iterations,
        reg.fine.convergence(),
        reg.candidates.len()
    );
        println!(
            "  TRE (13 internal targets, vs truth.json): {:.3} mm RMS, {:.3} mm max",
            tre.rms_mm, tre.stats.max_mm
        );
        if let Some(b) = &budget {
            println!("  predicted TRE: {}", b.summary());
        }
        println!(
            "  coarse: {}{}",
            reg.method.name(),
            reg.template
                .map(|n| format!(" (the drawn mark on template {n})"))
                .unwrap_or_default()
        );
        println!("  SRE: {:.3} mm", reg.sre_mm);
        println!("  verdict: {}", reg.verdict);
        println!("  files: {} (result.json holds T_base_ct)", a.out.display());
        println!("  report: {}", report.display());
        Ok(if reg.verdict == "ok" && tre.rms_mm < 1.5 {
            0
        } else {
            super::not_ok(
                "demo",
                format!(
                    "verdict {}, TRE {:.3} mm RMS (the demo needs ok and below 1.5 mm)",
                    reg.verdict, tre.rms_mm
                ),
            )
        })
    })
}
