//! `camreg align`: ICP of a source cloud against a target cloud or mesh.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;

use camreg::cloud::downsample::leaf_centroids;
use camreg::cloud::normals::{estimate_normals, Orientation};
use camreg::geometry::Iso3;
use camreg::io::{self, json, Surface, Unit};
use camreg::register::{
    icp, CloudTarget, IcpParams, KernelName, MeshTarget, Method, Registration, Target, Verdict,
};

use super::Global;

pub const EXAMPLE: &str = "Example:
  camreg align --source scan.ply --target ct_skin.ply --unit mm --out result.json
  camreg align --source a.pcd --target b.pcd --unit m --init guess.json --method point-to-point --out r.json

The result JSON holds \"T_target_source\" (4x4 row-major, mm), \"fitness\", \"inlier_rmse_mm\",
\"iterations\", \"converged\" and \"verdict\". Exit code 1 when the verdict is not ok.";

#[derive(Debug, Args)]
pub struct AlignArgs {
    /// Source cloud (moved onto the target).
    #[arg(long)]
    source: PathBuf,
    /// Target: a mesh (PLY with faces, STL, OBJ) or a cloud (PLY, PCD).
    #[arg(long)]
    target: PathBuf,
    /// Unit of both inputs' coordinates (overridden by --source-unit / --target-unit).
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    unit: Unit,
    #[arg(long, value_parser = crate::cli::choice::<Unit>())]
    source_unit: Option<Unit>,
    #[arg(long, value_parser = crate::cli::choice::<Unit>())]
    target_unit: Option<Unit>,
    /// Initial T_target_source: a JSON file with a 4x4 row-major "T_target_source" (or
    /// "matrix"), in mm. Identity when absent.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Key of the --init matrix when it is not "T_target_source" (e.g. "T_init" in a bench case).
    #[arg(long, default_value = "T_target_source", requires = "init")]
    init_key: String,
    #[arg(long, value_parser = crate::cli::choice::<Method>(), default_value = "point-to-plane")]
    method: Method,
    /// Pairs farther apart than this are never formed (mm).
    #[arg(long, default_value_t = 10.0)]
    max_correspondence_mm: f64,
    /// Reject pairs farther than this multiple of the mean pair distance, each iteration (0: off).
    #[arg(long, default_value_t = 2.5)]
    rejection_factor: f64,
    /// Robust kernel on residuals.
    #[arg(long, value_parser = crate::cli::choice::<KernelName>(), default_value = "none")]
    kernel: KernelName,
    /// Kernel scale (mm): Huber's k or Tukey's c.
    #[arg(long, default_value_t = 1.0)]
    kernel_scale_mm: f64,
    #[arg(long, default_value_t = 50)]
    max_iterations: usize,
    /// Downsample the source to one centroid per leaf of this size (mm) before ICP.
    #[arg(long)]
    voxel_mm: Option<f64>,
    /// Neighbours for target normals when a target cloud has none (point-to-plane).
    #[arg(long, default_value_t = 20)]
    normals_k: usize,
    /// Result JSON.
    #[arg(long, short)]
    out: PathBuf,
    /// Also write the source moved into the target frame.
    #[arg(long)]
    aligned_out: Option<PathBuf>,
    /// Also write the result as files 3D Slicer opens into DIR: the transform
    /// (T_source_target.tfm, ITK; put the source under it), the source (source.vtp, with each
    /// point's distance to the target once aligned), the target (target.vtp), in mm, and
    /// scene.mrml, which opens them in Slicer with the source under the transform.
    #[arg(long)]
    slicer: Option<PathBuf>,
    /// Replace outputs that exist.
    #[arg(long)]
    force: bool,
}

#[derive(Serialize)]
struct Report<'a> {
    #[serde(flatten)]
    registration: &'a Registration,
    units: &'static str,
    method: Method,
    source: SourceInfo,
    target: TargetInfo,
    #[serde(rename = "T_target_source_init", serialize_with = "json::ser_iso")]
    init: Iso3,
    params: &'a IcpParams,
}

#[derive(Serialize)]
struct SourceInfo {
    path: String,
    unit: Unit,
    points: usize,
    points_used: usize,
    voxel_mm: Option<f64>,
}

#[derive(Serialize)]
struct TargetInfo {
    path: String,
    unit: Unit,
    kind: &'static str,
    description: String,
    normals: String,
}

