//! Patient tracking after the registration: every new RGB-D frame, alone (no fusion), is
//! registered to the CT skin from the last pose, and the head's displacement at the targets
//! says whether the registration still holds.
//!
//! Per frame: the depth pixels (every `stride`-th) back-projected into the base frame; the head
//! points are those inside a shell around the CT skin at the last pose (a voxel mask of the
//! skin grown by `shell_mm`, built once, so the table, the head frame and a hand held in front
//! fall out without a search); a warm-started point-to-plane ICP ([`crate::register::icp`])
//! against the skin sampled densely with its normals (a KD-tree, built once); then the state:
//!
//! - `lost` when the frame cannot be trusted: too few head points, fewer than `min_visible` of
//!   the reference frame's (an occluder, the head out of view), a poor fit (fitness, RMSE) or
//!   an ICP that did not converge. The pose is not taken: the next frame starts from the last
//!   good one, and no pose is reported as tracking.
//! - `moved` when a target is displaced by more than `tolerance_mm` from the reference (the
//!   first good frame's pose: a single view's calibration error is the same in every frame
//!   from a station, so it does not count as motion).
//! - `tracking` otherwise.
//!
//! Each frame also carries its own predicted error (the fit's, [`predict_error_shared`], with
//! the number of points sharing one error measured on the reference frame) and its time.

pub mod source;
pub mod stream;

use std::time::Instant;

use serde::Serialize;

use crate::camera::Intrinsics;
use crate::cloud::PointCloud;
use crate::geometry::pose::{Base, Cam, Ct};
use crate::geometry::{Iso3, Point3, Pose};
use crate::mesh::TriangleMesh;
use crate::register::icp::{icp_with_partners, IcpParams, Method, Rejection};
use crate::register::kernel::RobustKernel;
use crate::register::predict::{predict_error_shared, shared_error_points};
use crate::register::target::CloudTarget;
use crate::{Error, Result};

pub use source::Frame;

/// How the tracker reads a frame and judges it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackParams {
    /// A target displaced more than this from the reference is `moved` (mm).
    pub tolerance_mm: f64,
    /// Every `stride`-th pixel in x and y is read.
    pub stride: usize,
    /// Head points passed to the ICP at most (evenly thinned).
    pub max_points: usize,
    /// A point within this of the CT skin at the last pose is a head point (mm).
    pub shell_mm: f64,
    /// The ICP's correspondence distance (mm): frames are near each other, so it is small.
    pub max_correspondence_mm: f64,
    pub max_iterations: usize,
    /// Fewer head points than this is `lost`.
    pub min_points: usize,
    /// Fewer head points than this share of the reference frame's is `lost` (occluded).
    pub min_visible: f64,
    /// A fit with a smaller share of head points within the correspondence distance, or a
    /// larger inlier RMSE (mm), is `lost`.
    pub min_fitness: f64,
    pub max_rmse_mm: f64,
    /// Spacing of the CT skin's sample points (mm).
    pub sample_mm: f64,
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            tolerance_mm: 1.0,
            stride: 2,
            max_points: 8000,
            shell_mm: 6.0,
            max_correspondence_mm: 3.0,
            max_iterations: 30,
            min_points: 500,
            min_visible: 0.6,
            min_fitness: 0.9,
            max_rmse_mm: 1.5,
            sample_mm: 0.7,
        }
    }
}

impl TrackParams {
    /// Errors on a value out of its sane range, naming it.
    pub fn validate(&self) -> Result<()> {
        let f = |name: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, format!("must be within {lo}..{hi}")))
            }
        };
        f("tolerance_mm", self.tolerance_mm, 0.01, 100.0)?;
        f("stride", self.stride as f64, 1.0, 64.0)?;
        f("max_points", self.max_points as f64, 50.0, 1e7)?;
        f("shell_mm", self.shell_mm, 0.5, 100.0)?;
        f(
            "max_correspondence_mm",
            self.max_correspondence_mm,
            0.1,
            100.0,
        )?;
        f("max_iterations", self.max_iterations as f64, 1.0, 1000.0)?;
        f("min_points", self.min_points as f64, 6.0, 1e7)?;
        f("min_visible", self.min_visible, 0.0, 1.0)?;
        f("min_fitness", self.min_fitness, 0.0, 1.0)?;
        f("max_rmse_mm", self.max_rmse_mm, 0.01, 100.0)?;
        f("sample_mm", self.sample_mm, 0.1, 10.0)?;
        Ok(())
    }
}

