//! `camreg ct info|skin`: CT volumes and their skin surface.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Subcommand;
use serde_json::json;

use camreg::ct::read_volume;
use camreg::ct::skin::{skin_surface, SkinParams};
use camreg::io::{self, WriteOptions};

#[derive(Debug, Subcommand)]
pub enum CtCommand {
    /// Size, spacing, origin, direction and anatomical axis codes of a volume (JSON).
    #[command(after_help = "Example:\n  camreg ct info head.nii.gz")]
    Info {
        /// Volume: .mha, .mhd (incl. slice series), .nii, .nii.gz.
        volume: PathBuf,
    },
    /// Skin surface (threshold, largest component, holes filled, surface nets, Taubin
    /// smoothing) as a mesh in LPS mm.
    #[command(
        after_help = "Example:\n  camreg ct skin head.nii.gz --out skin.ply\n  camreg ct skin headsq_quarter.mhd --threshold 500 --out skin.ply"
    )]
    Skin {
        volume: PathBuf,
        /// Iso-level between air and skin (HU for CT).
        #[arg(long, default_value_t = -500.0, allow_negative_numbers = true)]
        threshold: f32,
        #[arg(long, default_value_t = 10)]
        smoothing_iterations: usize,
        /// Extract at about this voxel size (mm): finer CTs are block-averaged by whole factors;
        /// 0 keeps the CT's voxels.
        #[arg(long, default_value_t = 1.0)]
        resolution_mm: f64,
        /// Output mesh (.ply, .stl, .obj).
        #[arg(long, short)]
        out: PathBuf,
        #[arg(long)]
        force: bool,
    },
}

pub fn run(cmd: CtCommand) -> Result<i32> {
    match cmd {
        CtCommand::Info { volume } => {
            let v =
                read_volume(&volume).with_context(|| format!("reading {}", volume.display()))?;
            let dir: Vec<[f64; 3]> = (0..3)
                .map(|k| {
                    [
                        v.direction[(0, k)],
                        v.direction[(1, k)],
                        v.direction[(2, k)],
                    ]
                })
                .collect();
            let (lo, hi) = v
                .data
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
            println!(
                "{}",
                serde_json::to_string_pretty(&json!({
                    "dims": v.dims, "spacing_mm": v.spacing_mm,
                    "origin_lps_mm": [v.origin_lps.x, v.origin_lps.y, v.origin_lps.z],
                    "axis_directions_lps": dir, "axis_codes": v.axis_codes(), "value_range": [lo, hi],
                }))?
            );
        }
        CtCommand::Skin {
            volume,
            threshold,
            smoothing_iterations,
            resolution_mm,
            out,
            force,
        } => {
            io::check_output(&out, force)?;
            io::format_of(&out)?;
            let v =
                read_volume(&volume).with_context(|| format!("reading {}", volume.display()))?;
            let t = Instant::now();
            let mesh = skin_surface(
                &v,
                &SkinParams {
                    threshold,
                    smoothing_iterations,
                    resolution_mm,
                },
            )
            .with_context(|| format!("extracting the skin of {}", volume.display()))?;
            io::write_mesh(
                &out,
                &mesh,
                WriteOptions {
                    ascii: false,
                    force,
                },
            )?;
            println!(
                "skin at {threshold}: {} vertices, {} triangles, {:.0} cm² in {:.2} s; axes {:?}: {}",
                mesh.vertices.len(),
                mesh.faces.len(),
                mesh.area() / 100.0,
                t.elapsed().as_secs_f64(),
                v.axis_codes(),
                out.display()
            );
        }
    }
    Ok(0)
}
