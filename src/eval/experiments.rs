//! `002`'s experiments on simulated heads. Failures are data here: a registration that errs is
//! a row with its message, so a table shows every run that was attempted.

use std::sync::Arc;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::Quartiles;
use crate::capture::Capture;
use crate::cloud::{KdTree, PointCloud};
use crate::ct::skin::{skin_surface, SkinParams};
use crate::geometry::{Iso3, Point3};
use crate::mesh::{Bvh, TriangleMesh};
use crate::metrics::{tre, DistanceStats, Tre};
use crate::reconstruct::{fuse_rgbd, FusionParams};
use crate::register::coarse::CoarseMethod;
use crate::register::mark::Strip;
use crate::register::pipeline::{register_prepared, HeadRegistration, PipelineParams, PreparedCt};
use crate::register::template::PatientPosition;
use crate::register::{icp, IcpParams, MeshTarget};
use crate::sim::ct::{synthesize_ct, synthesize_ct_tilted};
use crate::sim::rgbd::{simulate_rgbd, RgbdParams, RgbdTruth};
use crate::sim::scene::{capture_points, Placement, PointCaptureParams, Scene, SceneParams};
use crate::{Error, Result};

/// A point-level head scene (the real scalp placed on a table, in a head frame, with the drawn
/// mark, 0.3 mm noise and 1 % outliers) and the skin of a CT synthesised from the same head.
pub struct HeadCase {
    pub scene: Scene,
    pub cloud: PointCloud,
    /// Shared between the cases of one head (see [`HeadCase::with_ct_of`]).
    pub skin: Arc<TriangleMesh>,
}

impl HeadCase {
    pub fn new(placement: Placement, seed: u64) -> Result<HeadCase> {
        let (scene, cloud) = Self::scene(placement, seed)?;
        let skin = Arc::new(ct_skin(&scene.head_ct)?);
        Ok(HeadCase { scene, cloud, skin })
    }

    /// A case with `like`'s CT skin when both are of the same head: the CT is the head's, not
    /// its placement's, and synthesising it and extracting its skin take longer than the scene.
    /// Otherwise the case gets its own, as [`HeadCase::new`].
    pub fn with_ct_of(placement: Placement, seed: u64, like: &HeadCase) -> Result<HeadCase> {
        let (scene, cloud) = Self::scene(placement, seed)?;
        let skin = if scene.head_ct == like.scene.head_ct {
            like.skin.clone()
        } else {
            Arc::new(ct_skin(&scene.head_ct)?)
        };
        Ok(HeadCase { scene, cloud, skin })
    }

    /// The case after `last` (of the same head, its skin shared) or the first.
    fn next(placement: Placement, seed: u64, last: Option<&HeadCase>) -> Result<HeadCase> {
        match last {
            Some(l) => Self::with_ct_of(placement, seed, l),
            None => Self::new(placement, seed),
        }
    }

    fn scene(placement: Placement, seed: u64) -> Result<(Scene, PointCloud)> {
        let scene = Scene::build(&SceneParams {
            placement,
            ..Default::default()
        })?;
        let cloud = capture_points(
            &scene,
            &PointCaptureParams {
                seed,
                ..Default::default()
            },
        )?;
        Ok((scene, cloud))
    }

    /// TRE at the scene's targets of a registration (`ct_from_base`).
    pub fn tre(&self, ct_from_base: &Iso3) -> Result<Tre> {
        let truth: Vec<Point3> = self
            .scene
            .targets_ct
            .iter()
            .map(|t| self.scene.base_from_ct.transform_point(t))
            .collect();
        tre(&self.scene.targets_ct, &truth, &ct_from_base.inverse())
    }
}

/// The skin of a CT synthesised from `head` (CT frame) at 1 mm voxels.
fn ct_skin(head: &TriangleMesh) -> Result<TriangleMesh> {
    skin_surface(
        &synthesize_ct(head, [1.0, 1.0, 1.0])?,
        &SkinParams::default(),
    )
}

