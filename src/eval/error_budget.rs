//! `camreg eval error-budget`: is the predicted target error worth trusting? Each run calibrates
//! the hand-eye as a user would (board stations with robot and pixel noise, camreg's
//! refinement and its covariance), captures the head with the true mount and camera while the
//! manifest holds the calibrated mount and intrinsics off by a drawn error (with the
//! standard deviations it was drawn from), registers as `camreg register --capture` does, and
//! sets the predicted error and its 95 % bound beside the true error at every target (DESIGN
//! §12: median ratio, coverage, rank correlation). Both capture paths are judged apart: RGB-D
//! (depth fusion) and RGB (the multi-view stereo, seed 002's chain).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use super::Exemplar;
use crate::calib::handeye::{self, RefineOptions};
use crate::choice::Choice;
use crate::geometry::{Iso3, Point3};
use crate::io::points::NamedPoint;
use crate::register::pipeline::PipelineParams;
use crate::register::run::{self, Scan};
use crate::register::template::PatientPosition;
use crate::sim::rgbd::{simulate_rgbd, true_flange_from_cam, RgbdParams};
use crate::sim::scene::{Placement, SceneParams};
use crate::{Error, Result};

/// The capture a run registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CapturePath {
    /// Depth frames fused into leaves.
    Rgbd,
    /// Colour images through the multi-view stereo.
    Rgb,
}

impl Choice for CapturePath {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (CapturePath::Rgbd, "rgbd", "RGB-D frames, depth fusion"),
        (CapturePath::Rgb, "rgb", "RGB images, multi-view stereo"),
    ];
}

impl CapturePath {
    pub fn name(self) -> &'static str {
        crate::choice::name_of(self)
    }
}

/// Which capture paths an experiment runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Paths {
    Rgbd,
    Rgb,
    Both,
}

impl Choice for Paths {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (Paths::Rgbd, "rgbd", "RGB-D captures only"),
        (Paths::Rgb, "rgb", "RGB captures only"),
        (Paths::Both, "both", "each run on both paths"),
    ];
}

impl Paths {
    pub fn paths(self) -> &'static [CapturePath] {
        match self {
            Paths::Rgbd => &[CapturePath::Rgbd],
            Paths::Rgb => &[CapturePath::Rgb],
            Paths::Both => &[CapturePath::Rgbd, CapturePath::Rgb],
        }
    }
}

/// What the experiment varies over its runs.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BudgetParams {
    /// Runs on each path.
    pub runs: usize,
    pub seed: u64,
    pub capture: Paths,
    /// Size of the rendered RGB-D images.
    pub width: u32,
    pub height: u32,
    /// Size of the rendered RGB images (the stereo needs more pixels than depth fusion: at
    /// 480 × 360 and below it loses the mark and the registration's verdict rejects it).
    pub rgb_width: u32,
    pub rgb_height: u32,
}

impl Default for BudgetParams {
    fn default() -> Self {
        BudgetParams {
            runs: 200,
            seed: 1,
            capture: Paths::Both,
            width: 320,
            height: 240,
            rgb_width: 640,
            rgb_height: 480,
        }
    }
}

