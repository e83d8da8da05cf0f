//! Nearest-neighbour search over a fixed point set (kiddo's immutable KD-tree).
//!
//! Distances returned are Euclidean (mm), not squared. Queries bounded by a radius stop
//! descending once no closer point can exist, which keeps outlier queries cheap.

use std::num::NonZeroUsize;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use crate::geometry::Point3;
use crate::{Error, Result};

/// A KD-tree over a point set; indices refer to the slice it was built from.
pub struct KdTree {
    tree: ImmutableKdTree<f64, u32, 3, 32>,
    len: usize,
}

impl KdTree {
    /// Builds the tree; errors on an empty or non-finite set, or more than `u32::MAX` points.
    pub fn new(points: &[Point3]) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::invalid("KD-tree points", "the point set is empty"));
        }
        if points.len() > u32::MAX as usize {
            return Err(Error::invalid("KD-tree points", "more than 2³² points"));
        }
        if let Some(i) = points
            .iter()
            .position(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid(
                "KD-tree points",
                format!("point {i} is not finite"),
            ));
        }
        let raw: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        Ok(KdTree {
            tree: ImmutableKdTree::new_from_slice(&raw),
            len: points.len(),
        })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: an empty tree cannot be built.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Nearest point: `(index, distance)`.
    pub fn nearest(&self, p: &Point3) -> (usize, f64) {
        let n = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
        (n.item as usize, n.distance.sqrt())
    }

    /// Nearest point no farther than `max_dist`.
    pub fn nearest_within(&self, p: &Point3, max_dist: f64) -> Option<(usize, f64)> {
        self.tree
            .nearest_n_within::<SquaredEuclidean>(
                &[p.x, p.y, p.z],
                max_dist * max_dist,
                NonZeroUsize::MIN,
                false,
            )
            .first()
            .map(|n| (n.item as usize, n.distance.sqrt()))
    }

    /// The `k` nearest points, closest first (fewer when the set is smaller).
    pub fn knn(&self, p: &Point3, k: usize) -> Vec<(usize, f64)> {
        let Some(k) = NonZeroUsize::new(k) else {
            return Vec::new();
        };
        self.tree
            .nearest_n::<SquaredEuclidean>(&[p.x, p.y, p.z], k)
            .into_iter()
            .map(|n| (n.item as usize, n.distance.sqrt()))
            .collect()
    }

    /// Indices of the `k` nearest points, in no guaranteed order (no distances computed).
    pub fn knn_indices(&self, p: &Point3, k: usize) -> impl Iterator<Item = usize> {
        let found = match NonZeroUsize::new(k) {
            Some(k) => self.tree.nearest_n::<SquaredEuclidean>(&[p.x, p.y, p.z], k),
            None => Vec::new(),
        };
        found.into_iter().map(|n| n.item as usize)
    }

    /// How many points lie within `radius`, counted up to `cap` (the search stops there).
    pub fn count_within(&self, p: &Point3, radius: f64, cap: usize) -> usize {
        let Some(cap) = NonZeroUsize::new(cap) else {
            return 0;
        };
        self.tree
            .nearest_n_within::<SquaredEuclidean>(&[p.x, p.y, p.z], radius * radius, cap, false)
            .len()
    }

    /// All points within `radius`, in no particular order.
    pub fn within(&self, p: &Point3, radius: f64) -> Vec<(usize, f64)> {
        self.tree
            .within_unsorted::<SquaredEuclidean>(&[p.x, p.y, p.z], radius * radius)
            .into_iter()
            .map(|n| (n.item as usize, n.distance.sqrt()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let pts: Vec<Point3> = (0..2000)
            .map(|_| {
                Point3::new(
                    rng.random_range(-50.0..50.0),
                    rng.random_range(-50.0..50.0),
                    rng.random_range(-5.0..5.0),
                )
            })
            .collect();
        let tree = KdTree::new(&pts).unwrap();
        for _ in 0..50 {
            let q = Point3::new(
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
                0.0,
            );
            let mut d: Vec<(usize, f64)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm()))
                .collect();
            d.sort_by(|a, b| a.1.total_cmp(&b.1));
            assert_eq!(tree.nearest(&q).0, d[0].0);
            let knn = tree.knn(&q, 5);
            assert!(knn.iter().zip(&d).all(|(a, b)| (a.1 - b.1).abs() < 1e-9));
            let r = d[10].1 + 1e-9;
            assert_eq!(tree.within(&q, r).len(), 11);
            assert_eq!(tree.nearest_within(&q, d[0].1 * 0.5), None);
            assert_eq!(tree.nearest_within(&q, d[0].1 + 1e-9).unwrap().0, d[0].0);
        }
    }

    #[test]
    fn duplicates_and_bad_input() {
        let pts = vec![Point3::new(1.0, 1.0, 1.0); 500];
        let tree = KdTree::new(&pts).unwrap();
        assert_eq!(tree.within(&Point3::new(1.0, 1.0, 1.0), 0.1).len(), 500);
        assert!(KdTree::new(&[]).is_err());
        assert!(KdTree::new(&[Point3::new(f64::NAN, 0.0, 0.0)]).is_err());
    }
}