/// What a frame says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Tracking,
    Moved,
    Lost,
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Tracking => "tracking",
            State::Moved => "moved",
            State::Lost => "lost",
        }
    }
}

/// One frame's result.
#[derive(Debug, Clone, Serialize)]
pub struct FrameReport {
    pub frame: usize,
    pub t_s: f64,
    pub state: State,
    /// Why the frame is `lost` (or what moved), in words.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The head's pose this frame (`None` when lost: no pose is offered then).
    #[serde(rename = "T_base_ct", serialize_with = "crate::io::json::ser_opt_iso")]
    pub base_from_ct: Option<Iso3>,
    /// Each target's displacement from the reference pose (mm, base frame) and the largest.
    pub displacement_mm: Vec<f64>,
    pub max_displacement_mm: f64,
    /// Head points found, and their share of the reference frame's.
    pub points: usize,
    pub visible: f64,
    pub fitness: f64,
    pub rmse_mm: f64,
    pub iterations: usize,
    /// This frame's own predicted error at the targets (RMS, mm).
    pub predicted_mm: f64,
    /// From the frame handed in to the report (ms).
    pub latency_ms: f64,
}

/// The CT skin prepared for tracking: its dense sample (KD-tree with normals) and a voxel mask
/// of the shell around it (CT frame).
struct Skin {
    target: CloudTarget,
    shell: Shell,
}

/// Voxels (CT frame) within `shell_mm` of the skin: a head point test without a search.
struct Shell {
    lo: Point3,
    cell: f64,
    dims: [usize; 3],
    inside: Vec<bool>,
}

impl Shell {
    fn new(samples: &[Point3], shell_mm: f64) -> Result<Shell> {
        let cell = (shell_mm / 3.0).max(0.5);
        let (lo, hi) = crate::cloud::bounds(samples)
            .ok_or_else(|| Error::invalid("CT skin", "has no points"))?;
        let lo = lo - crate::geometry::Vector3::repeat(shell_mm + cell);
        let hi = hi + crate::geometry::Vector3::repeat(shell_mm + cell);
        let dims = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / cell).ceil() as usize + 1);
        let total = dims[0] * dims[1] * dims[2];
        crate::limits::check_memory("tracking shell", total as u64, 1)?;
        let mut inside = vec![false; total];
        let reach = (shell_mm / cell).ceil() as i64;
        let r2 = (shell_mm / cell).powi(2);
        for p in samples {
            let c = [0, 1, 2].map(|a| ((p[a] - lo[a]) / cell) as i64);
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    for dz in -reach..=reach {
                        if ((dx * dx + dy * dy + dz * dz) as f64) > r2 {
                            continue;
                        }
                        let (x, y, z) = (c[0] + dx, c[1] + dy, c[2] + dz);
                        if x >= 0 && y >= 0 && z >= 0 {
                            let (x, y, z) = (x as usize, y as usize, z as usize);
                            if x < dims[0] && y < dims[1] && z < dims[2] {
                                inside[(x * dims[1] + y) * dims[2] + z] = true;
                            }
                        }
                    }
                }
            }
        }
        Ok(Shell {
            lo,
            cell,
            dims,
            inside,
        })
    }

    fn contains(&self, p: &Point3) -> bool {
        let c = [0, 1, 2].map(|a| (p[a] - self.lo[a]) / self.cell);
        if c.iter().any(|v| v.is_nan() || *v < 0.0) {
            return false;
        }
        let [x, y, z] = c.map(|v| v as usize);
        x < self.dims[0]
            && y < self.dims[1]
            && z < self.dims[2]
            && self.inside[(x * self.dims[1] + y) * self.dims[2] + z]
    }
}

