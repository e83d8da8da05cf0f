//! Normals from PCA over the k nearest neighbours (the eigenvector of the smallest
//! eigenvalue of the neighbourhood covariance), oriented consistently.

use nalgebra::{Matrix3, SymmetricEigen};
use rayon::prelude::*;

use super::{KdTree, PointCloud};
use crate::geometry::{Point3, Vector3};
use crate::Result;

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
    crate::limits::check_count("k", k, 3, crate::limits::MAX_NEIGHBOURS)?;
    cloud.require_points("cloud", 3)?;
    let tree = KdTree::new(&cloud.points)?;
    let centroid = Point3::from(
        cloud
            .points
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / cloud.len() as f64,
    );
    // queries in spatial order (cache-friendly), results scattered back by index
    let order = super::spatial_order(&cloud.points);
    let computed: Vec<Vector3> = order
        .par_iter()
        .map(|&i| {
            let p = &cloud.points[i];
            let n = pca_normal(tree.knn_indices(p, k).map(|j| &cloud.points[j]));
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
    let mut normals = vec![Vector3::zeros(); cloud.len()];
    for (&i, n) in order.iter().zip(computed) {
        normals[i] = n;
    }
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
fn pca_normal<'a>(pts: impl Iterator<Item = &'a Point3>) -> Vector3 {
    plane_fit(pts).1
}

/// The least-squares plane through points: their centroid and the unit normal (PCA; +z for
/// fewer than three points, where no plane is defined).
pub fn plane_fit<'a>(pts: impl IntoIterator<Item = &'a Point3>) -> (Point3, Vector3) {
    // one pass: shift by the first point for numerical stability, accumulate sums
    let mut it = pts.into_iter().peekable();
    let Some(&&origin) = it.peek() else {
        return (Point3::origin(), Vector3::z());
    };
    let (mut s, mut ss, mut n) = (Vector3::zeros(), Matrix3::zeros(), 0usize);
    for p in it {
        let d = p - origin;
        s += d;
        ss += d * d.transpose();
        n += 1;
    }
    let m = s / n as f64;
    if n < 3 {
        return (origin + m, Vector3::z());
    }
    let cov = ss / n as f64 - m * m.transpose();
    (origin + m, smallest_eigenvector(&cov))
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix: the eigenvalue in
/// closed form (trigonometric solution of the characteristic cubic), the vector as the best
/// cross product of two rows of `A − λI`. Falls back to the iterative solver when the two
/// smallest eigenvalues coincide (a line-like neighbourhood), where no single direction exists.
pub fn smallest_eigenvector(a: &Matrix3<f64>) -> Vector3 {
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p > 1e-300 {
        let b = (a - Matrix3::identity() * q) / p;
        let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
        let phi = r.acos() / 3.0;
        let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
        let m = a - Matrix3::identity() * lambda;
        let (r0, r1, r2) = (
            m.row(0).transpose(),
            m.row(1).transpose(),
            m.row(2).transpose(),
        );
        let [c0, c1, c2] = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
        let best = [c1, c2].into_iter().fold(c0, |a, b| {
            if b.norm_squared() >= a.norm_squared() {
                b
            } else {
                a
            }
        });
        let scale = m.norm_squared().max(1e-300);
        if best.norm_squared() > 1e-12 * scale * scale {
            return best.normalize();
        }
    }
    // a non-finite covariance has no eigenvector: say so with NaN rather than a made-up axis
    if !a.iter().all(|v| v.is_finite()) {
        return Vector3::repeat(f64::NAN);
    }
    let eig = SymmetricEigen::new(*a);
    let v: Vector3 = eig.eigenvectors.column(eig.eigenvalues.imin()).into();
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
    fn closed_form_matches_the_iterative_solver() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let r =
                nalgebra::Rotation3::from_euler_angles(rng.random(), rng.random(), rng.random());
            let d = Vector3::new(
                rng.random_range(1.0..100.0),
                rng.random_range(0.1..10.0),
                rng.random_range(0.0..0.05),
            );
            let a = r.matrix() * Matrix3::from_diagonal(&d) * r.matrix().transpose();
            let truth = r * Vector3::z();
            let v = smallest_eigenvector(&a);
            assert!(v.dot(&truth).abs() > 1.0 - 1e-6, "{v} vs {truth}");
        }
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
