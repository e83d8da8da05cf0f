//! The error budget of a registration: the predicted target error from every source, not only
//! the surface fit (DESIGN §12).
//!
//! A surface fit cannot see an error that moves the cloud rigidly: a hand-eye error, the robot's
//! pose errors, the intrinsics and the depth scale all put the reconstructed points somewhere
//! else, and the registration follows them. Each source's effect is linearised about the
//! solution: a source parameter `θ` moves the cloud point `p_j` by `δp_j = D_j θ` (through the
//! views that saw it), that changes its point-to-plane residual by `n_jᵀ R δp_j`, and one
//! point-to-plane Gauss–Newton step gives the pose change `ξ = −H⁻¹ Σ J_jᵀ n_jᵀ R D_j θ` (the
//! `H` and `J` of [`super::predict`]). With `Σ_θ` the source's covariance, `G Σ_θ Gᵀ` is its
//! share of the pose covariance; robot poses are independent per frame, so each frame's share
//! is taken alone. A target `t` then errs by `A(t) ξ` with `A = [−[t − c]×, I]`.
//!
//! Which views saw a point is not kept by the fusion or the stereo, so it is recomputed: a view
//! sees a point that projects into its image and faces it, weighted by the point's pixel density
//! in that view (`cos θ / z²`), as leaf averaging weighs the pixels it averages.

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use super::predict::{target_map, PredictedError};
use crate::camera::Intrinsics;
use crate::geometry::{Iso3, Point3};
use crate::metrics::PlaneResidual;
use crate::uncertainty::{
    defaults, isotropic_pose, norm_quantile95, point_jacobian, rows6, CaptureUncertainty,
    RobotAccuracy,
};
use crate::{Error, Result};

/// The cameras the cloud came from, as the reconstruction placed them.
#[derive(Debug, Clone)]
pub struct Views {
    /// `T_base_flange` of every frame, as recorded.
    pub base_from_flange: Vec<Iso3>,
    /// `T_flange_cam` the reconstruction used.
    pub flange_from_cam: Iso3,
    pub intrinsics: Intrinsics,
    /// Depth measured by the camera (RGB-D) rather than triangulated (stereo).
    pub depth: bool,
}

/// Every source's covariance, the stated ones and the assumed defaults.
#[derive(Debug, Clone)]
pub struct Sources {
    pub robot: RobotAccuracy,
    /// Of `T_flange_cam` (see [`crate::uncertainty::POSE_CONVENTION`]).
    pub hand_eye: Matrix6<f64>,
    pub intrinsics: SMatrix<f64, 9, 9>,
    pub depth_scale_sd: f64,
    /// The sources taken from [`defaults`], with the value assumed.
    pub assumed: Vec<String>,
}

impl Sources {
    /// The stated uncertainty with every missing part filled from [`defaults`] (and named in
    /// `assumed`); the views' camera gives the focal length the relative default refers to.
    pub fn resolve(u: Option<&CaptureUncertainty>, views: Option<&Views>) -> Self {
        let depth = views.is_some_and(|v| v.depth);
        let (fx, fy) = views.map_or((1.0, 1.0), |v| (v.intrinsics.fx, v.intrinsics.fy));
        let u = u.cloned().unwrap_or_default();
        let mut assumed = Vec::new();
        let robot = u.robot.unwrap_or_else(|| {
            assumed.push(format!(
                "robot pose accuracy {} mm / {}° per axis (none stated)",
                defaults::ROBOT_MM,
                defaults::ROBOT_DEG
            ));
            RobotAccuracy {
                translation_mm: defaults::ROBOT_MM,
                rotation_deg: defaults::ROBOT_DEG,
            }
        });
        let hand_eye = match &u.hand_eye {
            Some(h) => rows6(&h.covariance),
            None => {
                assumed.push(format!(
                    "hand-eye {} mm / {}° per axis (no covariance with T_flange_cam)",
                    defaults::HAND_EYE_MM,
                    defaults::HAND_EYE_DEG
                ));
                isotropic_pose(defaults::HAND_EYE_MM, defaults::HAND_EYE_DEG)
            }
        };
        let intr = match &u.intrinsics {
            Some(k) => SMatrix::<f64, 9, 9>::from_fn(|i, j| k.covariance[i][j]),
            None if views.is_none() => SMatrix::zeros(),
            None => {
                assumed.push(format!(
                    "intrinsics: focal lengths {} %, principal point {} px (no covariance with the camera)",
                    100.0 * defaults::FOCAL_REL,
                    defaults::PRINCIPAL_PX
                ));
                let mut m = SMatrix::<f64, 9, 9>::zeros();
                m[(0, 0)] = (defaults::FOCAL_REL * fx).powi(2);
                m[(1, 1)] = (defaults::FOCAL_REL * fy).powi(2);
                m[(2, 2)] = defaults::PRINCIPAL_PX.powi(2);
                m[(3, 3)] = defaults::PRINCIPAL_PX.powi(2);
                m
            }
        };
        let depth_scale_sd = match (depth, u.depth_scale_sd) {
            (false, _) => 0.0,
            (true, Some(s)) => s,
            (true, None) => {
                assumed.push(format!(
                    "depth scale {} % (none stated)",
                    100.0 * defaults::DEPTH_SCALE
                ));
                defaults::DEPTH_SCALE
            }
        };
        Sources {
            robot,
            hand_eye,
            intrinsics: intr,
            depth_scale_sd,
            assumed,
        }
    }
}