/// The tracker: the prepared skin, the targets, the reference and the last good pose.
pub struct Tracker {
    params: TrackParams,
    skin: Skin,
    intrinsics: Intrinsics,
    table: Vec<(f64, f64)>,
    targets_ct: Vec<Point3>,
    registered: Pose<Base, Ct>,
    last: Pose<Base, Ct>,
    reference: Option<Reference>,
    frames: usize,
}

/// The first good frame: its pose, its head point count and the fit's shared-error size.
#[derive(Debug, Clone, Copy)]
struct Reference {
    base_from_ct: Pose<Base, Ct>,
    points: usize,
    patch_points: f64,
}

impl Tracker {
    /// A tracker of the head whose skin (CT) was registered at `base_from_ct`, watched by a
    /// camera with `intrinsics`, judged at `targets_ct`. Errors on a skin without triangles,
    /// no targets or bad parameters.
    pub fn new(
        skin: &TriangleMesh,
        base_from_ct: Pose<Base, Ct>,
        targets_ct: &[Point3],
        intrinsics: Intrinsics,
        params: TrackParams,
    ) -> Result<Tracker> {
        params.validate()?;
        skin.validate("CT skin")?;
        if skin.faces.is_empty() {
            return Err(Error::invalid("CT skin", "has no triangles"));
        }
        if targets_ct.is_empty() {
            return Err(Error::invalid("targets", "none given: nothing to track"));
        }
        let m = base_from_ct.iso().to_homogeneous();
        if !m.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("T_base_ct", "is not finite"));
        }
        let n = (skin.area() / params.sample_mm.powi(2)).ceil() as usize;
        crate::limits::check_count("CT skin samples", n, 100, 20_000_000)?;
        let cloud: PointCloud = skin.sample_surface(n, 0x7ac)?;
        let shell = Shell::new(&cloud.points, params.shell_mm)?;
        Ok(Tracker {
            params,
            skin: Skin {
                target: CloudTarget::new(&cloud)?,
                shell,
            },
            table: intrinsics.undistortion_table(),
            intrinsics,
            targets_ct: targets_ct.to_vec(),
            registered: base_from_ct,
            last: base_from_ct,
            reference: None,
            frames: 0,
        })
    }

    /// The head points of a frame (base frame): its pixels back-projected, those inside the
    /// skin's shell at the last pose, evenly thinned to `max_points`; with how many were found.
    fn head_points(&self, f: &Frame) -> Result<(Vec<Point3>, usize)> {
        let (w, h) = (
            self.intrinsics.width as usize,
            self.intrinsics.height as usize,
        );
        if (f.width as usize, f.height as usize) != (w, h) || f.z.len() != w * h {
            return Err(Error::invalid(
                format!("frame {}", f.index),
                format!(
                    "is {}×{} with {} depth values, the camera {w}×{h}",
                    f.width,
                    f.height,
                    f.z.len()
                ),
            ));
        }
        let base_from_cam = f.base_from_cam.iso();
        let ct_from_cam = self.last.iso().inverse() * base_from_cam;
        let s = self.params.stride;
        let found: Vec<Point3> = {
            use rayon::prelude::*;
            (0..h)
                .into_par_iter()
                .step_by(s)
                .flat_map_iter(|y| {
                    (0..w).step_by(s).filter_map(move |x| {
                        let i = y * w + x;
                        let z = f.z[i];
                        if !(z > 0.0 && z.is_finite()) {
                            return None;
                        }
                        let (xn, yn) = self.table[i];
                        let pc = Point3::new(xn * z, yn * z, z);
                        self.skin
                            .shell
                            .contains(&(ct_from_cam * pc))
                            .then(|| base_from_cam * pc)
                    })
                })
                .collect()
        };
        let n = found.len();
        let step = n.div_ceil(self.params.max_points).max(1);
        Ok((found.into_iter().step_by(step).collect(), n))
    }

    /// Tracks one frame. Errors only on a frame that does not fit the camera (size); a frame
    /// the head cannot be followed in is a `lost` report.
    pub fn update(&mut self, f: &Frame) -> Result<FrameReport> {
        let start = Instant::now();
        let p = self.params;
        let (points, found) = self.head_points(f)?;
        let reference_points = self.reference.map(|r| r.points);
        let visible = reference_points.map_or(1.0, |r| found as f64 / r.max(1) as f64);
        let mut report = FrameReport {
            frame: f.index,
            t_s: f.t_s,
            state: State::Lost,
            reason: None,
            base_from_ct: None,
            displacement_mm: Vec::new(),
            max_displacement_mm: 0.0,
            points: found,
            visible,
            fitness: 0.0,
            rmse_mm: 0.0,
            iterations: 0,
            predicted_mm: 0.0,
            latency_ms: 0.0,
        };
        self.frames += 1;
        let lost = |mut r: FrameReport, why: String| {
            r.reason = Some(why);
            r.latency_ms = start.elapsed().as_secs_f64() * 1e3;
            Ok(r)
        };
        if found < p.min_points {
            return lost(
                report,
                format!("{found} head points, fewer than {}", p.min_points),
            );
        }
        if visible < p.min_visible {
            return lost(
                report,
                format!(
                    "{found} head points, {:.0} % of the reference frame's (at least {:.0} %): the head is hidden or out of view",
                    100.0 * visible,
                    100.0 * p.min_visible
                ),
            );
        }
        let icp_p = IcpParams {
            method: Method::PointToPlane,
            max_correspondence_mm: p.max_correspondence_mm,
            // a smooth weight rather than a cut: a pair set that flips between iterations
            // keeps a cut from ever settling (measured: 9 of 3 000 still frames lost so)
            rejection: Rejection::None,
            kernel: RobustKernel::Tukey {
                c_mm: p.max_correspondence_mm,
            },
            // an update of 1/500 of the tolerance: far below what is judged (at the default
            // 1 mm, a seventh of a frame's own jitter), above the flicker of closest samples
            // (at a thousandth, 6 of 3 000 still frames never settled: measured)
            criteria: crate::register::criteria::ConvergenceCriteria {
                max_iterations: p.max_iterations,
                rotation_tolerance_rad: 2e-5 * p.tolerance_mm,
                translation_tolerance_mm: 2e-3 * p.tolerance_mm,
            },
            ..Default::default()
        };
        let ct_from_base = self.last.iso().inverse();
        let (reg, partners) =
            match icp_with_partners(&points, &self.skin.target, &ct_from_base, &icp_p) {
                Ok(r) => r,
                Err(e) => return lost(report, format!("the fit failed: {e}")),
            };
        report.fitness = reg.fitness;
        report.rmse_mm = reg.inlier_rmse_mm;
        report.iterations = reg.iterations;
        if !reg.converged {
            return lost(
                report,
                format!("the fit did not converge in {} iterations", reg.iterations),
            );
        }
        if reg.fitness < p.min_fitness || reg.inlier_rmse_mm > p.max_rmse_mm {
            return lost(
                report,
                format!(
                    "the fit is poor: fitness {:.3} (at least {}), RMSE {:.2} mm (at most {})",
                    reg.fitness, p.min_fitness, reg.inlier_rmse_mm, p.max_rmse_mm
                ),
            );
        }
        let pose: Pose<Base, Ct> = Pose::from_iso(reg.target_from_source.inverse());
        let residuals: Vec<crate::metrics::PlaneResidual> = partners
            .iter()
            .filter_map(|(q, c)| {
                let n = c.normal?;
                Some((*q, n, n.dot(&(q - c.point))))
            })
            .collect();
        let reference = match self.reference {
            Some(r) => r,
            None => {
                let r = Reference {
                    base_from_ct: pose,
                    points: found,
                    patch_points: shared_error_points(&residuals)?,
                };
                self.reference = Some(r);
                report.visible = 1.0;
                r
            }
        };
        report.predicted_mm =
            predict_error_shared(&residuals, &self.targets_ct, reference.patch_points)
                .map_or(f64::NAN, |e| e.tre_mm);
        report.displacement_mm = displacement(&reference.base_from_ct, &pose, &self.targets_ct);
        report.max_displacement_mm = largest(&report.displacement_mm);
        report.base_from_ct = Some(*pose.iso());
        self.last = pose;
        if report.max_displacement_mm > p.tolerance_mm {
            report.state = State::Moved;
            report.reason = Some(format!(
                "a target moved {:.2} mm (tolerance {} mm)",
                report.max_displacement_mm, p.tolerance_mm
            ));
        } else {
            report.state = State::Tracking;
        }
        report.latency_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(report)
    }

    /// How far the reference pose lies from the registration at the targets (mm, largest):
    /// what a single view's calibration error (or motion before tracking began) puts between
    /// them. `None` before the first good frame.
    pub fn start_offset_mm(&self) -> Option<f64> {
        self.reference.map(|r| {
            largest(&displacement(
                &self.registered,
                &r.base_from_ct,
                &self.targets_ct,
            ))
        })
    }
}

