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
//! Which views saw a point is not kept by the fusion, so it is recomputed: a view sees a point
//! that projects into its image and faces it, weighted by the point's pixel density in that view
//! (`cos θ / z²`), as leaf averaging weighs the pixels it averages. The stereo's own views (each
//! patch's reference and the views photo-consistent with it, [`Views::patches`]) are taken when
//! the cloud came from camreg's stereo in the same run (a registered point, a leaf centroid,
//! moves with the mean of the patches its leaf averaged), else recomputed alike. How the point
//! moves with those views' errors is [`super::support`]'s: a depth camera's point moves with
//! their weighted mean displacement, a stereo point with the triangulation's linearisation (the
//! difference of its views' errors, amplified along its front ray by about depth / baseline), so
//! every patch a view supports moves with that view's error and the errors do not average away
//! over points or views. The stereo's own matching error is the fit's ([`super::predict`]): the
//! residuals' spread, shared by the neighbours whose errors correlate with it (a patch's window
//! and expansion spread one error over millimetres), not a separate source (the `depth` source
//! is zero on RGB captures). Not modelled for the stereo: occlusions where the supporting views
//! are recomputed, and the effect of a view's rotation on its ray's direction (second order at
//! the point).

use nalgebra::{Matrix3, Matrix6, SMatrix};
use rayon::prelude::*;
use serde::Serialize;

