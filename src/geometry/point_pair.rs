//! Point-pair registration (Umeyama 1991; Horn's closed form with an optional scale).
//!
//! Finds `T_a_b` (and optionally a scale `s`) minimising `Σ ‖a_i − (s R b_i + t)‖²`.

use nalgebra::{Matrix3, Translation3, UnitQuaternion};

use super::{pca::mean_and_covariance, Iso3, Point3, Vector3};
use crate::{Error, Result};

/// Result of a point-pair fit.
#[derive(Debug, Clone)]
pub struct PointPairFit {
    /// `T_a_b`: maps the `b` points onto the `a` points (mm).
    pub a_from_b: Iso3,
    /// Scale factor applied to `b` before rotation (1 without scale estimation).
    pub scale: f64,
    /// RMS of the residuals `‖a_i − T b_i‖` (mm), the fiducial registration error.
    pub rms_mm: f64,
    /// Residual per pair (mm).
    pub residuals_mm: Vec<f64>,
}

/// Relative size (smallest/largest singular value of the centred pair set) below which the
/// points are taken as collinear.
const COLLINEAR_RATIO: f64 = 1e-6;

/// Fits `T_a_b` to corresponding pairs `(a_i, b_i)`. Errors on fewer than 3 pairs, unequal
/// lengths, non-finite coordinates, and collinear (or coincident) points, where the rotation
/// about the line is undetermined.
pub fn point_pair_registration(
    a: &[Point3],
    b: &[Point3],
    with_scale: bool,
) -> Result<PointPairFit> {
    if a.len() != b.len() {
        return Err(Error::invalid(
            "point pairs",
            format!("{} points against {} points", a.len(), b.len()),
        ));
    }
    if a.len() < 3 {
        return Err(Error::invalid(
            "point pairs",
            format!("need at least 3 pairs, got {}", a.len()),
        ));
    }
    for (name, set) in [("a", a), ("b", b)] {
        if let Some(i) = set
            .iter()
            .position(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid(
                "point pairs",
                format!("point {name}[{i}] is not finite"),
            ));
        }
    }
    let (ma, cov_a) = mean_and_covariance(a);
    let (mb, cov_b) = mean_and_covariance(b);
    for (name, cov) in [("a", cov_a), ("b", cov_b)] {
        let sv = cov.symmetric_eigenvalues();
        let (lo, hi) = (sv.min().max(0.0), sv.max());
        // second largest eigenvalue ~ 0 means the points lie on a line (or a point)
        let mid = sv.sum() - lo - hi;
        if hi <= 0.0 || mid <= COLLINEAR_RATIO * COLLINEAR_RATIO * hi {
            return Err(Error::invalid(
                "point pairs",
                format!("the {name} points are collinear or coincident: rotation undetermined"),
            ));
        }
    }
    let n = a.len() as f64;
    let mut sigma = Matrix3::zeros();
    for (pa, pb) in a.iter().zip(b) {
        sigma += (pa - ma) * (pb - mb).transpose();
    }
    sigma /= n;
    let (r, trace_ds) = rotation_from_cross_covariance(&sigma);
    let scale = if with_scale {
        trace_ds / cov_b.trace()
    } else {
        1.0
    };
    let t = ma.coords - scale * r * mb.coords;
    let rot = UnitQuaternion::from_matrix(&r);
    let a_from_b = Iso3::from_parts(Translation3::from(t), rot);
    let residuals_mm: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(pa, pb)| (pa.coords - (scale * (rot * pb.coords) + t)).norm())
        .collect();
    let rms_mm = (residuals_mm.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
    Ok(PointPairFit {
        a_from_b,
        scale,
        rms_mm,
        residuals_mm,
    })
}

/// The rotation `R` maximising `tr(Rᵀ Σ)` for a cross-covariance `Σ = Σ (a−ā)(b−b̄)ᵀ`, with a
/// proper determinant (Umeyama's reflection fix), and `tr(D S)` needed for the scale. A
/// non-finite `Σ` gives NaN (never a hang: see [`super::rotation::svd_uv`]).
pub fn rotation_from_cross_covariance(sigma: &Matrix3<f64>) -> (Matrix3<f64>, f64) {
    let Some((u, sv, vt)) = super::rotation::svd3(sigma) else {
        return (Matrix3::from_element(f64::NAN), f64::NAN);
    };
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if (u * vt).determinant() < 0.0 {
        s[2] = -1.0;
    }
    (u * Matrix3::from_diagonal(&s) * vt, sv.dot(&s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<Point3> {
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(100.0, 0.0, 10.0),
            Point3::new(0.0, 80.0, -5.0),
            Point3::new(30.0, 40.0, 60.0),
            Point3::new(-20.0, 10.0, 30.0),
        ]
    }

    #[test]
    fn recovers_a_known_transform_with_and_without_scale() {
        let truth = Iso3::new(Vector3::new(10.0, -20.0, 5.0), Vector3::new(0.3, -0.2, 1.1));
        let b = sample();
        let a: Vec<Point3> = b.iter().map(|p| truth * p).collect();
        let fit = point_pair_registration(&a, &b, false).unwrap();
        assert!(
            (fit.a_from_b.to_homogeneous() - truth.to_homogeneous())
                .abs()
                .max()
                < 1e-9
        );
        assert!(fit.rms_mm < 1e-9);

        let a_scaled: Vec<Point3> = b
            .iter()
            .map(|p| Point3::from(truth.rotation * (p.coords * 1.5) + truth.translation.vector))
            .collect();
        let fit = point_pair_registration(&a_scaled, &b, true).unwrap();
        assert!((fit.scale - 1.5).abs() < 1e-9);
        assert!(fit.rms_mm < 1e-9);
    }

    #[test]
    fn rejects_too_few_and_collinear() {
        let b = sample();
        let e = point_pair_registration(&b[..2], &b[..2], false).unwrap_err();
        assert!(e.to_string().contains("at least 3"));
        let line: Vec<Point3> = (0..5)
            .map(|i| Point3::new(i as f64, 2.0 * i as f64, 0.0))
            .collect();
        let e = point_pair_registration(&line, &line, false).unwrap_err();
        assert!(e.to_string().contains("collinear"), "{e}");
        assert!(point_pair_registration(&b, &b[..4], false).is_err());
    }
}