/// The predicted error split by source (mm, RMS at the targets).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SourceSplit {
    pub fit: f64,
    pub hand_eye: f64,
    pub robot: f64,
    pub intrinsics: f64,
    pub depth: f64,
}

impl SourceSplit {
    /// The sources as (name, value) in a fixed order.
    pub fn parts(&self) -> [(&'static str, f64); 5] {
        [
            ("fit", self.fit),
            ("hand_eye", self.hand_eye),
            ("robot", self.robot),
            ("intrinsics", self.intrinsics),
            ("depth", self.depth),
        ]
    }
}

/// One target's prediction.
#[derive(Debug, Clone, Serialize)]
pub struct TargetPrediction {
    pub name: String,
    /// Expected (RMS) error and the radius that holds it with 95 % probability (mm).
    pub predicted_mm: f64,
    pub bound95_mm: f64,
    pub budget_mm: SourceSplit,
}

/// The error budget of a registration.
#[derive(Debug, Clone, Serialize)]
pub struct Budget {
    /// RMS over the targets of the predicted error (mm).
    pub total_tre_mm: f64,
    /// The largest per-target 95 % bound (mm).
    pub bound95_mm: f64,
    pub per_target: Vec<TargetPrediction>,
    /// Each source's share, RMS over the targets (mm); the shares add in quadrature.
    pub budget_mm: SourceSplit,
    /// Sources not stated by the capture, taken from the defaults.
    pub assumed: Vec<String>,
    /// How many cloud points were seen by at least one view, of the fit's pairs.
    pub points_with_views: usize,
    pub pairs: usize,
    /// The pose covariance of `T_ct_base` by source, about `centre` (CT frame), in the
    /// perturbation of [`super::predict`]: what [`Budget::at`] maps to other points.
    #[serde(skip)]
    pub covariance: Vec<(&'static str, Matrix6<f64>)>,
    #[serde(skip)]
    pub centre: Point3,
}

/// The pose covariance of `T_ct_base` by source as a file holds it (in `result.json`'s
/// `predicted_error`), so that later steps (`camreg position`) predict the error at their own
/// points.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct StoredCovariance {
    pub convention: String,
    pub centre_ct: [f64; 3],
    pub by_source: Vec<(String, [[f64; 6]; 6])>,
}

impl StoredCovariance {
    /// The prediction at `t` (CT frame).
    pub fn at(&self, name: &str, t: &Point3) -> TargetPrediction {
        let parts: Vec<(&'static str, Matrix6<f64>)> = self
            .by_source
            .iter()
            .map(|(n, c)| (source_name(n), rows6(c)))
            .collect();
        let c = Point3::from(self.centre_ct);
        predict_at(name, t, &c, &parts)
    }
}

fn source_name(n: &str) -> &'static str {
    match n {
        "fit" => "fit",
        "hand_eye" => "hand_eye",
        "robot" => "robot",
        "intrinsics" => "intrinsics",
        _ => "depth",
    }
}

impl Budget {
    /// The prediction at a point of the CT frame (e.g. a plan's entry and target).
    pub fn at(&self, name: &str, t: &Point3) -> TargetPrediction {
        predict_at(name, t, &self.centre, &self.covariance)
    }