use super::predict::{residual_jacobian, target_map, PredictedError};
use super::support::{self, PatchViews, Seen, Support};
use crate::camera::Intrinsics;
use crate::geometry::{Iso3, Point3};
use crate::metrics::PlaneResidual;
use crate::uncertainty::{
    defaults, isotropic_pose, norm_median, norm_quantile95, point_jacobian, rows6,
    CaptureUncertainty, RobotAccuracy,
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
    /// The views the stereo matched each of its patches in, when it is known (a cloud camreg's
    /// stereo reconstructed in the same run); else they are recomputed ([`visibility`]).
    pub patches: Option<std::sync::Arc<PatchViews>>,
    /// How far from a registered point the patches it averaged lie ([`support::leaf_pool_mm`]
    /// of the registration's fine leaf); 0 takes the nearest patch alone.
    pub pool_mm: f64,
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

/// The error sources, in the order of [`SourceSplit::parts`] and [`Budget::covariance`].
pub const SOURCES: [&str; 5] = ["fit", "hand_eye", "robot", "intrinsics", "depth"];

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
    /// The sources as (name, value) in the order of [`SOURCES`].
    pub fn parts(&self) -> [(&'static str, f64); 5] {
        let v = [
            self.fit,
            self.hand_eye,
            self.robot,
            self.intrinsics,
            self.depth,
        ];
        std::array::from_fn(|k| (SOURCES[k], v[k]))
    }

    fn from_values(v: [f64; 5]) -> Self {
        let [fit, hand_eye, robot, intrinsics, depth] = v;
        SourceSplit {
            fit,
            hand_eye,
            robot,
            intrinsics,
            depth,
        }
    }
}

/// One target's prediction.
#[derive(Debug, Clone, Serialize)]
pub struct TargetPrediction {
    pub name: String,
    /// Expected (RMS) error, its median and the radius that holds it with 95 % probability
    /// (mm).
    pub predicted_mm: f64,
    pub median_mm: f64,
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
    /// The pose covariance of `T_ct_base` by source (in the order of [`SOURCES`]), about
    /// `centre` (CT frame), in the perturbation of [`super::predict`].
    #[serde(skip)]
    pub covariance: [Matrix6<f64>; 5],
    #[serde(skip)]
    pub centre: Point3,
    /// RMS normal displacement of the pairs (mm) that the stated sources cause and a rigid
    /// re-fit cannot absorb: how far the reconstruction itself is expected to be bent out of
    /// shape (views that disagree), which the anatomy checks allow for.
    pub distortion_mm: f64,
    /// How the pose moves per unit of each source (with the capture's views), to compare two
    /// registrations whose sources are partly shared ([`difference_at`]).
    #[serde(skip)]
    pub sensitivity: Option<Sensitivity>,
}

/// The pose change `ξ = G θ` (perturbation of `T_ct_base` about [`Budget::centre`]) per unit of
/// each source `θ`, with the sources' covariances.
#[derive(Debug, Clone)]
pub struct Sensitivity {
    pub hand_eye: Matrix6<f64>,
    /// Per frame of the views, in their order.
    pub robot: Vec<Matrix6<f64>>,
    pub intrinsics: SMatrix<f64, 6, 9>,
    pub depth_scale: nalgebra::Vector6<f64>,
    pub sources: Sources,
}

/// The covariance (mm²) at target `t` (CT) of the difference between two registrations' errors
/// whose budgets are `a` and `b`: their fits' noise independent, the hand-eye, intrinsics and
/// depth scale shared, and frame `i` of `a`'s views the frame `i + offset_a` of the capture
/// (likewise `b`), so a robot pose error both saw moves both alike. `None` without
/// sensitivities.
pub fn difference_at(
    a: &Budget,
    offset_a: usize,
    b: &Budget,
    offset_b: usize,
    t: &Point3,
) -> Option<Matrix3<f64>> {
    let (sa, sb) = (a.sensitivity.as_ref()?, b.sensitivity.as_ref()?);
    let (ma, mb) = (target_map(t, &a.centre), target_map(t, &b.centre));
    let mut cov = ma * a.covariance[0] * ma.transpose() + mb * b.covariance[0] * mb.transpose();
    let diff = |ga: &SMatrix<f64, 6, 6>, gb: &SMatrix<f64, 6, 6>| ma * ga - mb * gb;
    let he = diff(&sa.hand_eye, &sb.hand_eye);
    cov += he * sa.sources.hand_eye * he.transpose();
    let sr = isotropic_pose(
        sa.sources.robot.translation_mm,
        sa.sources.robot.rotation_deg,
    );
    let frames = (offset_a + sa.robot.len()).max(offset_b + sb.robot.len());
    let zero = Matrix6::zeros();
    for f in 0..frames {
        let ga = f
            .checked_sub(offset_a)
            .and_then(|i| sa.robot.get(i))
            .unwrap_or(&zero);
        let gb = f
            .checked_sub(offset_b)
            .and_then(|i| sb.robot.get(i))
            .unwrap_or(&zero);
        let d = diff(ga, gb);
        cov += d * sr * d.transpose();
    }
    let k = ma * sa.intrinsics - mb * sb.intrinsics;
    cov += k * sa.sources.intrinsics * k.transpose();
    let d = ma * sa.depth_scale - mb * sb.depth_scale;
    cov += d * d.transpose() * sa.sources.depth_scale_sd.powi(2);
    Some(cov)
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
    /// The prediction at `t` (CT frame); errors on a source name camreg does not know.
    pub fn at(&self, name: &str, t: &Point3) -> Result<TargetPrediction> {
        let mut parts = [Matrix6::zeros(); 5];
        for (n, c) in &self.by_source {
            let k = SOURCES.iter().position(|s| s == n).ok_or_else(|| {
                Error::invalid(
                    "pose_covariance",
                    format!("unknown source `{n}` (known: {})", SOURCES.join(", ")),
                )
            })?;
            parts[k] = rows6(c);
        }
        Ok(predict_at(name, t, &Point3::from(self.centre_ct), &parts))
    }
}

impl Budget {
    /// The covariances as a file stores them.
    pub fn stored(&self) -> StoredCovariance {
        StoredCovariance {
            convention: "perturbation of T_ct_base acting on CT points: δx = ω × (x − centre_ct) + v; ω (rad) then v (mm), CT (LPS) axes".into(),
            centre_ct: [self.centre.x, self.centre.y, self.centre.z],
            by_source: self
                .covariance
                .iter()
                .zip(SOURCES)
                .map(|(c, n)| (n.to_string(), crate::uncertainty::to_rows6(c)))
                .collect(),
        }
    }

    /// One line for a summary: the total, the bound and the split.
    pub fn summary(&self) -> String {
        let s = &self.budget_mm;
        format!(
            "{:.3} mm RMS, 95 % bound {:.3} mm (fit {:.3}, hand-eye {:.3}, robot {:.3}, intrinsics {:.3}, depth {:.3} mm)",
            self.total_tre_mm, self.bound95_mm, s.fit, s.hand_eye, s.robot, s.intrinsics, s.depth
        )
    }
}

fn predict_at(
    name: &str,
    t: &Point3,
    centre: &Point3,
    parts: &[Matrix6<f64>; 5],
) -> TargetPrediction {
    let a = target_map(t, centre);
    let by_source = parts.map(|c| a * c * a.transpose());
    let total: Matrix3<f64> = by_source.iter().sum();
    TargetPrediction {
        name: name.to_string(),
        predicted_mm: total.trace().max(0.0).sqrt(),
        median_mm: norm_median(&total),
        bound95_mm: norm_quantile95(&total),
        budget_mm: SourceSplit::from_values(by_source.map(|m| m.trace().max(0.0).sqrt())),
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

/// The error budget of `r` at the named targets, from the capture's geometry and stated
/// uncertainty when known: the anatomy judged again allowing for the distortion the sources
/// explain, then the verdict set against `max_tre_mm`. `None` with a warning when it cannot be
/// computed (the verdict is then not left `ok`).
pub fn apply(
    r: &mut super::pipeline::HeadRegistration,
    views: Option<&Views>,
    uncertainty: Option<&CaptureUncertainty>,
    targets: &[(String, Point3)],
    max_tre_mm: f64,
    anatomy: &super::anatomy::AnatomyParams,
) -> Option<Budget> {
    match of_registration(r, views, uncertainty, targets) {
        Ok(b) => {
            r.judge_anatomy(b.distortion_mm, anatomy);
            let (v, w) = verdict_with_budget(&r.verdict, &b, max_tre_mm);
            r.verdict = v;
            r.warnings.extend(w);
            for a in &b.assumed {
                tracing::info!("error budget assumed: {a}");
            }
            Some(b)
        }
        Err(e) => {
            r.judge_anatomy(0.0, anatomy);
            r.warnings.push(format!("no error budget: {e}"));
            if r.verdict == "ok" {
                r.verdict = "unverified".into();
            }
            None
        }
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
        .map(|(tp, n, _)| residual_jacobian(tp, n, &c) * (n.transpose() * r_ct_base))
        .collect();
    // in the order of SOURCES
    let mut parts = [
        fit.covariance,
        Matrix6::zeros(),
        Matrix6::zeros(),
        Matrix6::zeros(),
        Matrix6::zeros(),
    ];
    let mut assumed = sources.assumed.clone();
    let mut with_views = 0;
    let mut distortion_mm = 0.0;
    let mut sensitivity = None;
    match views {
        Some(v) => {
            let n_frames = v.base_from_flange.len();
            // the pairs' points and normals in the base frame, where the views are
            let base: Vec<(Point3, nalgebra::Vector3<f64>)> = residuals
                .par_iter()
                .map(|(tp, n, _)| (base_from_ct * tp, base_from_ct * n))
                .collect();
            let seen = visibility(&base, v);
            let centres: Vec<Point3> = v
                .base_from_flange
                .iter()
                .map(|f| Point3::from((f * v.flange_from_cam).translation.vector))
                .collect();
            // each with whether the stereo's own views gave it
            let (supports, own): (Vec<Vec<Support>>, Vec<bool>) = (0..residuals.len())
                .into_par_iter()
                .map(|j| {
                    let p = &base[j].0;
                    if v.depth {
                        (support::measured(&seen[j]), false)
                    } else if let Some(views) = v
                        .patches
                        .as_ref()
                        .map(|m| m.near(p, v.pool_mm))
                        .filter(|n| !n.is_empty())
                    {
                        (support::pooled(p, &views, &centres), true)
                    } else {
                        (support::stereo(p, &seen[j], &centres), false)
                    }
                })
                .unzip();
            let own = own.iter().filter(|&&o| o).count();
            with_views = supports.iter().filter(|s| !s.is_empty()).count();
            // accumulate Σ_j rows_j D_j per source
            let tx = v.flange_from_cam.translation.vector;
            let frames: Vec<Frame> = v
                .base_from_flange
                .iter()
                .map(|bf| Frame::new(bf, &v.flange_from_cam))
                .collect();
            let acc = (0..residuals.len())
                .into_par_iter()
                .fold(
                    || Acc::new(n_frames),
                    |mut a, j| {
                        let p = base[j].0;
                        // the base displacement of this point per unit of each source, and its
                        // normal component (what the rigid re-fit cannot absorb is distortion)
                        let nr = base[j].1.transpose();
                        let mut he = SMatrix::<f64, 3, 6>::zeros();
                        let mut k = SMatrix::<f64, 3, 9>::zeros();
                        let mut dd = nalgebra::Vector3::zeros();
                        for &Support { view: i, map: m } in &supports[j] {
                            let f = &frames[i];
                            // hand-eye: view i's ray moves by R_bf (ω × (q_f − t_x) + v)
                            let q_f = f.base_from_flange.inverse_transform_point(&p);
                            he += m * f.r_base_flange * point_jacobian(&q_f.coords, &tx);
                            // robot pose i: by ω × (p − o_i) + v
                            let o = f.base_from_flange.translation.vector;
                            let d = m * point_jacobian(&p.coords, &o);
                            a.robot[i] += rows[j] * d;
                            let sr = nr * d;
                            a.robot_ss[i] += sr.transpose() * sr;
                            // camera: intrinsics (the ray at fixed depth) and depth scale
                            let pc = f.base_from_cam.inverse_transform_point(&p);
                            k += m * f.r_base_cam * intrinsics_jacobian(&v.intrinsics, &pc);
                            if v.depth {
                                dd += m * f.r_base_cam * pc.coords;
                            }
                        }
                        a.hand_eye += rows[j] * he;
                        a.intrinsics += rows[j] * k;
                        a.depth += rows[j] * dd;
                        let (s_he, s_k, s_d) = (nr * he, nr * k, (nr * dd)[0]);
                        a.hand_eye_ss += s_he.transpose() * s_he;
                        a.intrinsics_ss += s_k.transpose() * s_k;
                        a.depth_ss += s_d * s_d;
                        a
                    },
                )
                .reduce(|| Acc::new(n_frames), Acc::add);
            let share = |g: &SMatrix<f64, 6, 6>, cov: &Matrix6<f64>| g * cov * g.transpose();
            parts[1] = share(&(-hinv * acc.hand_eye), &sources.hand_eye);
            let sr = isotropic_pose(sources.robot.translation_mm, sources.robot.rotation_deg);
            parts[2] = acc.robot.iter().map(|m| share(&(-hinv * m), &sr)).sum();
            let g_k = -hinv * acc.intrinsics;
            parts[3] = g_k * sources.intrinsics * g_k.transpose();
            let g_d = -hinv * acc.depth;
            parts[4] = g_d * g_d.transpose() * sources.depth_scale_sd.powi(2);
            let left = unabsorbed(&acc.hand_eye_ss, &acc.hand_eye, &hinv, &sources.hand_eye)
                + (0..n_frames)
                    .map(|i| unabsorbed(&acc.robot_ss[i], &acc.robot[i], &hinv, &sr))
                    .sum::<f64>()
                + unabsorbed(
                    &acc.intrinsics_ss,
                    &acc.intrinsics,
                    &hinv,
                    &sources.intrinsics,
                )
                + unabsorbed(
                    &nalgebra::Matrix1::new(acc.depth_ss),
                    &acc.depth,
                    &hinv,
                    &nalgebra::Matrix1::new(sources.depth_scale_sd.powi(2)),
                );
            distortion_mm = (left / residuals.len() as f64).sqrt();
            sensitivity = Some(Sensitivity {
                hand_eye: -hinv * acc.hand_eye,
                robot: acc.robot.iter().map(|m| -hinv * m).collect(),
                intrinsics: g_k,
                depth_scale: g_d,
                sources: sources.clone(),
            });
            if !v.depth {
                let recomputed = format!(
                    "from the views that see it within {}° (recomputed)",
                    support::STEREO_MAX_ANGLE_DEG
                );
                let how = match v.patches {
                    Some(_) if own == residuals.len() => {
                        "from the views its patch was matched in".to_string()
                    }
                    Some(_) => format!(
                        "from the views its patch was matched in ({own} of {} points; the \
                         rest {recomputed})",
                        residuals.len()
                    ),
                    None => recomputed,
                };
                assumed.push(format!(
                    "stereo: each point triangulated {how}; its matching error is in the fit, the residuals' spread shared by {:.1} neighbouring points",
                    fit.patch_points
                ));
            }
            if with_views < residuals.len() / 2 {
                assumed.push(format!(
                    "only {with_views} of {} points project into a view that faces them: are the capture's poses those of this cloud?",
                    residuals.len()
                ));
            }
        }
        None => {
            // the whole cloud moves with the camera mount and one robot pose: a rigid motion of
            // the cloud about its centroid (base axes) is the same motion of the registration
            // in CT axes, about `c`, the pairs' centroid
            let mut g = Matrix6::zeros();
            g.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_ct_base);
            g.fixed_view_mut::<3, 3>(3, 3).copy_from(&r_ct_base);
            let rigid = |cov: &Matrix6<f64>| g * cov * g.transpose();
            parts[1] = rigid(&sources.hand_eye);
            parts[2] = rigid(&isotropic_pose(
                sources.robot.translation_mm,
                sources.robot.rotation_deg,
            ));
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
    let budget_mm =
        SourceSplit::from_values(std::array::from_fn(|k| rms(&|t| t.budget_mm.parts()[k].1)));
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
        distortion_mm,
        sensitivity,
    })
}

/// `tr(Σ (SᵀS − Gᵀ H⁻¹ G))`: the expected sum over the pairs of the squared normal
/// displacement a source of covariance `Σ` causes that the rigid re-fit does not absorb (`S`
/// the pairs' normal displacements per unit of the source, `ss = SᵀS`, `g = Σ J S`).
fn unabsorbed<const K: usize>(
    ss: &SMatrix<f64, K, K>,
    g: &SMatrix<f64, 6, K>,
    hinv: &Matrix6<f64>,
    cov: &SMatrix<f64, K, K>,
) -> f64 {
    ((ss - g.transpose() * hinv * g) * cov).trace().max(0.0)
}

/// A frame's poses, with their rotation matrices computed once.
struct Frame {
    base_from_flange: Iso3,
    base_from_cam: Iso3,
    r_base_flange: Matrix3<f64>,
    r_base_cam: Matrix3<f64>,
}

impl Frame {
    fn new(base_from_flange: &Iso3, flange_from_cam: &Iso3) -> Self {
        let base_from_cam = base_from_flange * flange_from_cam;
        Frame {
            base_from_flange: *base_from_flange,
            base_from_cam,
            r_base_flange: base_from_flange.rotation.to_rotation_matrix().into_inner(),
            r_base_cam: base_from_cam.rotation.to_rotation_matrix().into_inner(),
        }
    }
}

/// Running sums of `Σ_j rows_j D_j` per source.
struct Acc {
    hand_eye: Matrix6<f64>,
    robot: Vec<Matrix6<f64>>,
    intrinsics: SMatrix<f64, 6, 9>,
    depth: nalgebra::Vector6<f64>,
    /// `Σ SᵀS` per source, for [`unabsorbed`].
    hand_eye_ss: Matrix6<f64>,
    robot_ss: Vec<Matrix6<f64>>,
    intrinsics_ss: SMatrix<f64, 9, 9>,
    depth_ss: f64,
}

impl Acc {
    fn new(frames: usize) -> Self {
        Acc {
            hand_eye: Matrix6::zeros(),
            robot: vec![Matrix6::zeros(); frames],
            intrinsics: SMatrix::zeros(),
            depth: nalgebra::Vector6::zeros(),
            hand_eye_ss: Matrix6::zeros(),
            robot_ss: vec![Matrix6::zeros(); frames],
            intrinsics_ss: SMatrix::zeros(),
            depth_ss: 0.0,
        }
    }

    fn add(mut self, o: Acc) -> Acc {
        self.hand_eye += o.hand_eye;
        for (a, b) in self.robot.iter_mut().zip(o.robot) {
            *a += b;
        }
        self.intrinsics += o.intrinsics;
        self.depth += o.depth;
        self.hand_eye_ss += o.hand_eye_ss;
        for (a, b) in self.robot_ss.iter_mut().zip(o.robot_ss) {
            *a += b;
        }
        self.intrinsics_ss += o.intrinsics_ss;
        self.depth_ss += o.depth_ss;
        self
    }
}

/// For each point (with its surface normal, base frame), the views that saw it with their
/// normalised weights and the cosine of their direction to the outward normal.
fn visibility(points: &[(Point3, nalgebra::Vector3<f64>)], v: &Views) -> Vec<Vec<Seen>> {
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
        points
            .par_iter()
            .map(|(p, n)| {
                let nb = n * sign;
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
    points
        .par_iter()
        .map(|(p, n)| {
            let nb = n * sign;
            let mut seen: Vec<Seen> = cams
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    let to_cam = c.translation.vector - p.coords;
                    let d = to_cam.norm();
                    let cos = to_cam.dot(&nb) / d.max(1e-9);
                    if cos < 0.17 {
                        return None;
                    }
                    let pc = c.inverse_transform_point(p);
                    let (u, vv) = k.project(&pc)?;
                    ((0.0..w).contains(&u) && (0.0..h).contains(&vv)).then(|| Seen {
                        view: i,
                        weight: cos / (pc.z * pc.z),
                        cos,
                    })
                })
                .collect();
            let total: f64 = seen.iter().map(|s| s.weight).sum();
            for s in &mut seen {
                s.weight /= total;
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
