//! The surface part of `camreg register`: clean the intra-operative cloud (table plane, largest
//! cluster), find a coarse pose without a guess (FPFH + RANSAC over several seeds, each refined
//! by ICP), then fine point-to-plane ICP against the CT skin mesh. Every candidate is scored;
//! two that differ by more than a few degrees yet fit alike make the result ambiguous.

use std::time::Instant;

use serde::Serialize;

use super::global::{FeatureMatches, GlobalParams};
use super::{icp, IcpParams, MeshTarget, Registration};
use crate::cloud::cluster::euclidean_clusters;
use crate::cloud::downsample::leaf_centroids;
use crate::cloud::normals::{estimate_normals, Orientation};
use crate::cloud::ransac::{ransac, Plane, RansacParams};
use crate::cloud::PointCloud;
use crate::geometry::Iso3;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Parameters of the whole surface registration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PipelineParams {
    /// RANSAC distance for the table plane (mm); the plane is removed when it holds at least
    /// `table_min_share` of the cloud.
    pub table_threshold_mm: f64,
    pub table_min_share: f64,
    /// Euclidean cluster tolerance for keeping the head (mm).
    pub cluster_tolerance_mm: f64,
    pub global: GlobalParams,
    /// Independent global searches (seeds `seed, seed + 1, …`), each refined by ICP.
    pub global_starts: usize,
    /// Leaf size of the cloud used for fine ICP (mm).
    pub fine_voxel_mm: f64,
    pub fine: IcpParams,
    /// Candidates further apart than this (degrees) with RMSE within `ambiguity_rmse_ratio`
    /// of the best make the result ambiguous.
    pub ambiguity_deg: f64,
    pub ambiguity_rmse_ratio: f64,
    pub seed: u64,
}

impl Default for PipelineParams {
    fn default() -> Self {
        PipelineParams {
            table_threshold_mm: 2.0,
            table_min_share: 0.05,
            cluster_tolerance_mm: 4.0,
            global: GlobalParams::default(),
            global_starts: 3,
            fine_voxel_mm: 1.0,
            fine: IcpParams {
                max_correspondence_mm: 5.0,
                ..Default::default()
            },
            ambiguity_deg: 5.0,
            ambiguity_rmse_ratio: 1.1,
            seed: 0,
        }
    }
}

/// A coarse candidate after its ICP refinement.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub seed: u64,
    pub feature_inliers: usize,
    pub feature_matches: usize,
    #[serde(
        rename = "T_ct_base_coarse",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub coarse: Iso3,
    pub refined: Registration,
}

/// The result: `T_ct_base` with its quality and how it was found.
#[derive(Debug, Clone, Serialize)]
pub struct HeadRegistration {
    #[serde(rename = "T_ct_base", serialize_with = "crate::io::json::ser_iso")]
    pub ct_from_base: Iso3,
    pub fine: Registration,
    pub candidates: Vec<Candidate>,
    pub chosen: usize,
    pub ambiguous: bool,
    pub verdict: String,
    /// Surface registration error of the head points (seed `002` eq. 4), mm.
    pub sre_mm: f64,
    pub points_in: usize,
    pub points_head: usize,
    pub table_removed: usize,
    pub timings_s: Vec<(String, f64)>,
}

