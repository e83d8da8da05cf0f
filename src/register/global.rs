//! Mark-free global registration: FPFH features matched across the clouds, then RANSAC over
//! triplets of matches with cheap correspondence checkers (edge-length similarity, then the
//! triplet's own fit) before the full inlier count (as Open3D's feature-matching RANSAC).
//! Hypotheses are drawn from a seeded generator in fixed batches and scored in parallel, so the
//! result depends on the seed only.

use std::num::NonZeroUsize;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::fpfh::{fpfh, DIM};
use crate::cloud::PointCloud;
use crate::geometry::{point_pair_registration, Iso3, Point3};
use crate::{Error, Result};

/// Parameters of the global search; lengths scale with the leaf size the clouds were
/// downsampled to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GlobalParams {
    /// Leaf size the inputs were downsampled to (mm).
    pub voxel_mm: f64,
    /// FPFH radius as a multiple of the leaf size.
    pub feature_radius_factor: f64,
    /// A match is an inlier when the hypothesis maps it within this many leaves.
    pub inlier_factor: f64,
    /// Ratio two triplet edges must keep (0.9: within 10 %).
    pub edge_similarity: f64,
    pub max_iterations: usize,
    pub confidence: f64,
    pub seed: u64,
}

impl Default for GlobalParams {
    fn default() -> Self {
        GlobalParams {
            voxel_mm: 3.0,
            feature_radius_factor: 5.0,
            inlier_factor: 1.5,
            edge_similarity: 0.9,
            max_iterations: 100_000,
            confidence: 0.999,
            seed: 0,
        }
    }
}

/// The best hypothesis found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GlobalResult {
    #[serde(
        rename = "T_target_source",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub target_from_source: Iso3,
    /// Feature matches consistent with the transform, and all matches tried.
    pub inliers: usize,
    pub matches: usize,
    pub iterations: usize,
}

/// Registers `source` to `target` (both downsampled to `voxel_mm`, with normals) without an
/// initial guess.
pub fn global_registration(
    source: &PointCloud,
    target: &PointCloud,
    p: &GlobalParams,
) -> Result<GlobalResult> {
    let m = FeatureMatches::new(source, target, p)?;
    m.ransac(p)
}

/// FPFH matches between two clouds, computed once and searched with several seeds.
pub struct FeatureMatches {
    src: Vec<Point3>,
    tgt: Vec<Point3>,
}

impl FeatureMatches {
    /// Features of both clouds (downsampled to `p.voxel_mm`, with normals) and their matches.
    pub fn new(source: &PointCloud, target: &PointCloud, p: &GlobalParams) -> Result<Self> {
        let r = p.voxel_mm * p.feature_radius_factor;
        let fs = fpfh(source, r)?;
        let ft = fpfh(target, r)?;
        let matches = feature_matches(&fs, &ft);
        Ok(FeatureMatches {
            src: matches.iter().map(|&(i, _)| source.points[i]).collect(),
            tgt: matches.iter().map(|&(_, j)| target.points[j]).collect(),
        })
    }

    /// RANSAC over the matches with `p.seed`.
    pub fn ransac(&self, p: &GlobalParams) -> Result<GlobalResult> {
        let (src, tgt) = (&self.src, &self.tgt);
        ransac_matches(src, tgt, p)
    }
}

