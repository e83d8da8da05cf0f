//! Leaf-centroid downsampling on a fixed leaf size (seed `004`): space is cut into cubic
//! leaves, and every occupied leaf keeps exactly one point, the centroid of its points, so
//! sparse regions survive. Colours, normals and scalars are averaged; labels take the
//! most frequent value.

use rayon::prelude::*;

use super::PointCloud;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// Downsamples to one centroid per occupied `leaf_mm` cube. Output order follows the leaves'
/// grid keys, so it is deterministic and independent of thread count.
pub fn leaf_centroids(cloud: &PointCloud, leaf_mm: f64) -> Result<PointCloud> {
    leaf_centroids_counted(cloud, leaf_mm).map(|(c, _)| c)
}

fn check_leaf(leaf_mm: f64) -> Result<()> {
    if leaf_mm.is_finite() && leaf_mm > 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            "leaf_mm",
            leaf_mm,
            "must be a positive length",
        ))
    }
}

/// The leaf grid of points within `lo..hi`: anchored at `lo`, 21 bits per axis packed in a u64
/// key (the streamed RGB-D fusion keys its leaves the same way).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LeafGrid {
    lo: Point3,
    inv: f64,
}

impl LeafGrid {
    pub(crate) fn new(lo: Point3, hi: Point3, leaf_mm: f64) -> Result<Self> {
        check_leaf(leaf_mm)?;
        let inv = 1.0 / leaf_mm;
        if ((hi - lo) * inv).max() >= (1u64 << 21) as f64 {
            return Err(Error::param(
                "leaf_mm",
                leaf_mm,
                format!(
                    "too small for a cloud {:.1} mm across (over 2²¹ leaves per axis)",
                    (hi - lo).max()
                ),
            ));
        }
        Ok(LeafGrid { lo, inv })
    }

    pub(crate) fn key(&self, p: &Point3) -> u64 {
        let c = (p - self.lo) * self.inv;
        ((c.x as u64) << 42) | ((c.y as u64) << 21) | (c.z as u64)
    }
}

/// [`leaf_centroids`], with the number of input points behind each output point (its support).
pub fn leaf_centroids_counted(
    cloud: &PointCloud,
    leaf_mm: f64,
) -> Result<(PointCloud, Vec<usize>)> {
    check_leaf(leaf_mm)?;
    cloud.validate("cloud")?;
    let Some((lo, hi)) = cloud.bounds() else {
        return Ok((cloud.clone(), Vec::new()));
    };
    let grid = LeafGrid::new(lo, hi, leaf_mm)?;
    let key = |p: &Point3| grid.key(p);
    let mut order: Vec<(u64, u32)> = cloud
        .points
        .par_iter()
        .enumerate()
        .map(|(i, p)| (key(p), i as u32))
        .collect();
    order.par_sort_unstable();
    let mut groups: Vec<&[(u64, u32)]> = Vec::new();
    let mut start = 0;
    for i in 1..=order.len() {
        if i == order.len() || order[i].0 != order[start].0 {
            groups.push(&order[start..i]);
            start = i;
        }
    }
    let mean_point = |g: &[(u64, u32)]| {
        let s = g.iter().fold(Vector3::zeros(), |a, &(_, i)| {
            a + cloud.points[i as usize].coords
        });
        Point3::from(s / g.len() as f64)
    };
    let points = groups.par_iter().map(|g| mean_point(g)).collect();
    let normals = cloud.normals.as_ref().map(|ns| {
        groups
            .par_iter()
            .map(|g| {
                let s = g
                    .iter()
                    .fold(Vector3::zeros(), |a, &(_, i)| a + ns[i as usize]);
                s.try_normalize(1e-12)
                    .unwrap_or_else(|| ns[g[0].1 as usize])
            })
            .collect()
    });
    let colors = cloud.colors.as_ref().map(|cs| {
        groups
            .par_iter()
            .map(|g| {
                let mut s = [0u32; 3];
                for &(_, i) in g.iter() {
                    for k in 0..3 {
                        s[k] += cs[i as usize][k] as u32;
                    }
                }
                let n = g.len() as u32;
                s.map(|v| ((v + n / 2) / n) as u8)
            })
            .collect()
    });
    let labels = cloud.labels.as_ref().map(|ls| {
        groups
            .iter()
            .map(|g| {
                let mut vals: Vec<i32> = g.iter().map(|&(_, i)| ls[i as usize]).collect();
                vals.sort_unstable();
                // most frequent label; ties go to the smallest
                let mut best = (vals[0], 0usize);
                let mut run = (vals[0], 0usize);
                for v in vals {
                    run = if v == run.0 { (v, run.1 + 1) } else { (v, 1) };
                    if run.1 > best.1 {
                        best = run;
                    }
                }
                best.0
            })
            .collect()
    });
    let scalars = cloud
        .scalars
        .iter()
        .map(|(name, vs)| {
            let avg = groups
                .iter()
                .map(|g| g.iter().map(|&(_, i)| vs[i as usize]).sum::<f64>() / g.len() as f64)
                .collect();
            (name.clone(), avg)
        })
        .collect();
    let support = groups.iter().map(|g| g.len()).collect();
    Ok((
        PointCloud {
            points,
            normals,
            colors,
            labels,
            scalars,
        },
        support,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_centroid_per_occupied_leaf() {
        // 4 points in one 1 mm leaf, one point alone far away: both leaves survive.
        let c = PointCloud {
            points: vec![
                Point3::new(0.1, 0.1, 0.1),
                Point3::new(0.3, 0.1, 0.1),
                Point3::new(0.1, 0.5, 0.1),
                Point3::new(0.3, 0.5, 0.9),
                Point3::new(50.2, 0.2, 0.2),
            ],
            colors: Some(vec![
                [0, 0, 0],
                [100, 0, 0],
                [0, 0, 0],
                [100, 0, 0],
                [9, 9, 9],
            ]),
            labels: Some(vec![1, 1, 0, 1, 2]),
            ..Default::default()
        };
        let d = leaf_centroids(&c, 1.0).unwrap();
        assert_eq!(d.len(), 2);
        assert!((d.points[0] - Point3::new(0.2, 0.3, 0.3)).norm() < 1e-12);
        assert_eq!(d.colors.as_ref().unwrap()[0], [50, 0, 0]);
        assert_eq!(d.labels.as_ref().unwrap(), &vec![1, 2]);
        assert_eq!(d.points[1], Point3::new(50.2, 0.2, 0.2));
        assert!(leaf_centroids(&c, 0.0).is_err());
        assert!(leaf_centroids(&c, 1e-9).is_err());
    }

    #[test]
    fn grid_count_matches_occupied_leaves() {
        let pts: Vec<Point3> = (0..1000)
            .map(|i| {
                Point3::new(
                    (i % 10) as f64 * 0.5 + 0.1,
                    (i / 10 % 10) as f64 * 0.5 + 0.1,
                    (i / 100) as f64 * 0.5 + 0.1,
                )
            })
            .collect();
        let d = leaf_centroids(&PointCloud::from_points(pts), 1.0).unwrap();
        assert_eq!(d.len(), 125);
    }
}
