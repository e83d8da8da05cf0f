//! Rotation helpers: axis-angle, quaternions, the angle between two rotations and rotation
//! averaging.

use nalgebra::{Matrix3, Matrix4, Rotation3, SymmetricEigen, Unit, UnitQuaternion};

use super::Vector3;
use crate::{Error, Result};

/// Rotation of `angle_rad` about `axis` (need not be unit; must be non-zero).
pub fn from_axis_angle(axis: &Vector3, angle_rad: f64) -> Result<UnitQuaternion<f64>> {
    let n = axis.norm();
    if !(n.is_finite() && n > 1e-12) {
        return Err(Error::invalid(
            "rotation axis",
            format!("{axis:?} has no direction"),
        ));
    }
    Ok(UnitQuaternion::from_axis_angle(
        &Unit::new_unchecked(axis / n),
        angle_rad,
    ))
}

/// Rotation vector (axis · angle, radians) of `q`, angle in [0, π].
pub fn to_rotation_vector(q: &UnitQuaternion<f64>) -> Vector3 {
    q.scaled_axis()
}

/// Rotation from a rotation vector (axis · angle, radians).
pub fn from_rotation_vector(v: &Vector3) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*v)
}

/// Quaternion from (w, x, y, z), normalised; errors when the norm is zero or not finite.
pub fn quaternion_wxyz(w: f64, x: f64, y: f64, z: f64) -> Result<UnitQuaternion<f64>> {
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-12) {
        return Err(Error::invalid(
            "quaternion",
            format!("({w}, {x}, {y}, {z}) has zero norm"),
        ));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Angle (radians, in [0, π]) of the relative rotation `a⁻¹ b`.
pub fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// Angle (radians) of a rotation given as a matrix, robust near 0 and π.
pub fn rotation_matrix_angle(r: &Matrix3<f64>) -> f64 {
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let s = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        )
        .norm();
    s.atan2(c)
}

/// Average rotation (Markley et al. 2007): the eigenvector of largest eigenvalue of
/// `Σ wᵢ qᵢ qᵢᵀ`, which minimises the weighted sum of squared chordal distances and is
/// insensitive to the sign of each quaternion.
pub fn average(
    rotations: &[UnitQuaternion<f64>],
    weights: Option<&[f64]>,
) -> Result<UnitQuaternion<f64>> {
    if rotations.is_empty() {
        return Err(Error::invalid("rotations", "cannot average an empty set"));
    }
    if let Some(w) = weights {
        if w.len() != rotations.len() {
            return Err(Error::invalid(
                "weights",
                format!("{} weights for {} rotations", w.len(), rotations.len()),
            ));
        }
        if w.iter().any(|x| !x.is_finite() || *x < 0.0) || w.iter().sum::<f64>() <= 0.0 {
            return Err(Error::invalid(
                "weights",
                "must be finite, non-negative, not all zero",
            ));
        }
    }
    let mut m = Matrix4::<f64>::zeros();
    for (i, q) in rotations.iter().enumerate() {
        let v = q.as_ref().coords; // (x, y, z, w)
        m += weights.map_or(1.0, |w| w[i]) * v * v.transpose();
    }
    let eig = SymmetricEigen::new(m);
    let i = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(i);
    Ok(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        v[3], v[0], v[1], v[2],
    )))
}

/// `U`, `σ` and `Vᵀ` of a 3×3 SVD; `None` for a non-finite matrix. The iteration count is bounded
/// (nalgebra's `svd()` sets no limit), so no input can make it spin.
pub(crate) fn svd3(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3, Matrix3<f64>)> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let svd = m.try_svd(true, true, f64::EPSILON, 10_000)?;
    Some((svd.u?, svd.singular_values, svd.v_t?))
}

/// Nearest rotation matrix to `m` in the Frobenius sense (SVD projection, det +1); NaN when `m`
/// is not finite.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let Some((u, _, vt)) = svd3(m) else {
        return Rotation3::from_matrix_unchecked(Matrix3::from_element(f64::NAN));
    };
    let d = (u * vt).determinant().signum();
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    Rotation3::from_matrix_unchecked(u * s * vt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_matrices_give_nan() {
        for bad in [f64::NAN, f64::INFINITY] {
            let mut m = Matrix3::identity();
            m[(0, 1)] = bad;
            assert!(nearest_rotation(&m).matrix().iter().all(|v| v.is_nan()));
            let (r, s) = crate::geometry::point_pair::rotation_from_cross_covariance(&m);
            assert!(r.iter().all(|v| v.is_nan()) && s.is_nan());
        }
    }

    #[test]
    fn axis_angle_round_trip() {
        let q = from_axis_angle(&Vector3::new(1.0, 2.0, -0.5), 0.7).unwrap();
        let v = to_rotation_vector(&q);
        assert!((v.norm() - 0.7).abs() < 1e-12);
        assert!(angle_between(&q, &from_rotation_vector(&v)) < 1e-12);
        assert!(from_axis_angle(&Vector3::zeros(), 1.0).is_err());
        assert!(quaternion_wxyz(0.0, 0.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn angle_between_matches_matrix_angle() {
        let a = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let b = UnitQuaternion::from_euler_angles(0.3, -0.1, 0.9);
        let rel = (a.inverse() * b).to_rotation_matrix();
        assert!((angle_between(&a, &b) - rotation_matrix_angle(rel.matrix())).abs() < 1e-9);
        let pi = from_axis_angle(&Vector3::x(), std::f64::consts::PI).unwrap();
        let r = pi.to_rotation_matrix();
        assert!((rotation_matrix_angle(r.matrix()) - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn average_of_symmetric_spread_is_centre_and_sign_free() {
        let centre = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.2);
        let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
        let mut qs = Vec::new();
        for (k, ax) in axes.iter().enumerate() {
            for s in [-1.0, 1.0] {
                let q = centre * from_axis_angle(ax, s * 0.1).unwrap();
                // flip the sign of every other quaternion: same rotation
                let q = if k % 2 == 0 {
                    q
                } else {
                    UnitQuaternion::new_unchecked(-q.into_inner())
                };
                qs.push(q);
            }
        }
        let avg = average(&qs, None).unwrap();
        assert!(
            angle_between(&avg, &centre) < 1e-6,
            "{}",
            angle_between(&avg, &centre)
        );
        assert!(average(&[], None).is_err());
    }

    #[test]
    fn nearest_rotation_is_proper() {
        let r = UnitQuaternion::from_euler_angles(0.2, 0.1, -0.3).to_rotation_matrix();
        let noisy = r.matrix() + Matrix3::from_element(1e-3);
        let n = nearest_rotation(&noisy);
        assert!((n.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!((n.matrix() - r.matrix()).abs().max() < 5e-3);
    }
}
