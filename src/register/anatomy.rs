//! Is this the patient of this CT? A surface fit can look excellent on the wrong anatomy: a
//! left-right mirrored CT fits a head to a fraction of a millimetre, another patient's head to
//! a millimetre or two, and fitness saturates near 1 for both. These checks put the fit beside
//! what the cloud itself says it should be:
//! - **noise floor**: the scatter of the cloud about smooth local surfaces (a plane, then a
//!   quadric in its frame, fitted to each point's neighbours) is the residual a right CT leaves;
//!   a fit residual well above it is a surface that is not this one;
//! - **structure**: the signed residuals of a right fit average to zero everywhere; averaged
//!   over regions of the head (and over its left and right halves) they show where the shapes
//!   differ;
//! - **mirror**: the CT reflected about its own plane of symmetry is registered from the found
//!   pose; when it fits clearly better, the CT (or the camera set-up) is mirrored;
//! - **moved** ([`view_groups`]): the views taken before and after the middle of the capture
//!   registered separately must agree within their own error budgets.
//!
//! Written here: no crate checks a registration's anatomy.

use rayon::prelude::*;
use serde::Serialize;

use super::icp::{icp, IcpParams};
use super::target::MeshTarget;
use crate::cloud::KdTree;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::mesh::TriangleMesh;
use crate::metrics::PlaneResidual;
use crate::{Error, Result};

/// When the checks call a registration wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AnatomyParams {
    /// Radius of the neighbourhoods the noise floor is fitted in (mm).
    pub floor_radius_mm: f64,
    /// A residual beyond the noise floor larger than this (mm, RMS) is a surface mismatch ...
    pub max_excess_mm: f64,
    /// ... when the residual is also at least this multiple of the floor.
    pub min_floor_ratio: f64,
    /// Edge of the cubes the signed residuals are averaged in (mm).
    pub region_mm: f64,
    /// Point-weighted RMS of the regions' mean signed residual above this (mm) is a shape
    /// mismatch.
    pub max_systematic_mm: f64,
    /// The mirrored CT must lower the fit's RMS residual by at least this share (and by
    /// `max_excess_mm / 4`) to be called the better fit.
    pub mirror_gain: f64,
    /// Views before and after the middle of the capture may disagree at a target by this
    /// much (mm) beyond what their budgets allow ...
    pub moved_min_mm: f64,
    /// ... and by this multiple of the combined 95 % bound of the two groups.
    pub moved_bound_factor: f64,
    /// The reconstruction's expected distortion (from the error budget) is allowed for at
    /// this multiple (its realised size varies as a few-degree-of-freedom draw does).
    pub distortion_factor: f64,
}

impl Default for AnatomyParams {
    fn default() -> Self {
        AnatomyParams {
            floor_radius_mm: 6.0,
            max_excess_mm: 0.5,
            min_floor_ratio: 2.0,
            region_mm: 30.0,
            max_systematic_mm: 0.35,
            mirror_gain: 0.15,
            moved_min_mm: 1.0,
            moved_bound_factor: 2.0,
            distortion_factor: 3.0,
        }
    }
}

impl AnatomyParams {
    pub fn validate(&self) -> Result<()> {
        for (name, v, lo, hi) in [
            ("floor_radius_mm", self.floor_radius_mm, 0.5, 100.0),
            ("max_excess_mm", self.max_excess_mm, 0.0, 100.0),
            ("min_floor_ratio", self.min_floor_ratio, 1.0, 100.0),
            ("region_mm", self.region_mm, 1.0, 1000.0),
            ("max_systematic_mm", self.max_systematic_mm, 0.0, 100.0),
            ("mirror_gain", self.mirror_gain, 0.0, 1.0),
            ("moved_min_mm", self.moved_min_mm, 0.0, 1000.0),
            ("moved_bound_factor", self.moved_bound_factor, 0.0, 100.0),
            ("distortion_factor", self.distortion_factor, 0.0, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(Error::param(name, v, format!("must lie in [{lo}, {hi}]")));
            }
        }
        Ok(())
    }
}

