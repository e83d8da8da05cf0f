//! Outlier removal: radius (too few neighbours within r) and statistical (mean distance to
//! the k nearest neighbours beyond mean + ratio · sd of all such means).

use rayon::prelude::*;

use super::{KdTree, PointCloud};
use crate::{Error, Result};

/// Indices of points with at least `min_neighbors` other points within `radius_mm`.
pub fn radius_inliers(
    cloud: &PointCloud,
    radius_mm: f64,
    min_neighbors: usize,
) -> Result<Vec<usize>> {
    if !(radius_mm.is_finite() && radius_mm > 0.0) {
        return Err(Error::param(
            "radius_mm",
            radius_mm,
            "must be a positive length",
        ));
    }
    crate::limits::check_count(
        "min_neighbors",
        min_neighbors,
        0,
        crate::limits::MAX_NEIGHBOURS,
    )?;
    cloud.require_points("cloud", 1)?;
    let tree = KdTree::new(&cloud.points)?;
    // counted up to what decides (the point itself and `min_neighbors` more), so a radius
    // that holds the whole cloud costs no more than a small one
    let keep: Vec<bool> = cloud
        .points
        .par_iter()
        .map(|p| tree.count_within(p, radius_mm, min_neighbors + 1) > min_neighbors)
        .collect();
    Ok(indices(&keep))
}

/// Indices of points whose mean distance to their `k` nearest neighbours is at most
/// `mean + std_ratio · sd` over the cloud (PCL's StatisticalOutlierRemoval).
pub fn statistical_inliers(cloud: &PointCloud, k: usize, std_ratio: f64) -> Result<Vec<usize>> {
    crate::limits::check_count("k", k, 1, crate::limits::MAX_NEIGHBOURS)?;
    if !std_ratio.is_finite() {
        return Err(Error::param("std_ratio", std_ratio, "must be finite"));
    }
    cloud.require_points("cloud", k + 1)?;
    let tree = KdTree::new(&cloud.points)?;
    let mean_d: Vec<f64> = cloud
        .points
        .par_iter()
        .map(|p| {
            let nn = tree.knn(p, k + 1);
            nn.iter().skip(1).map(|n| n.1).sum::<f64>() / k as f64
        })
        .collect();
    let n = mean_d.len() as f64;
    let mu = mean_d.iter().sum::<f64>() / n;
    let sd = (mean_d.iter().map(|d| (d - mu).powi(2)).sum::<f64>() / n).sqrt();
    let limit = mu + std_ratio * sd;
    let keep: Vec<bool> = mean_d.iter().map(|&d| d <= limit).collect();
    Ok(indices(&keep))
}

fn indices(keep: &[bool]) -> Vec<usize> {
    keep.iter()
        .enumerate()
        .filter_map(|(i, &k)| k.then_some(i))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point3;

    fn grid_with_outliers() -> PointCloud {
        let mut pts: Vec<Point3> = (0..400)
            .map(|i| Point3::new((i % 20) as f64, (i / 20) as f64, 0.0))
            .collect();
        pts.push(Point3::new(100.0, 100.0, 100.0));
        pts.push(Point3::new(-50.0, 10.0, 30.0));
        PointCloud::from_points(pts)
    }

    #[test]
    fn radius_removes_isolated_points() {
        let keep = radius_inliers(&grid_with_outliers(), 1.5, 3).unwrap();
        assert_eq!(keep.len(), 400);
        assert!(keep.iter().all(|&i| i < 400));
    }

    #[test]
    fn statistical_removes_far_points() {
        let keep = statistical_inliers(&grid_with_outliers(), 8, 2.0).unwrap();
        assert!(!keep.contains(&400) && !keep.contains(&401));
        assert!(keep.len() >= 390);
        assert!(statistical_inliers(&PointCloud::default(), 8, 2.0).is_err());
    }
}
