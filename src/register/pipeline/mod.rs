//! The surface part of `camreg register`: clean the intra-operative cloud (table plane, largest
//! cluster, head sphere), find coarse pose hypotheses without a guess (the drawn mark against
//! its template, whole-cloud PCA, bounding boxes, curvature matching, or FPFH + RANSAC), refine
//! each on the whole head, then fine point-to-plane ICP against the CT skin mesh. Every
//! candidate is scored; two that differ by more than a few degrees yet fit alike make the result
//! ambiguous, and a mark that does not land on its template after registration makes it
//! inconsistent. The cleaning is in `clean`, the coarse hypotheses in `hypotheses`; this module
//! refines and scores them and reports.

use std::time::Instant;

use serde::Serialize;

use super::anatomy::{self, AnatomyCheck, AnatomyParams, MirroredCt};
use super::coarse::{bbox_hypotheses, pca_hypotheses, CoarseMethod};
use super::global::GlobalParams;
use super::icp::icp_with_partners;
use super::mark::{Mark, MarkParams, Strip};
use super::predict::{predict_error, PredictedError};
use super::template::{PatientPosition, Template};
use super::{evaluate, icp, CloudTarget, ConvergenceCriteria, IcpParams, MeshTarget, Registration};
use crate::cloud::downsample::leaf_centroids;
use crate::cloud::normals::{self, Orientation};
use crate::cloud::PointCloud;
use crate::geometry::{Iso3, Point3};
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

mod clean;
mod hypotheses;

use clean::{clean, Head};
use hypotheses::{
    curvature_hypotheses, global_hypotheses, mark_hypotheses, sign_choices, Hypothesis,
};

/// Parameters of the whole surface registration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PipelineParams {
    /// RANSAC distance for the table plane (mm); the plane is removed when it holds at least
    /// `table_min_share` of the cloud.
    pub table_threshold_mm: f64,
    pub table_min_share: f64,
    /// Euclidean cluster tolerance for keeping the head (mm).
    pub cluster_tolerance_mm: f64,
    /// Head extraction (`002`): a RANSAC sphere on the head cluster, keeping points within this
    /// multiple of its radius.
    pub head_sphere_factor: f64,
    pub coarse: CoarseMethod,
    /// Patient position: picks the template the mark is matched to. Unknown (`None`): all four
    /// templates are tried and scored.
    pub position: Option<PatientPosition>,
    /// A template number (1–4) overriding the position's.
    pub template: Option<u8>,
    pub mark: MarkParams,
    /// The strip cut around the mark; the mark's own extent when `None`.
    pub strip: Option<Strip>,
    pub global: GlobalParams,
    /// Independent global searches (seeds `seed, seed + 1, …`), each refined by ICP.
    pub global_starts: usize,
    /// Leaf size of the cloud used for fine ICP (mm).
    pub fine_voxel_mm: f64,
    pub fine: IcpParams,
    /// Candidates further apart than this (degrees) with RMSE within `ambiguity_rmse_ratio`
    /// of the best make the result ambiguous.
    pub ambiguity_deg: f64,
    pub ambiguity_rmse_ratio: f64,
    /// When the fit says the anatomy is not this CT's (see [`super::anatomy`]).
    pub anatomy: AnatomyParams,
    pub seed: u64,
}

impl Default for PipelineParams {
    fn default() -> Self {
        PipelineParams {
            table_threshold_mm: 2.0,
            table_min_share: 0.05,
            cluster_tolerance_mm: 4.0,
            head_sphere_factor: 1.6,
            coarse: CoarseMethod::Auto,
            position: None,
            template: None,
            mark: MarkParams::default(),
            strip: None,
            global: GlobalParams::default(),
            global_starts: 3,
            fine_voxel_mm: 2.0,
            fine: IcpParams {
                max_correspondence_mm: 5.0,
                // an update below a micrometre and 0.6 millidegrees changes no target by more
                // than a micrometre
                criteria: ConvergenceCriteria {
                    rotation_tolerance_rad: 1e-5,
                    translation_tolerance_mm: 1e-3,
                    ..Default::default()
                },
                ..Default::default()
            },
            ambiguity_deg: 5.0,
            ambiguity_rmse_ratio: 1.1,
            anatomy: AnatomyParams::default(),
            seed: 0,
        }
    }
}