/// The noise of a cloud about its own smooth surface.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct NoiseFloor {
    /// Standard deviation of a point about the local surface (mm): the median over the sampled
    /// neighbourhoods, each corrected for the six fitted parameters.
    pub sd_mm: f64,
    /// Neighbourhoods that had enough points to fit.
    pub neighbourhoods: usize,
}

/// The noise floor of `points` from local quadric fits in neighbourhoods of `radius_mm`, at up
/// to `max_samples` points spread through the cloud.
pub fn noise_floor(points: &[Point3], radius_mm: f64, max_samples: usize) -> Result<NoiseFloor> {
    crate::cloud::check_points(points, "cloud for the noise floor", 20)?;
    let tree = KdTree::new(points)?;
    let step = (points.len() / max_samples.max(1)).max(1);
    let mut v: Vec<f64> = (0..points.len())
        .step_by(step)
        .collect::<Vec<_>>()
        .par_iter()
        .filter_map(|&i| {
            let nb: Vec<Point3> = tree
                .within(&points[i], radius_mm)
                .into_iter()
                .map(|(j, _)| points[j])
                .collect();
            quadric_variance(&nb)
        })
        .collect();
    if v.len() < 10 {
        return Err(Error::invalid(
            "cloud",
            format!(
                "only {} neighbourhoods of {radius_mm} mm hold enough points for a surface fit: too sparse for a noise floor",
                v.len()
            ),
        ));
    }
    v.sort_by(f64::total_cmp);
    Ok(NoiseFloor {
        sd_mm: v[v.len() / 2].sqrt(),
        neighbourhoods: v.len(),
    })
}

/// Residual variance (dof-corrected) of `w = a u² + b uv + c v² + d u + e v + f` fitted to the
/// points in the frame of their best plane; `None` for fewer than 12 points or a degenerate fit.
fn quadric_variance(nb: &[Point3]) -> Option<f64> {
    if nb.len() < 12 {
        return None;
    }
    let n = nb.len() as f64;
    let c = nb.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = nb.iter().fold(nalgebra::Matrix3::zeros(), |a, p| {
        let d = p.coords - c;
        a + d * d.transpose()
    });
    let e = nalgebra::SymmetricEigen::new(cov);
    let mut idx = [0, 1, 2];
    idx.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    let (w_ax, u_ax, v_ax) = (
        e.eigenvectors.column(idx[0]).into_owned(),
        e.eigenvectors.column(idx[2]).into_owned(),
        e.eigenvectors.column(idx[1]).into_owned(),
    );
    let mut ata = nalgebra::Matrix6::<f64>::zeros();
    let mut atb = nalgebra::Vector6::<f64>::zeros();
    let rows: Vec<(nalgebra::Vector6<f64>, f64)> = nb
        .iter()
        .map(|p| {
            let d = p.coords - c;
            let (u, v, w) = (d.dot(&u_ax), d.dot(&v_ax), d.dot(&w_ax));
            (nalgebra::Vector6::new(u * u, u * v, v * v, u, v, 1.0), w)
        })
        .collect();
    for (a, w) in &rows {
        ata += a * a.transpose();
        atb += a * *w;
    }
    let x = ata.cholesky()?.solve(&atb);
    let rss: f64 = rows.iter().map(|(a, w)| (w - a.dot(&x)).powi(2)).sum();
    Some(rss / (n - 6.0))
}

/// The CT skin reflected about its own plane of symmetry, as a second target.
pub struct MirroredCt {
    pub target: MeshTarget,
    /// RMS distance (mm) of the reflected skin to the skin once aligned: how far from
    /// symmetric the head is. Near the cloud's noise the mirror test cannot decide.
    pub asymmetry_mm: f64,
}

