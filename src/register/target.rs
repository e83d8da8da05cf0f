//! What ICP registers against: a target prepared once (KD-tree or BVH) and reused across calls.

use crate::cloud::{KdTree, PointCloud};
use crate::geometry::{Point3, Vector3};
use crate::mesh::{Bvh, TriangleMesh};
use crate::Result;

/// A closest point on the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Index of the target element (point or face) that holds `point`.
    pub index: usize,
    pub point: Point3,
    /// Unit surface normal at `point`, when the target has normals.
    pub normal: Option<Vector3>,
    pub distance: f64,
}

/// A nearest-neighbour source for ICP. Queries are bounded by `max_dist` so points without a
/// partner (outliers, clutter, parts the target lacks) cost little.
pub trait Target: Sync {
    /// Closest target point to `p` within `max_dist`. `hint` is the index of an element that was
    /// close before (the last iteration's partner): its distance bounds the search, which makes
    /// queries after the first iterations cheap. The answer does not depend on the hint.
    fn closest(&self, p: &Point3, max_dist: f64, hint: Option<usize>) -> Option<Correspondence>;
    /// True when every correspondence carries a normal (needed for point-to-plane).
    fn has_normals(&self) -> bool;
    /// Short description for reports ("mesh, 4062 triangles").
    fn describe(&self) -> String;
}

/// Closest partners of `T · sᵢ` for every source point, in parallel, each query bounded by its
/// own hint when it has one (`hints`, see [`Target::closest`]).
pub fn closest_all(
    target: &dyn Target,
    source: &[Point3],
    target_from_source: &crate::geometry::Iso3,
    max_dist: f64,
    hints: Option<&[u32]>,
) -> Vec<Option<Correspondence>> {
    use rayon::prelude::*;
    source
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let hint = hints.and_then(|h| super::icp::hint(h[i]));
            target.closest(&(target_from_source * s), max_dist, hint)
        })
        .collect()
}

/// A point-cloud target (optionally with normals), indexed by a KD-tree.
pub struct CloudTarget {
    points: Vec<Point3>,
    normals: Option<Vec<Vector3>>,
    tree: KdTree,
}

impl CloudTarget {
    /// Indexes a cloud; errors when it is empty or invalid.
    pub fn new(cloud: &PointCloud) -> Result<Self> {
        cloud.require_points("target cloud", 1)?;
        Ok(CloudTarget {
            tree: KdTree::new(&cloud.points)?,
            points: cloud.points.clone(),
            normals: cloud.normals.clone(),
        })
    }
}

impl Target for CloudTarget {
    fn closest(&self, p: &Point3, max_dist: f64, hint: Option<usize>) -> Option<Correspondence> {
        // the hinted point bounds the search; widen by a hair so rounding cannot lose it
        let hinted = hint
            .and_then(|h| self.points.get(h).map(|q| (h, (q - p).norm())))
            .filter(|&(_, d)| d <= max_dist);
        let bound = hinted.map_or(max_dist, |(_, d)| (d * (1.0 + 1e-9) + 1e-12).min(max_dist));
        let (i, d) = self.tree.nearest_within(p, bound).or(hinted)?;
        Some(Correspondence {
            index: i,
            point: self.points[i],
            normal: self.normals.as_ref().map(|n| n[i]),
            distance: d,
        })
    }
    fn has_normals(&self) -> bool {
        self.normals.is_some()
    }
    fn describe(&self) -> String {
        format!(
            "cloud, {} points{}",
            self.points.len(),
            if self.normals.is_some() {
                " with normals"
            } else {
                ""
            }
        )
    }
}

/// A triangle-mesh target: exact closest points on triangles, face normals.
pub struct MeshTarget {
    bvh: Bvh,
}

impl MeshTarget {
    /// Builds the BVH; errors on a mesh without triangles or with bad indices.
    pub fn new(mesh: &TriangleMesh) -> Result<Self> {
        Ok(MeshTarget {
            bvh: Bvh::new(mesh)?,
        })
    }
}

impl MeshTarget {
    /// The hierarchy, for other queries on the same surface (SRE, distances).
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }
}

impl Target for MeshTarget {
    fn closest(&self, p: &Point3, max_dist: f64, hint: Option<usize>) -> Option<Correspondence> {
        let hit = self.bvh.closest_with_hint(p, max_dist, hint)?;
        Some(Correspondence {
            index: hit.face,
            point: hit.point,
            normal: Some(hit.normal),
            distance: hit.distance,
        })
    }
    fn has_normals(&self) -> bool {
        true
    }
    fn describe(&self) -> String {
        format!("mesh, {} triangles", self.bvh.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::uv_sphere;
    use rand::{Rng, SeedableRng};

    /// A hint only speeds the search up: any hint, good or bad, gives the same answer.
    #[test]
    fn hints_do_not_change_answers() {
        let mesh = uv_sphere(Point3::origin(), 60.0, 20, 40);
        let cloud = mesh.sample_surface(5000, 1).unwrap();
        let targets: [Box<dyn Target>; 2] = [
            Box::new(CloudTarget::new(&cloud).unwrap()),
            Box::new(MeshTarget::new(&mesh).unwrap()),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for t in &targets {
            for _ in 0..500 {
                let p = Point3::new(
                    rng.random_range(-70.0..70.0),
                    rng.random_range(-70.0..70.0),
                    rng.random_range(-70.0..70.0),
                );
                let plain = t.closest(&p, 8.0, None);
                let hint = Some(rng.random_range(0..mesh.faces.len().min(cloud.len())));
                let hinted = t.closest(&p, 8.0, hint);
                assert_eq!(
                    plain.map(|c| c.distance),
                    hinted.map(|c| c.distance),
                    "{}",
                    t.describe()
                );
            }
        }
    }
}