/// A coarse candidate: the pose its method found, that pose refined on the whole head at the
/// coarse leaf size, and (for the best and its close rivals) the fine registration.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub method: CoarseMethod,
    /// Which hypothesis of the method: a seed, a sign choice, a template.
    pub label: String,
    pub template: Option<u8>,
    #[serde(
        rename = "T_ct_base_coarse",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub coarse: Iso3,
    /// ICP of the coarse head cloud from `coarse`.
    pub wide: Registration,
    pub fine: Option<Registration>,
}

/// The result: `T_ct_base` with its quality and how it was found.
#[derive(Debug, Clone, Serialize)]
pub struct HeadRegistration {
    #[serde(rename = "T_ct_base", serialize_with = "crate::io::json::ser_iso")]
    pub ct_from_base: Iso3,
    /// The chosen candidate's coarse pose (before whole-head ICP).
    #[serde(
        rename = "T_ct_base_coarse",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub coarse: Iso3,
    pub fine: Registration,
    /// The method that produced the chosen candidate (`auto` resolves to `mark` or `global`).
    pub method: CoarseMethod,
    pub template: Option<u8>,
    pub mark: Option<Mark>,
    pub candidates: Vec<Candidate>,
    pub chosen: usize,
    pub ambiguous: bool,
    pub verdict: String,
    /// The verdict of the fit alone (fine ICP, ambiguity, mark consistency), before the
    /// anatomy checks and the error budget.
    #[serde(skip)]
    pub fit_verdict: String,
    pub warnings: Vec<String>,
    /// The target error the fit predicts at the CT targets (see [`super::predict`]); `None`
    /// with a warning when it cannot be computed.
    pub predicted: Option<PredictedError>,
    /// Is this the patient of this CT: noise floor, residual structure, mirror test.
    pub anatomy: Option<AnatomyCheck>,
    /// Surface registration error of the head points (seed `002` eq. 4), mm.
    pub sre_mm: f64,
    /// The fine fit's final point-to-plane pairs (source points moved into CT, the CT normal,
    /// the signed residual): what the error budget linearises about.
    #[serde(skip)]
    pub residuals: Vec<crate::metrics::PlaneResidual>,
    pub points_in: usize,
    pub points_head: usize,
    /// Input points within the table threshold of the table plane (0 when none was found).
    pub table_removed: usize,
    /// How far the refinement moved the coarse pose, against how far it can move one.
    pub margin: CoarseMargin,
    pub timings_s: Vec<(String, f64)>,
}

/// How far the whole-head refinement moved the chosen coarse pose, against the basin it
/// converges from. The refinement pairs each head point with CT surface within the wide ICP's
/// pairing distance, so a coarse pose that leaves most of the head surface farther than that
/// from where it belongs has too few pairs to be pulled in: that distance, against the median
/// head point's displacement, is the basin taken here (conservative: ICP iterates, and the
/// points that do pair pull the rest). A coarse pose that needed more than half of it only
/// just landed, and is what fails first on real data.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CoarseMargin {
    /// Rotation between the coarse and the final pose (degrees).
    pub rotation_deg: f64,
    /// Displacement of the head's centre between them (mm).
    pub translation_mm: f64,
    /// Median and largest displacement of a head point between them (mm).
    pub displacement_mm: f64,
    pub max_displacement_mm: f64,
    /// The wide ICP's pairing distance (mm).
    pub basin_mm: f64,
    /// `displacement_mm / basin_mm`: above ½ a warning is given.
    pub fraction: f64,
}