    /// The covariances as a file stores them.
    pub fn stored(&self) -> StoredCovariance {
        StoredCovariance {
            convention: "perturbation of T_ct_base acting on CT points: δx = ω × (x − centre_ct) + v; ω (rad) then v (mm), CT (LPS) axes".into(),
            centre_ct: [self.centre.x, self.centre.y, self.centre.z],
            by_source: self
                .covariance
                .iter()
                .map(|(n, c)| (n.to_string(), crate::uncertainty::to_rows6(c)))
                .collect(),
        }
    }

    /// The total pose covariance.
    pub fn total_covariance(&self) -> Matrix6<f64> {
        self.covariance.iter().map(|(_, c)| c).sum()
    }
}

fn predict_at(
    name: &str,
    t: &Point3,
    centre: &Point3,
    parts: &[(&'static str, Matrix6<f64>)],
) -> TargetPrediction {
    let a = target_map(t, centre);
    let mut split = SourceSplit::default();
    let mut total = Matrix3::zeros();
    for (k, c) in parts {
        let m = a * c * a.transpose();
        total += m;
        let v = m.trace().max(0.0).sqrt();
        match *k {
            "fit" => split.fit = v,
            "hand_eye" => split.hand_eye = v,
            "robot" => split.robot = v,
            "intrinsics" => split.intrinsics = v,
            _ => split.depth = v,
        }
    }
    TargetPrediction {
        name: name.to_string(),
        predicted_mm: total.trace().max(0.0).sqrt(),
        bound95_mm: norm_quantile95(&total),
        budget_mm: split,
    }
}

/// The registration's verdict once the budget is known: `exceeds_tolerance` when an `ok`
/// registration's 95 % bound at some target exceeds `max_tre_mm`; with the warning that says
/// where (also when the verdict was already not ok).
pub fn verdict_with_budget(verdict: &str, b: &Budget, max_tre_mm: f64) -> (String, Option<String>) {
    let worst = b
        .per_target
        .iter()
        .max_by(|x, y| x.bound95_mm.total_cmp(&y.bound95_mm));
    match worst {
        Some(t) if t.bound95_mm > max_tre_mm => (
            if verdict == "ok" {
                "exceeds_tolerance".to_string()
            } else {
                verdict.to_string()
            },
            Some(format!(
                "the 95 % error bound at target {} is {:.2} mm, over the {max_tre_mm} mm tolerance (--max-tre-mm); largest source: {}",
                t.name,
                t.bound95_mm,
                t.budget_mm
                    .parts()
                    .iter()
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or("-".into(), |(n, v)| format!("{n} {v:.2} mm"))
            )),
        ),
        _ => (verdict.to_string(), None),
    }
}

/// The budget of a head registration at the named targets (CT frame), from the capture's views
/// (when known) and stated uncertainty (defaults for what is missing).
pub fn of_registration(
    reg: &super::pipeline::HeadRegistration,
    views: Option<&Views>,
    uncertainty: Option<&CaptureUncertainty>,
    targets: &[(String, Point3)],
) -> Result<Budget> {
    let fit = reg.predicted.as_ref().ok_or(Error::Numerical {
        what: "error budget",
        message: "the registration has no fit prediction".into(),
    })?;
    let sources = Sources::resolve(uncertainty, views);
    budget(
        &reg.ct_from_base,
        fit,
        &reg.residuals,
        views,
        &sources,
        targets,
    )
}

/// The budget of a registration `T_ct_base` whose fit is `fit` (with its residual pairs
/// `residuals`, points in CT), at the named targets (CT frame). Without `views` (a cloud of
/// unknown origin) the hand-eye and the robot are each taken as one rigid error of the whole
/// cloud about its centroid (as if one view had seen it all), and the assumption is named.
pub fn budget(
    ct_from_base: &Iso3,
    fit: &PredictedError,
    residuals: &[PlaneResidual],
    views: Option<&Views>,
    sources: &Sources,
    targets: &[(String, Point3)],
) -> Result<Budget> {
    if residuals.len() < 6 {
        return Err(Error::invalid(
            "registration",
            format!(
                "{} point pairs, too few for an error budget",
                residuals.len()
            ),
        ));
    }
    let hinv = fit.normal_matrix.try_inverse().ok_or(Error::Numerical {
        what: "error budget",
        message: "the fit's normal equations are singular".into(),
    })?;
    let c = fit.centre;
    let r_ct_base = ct_from_base.rotation.to_rotation_matrix().into_inner();
    let base_from_ct = ct_from_base.inverse();
    // per pair: J_j n_jᵀ R (6×3), the map from a base-frame displacement of the point to the
    // right-hand side of the normal equations
    let rows: Vec<SMatrix<f64, 6, 3>> = residuals
        .par_iter()
        .map(|(tp, n, _)| {
            let j = nalgebra::Vector6::from_iterator(
                (tp.coords - c.coords)
                    .cross(n)
                    .iter()
                    .chain(n.iter())
                    .cloned(),
            );
            j * (n.transpose() * r_ct_base)
        })
        .collect();
    let mut parts: Vec<(&'static str, Matrix6<f64>)> = vec![("fit", fit.covariance)];
    let mut assumed = sources.assumed.clone();
    let mut with_views = 0;
    match views {
        Some(v) => {
            let n_frames = v.base_from_flange.len();
            let seen = visibility(residuals, &base_from_ct, v);
            with_views = seen.iter().filter(|s| !s.is_empty()).count();
            // accumulate Σ_j rows_j D_j per source
            let x = &v.flange_from_cam;
            let tx = x.translation.vector;
            let k = &v.intrinsics;
            let acc = (0..residuals.len())
                .into_par_iter()
                .fold(
                    || Acc::new(n_frames),
                    |mut a, j| {
                        let p = base_from_ct * residuals[j].0;
                        for &(i, w) in &seen[j] {
                            let bf = &v.base_from_flange[i];
                            let rbf = bf.rotation.to_rotation_matrix().into_inner();
                            let q_f = bf.inverse_transform_point(&p);
                            // hand-eye: δp = R_bf (ω × (q_f − t_x) + v)
                            let d_he = rbf * point_jacobian(&q_f.coords, &tx);
                            a.hand_eye += w * rows[j] * d_he;
                            // robot pose i: δp = ω × (p − o_i) + v
                            let d_rb = point_jacobian(&p.coords, &bf.translation.vector);
                            a.robot[i] += w * rows[j] * d_rb;
                            // camera: intrinsics and depth scale
                            let bc = bf * x;
                            let rbc = bc.rotation.to_rotation_matrix().into_inner();
                            let pc = bc.inverse_transform_point(&p);
                            a.intrinsics += w * rows[j] * rbc * intrinsics_jacobian(k, &pc);
                            if v.depth {
                                a.depth += w * rows[j] * rbc * pc.coords;
                            }
                        }
                        a
                    },
                )
                .reduce(|| Acc::new(n_frames), Acc::add);
            let g_he = -hinv * acc.hand_eye;
            parts.push(("hand_eye", g_he * sources.hand_eye * g_he.transpose()));
            let sr = isotropic_pose(sources.robot.translation_mm, sources.robot.rotation_deg);
            let robot: Matrix6<f64> = acc
                .robot
                .iter()
                .map(|m| {
                    let g = -hinv * m;
                    g * sr * g.transpose()
                })
                .sum();
            parts.push(("robot", robot));
            let g_k = -hinv * acc.intrinsics;
            parts.push(("intrinsics", g_k * sources.intrinsics * g_k.transpose()));
            let g_d = -hinv * acc.depth;
            parts.push((
                "depth",
                g_d * g_d.transpose() * sources.depth_scale_sd.powi(2),
            ));
            if !v.depth {
                assumed.push(
                    "stereo: the intrinsics' effect taken as a change of each ray at fixed depth"
                        .into(),
                );
            }
            if with_views < residuals.len() / 2 {
                assumed.push(format!(
                    "only {with_views} of {} points project into a view that faces them: are the capture's poses those of this cloud?",
                    residuals.len()
                ));
            }
        }
        None => {
            // the whole cloud moves with the camera mount and one robot pose
            let centroid = residuals
                .iter()
                .fold(Vector3::zeros(), |a, (p, _, _)| a + p.coords)
                / residuals.len() as f64;
            let rigid = |cov: &Matrix6<f64>| {
                // a rigid motion of the cloud about its centroid (base axes) is the same motion
                // of the registration, mapped into CT axes
                let mut m = Matrix6::zeros();
                m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_ct_base);
                m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r_ct_base);
                // move the rotation centre from the centroid to c
                let shift = point_jacobian(&c.coords, &centroid);
                let mut s = Matrix6::identity();
                s.fixed_view_mut::<3, 3>(3, 0)
                    .copy_from(&shift.fixed_view::<3, 3>(0, 0));
                let g = s * m;
                g * cov * g.transpose()
            };
            parts.push(("hand_eye", rigid(&sources.hand_eye)));
            parts.push((
                "robot",
                rigid(&isotropic_pose(
                    sources.robot.translation_mm,
                    sources.robot.rotation_deg,
                )),
            ));
            parts.push(("intrinsics", Matrix6::zeros()));
            parts.push(("depth", Matrix6::zeros()));
            assumed.push(
                "no capture geometry (a cloud without its manifest): hand-eye and robot taken as one rigid error of the whole cloud, intrinsics and depth scale not propagated"
                    .into(),
            );
        }
    }
    let per_target: Vec<TargetPrediction> = targets
        .iter()
        .map(|(n, t)| predict_at(n, t, &c, &parts))
        .collect();
    let rms = |f: &dyn Fn(&TargetPrediction) -> f64| {
        if per_target.is_empty() {
            0.0
        } else {
            (per_target.iter().map(|t| f(t).powi(2)).sum::<f64>() / per_target.len() as f64).sqrt()
        }
    };
    let budget_mm = SourceSplit {
        fit: rms(&|t| t.budget_mm.fit),
        hand_eye: rms(&|t| t.budget_mm.hand_eye),
        robot: rms(&|t| t.budget_mm.robot),
        intrinsics: rms(&|t| t.budget_mm.intrinsics),
        depth: rms(&|t| t.budget_mm.depth),
    };
    Ok(Budget {
        total_tre_mm: rms(&|t| t.predicted_mm),
        bound95_mm: per_target.iter().map(|t| t.bound95_mm).fold(0.0, f64::max),
        budget_mm,
        per_target,
        assumed,
        points_with_views: with_views,
        pairs: residuals.len(),
        covariance: parts,
        centre: c,
    })
}

/// Running sums of `Σ_j rows_j D_j` per source.
struct Acc {
    hand_eye: Matrix6<f64>,
    robot: Vec<Matrix6<f64>>,
    intrinsics: SMatrix<f64, 6, 9>,
    depth: nalgebra::Vector6<f64>,
}

impl Acc {
    fn new(frames: usize) -> Self {
        Acc {
            hand_eye: Matrix6::zeros(),
            robot: vec![Matrix6::zeros(); frames],
            intrinsics: SMatrix::zeros(),
            depth: nalgebra::Vector6::zeros(),
        }
    }

    fn add(mut self, o: Acc) -> Acc {
        self.hand_eye += o.hand_eye;
        for (a, b) in self.robot.iter_mut().zip(o.robot) {
            *a += b;
        }
        self.intrinsics += o.intrinsics;
        self.depth += o.depth;
        self
    }
}

/// For each pair's point, the views that saw it with their normalised weights.
fn visibility(
    residuals: &[PlaneResidual],
    base_from_ct: &Iso3,
    v: &Views,
) -> Vec<Vec<(usize, f64)>> {
    let cams: Vec<Iso3> = v
        .base_from_flange
        .iter()
        .map(|f| f * v.flange_from_cam)
        .collect();
    let k = &v.intrinsics;
    let (w, h) = (k.width as f64, k.height as f64);
    // the CT mesh's normals may point in or out: take the sense under which the cameras face
    // the surface more (summed cosines: a point on the side of a head has cameras on both
    // sides of its tangent plane, but more and more squarely on the outside)
    let facing = |sign: f64| -> f64 {
        residuals
            .par_iter()
            .map(|(tp, n, _)| {
                let p = base_from_ct * tp;
                let nb = base_from_ct * (n * sign);
                cams.iter()
                    .map(|c| {
                        (c.translation.vector - p.coords)
                            .normalize()
                            .dot(&nb)
                            .max(0.0)
                    })
                    .sum::<f64>()
            })
            .sum()
    };
    let sign = if facing(1.0) >= facing(-1.0) {
        1.0
    } else {
        -1.0
    };
    residuals
        .par_iter()
        .map(|(tp, n, _)| {
            let p = base_from_ct * tp;
            let nb = base_from_ct * (n * sign);
            let mut seen: Vec<(usize, f64)> = cams
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    let to_cam = c.translation.vector - p.coords;
                    let d = to_cam.norm();
                    let cos = to_cam.dot(&nb) / d.max(1e-9);
                    if cos < 0.17 {
                        return None;
                    }
                    let pc = c.inverse_transform_point(&p);
                    let (u, vv) = k.project(&pc)?;
                    ((0.0..w).contains(&u) && (0.0..h).contains(&vv))
                        .then(|| (i, cos / (pc.z * pc.z)))
                })
                .collect();
            let total: f64 = seen.iter().map(|s| s.1).sum();
            for s in &mut seen {
                s.1 /= total;
            }
            seen
        })
        .collect()
}