/// `slot`'s prepared CT when it was prepared from `skin`, else `skin` prepared with `p` (and
/// kept in `slot`): the cases of one head share their skin, and so its preparation.
fn prepared_for(
    slot: &mut Option<(Arc<TriangleMesh>, Arc<PreparedCt>)>,
    skin: &Arc<TriangleMesh>,
    p: &PipelineParams,
) -> Result<Arc<PreparedCt>> {
    if let Some((s, ct)) = slot {
        if Arc::ptr_eq(s, skin) {
            return Ok(ct.clone());
        }
    }
    let ct = Arc::new(PreparedCt::new(skin, p)?);
    *slot = Some((skin.clone(), ct.clone()));
    Ok(ct)
}

/// The run of an experiment its page draws in 3D: the worst one (largest error), so the view
/// shows where the method fails first.
#[derive(Debug, Clone)]
pub struct Exemplar {
    /// Which run it is, in words.
    pub caption: String,
    /// Its cloud (base frame) and the surface it was scored against (CT frame).
    pub cloud: PointCloud,
    pub skin: TriangleMesh,
    /// The registration, when the run was one (the representation experiment scores a
    /// reconstruction against the true head where it lies: none).
    pub registration: Option<HeadRegistration>,
    /// Targets in CT and the true `T_base_ct`.
    pub targets_ct: Vec<Point3>,
    pub base_from_ct: Iso3,
    /// `T_base_cam` and intrinsics of the capture's views (none for a point-level scene).
    pub cameras: Vec<(Iso3, crate::camera::Intrinsics)>,
}

/// Keeps in `worst` the exemplar of the largest `error` seen (NaN never wins); `make` runs
/// only for a new worst.
pub(super) fn keep_worst(
    worst: &mut Option<(f64, Exemplar)>,
    error: f64,
    make: impl FnOnce() -> Exemplar,
) {
    if error.is_finite() && worst.as_ref().is_none_or(|(e, _)| error > *e) {
        *worst = Some((error, make()));
    }
}

impl HeadCase {
    /// This case's run `r` as an exemplar.
    fn exemplar(&self, caption: String, r: &HeadRegistration) -> Exemplar {
        Exemplar {
            caption,
            cloud: self.cloud.clone(),
            skin: self.skin.as_ref().clone(),
            registration: Some(r.clone()),
            targets_ct: self.scene.targets_ct.clone(),
            base_from_ct: *self.scene.base_from_ct.iso(),
            cameras: Vec::new(),
        }
    }
}

/// One registration of the positions experiment (`002` Table 2).
#[derive(Debug, Clone, Serialize)]
pub struct PositionRow {
    pub placement: Placement,
    pub method: CoarseMethod,
    pub verdict: String,
    /// The registration's error message when it failed outright.
    pub error: Option<String>,
    pub template: Option<u8>,
    /// Mean TRE of the coarse and the fine pose at the 13 targets (mm), and the fine maximum.
    pub coarse_tre_mm: f64,
    pub fine_tre_mm: f64,
    pub fine_tre_max_mm: f64,
    /// What the registration itself predicted, and its SRE (mm).
    pub predicted_tre_mm: Option<f64>,
    pub sre_mm: f64,
    /// How far the fine stage moved the coarse pose, against its basin (see
    /// [`crate::register::pipeline::CoarseMargin`]).
    pub margin: Option<crate::register::pipeline::CoarseMargin>,
    pub time_s: f64,
}

impl PositionRow {
    fn failed(placement: Placement, method: CoarseMethod, e: &Error, time_s: f64) -> Self {
        PositionRow {
            placement,
            method,
            verdict: "error".into(),
            error: Some(e.to_string()),
            template: None,
            coarse_tre_mm: f64::NAN,
            fine_tre_mm: f64::NAN,
            fine_tre_max_mm: f64::NAN,
            predicted_tre_mm: None,
            sre_mm: f64::NAN,
            margin: None,
            time_s,
        }
    }
}

