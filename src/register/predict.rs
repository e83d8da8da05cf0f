//! Predicted target error of a point-to-plane registration, from the geometry of the fit.
//!
//! At the solution, the point-to-plane residuals `r_i = n_i · (T p_i − q_i)` have the Jacobian
//! `J_i = [(T p_i − c) × n_i, n_i]` with respect to a small rotation about `c` and a
//! translation. With residuals of standard deviation `σ` (the inlier RMSE) that are independent
//! over `k`-point patches, the pose covariance is `Σ = k σ² (Σ J_iᵀ J_i)⁻¹`, and a target `t`
//! moves by `δ = ω × (t − c) + v`, so its expected error is `sqrt(trace(A Σ Aᵀ))` with
//! `A = [−[t − c]×, I]`. This is the part of the target error the surface fit itself can see:
//! noise, and how well the surface's shape pins each direction (a sliding direction shows as a
//! small eigenvalue and a large prediction). Errors that move the whole cloud rigidly — a wrong
//! hand-eye calibration, robot pose errors — leave the fit unchanged and are not in it:
//! [`super::budget`] adds them from the capture's sources.

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector6};
use serde::Serialize;

use crate::geometry::Point3;
use crate::metrics::PlaneResidual;
use crate::{Error, Result};

/// The prediction.
#[derive(Debug, Clone, Serialize)]
pub struct PredictedError {
    /// RMS over the targets of the predicted error (mm).
    pub tre_mm: f64,
    /// Per target (mm).
    pub per_target_mm: Vec<f64>,
    /// Standard deviation of the rotation (degrees, largest axis) and of the translation at the
    /// cloud's centroid (mm, largest axis).
    pub rotation_sd_deg: f64,
    pub translation_sd_mm: f64,
    /// Residual standard deviation used (mm), pairs used, and the correlation patch size.
    pub sigma_mm: f64,
    pub pairs: usize,
    pub patch_points: f64,
    /// Ratio of the largest to the smallest eigenvalue of the normal equations (scaled to
    /// the cloud's size): large means a direction the surface barely constrains.
    pub condition: f64,
    /// The point the pose perturbation turns about (CT frame, the residual points' centroid),
    /// the normal matrix `Σ JᵀJ` and the fit's pose covariance `k σ² (Σ JᵀJ)⁻¹` in that
    /// parametrisation: what [`super::budget`] adds the other sources to.
    #[serde(skip)]
    pub centre: Point3,
    #[serde(skip)]
    pub normal_matrix: Matrix6<f64>,
    #[serde(skip)]
    pub covariance: Matrix6<f64>,
}

/// `J = [(p − c) × n, n]`: how the point-to-plane residual of the moved point `p` with normal
/// `n` changes with a small rotation about `c` and a translation.
pub fn residual_jacobian(p: &Point3, n: &nalgebra::Vector3<f64>, c: &Point3) -> Vector6<f64> {
    let a = (p - c).cross(n);
    Vector6::new(a.x, a.y, a.z, n.x, n.y, n.z)
}

/// The 3×6 map from the pose perturbation about `c` to the motion of the target `t`.
pub fn target_map(t: &Point3, c: &Point3) -> nalgebra::Matrix3x6<f64> {
    crate::uncertainty::point_jacobian(&t.coords, &c.coords)
}

/// Predicts the target error at `targets` (frame of the surface, e.g. CT) of a registration
/// whose point-to-plane `residuals` against the surface are given (see
/// [`crate::metrics::plane_residuals`]). `patch_points` is how many neighbouring points share
/// one error (1 for independent noise).
pub fn predict_error(
    residuals: &[PlaneResidual],
    targets: &[Point3],
    patch_points: f64,
) -> Result<PredictedError> {
    let pairs = residuals;
    if pairs.len() < 6 {
        return Err(Error::invalid(
            "registration",
            format!("{} point pairs, too few to predict an error", pairs.len()),
        ));
    }
    let c = pairs
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, (p, _, _)| a + p.coords)
        / pairs.len() as f64;
    let mut h = Matrix6::<f64>::zeros();
    let mut ss = 0.0;
    for (p, n, r) in pairs {
        let j = residual_jacobian(p, n, &Point3::from(c));
        h += j * j.transpose();
        ss += r * r;
    }
    let sigma2 = ss / (pairs.len() as f64 - 6.0).max(1.0);
    // scale the rotation block to the cloud's size so the condition number compares lengths
    let radius = (pairs
        .iter()
        .map(|(p, _, _)| (p.coords - c).norm_squared())
        .sum::<f64>()
        / pairs.len() as f64)
        .sqrt()
        .max(1e-9);
    let mut scaled = h;
    for i in 0..6 {
        for j in 0..6 {
            let f = |k: usize| if k < 3 { 1.0 / radius } else { 1.0 };
            scaled[(i, j)] *= f(i) * f(j);
        }
    }
    let eig = SymmetricEigen::new(scaled).eigenvalues;
    let (lo, hi) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| {
        (lo.min(e), hi.max(e))
    });
    let Some(hinv) = h.try_inverse() else {
        return Err(Error::Numerical {
            what: "predicted error",
            message: "the surface leaves a direction unconstrained (singular normal equations)"
                .into(),
        });
    };
    let cov = hinv * (sigma2 * patch_points.max(1.0));
    let rot: Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into();
    let tra: Matrix3<f64> = cov.fixed_view::<3, 3>(3, 3).into();
    let largest = |m: &Matrix3<f64>| {
        SymmetricEigen::new(*m)
            .eigenvalues
            .iter()
            .cloned()
            .fold(0.0f64, f64::max)
            .sqrt()
    };
    let centre = Point3::from(c);
    let per_target_mm: Vec<f64> = targets
        .iter()
        .map(|t| {
            let a = target_map(t, &centre);
            (a * cov * a.transpose()).trace().max(0.0).sqrt()
        })
        .collect();
    let tre_mm = if per_target_mm.is_empty() {
        0.0
    } else {
        (per_target_mm.iter().map(|e| e * e).sum::<f64>() / per_target_mm.len() as f64).sqrt()
    };
    Ok(PredictedError {
        tre_mm,
        per_target_mm,
        rotation_sd_deg: largest(&rot).to_degrees(),
        translation_sd_mm: largest(&tra),
        sigma_mm: sigma2.sqrt(),
        pairs: pairs.len(),
        patch_points,
        condition: hi / lo.max(1e-300),
        centre,
        normal_matrix: h,
        covariance: cov,
    })
}
