//! Principal component analysis of a point set: centroid, axes by decreasing variance.

use nalgebra::{Matrix3, SymmetricEigen};

use super::{Point3, Vector3};
use crate::{Error, Result};

/// PCA of a point set.
#[derive(Debug, Clone)]
pub struct Pca {
    /// Centroid (mm).
    pub centroid: Point3,
    /// Unit axes, by decreasing variance; `axes[2] = axes[0] × axes[1]` (right-handed).
    pub axes: [Vector3; 3],
    /// Variances along the axes (mm²), decreasing.
    pub variances: [f64; 3],
}

/// Centroid and covariance (population, mm²) of a set of points.
pub fn mean_and_covariance(points: &[Point3]) -> (Point3, Matrix3<f64>) {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    (Point3::from(mean), cov / n)
}

/// PCA of `points`; errors on fewer than 3 points or non-finite coordinates.
pub fn pca(points: &[Point3]) -> Result<Pca> {
    if points.len() < 3 {
        return Err(Error::invalid(
            "points",
            format!("PCA needs at least 3 points, got {}", points.len()),
        ));
    }
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return Err(Error::invalid("points", format!("point {i} is not finite")));
    }
    let (centroid, cov) = mean_and_covariance(points);
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let a0: Vector3 = eig.eigenvectors.column(order[0]).into();
    let a1: Vector3 = eig.eigenvectors.column(order[1]).into();
    Ok(Pca {
        centroid,
        axes: [a0, a1, a0.cross(&a1).normalize()],
        variances: order.map(|i| eig.eigenvalues[i].max(0.0)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_follow_the_spread() {
        // An ellipsoid-ish grid stretched 10:3:1 along a rotated frame.
        let r = nalgebra::Rotation3::from_euler_angles(0.3, 0.5, -0.2);
        let mut pts = Vec::new();
        for i in -5..=5 {
            for j in -5..=5 {
                for k in -5..=5 {
                    let v = Vector3::new(10.0 * i as f64, 3.0 * j as f64, k as f64);
                    pts.push(Point3::from(r * v + Vector3::new(1.0, 2.0, 3.0)));
                }
            }
        }
        let p = pca(&pts).unwrap();
        assert!((p.centroid - Point3::new(1.0, 2.0, 3.0)).norm() < 1e-9);
        for (k, ax) in p.axes.iter().enumerate() {
            let truth = r * Vector3::ith(k, 1.0);
            assert!(ax.dot(&truth).abs() > 1.0 - 1e-9, "axis {k}");
        }
        assert!(p.variances[0] > p.variances[1] && p.variances[1] > p.variances[2]);
        assert!((p.axes[0].cross(&p.axes[1]) - p.axes[2]).norm() < 1e-9);
        assert!(pca(&pts[..2]).is_err());
    }
}
