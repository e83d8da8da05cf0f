//! `camreg bench-case`: writes a synthetic head surface-registration case in the layout of the
//! peer benchmark (`../shared/anchors/README.md`), so camreg and the peers run on one case.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use camreg::io::{self, json::iso_rows, WriteOptions};
use camreg::sim::{surface_case, SurfaceCaseParams};

pub const EXAMPLE: &str = "Example:
  camreg bench-case --out case --seed 1
  python3 ../shared/anchors/bench_peers.py --case case

Writes ct_skin.ply (float x y z nx ny nz, mm), intraop.ply (float x y z, int label: 0 head,
1 table, 2 outlier), ct_skin_mesh.ply, targets_ct.csv and transform.json with
\"T_ct_from_intraop\" (truth) and \"T_init\" (a start 5° / 5 mm away).";

#[derive(Debug, Args)]
pub struct CaseArgs {
    /// Output folder (created; must not hold a case unless --force).
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 60_000)]
    head_points: usize,
    #[arg(long, default_value_t = 200_000)]
    ct_points: usize,
    /// Noise on the intra-operative points (mm, isotropic Gaussian sd).
    #[arg(long, default_value_t = 0.3)]
    noise_mm: f64,
    #[arg(long)]
    force: bool,
}

pub fn run(a: CaseArgs) -> Result<i32> {
    let files = [
        "ct_skin.ply",
        "intraop.ply",
        "ct_skin_mesh.ply",
        "targets_ct.csv",
        "transform.json",
    ];
    for f in files {
        io::check_output(&a.out.join(f), a.force)?;
    }
    let params = SurfaceCaseParams {
        head_points: a.head_points,
        ct_points: a.ct_points,
        noise_mm: a.noise_mm,
        seed: a.seed,
        ..Default::default()
    };
    let case = surface_case(&params)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let opts = WriteOptions {
        ascii: false,
        force: a.force,
    };
    // every output, or none of them
    camreg::io::all_or_nothing(|| {
        io::write_cloud(&a.out.join("ct_skin.ply"), &case.ct_cloud, opts)?;
        io::write_cloud(&a.out.join("intraop.ply"), &case.intraop, opts)?;
        io::write_mesh(&a.out.join("ct_skin_mesh.ply"), &case.ct_mesh, opts)?;
        io::points::write_csv(
            &a.out.join("targets_ct.csv"),
            &io::points::numbered(&case.targets_ct),
            a.force,
        )?;
        let t = json!({
            "T_ct_from_intraop": iso_rows(&case.ct_from_intraop),
            "T_init": iso_rows(&case.ct_from_intraop_init),
            "table_plane_in_intraop_frame": case.table_plane_intraop(),
            "units": "mm",
            "seed": a.seed,
            "noise_mm": a.noise_mm,
        });
        io::json::write_json(&a.out.join("transform.json"), &t, a.force)?;
        println!(
            "case {}: {} CT points, {} intra-operative points ({} head), truth in transform.json",
            a.out.display(),
            case.ct_cloud.len(),
            case.intraop.len(),
            case.indices_with(camreg::sim::surface_case::LABEL_HEAD)
                .len()
        );
        Ok(0)
    })
}