impl CoarseMargin {
    /// The margin of `coarse` refined to `fine` (both `T_ct_base`), over the head points
    /// `head` (base frame) around `centre`, for a refinement pairing within `basin_mm`.
    pub fn of(coarse: &Iso3, fine: &Iso3, head: &[Point3], centre: &Point3, basin_mm: f64) -> Self {
        let moved = |q: &Point3| (fine * q - coarse * q).norm();
        let mut d: Vec<f64> = head.iter().map(moved).collect();
        d.sort_by(f64::total_cmp);
        let displacement_mm = d.get(d.len() / 2).copied().unwrap_or(0.0);
        CoarseMargin {
            rotation_deg: fine.rotation.angle_to(&coarse.rotation).to_degrees(),
            translation_mm: moved(centre),
            displacement_mm,
            max_displacement_mm: d.last().copied().unwrap_or(0.0),
            basin_mm,
            fraction: displacement_mm / basin_mm,
        }
    }

    /// More than half the basin used: the coarse pose only just landed.
    pub fn only_just_landed(&self) -> bool {
        self.fraction > 0.5
    }

    /// The warning for a margin of more than half the basin.
    pub fn warning(&self) -> Option<String> {
        self.only_just_landed().then(|| {
            format!(
                "the coarse pose only just landed: the refinement moved it {:.1}° and {:.1} mm (the median head point {:.1} mm, the farthest {:.1} mm), {:.0} % of the {:.1} mm it pairs within; a coarse stage farther off may not be pulled in, so check the result",
                self.rotation_deg,
                self.translation_mm,
                self.displacement_mm,
                self.max_displacement_mm,
                100.0 * self.fraction,
                self.basin_mm
            )
        })
    }
}

/// The CT side, prepared once for any number of registrations: the skin mesh's BVH and a
/// cloud of it at the coarse leaf size with normals.
pub struct PreparedCt {
    /// Where the predicted error is evaluated (CT frame): 13 points spread through the skin's
    /// bounding box unless replaced with [`PreparedCt::with_targets`].
    pub targets_ct: Vec<Point3>,
    target_mesh: MeshTarget,
    /// The skin reflected about its own mid-sagittal plane, for the mirror test; `None` (with
    /// the reason) when it could not be prepared.
    mirrored: std::result::Result<MirroredCt, String>,
    ct_cloud: PointCloud,
    voxel_mm: f64,
    seed: u64,
    /// Seconds it took.
    pub prepare_s: f64,
}

impl PreparedCt {
    pub fn new(ct_skin: &TriangleMesh, p: &PipelineParams) -> Result<PreparedCt> {
        ct_skin.validate("CT skin mesh")?;
        let t = Instant::now();
        let target_mesh = MeshTarget::new(ct_skin)?;
        // about two samples per leaf, one centroid per leaf, face normals averaged
        let samples =
            (2.0 * ct_skin.area() / (p.global.voxel_mm * p.global.voxel_mm)) as usize + 100;
        let ct_cloud = with_normals(leaf_centroids(
            &ct_skin.sample_surface(samples, p.seed)?,
            p.global.voxel_mm,
        )?)?;
        let mirrored = MirroredCt::new(ct_skin, &target_mesh).map_err(|e| e.to_string());
        Ok(PreparedCt {
            targets_ct: crate::mesh::interior_points(ct_skin, 13),
            mirrored,
            target_mesh,
            ct_cloud,
            voxel_mm: p.global.voxel_mm,
            seed: p.seed,
            prepare_s: t.elapsed().as_secs_f64(),
        })
    }
}

impl PreparedCt {
    /// The skin as ICP's target (its BVH), for later steps that register against it.
    pub fn target(&self) -> &MeshTarget {
        &self.target_mesh
    }

    /// Predicts the error at these targets (CT frame) instead; ignored when empty.
    pub fn with_targets(mut self, targets_ct: &[Point3]) -> Self {
        if !targets_ct.is_empty() {
            self.targets_ct = targets_ct.to_vec();
        }
        self
    }
}

/// Registers the CT skin `ct_skin` (CT frame) to the intra-operative `cloud` (base frame).
pub fn register_head(
    cloud: &PointCloud,
    ct_skin: &TriangleMesh,
    p: &PipelineParams,
) -> Result<HeadRegistration> {
    cloud.require_points("intra-operative cloud", 100)?;
    register_head_at(cloud, ct_skin, &[], p)
}