/// Every placement registered with every method (the patient position given, as in the
/// theatre), and the run of the largest mean fine TRE. `progress` is called after each
/// registration.
pub fn positions(
    placements: &[Placement],
    methods: &[CoarseMethod],
    seed: u64,
    mut progress: impl FnMut(&PositionRow),
) -> Result<(Vec<PositionRow>, Option<Exemplar>)> {
    let p0 = PipelineParams {
        seed,
        ..Default::default()
    };
    let (mut rows, mut worst) = (Vec::new(), None);
    let (mut last, mut prepared) = (None, None);
    for (k, &pl) in placements.iter().enumerate() {
        let case = HeadCase::next(pl, seed.wrapping_add(1 + k as u64), last.as_ref())?;
        let ct = prepared_for(&mut prepared, &case.skin, &p0)?;
        for &method in methods {
            let t = Instant::now();
            let p = PipelineParams {
                coarse: method,
                position: Some(pl.position),
                ..p0
            };
            let row = match register_prepared(&case.cloud, &ct, &p) {
                Ok(r) => {
                    let (coarse, fine) = (case.tre(&r.coarse)?, case.tre(&r.ct_from_base)?);
                    keep_worst(&mut worst, fine.stats.mean_mm, || {
                        let caption = format!(
                            "The worst run: {} (roll {}°, yaw {}°), method {}, mean TRE {:.3} \
                             mm, verdict {}.",
                            pl.position.name(),
                            pl.roll_deg,
                            pl.yaw_deg,
                            r.method.name(),
                            fine.stats.mean_mm,
                            r.verdict
                        );
                        case.exemplar(caption, &r)
                    });
                    PositionRow {
                        placement: pl,
                        method: r.method,
                        verdict: r.verdict.clone(),
                        error: None,
                        template: r.template,
                        coarse_tre_mm: coarse.stats.mean_mm,
                        fine_tre_mm: fine.stats.mean_mm,
                        fine_tre_max_mm: fine.stats.max_mm,
                        predicted_tre_mm: r.predicted.as_ref().map(|e| e.tre_mm),
                        sre_mm: r.sre_mm,
                        margin: Some(r.margin),
                        time_s: t.elapsed().as_secs_f64(),
                    }
                }
                Err(e) => PositionRow::failed(pl, method, &e, t.elapsed().as_secs_f64()),
            };
            progress(&row);
            rows.push(row);
        }
        last = Some(case);
    }
    Ok((rows, worst.map(|(_, e)| e)))
}

/// The stability experiment of `002` for one position: the mark's strip drawn anew `runs`
/// times (length 25–70 mm either side of the centre, width 5–30 mm either side, ±10°
/// deflection), each registered with the mark method.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityRow {
    pub position: PatientPosition,
    pub runs: usize,
    /// Runs whose fine ICP converged, and runs with an ok verdict.
    pub converged: usize,
    pub ok: usize,
    /// Runs that failed outright, with the first message.
    pub failed: usize,
    pub first_error: Option<String>,
    pub coarse_tre_mm: Option<Quartiles>,
    pub fine_tre_mm: Option<Quartiles>,
    /// Every run: its strip and the mean TRE of its coarse and fine pose (box-plot data).
    pub samples: Vec<StabilitySample>,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct StabilitySample {
    pub strip: Strip,
    pub coarse_tre_mm: f64,
    pub fine_tre_mm: f64,
    pub verdict_ok: bool,
}

/// A random strip of `002`'s stability experiment.
pub fn random_strip(rng: &mut impl Rng) -> Strip {
    Strip {
        along_mm: [rng.random_range(25.0..70.0), rng.random_range(25.0..70.0)],
        across_mm: [rng.random_range(5.0..30.0), rng.random_range(5.0..30.0)],
        deflection_rad: rng.random_range(-10f64..10.0).to_radians(),
    }
}