/// Each target's distance (mm, base frame) between its place under pose `a` and under `b`.
pub fn displacement(a: &Pose<Base, Ct>, b: &Pose<Base, Ct>, targets_ct: &[Point3]) -> Vec<f64> {
    targets_ct
        .iter()
        .map(|t| (a.iso() * t - b.iso() * t).norm())
        .collect()
}

/// The largest of non-negative values (0 for none).
pub fn largest(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

/// Median, 95th and 99th percentile and maximum of `latencies_ms` (sorted in place); zeros
/// for none.
pub fn latency_quantiles(latencies_ms: &mut [f64]) -> [f64; 4] {
    if latencies_ms.is_empty() {
        return [0.0; 4];
    }
    latencies_ms.sort_by(f64::total_cmp);
    let n = latencies_ms.len() - 1;
    [0.5, 0.95, 0.99, 1.0].map(|f| latencies_ms[(n as f64 * f).round() as usize])
}

/// A camera frame's pose, for [`Frame`]s built by hand.
pub fn frame_pose(base_from_cam: Iso3) -> Pose<Base, Cam> {
    Pose::from_iso(base_from_cam)
}

/// A tracking run in figures.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub frames: usize,
    /// Stream time from the first frame to the last (s), and frames tracked per second of
    /// wall time.
    pub duration_s: f64,
    pub rate_fps: f64,
    /// Per-frame latency, frame in to report out (ms): median, 95th and 99th percentile, max.
    pub latency_ms: [f64; 4],
    /// Frames in each state, and the first frame of each.
    pub tracking: usize,
    pub moved: usize,
    pub lost: usize,
    pub first_moved: Option<usize>,
    pub first_lost: Option<usize>,
    /// The largest target displacement of a frame not lost (mm).
    pub max_displacement_mm: f64,
    /// How far the first good frame's pose lies from the registration (mm, largest target).
    pub start_offset_mm: Option<f64>,
}

