//! Iterative closest point, point-to-point (Besl & McKay 1992) and point-to-plane
//! (Chen & Medioni 1992), with the mean-distance correspondence rejection of seed `002` and
//! optional robust kernels.
//!
//! Each iteration: (1) move the source by the current estimate; (2) find each point's closest
//! target point within `max_correspondence_mm`; (3) reject pairs farther than a multiple of the
//! mean pair distance; (4) weigh residuals by the kernel; (5) solve for the update (closed form
//! for point-to-point, Gauss–Newton on `n·(p − q)` for point-to-plane); (6) stop when the
//! update is below the tolerances. Sums are taken in fixed chunks, so results do not depend on
//! the thread count.

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Translation3, UnitQuaternion, Vector6};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::result::Fit;
use super::target::closest_all;
use super::target::Correspondence;
use super::{ConvergenceCriteria, Registration, RobustKernel, Target, VerdictThresholds};
use crate::cloud::check_points;
use crate::geometry::point_pair::rotation_from_cross_covariance;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::{Error, Result};

/// The error ICP minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Squared distance between paired points.
    PointToPoint,
    /// Squared distance along the target normal (needs target normals); converges in far
    /// fewer iterations on smooth surfaces.
    PointToPlane,
}

impl crate::choice::Choice for Method {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (
            Method::PointToPoint,
            "point-to-point",
            "Squared distance between paired points",
        ),
        (
            Method::PointToPlane,
            "point-to-plane",
            "Squared distance along the target normal (needs target normals)",
        ),
    ];
}

/// Correspondence rejection applied at every iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Rejection {
    /// Keep every pair within the correspondence distance.
    None,
    /// Reject pairs farther than `factor ×` the mean pair distance (seed `002`).
    MeanMultiple { factor: f64 },
}

/// ICP parameters. Defaults suit a head-sized surface in mm that starts within a few degrees
/// and millimetres of the answer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IcpParams {
    pub method: Method,
    /// Pairs farther apart than this are never formed (mm).
    pub max_correspondence_mm: f64,
    pub rejection: Rejection,
    pub kernel: RobustKernel,
    pub criteria: ConvergenceCriteria,
    pub thresholds: VerdictThresholds,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            method: Method::PointToPlane,
            max_correspondence_mm: 10.0,
            rejection: Rejection::MeanMultiple { factor: 2.5 },
            kernel: RobustKernel::None,
            criteria: ConvergenceCriteria::default(),
            thresholds: VerdictThresholds::default(),
        }
    }
}

impl Rejection {
    /// Rejection beyond `factor ×` the mean pair distance; none for a factor of 0.
    pub fn mean_multiple(factor: f64) -> Rejection {
        if factor == 0.0 {
            Rejection::None
        } else {
            Rejection::MeanMultiple { factor }
        }
    }
}

