//! `camreg register`: CT skin to the intra-operative head surface, with a quality report.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use camreg::io::{self, Unit};
use camreg::mesh::TriangleMesh;
use camreg::register::coarse::CoarseMethod;
use camreg::register::mark::{MarkColour, MarkParams};
use camreg::register::pipeline::PipelineParams;
use camreg::register::run::{self, Scan};
use camreg::register::template::PatientPosition;

use super::Global;

pub const EXAMPLE: &str = "Example:
  camreg register --cloud head.ply --ct ct.nii.gz --out result.json
  camreg register --capture sim1 --ct sim1/ct_skin.ply --targets sim1/targets_ct.csv --out result.json

result.json holds \"T_base_ct\" (4x4 row-major: LPS CT mm → base mm), \"T_ct_base\", the fine
fit (fitness, inlier RMSE, SRE, iterations, converged), every coarse candidate, timings, and a
verdict (ok, ambiguous, inconsistent, not converged, low overlap, suspicious). Exit code 1
unless ok.

Coarse registration (--coarse): `mark` finds the hand-drawn cross by colour (violet by default,
--mark-colour) and matches the strip it delimits to the template of the patient position
(seed 002: supine → template 1 anterior, prone → 2 posterior, left-lateral (lying on the left
side, right ear up) → 4 right, right-lateral → 3 left); without --position all four templates
are tried. `auto` (default) uses the mark when one is found and the mark-free `global` search
(FPFH + RANSAC) otherwise; `pca` (whole clouds, seed 000), `bbox` (bounding-box landmarks,
seed 001) and `curvature` (Gauss and mean curvature matching, seed 000) are there to compare. A mark that does not land on its template after registration makes the verdict
`inconsistent` (wrong --position).";

#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// Intra-operative cloud in the robot base frame.
    #[arg(long, conflicts_with = "capture", required_unless_present = "capture")]
    cloud: Option<PathBuf>,
    /// Or a capture folder, reconstructed first: fused with the default leaf fusion (RGB-D) or
    /// by multi-view stereo (RGB).
    #[arg(long)]
    capture: Option<PathBuf>,
    /// Unit of --cloud.
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    unit: Unit,
    /// CT: a volume (.nii, .nii.gz, .mha, .mhd, .nrrd, a DICOM series folder or file) whose skin
    /// is extracted, or a skin mesh in LPS mm (.ply, .stl, .obj).
    #[arg(long)]
    ct: PathBuf,
    /// Skin iso-level for a CT volume (HU).
    #[arg(long, default_value_t = -500.0, allow_negative_numbers = true)]
    skin_threshold: f32,
    /// Targets in CT (CSV, LPS unless its header says RAS, or Slicer .mrk.json): also written
    /// mapped into base.
    #[arg(long)]
    targets: Option<PathBuf>,
    /// How the coarse pose is found.
    #[arg(long, value_parser = crate::cli::choice::<CoarseMethod>(), default_value = "auto")]
    coarse: CoarseMethod,
    /// Patient position (picks the template the mark is matched to).
    #[arg(long, value_parser = crate::cli::choice::<PatientPosition>())]
    position: Option<PatientPosition>,
    /// Template number 1–4 (overrides the position's).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=4))]
    template: Option<u8>,
    /// Colour of the drawn mark: violet, purple, blue, green or #RRGGBB.
    #[arg(long, default_value = "violet")]
    mark_colour: String,
    /// Seed of the random steps (RANSAC, sampling).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write an HTML report (a 3D view, pictures, plots, tables) as DIR/index.html.
    #[arg(long)]
    report: Option<PathBuf>,
    /// A plan in CT (as `camreg position --plan` reads it): the report's 3D view draws its
    /// trajectory.
    #[arg(long, requires = "report")]
    plan: Option<PathBuf>,
    /// With --cloud: the capture manifest the cloud came from (its poses, T_flange_cam,
    /// intrinsics and "uncertainty"; the images need not be there), so the error budget can
    /// propagate the calibration, robot and camera errors. Without it they are assumed.
    #[arg(long, conflicts_with = "capture")]
    uncertainty: Option<PathBuf>,
    /// Tolerance on the 95 % error bound at any target (mm): above it the verdict is
    /// `exceeds_tolerance` (exit code 1).
    #[arg(long, default_value_t = camreg::register::run::DEFAULT_MAX_TRE_MM)]
    max_tre_mm: f64,
    /// A simulation's truth.json ("T_base_ct"): with --targets, the report scores TRE.
    #[arg(long, requires = "targets")]
    truth: Option<PathBuf>,
    /// Also write the registration as files 3D Slicer opens into DIR: the transform
    /// (T_ct_base.tfm, ITK, LPS; put the CT under it), the CT skin (ct_skin.vtp, CT frame), the
    /// cloud (cloud.vtp, base frame, with each point's distance to the skin), the targets
    /// (targets.mrk.json, CT frame) and scene.mrml, which opens them in Slicer in place.
    #[arg(long)]
    slicer: Option<PathBuf>,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