impl Summary {
    /// One line for a person.
    pub fn line(&self) -> String {
        format!(
            "{} frames in {:.1} s of stream at {:.1} frames/s (latency median {:.1} ms, 95 % {:.1} ms): {} tracking, {} moved{}, {} lost{}; largest displacement {:.2} mm",
            self.frames,
            self.duration_s,
            self.rate_fps,
            self.latency_ms[0],
            self.latency_ms[1],
            self.tracking,
            self.moved,
            self.first_moved.map_or(String::new(), |f| format!(" (first at frame {f})")),
            self.lost,
            self.first_lost.map_or(String::new(), |f| format!(" (first at frame {f})")),
            self.max_displacement_mm,
        )
    }
}

/// Tracks every frame of `frames`, handing each report to `on_frame` (which writes or sends
/// it) as soon as it is made; the summary at the end. A frame the source cannot deliver ends
/// the run with its error.
pub fn run(
    tracker: &mut Tracker,
    frames: impl IntoIterator<Item = Result<Frame>>,
    mut on_frame: impl FnMut(&FrameReport) -> Result<()>,
) -> Result<Summary> {
    let wall = Instant::now();
    let (mut latencies, mut times) = (Vec::new(), Vec::new());
    let mut s = Summary {
        frames: 0,
        duration_s: 0.0,
        rate_fps: 0.0,
        latency_ms: [0.0; 4],
        tracking: 0,
        moved: 0,
        lost: 0,
        first_moved: None,
        first_lost: None,
        max_displacement_mm: 0.0,
        start_offset_mm: None,
    };
    for f in frames {
        let r = tracker.update(&f?)?;
        on_frame(&r)?;
        s.frames += 1;
        latencies.push(r.latency_ms);
        times.push(r.t_s);
        match r.state {
            State::Tracking => s.tracking += 1,
            State::Moved => {
                s.moved += 1;
                s.first_moved.get_or_insert(r.frame);
            }
            State::Lost => {
                s.lost += 1;
                s.first_lost.get_or_insert(r.frame);
            }
        }
        s.max_displacement_mm = s.max_displacement_mm.max(r.max_displacement_mm);
    }
    if s.frames == 0 {
        return Err(Error::invalid("frames", "the stream held no frame"));
    }
    let elapsed = wall.elapsed().as_secs_f64();
    s.duration_s = times.last().copied().unwrap_or(0.0) - times[0];
    s.rate_fps = s.frames as f64 / elapsed.max(1e-9);
    s.latency_ms = latency_quantiles(&mut latencies);
    s.start_offset_mm = tracker.start_offset_mm();
    Ok(s)
}