/// [`register_head`], predicting the error at `targets_ct` (CT frame; the default points when
/// empty).
pub fn register_head_at(
    cloud: &PointCloud,
    ct_skin: &TriangleMesh,
    targets_ct: &[Point3],
    p: &PipelineParams,
) -> Result<HeadRegistration> {
    prepare_and_register(cloud, ct_skin, targets_ct, p).map(|(r, _)| r)
}

/// Prepares the CT and registers, the preparation's time first among the timings; the
/// prepared CT is returned for later steps against the same skin.
fn prepare_and_register(
    cloud: &PointCloud,
    ct_skin: &TriangleMesh,
    targets_ct: &[Point3],
    p: &PipelineParams,
) -> Result<(HeadRegistration, PreparedCt)> {
    cloud.require_points("intra-operative cloud", 100)?;
    let ct = PreparedCt::new(ct_skin, p)?.with_targets(targets_ct);
    let mut r = register_prepared(cloud, &ct, p)?;
    r.timings_s
        .insert(0, ("ct_prepare".to_string(), ct.prepare_s));
    Ok((r, ct))
}

/// [`register_head_at`] for the cloud fused from a capture, at the named targets (CT), with
/// the moved-patient test on the capture's halves fused apart into `halves` (see
/// [`crate::reconstruct::fuse_rgbd_halves`]; empty: the test is skipped with a warning).
/// `views`: the cameras with what the reconstruction knows of them (the stereo's patch views),
/// for the halves' budgets; `None`: the capture's ([`crate::capture::Capture::views`]).
pub fn register_capture_cloud(
    cloud: &PointCloud,
    halves: &[PointCloud],
    capture: &crate::capture::Capture,
    views: Option<&super::budget::Views>,
    ct_skin: &TriangleMesh,
    targets: &[(String, Point3)],
    p: &PipelineParams,
) -> Result<HeadRegistration> {
    let positions: Vec<Point3> = targets.iter().map(|t| t.1).collect();
    let (mut r, ct) = prepare_and_register(cloud, ct_skin, &positions, p)?;
    let t = Instant::now();
    anatomy::test_halves(&mut r, capture, views, halves, ct.target(), targets, p);
    r.timings_s
        .push(("view_groups".to_string(), t.elapsed().as_secs_f64()));
    Ok(r)
}