/// One run: how it was set up, what was predicted and what happened.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetRun {
    pub run: usize,
    pub path: CapturePath,
    pub position: String,
    pub views: usize,
    /// The calibration session: stations, corner noise (px), robot noise (mm, degrees).
    pub stations: usize,
    pub pixel_sd: f64,
    pub calib_robot_mm: f64,
    pub calib_robot_deg: f64,
    /// The calibrated mount's error at the camera (mm, degrees), against the truth.
    pub hand_eye_error_mm: f64,
    pub hand_eye_error_deg: f64,
    /// What the calibration stated: the RMS of its translation and rotation covariance (mm,
    /// degrees) and the factor its variances were grown by.
    pub hand_eye_stated_mm: f64,
    pub hand_eye_stated_deg: f64,
    pub hand_eye_inflation: f64,
    /// Robot noise of the capture (mm, degrees), depth noise factor over the default.
    pub capture_robot_mm: f64,
    pub capture_robot_deg: f64,
    /// Depth noise factor over the default (RGB-D; NaN for RGB).
    pub depth_noise_factor: f64,
    /// The intrinsics' stated standard deviations (focal length relative, principal point px)
    /// and the errors of the manifest's intrinsics, drawn from them.
    pub focal_sd_rel: f64,
    pub focal_error_rel: f64,
    pub principal_point_sd_px: f64,
    pub principal_point_error_px: f64,
    pub predicted_rms_mm: f64,
    pub true_rms_mm: f64,
    pub verdict: String,
    pub targets: Vec<TargetScore>,
    /// What a perfect predictor's truth would be: RMS TRE of [`ORACLE_DRAWS`] errors drawn from
    /// this run's own predicted covariance (the reference for the rank correlation).
    #[serde(skip)]
    pub oracle_rms_mm: Vec<f64>,
    /// The chance, by this run's own predicted covariance, that its worst target is beyond
    /// [`MAX_TRE_MM`] ([`ORACLE_TAIL_DRAWS`] draws).
    pub oracle_beyond: f64,
    /// The anatomy checks, as judged with the budget's distortion.
    pub anatomy: Option<crate::register::anatomy::AnatomyCheck>,
    /// A run that failed, with the reason (then it has no targets).
    pub error: Option<String>,
}

/// The tolerance every run's verdict is judged with (`--max-tre-mm`'s default).
pub const MAX_TRE_MM: f64 = run::DEFAULT_MAX_TRE_MM;

/// How many times each run's error is drawn from its own prediction for
/// [`BudgetSummary::spearman_perfect`].
pub const ORACLE_DRAWS: usize = 200;

/// How many draws [`BudgetRun::oracle_beyond`] takes: enough to see a tail of a tenth of a
/// percent.
pub const ORACLE_TAIL_DRAWS: usize = 20_000;

/// `draws` rigid errors drawn from the pose covariance `cov` about `centre`, seeded: each
/// one's RMS and largest error over `targets` (CT).
fn oracle_draws(
    cov: &nalgebra::Matrix6<f64>,
    centre: &Point3,
    targets: &[Point3],
    draws: usize,
    seed: u64,
) -> Vec<(f64, f64)> {
    let e = nalgebra::SymmetricEigen::new(*cov);
    let root = e.eigenvectors
        * nalgebra::Matrix6::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0).sqrt()));
    let maps: Vec<_> = targets
        .iter()
        .map(|t| crate::register::predict::target_map(t, centre))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..draws)
        .map(|_| {
            let z = nalgebra::Vector6::from_fn(|_, _| StandardNormal.sample(&mut rng));
            let d = root * z;
            let sq: Vec<f64> = maps.iter().map(|a| (a * d).norm_squared()).collect();
            let rms = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
            (rms, sq.iter().cloned().fold(0.0, f64::max).sqrt())
        })
        .collect()
}

/// The 95th percentile of a Poisson count of mean `lambda`: the most of a rare event a right
/// prediction leaves, 19 times in 20.
fn poisson_q95(lambda: f64) -> usize {
    let (mut k, mut p) = (0usize, (-lambda).exp());
    let mut cdf = p;
    while cdf < 0.95 && k < 100_000 {
        k += 1;
        p *= lambda / k as f64;
        cdf += p;
    }
    k
}

/// One target of one run: the prediction (RMS, median, 95 % bound) and the true error (mm).
#[derive(Debug, Clone, Serialize)]
pub struct TargetScore {
    pub target: String,
    pub predicted_mm: f64,
    pub median_mm: f64,
    pub bound95_mm: f64,
    pub true_mm: f64,
}