impl MirroredCt {
    /// Reflects `skin` about the plane through its centroid normal to the CT's left-right
    /// axis (LPS x), then aligns the reflection to the skin by ICP, so that the reflection acts
    /// about the head's own mid-sagittal plane whatever its tilt in the scanner.
    pub fn new(skin: &TriangleMesh, skin_target: &MeshTarget) -> Result<MirroredCt> {
        skin.validate("CT skin mesh")?;
        let n = skin.vertices.len() as f64;
        let c = skin
            .vertices
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / n;
        let reflected = TriangleMesh {
            vertices: skin
                .vertices
                .iter()
                .map(|p| Point3::new(2.0 * c.x - p.x, p.y, p.z))
                .collect(),
            // a reflection turns the winding: swap two corners to keep normals outward
            faces: skin.faces.iter().map(|f| [f[0], f[2], f[1]]).collect(),
            vertex_normals: None,
        };
        // the reflection only has to start the cloud's own ICP near the mirrored optimum:
        // a coarse alignment on a sample is enough
        let step = (reflected.vertices.len() / 1500).max(1);
        let sample: Vec<Point3> = reflected.vertices.iter().step_by(step).copied().collect();
        let mut pose = Iso3::identity();
        let mut asymmetry_mm = f64::NAN;
        for d in [30.0, 8.0] {
            let r = icp(
                &sample,
                skin_target,
                &pose,
                &IcpParams {
                    max_correspondence_mm: d,
                    criteria: super::ConvergenceCriteria {
                        max_iterations: 30,
                        rotation_tolerance_rad: 1e-4,
                        translation_tolerance_mm: 1e-2,
                    },
                    ..Default::default()
                },
            )?;
            pose = r.target_from_source;
            asymmetry_mm = r.inlier_rmse_mm;
        }
        let mirrored = reflected.transformed(&pose);
        let target = MeshTarget::new(&mirrored)?;
        Ok(MirroredCt {
            target,
            asymmetry_mm,
        })
    }
}

/// What the residual says about the anatomy.
#[derive(Debug, Clone, Serialize)]
pub struct AnatomyCheck {
    pub noise_floor_mm: f64,
    /// Robust sd of the fit's signed point-to-plane residuals (1.4826 · MAD, mm).
    pub residual_sd_mm: f64,
    /// The residual beyond the floor, `√(sd² − floor²)` (mm).
    pub excess_mm: f64,
    /// Point-weighted RMS of the mean signed residual of the regions (mm), and how many
    /// regions held enough points.
    pub systematic_mm: f64,
    pub regions: usize,
    /// Mean signed residual of the left half (LPS +x) minus the right half (mm).
    pub left_minus_right_mm: f64,
    /// The RMS distortion of the reconstruction the error budget expects (mm), allowed for.
    pub distortion_mm: f64,
    /// The mirror test, when the CT's reflection was prepared.
    pub mirror: Option<MirrorTest>,
    /// The view-group test (captures only).
    pub moved: Option<MovedTest>,
    /// What the checks found wrong, in words.
    pub findings: Vec<String>,
    /// `mirrored`, `anatomy_mismatch` or `moved` when a check failed.
    pub verdict: Option<String>,
}

/// The fit of the CT against the fit of its reflection, from the same pose on the same points.
#[derive(Debug, Clone, Serialize)]
pub struct MirrorTest {
    pub asymmetry_mm: f64,
    pub rmse_mm: f64,
    pub fitness: f64,
    pub mirrored_rmse_mm: f64,
    pub mirrored_fitness: f64,
    pub mirrored_better: bool,
}

