//! What each error source of a registration is known to within: the covariances calibration
//! writes (intrinsics, hand-eye), the robot's stated pose accuracy and the depth scale, as a
//! capture manifest records them, and the defaults assumed when a source is missing.
//!
//! Conventions (also written into the files):
//! - a pose perturbation `ξ = (ω, v)` of `T_a_b` acts as `R' = exp(ω) R`, `t' = t + v`: `ω` is a
//!   rotation (rad) about the axes of frame `a` through the origin of `b`, `v` moves the origin of
//!   `b` (mm, axes of `a`); covariances are ordered `ωx ωy ωz vx vy vz`;
//! - intrinsics are ordered `fx fy cx cy k1 k2 p1 p2 k3` (px, px, px, px, then unitless);
//! - the depth scale is relative (0.001 = 0.1 % of the depth).

use nalgebra::{Matrix3, Matrix6, SMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

use crate::geometry::Iso3;
use crate::{Error, Result};

/// The perturbation convention of a 6×6 pose covariance, as written into files.
pub const POSE_CONVENTION: &str = "xi = (wx, wy, wz, vx, vy, vz): R' = exp(w) R, t' = t + v; w in rad about the parent frame's axes through the child's origin, v in mm along the parent's axes";
/// The order of the intrinsics covariance.
pub const INTRINSICS_ORDER: [&str; 9] = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

/// Defaults assumed for a source a capture does not state (documented in the README).
pub mod defaults {
    /// Robot pose accuracy per axis: translation (mm) and rotation (degrees).
    pub const ROBOT_MM: f64 = 0.2;
    pub const ROBOT_DEG: f64 = 0.03;
    /// Hand-eye calibration per axis (mm, degrees): a careful calibration of a stiff mount.
    pub const HAND_EYE_MM: f64 = 0.5;
    pub const HAND_EYE_DEG: f64 = 0.1;
    /// Focal lengths (relative) and principal point (px).
    pub const FOCAL_REL: f64 = 0.003;
    pub const PRINCIPAL_PX: f64 = 2.0;
    /// Depth scale (relative).
    pub const DEPTH_SCALE: f64 = 0.005;
}

/// The robot's stated pose accuracy: the standard deviation per axis of each recorded flange
/// pose's translation (mm) and rotation (degrees), independent from station to station.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotAccuracy {
    pub translation_mm: f64,
    pub rotation_deg: f64,
}

/// A 6×6 pose covariance in [`POSE_CONVENTION`] (rows of six).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseCovariance {
    pub covariance: [[f64; 6]; 6],
    #[serde(default = "pose_convention")]
    pub convention: String,
}

fn pose_convention() -> String {
    POSE_CONVENTION.into()
}

/// The intrinsics' covariance in [`INTRINSICS_ORDER`] (rows of nine).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicsCovariance {
    pub covariance: [[f64; 9]; 9],
    #[serde(default = "intrinsics_order")]
    pub parameters: Vec<String>,
}

fn intrinsics_order() -> Vec<String> {
    INTRINSICS_ORDER.iter().map(|s| s.to_string()).collect()
}

/// What a capture's error sources are known to within; every part optional (a missing one is
/// assumed from [`defaults`] by the registration and named as assumed).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CaptureUncertainty {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotAccuracy>,
    /// Of `T_flange_cam`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand_eye: Option<PoseCovariance>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<IntrinsicsCovariance>,
    /// Standard deviation of the depth scale (relative), RGB-D captures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_scale_sd: Option<f64>,
}

impl CaptureUncertainty {
    /// Checks every number is finite and every covariance symmetric positive semi-definite;
    /// `what` names the file.
    pub fn validate(&self, what: &str) -> Result<()> {
        if let Some(r) = &self.robot {
            let ok =
                (0.0..1e3).contains(&r.translation_mm) && (0.0..90.0).contains(&r.rotation_deg);
            if !ok {
                return Err(Error::invalid(
                    format!("{what} uncertainty.robot"),
                    format!(
                        "translation_mm {} / rotation_deg {}: must be finite, ≥ 0 and below 1000 mm / 90°",
                        r.translation_mm, r.rotation_deg
                    ),
                ));
            }
        }
        if let Some(h) = &self.hand_eye {
            check_psd(
                &nalgebra::DMatrix::from_fn(6, 6, |i, j| h.covariance[i][j]),
                &format!("{what} uncertainty.hand_eye"),
            )?;
        }
        if let Some(k) = &self.intrinsics {
            let m = nalgebra::DMatrix::from_fn(9, 9, |i, j| k.covariance[i][j]);
            check_psd(&m, &format!("{what} uncertainty.intrinsics"))?;
        }
        if let Some(s) = self.depth_scale_sd {
            if !(s.is_finite() && (0.0..0.5).contains(&s)) {
                return Err(Error::invalid(
                    format!("{what} uncertainty.depth_scale_sd"),
                    format!("{s}: must be finite, ≥ 0 and below 0.5 (relative)"),
                ));
            }
        }
        Ok(())
    }
}