impl BudgetRun {
    /// A run whose registration the verdict itself rejects (ambiguous, inconsistent, not
    /// converged, …): a gross failure the budget does not claim to predict. `exceeds_tolerance`
    /// is the budget's own verdict and counts.
    pub fn flagged(&self) -> bool {
        self.error.is_none() && !matches!(self.verdict.as_str(), "ok" | "exceeds_tolerance")
    }
}

/// The experiment's verdict figures over every target of every successful run.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetSummary {
    pub path: CapturePath,
    pub runs: usize,
    /// Runs that errored, and runs whose verdict rejected the registration (left out of the
    /// figures, see [`BudgetRun::flagged`]; `flagged_true_rms_mm` says how far off they were).
    pub failed: usize,
    pub flagged: usize,
    pub flagged_true_rms_mm: Vec<f64>,
    pub targets: usize,
    /// Median of true / predicted (RMS) per target. For a right RMS prediction this is the
    /// median of |error| / RMS: 0.67 (one dominant axis) to 0.89 (isotropic), not 1.
    pub median_ratio: f64,
    /// Median of true / predicted median per target: 1 when the predicted distribution is right.
    pub median_ratio_to_median: f64,
    /// RMS of true / predicted (RMS) per target: 1 when the predicted RMS is right.
    pub rms_ratio: f64,
    /// Share of the targets whose true error lies inside the 95 % bound.
    pub coverage95: f64,
    /// Spearman rank correlation of each run's predicted and true RMS TRE.
    pub spearman: f64,
    /// The same correlation for a perfect predictor: each run's "true" error drawn from its
    /// own predicted distribution, [`ORACLE_DRAWS`] times; median and 5–95 % range. A run's
    /// TRE is one draw of a rigid error, so even a right prediction ranks the runs only this
    /// well; `spearman` is judged against it.
    pub spearman_perfect: [f64; 3],
    /// Range of the true RMS TRE over the runs (mm).
    pub true_rms_min_mm: f64,
    pub true_rms_max_mm: f64,
    /// Registered runs whose true worst-target error is beyond [`MAX_TRE_MM`], and how many of
    /// them ended `ok` (the gate let a registration through that it should have stopped).
    pub over_tolerance: usize,
    pub over_tolerance_ok: usize,
    /// What a perfect predictor leaves of those: the expected number of `ok` runs whose worst
    /// target is beyond the tolerance, each run's chance drawn from its own prediction, and
    /// that count's 95th percentile. A 95 % bound lets some through; how many depends on how
    /// many runs come near the tolerance, so `over_tolerance_ok` is judged against this.
    pub over_tolerance_ok_perfect: [f64; 2],
    /// Registered runs within the tolerance (no patient moved, the right anatomy) called
    /// `moved`, `anatomy_mismatch` or `mirrored`: false alarms.
    pub false_alarms: usize,
}

impl BudgetSummary {
    /// The figures in one line, as the command prints them and the page states them.
    pub fn line(&self) -> String {
        format!(
            "{} runs ({} failed, {} rejected by their own verdict and left out), {} targets: \
             median true/predicted {:.3} (a right RMS prediction gives 0.67–0.89), true/predicted \
             median {:.3}, RMS of true/predicted {:.3}; the 95 % bound covers {:.1} % (target \
             90–99 %); Spearman of the runs' RMS {:.3} (a perfect predictor, its truth drawn from \
             its own prediction: {:.3}, 5–95 % {:.3}–{:.3}); true RMS TRE {:.2}–{:.2} mm; {} \
             runs beyond {MAX_TRE_MM} mm at a target, {} of them ok (a perfect predictor: \
             {:.2}, 95 % at most {}); {} false alarms (moved, anatomy or mirrored within the \
             tolerance)",
            self.runs,
            self.failed,
            self.flagged,
            self.targets,
            self.median_ratio,
            self.median_ratio_to_median,
            self.rms_ratio,
            100.0 * self.coverage95,
            self.spearman,
            self.spearman_perfect[0],
            self.spearman_perfect[1],
            self.spearman_perfect[2],
            self.true_rms_min_mm,
            self.true_rms_max_mm,
            self.over_tolerance,
            self.over_tolerance_ok,
            self.over_tolerance_ok_perfect[0],
            self.over_tolerance_ok_perfect[1],
            self.false_alarms
        )
    }
}