/// The registrations of the early and the late views.
#[derive(Debug, Clone, Serialize)]
pub struct MovedTest {
    /// Frames in each group (capture order).
    pub groups: [usize; 2],
    /// Largest distance between the two groups' registrations at a target (mm), and what
    /// their error budgets allow there.
    pub disagreement_mm: f64,
    pub allowed_mm: f64,
    pub target: String,
    pub fitness: [f64; 2],
    /// Robust sd of each group's own signed residuals (mm): a group that alone does not fit
    /// the CT points at the anatomy, not at a motion.
    pub residual_sd_mm: [f64; 2],
    /// The groups disagree beyond what their budgets allow.
    pub moved: bool,
}

/// Checks the fit `residuals` (points in CT, CT normals, signed residuals) of a registration:
/// noise floor, residual structure and, given the reflected CT, the mirror test: `head_points`
/// (base frame, those `fine` registered against `target`) registered to the reflection from
/// `fine`'s pose with the same parameters.
pub fn check(
    residuals: &[PlaneResidual],
    head_points: &[Point3],
    fine: &super::Registration,
    fine_params: &IcpParams,
    target: &MeshTarget,
    mirrored: Option<&MirroredCt>,
    p: &AnatomyParams,
) -> Result<AnatomyCheck> {
    p.validate()?;
    if residuals.len() < 50 {
        return Err(Error::invalid(
            "registration",
            format!(
                "{} point pairs, too few to check the anatomy",
                residuals.len()
            ),
        ));
    }
    let pts: Vec<Point3> = residuals.iter().map(|r| r.0).collect();
    let floor = noise_floor(&pts, p.floor_radius_mm, 3000)?;
    let signed: Vec<f64> = residuals.iter().map(|r| r.2).collect();
    let residual_sd_mm = robust_sd(&signed);
    let excess_mm = (residual_sd_mm.powi(2) - floor.sd_mm.powi(2))
        .max(0.0)
        .sqrt();
    // regions: cubes of `region_mm` in CT
    let mut cells: std::collections::HashMap<[i64; 3], (f64, usize)> = Default::default();
    for (q, _, r) in residuals {
        let k = [q.x, q.y, q.z].map(|v| (v / p.region_mm).floor() as i64);
        let e = cells.entry(k).or_insert((0.0, 0));
        e.0 += r;
        e.1 += 1;
    }
    let full: Vec<(f64, usize)> = cells.into_values().filter(|c| c.1 >= 30).collect();
    let total: usize = full.iter().map(|c| c.1).sum();
    let systematic_mm = if total == 0 {
        0.0
    } else {
        (full
            .iter()
            .map(|(s, n)| (s / *n as f64).powi(2) * *n as f64)
            .sum::<f64>()
            / total as f64)
            .sqrt()
    };
    let mut xs: Vec<f64> = pts.iter().map(|q| q.x).collect();
    xs.sort_by(f64::total_cmp);
    let mid = xs[xs.len() / 2];
    let mean_of = |left: bool| {
        let v: Vec<f64> = residuals
            .iter()
            .filter(|r| (r.0.x > mid) == left)
            .map(|r| r.2)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let left_minus_right_mm = mean_of(true) - mean_of(false);

    let mirror = match mirrored {
        Some(m) => {
            // both fits on the same sample of the head points (a third is plenty to compare)
            let sample: Vec<Point3> = head_points.iter().step_by(3).copied().collect();
            let a = icp(&sample, &m.target, &fine.target_from_source, fine_params)?;
            let o = super::evaluate(
                &sample,
                target,
                &fine.target_from_source,
                fine_params.max_correspondence_mm,
            );
            Some(MirrorTest {
                asymmetry_mm: m.asymmetry_mm,
                rmse_mm: o.inlier_rmse_mm,
                fitness: o.fitness,
                mirrored_rmse_mm: a.inlier_rmse_mm,
                mirrored_fitness: a.fitness,
                mirrored_better: false,
            })
        }
        None => None,
    };
    let mut c = AnatomyCheck {
        noise_floor_mm: floor.sd_mm,
        residual_sd_mm,
        excess_mm,
        systematic_mm,
        regions: full.len(),
        left_minus_right_mm,
        distortion_mm: 0.0,
        mirror,
        moved: None,
        findings: Vec::new(),
        verdict: None,
    };
    c.judge(0.0, p);
    Ok(c)
}

impl AnatomyCheck {
    /// Judges the figures, allowing for a reconstruction expected to be bent out of shape by
    /// `distortion_mm` (RMS, from the error budget's sources: views that disagree leave a
    /// residual structure of their own); sets `findings` and `verdict`.
    pub fn judge(&mut self, distortion_mm: f64, p: &AnatomyParams) {
        self.distortion_mm = distortion_mm;
        let bent = p.distortion_factor * distortion_mm;
        let mut findings = Vec::new();
        let mut verdict = None;
        if let Some(m) = &mut self.mirror {
            m.mirrored_better = m.mirrored_fitness >= m.fitness - 0.02
                && m.mirrored_rmse_mm < (1.0 - p.mirror_gain) * m.rmse_mm
                && m.rmse_mm - m.mirrored_rmse_mm > p.max_excess_mm / 4.0;
            if m.mirrored_better {
                findings.push(format!(
                    "the CT reflected left to right fits the cloud better (RMSE {:.2} mm, fitness {:.3}) than the CT as given ({:.2} mm, {:.3}): the CT or the camera set-up is mirrored",
                    m.mirrored_rmse_mm, m.mirrored_fitness, m.rmse_mm, m.fitness
                ));
                verdict = Some("mirrored".to_string());
            }
        }
        let allowed = p.max_excess_mm.hypot(bent);
        let unexplained = |sd: f64| {
            (sd.powi(2) - self.noise_floor_mm.powi(2)).max(0.0).sqrt() > allowed
                && sd > p.min_floor_ratio * self.noise_floor_mm
        };
        let residual = unexplained(self.residual_sd_mm);
        if residual {
            findings.push(format!(
                "the fit's residual ({:.2} mm sd) is {:.1}× the cloud's own noise floor ({:.2} mm): {:.2} mm RMS of the surface is not explained by noise{}; is this the patient of this CT?",
                self.residual_sd_mm,
                self.residual_sd_mm / self.noise_floor_mm.max(1e-9),
                self.noise_floor_mm,
                self.excess_mm,
                if bent > 0.0 { format!(" or by the {distortion_mm:.2} mm the calibration can bend the reconstruction") } else { String::new() }
            ));
        }
        let systematic = self.systematic_mm > p.max_systematic_mm.hypot(bent);
        if systematic {
            findings.push(format!(
                "the signed residuals differ by region ({:.2} mm RMS over {} regions of {} mm, left − right {:+.2} mm): the shapes differ, not just the noise",
                self.systematic_mm, self.regions, p.region_mm, self.left_minus_right_mm
            ));
        }
        // a patient who moved also leaves a blended surface: name the cause, not the symptom,
        // when each group alone fits the CT (a wrong head fits neither)
        if let Some(m) = self.moved.as_ref().filter(|m| m.moved) {
            let groups_fit = !m.residual_sd_mm.iter().any(|&sd| unexplained(sd));
            findings.push(format!(
                "the first {} and the last {} views register {:.2} mm apart at {} (their error budgets allow {:.2} mm){}",
                m.groups[0],
                m.groups[1],
                m.disagreement_mm,
                m.target,
                m.allowed_mm,
                if groups_fit {
                    ": the patient moved during the capture"
                } else {
                    ", and neither part alone fits the CT"
                }
            ));
            if groups_fit {
                verdict.get_or_insert_with(|| "moved".to_string());
            }
        }
        let group_mismatch = self.moved.as_ref().is_some_and(|m| m.moved);
        if residual || systematic || group_mismatch {
            verdict.get_or_insert_with(|| "anatomy_mismatch".to_string());
        }
        self.findings = findings;
        self.verdict = verdict;
    }
}

/// 1.4826 × the median absolute deviation from the median: the sd of Gaussian data, unmoved by
/// a minority of outliers.
pub fn robust_sd(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let med = s[s.len() / 2];
    let mut d: Vec<f64> = s.iter().map(|x| (x - med).abs()).collect();
    d.sort_by(f64::total_cmp);
    1.4826 * d[d.len() / 2]
}

/// The views of one part of the capture: their cloud (base frame), the cameras it was made
/// with (the part's own for a fusion; every view of the capture for the stereo, whose patches
/// are matched across the parts), the capture frame of the first of those cameras, and how many
/// frames the part has.
pub struct ViewGroup<'a> {
    pub cloud: &'a crate::cloud::PointCloud,
    pub views: &'a super::budget::Views,
    pub first_frame: usize,
    pub frames: usize,
}