fn check_psd(m: &nalgebra::DMatrix<f64>, what: &str) -> Result<()> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            what,
            "covariance has a value that is not finite",
        ));
    }
    let asym = (m - m.transpose()).abs().max();
    if asym > 1e-9 * m.abs().max().max(1e-300) {
        return Err(Error::invalid(what, "covariance is not symmetric"));
    }
    let lo = m
        .clone()
        .symmetric_eigenvalues()
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    if lo < -1e-9 * m.abs().max() {
        return Err(Error::invalid(
            what,
            format!("covariance is not positive semi-definite (eigenvalue {lo:.3e})"),
        ));
    }
    Ok(())
}

/// A 6×6 covariance from rows.
pub fn rows6(r: &[[f64; 6]; 6]) -> Matrix6<f64> {
    Matrix6::from_fn(|i, j| r[i][j])
}

/// Rows of a 6×6 covariance.
pub fn to_rows6(m: &Matrix6<f64>) -> [[f64; 6]; 6] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// An isotropic pose covariance: `sd_deg` per rotation axis, `sd_mm` per translation axis.
pub fn isotropic_pose(sd_mm: f64, sd_deg: f64) -> Matrix6<f64> {
    let r = sd_deg.to_radians().powi(2);
    let t = sd_mm * sd_mm;
    Matrix6::from_diagonal(&nalgebra::Vector6::new(r, r, r, t, t, t))
}

/// The 95 % quantile of the length of a zero-mean Gaussian 3-vector with covariance `c`
/// (within 1 % of the exact value for an isotropic covariance, 2.796 σ); see [`norm_quantile`].
pub fn norm_quantile95(c: &Matrix3<f64>) -> f64 {
    norm_quantile(c, 1.644_853_626_951_472)
}

/// The median length of a zero-mean Gaussian 3-vector with covariance `c`: between 0.67 (one
/// dominant axis) and 0.89 (isotropic) of its RMS length.
pub fn norm_median(c: &Matrix3<f64>) -> f64 {
    norm_quantile(c, 0.0)
}

/// The quantile at the standard normal score `z` of the length of a zero-mean Gaussian
/// 3-vector with covariance `c`: Patnaik's two-moment χ² match to the weighted sum of χ²₁, and
/// the Wilson–Hilferty quantile of that χ².
pub fn norm_quantile(c: &Matrix3<f64>, z: f64) -> f64 {
    let ev = SymmetricEigen::new(*c).eigenvalues.map(|e| e.max(0.0));
    let m: f64 = ev.iter().sum();
    let v: f64 = 2.0 * ev.iter().map(|e| e * e).sum::<f64>();
    if m <= 0.0 || v <= 0.0 {
        return 0.0;
    }
    let (a, nu) = (v / (2.0 * m), 2.0 * m * m / v);
    let k = 2.0 / (9.0 * nu);
    (a * nu * (1.0 - k + z * k.sqrt()).powi(3)).max(0.0).sqrt()
}

/// The 3×6 map from a pose perturbation of `T_a_b` (see [`POSE_CONVENTION`]) to the motion (in
/// frame `a`) of the point `p_a` expressed in frame `a`, where `o_a` is the origin of `b`:
/// `δp = ω × (p − o) + v`.
pub fn point_jacobian(
    p: &nalgebra::Vector3<f64>,
    o: &nalgebra::Vector3<f64>,
) -> SMatrix<f64, 3, 6> {
    let mut a = SMatrix::<f64, 3, 6>::zeros();
    a.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-(p - o).cross_matrix()));
    a.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    a
}