/// The run on each path the prediction understated most (largest true over predicted RMS TRE),
/// for the page to draw.
pub type Worst = Vec<(CapturePath, Exemplar)>;

/// Runs the experiment: `p.runs` runs on each path of `p.capture` (run `k` of either path from
/// the same seed, so both see the same calibration session); `progress` is called after each.
pub fn error_budget(
    p: &BudgetParams,
    mut progress: impl FnMut(),
) -> Result<(Vec<BudgetRun>, Worst)> {
    if p.runs == 0 || p.runs > 100_000 {
        return Err(Error::param("runs", p.runs, "must be between 1 and 100000"));
    }
    let work = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
    let mut out = Vec::with_capacity(p.runs * p.capture.paths().len());
    let mut worst = Vec::new();
    for &path in p.capture.paths() {
        let mut w: Option<(f64, Exemplar)> = None;
        for run in 0..p.runs {
            let seed = p.seed.wrapping_mul(100_003).wrapping_add(run as u64);
            let dir = work.path().join(format!("{}{run}", path.name()));
            let (r, ex) = one_run(path, run, seed, p, &dir);
            let ratio = r.true_rms_mm / r.predicted_rms_mm;
            if let Some(ex) = ex.filter(|_| w.as_ref().is_none_or(|(x, _)| ratio > *x)) {
                w = Some((ratio, ex));
            }
            out.push(r);
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            }
            progress();
        }
        worst.extend(w.map(|(_, e)| (path, e)));
    }
    Ok((out, worst))
}

/// The intrinsics error of a run: standard deviations drawn log-uniform (focal length
/// 0.03–0.3 %, principal point 0.1–1.5 px of a 640-pixel-wide image, scaled to `width`: a
/// calibration from good to careless), the error one draw from them; from its own stream, so
/// the other draws of a seed stay as they were.
fn intrinsics_error(seed: u64, width: u32) -> [f64; 4] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1a7_71a5);
    let focal_sd = log_uniform(&mut rng, 3e-4, 3e-3);
    let pp_sd = log_uniform(&mut rng, 0.1, 1.5) * width as f64 / 640.0;
    let mut draw = |sd: f64| {
        let z: f64 = StandardNormal.sample(&mut rng);
        sd * z
    };
    let focal = draw(focal_sd);
    let pp = draw(pp_sd);
    [focal_sd, focal, pp_sd, pp]
}

/// A value drawn evenly on a log scale between `lo` and `hi`.
fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp()
}