impl IcpParams {
    /// The options `camreg align` and the Python module's `align` expose, the rest default
    /// (checked when the ICP runs).
    pub fn with_options(
        method: Method,
        max_correspondence_mm: f64,
        rejection_factor: f64,
        kernel: RobustKernel,
        max_iterations: usize,
    ) -> IcpParams {
        IcpParams {
            method,
            max_correspondence_mm,
            rejection: Rejection::mean_multiple(rejection_factor),
            kernel,
            criteria: ConvergenceCriteria {
                max_iterations,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    fn validate(&self) -> Result<()> {
        if !(self.max_correspondence_mm.is_finite() && self.max_correspondence_mm > 0.0) {
            return Err(Error::param(
                "max_correspondence_mm",
                self.max_correspondence_mm,
                "must be a positive length",
            ));
        }
        if let Rejection::MeanMultiple { factor } = self.rejection {
            if !(factor.is_finite() && factor > 0.0) {
                return Err(Error::param("rejection factor", factor, "must be positive"));
            }
        }
        if self.criteria.max_iterations == 0 {
            return Err(Error::param(
                "max_iterations",
                0,
                "needs at least one iteration",
            ));
        }
        self.kernel.validate()
    }
}

/// No partner last time.
const NO_HINT: u32 = u32::MAX;

/// The hint stored for a source point, if any.
pub(crate) fn hint(h: u32) -> Option<usize> {
    (h != NO_HINT).then_some(h as usize)
}

/// Relative size of the smallest to the largest eigenvalue of the scaled normal equations
/// below which the problem is called degenerate.
const DEGENERACY_RATIO: f64 = 1e-6;
/// Pairs summed per chunk (fixed, so the floating-point sum order is fixed).
const CHUNK: usize = 2048;

struct Pair {
    p: Point3,
    q: Point3,
    n: Vector3,
    d: f64,
}

/// Registers `source` to `target` starting from `init` (`T_target_source`).
///
/// Errors on invalid parameters, an empty or non-finite source, a point-to-plane request on a
/// target without normals, and when too few pairs are found (no overlap under the current
/// estimate). Not converging is not an error: it is reported in the result.
pub fn icp(
    source: &[Point3],
    target: &dyn Target,
    init: &Iso3,
    params: &IcpParams,
) -> Result<Registration> {
    icp_with_partners(source, target, init, params).map(|(r, _)| r)
}

/// [`icp`], also returning the final partners: each source point that has one, moved by the
/// result (`T · s`), with its closest target point (the pass that scores the result, so
/// residuals need no second search).
pub fn icp_with_partners(
    source: &[Point3],
    target: &dyn Target,
    init: &Iso3,
    params: &IcpParams,
) -> Result<(Registration, Vec<(Point3, Correspondence)>)> {
    params.validate()?;
    check_points(source, "source cloud", 1)?;
    if params.method == Method::PointToPlane && !target.has_normals() {
        return Err(Error::invalid(
            "target",
            "point-to-plane ICP needs target normals; estimate them (camreg cloud normals) or use point-to-point",
        ));
    }
    let min_pairs = match params.method {
        Method::PointToPoint => 3,
        Method::PointToPlane => 6,
    };
    if source.len() < min_pairs {
        return Err(Error::invalid(
            "source cloud",
            format!(
                "{} points; {} ICP needs at least {min_pairs}",
                source.len(),
                crate::choice::name_of(params.method)
            ),
        ));
    }
    let scale = source_radius(source).max(1.0);
    // work in a spatially coherent order: neighbouring queries touch the same tree nodes
    let order = crate::cloud::spatial_order(source);
    let source: Vec<Point3> = order.iter().map(|&i| source[i]).collect();
    let mut hints = vec![NO_HINT; source.len()];
    let mut t = *init;
    let (mut converged, mut degenerate) = (false, false);
    let mut history = Vec::new();
    let mut iterations = 0;
    for it in 1..=params.criteria.max_iterations {
        iterations = it;
        let found: Vec<Option<(Pair, u32)>> = closest_all(
            target,
            &source,
            &t,
            params.max_correspondence_mm,
            Some(&hints),
        )
        .into_iter()
        .zip(&source)
        .map(|(c, s)| {
            c.map(|c| {
                let pair = Pair {
                    p: t * s,
                    q: c.point,
                    n: c.normal.unwrap_or_else(Vector3::zeros),
                    d: c.distance,
                };
                (pair, c.index as u32)
            })
        })
        .collect();
        let mut pairs = Vec::with_capacity(found.len());
        for (h, f) in hints.iter_mut().zip(found) {
            match f {
                Some((pair, idx)) => {
                    *h = idx;
                    pairs.push(pair);
                }
                None => *h = NO_HINT,
            }
        }
        let partnered = pairs.len();
        if let Rejection::MeanMultiple { factor } = params.rejection {
            let mean = pairs.iter().map(|x| x.d).sum::<f64>() / pairs.len().max(1) as f64;
            pairs.retain(|x| x.d <= factor * mean);
        }
        if pairs.len() < min_pairs {
            return Err(Error::Numerical {
                what: "ICP",
                message: format!(
                    "{} pairs at iteration {it}, {} ICP needs {min_pairs} ({partnered} of {} \
                     source points have a target point within {} mm before the rejection): \
                     source and target do not overlap under the current estimate",
                    pairs.len(),
                    crate::choice::name_of(params.method),
                    source.len(),
                    params.max_correspondence_mm,
                ),
            });
        }
        history.push((pairs.iter().map(|x| x.d * x.d).sum::<f64>() / pairs.len() as f64).sqrt());
        let (delta, deg) = match params.method {
            Method::PointToPoint => (point_to_point_step(&pairs, &params.kernel), false),
            Method::PointToPlane => point_to_plane_step(&pairs, &params.kernel, scale)?,
        };
        degenerate = deg;
        t = delta * t;
        if params
            .criteria
            .is_converged(delta.rotation.angle(), delta.translation.vector.norm())
        {
            converged = true;
            break;
        }
    }
    let partners: Vec<(Point3, Correspondence)> = closest_all(
        target,
        &source,
        &t,
        params.max_correspondence_mm,
        Some(&hints),
    )
    .into_iter()
    .zip(&source)
    .filter_map(|(c, s)| c.map(|c| (t * s, c)))
    .collect();
    let distances: Vec<f64> = partners.iter().map(|(_, c)| c.distance).collect();
    let fit = Fit::of_distances(&distances, source.len());
    let registration = Registration {
        target_from_source: t,
        fitness: fit.fitness,
        inlier_rmse_mm: fit.inlier_rmse_mm,
        correspondences: fit.inliers,
        iterations,
        converged,
        degenerate,
        verdict: Registration::judge(
            &fit,
            converged,
            degenerate,
            params.max_correspondence_mm,
            &params.thresholds,
        ),
        max_correspondence_mm: params.max_correspondence_mm,
        rmse_history_mm: history,
    };
    Ok((registration, partners))
}

/// RMS distance of the source from its centroid: the lever arm that makes rotation and
/// translation comparable in the degeneracy test.
fn source_radius(source: &[Point3]) -> f64 {
    let n = source.len() as f64;
    let c = source.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    (source
        .iter()
        .map(|p| (p.coords - c).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
}

/// Weighted closed-form rigid update mapping the `p` onto the `q`.
fn point_to_point_step(pairs: &[Pair], kernel: &RobustKernel) -> Iso3 {
    // chunk sums: (Σw, Σw p, Σw q, Σw q pᵀ)
    let parts: Vec<(f64, Vector3, Vector3, Matrix3<f64>)> = pairs
        .par_chunks(CHUNK)
        .map(|ch| {
            ch.iter().fold(
                (0.0, Vector3::zeros(), Vector3::zeros(), Matrix3::zeros()),
                |(w, sp, sq, sqp), x| {
                    let wi = kernel.weight(x.d);
                    (
                        w + wi,
                        sp + wi * x.p.coords,
                        sq + wi * x.q.coords,
                        sqp + wi * x.q.coords * x.p.coords.transpose(),
                    )
                },
            )
        })
        .collect();
    let (w, sp, sq, sqp) = parts.into_iter().fold(
        (0.0, Vector3::zeros(), Vector3::zeros(), Matrix3::zeros()),
        |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3),
    );
    if w <= 0.0 {
        return Iso3::identity();
    }
    let (mp, mq) = (sp / w, sq / w);
    let sigma = sqp / w - mq * mp.transpose();
    let (r, _) = rotation_from_cross_covariance(&sigma);
    let rot = UnitQuaternion::from_matrix(&r);
    Iso3::from_parts(Translation3::from(mq - rot * mp), rot)
}

/// One Gauss–Newton step on `r = n·(p − q)`, Jacobian `[p × n, n]` for the update
/// `p' = p + ω × p + t`. Returns the update and whether the system was degenerate.
fn point_to_plane_step(pairs: &[Pair], kernel: &RobustKernel, scale: f64) -> Result<(Iso3, bool)> {
    let parts: Vec<(Matrix6<f64>, Vector6<f64>)> = pairs
        .par_chunks(CHUNK)
        .map(|ch| {
            ch.iter()
                .fold((Matrix6::zeros(), Vector6::zeros()), |(h, g), x| {
                    let r = x.n.dot(&(x.p - x.q));
                    let c = x.p.coords.cross(&x.n);
                    let j = Vector6::new(c.x, c.y, c.z, x.n.x, x.n.y, x.n.z);
                    let w = kernel.weight(r);
                    (h + w * j * j.transpose(), g + w * r * j)
                })
        })
        .collect();
    let (h, g) = parts
        .into_iter()
        .fold((Matrix6::zeros(), Vector6::zeros()), |a, b| {
            (a.0 + b.0, a.1 + b.1)
        });
    // scale rotation by the lever arm so both blocks are in mm before judging the rank
    let d = Vector6::new(1.0 / scale, 1.0 / scale, 1.0 / scale, 1.0, 1.0, 1.0);
    let hs = Matrix6::from_diagonal(&d) * h * Matrix6::from_diagonal(&d);
    let gs = d.component_mul(&g);
    let eig = SymmetricEigen::new(hs);
    let (lo, hi) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if !(hi.is_finite() && hi > 0.0) {
        return Err(Error::Numerical {
            what: "ICP",
            message: "normal equations are zero or not finite".into(),
        });
    }
    let degenerate = lo < DEGENERACY_RATIO * hi;
    // pseudo-inverse: directions with no information are left unchanged
    let mut xs = Vector6::zeros();
    for k in 0..6 {
        let lam = eig.eigenvalues[k];
        if lam >= DEGENERACY_RATIO * hi {
            let v = eig.eigenvectors.column(k);
            xs -= v * (v.dot(&gs) / lam);
        }
    }
    let x = d.component_mul(&xs);
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
    Ok((
        Iso3::from_parts(Translation3::new(x[3], x[4], x[5]), rot),
        degenerate,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::uv_sphere;
    use crate::register::{CloudTarget, MeshTarget, Verdict};

    fn perturbation() -> Iso3 {
        Iso3::new(
            Vector3::new(3.0, -2.0, 3.0),
            Vector3::new(0.03, -0.05, 0.04),
        )
    }

    /// An egg-shaped surface (no rotational symmetry) to register.
    fn egg() -> crate::mesh::TriangleMesh {
        let mut m = uv_sphere(Point3::origin(), 1.0, 40, 80);
        for v in m.vertices.iter_mut() {
            let z = v.z;
            *v = Point3::new(
                v.x * 70.0 * (1.0 + 0.2 * z),
                v.y * 55.0,
                z * 90.0 + 10.0 * v.x * v.x,
            );
        }
        m
    }

    #[test]
    fn point_to_plane_against_a_mesh_recovers_the_truth() {
        let mesh = egg();
        let target = MeshTarget::new(&mesh).unwrap();
        let truth = Iso3::identity();
        let src = mesh.sample_surface(5000, 1).unwrap().points;
        let init = perturbation();
        let src_moved: Vec<Point3> = src.iter().map(|p| init.inverse() * p).collect();
        let reg = icp(
            &src_moved,
            &target,
            &Iso3::identity(),
            &IcpParams::default(),
        )
        .unwrap();
        let err = reg.target_from_source * init.inverse() * truth.inverse();
        assert!(
            err.rotation.angle() < 1e-6 && err.translation.vector.norm() < 1e-4,
            "{err}"
        );
        assert!(reg.converged && reg.verdict == Verdict::Ok && reg.fitness > 0.999);
    }

    #[test]
    fn point_to_point_against_a_mesh_recovers_the_truth() {
        let mesh = egg();
        let target = MeshTarget::new(&mesh).unwrap();
        let src = mesh.sample_surface(3000, 3).unwrap().points;
        let init = perturbation();
        let src_moved: Vec<Point3> = src.iter().map(|p| init.inverse() * p).collect();
        let params = IcpParams {
            method: Method::PointToPoint,
            criteria: ConvergenceCriteria {
                max_iterations: 1000,
                ..Default::default()
            },
            ..Default::default()
        };
        let reg = icp(&src_moved, &target, &Iso3::identity(), &params).unwrap();
        let err = reg.target_from_source * init.inverse();
        assert!(reg.converged, "{} iterations", reg.iterations);
        assert!(
            err.rotation.angle().to_degrees() < 0.01 && err.translation.vector.norm() < 0.01,
            "{err}"
        );
    }

    #[test]
    fn point_to_plane_against_a_cloud_with_normals() {
        let mesh = egg();
        let target = CloudTarget::new(&mesh.sample_surface(100_000, 2).unwrap()).unwrap();
        let src = mesh.sample_surface(5000, 3).unwrap().points;
        let init = perturbation();
        let src_moved: Vec<Point3> = src.iter().map(|p| init.inverse() * p).collect();
        let reg = icp(
            &src_moved,
            &target,
            &Iso3::identity(),
            &IcpParams::default(),
        )
        .unwrap();
        let err = reg.target_from_source * init.inverse();
        assert!(
            err.rotation.angle().to_degrees() < 0.05 && err.translation.vector.norm() < 0.1,
            "{err}"
        );
        assert_eq!(reg.verdict, Verdict::Ok);
    }

    #[test]
    fn errors_and_degeneracy() {
        let plane: Vec<Point3> = (0..400)
            .map(|i| Point3::new((i % 20) as f64, (i / 20) as f64, 0.0))
            .collect();
        let mut cloud = crate::cloud::PointCloud::from_points(plane.clone());
        let bare = CloudTarget::new(&cloud).unwrap();
        let e = icp(&plane, &bare, &Iso3::identity(), &IcpParams::default()).unwrap_err();
        assert!(e.to_string().contains("normals"), "{e}");
        cloud.normals = Some(vec![Vector3::z(); 400]);
        let target = CloudTarget::new(&cloud).unwrap();
        // a plane on a plane slides: flagged as degenerate, so not "ok"
        let reg = icp(
            &plane,
            &target,
            &Iso3::translation(0.3, 0.2, 0.5),
            &IcpParams::default(),
        )
        .unwrap();
        assert!(reg.degenerate && reg.verdict != Verdict::Ok);
        // far away: no overlap is an error that says so
        let e = icp(
            &plane,
            &target,
            &Iso3::translation(0.0, 0.0, 500.0),
            &IcpParams::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("do not overlap"), "{e}");
        // fewer source points than the method's pairs: said before any search
        let e = icp(
            &plane[..4],
            &target,
            &Iso3::identity(),
            &IcpParams::default(),
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("4 points; point-to-plane ICP needs at least 6"),
            "{e}"
        );
        let bad = IcpParams {
            max_correspondence_mm: f64::NAN,
            ..Default::default()
        };
        assert!(icp(&plane, &target, &Iso3::identity(), &bad).is_err());
        assert!(icp(&[], &target, &Iso3::identity(), &IcpParams::default()).is_err());
    }
}