/// Registers each group's head points from the whole capture's pose `reg` and compares the
/// two registrations at the targets (CT) against what the groups' error budgets allow for
/// their difference (the sources both share move both alike and cancel; [`budget::difference_at`]):
/// a patient who moved between the groups' views shows as a disagreement beyond it.
///
/// [`budget::difference_at`]: super::budget::difference_at
pub fn view_groups(
    groups: [ViewGroup<'_>; 2],
    reg: &super::pipeline::HeadRegistration,
    skin: &MeshTarget,
    uncertainty: Option<&crate::uncertainty::CaptureUncertainty>,
    targets: &[(String, Point3)],
    pp: &super::pipeline::PipelineParams,
) -> Result<MovedTest> {
    use super::budget::{budget, Sources};
    pp.anatomy.validate()?;
    if targets.is_empty() {
        return Err(Error::invalid("view groups", "no targets to compare at"));
    }
    let base_from_ct = reg.ct_from_base.inverse();
    let head: Vec<Point3> = reg.residuals.iter().map(|r| base_from_ct * r.0).collect();
    let tree = KdTree::new(&head)?;
    let (lo, hi) = crate::cloud::bounds(&head).ok_or(Error::invalid(
        "registration",
        "no residual pairs to take the head from",
    ))?;
    let positions: Vec<Point3> = targets.iter().map(|t| t.1).collect();
    let mut fits = Vec::new();
    for (k, g) in groups.iter().enumerate() {
        let leaves = crate::cloud::downsample::leaf_centroids(g.cloud, pp.fine_voxel_mm)?;
        // the group's share of the head the whole capture registered (its bounding box first:
        // most of the table is outside it)
        let reach = 2.0 * pp.fine_voxel_mm;
        let pts: Vec<Point3> = leaves
            .points
            .into_par_iter()
            .filter(|q| {
                (0..3).all(|i| q[i] >= lo[i] - reach && q[i] <= hi[i] + reach)
                    && tree.nearest(q).1 <= reach
            })
            .collect();
        if pts.len() < 100 {
            return Err(Error::invalid(
                format!("view group {}", k + 1),
                format!(
                    "its {} frames see only {} points of the head",
                    g.frames,
                    pts.len()
                ),
            ));
        }
        let (r, partners) = super::icp::icp_with_partners(&pts, skin, &reg.ct_from_base, &pp.fine)?;
        let residuals = crate::metrics::partner_residuals(&partners);
        let fit = super::predict::predict_error(&residuals, &positions)?;
        let sources = Sources::resolve(uncertainty, Some(g.views));
        let b = budget(
            &r.target_from_source,
            &fit,
            &residuals,
            Some(g.views),
            &sources,
            targets,
        )?;
        let sd = robust_sd(&residuals.iter().map(|r| r.2).collect::<Vec<_>>());
        fits.push((r, b, g.frames, sd));
    }
    let (ra, ba, na, sa) = &fits[0];
    let (rb, bb, nb, sb) = &fits[1];
    let (oa, ob) = (groups[0].first_frame, groups[1].first_frame);
    let (ia, ib) = (
        ra.target_from_source.inverse(),
        rb.target_from_source.inverse(),
    );
    let a = &pp.anatomy;
    let mut worst: Option<(f64, f64, f64, String)> = None;
    for (i, (name, t)) in targets.iter().enumerate() {
        let d = (ia * t - ib * t).norm();
        // the 95 % bound of the difference; without the views' sensitivities, the two bounds
        // as if independent
        let bound = super::budget::difference_at(ba, oa, bb, ob, t).map_or_else(
            || {
                ba.per_target[i]
                    .bound95_mm
                    .hypot(bb.per_target[i].bound95_mm)
            },
            |c| crate::uncertainty::norm_quantile95(&c),
        );
        let allowed = a.moved_min_mm.max(a.moved_bound_factor * bound);
        let score = d / allowed.max(1e-12);
        if worst.as_ref().is_none_or(|w| score > w.0) {
            worst = Some((score, d, allowed, name.clone()));
        }
    }
    let Some((score, disagreement_mm, allowed_mm, target)) = worst else {
        return Err(Error::invalid(
            "moved test",
            "no targets to compare the halves at",
        ));
    };
    Ok(MovedTest {
        groups: [*na, *nb],
        disagreement_mm,
        allowed_mm,
        target,
        fitness: [ra.fitness, rb.fitness],
        residual_sd_mm: [*sa, *sb],
        moved: score > 1.0,
    })
}

/// The moved-patient test of a capture whose halves ([`crate::capture::Capture::halves`]) were
/// reconstructed into `clouds` (RGB-D: `fuse_rgbd_halves`; RGB: the stereo patches split by
/// reference view, `mvs::split_by_reference`; see [`view_groups`]), recorded in
/// `r.anatomy.moved`; a capture too short or a test that cannot
/// run is said in the warnings (the verdict is then not changed). `views`: the cameras as the
/// reconstruction knew them (see [`super::pipeline::register_capture_cloud`]).
pub fn test_halves(
    r: &mut super::pipeline::HeadRegistration,
    cap: &crate::capture::Capture,
    views: Option<&super::budget::Views>,
    clouds: &[crate::cloud::PointCloud],
    skin: &MeshTarget,
    targets: &[(String, Point3)],
    pp: &super::pipeline::PipelineParams,
) {
    let n = cap.manifest.frames.len();
    let run = || -> Result<MovedTest> {
        let (Some([ra, rb]), [ca, cb]) = (cap.halves(), clouds) else {
            return Err(Error::invalid(
                "capture",
                format!("{n} frames: too few to register the early and late views apart (6), or their halves were not fused"),
            ));
        };
        // a fused half is made of its own views; a stereo half's patches (split by reference
        // view) were matched in the views of both halves, so its budget takes them all (with
        // the views each patch was matched in, when the stereo said)
        let fused = cap.manifest.is_rgbd();
        let (va, vb) = if fused {
            (
                cap.frames(ra.clone())?.views()?,
                cap.frames(rb.clone())?.views()?,
            )
        } else {
            let all = match views {
                Some(v) => v.clone(),
                None => cap.views()?,
            };
            (all.clone(), all)
        };
        view_groups(
            [
                ViewGroup {
                    cloud: ca,
                    views: &va,
                    first_frame: if fused { ra.start } else { 0 },
                    frames: ra.len(),
                },
                ViewGroup {
                    cloud: cb,
                    views: &vb,
                    first_frame: if fused { rb.start } else { 0 },
                    frames: rb.len(),
                },
            ],
            r,
            skin,
            cap.manifest.uncertainty.as_ref(),
            targets,
            pp,
        )
    };
    match (run(), r.anatomy.as_mut()) {
        (Ok(m), Some(an)) => an.moved = Some(m),
        (Err(e), _) => r.warnings.push(format!("no moved-patient test: {e}")),
        (Ok(_), None) => {}
    }
}
