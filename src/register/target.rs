//! What ICP registers against: a target prepared once (KD-tree or BVH) and reused across calls.

use crate::cloud::{KdTree, PointCloud};
use crate::geometry::{Point3, Vector3};
use crate::mesh::{Bvh, TriangleMesh};
use crate::Result;

/// A closest point on the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    pub point: Point3,
    /// Unit surface normal at `point`, when the target has normals.
    pub normal: Option<Vector3>,
    pub distance: f64,
}

/// A nearest-neighbour source for ICP. Queries are bounded by `max_dist` so points without a
/// partner (outliers, clutter, parts the target lacks) cost little.
pub trait Target: Sync {
    /// Closest target point to `p` within `max_dist`.
    fn closest(&self, p: &Point3, max_dist: f64) -> Option<Correspondence>;
    /// True when every correspondence carries a normal (needed for point-to-plane).
    fn has_normals(&self) -> bool;
    /// Short description for reports ("mesh, 4062 triangles").
    fn describe(&self) -> String;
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
    fn closest(&self, p: &Point3, max_dist: f64) -> Option<Correspondence> {
        let (i, d) = self.tree.nearest_within(p, max_dist)?;
        Some(Correspondence {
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

impl Target for MeshTarget {
    fn closest(&self, p: &Point3, max_dist: f64) -> Option<Correspondence> {
        let hit = self.bvh.closest(p, max_dist)?;
        Some(Correspondence {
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
