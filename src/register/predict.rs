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
//!
//! Neighbouring residuals share their error when the reconstruction made them together (a
//! stereo patch's window spans several millimetres and expansion copies depth to neighbours;
//! the depth fusion averages overlapping pixels): `k` is then not 1 but the residuals' own
//! spatial correlation summed over their neighbours ([`shared_error_points`]), the variance
//! inflation of a mean of correlated errors. Measured on a simulated RGB capture with exact
//! poses, the stereo's per-patch errors against the true surface correlate 0.87 within 2 mm,
//! 0.32 at 2–5 mm, 0.06 at 5–10 mm and not beyond.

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

/// Outer radii (mm) of the shells over which the residuals' correlation is summed.
const SHELLS_MM: [f64; 4] = [2.0, 4.0, 8.0, 16.0];
/// Cells (mm) whose mean residual is taken out first: a smooth distortion of the cloud (the
/// views' pose errors, which the budget's other sources carry) is not the reconstruction's
/// own shared error.
const SMOOTH_MM: f64 = 32.0;
/// A shell whose mean correlation is below this ends the sum: farther errors are independent.
const NEGLIGIBLE_CORRELATION: f64 = 0.05;
/// Residuals whose neighbourhoods are searched (evenly spaced through the list); the sum is a
/// mean over them.
const CORRELATION_CENTRES: usize = 4000;

/// How many neighbouring residuals share one error: `1 + Σ_{j ≠ i} ρ(|p_i − p_j|)`, the mean
/// over the residuals of their correlation with every neighbour, summed shell by shell
/// ([`SHELLS_MM`]) outwards until a shell's correlation is negligible; at least 1. The
/// residuals' mean over each [`SMOOTH_MM`] cell is taken out first. Deterministic.
pub fn shared_error_points(residuals: &[PlaneResidual]) -> Result<f64> {
    use rayon::prelude::*;
    let n = residuals.len();
    if n < 2 {
        return Ok(1.0);
    }
    let points: Vec<Point3> = residuals.iter().map(|r| r.0).collect();
    let Some((lo, hi)) = crate::cloud::bounds(&points) else {
        return Ok(1.0);
    };
    let grid = crate::cloud::downsample::LeafGrid::new(lo, hi, SMOOTH_MM)?;
    let mut cells: std::collections::HashMap<u64, (f64, usize)> = Default::default();
    for (p, _, r) in residuals {
        let c = cells.entry(grid.key(p)).or_default();
        c.0 += r;
        c.1 += 1;
    }
    let e: Vec<f64> = residuals
        .iter()
        .map(|(p, _, r)| {
            let (s, c) = cells[&grid.key(p)];
            r - s / c as f64
        })
        .collect();
    let var = e.iter().map(|x| x * x).sum::<f64>() / n as f64;
    let mean_square = residuals.iter().map(|r| r.2 * r.2).sum::<f64>() / n as f64;
    // nothing left but rounding once the cells' means are out: no error to share
    if !(var.is_finite() && var > 1e-12 * mean_square) {
        return Ok(1.0);
    }
    let tree = crate::cloud::kdtree::KdTree::new(&points)?;
    let step = n.div_ceil(CORRELATION_CENTRES).max(1);
    let outer = SHELLS_MM[SHELLS_MM.len() - 1];
    // per centre and shell: Σ_j e_i e_j and the pairs (collected in order, summed in order)
    let per: Vec<[(f64, usize); SHELLS_MM.len()]> = (0..n)
        .into_par_iter()
        .step_by(step)
        .map(|i| {
            let mut acc = [(0.0, 0usize); SHELLS_MM.len()];
            for (j, d) in tree.within(&points[i], outer) {
                if j == i {
                    continue;
                }
                let k = SHELLS_MM
                    .iter()
                    .position(|&r| d <= r)
                    .unwrap_or(SHELLS_MM.len() - 1);
                acc[k].0 += e[i] * e[j];
                acc[k].1 += 1;
            }
            acc
        })
        .collect();
    let centres = per.len() as f64;
    let mut shared = 1.0;
    for k in 0..SHELLS_MM.len() {
        let (sum, pairs) = per
            .iter()
            .fold((0.0, 0usize), |(s, c), a| (s + a[k].0, c + a[k].1));
        if pairs == 0 {
            continue;
        }
        if sum / pairs as f64 / var < NEGLIGIBLE_CORRELATION {
            break;
        }
        shared += sum / centres / var;
    }
    Ok(shared.max(1.0))
}

/// Predicts the target error at `targets` (frame of the surface, e.g. CT) of a registration
/// whose point-to-plane `residuals` against the surface are given (see
/// [`crate::metrics::plane_residuals`]), with as many neighbouring points sharing one error as
/// [`shared_error_points`] measures in them.
pub fn predict_error(residuals: &[PlaneResidual], targets: &[Point3]) -> Result<PredictedError> {
    let shared = if residuals.len() < 6 {
        1.0
    } else {
        shared_error_points(residuals)?
    };
    predict_error_shared(residuals, targets, shared)
}

/// [`predict_error`] with the number of points sharing one error given (`patch_points`, from
/// [`shared_error_points`] of a like fit): a tracker measures it once and reuses it per frame.
pub fn predict_error_shared(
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
    let patch_points = patch_points.max(1.0);
    let cov = hinv * (sigma2 * patch_points);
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Residuals on a 100 × 100 mm plane, 1 mm apart: `noise(x, y)` each.
    fn plane(mut noise: impl FnMut(usize, usize) -> f64) -> Vec<PlaneResidual> {
        (0..100 * 100)
            .map(|i| {
                let (x, y) = (i % 100, i / 100);
                (
                    Point3::new(x as f64, y as f64, 0.0),
                    nalgebra::Vector3::z(),
                    noise(x, y),
                )
            })
            .collect()
    }

    #[test]
    fn shared_errors_count_the_neighbours_that_share_them_and_not_a_smooth_distortion() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let g = Normal::new(0.0, 0.1).unwrap();
        // independent: each point its own error
        let k = shared_error_points(&plane(|_, _| g.sample(&mut rng))).unwrap();
        assert!((1.0..1.2).contains(&k), "{k}");
        // one error per 2 × 2 block: four points share it
        let blocks: Vec<f64> = (0..50 * 50).map(|_| g.sample(&mut rng)).collect();
        let k = shared_error_points(&plane(|x, y| blocks[(y / 2) * 50 + x / 2])).unwrap();
        assert!((3.5..4.5).contains(&k), "{k}");
        // a smooth bend of the whole cloud on top of independent noise: not shared error
        let k = shared_error_points(&plane(|x, _| {
            0.5 * (x as f64 / 200.0).sin() + g.sample(&mut rng)
        }))
        .unwrap();
        assert!((1.0..1.3).contains(&k), "{k}");
        // the same residuals give the same answer; none or constant ones share nothing
        let r = plane(|x, y| blocks[(y / 2) * 50 + x / 2]);
        assert_eq!(
            shared_error_points(&r).unwrap(),
            shared_error_points(&r).unwrap()
        );
        assert_eq!(shared_error_points(&[]).unwrap(), 1.0);
        assert_eq!(shared_error_points(&plane(|_, _| 0.3)).unwrap(), 1.0);
    }
}
