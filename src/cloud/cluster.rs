//! Euclidean clustering: points closer than a tolerance are connected; clusters are the
//! connected components (breadth-first over radius queries).

use super::KdTree;
use crate::geometry::Point3;
use crate::{Error, Result};

/// Clusters of point indices, largest first, keeping those with `min_size..=max_size` points.
pub fn euclidean_clusters(
    points: &[Point3],
    tolerance_mm: f64,
    min_size: usize,
    max_size: usize,
) -> Result<Vec<Vec<usize>>> {
    if !(tolerance_mm.is_finite() && tolerance_mm > 0.0) {
        return Err(Error::param(
            "tolerance_mm",
            tolerance_mm,
            "must be a positive length",
        ));
    }
    super::check_points(points, "cloud", 1)?;
    let tree = KdTree::new(points)?;
    let mut label = vec![usize::MAX; points.len()];
    let mut clusters = Vec::new();
    for seed in 0..points.len() {
        if label[seed] != usize::MAX {
            continue;
        }
        let id = clusters.len();
        label[seed] = id;
        let mut members = vec![seed];
        let mut head = 0;
        while head < members.len() {
            let p = points[members[head]];
            head += 1;
            for (j, _) in tree.within(&p, tolerance_mm) {
                if label[j] == usize::MAX {
                    label[j] = id;
                    members.push(j);
                }
            }
        }
        members.sort_unstable();
        clusters.push(members);
    }
    clusters.retain(|c| c.len() >= min_size && c.len() <= max_size);
    // largest first; equal sizes by first index, so the order is deterministic
    clusters.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    Ok(clusters)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_two_blobs() {
        let mut pts: Vec<Point3> = (0..50)
            .map(|i| Point3::new(i as f64 * 0.5, 0.0, 0.0))
            .collect();
        pts.extend((0..20).map(|i| Point3::new(100.0 + i as f64 * 0.5, 0.0, 0.0)));
        pts.push(Point3::new(-50.0, 0.0, 0.0));
        let c = euclidean_clusters(&pts, 0.6, 2, usize::MAX).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].len(), 50);
        assert_eq!(c[1].len(), 20);
        assert!(euclidean_clusters(&pts, 0.0, 1, 10).is_err());
    }
}