/// Seeded triplet RANSAC over point matches `src[i] ↔ tgt[i]`, refit on the inliers.
pub(crate) fn ransac_matches(
    src: &[Point3],
    tgt: &[Point3],
    p: &GlobalParams,
) -> Result<GlobalResult> {
    let matches = src.len();
    if matches < 3 {
        return Err(Error::Numerical {
            what: "global registration",
            message: format!("only {matches} feature matches"),
        });
    }
    let inlier_mm = p.inlier_factor * p.voxel_mm;
    let count = |t: &Iso3| {
        src.iter()
            .zip(tgt)
            .filter(|(s, q)| (t * *s - *q).norm() <= inlier_mm)
            .count()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let n = matches;
    let mut best: Option<(usize, Iso3)> = None;
    let mut done = 0;
    let mut needed = p.max_iterations;
    const BATCH: usize = 1024;
    while done < needed.min(p.max_iterations) {
        let batch: Vec<[usize; 3]> = (0..BATCH)
            .map(|_| {
                let a = rng.random_range(0..n);
                let mut b = rng.random_range(0..n);
                while b == a {
                    b = rng.random_range(0..n);
                }
                let mut c = rng.random_range(0..n);
                while c == a || c == b {
                    c = rng.random_range(0..n);
                }
                [a, b, c]
            })
            .collect();
        done += BATCH;
        let found = batch
            .par_iter()
            .enumerate()
            .filter_map(|(k, idx)| {
                // checker 1: rigid motions keep edge lengths
                for (x, y) in [(0, 1), (1, 2), (0, 2)] {
                    let ds = (src[idx[x]] - src[idx[y]]).norm();
                    let dt = (tgt[idx[x]] - tgt[idx[y]]).norm();
                    if ds.min(dt) < p.edge_similarity * ds.max(dt) {
                        return None;
                    }
                }
                let a: Vec<Point3> = idx.iter().map(|&i| tgt[i]).collect();
                let b: Vec<Point3> = idx.iter().map(|&i| src[i]).collect();
                let fit = point_pair_registration(&a, &b, false).ok()?;
                // checker 2: the triplet itself must fit
                if fit.residuals_mm.iter().any(|&r| r > inlier_mm) {
                    return None;
                }
                Some((count(&fit.a_from_b), k, fit.a_from_b))
            })
            .max_by(|x, y| x.0.cmp(&y.0).then(y.1.cmp(&x.1)));
        if let Some((c, _, t)) = found {
            if best.as_ref().is_none_or(|(bc, _)| c > *bc) {
                best = Some((c, t));
                let w = c as f64 / n as f64;
                let denom = (1.0 - w.powi(3)).ln();
                if denom < 0.0 {
                    needed = (((1.0 - p.confidence).ln() / denom).ceil() as usize).max(BATCH);
                }
            }
        }
    }
    let Some((_, t)) = best else {
        return Err(Error::Numerical {
            what: "global registration",
            message: "no hypothesis passed the checkers".into(),
        });
    };
    // refit on all inliers
    let (a, b): (Vec<Point3>, Vec<Point3>) = src
        .iter()
        .zip(tgt)
        .filter(|(s, q)| (t * *s - *q).norm() <= inlier_mm)
        .map(|(s, q)| (*q, *s))
        .unzip();
    let t = point_pair_registration(&a, &b, false)
        .map(|f| f.a_from_b)
        .unwrap_or(t);
    Ok(GlobalResult {
        inliers: count(&t),
        target_from_source: t,
        matches: n,
        iterations: done,
    })
}

/// Nearest target feature of every source feature, keeping mutual nearest pairs when there are
/// enough of them (they are far cleaner), all pairs otherwise.
fn feature_matches(fs: &[[f32; DIM]], ft: &[[f32; DIM]]) -> Vec<(usize, usize)> {
    let tt: ImmutableKdTree<f32, u32, DIM, 32> = ImmutableKdTree::new_from_slice(ft);
    let ts: ImmutableKdTree<f32, u32, DIM, 32> = ImmutableKdTree::new_from_slice(fs);
    let one = NonZeroUsize::MIN;
    let fwd: Vec<usize> = fs
        .par_iter()
        .map(|f| tt.nearest_n::<SquaredEuclidean>(f, one)[0].item as usize)
        .collect();
    let bwd: Vec<usize> = ft
        .par_iter()
        .map(|f| ts.nearest_n::<SquaredEuclidean>(f, one)[0].item as usize)
        .collect();
    let mutual: Vec<(usize, usize)> = fwd
        .iter()
        .enumerate()
        .filter(|&(i, &j)| bwd[j] == i)
        .map(|(i, &j)| (i, j))
        .collect();
    if mutual.len() >= 30 {
        mutual
    } else {
        fwd.into_iter().enumerate().collect()
    }
}