/// One run, and its registration as an exemplar when it got that far.
fn one_run(
    path: CapturePath,
    run: usize,
    seed: u64,
    p: &BudgetParams,
    dir: &std::path::Path,
) -> (BudgetRun, Option<Exemplar>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // the calibration session's quality: one log-uniform factor over a factor 40 scales corner
    // and robot noise together (each also drawn within a factor 2), so the hand-eye errs evenly
    // on a log scale from ~0.05 to a few mm
    let quality = log_uniform(&mut rng, 1.0, 40.0);
    let stations = rng.random_range(8..=20);
    let pixel_sd = 0.05 * quality * log_uniform(&mut rng, 0.7, 1.4);
    let calib_robot_mm = 0.02 * quality * log_uniform(&mut rng, 0.7, 1.4);
    let calib_robot_deg = calib_robot_mm * 0.15;
    // the stereo needs more views than fusion to see every part of the head twice
    let views = match path {
        CapturePath::Rgbd => rng.random_range(8..=28),
        CapturePath::Rgb => rng.random_range(14..=28),
    };
    let position = PatientPosition::ALL[rng.random_range(0..4)];
    // a robot from a repeatable arm to an absolute accuracy of most serial arms
    let capture_robot_mm = log_uniform(&mut rng, 0.05, 0.8);
    let capture_robot_deg = capture_robot_mm * 0.2;
    let depth_noise_factor = log_uniform(&mut rng, 0.5, 2.0);
    let (width, height) = match path {
        CapturePath::Rgbd => (p.width, p.height),
        CapturePath::Rgb => (p.rgb_width, p.rgb_height),
    };
    let [focal_sd_rel, focal_error_rel, principal_point_sd_px, principal_point_error_px] =
        intrinsics_error(seed, width);
    let mut r = BudgetRun {
        run,
        path,
        position: position.name().to_string(),
        views,
        stations,
        pixel_sd,
        calib_robot_mm,
        calib_robot_deg,
        hand_eye_error_mm: f64::NAN,
        hand_eye_error_deg: f64::NAN,
        hand_eye_stated_mm: f64::NAN,
        hand_eye_stated_deg: f64::NAN,
        hand_eye_inflation: f64::NAN,
        capture_robot_mm,
        capture_robot_deg,
        depth_noise_factor: match path {
            CapturePath::Rgbd => depth_noise_factor,
            CapturePath::Rgb => f64::NAN,
        },
        focal_sd_rel,
        focal_error_rel,
        principal_point_sd_px,
        principal_point_error_px,
        predicted_rms_mm: f64::NAN,
        true_rms_mm: f64::NAN,
        verdict: String::new(),
        targets: Vec::new(),
        oracle_rms_mm: Vec::new(),
        oracle_beyond: f64::NAN,
        anatomy: None,
        error: None,
    };
    let result = (|| -> Result<Exemplar> {
        // 1. calibrate the mount from board stations
        let x_true = *true_flange_from_cam().iso();
        let set = crate::sim::handeye::handeye_set(seed, stations, 0.0, 0.0);
        let camera = crate::sim::rgbd::default_intrinsics(640, 480);
        let (nt, nr) = (
            crate::sim::gaussian("calibration robot noise (mm)", calib_robot_mm)?,
            crate::sim::gaussian(
                "calibration robot noise (deg)",
                calib_robot_deg.to_radians(),
            )?,
        );
        let robot: Vec<Iso3> = set
            .base_from_flange
            .iter()
            .map(|f| {
                // the same camera stations, carried by the simulated mount
                let flange = f * set.flange_from_cam * x_true.inverse();
                let w = nalgebra::Vector3::from_fn(|_, _| nr.sample(&mut rng));
                let v = nalgebra::Vector3::from_fn(|_, _| nt.sample(&mut rng));
                flange * Iso3::new(v, w)
            })
            .collect();
        let views_b = crate::sim::handeye::projected_board_views(
            &camera,
            &set.cam_from_target,
            pixel_sd,
            &mut rng,
        );
        let refs: Vec<&crate::calib::BoardView> = views_b.iter().collect();
        let opts = RefineOptions {
            robot_sigma_mm: calib_robot_mm,
            robot_sigma_deg: calib_robot_deg,
            ..Default::default()
        };
        let cal = handeye::calibrate(&robot, &refs, &camera, &opts)?;
        let u = cal.uncertainty.as_ref().ok_or(Error::Numerical {
            what: "simulated calibration",
            message: "no hand-eye covariance".into(),
        })?;
        let d = crate::uncertainty::pose_delta(&x_true, &cal.flange_from_cam);
        r.hand_eye_error_mm = d.fixed_rows::<3>(3).norm();
        r.hand_eye_error_deg = d.fixed_rows::<3>(0).norm().to_degrees();
        let c = &u.covariance;
        r.hand_eye_stated_mm = (c[3][3] + c[4][4] + c[5][5]).sqrt();
        r.hand_eye_stated_deg = (c[0][0] + c[1][1] + c[2][2]).sqrt().to_degrees();
        r.hand_eye_inflation = u.inflation;
        // 2. capture with the true mount and camera, the calibrated ones in the manifest
        let base = RgbdParams::default();
        let cp = RgbdParams {
            views,
            width,
            height,
            depth: path == CapturePath::Rgbd,
            robot_noise_mm: capture_robot_mm,
            robot_noise_deg: capture_robot_deg,
            robot_accuracy_mm: capture_robot_mm,
            robot_accuracy_deg: capture_robot_deg,
            depth_noise_base_mm: base.depth_noise_base_mm * depth_noise_factor,
            depth_noise_per_m2_mm: base.depth_noise_per_m2_mm * depth_noise_factor,
            believed_hand_eye: Some((cal.flange_from_cam, u.covariance)),
            focal_error_rel,
            principal_point_error_px,
            intrinsics_sd: Some([focal_sd_rel, principal_point_sd_px]),
            scene: SceneParams {
                placement: Placement::new(position),
                ..Default::default()
            },
            seed,
            ..base
        };
        let truth = simulate_rgbd(dir, &cp, false)?;
        // 3. reconstruct and register as `camreg register --capture` does, and predict
        let scan = Scan::of_capture(dir, true, &Default::default())?;
        let pp = PipelineParams {
            seed,
            position: Some(position),
            ..Default::default()
        };
        let named: Vec<NamedPoint> = truth
            .targets_ct
            .iter()
            .enumerate()
            .map(|(i, t)| NamedPoint {
                name: format!("T{:02}", i + 1),
                position: *t,
            })
            .collect();
        let o = run::register(&scan, &truth.head_ct, Some(&named), &pp, MAX_TRE_MM)?;
        let reg = o.registration;
        let b = o.budget.ok_or(Error::Numerical {
            what: "error budget",
            message: reg.warnings.last().cloned().unwrap_or_default(),
        })?;
        r.anatomy = reg.anatomy.clone();
        let base_from_ct = reg.ct_from_base.inverse();
        for (t, n) in b.per_target.iter().zip(&named) {
            let ct = n.position;
            let e = (base_from_ct * ct - truth.base_from_ct.transform_point(&ct)).norm();
            r.targets.push(TargetScore {
                target: n.name.clone(),
                predicted_mm: t.predicted_mm,
                median_mm: t.median_mm,
                bound95_mm: t.bound95_mm,
                true_mm: e,
            });
        }
        let n = r.targets.len().max(1) as f64;
        r.true_rms_mm = (r.targets.iter().map(|t| t.true_mm.powi(2)).sum::<f64>() / n).sqrt();
        r.predicted_rms_mm = b.total_tre_mm;
        let total: nalgebra::Matrix6<f64> = b.covariance.iter().sum();
        let cts: Vec<Point3> = named.iter().map(|t| t.position).collect();
        let draws = oracle_draws(&total, &b.centre, &cts, ORACLE_TAIL_DRAWS, seed ^ 0x0_5eed);
        r.oracle_rms_mm = draws[..ORACLE_DRAWS].iter().map(|d| d.0).collect();
        r.oracle_beyond =
            draws.iter().filter(|d| d.1 > MAX_TRE_MM).count() as f64 / draws.len() as f64;
        r.verdict = reg.verdict.clone();
        Ok(Exemplar {
            caption: format!(
                "The {} run the prediction understated most: run {run}, {} views, {}, RMS TRE \
                 {:.3} mm against {:.3} mm predicted, verdict {}.",
                path.name(),
                truth.base_from_cam.len(),
                position.name(),
                r.true_rms_mm,
                r.predicted_rms_mm,
                reg.verdict
            ),
            skin: truth.head_ct.clone(),
            registration: Some(reg),
            targets_ct: cts,
            base_from_ct: *truth.base_from_ct.iso(),
            cameras: truth.cameras(),
            cloud: scan.cloud,
        })
    })();
    match result {
        Ok(ex) => (r, Some(ex)),
        Err(e) => {
            tracing::warn!("error-budget {} run {run}: {e}", path.name());
            r.error = Some(e.to_string());
            (r, None)
        }
    }
}

