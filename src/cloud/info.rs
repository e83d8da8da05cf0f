//! Summary statistics of a cloud: counts, bounds, point spacing.

use rayon::prelude::*;
use serde::Serialize;

use super::{KdTree, PointCloud};
use crate::Result;

/// What `camreg cloud info` prints.
#[derive(Debug, Clone, Serialize)]
pub struct CloudInfo {
    pub points: usize,
    pub has_normals: bool,
    pub has_colors: bool,
    pub has_labels: bool,
    pub scalars: Vec<String>,
    /// Bounds (mm), `[min, max]` per axis.
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
    pub extent_mm: [f64; 3],
    pub centroid_mm: [f64; 3],
    /// Distance to the nearest other point (mm): median and mean.
    pub spacing_median_mm: f64,
    pub spacing_mean_mm: f64,
}

/// Computes [`CloudInfo`]; errors on an empty or invalid cloud.
pub fn info(cloud: &PointCloud) -> Result<CloudInfo> {
    cloud.require_points("cloud", 1)?;
    let (lo, hi) = crate::cloud::require_bounds(&cloud.points, "cloud")?;
    let n = cloud.len() as f64;
    let c = cloud
        .points
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
        / n;
    let (med, mean) = if cloud.len() > 1 {
        let tree = KdTree::new(&cloud.points)?;
        let mut d: Vec<f64> = cloud
            .points
            .par_iter()
            .map(|p| tree.knn(p, 2)[1].1)
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let mid = d.len() / 2;
        d.select_nth_unstable_by(mid, f64::total_cmp);
        (d[mid], mean)
    } else {
        (0.0, 0.0)
    };
    Ok(CloudInfo {
        points: cloud.len(),
        has_normals: cloud.normals.is_some(),
        has_colors: cloud.colors.is_some(),
        has_labels: cloud.labels.is_some(),
        scalars: cloud.scalars.iter().map(|(k, _)| k.clone()).collect(),
        min_mm: [lo.x, lo.y, lo.z],
        max_mm: [hi.x, hi.y, hi.z],
        extent_mm: [hi.x - lo.x, hi.y - lo.y, hi.z - lo.z],
        centroid_mm: [c.x, c.y, c.z],
        spacing_median_mm: med,
        spacing_mean_mm: mean,
    })
}