/// The perturbation `ξ` (see [`POSE_CONVENTION`]) that takes `a` to `b`.
pub fn pose_delta(a: &Iso3, b: &Iso3) -> nalgebra::Vector6<f64> {
    let w = (b.rotation * a.rotation.inverse()).scaled_axis();
    let v = b.translation.vector - a.translation.vector;
    nalgebra::Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// `a` moved by `ξ` (see [`POSE_CONVENTION`]).
pub fn pose_perturb(a: &Iso3, xi: &nalgebra::Vector6<f64>) -> Iso3 {
    let w = nalgebra::Vector3::new(xi[0], xi[1], xi[2]);
    let v = nalgebra::Vector3::new(xi[3], xi[4], xi[5]);
    Iso3::from_parts(
        nalgebra::Translation3::from(a.translation.vector + v),
        nalgebra::UnitQuaternion::from_scaled_axis(w) * a.rotation,
    )
}

/// The 6×6 map from a perturbation of `a` to the perturbation of `f(a)`, by central
/// differences (for maps such as the inverse whose Jacobian is easy to get wrong by hand).
pub fn pose_map_jacobian(a: &Iso3, f: impl Fn(&Iso3) -> Iso3) -> Matrix6<f64> {
    let fa = f(a);
    let mut j = Matrix6::zeros();
    for k in 0..6 {
        let h = if k < 3 { 1e-6 } else { 1e-4 };
        let mut e = nalgebra::Vector6::zeros();
        e[k] = h;
        let plus = pose_delta(&fa, &f(&pose_perturb(a, &e)));
        e[k] = -h;
        let minus = pose_delta(&fa, &f(&pose_perturb(a, &e)));
        j.set_column(k, &((plus - minus) / (2.0 * h)));
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn the_95_quantile_of_a_gaussian_length_matches_sampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for sd in [
            [1.0, 1.0, 1.0],
            [2.0, 0.5, 0.1],
            [1.0, 0.0, 0.0],
            [3.0, 3.0, 0.2],
        ] {
            let c = Matrix3::from_diagonal(&nalgebra::Vector3::from(sd).map(|s| s * s));
            let mut l: Vec<f64> = (0..200_000)
                .map(|_| {
                    let z: [f64; 3] = std::array::from_fn(|_| StandardNormal.sample(&mut rng));
                    (0..3).map(|k| (sd[k] * z[k]).powi(2)).sum::<f64>().sqrt()
                })
                .collect();
            l.sort_by(f64::total_cmp);
            let sampled = l[(0.95 * l.len() as f64) as usize];
            let q = norm_quantile95(&c);
            assert!((q / sampled - 1.0).abs() < 0.03, "{sd:?}: {q} vs {sampled}");
            let (m, sampled) = (norm_median(&c), l[l.len() / 2]);
            assert!(
                (m / sampled - 1.0).abs() < 0.05,
                "{sd:?}: median {m} vs {sampled}"
            );
        }
        assert_eq!(norm_quantile95(&Matrix3::zeros()), 0.0);
    }

    #[test]
    fn the_inverse_maps_perturbations_as_derived() {
        let a = Iso3::new(
            nalgebra::Vector3::new(30.0, -40.0, 90.0),
            nalgebra::Vector3::new(0.3, -0.2, 1.1),
        );
        let j = pose_map_jacobian(&a, |x| x.inverse());
        // against the analytic form ω' = −Rᵀω, v' = ω' × t' − Rᵀ v (t' the inverse's
        // translation) and a finite perturbation (second-order terms ~ |ω|² |t| ≈ 1e-5)
        let r = a.rotation.to_rotation_matrix().into_inner();
        let ti = a.inverse().translation.vector;
        let xi = nalgebra::Vector6::new(1e-4, -2e-4, 3e-4, 0.01, 0.02, -0.03);
        let w = nalgebra::Vector3::new(xi[0], xi[1], xi[2]);
        let v = nalgebra::Vector3::new(xi[3], xi[4], xi[5]);
        let wi = -(r.transpose() * w);
        let vi = wi.cross(&ti) - r.transpose() * v;
        let analytic = nalgebra::Vector6::new(wi.x, wi.y, wi.z, vi.x, vi.y, vi.z);
        assert!(
            (j * xi - analytic).norm() < 1e-7,
            "{}",
            (j * xi - analytic).norm()
        );
        let got = pose_delta(&a.inverse(), &pose_perturb(&a, &xi).inverse());
        assert!((got - j * xi).norm() < 1e-4, "{}", (got - j * xi).norm());
    }

    #[test]
    fn bad_covariances_are_refused_with_the_field() {
        let mut u = CaptureUncertainty {
            hand_eye: Some(PoseCovariance {
                covariance: to_rows6(&isotropic_pose(0.3, 0.05)),
                convention: POSE_CONVENTION.into(),
            }),
            ..Default::default()
        };
        u.validate("m.json").unwrap();
        u.hand_eye.as_mut().unwrap().covariance[3][3] = -1.0;
        let e = u.validate("m.json").unwrap_err().to_string();
        assert!(e.contains("m.json uncertainty.hand_eye"), "{e}");
        u.hand_eye = None;
        u.depth_scale_sd = Some(f64::NAN);
        assert!(u.validate("m.json").is_err());
    }
}