/// Reads the CT as a skin mesh: a mesh file as it is, a volume through skin extraction.
pub fn ct_skin(path: &Path, threshold: f32) -> Result<TriangleMesh> {
    camreg::ct::skin::read_skin(path, threshold)
        .with_context(|| format!("reading the skin of CT {}", path.display()))
}

pub fn run(a: RegisterArgs, g: &Global) -> Result<i32> {
    io::check_output(&a.out, a.force)?;
    if let Some(d) = &a.report {
        io::check_output(&d.join("index.html"), a.force)?;
    }
    let truth = a
        .truth
        .as_ref()
        .map(|p| io::json::read_transform(p, "T_base_ct"))
        .transpose()?;
    let plan = a
        .plan
        .as_ref()
        .map(|p| super::position::read_plan(p))
        .transpose()?;
    let targets_out = a.out.with_file_name("targets_base.csv");
    if a.targets.is_some() {
        io::check_output(&targets_out, a.force)?;
    }
    let targets = a
        .targets
        .as_ref()
        .map(|p| io::points::read_points(p))
        .transpose()?;
    run::check_max_tre_mm(a.max_tre_mm).context("--max-tre-mm")?;
    let colour = MarkColour::parse(&a.mark_colour)?;
    let scan = match (&a.cloud, &a.capture) {
        (Some(c), _) => {
            let scan = Scan::of_cloud(super::read_cloud(c, a.unit)?);
            match &a.uncertainty {
                Some(p) => scan
                    .with_manifest(p)
                    .with_context(|| format!("reading --uncertainty {}", p.display()))?,
                None => scan,
            }
        }
        (None, Some(dir)) => Scan::of_capture(dir, g.quiet, &colour)
            .with_context(|| format!("reconstructing capture {}", dir.display()))?,
        (None, None) => anyhow::bail!("register needs --capture or --cloud"),
    };
    let skin = ct_skin(&a.ct, a.skin_threshold)?;
    let pb = camreg::progress::spinner("registering", g.quiet);
    let pp = PipelineParams {
        seed: a.seed,
        coarse: a.coarse,
        position: a.position,
        template: a.template,
        mark: MarkParams {
            colour,
            ..Default::default()
        },
        ..Default::default()
    };
    let source = a.capture.as_ref().or(a.cloud.as_ref());
    let outcome =
        run::register(&scan, &skin, targets.as_deref(), &pp, a.max_tre_mm).with_context(|| {
            format!(
                "registering {} to CT {}",
                source.map_or("the cloud".into(), |p| p.display().to_string()),
                a.ct.display()
            )
        })?;
    pb.finish_and_clear();
    let (r, budget, named, cloud) = (
        &outcome.registration,
        outcome.budget.as_ref(),
        &outcome.targets,
        &scan.cloud,
    );
    let sre_mm = r.sre_mm;
    let reconstruct_s = scan.reconstruct_s;
    // result, mapped targets and report: all of them or none
    let report = io::all_or_nothing(|| {
        let mut extra = json!({"reconstruct_s": reconstruct_s, "ct": a.ct.display().to_string()});
        // the inputs, so `camreg view result.json` can show them
        if let Some(c) = &a.cloud {
            extra["cloud"] = json!(c.display().to_string());
        }
        if let Some(c) = &a.capture {
            extra["capture"] = json!(c.display().to_string());
        }
        if let Some(ts) = &targets {
            let base_from_ct = r.ct_from_base.inverse();
            let mapped: Vec<io::points::NamedPoint> = ts
                .iter()
                .map(|p| io::points::NamedPoint {
                    name: p.name.clone(),
                    position: base_from_ct * p.position,
                })
                .collect();
            io::points::write_csv(&targets_out, &mapped, a.force)?;
            extra["targets_base"] = json!(targets_out.display().to_string());
        }
        io::json::write_json(&a.out, &run::result_json(&outcome, extra), a.force)?;
        if let Some(dir) = &a.slicer {
            use io::slicer::{Model, SlicerFolder};
            let in_ct: Vec<camreg::geometry::Point3> =
                cloud.points.iter().map(|p| r.ct_from_base * p).collect();
            let bvh = camreg::mesh::bvh::Bvh::new(&skin)?;
            let distance = camreg::metrics::cloud_to_mesh(&in_ct, &bvh);
            let folder = SlicerFolder {
                transform_file: io::slicer::TRANSFORM_FILE,
                t_moving_world: &r.ct_from_base,
                moving: vec![Model {
                    file: io::slicer::SKIN_FILE,
                    points: &skin.vertices,
                    faces: &skin.faces,
                    scalar: None,
                }],
                world: vec![Model {
                    file: io::slicer::CLOUD_FILE,
                    points: &cloud.points,
                    faces: &[],
                    scalar: Some((io::slicer::DISTANCE_SCALAR, &distance)),
                }],
                targets_moving: named,
            };
            io::slicer::write_folder(dir, &folder, a.force)?;
        }
        if let Some(dir) = &a.report {
            let targets_ct: Vec<camreg::geometry::Point3> =
                targets.iter().flatten().map(|p| p.position).collect();
            let cx = camreg::eval::pages::Context {
                truth: truth.map(|t| (targets_ct.as_slice(), t)),
                cameras: scan.cameras.clone(),
                budget,
                targets: named.clone(),
                plan: plan.as_ref().map(|p| p.path()),
                notes: vec![format!(
                    "cloud {}, CT {}",
                    a.cloud
                        .as_ref()
                        .or(a.capture.as_ref())
                        .map(|p| p.display().to_string())
                        .unwrap_or_default(),
                    a.ct.display()
                )],
            };
            let page = camreg::eval::pages::registration_page(cloud, &skin, r, &cx)?;
            return Ok(Some(page.write(dir, a.force)?));
        }
        camreg::Result::Ok(None)
    })?;
    println!("registration  {}", a.out.display());
    if let Some(d) = &a.slicer {
        println!("slicer        {}", d.display());
    }
    if let Some(p) = report {
        println!("report        {}", p.display());
    }
    println!(
        "  verdict     {}{}",
        r.verdict,
        if r.ambiguous {
            " (candidates far apart fit alike)"
        } else {
            ""
        }
    );
    println!(
        "  coarse      {}{}",
        r.method.name(),
        r.template
            .map(|n| format!(", template {n}"))
            .unwrap_or_default()
    );
    for w in &r.warnings {
        println!("  warning     {w}");
    }
    println!(
        "  fitness     {:.4}, inlier RMSE {:.3} mm, SRE {:.3} mm",
        r.fine.fitness, r.fine.inlier_rmse_mm, sre_mm
    );
    println!(
        "  iterations  {} ({}), {} coarse candidate(s)",
        r.fine.iterations,
        r.fine.convergence(),
        r.candidates.len()
    );
    if let Some(b) = budget {
        println!("  predicted   TRE {}", b.summary());
        for a in &b.assumed {
            println!("  assumed     {a}");
        }
    }
    Ok(if r.verdict == "ok" {
        0
    } else {
        super::not_ok(
            "register",
            format!(
                "verdict {}{}",
                r.verdict,
                r.warnings
                    .first()
                    .map(|w| format!(": {w}"))
                    .unwrap_or_default()
            ),
        )
    })
}