/// The rows per position, and the run of the largest mean fine TRE.
pub fn stability(
    positions: &[PatientPosition],
    runs: usize,
    seed: u64,
    mut progress: impl FnMut(),
) -> Result<(Vec<StabilityRow>, Option<Exemplar>)> {
    let p0 = PipelineParams {
        seed,
        ..Default::default()
    };
    let (mut rows, mut worst) = (Vec::new(), None);
    let (mut last, mut prepared) = (None, None);
    for (k, &pos) in positions.iter().enumerate() {
        let case = HeadCase::next(
            Placement::new(pos),
            seed.wrapping_add(20 + k as u64),
            last.as_ref(),
        )?;
        let ct = prepared_for(&mut prepared, &case.skin, &p0)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(31).wrapping_add(k as u64));
        let mut row = StabilityRow {
            position: pos,
            runs,
            converged: 0,
            ok: 0,
            failed: 0,
            first_error: None,
            coarse_tre_mm: None,
            fine_tre_mm: None,
            samples: Vec::new(),
        };
        for _ in 0..runs {
            let strip = random_strip(&mut rng);
            let p = PipelineParams {
                coarse: CoarseMethod::Mark,
                position: Some(pos),
                strip: Some(strip),
                ..p0
            };
            match register_prepared(&case.cloud, &ct, &p) {
                Ok(r) => {
                    row.converged += r.fine.converged as usize;
                    row.ok += (r.verdict == "ok") as usize;
                    let fine_tre_mm = case.tre(&r.ct_from_base)?.stats.mean_mm;
                    row.samples.push(StabilitySample {
                        strip,
                        coarse_tre_mm: case.tre(&r.coarse)?.stats.mean_mm,
                        fine_tre_mm,
                        verdict_ok: r.verdict == "ok",
                    });
                    keep_worst(&mut worst, fine_tre_mm, || {
                        let caption = format!(
                            "The worst run: {}, strip {:.0}/{:.0} mm along, {:.0}/{:.0} mm \
                             across, {:.1}° deflection, mean TRE {fine_tre_mm:.3} mm, verdict {}.",
                            pos.name(),
                            strip.along_mm[0],
                            strip.along_mm[1],
                            strip.across_mm[0],
                            strip.across_mm[1],
                            strip.deflection_rad.to_degrees(),
                            r.verdict
                        );
                        case.exemplar(caption, &r)
                    });
                }
                Err(e) => {
                    row.failed += 1;
                    row.first_error.get_or_insert(e.to_string());
                }
            }
            progress();
        }
        let c: Vec<f64> = row.samples.iter().map(|s| s.coarse_tre_mm).collect();
        let f: Vec<f64> = row.samples.iter().map(|s| s.fine_tre_mm).collect();
        row.coarse_tre_mm = Quartiles::of(&c);
        row.fine_tre_mm = Quartiles::of(&f);
        rows.push(row);
        last = Some(case);
    }
    Ok((rows, worst.map(|(_, e)| e)))
}

/// The images experiment of `002` (Figs. 8–9): RGB-D captures with fewer or more views.
#[derive(Debug, Clone, Copy)]
pub struct ImagesParams {
    /// The capture of every run but its number of views and seed.
    pub capture: RgbdParams,
    /// Captures per view count; each with its own seed (noise, robot and image errors).
    pub repeats: usize,
    pub seed: u64,
}

impl Default for ImagesParams {
    fn default() -> Self {
        ImagesParams {
            capture: RgbdParams::default(),
            repeats: 3,
            seed: 1,
        }
    }
}

/// One view count: how repeatable the registration is across captures and how much of the
/// visible head the reconstruction covers.
#[derive(Debug, Clone, Serialize)]
pub struct ImagesRow {
    pub views: usize,
    pub repeats: usize,
    /// Mean TRE of each capture's registration (mm) and their summary.
    pub tre_mm: Vec<f64>,
    pub tre: Option<Quartiles>,
    /// Repeatability: RMS over the targets of the spread of each target's registered position
    /// about its mean across the captures (mm).
    pub repeatability_mm: f64,
    /// Share of the visible head surface with a reconstructed point within 2 mm, per capture.
    pub completeness: Vec<f64>,
    pub points_head: Vec<usize>,
    pub verdicts: Vec<String>,
}