/// The verdict figures of each path the runs took, over its runs that succeeded.
pub fn summarise(runs: &[BudgetRun]) -> Result<Vec<BudgetSummary>> {
    CapturePath::CHOICES
        .iter()
        .map(|c| c.0)
        .filter(|&path| runs.iter().any(|r| r.path == path))
        .map(|path| {
            let of_path: Vec<&BudgetRun> = runs.iter().filter(|r| r.path == path).collect();
            summarise_path(path, &of_path)
        })
        .collect()
}

/// The verdict figures of one path's runs.
fn summarise_path(path: CapturePath, runs: &[&BudgetRun]) -> Result<BudgetSummary> {
    let ok: Vec<&BudgetRun> = runs
        .iter()
        .copied()
        .filter(|r| r.error.is_none() && !r.flagged())
        .collect();
    let targets: Vec<&TargetScore> = ok.iter().flat_map(|r| &r.targets).collect();
    if targets.is_empty() {
        return Err(Error::invalid(
            "error-budget runs",
            format!("no {} run succeeded", path.name()),
        ));
    }
    let registered: Vec<&BudgetRun> = runs.iter().copied().filter(|r| r.error.is_none()).collect();
    let beyond = |r: &BudgetRun| r.targets.iter().any(|t| t.true_mm > MAX_TRE_MM);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let ratio = |t: &TargetScore| t.true_mm / t.predicted_mm.max(1e-12);
    let covered = targets.iter().filter(|t| t.true_mm <= t.bound95_mm).count();
    let pred: Vec<f64> = ok.iter().map(|r| r.predicted_rms_mm).collect();
    let truth: Vec<f64> = ok.iter().map(|r| r.true_rms_mm).collect();
    Ok(BudgetSummary {
        path,
        runs: runs.len(),
        failed: runs.iter().filter(|r| r.error.is_some()).count(),
        flagged: runs.iter().filter(|r| r.flagged()).count(),
        flagged_true_rms_mm: runs
            .iter()
            .filter(|r| r.flagged())
            .map(|r| r.true_rms_mm)
            .collect(),
        targets: targets.len(),
        median_ratio: median(targets.iter().map(|t| ratio(t)).collect()),
        median_ratio_to_median: median(
            targets
                .iter()
                .map(|t| t.true_mm / t.median_mm.max(1e-12))
                .collect(),
        ),
        rms_ratio: (targets.iter().map(|t| ratio(t).powi(2)).sum::<f64>() / targets.len() as f64)
            .sqrt(),
        coverage95: covered as f64 / targets.len() as f64,
        spearman: spearman(&pred, &truth),
        spearman_perfect: {
            let mut v: Vec<f64> = (0..ORACLE_DRAWS)
                .map(|k| {
                    let o: Vec<f64> = ok
                        .iter()
                        .map(|r| r.oracle_rms_mm.get(k).copied().unwrap_or(f64::NAN))
                        .collect();
                    spearman(&pred, &o)
                })
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            let q = |f: f64| {
                v.get(((v.len() as f64 - 1.0) * f).round() as usize)
                    .copied()
                    .unwrap_or(f64::NAN)
            };
            [q(0.5), q(0.05), q(0.95)]
        },
        true_rms_min_mm: truth.iter().cloned().fold(f64::INFINITY, f64::min),
        true_rms_max_mm: truth.iter().cloned().fold(0.0, f64::max),
        over_tolerance: registered.iter().filter(|r| beyond(r)).count(),
        over_tolerance_ok: registered
            .iter()
            .filter(|r| beyond(r) && r.verdict == "ok")
            .count(),
        over_tolerance_ok_perfect: {
            let lambda: f64 = registered
                .iter()
                .filter(|r| r.verdict == "ok")
                .map(|r| r.oracle_beyond)
                .filter(|p| p.is_finite())
                .sum();
            [lambda, poisson_q95(lambda) as f64]
        },
        false_alarms: registered
            .iter()
            .filter(|r| {
                !beyond(r)
                    && matches!(
                        r.verdict.as_str(),
                        "moved" | "anatomy_mismatch" | "mirrored"
                    )
            })
            .count(),
    })
}