/// Registers the CT skin `ct_skin` (CT frame) to the intra-operative `cloud` (base frame).
pub fn register_head(
    cloud: &PointCloud,
    ct_skin: &TriangleMesh,
    p: &PipelineParams,
) -> Result<HeadRegistration> {
    cloud.require_points("intra-operative cloud", 100)?;
    ct_skin.validate("CT skin mesh")?;
    let mut timings = Vec::new();
    let t = Instant::now();
    // 1. table plane, then the largest cluster
    let mut head = cloud.clone();
    let mut table_removed = 0;
    if let Ok(plane) = ransac::<Plane>(
        &head.points,
        &RansacParams {
            threshold_mm: p.table_threshold_mm,
            iterations: 500,
            seed: p.seed,
        },
    ) {
        if plane.inliers.len() as f64 >= p.table_min_share * head.len() as f64 {
            let mut keep = vec![true; head.len()];
            plane.inliers.iter().for_each(|&i| keep[i] = false);
            table_removed = plane.inliers.len();
            head = head.filter(&keep);
        }
    }
    let coarse_cloud = leaf_centroids(&head, p.global.voxel_mm)?;
    let clusters = euclidean_clusters(
        &coarse_cloud.points,
        p.cluster_tolerance_mm.max(1.5 * p.global.voxel_mm),
        10,
        usize::MAX,
    )?;
    let Some(largest) = clusters.first() else {
        return Err(Error::invalid(
            "intra-operative cloud",
            "nothing left after removing the table: no head in view",
        ));
    };
    let coarse_src = with_normals(coarse_cloud.select(largest))?;
    // the fine cloud: points of the head cluster's neighbourhood
    let fine_all = leaf_centroids(&head, p.fine_voxel_mm)?;
    let tree = crate::cloud::KdTree::new(&coarse_src.points)?;
    let keep: Vec<bool> = fine_all
        .points
        .iter()
        .map(|q| tree.nearest_within(q, 2.0 * p.global.voxel_mm).is_some())
        .collect();
    let fine_src = fine_all.filter(&keep);
    timings.push(("clean".to_string(), t.elapsed().as_secs_f64()));

    // 2. coarse: global search from several seeds, each refined by ICP against the mesh
    let t = Instant::now();
    let target_mesh = MeshTarget::new(ct_skin)?;
    // the CT side: about two samples per leaf, one centroid per leaf, face normals averaged
    let samples = (2.0 * ct_skin.area() / (p.global.voxel_mm * p.global.voxel_mm)) as usize + 100;
    let ct_cloud = with_normals(leaf_centroids(
        &ct_skin.sample_surface(samples, p.seed)?,
        p.global.voxel_mm,
    )?)?;
    let features = FeatureMatches::new(&coarse_src, &ct_cloud, &p.global)?;
    let wide = IcpParams {
        max_correspondence_mm: 4.0 * p.global.voxel_mm,
        ..p.fine
    };
    // each seed's hypothesis, refined on the coarse cloud; equal refinements are kept once
    let mut coarse: Vec<(u64, super::global::GlobalResult, Registration)> = Vec::new();
    for k in 0..p.global_starts.max(1) {
        let seed = p.seed + k as u64;
        let Ok(g) = features.ransac(&GlobalParams { seed, ..p.global }) else {
            continue;
        };
        let Ok(r1) = icp(
            &coarse_src.points,
            &target_mesh,
            &g.target_from_source,
            &wide,
        ) else {
            continue;
        };
        let same = coarse.iter().any(|(_, _, r)| {
            crate::metrics::max_displacement(
                &r.target_from_source,
                &r1.target_from_source,
                &coarse_src.points,
            ) < p.global.voxel_mm
        });
        if !same {
            coarse.push((seed, g, r1));
        }
    }
    let mut candidates = Vec::new();
    for (seed, g, r1) in coarse {
        let Ok(refined) = icp(
            &fine_src.points,
            &target_mesh,
            &r1.target_from_source,
            &p.fine,
        ) else {
            continue;
        };
        candidates.push(Candidate {
            seed,
            feature_inliers: g.inliers,
            feature_matches: g.matches,
            coarse: g.target_from_source,
            refined,
        });
    }
    timings.push(("coarse".to_string(), t.elapsed().as_secs_f64()));
    if candidates.is_empty() {
        return Err(Error::Numerical {
            what: "registration",
            message: "no coarse candidate could be refined: does the cloud show the head?".into(),
        });
    }
    // 3. choose: most overlap, then lowest RMSE; flag near-equal candidates far apart
    let score = |c: &Candidate| (c.refined.fitness, -c.refined.inlier_rmse_mm);
    let chosen = (0..candidates.len())
        .max_by(|&a, &b| {
            score(&candidates[a])
                .partial_cmp(&score(&candidates[b]))
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(b.cmp(&a))
        })
        .expect("non-empty");
    let best = &candidates[chosen];
    let ambiguous = candidates.iter().any(|c| {
        let apart = (c
            .refined
            .target_from_source
            .rotation
            .angle_to(&best.refined.target_from_source.rotation))
        .to_degrees()
            > p.ambiguity_deg;
        apart
            && c.refined.fitness >= best.refined.fitness - 0.02
            && c.refined.inlier_rmse_mm <= best.refined.inlier_rmse_mm * p.ambiguity_rmse_ratio
    });
    let fine = best.refined.clone();
    let verdict = if ambiguous {
        "ambiguous".to_string()
    } else {
        fine.verdict.to_string()
    };
    let sre_mm = crate::metrics::sre(
        &fine_src.points,
        target_mesh.bvh(),
        &fine.target_from_source,
        fine.max_correspondence_mm,
    )?;
    Ok(HeadRegistration {
        sre_mm,
        ct_from_base: fine.target_from_source,
        fine,
        chosen,
        ambiguous,
        verdict,
        points_in: cloud.len(),
        points_head: fine_src.len(),
        table_removed,
        candidates,
        timings_s: timings,
    })
}

/// Keeps normals a cloud has (averaged by downsampling); estimates them otherwise.
fn with_normals(mut c: PointCloud) -> Result<PointCloud> {
    if c.normals.is_none() {
        c.normals = Some(estimate_normals(&c, 20, Orientation::Outward)?);
    }
    Ok(c)
}