pub fn run(a: AlignArgs, g: &Global) -> Result<i32> {
    // validate everything before reading or computing
    io::check_output(&a.out, a.force)?;
    if let Some(p) = &a.aligned_out {
        io::check_output(p, a.force)?;
        io::format_of(p)?;
    }
    let params = IcpParams::with_options(
        a.method,
        a.max_correspondence_mm,
        a.rejection_factor,
        a.kernel.with_scale(a.kernel_scale_mm),
        a.max_iterations,
    );
    let init = match &a.init {
        Some(p) => json::read_transform(p, &a.init_key)
            .with_context(|| format!("reading --init {}", p.display()))?,
        None => Iso3::identity(),
    };
    let (su, tu) = (
        a.source_unit.unwrap_or(a.unit),
        a.target_unit.unwrap_or(a.unit),
    );

    let source = super::read_cloud(&a.source, su)?;
    source.require_points(&a.source.display().to_string(), 1)?;
    let used = match a.voxel_mm {
        Some(v) => std::borrow::Cow::Owned(leaf_centroids(&source, v)?),
        None => std::borrow::Cow::Borrowed(&source),
    };
    let surface = io::read_surface(&a.target, tu)
        .with_context(|| format!("reading {}", a.target.display()))?;
    // the target's geometry, kept for --slicer
    let (target_points, target_faces) = match (&a.slicer, &surface) {
        (None, _) => (Vec::new(), Vec::new()),
        (Some(_), Surface::Mesh(m)) => (m.vertices.clone(), m.faces.clone()),
        (Some(_), Surface::Cloud(c)) => (c.points.clone(), Vec::new()),
    };
    let (target, kind, normals): (Box<dyn Target>, _, String) = match surface {
        Surface::Mesh(m) => {
            tracing::info!(
                "target {}: mesh of {} triangles, taken as {}",
                a.target.display(),
                m.faces.len(),
                tu.name()
            );
            (
                Box::new(MeshTarget::new(&m)?),
                "mesh",
                "face normals".into(),
            )
        }
        Surface::Cloud(mut c) => {
            c.require_points(&a.target.display().to_string(), 1)?;
            tracing::info!(
                "target {}: cloud of {} points, taken as {}",
                a.target.display(),
                c.len(),
                tu.name()
            );
            let how = if c.normals.is_some() {
                "from file".to_string()
            } else if a.method == Method::PointToPlane {
                tracing::info!(
                    "target has no normals: estimating them from {} neighbours",
                    a.normals_k
                );
                c.normals = Some(estimate_normals(&c, a.normals_k, Orientation::None)?);
                format!("estimated, k = {}", a.normals_k)
            } else {
                "none".to_string()
            };
            (Box::new(CloudTarget::new(&c)?), "cloud", how)
        }
    };
    let pb = camreg::progress::spinner("ICP", g.quiet);
    let reg = icp(&used.points, target.as_ref(), &init, &params)?;
    pb.finish_and_clear();

    let report = Report {
        registration: &reg,
        units: "mm",
        method: a.method,
        source: SourceInfo {
            path: a.source.display().to_string(),
            unit: su,
            points: source.len(),
            points_used: used.len(),
            voxel_mm: a.voxel_mm,
        },
        target: TargetInfo {
            path: a.target.display().to_string(),
            unit: tu,
            kind,
            description: target.describe(),
            normals,
        },
        init,
        params: &params,
    };
    // the result and the aligned cloud: both or neither
    io::all_or_nothing(|| {
        json::write_json(&a.out, &report, a.force)?;
        if let Some(dir) = &a.slicer {
            use io::slicer::{Model, SlicerFolder};
            use rayon::prelude::*;
            let distance: Vec<f64> = source
                .points
                .par_iter()
                .map(|p| {
                    target
                        .closest(&(reg.target_from_source * p), f64::INFINITY, None)
                        .map_or(f64::NAN, |c| c.distance)
                })
                .collect();
            let source_from_target = reg.target_from_source.inverse();
            let folder = SlicerFolder {
                transform_file: "T_source_target.tfm",
                t_moving_world: &source_from_target,
                moving: vec![Model {
                    file: "source.vtp",
                    points: &source.points,
                    faces: &[],
                    scalar: Some(("distance_to_target_mm", &distance)),
                }],
                world: vec![Model {
                    file: "target.vtp",
                    points: &target_points,
                    faces: &target_faces,
                    scalar: None,
                }],
                targets_moving: &[],
            };
            io::slicer::write_folder(dir, &folder, a.force)?;
        }
        if let Some(p) = &a.aligned_out {
            io::write_cloud(
                p,
                &source.transformed(&reg.target_from_source),
                io::WriteOptions {
                    ascii: false,
                    force: a.force,
                },
            )?;
        }
        camreg::Result::Ok(())
    })?;
    let moved = reg.target_from_source * init.inverse();
    println!("registration  {}", a.out.display());
    if let Some(d) = &a.slicer {
        println!("slicer        {}", d.display());
    }
    println!("  verdict     {}", reg.verdict);
    println!(
        "  fitness     {:.4}  ({} of {} source points within {} mm)",
        reg.fitness,
        reg.correspondences,
        used.len(),
        reg.max_correspondence_mm
    );
    println!("  inlier RMSE {:.4} mm", reg.inlier_rmse_mm);
    println!("  iterations  {} ({})", reg.iterations, reg.convergence());
    println!(
        "  moved from init by {:.4} deg, {:.4} mm",
        moved.rotation.angle().to_degrees(),
        moved.translation.vector.norm()
    );
    Ok(if reg.verdict == Verdict::Ok {
        0
    } else {
        super::not_ok(
            "align",
            format!(
                "verdict {} ({}, fitness {:.3}, inlier RMSE {:.3} mm)",
                reg.verdict,
                reg.convergence(),
                reg.fitness,
                reg.inlier_rmse_mm
            ),
        )
    })
}