/// Spearman's rank correlation (average ranks for ties); NaN for fewer than three values.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() || a.len() < 3 {
        return f64::NAN;
    }
    let ranks = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        let mut k = 0;
        while k < idx.len() {
            let mut e = k;
            while e + 1 < idx.len() && v[idx[e + 1]] == v[idx[k]] {
                e += 1;
            }
            for &i in &idx[k..=e] {
                r[i] = (k + e) as f64 / 2.0;
            }
            k = e + 1;
        }
        r
    };
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_errors_are_drawn_from_their_stated_range_and_scale_with_the_image() {
        for seed in 0..50 {
            let [f_sd, f, pp_sd, pp] = intrinsics_error(seed, 640);
            assert!((3e-4..=3e-3).contains(&f_sd) && (0.1..=1.5).contains(&pp_sd));
            assert!(f.abs() < 6.0 * f_sd && pp.abs() < 6.0 * pp_sd);
            // the same draw, in pixels of an image half as wide
            let [f_sd2, f2, pp_sd2, pp2] = intrinsics_error(seed, 320);
            assert_eq!((f_sd2, f2), (f_sd, f));
            assert!((pp_sd2 - pp_sd / 2.0).abs() < 1e-12 && (pp2 - pp / 2.0).abs() < 1e-12);
        }
        assert_ne!(intrinsics_error(1, 640), intrinsics_error(2, 640));
    }

    #[test]
    fn a_poisson_count_stays_within_its_95th_percentile_19_times_in_20() {
        assert_eq!(poisson_q95(0.0), 0);
        // Poisson(1): P(X ≤ 2) = 0.920, P(X ≤ 3) = 0.981
        assert_eq!(poisson_q95(1.0), 3);
        // Poisson(0.05): P(X = 0) = 0.951
        assert_eq!(poisson_q95(0.05), 0);
        assert_eq!(poisson_q95(0.06), 1);
    }

    #[test]
    fn oracle_draws_spread_as_their_covariance_and_repeat_with_their_seed() {
        // 1 mm sd along x only: every target moves by the same |x|
        let mut cov = nalgebra::Matrix6::zeros();
        cov[(3, 3)] = 1.0;
        let ts = [Point3::new(10.0, 0.0, 0.0), Point3::new(0.0, 20.0, 5.0)];
        let d = oracle_draws(&cov, &Point3::origin(), &ts, 20_000, 7);
        assert_eq!(d, oracle_draws(&cov, &Point3::origin(), &ts, 20_000, 7));
        let ms: f64 = d.iter().map(|x| x.0 * x.0).sum::<f64>() / d.len() as f64;
        assert!((ms - 1.0).abs() < 0.03, "{ms}");
        assert!(d.iter().all(|x| (x.0 - x.1).abs() < 1e-9));
        // P(|x| > 2 sd) = 4.55 %
        let beyond = d.iter().filter(|x| x.1 > 2.0).count() as f64 / d.len() as f64;
        assert!((beyond - 0.0455).abs() < 0.005, "{beyond}");
    }

    #[test]
    fn spearman_is_one_for_monotone_and_minus_one_for_reversed() {
        let a = [1.0, 2.0, 3.0, 10.0];
        assert!((spearman(&a, &[0.1, 0.5, 0.7, 0.8]) - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // SciPy: spearmanr([1,2,3,4,5], [2,1,4,3,5]) = 0.8
        let r = spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 1.0, 4.0, 3.0, 5.0]);
        assert!((r - 0.8).abs() < 1e-12, "{r}");
        assert!(spearman(&[1.0], &[1.0]).is_nan());
    }
}