/// The rows per view count, and the capture of the largest mean TRE.
pub fn images(
    view_counts: &[usize],
    p: &ImagesParams,
    mut progress: impl FnMut(),
) -> Result<(Vec<ImagesRow>, Option<Exemplar>)> {
    if view_counts.is_empty() || p.repeats == 0 {
        return Err(Error::param(
            "views/repeats",
            p.repeats,
            "need at least one view count and one repeat",
        ));
    }
    let work = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
    let pp = PipelineParams {
        seed: p.seed,
        position: Some(p.capture.scene.placement.position),
        ..Default::default()
    };
    // the CT and its prepared skin do not change with the views
    let mut prepared: Option<(PreparedCt, Vec<Point3>, TriangleMesh)> = None;
    let (mut rows, mut worst) = (Vec::new(), None);
    for &views in view_counts {
        let mut row = ImagesRow {
            views,
            repeats: p.repeats,
            tre_mm: Vec::new(),
            tre: None,
            repeatability_mm: f64::NAN,
            completeness: Vec::new(),
            points_head: Vec::new(),
            verdicts: Vec::new(),
        };
        let mut mapped: Vec<Vec<Point3>> = Vec::new();
        for rep in 0..p.repeats {
            let dir = work.path().join(format!("v{views}-r{rep}"));
            let cp = RgbdParams {
                views,
                seed: p
                    .seed
                    .wrapping_add(1000 * rep as u64)
                    .wrapping_add(views as u64),
                ..p.capture
            };
            let truth = simulate_rgbd(&dir, &cp, false)?;
            let cloud = fuse_rgbd(&Capture::open(&dir)?, &FusionParams::default())?;
            let (ct, targets_ct, skin) = match &prepared {
                Some(p) => p,
                None => {
                    let ct = synthesize_ct_tilted(
                        &truth.head_ct,
                        p.capture.ct_spacing_mm,
                        p.capture.ct_tilt_deg,
                    )?;
                    let skin = skin_surface(&ct, &SkinParams::default())?;
                    let ct = PreparedCt::new(&skin, &pp)?;
                    prepared.insert((ct, truth.targets_ct.clone(), skin))
                }
            };
            row.completeness.push(completeness(&cloud, &truth, 2.0)?);
            let r: HeadRegistration = register_prepared(&cloud, ct, &pp)?;
            let base_from_ct = r.ct_from_base.inverse();
            let truth_base: Vec<Point3> = targets_ct
                .iter()
                .map(|t| truth.base_from_ct.transform_point(t))
                .collect();
            let tre_mm = tre(targets_ct, &truth_base, &base_from_ct)?.stats.mean_mm;
            row.tre_mm.push(tre_mm);
            keep_worst(&mut worst, tre_mm, || Exemplar {
                caption: format!(
                    "The worst capture: {views} views (repeat {}), mean TRE {tre_mm:.3} mm, \
                     verdict {}.",
                    rep + 1,
                    r.verdict
                ),
                cloud: cloud.clone(),
                skin: skin.clone(),
                registration: Some(r.clone()),
                targets_ct: targets_ct.clone(),
                base_from_ct: *truth.base_from_ct.iso(),
                cameras: truth.cameras(),
            });
            mapped.push(targets_ct.iter().map(|t| base_from_ct * t).collect());
            row.points_head.push(r.points_head);
            row.verdicts.push(r.verdict);
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            progress();
        }
        row.tre = Quartiles::of(&row.tre_mm);
        row.repeatability_mm = spread(&mapped);
        rows.push(row);
    }
    Ok((rows, worst.map(|(_, e)| e)))
}

/// RMS over targets of each target's distance from its mean position across runs.
fn spread(runs: &[Vec<Point3>]) -> f64 {
    let (n, m) = (runs.len(), runs.first().map_or(0, |r| r.len()));
    if n < 2 || m == 0 {
        return f64::NAN;
    }
    let mut sum = 0.0;
    for i in 0..m {
        let mean = runs
            .iter()
            .fold(nalgebra::Vector3::zeros(), |a, r| a + r[i].coords)
            / n as f64;
        sum += runs
            .iter()
            .map(|r| (r[i].coords - mean).norm_squared())
            .sum::<f64>()
            / n as f64;
    }
    (sum / m as f64).sqrt()
}

/// Every `stride`-th point whose nearest true surface is the head's (`head` in the same frame as
/// the points, `scene` everything the cameras saw), within 5 mm of it: the head cut out with the
/// known truth, as a person would cut it out of a real reconstruction.
pub(super) fn head_points(
    points: &[Point3],
    stride: usize,
    head: &Bvh,
    scene: &Bvh,
) -> Vec<Point3> {
    points
        .par_iter()
        .step_by(stride.max(1))
        .filter(|p| {
            head.closest(p, 5.0).is_some_and(|h| {
                scene
                    .closest(p, 5.0)
                    .is_none_or(|s| h.distance <= s.distance + 1e-6)
            })
        })
        .copied()
        .collect()
}