/// The surface one depth frame sees, as a mesh in the base frame: every `stride`-th pixel
/// back-projected, two triangles per grid cell whose corners all have depth and lie within
/// `max_step` (relative) of each other's depth (no triangle across a depth edge). What a stream
/// without a CT is tracked against: its own first frame as the reference surface.
pub fn frame_surface(
    f: &Frame,
    intrinsics: &Intrinsics,
    stride: usize,
    max_step: f64,
) -> Result<TriangleMesh> {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    if (f.width as usize, f.height as usize) != (w, h) || f.z.len() != w * h {
        return Err(Error::invalid(
            format!("frame {}", f.index),
            format!("is {}×{}, the camera {w}×{h}", f.width, f.height),
        ));
    }
    if stride == 0 || !(max_step.is_finite() && max_step > 0.0) {
        return Err(Error::param(
            "stride/max_step",
            format!("{stride}/{max_step}"),
            "must be positive",
        ));
    }
    let table = intrinsics.undistortion_table();
    let (gw, gh) = (w.div_ceil(stride), h.div_ceil(stride));
    let mut index = vec![u32::MAX; gw * gh];
    let mut vertices = Vec::new();
    for gy in 0..gh {
        for gx in 0..gw {
            let i = gy * stride * w + gx * stride;
            let z = f.z[i];
            if z > 0.0 && z.is_finite() {
                let (xn, yn) = table[i];
                index[gy * gw + gx] = vertices.len() as u32;
                vertices.push(f.base_from_cam.iso() * Point3::new(xn * z, yn * z, z));
            }
        }
    }
    let zg = |gx: usize, gy: usize| f.z[gy * stride * w + gx * stride];
    let mut faces = Vec::new();
    for gy in 0..gh.saturating_sub(1) {
        for gx in 0..gw.saturating_sub(1) {
            let c = [(gx, gy), (gx + 1, gy), (gx, gy + 1), (gx + 1, gy + 1)];
            let ids = c.map(|(x, y)| index[y * gw + x]);
            if ids.contains(&u32::MAX) {
                continue;
            }
            let zs = c.map(|(x, y)| zg(x, y));
            let (lo, hi) = zs
                .iter()
                .fold((f64::INFINITY, 0.0f64), |a, &z| (a.0.min(z), a.1.max(z)));
            if hi - lo > max_step * lo {
                continue;
            }
            faces.push([ids[0], ids[2], ids[1]]);
            faces.push([ids[1], ids[2], ids[3]]);
        }
    }
    if faces.is_empty() {
        return Err(Error::invalid(
            format!("frame {}", f.index),
            "has no surface: too few neighbouring pixels with depth",
        ));
    }
    Ok(TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
    })
}
