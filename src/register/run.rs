//! One registration as `camreg register` runs it: a cloud (or a capture folder, reconstructed
//! first) and a CT skin in, the head registration with its error budget and the `result.json`
//! content out. The CLI and the Python module both call it, so they give the same numbers.

use std::path::Path;
use std::time::Instant;

use serde_json::json;

use super::budget::{self, Budget, Views};
use super::pipeline::{register_capture_cloud, register_head_at, HeadRegistration, PipelineParams};
use super::support::PatchViews;
use crate::capture::Capture;
use crate::cloud::PointCloud;
use crate::geometry::Point3;
use crate::io::json::iso_rows;
use crate::io::points::NamedPoint;
use crate::mesh::TriangleMesh;
use crate::uncertainty::CaptureUncertainty;
use crate::Result;

/// How far a registered point (a leaf centroid of the head, [`PipelineParams::fine_voxel_mm`]
/// = 2 mm by default) may lie from the stereo patch whose views it takes: a leaf's half
/// diagonal and a margin; a point farther from every patch falls back to the recomputed views.
pub const PATCH_REACH_MM: f64 = 3.0;

/// The intra-operative side of a registration: the cloud in the base frame and what is known of
/// the cameras it came from.
pub struct Scan {
    pub cloud: PointCloud,
    /// The capture it was reconstructed from, with the clouds of its two halves (the
    /// moved-patient test); `None` for a bare cloud.
    pub capture: Option<(Capture, Vec<PointCloud>)>,
    /// The views and stated uncertainty the error budget propagates.
    pub geometry: Option<(Views, Option<CaptureUncertainty>)>,
    /// The cameras (`T_base_cam` and intrinsics), for the report.
    pub cameras: Vec<(crate::geometry::Iso3, crate::camera::Intrinsics)>,
    /// Time the reconstruction took (s); 0 for a bare cloud.
    pub reconstruct_s: f64,
}

impl Scan {
    /// A bare cloud in the base frame; nothing known of its cameras.
    pub fn of_cloud(cloud: PointCloud) -> Scan {
        Scan {
            cloud,
            capture: None,
            geometry: None,
            cameras: Vec::new(),
            reconstruct_s: 0.0,
        }
    }

    /// The views and uncertainty of the capture manifest the cloud came from (its images need
    /// not be there), for the error budget.
    pub fn with_manifest(mut self, manifest: &Path) -> Result<Scan> {
        self.geometry = Some(Capture::geometry(manifest)?);
        Ok(self)
    }

    /// A capture folder reconstructed with `camreg reconstruct`'s defaults: leaf fusion of the
    /// depth frames (RGB-D) or multi-view stereo (RGB), each half apart as well; on RGB the
    /// pixels of the `ink` colour painted onto the stereo's surface (the mark's lines are
    /// narrower than its cells: `reconstruct::mvs::paint`).
    pub fn of_capture(
        dir: &Path,
        quiet: bool,
        ink: &crate::register::mark::MarkColour,
    ) -> Result<Scan> {
        let t = Instant::now();
        let cap = Capture::open(dir)?;
        let mut geometry = Some((cap.views()?, cap.manifest.uncertainty.clone()));
        let cameras = (0..cap.base_from_flange.len())
            .filter_map(|i| cap.base_from_cam(i).ok())
            .map(|c| (*c.iso(), cap.manifest.intrinsics))
            .collect();
        let (cloud, halves) = if cap.manifest.is_rgbd() {
            crate::reconstruct::fuse_rgbd_halves(
                &cap,
                &crate::reconstruct::FusionParams::default(),
            )?
        } else {
            let pb = crate::progress::spinner("multi-view stereo", quiet);
            let p = crate::reconstruct::mvs::MvsParams::default();
            let wanted = |c| ink.matches(c);
            let (cloud, matched, stats) =
                crate::reconstruct::mvs::reconstruct_with_views(&cap, &p, Some(&wanted))?;
            pb.finish_and_clear();
            // the surface without the painted pixels (they stay in the cloud for the mark)
            let painted = crate::reconstruct::mvs::painted_mask(&cloud);
            let (points, matched): (Vec<_>, Vec<_>) = cloud
                .points
                .iter()
                .zip(matched)
                .enumerate()
                .filter(|(i, _)| painted.as_ref().is_none_or(|m| !m[*i]))
                .map(|(_, (p, m))| (*p, m))
                .unzip();
            // the budget triangulates each point from the views its patch was matched in
            if let (Some((views, _)), false) = (geometry.as_mut(), points.is_empty()) {
                views.patches = Some(std::sync::Arc::new(PatchViews::new(
                    &points,
                    matched,
                    PATCH_REACH_MM,
                )?));
            }
            // each half's patches by their reference view
            let halves = match cap.halves() {
                Some(h) => crate::reconstruct::mvs::split_by_reference(
                    &crate::reconstruct::mvs::surface_of(&cloud),
                    &h,
                )?,
                None => Vec::new(),
            };
            if !stats.suspect_views.is_empty() {
                tracing::warn!(
                    "views {:?}: few of the patches they should see are photo-consistent \
                     in them: their poses or images are suspect",
                    stats.suspect_views
                );
            }
            (cloud, halves)
        };
        Ok(Scan {
            cloud,
            capture: Some((cap, halves)),
            geometry,
            cameras,
            reconstruct_s: t.elapsed().as_secs_f64(),
        })
    }
}