/// Share of the head surface seen by at least one camera of the capture (unoccluded, facing
/// it, inside the image) that has a reconstructed point within `within_mm`.
pub fn completeness(cloud: &PointCloud, truth: &RgbdTruth, within_mm: f64) -> Result<f64> {
    VisibleHead::new(truth)?.covered(cloud, within_mm)
}

/// Samples of the true head surface that at least one camera of a capture sees (unoccluded,
/// facing it, inside the image): what [`completeness`] scores against, found once for a
/// capture whose subsets are scored again and again.
pub struct VisibleHead {
    points: Vec<Point3>,
}

impl VisibleHead {
    pub fn new(truth: &RgbdTruth) -> Result<VisibleHead> {
        let head_base = truth.head_ct.transformed(truth.base_from_ct.iso());
        let rays = Bvh::new(&truth.scene_mesh)?;
        let samples = head_base.sample_surface(20_000, 3)?;
        let intr = &truth.intrinsics;
        let normals = samples
            .normals
            .as_ref()
            .ok_or_else(|| Error::invalid("surface sample", "has no normals"))?;
        let seen = |p: &Point3, n: &nalgebra::Vector3<f64>| {
            truth.base_from_cam.iter().any(|bc| {
                let eye = Point3::from(bc.iso().translation.vector);
                let Some((u, v)) = intr.project(&bc.inverse().transform_point(p)) else {
                    return false;
                };
                let inside = u >= 0.0
                    && v >= 0.0
                    && u <= intr.width as f64 - 1.0
                    && v <= intr.height as f64 - 1.0;
                let dir = (p - eye).normalize();
                inside
                    && n.dot(&dir) < -0.2
                    && rays
                        .ray_cast(&eye, &dir, 1e4)
                        .is_some_and(|h| (h.point - p).norm() < 0.5)
            })
        };
        let points = samples
            .points
            .iter()
            .zip(normals)
            .filter(|(p, n)| seen(p, n))
            .map(|(p, _)| *p)
            .collect();
        Ok(VisibleHead { points })
    }

    /// The share of the visible head with a point of `cloud` within `within_mm` (0 for an empty
    /// cloud).
    pub fn covered(&self, cloud: &PointCloud, within_mm: f64) -> Result<f64> {
        if cloud.is_empty() {
            return Ok(0.0);
        }
        if self.points.is_empty() {
            return Err(Error::invalid("capture", "no camera sees the head"));
        }
        let recon = KdTree::new(&cloud.points)?;
        let covered = self
            .points
            .iter()
            .filter(|p| recon.nearest_within(p, within_mm).is_some())
            .count();
        Ok(covered as f64 / self.points.len() as f64)
    }
}

/// The two criteria of seed `003` for a reconstruction, per calibration error level: the
/// geometric representation error (shape: distances to the true surface after the
/// reconstruction is ICP-aligned to it) and the 3D localisation error (placement: distances to
/// the true surface where it really is, in the base frame).
#[derive(Debug, Clone, Serialize)]
pub struct RepresentationRow {
    /// Hand-eye error put into the capture (mm, degrees) and the robot pose noise (mm, degrees).
    pub hand_eye_error_mm: f64,
    pub hand_eye_error_deg: f64,
    pub robot_noise_mm: f64,
    pub robot_noise_deg: f64,
    /// Reconstructed points that belong to the head (nearest true surface is the head's,
    /// within 5 mm), of a regular subsample of about 40 k of the cloud.
    pub points: usize,
    pub representation: DistanceStats,
    pub localisation: DistanceStats,
}

/// One calibration error level of [`representation`].
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ErrorLevel {
    pub hand_eye_error_mm: f64,
    pub hand_eye_error_deg: f64,
    pub robot_noise_mm: f64,
    pub robot_noise_deg: f64,
}