/// ∂p_cam/∂(fx fy cx cy k1 k2 p1 p2 k3) of a point seen at a fixed pixel and depth, when the
/// intrinsics it is back-projected with are off (to first order, the distortion's own
/// Jacobian taken as the identity).
fn intrinsics_jacobian(k: &Intrinsics, pc: &Point3) -> SMatrix<f64, 3, 9> {
    let z = pc.z.max(1e-9);
    let (x, y) = (pc.x / z, pc.y / z);
    let (xd, yd) = k.distort(x, y);
    let r2 = x * x + y * y;
    let mut j = SMatrix::<f64, 3, 9>::zeros();
    // the distorted normalised coordinate (u − cx)/fx moves with fx and cx
    j[(0, 0)] = -xd / k.fx;
    j[(1, 1)] = -yd / k.fy;
    j[(0, 2)] = -1.0 / k.fx;
    j[(1, 3)] = -1.0 / k.fy;
    // undistorting with other coefficients moves the undistorted coordinate by −∂D/∂k
    let dx = [
        x * r2,
        x * r2 * r2,
        2.0 * x * y,
        r2 + 2.0 * x * x,
        x * r2 * r2 * r2,
    ];
    let dy = [
        y * r2,
        y * r2 * r2,
        r2 + 2.0 * y * y,
        2.0 * x * y,
        y * r2 * r2 * r2,
    ];
    for c in 0..5 {
        j[(0, 4 + c)] = -dx[c];
        j[(1, 4 + c)] = -dy[c];
    }
    j * z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_intrinsics_jacobian_matches_back_projection() {
        let k = crate::sim::rgbd::default_intrinsics(640, 480);
        let pc = Point3::new(40.0, -25.0, 350.0);
        let (u, v) = k.project(&pc).unwrap();
        let j = intrinsics_jacobian(&k, &pc);
        for (c, h) in [(0, 0.5), (1, 0.5), (2, 0.5), (3, 0.5), (4, 1e-3), (6, 1e-4)] {
            let mut kk = k;
            match c {
                0 => kk.fx += h,
                1 => kk.fy += h,
                2 => kk.cx += h,
                3 => kk.cy += h,
                _ => kk.distortion[c - 4] += h,
            }
            let moved = kk.back_project(u, v, pc.z);
            let fd = (moved - pc) / h;
            let an = j.column(c);
            assert!(
                (fd - an).norm() < 0.03 * an.norm().max(1e-3),
                "column {c}: {fd:?} vs {an:?}"
            );
        }
    }
}