/// A registration with its error budget, at the targets it was judged at.
pub struct Outcome {
    pub registration: HeadRegistration,
    pub budget: Option<Budget>,
    /// The targets (CT frame): the given ones, or 13 interior points of the skin.
    pub targets: Vec<(String, Point3)>,
}

/// Registers `skin` (CT, LPS mm) to the scan, then sets the verdict against the error budget
/// at the targets (`max_tre_mm` on the 95 % bound).
pub fn register(
    scan: &Scan,
    skin: &TriangleMesh,
    targets: Option<&[NamedPoint]>,
    pp: &PipelineParams,
    max_tre_mm: f64,
) -> Result<Outcome> {
    check_max_tre_mm(max_tre_mm)?;
    let named: Vec<(String, Point3)> = match targets {
        Some(ts) => ts.iter().map(|p| (p.name.clone(), p.position)).collect(),
        None => crate::mesh::interior_points(skin, 13)
            .into_iter()
            .enumerate()
            .map(|(i, p)| (format!("interior {}", i + 1), p))
            .collect(),
    };
    // a registered point is a fine leaf's centroid: it averages the patches in its leaf
    let views = scan.geometry.as_ref().map(|g| budget::Views {
        pool_mm: crate::register::support::leaf_pool_mm(pp.fine_voxel_mm),
        ..g.0.clone()
    });
    let mut r = match &scan.capture {
        Some((cap, halves)) => {
            register_capture_cloud(&scan.cloud, halves, cap, views.as_ref(), skin, &named, pp)
        }
        None => {
            let positions: Vec<Point3> = named.iter().map(|n| n.1).collect();
            register_head_at(&scan.cloud, skin, &positions, pp)
        }
    }?;
    let t = Instant::now();
    let budget = budget::apply(
        &mut r,
        views.as_ref(),
        scan.geometry.as_ref().and_then(|g| g.1.as_ref()),
        &named,
        max_tre_mm,
        &pp.anatomy,
    );
    r.timings_s
        .push(("error_budget".into(), t.elapsed().as_secs_f64()));
    Ok(Outcome {
        registration: r,
        budget,
        targets: named,
    })
}

/// `--max-tre-mm`'s default: the 95 % error bound (mm) at any target above which the verdict is
/// `exceeds_tolerance`.
pub const DEFAULT_MAX_TRE_MM: f64 = 2.0;

/// The tolerance on the 95 % error bound must be a positive number of mm.
pub fn check_max_tre_mm(max_tre_mm: f64) -> Result<()> {
    if max_tre_mm.is_finite() && max_tre_mm > 0.0 {
        Ok(())
    } else {
        Err(crate::Error::param(
            "max_tre_mm",
            max_tre_mm,
            "must be a positive number of mm",
        ))
    }
}

/// The `result.json` content of an outcome, with `extra` fields merged in.
pub fn result_json(o: &Outcome, extra: serde_json::Value) -> serde_json::Value {
    let (r, budget) = (&o.registration, o.budget.as_ref());
    let mut v = json!({
        "T_base_ct": iso_rows(&r.ct_from_base.inverse()),
        "T_ct_base": iso_rows(&r.ct_from_base),
        "T_ct_base_coarse": iso_rows(&r.coarse),
        "verdict": r.verdict,
        "ambiguous": r.ambiguous,
        "warnings": r.warnings,
        "coarse_method": r.method.name(),
        "template": r.template,
        "mark": r.mark,
        "anatomy": r.anatomy,
        "predicted_error": budget.map(|b| json!({
            "total_tre_mm": b.total_tre_mm,
            "bound95_mm": b.bound95_mm,
            "per_target": b.per_target,
            "budget_mm": b.budget_mm,
            "assumed": b.assumed,
            "points_with_views": b.points_with_views,
            "pairs": b.pairs,
            "fit": r.predicted,
            "pose_covariance": b.stored(),
        })),
        "fine": {
            "fitness": r.fine.fitness, "inlier_rmse_mm": r.fine.inlier_rmse_mm, "sre_mm": r.sre_mm,
            "iterations": r.fine.iterations, "converged": r.fine.converged, "verdict": r.fine.verdict,
            "max_correspondence_mm": r.fine.max_correspondence_mm,
        },
        "coarse_margin": r.margin,
        "candidates": r.candidates,
        "chosen": r.chosen,
        "points": {"input": r.points_in, "head": r.points_head, "table_removed": r.table_removed},
        "timings_s": r.timings_s,
        "units": "mm",
    });
    if let (Some(o), Some(extra)) = (v.as_object_mut(), extra.as_object()) {
        o.extend(extra.clone());
    }
    v
}