/// [`register_head`] against a CT prepared with the same leaf size and seed.
pub fn register_prepared(
    cloud: &PointCloud,
    ct: &PreparedCt,
    p: &PipelineParams,
) -> Result<HeadRegistration> {
    cloud.require_points("intra-operative cloud", 100)?;
    if ct.voxel_mm != p.global.voxel_mm || ct.seed != p.seed {
        return Err(Error::invalid(
            "prepared CT",
            "prepared with another leaf size or seed than these parameters",
        ));
    }
    let (target_mesh, ct_cloud) = (&ct.target_mesh, &ct.ct_cloud);
    let mut timings = Vec::new();
    let mut warnings = Vec::new();
    let t = Instant::now();
    let head = clean(cloud, p)?;
    timings.push(("clean".to_string(), t.elapsed().as_secs_f64()));

    // 1. coarse hypotheses of the chosen method
    let t = Instant::now();
    let ct_target = CloudTarget::new(ct_cloud)?;
    let mut mark = None;
    let hyps = match p.coarse {
        CoarseMethod::Mark => {
            let (m, h) = mark_hypotheses(&head, ct_cloud, &ct_target, p)?;
            mark = Some(m);
            h
        }
        CoarseMethod::Auto => match mark_hypotheses(&head, ct_cloud, &ct_target, p) {
            Ok((m, h)) => {
                mark = Some(m);
                h
            }
            Err(e) => {
                warnings.push(format!("{e}; fell back to the mark-free global search"));
                tracing::warn!("{e}; falling back to the mark-free global search");
                global_hypotheses(&head, ct_cloud, p)?
            }
        },
        CoarseMethod::Pca => sign_choices(
            CoarseMethod::Pca,
            pca_hypotheses(&head.coarse.points, &ct_cloud.points)?,
        ),
        CoarseMethod::Bbox => sign_choices(
            CoarseMethod::Bbox,
            bbox_hypotheses(&head.coarse.points, &ct_cloud.points)?,
        ),
        CoarseMethod::Curvature => curvature_hypotheses(&head, ct_cloud, p)?,
        CoarseMethod::Global => global_hypotheses(&head, ct_cloud, p)?,
    };
    timings.push(("coarse".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let refined = refine(&head, hyps, &ct_target, target_mesh, p)?;
    let Refined {
        candidates,
        partners,
        chosen,
        fine,
    } = refined;
    let close = |r: &Registration, best: &Registration| {
        r.fitness >= best.fitness - 0.02
            && r.inlier_rmse_mm <= best.inlier_rmse_mm * p.ambiguity_rmse_ratio
    };
    let tau = 4.0 * p.global.voxel_mm;
    timings.push(("refine".to_string(), t.elapsed().as_secs_f64()));
    let best = &candidates[chosen];
    let ambiguous = candidates.iter().filter_map(|c| c.fine.as_ref()).any(|r| {
        let apart = r
            .target_from_source
            .rotation
            .angle_to(&fine.target_from_source.rotation)
            .to_degrees()
            > p.ambiguity_deg;
        apart && close(r, &fine)
    });
    // the mark must land on its template once registered, or the position was wrong
    let mut inconsistent = false;
    if let (Some(m), Some(n)) = (&mark, best.template) {
        let region: Vec<Point3> = Template::number(n)?
            .region(&ct_cloud.points, 30)?
            .iter()
            .map(|&i| ct_cloud.points[i])
            .collect();
        let tree = crate::cloud::KdTree::new(&region)?;
        let centre = fine.target_from_source * m.centre();
        let (_, d) = tree.nearest(&centre);
        if d > 20.0 {
            inconsistent = true;
            warnings.push(format!(
                "after registration the mark lies {d:.0} mm from template {n} ({}): the patient position (or the template) does not match where the mark is drawn",
                Template::number(n)?.side()
            ));
        }
    }
    let verdict = if ambiguous {
        "ambiguous".to_string()
    } else if inconsistent {
        "inconsistent".to_string()
    } else {
        fine.verdict.to_string()
    };
    let t = Instant::now();
    let residuals = crate::metrics::partner_residuals(&partners[chosen]);
    let predicted = match predict_error(&residuals, &ct.targets_ct) {
        Ok(e) => Some(e),
        Err(e) => {
            warnings.push(format!("no predicted error: {e}"));
            None
        }
    };
    let sre_mm = crate::metrics::sre_of(&residuals, fine.max_correspondence_mm)?;
    timings.push(("report".to_string(), t.elapsed().as_secs_f64()));
    let t = Instant::now();
    if let Err(e) = &ct.mirrored {
        warnings.push(format!("no mirror test: {e}"));
    }
    let anatomy = match anatomy::check(
        &residuals,
        &head.fine.points,
        &fine,
        &p.fine,
        target_mesh,
        ct.mirrored.as_ref().ok(),
        &p.anatomy,
    ) {
        Ok(a) => Some(a),
        Err(e) => {
            warnings.push(format!("no anatomy check: {e}"));
            None
        }
    };
    timings.push(("anatomy".to_string(), t.elapsed().as_secs_f64()));
    let margin = CoarseMargin::of(
        &best.coarse,
        &fine.target_from_source,
        &head.coarse.points,
        &head.inside,
        tau,
    );
    warnings.extend(margin.warning());
    let mut r = HeadRegistration {
        margin,
        sre_mm,
        residuals,
        ct_from_base: fine.target_from_source,
        coarse: best.coarse,
        method: best.method,
        template: best.template,
        mark,
        fine,
        chosen,
        ambiguous,
        fit_verdict: verdict.clone(),
        verdict,
        warnings,
        predicted,
        anatomy,
        points_in: cloud.len(),
        points_head: head.fine.len(),
        table_removed: head.table_removed,
        candidates,
        timings_s: timings,
    };
    r.combine_verdicts(&[]);
    Ok(r)
}

/// A truncated squared distance per source point: unmatched points cost the full
/// correspondence distance, so overlap and accuracy weigh in one number (fitness alone
/// saturates near 1 for any roughly aligned head).
fn cost(r: &Registration) -> f64 {
    let tau2 = r.max_correspondence_mm * r.max_correspondence_mm;
    r.fitness * r.inlier_rmse_mm * r.inlier_rmse_mm + (1.0 - r.fitness) * tau2
}

/// The candidates refined from a set of coarse hypotheses, and the one that fits best.
struct Refined {
    candidates: Vec<Candidate>,
    /// The final partners of each candidate's fine ICP (empty where it had none).
    partners: Vec<Vec<(Point3, crate::register::target::Correspondence)>>,
    chosen: usize,
    fine: Registration,
}

/// The hypotheses that fit best as they are, refined on the whole head at the coarse leaf size
/// against the CT cloud of that leaf size (equal ones kept once), then fine ICP against the
/// CT mesh for the best and every rival that fits nearly as well.
fn refine(
    head: &Head,
    hyps: Vec<Hypothesis>,
    ct_target: &CloudTarget,
    target_mesh: &MeshTarget,
    p: &PipelineParams,
) -> Result<Refined> {
    let wide = IcpParams {
        max_correspondence_mm: 4.0 * p.global.voxel_mm,
        ..p.fine
    };
    // as they are, scored by the truncated squared distance (see `cost` below)
    let tau = wide.max_correspondence_mm;
    let first_cost: Vec<f64> = hyps
        .iter()
        .map(|h| {
            let f = evaluate(&head.coarse.points, ct_target, &h.ct_from_base, tau);
            f.fitness * f.inlier_rmse_mm.powi(2) + (1.0 - f.fitness) * tau * tau
        })
        .collect();
    let best_first = first_cost.iter().cloned().fold(f64::INFINITY, f64::min);
    // best first, so that of hypotheses refining to the same pose the best coarse one is kept
    let mut order: Vec<(Hypothesis, f64)> = hyps.into_iter().zip(first_cost).collect();
    order.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut candidates: Vec<Candidate> = Vec::new();
    for (h, c0) in order {
        if c0 > 3.0 * best_first {
            continue;
        }
        let Ok(r) = icp(&head.coarse.points, ct_target, &h.ct_from_base, &wide) else {
            continue;
        };
        let same = candidates.iter().any(|c| {
            crate::metrics::max_displacement(
                &c.wide.target_from_source,
                &r.target_from_source,
                &head.coarse.points,
            ) < p.global.voxel_mm
        });
        if !same {
            candidates.push(Candidate {
                method: h.method,
                label: h.label,
                template: h.template,
                coarse: h.ct_from_base,
                wide: r,
                fine: None,
            });
        }
    }
    if candidates.is_empty() {
        return Err(Error::Numerical {
            what: "registration",
            message: "no coarse candidate could be refined: does the cloud show the head?".into(),
        });
    }
    let rank = |rs: &[Option<&Registration>]| {
        rs.iter()
            .enumerate()
            .filter_map(|(i, r)| r.map(|r| (i, cost(r))))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map(|(i, _)| i)
    };
    let wides: Vec<Option<&Registration>> = candidates.iter().map(|c| Some(&c.wide)).collect();
    let Some(best_wide) = rank(&wides).map(|i| candidates[i].wide.clone()) else {
        return Err(Error::Numerical {
            what: "registration",
            message: "no coarse candidate to refine".into(),
        });
    };
    // the final partners of each fine ICP give the chosen one's residuals without a new search
    let mut partners = vec![Vec::new(); candidates.len()];
    for (c, part) in candidates.iter_mut().zip(partners.iter_mut()) {
        if cost(&c.wide) <= 4.0 * cost(&best_wide) {
            if let Ok((r, found)) = icp_with_partners(
                &head.fine.points,
                target_mesh,
                &c.wide.target_from_source,
                &p.fine,
            ) {
                c.fine = Some(r);
                *part = found;
            }
        }
    }
    let fines: Vec<Option<&Registration>> = candidates.iter().map(|c| c.fine.as_ref()).collect();
    let Some((chosen, fine)) =
        rank(&fines).and_then(|i| candidates[i].fine.clone().map(|f| (i, f)))
    else {
        return Err(Error::Numerical {
            what: "registration",
            message: "fine ICP failed from every coarse candidate".into(),
        });
    };
    Ok(Refined {
        candidates,
        partners,
        chosen,
        fine,
    })
}

impl HeadRegistration {
    /// Judges the anatomy again allowing for the reconstruction's expected distortion (from
    /// the error budget, see [`super::anatomy::AnatomyCheck::judge`]) and updates the verdict.
    pub fn judge_anatomy(&mut self, distortion_mm: f64, p: &AnatomyParams) {
        let old = self
            .anatomy
            .as_ref()
            .map(|a| a.findings.clone())
            .unwrap_or_default();
        if let Some(a) = &mut self.anatomy {
            a.judge(distortion_mm, p);
        }
        self.combine_verdicts(&old);
    }

    /// The verdict from the fit's and the anatomy's: a wrong anatomy outranks every finding but
    /// a fit that did not converge; without an anatomy check an `ok` becomes `unverified`. The
    /// anatomy's findings replace `old` among the warnings.
    fn combine_verdicts(&mut self, old: &[String]) {
        self.warnings.retain(|w| !old.contains(w));
        self.verdict = match &self.anatomy {
            Some(a) => {
                self.warnings.extend(a.findings.iter().cloned());
                match &a.verdict {
                    Some(v) if self.fit_verdict != "not converged" => v.clone(),
                    _ => self.fit_verdict.clone(),
                }
            }
            None if self.fit_verdict == "ok" => "unverified".into(),
            None => self.fit_verdict.clone(),
        };
    }
}

/// Keeps normals a cloud has (averaged by downsampling); estimates them otherwise.
pub(super) fn with_normals(c: PointCloud) -> Result<PointCloud> {
    if c.normals.is_some() {
        return Ok(c);
    }
    normals::with_normals(c, 20, Orientation::Outward)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn the_margin_is_how_far_the_head_moved_against_the_pairing_distance() {
        // a head of points on a 100 mm sphere around (0, 0, 500)
        let centre = Point3::new(0.0, 0.0, 500.0);
        let head: Vec<Point3> = (0..200)
            .map(|i| {
                let (a, b) = (i as f64 * 0.7, i as f64 * 0.31);
                centre + Vector3::new(a.cos() * b.sin(), a.sin() * b.sin(), b.cos()) * 100.0
            })
            .collect();
        let coarse = Iso3::identity();
        // 2° about z through the head's centre, then 3 mm along x
        let turn = Iso3::from_parts(
            Translation3::from(centre.coords),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2f64.to_radians()),
        ) * Iso3::translation(-centre.x, -centre.y, -centre.z);
        let fine = Iso3::translation(3.0, 0.0, 0.0) * turn;
        let m = CoarseMargin::of(&coarse, &fine, &head, &centre, 16.0);
        assert!((m.rotation_deg - 2.0).abs() < 1e-9, "{m:?}");
        assert!((m.translation_mm - 3.0).abs() < 1e-9, "{m:?}");
        // at most 3 mm plus the 2° arc at 100 mm (3.49 mm), the farthest at least the arc
        assert!(m.max_displacement_mm <= 3.0 + 3.4907 && m.max_displacement_mm > 3.49);
        assert!(m.displacement_mm > 2.0 && m.displacement_mm <= m.max_displacement_mm);
        assert!((m.fraction - m.displacement_mm / 16.0).abs() < 1e-12);
        assert!(m.warning().is_none());
        let far = CoarseMargin::of(&coarse, &fine, &head, &centre, 4.0);
        let w = far.warning().expect("more than half the basin");
        assert!(
            w.contains("only just landed") && w.contains("4.0 mm"),
            "{w}"
        );
    }
}
