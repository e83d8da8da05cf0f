//! Normals from PCA over the k nearest neighbours (the eigenvector of the smallest
//! eigenvalue of the neighbourhood covariance), oriented consistently.

use nalgebra::{Matrix3, SymmetricEigen};
use rayon::prelude::*;

use super::{KdTree, PointCloud};
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// How to choose the sign of each normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Orientation {
    /// Leave the sign PCA gives (arbitrary).
    None,
    /// Point toward a viewpoint, e.g. the camera that saw the surface.
    TowardViewpoint(Point3),
    /// Point away from the centroid: outward for closed, roughly star-shaped surfaces (a head).
    Outward,
}

/// Estimates unit normals for every point from its `k` nearest neighbours (itself included).
pub fn estimate_normals(
    cloud: &PointCloud,
    k: usize,
    orientation: Orientation,
) -> Result<Vec<Vector3>> {
    if k < 3 {
        return Err(Error::param("k", k, "normals need at least 3 neighbours"));
    }
    cloud.require_points("cloud", 3)?;
    let tree = KdTree::new(&cloud.points)?;
    let centroid = Point3::from(
        cloud
            .points
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / cloud.len() as f64,
    );
    let normals = cloud
        .points
        .par_iter()
        .map(|p| {
            let nn = tree.knn(p, k);
            let n = pca_normal(nn.iter().map(|&(i, _)| &cloud.points[i]));
            let flip = match orientation {
                Orientation::None => false,
                Orientation::TowardViewpoint(v) => n.dot(&(v - p)) < 0.0,
                Orientation::Outward => n.dot(&(p - centroid)) < 0.0,
            };
            if flip {
                -n
            } else {
                n
            }
        })
        .collect();
    Ok(normals)
}

/// Fills `cloud.normals` with [`estimate_normals`].
pub fn with_normals(
    mut cloud: PointCloud,
    k: usize,
    orientation: Orientation,
) -> Result<PointCloud> {
    cloud.normals = Some(estimate_normals(&cloud, k, orientation)?);
    Ok(cloud)
}

/// Smallest-variance direction of a neighbourhood; +z when degenerate (fewer than 3 points).
fn pca_normal<'a>(pts: impl Iterator<Item = &'a Point3> + Clone) -> Vector3 {
    let (mut sum, mut n) = (Vector3::zeros(), 0usize);
    for p in pts.clone() {
        sum += p.coords;
        n += 1;
    }
    if n < 3 {
        return Vector3::z();
    }
    let mean = sum / n as f64;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let i = eig.eigenvalues.imin();
    let v: Vector3 = eig.eigenvectors.column(i).into();
    v.try_normalize(1e-12).unwrap_or_else(Vector3::z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_normals_point_outward() {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..80 {
                let th = (i as f64 + 0.5) / 40.0 * std::f64::consts::PI;
                let ph = j as f64 / 80.0 * 2.0 * std::f64::consts::PI;
                pts.push(Point3::new(
                    80.0 * th.sin() * ph.cos(),
                    80.0 * th.sin() * ph.sin(),
                    80.0 * th.cos(),
                ));
            }
        }
        let c = PointCloud::from_points(pts);
        let ns = estimate_normals(&c, 12, Orientation::Outward).unwrap();
        for (p, n) in c.points.iter().zip(&ns) {
            assert!(n.dot(&p.coords.normalize()) > 0.99);
        }
        let toward =
            estimate_normals(&c, 12, Orientation::TowardViewpoint(Point3::origin())).unwrap();
        assert!(toward.iter().zip(&ns).all(|(a, b)| (a + b).norm() < 1e-9));
    }

    #[test]
    fn plane_normals_and_bad_k() {
        let pts: Vec<Point3> = (0..100)
            .map(|i| Point3::new((i % 10) as f64, (i / 10) as f64, 5.0))
            .collect();
        let c = PointCloud::from_points(pts);
        let ns = estimate_normals(
            &c,
            8,
            Orientation::TowardViewpoint(Point3::new(0.0, 0.0, 100.0)),
        )
        .unwrap();
        assert!(ns.iter().all(|n| (n - Vector3::z()).norm() < 1e-9));
        assert!(estimate_normals(&c, 2, Orientation::None).is_err());
    }
}