impl ErrorLevel {
    /// `k` times the simulator's default hand-eye error and robot noise.
    pub fn scaled(k: f64) -> ErrorLevel {
        let d = RgbdParams::default();
        ErrorLevel {
            hand_eye_error_mm: k * d.hand_eye_error_mm,
            hand_eye_error_deg: k * d.hand_eye_error_deg,
            robot_noise_mm: k * d.robot_noise_mm,
            robot_noise_deg: k * d.robot_noise_deg,
        }
    }
}

/// The rows per level, and the reconstruction of the largest localisation error where it lies
/// against the true head.
pub fn representation(
    levels: &[ErrorLevel],
    capture: &RgbdParams,
    seed: u64,
    mut progress: impl FnMut(),
) -> Result<(Vec<RepresentationRow>, Option<Exemplar>)> {
    if levels.is_empty() {
        return Err(Error::invalid(
            "levels",
            "no calibration error level to try",
        ));
    }
    let work = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
    let (mut rows, mut worst) = (Vec::new(), None);
    for (k, l) in levels.iter().enumerate() {
        let dir = work.path().join(format!("level{k}"));
        let cp = RgbdParams {
            hand_eye_error_mm: l.hand_eye_error_mm,
            hand_eye_error_deg: l.hand_eye_error_deg,
            robot_noise_mm: l.robot_noise_mm,
            robot_noise_deg: l.robot_noise_deg,
            robot_accuracy_mm: l.robot_noise_mm,
            robot_accuracy_deg: l.robot_noise_deg,
            seed,
            ..*capture
        };
        let truth = simulate_rgbd(&dir, &cp, false)?;
        let cloud = fuse_rgbd(&Capture::open(&dir)?, &FusionParams::default())?;
        let head = truth.head_ct.transformed(truth.base_from_ct.iso());
        let (head_bvh, scene_bvh) = (Bvh::new(&head)?, Bvh::new(&truth.scene_mesh)?);
        // the head's points: the head is their nearest true surface, within 5 mm (every k-th
        // point of the cloud, about 40 k: the statistics do not need more)
        let stride = (cloud.len() / 40_000).max(1);
        let points = head_points(&cloud.points, stride, &head_bvh, &scene_bvh);
        crate::cloud::check_points(&points, "reconstructed head", 100)?;
        let distances = |t: &Iso3| -> Vec<f64> {
            points
                .par_iter()
                .filter_map(|p| head_bvh.closest(&(t * p), 5.0).map(|h| h.distance))
                .collect()
        };
        let localisation = DistanceStats::of(&distances(&Iso3::identity()))?;
        let target = MeshTarget::new(&head)?;
        let fit = icp(
            &points,
            &target,
            &Iso3::identity(),
            &IcpParams {
                max_correspondence_mm: 5.0,
                ..Default::default()
            },
        )?;
        let representation = DistanceStats::of(&distances(&fit.target_from_source))?;
        keep_worst(&mut worst, localisation.rms_mm, || Exemplar {
            caption: format!(
                "The level of the largest localisation error: hand-eye error {:.2} mm / {:.2}°, \
                 robot noise {:.2} mm / {:.2}°; its head points where the reconstruction puts \
                 them, by signed distance to the true head (base frame, RMSE {:.3} mm).",
                l.hand_eye_error_mm,
                l.hand_eye_error_deg,
                l.robot_noise_mm,
                l.robot_noise_deg,
                localisation.rms_mm
            ),
            cloud: PointCloud::from_points(points.clone()),
            skin: truth.head_ct.clone(),
            registration: None,
            targets_ct: truth.targets_ct.clone(),
            base_from_ct: *truth.base_from_ct.iso(),
            cameras: truth.cameras(),
        });
        rows.push(RepresentationRow {
            hand_eye_error_mm: l.hand_eye_error_mm,
            hand_eye_error_deg: l.hand_eye_error_deg,
            robot_noise_mm: l.robot_noise_mm,
            robot_noise_deg: l.robot_noise_deg,
            points: points.len(),
            representation,
            localisation,
        });
        std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        progress();
    }
    Ok((rows, worst.map(|(_, e)| e)))
}
