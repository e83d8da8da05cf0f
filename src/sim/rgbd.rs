//! Simulated RGB-D captures: the head on a table, seen from robot poses on two arcs, rendered
//! by ray casting through a BVH, with the noise a RealSense-like sensor adds. Everything follows
//! from the seed, so the same parameters give the same images.

use std::path::Path;

use image::{ImageBuffer, Luma, Rgb};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;
use rayon::prelude::*;

use super::scene::{Scene, SceneParams};
use crate::camera::Intrinsics;
use crate::capture::manifest::{self, Frame, Manifest, Provenance};
use crate::geometry::pose::{Base, Cam, Ct, Flange};
use crate::geometry::{Iso3, Point3, Pose, Vector3};
use crate::mesh::raster::first_hits;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Depth counts per mm in the written 16-bit images (0.1 mm a count, up to 6.5 m).
pub const DEPTH_UNIT_MM: f64 = 0.1;

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RgbdParams {
    pub views: usize,
    pub width: u32,
    pub height: u32,
    /// Depth noise sd = `depth_noise_base_mm + depth_noise_per_m2 · z²` (z in m): it grows
    /// with the square of the distance, as structured-light and active-stereo sensors' does.
    pub depth_noise_base_mm: f64,
    pub depth_noise_per_m2_mm: f64,
    /// Share of valid pixels replaced by a "flying pixel" between foreground and background.
    pub flying_pixel_fraction: f64,
    /// How depth is measured: the Gaussian above, or an active-stereo camera's errors.
    pub depth_model: DepthModel,
    /// Camera distance from the head centre (mm).
    pub distance_mm: f64,
    /// Error of each recorded flange pose: isotropic Gaussian sd of its translation (mm) and of
    /// its rotation vector (degrees); the images are rendered from the true poses.
    pub robot_noise_mm: f64,
    pub robot_noise_deg: f64,
    /// The robot accuracy the manifest states (mm, degrees per axis); the noise above by default.
    pub robot_accuracy_mm: f64,
    pub robot_accuracy_deg: f64,
    /// Error of the hand-eye transform written to the manifest: a fixed offset of this size
    /// (the manifest's hand-eye covariance holds it as `size/√3` per axis).
    pub hand_eye_error_mm: f64,
    pub hand_eye_error_deg: f64,
    /// The hand-eye the robot side believes in and its covariance (e.g. from a simulated
    /// calibration), written to the manifest instead of the fixed offset above.
    pub believed_hand_eye: Option<(Iso3, [[f64; 6]; 6])>,
    /// Error of the intrinsics written to the manifest: both focal lengths too long by this
    /// fraction, the principal point off by this many pixels in x and y (the manifest's
    /// covariance holds each as one standard deviation).
    pub focal_error_rel: f64,
    pub principal_point_error_px: f64,
    /// The standard deviations the manifest states for the intrinsics instead (focal length
    /// relative, principal point px), when the error above is one draw from them.
    pub intrinsics_sd: Option<[f64; 2]>,
    /// Depth-scale bias of the written depth images (relative; recorded as its sd).
    pub depth_scale_error: f64,
    /// Voxel size of the synthesised CT volume (mm), and how far the scanner's axes are turned
    /// off the patient's (rotation vector, degrees; an oblique affine, as real headers have).
    pub ct_spacing_mm: [f64; 3],
    pub ct_tilt_deg: [f64; 3],
    /// Write depth images (an RGB-D capture); without, an RGB-only capture.
    pub depth: bool,
    /// Write each view's segmentation mask of the head (the pixels whose ray first meets the
    /// skin: a perfect segmentation, occluders excluded), as the stereo's optional masks.
    pub masks: bool,
    /// The patient moves during the capture: from this view on, the head is displaced.
    pub patient_motion: Option<PatientMotion>,
    /// The scene: patient position, mark, table, head frame.
    pub scene: SceneParams,
    pub seed: u64,
}

impl Default for RgbdParams {
    fn default() -> Self {
        RgbdParams {
            views: 20,
            width: 640,
            height: 480,
            depth_noise_base_mm: 0.1,
            depth_noise_per_m2_mm: 1.5,
            flying_pixel_fraction: 0.01,
            depth_model: DepthModel::Gaussian,
            distance_mm: 350.0,
            robot_noise_mm: 0.1,
            robot_noise_deg: 0.02,
            robot_accuracy_mm: 0.1,
            robot_accuracy_deg: 0.02,
            hand_eye_error_mm: 0.3,
            hand_eye_error_deg: 0.05,
            believed_hand_eye: None,
            focal_error_rel: 0.0,
            principal_point_error_px: 0.0,
            intrinsics_sd: None,
            depth_scale_error: 0.0,
            ct_spacing_mm: [1.0, 1.0, 1.5],
            ct_tilt_deg: [1.5, -1.0, 2.0],
            depth: true,
            masks: false,
            patient_motion: None,
            scene: SceneParams::default(),
            seed: 1,
        }
    }
}

/// The depth sensor's error model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepthModel {
    /// Gaussian noise of sd `depth_noise_base_mm + depth_noise_per_m2_mm · z²` and flying pixels.
    Gaussian,
    /// An Intel RealSense D4xx-style active stereo pair (the depth camera is the left imager):
    /// depth from a disparity `d = f·B/z` with sub-pixel noise and 1/32 px quantisation (so the
    /// error grows with z²), edges fattened by the matching window (a background pixel next to
    /// the foreground takes the foreground's depth), holes where the surface is dark or seen at
    /// a grazing angle, and the band at the left edge that only the left imager sees.
    D4xx(D4xxParams),
}

/// The D4xx model's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct D4xxParams {
    /// Stereo baseline (mm): 50 for a D435/D455-class camera, 18 for a D405.
    pub baseline_mm: f64,
    /// Sub-pixel disparity noise, RMS (px).
    pub subpixel_rms_px: f64,
    /// Disparity step (px).
    pub disparity_step_px: f64,
    /// Foreground depth bleeds this many pixels over a depth edge.
    pub edge_fattening_px: usize,
    /// No depth where the shaded albedo is below this (0–1) or the view is more grazing than
    /// this angle (degrees).
    pub dark_below: f64,
    pub grazing_deg: f64,
}

impl Default for D4xxParams {
    fn default() -> Self {
        D4xxParams {
            baseline_mm: 50.0,
            subpixel_rms_px: 0.08,
            disparity_step_px: 1.0 / 32.0,
            edge_fattening_px: 1,
            dark_below: 0.06,
            grazing_deg: 80.0,
        }
    }
}

impl D4xxParams {
    /// Depth (mm) the camera reports for true depth `z` with disparity noise `e` (px), or
    /// `None` when the disparity is not positive.
    fn measure(&self, z: f64, f_px: f64, e: f64) -> Option<f64> {
        let d = f_px * self.baseline_mm / z + e;
        let d = (d / self.disparity_step_px).round() * self.disparity_step_px;
        (d > 0.0).then(|| f_px * self.baseline_mm / d)
    }
}

/// What the ray through a pixel meets first: its depth (mm), shaded colour (0–1), the cosine
/// of its incidence, and whether it is the head's skin (the pixel's mask).
#[derive(Debug, Clone, Copy)]
struct PixelHit {
    z: f64,
    colour: [f64; 3],
    cos: f64,
    skin: bool,
}

/// The true depth a D4xx reports at each pixel before its disparity noise: foreground fattened
/// over depth edges, holes on dark or grazing surfaces, nothing in the left band the right
/// imager does not see (`f·B/z` px wide at the pixel's depth).
fn d4xx_depth(
    hits: &[Option<PixelHit>],
    w: usize,
    intr: &crate::camera::Intrinsics,
    m: &D4xxParams,
) -> Vec<Option<f64>> {
    let z = |i: usize| hits[i].map(|h| h.z);
    let grazing = m.grazing_deg.to_radians().cos();
    (0..hits.len())
        .map(|i| {
            let (x, _) = (i % w, i / w);
            // the matching window: the nearest surface within the fattening reach wins when
            // it stands clearly in front (5 %)
            let r = m.edge_fattening_px;
            let near = (x.saturating_sub(r)..(x + r + 1).min(w))
                .filter_map(|xx| z(i - x + xx))
                .fold(f64::INFINITY, f64::min);
            let own = z(i);
            let zt = match own {
                Some(zo) if near < zo * 0.95 => near,
                Some(zo) => zo,
                None => return None,
            };
            if (x as f64) < intr.fx * m.baseline_mm / zt {
                return None;
            }
            if let Some(h) = hits[i] {
                let lum = (h.colour[0] + h.colour[1] + h.colour[2]) / 3.0;
                if lum < m.dark_below || h.cos < grazing {
                    return None;
                }
            }
            Some(zt)
        })
        .collect()
}

/// A patient who moves in the middle of a capture: from view `from_view` on (capture order)
/// the head (with its mark) is turned by `rotation_deg` (rotation vector, base axes) about its
/// centre and shifted by `translation_mm`; the truth stays the pose before.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatientMotion {
    pub from_view: usize,
    pub translation_mm: [f64; 3],
    pub rotation_deg: [f64; 3],
}

/// Ground truth of a simulated capture.
#[derive(Debug, Clone)]
pub struct RgbdTruth {
    pub base_from_ct: Pose<Base, Ct>,
    pub flange_from_cam: Pose<Flange, Cam>,
    pub base_from_cam: Vec<Pose<Base, Cam>>,
    /// The head surface in CT.
    pub head_ct: TriangleMesh,
    pub targets_ct: Vec<Point3>,
    /// The true camera (the manifest holds it with the simulated intrinsics error).
    pub intrinsics: Intrinsics,
    /// Everything the cameras saw (head, table, frame), base frame: what occludes what.
    pub scene_mesh: TriangleMesh,
}

/// Camera poses on two arcs over a head centred at `c` (base frame, z up): one of `~180°` across
/// the head from ear to ear, one of `~90°` along it (seed `002` Fig. 2), looking at the centre.
pub fn arc_views(c: &Point3, distance_mm: f64, n: usize) -> Vec<Pose<Base, Cam>> {
    let (n1, n2) = arc_split(n);
    let mut eyes = Vec::new();
    for i in 0..n1 {
        // across: angle from −80° to +80° about the base x axis (head axis)
        let a = (-80.0 + 160.0 * (i as f64 + 0.5) / n1 as f64).to_radians();
        eyes.push(c + Vector3::new(0.0, a.sin(), a.cos()) * distance_mm);
    }
    for i in 0..n2 {
        // along: −45° to +45° about the base y axis, tilted 20° off the first arc
        let a = (-45.0 + 90.0 * (i as f64 + 0.5) / n2.max(1) as f64).to_radians();
        let t = 20f64.to_radians();
        eyes.push(
            c + Vector3::new(a.sin(), t.sin() * a.cos(), t.cos() * a.cos()).normalize()
                * distance_mm,
        );
    }
    eyes.iter().map(|e| look_at(e, c)).collect()
}

/// How many of `n` [`arc_views`] lie on the arc across the head and how many on the one along.
fn arc_split(n: usize) -> (usize, usize) {
    let n1 = (n * 2).div_ceil(3).max(1);
    (n1, n - n1.min(n))
}

/// The four sides of `n` [`arc_views`], as ranges of their indices: each arc split in half
/// (left and right across the head; back and front along it). Seed `002` draws a subset of its
/// 80 images a quarter from each side.
pub fn arc_groups(n: usize) -> [std::ops::Range<usize>; 4] {
    let (n1, n2) = arc_split(n);
    let n1 = n1.min(n);
    let (h1, h2) = (n1 / 2, n1 + n2 / 2);
    [0..h1, h1..n1, n1..h2, h2..n1 + n2]
}

/// `T_base_cam` of a camera at `eye` looking at `at` (z forward, y down as close to −z_base as
/// the view allows).
pub fn look_at(eye: &Point3, at: &Point3) -> Pose<Base, Cam> {
    let z = (at - eye).normalize();
    let up = if z.cross(&Vector3::x()).norm() > 1e-3 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = up.cross(&z).normalize();
    let y = z.cross(&x);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Pose::from_iso(Iso3::from_parts(
        nalgebra::Translation3::from(eye.coords),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// A RealSense-like colour/depth camera at `width × height` (≈ 69° horizontal field of view).
pub fn default_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 0.72 * width as f64;
    Intrinsics {
        width,
        height,
        fx: f,
        fy: f,
        cx: (width as f64 - 1.0) / 2.0 + 1.3,
        cy: (height as f64 - 1.0) / 2.0 - 0.8,
        distortion: [0.02, -0.01, 0.0005, -0.0003, 0.0],
    }
}

/// The simulated camera mount `T_flange_cam`: the truth the simulated robot carries.
pub fn true_flange_from_cam() -> Pose<Flange, Cam> {
    Pose::from_iso(Iso3::new(
        Vector3::new(32.0, -48.0, 95.0),
        Vector3::new(0.02, -0.03, 1.2),
    ))
}

/// Procedural skin texture: smooth value noise over 3-D position, so stereo has detail.
pub(crate) fn skin_albedo(p: &Point3) -> [f64; 3] {
    let n = value_noise(&(p.coords * 0.35)) * 0.6 + value_noise(&(p.coords * 1.3)) * 0.4;
    let k = 0.75 + 0.35 * (n - 0.5);
    [0.86 * k, 0.67 * k, 0.56 * k]
}

fn hash3(x: i64, y: i64, z: i64) -> f64 {
    let mut h = (x.wrapping_mul(73_856_093)
        ^ y.wrapping_mul(19_349_663)
        ^ z.wrapping_mul(83_492_791)) as u64;
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    (h & 0xffff) as f64 / 65535.0
}

fn value_noise(p: &Vector3) -> f64 {
    let (fx, fy, fz) = (p.x.floor(), p.y.floor(), p.z.floor());
    let (tx, ty, tz) = (p.x - fx, p.y - fy, p.z - fz);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy, sz) = (s(tx), s(ty), s(tz));
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let mut acc = 0.0;
    for (dx, wx) in [(0, 1.0 - sx), (1, sx)] {
        for (dy, wy) in [(0, 1.0 - sy), (1, sy)] {
            for (dz, wz) in [(0, 1.0 - sz), (1, sz)] {
                acc += wx * wy * wz * hash3(ix + dx, iy + dy, iz + dz);
            }
        }
    }
    acc
}

/// Simulates the scene (by default a supine head with a drawn mark, on a table, in a head frame)
/// and writes an RGB-D (or RGB) capture folder into `dir`.
pub fn simulate_rgbd(dir: &Path, p: &RgbdParams, force: bool) -> Result<RgbdTruth> {
    simulate_rgbd_with(dir, p, &Poses::Arcs, force)
}

/// Where the simulated robot takes the camera.
#[derive(Debug, Clone)]
pub enum Poses {
    /// `p.views` camera poses on the two arcs of [`arc_views`] (no reach limit).
    Arcs,
    /// Presets planned as a real run plans them ([`crate::capture::plan::plan`]): with the
    /// hand-eye the robot side believes, around the scene's head, within this reach (mm); the
    /// plan is also written to `presets.json` in the capture folder.
    Plan { reach_mm: f64 },
    /// These commanded flange poses, played in order (a presets file).
    Play(Vec<Pose<Base, Flange>>),
    /// Flange poses a robot reported at the stations it was driven to (e.g. over OpenIGTLink),
    /// with their times (ns): the camera is put there and the poses are recorded as reported,
    /// with no simulated robot error on top.
    Reported(Vec<crate::capture::timing::TimedPose>),
}

/// [`simulate_rgbd`] with the robot driven through `poses`.
pub fn simulate_rgbd_with(
    dir: &Path,
    p: &RgbdParams,
    poses: &Poses,
    force: bool,
) -> Result<RgbdTruth> {
    crate::limits::check_count("views", p.views, 1, crate::limits::MAX_FRAMES)?;
    crate::limits::check_image("simulated camera", p.width, p.height)?;
    if p.width < 16 || p.height < 16 {
        return Err(Error::param(
            "width/height",
            format!("{}×{}", p.width, p.height),
            "need at least 16×16 pixels",
        ));
    }
    // per view: the ray hits, the RGB and depth images, the fused samples later
    crate::limits::check_memory(
        "simulated capture",
        p.views as u64 * p.width as u64 * p.height as u64,
        64,
    )?;
    for (name, v, hi) in [
        ("robot_accuracy_mm", p.robot_accuracy_mm, 100.0),
        ("robot_accuracy_deg", p.robot_accuracy_deg, 10.0),
        ("hand_eye_error_mm", p.hand_eye_error_mm, 100.0),
        ("hand_eye_error_deg", p.hand_eye_error_deg, 10.0),
        ("focal_error_rel", p.focal_error_rel.abs(), 0.2),
        (
            "principal_point_error_px",
            p.principal_point_error_px.abs(),
            100.0,
        ),
        ("depth_scale_error", p.depth_scale_error.abs(), 0.2),
        (
            "intrinsics_sd[0]",
            p.intrinsics_sd.map_or(0.0, |s| s[0]),
            0.2,
        ),
        (
            "intrinsics_sd[1]",
            p.intrinsics_sd.map_or(0.0, |s| s[1]),
            100.0,
        ),
    ] {
        if !(v.is_finite() && (0.0..=hi).contains(&v)) {
            return Err(Error::param(
                name,
                v,
                format!("must be finite, within ±{hi}"),
            ));
        }
    }
    let scene = Scene::build(&p.scene)?;
    let base_from_ct = scene.base_from_ct;
    let c = scene.head_centre;
    let moved = match &p.patient_motion {
        Some(m) => {
            let [tx, ty, tz] = m.translation_mm;
            let r = Vector3::from(m.rotation_deg).map(f64::to_radians);
            if !(tx.hypot(ty).hypot(tz) <= 200.0 && r.norm() <= 1.0) {
                return Err(Error::param(
                    "patient_motion",
                    format!("{:?} mm, {:?}°", m.translation_mm, m.rotation_deg),
                    "must be within 200 mm and about 57°",
                ));
            }
            let about = Iso3::translation(c.x, c.y, c.z);
            let motion = Iso3::translation(tx, ty, tz)
                * about
                * Iso3::new(Vector3::zeros(), r)
                * about.inverse();
            Some((m.from_view, scene.with_head_moved(&motion)))
        }
        None => None,
    };

    let intr = default_intrinsics(p.width, p.height);
    let flange_from_cam = true_flange_from_cam();
    // the calibration the robot side believes in: given, or off by a fixed hand-eye error
    let believed: Pose<Flange, Cam> = match &p.believed_hand_eye {
        Some((x, _)) => Pose::from_iso(*x),
        None => {
            let he_dir = Vector3::new(0.6, -0.3, 0.74).normalize();
            let he_axis = Vector3::new(-0.2, 0.9, 0.4).normalize();
            let he_err = Iso3::new(
                he_dir * p.hand_eye_error_mm,
                he_axis * p.hand_eye_error_deg.to_radians(),
            );
            Pose::from_iso(flange_from_cam.iso() * he_err)
        }
    };
    let views: Vec<Pose<Base, Cam>> = match poses {
        Poses::Arcs => arc_views(&c, p.distance_mm, p.views),
        Poses::Plan { reach_mm } => {
            let plan =
                crate::capture::plan::plan(&c, p.distance_mm, p.views, &believed, *reach_mm)?;
            if plan.len() < p.views {
                tracing::warn!(
                    "{} of {} planned poses are beyond the {reach_mm} mm reach and are skipped",
                    p.views - plan.len(),
                    p.views
                );
            }
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            let path = dir.join("presets.json");
            crate::capture::plan::write(&path, &plan, &believed, force)?;
            plan.iter()
                .map(|q| Pose::<Base, Flange>::from_rows(&q.base_from_flange, "preset"))
                .map(|f| f.map(|f| f * flange_from_cam))
                .collect::<Result<_>>()?
        }
        Poses::Play(list) => {
            if list.is_empty() {
                return Err(Error::invalid("presets", "no poses to play"));
            }
            list.iter().map(|f| *f * flange_from_cam).collect()
        }
        Poses::Reported(list) => {
            if list.is_empty() {
                return Err(Error::invalid("robot", "no reported poses"));
            }
            list.iter().map(|s| s.pose * flange_from_cam).collect()
        }
    };
    // each pixel's unit viewing ray in the camera frame, through the lens's distortion
    let rays: Vec<Vector3> = intr
        .undistortion_table()
        .into_iter()
        .map(|(xn, yn)| Vector3::new(xn, yn, 1.0).normalize())
        .collect();
    std::fs::create_dir_all(dir.join("rgb")).map_err(|e| Error::io(dir.join("rgb"), e))?;
    for (sub, on) in [("depth", p.depth), ("masks", p.masks)] {
        if on {
            std::fs::create_dir_all(dir.join(sub)).map_err(|e| Error::io(dir.join(sub), e))?;
        }
    }
    let light = Vector3::new(0.3, 0.2, 1.0).normalize();
    let mut manifest = Manifest::new(
        intr,
        Provenance {
            source: "sim".into(),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: Some(p.seed),
            notes: format!(
                "simulated {} head{}{}, {}",
                p.scene.placement.position.name(),
                if p.scene.mark.is_some() {
                    " with a drawn mark"
                } else {
                    ""
                },
                if p.scene.head_frame {
                    " in a head frame"
                } else {
                    ""
                },
                if p.depth { "RGB-D" } else { "RGB" }
            ),
        },
    );
    manifest.flange_from_cam = Some(believed.to_rows());
    // the intrinsics the robot side believes in, and what every source is known to within
    let mut believed_intr = intr;
    believed_intr.fx *= 1.0 + p.focal_error_rel;
    believed_intr.fy *= 1.0 + p.focal_error_rel;
    believed_intr.cx += p.principal_point_error_px;
    believed_intr.cy += p.principal_point_error_px;
    manifest.intrinsics = believed_intr;
    manifest.uncertainty = Some(simulated_uncertainty(p, &intr));
    for (k, base_from_cam) in views.iter().enumerate() {
        let scene = match &moved {
            Some((from, s)) if k >= *from => s,
            _ => &scene,
        };
        let mut rng =
            ChaCha8Rng::seed_from_u64(p.seed.wrapping_mul(1_000_003).wrapping_add(k as u64));
        let w = p.width as usize;
        // the first surface every pixel sees; shading and noise afterwards, serially from the seed
        let first = first_hits(&scene.mesh, base_from_cam.iso(), &rays, 5000.0)?;
        let hits: Vec<Option<PixelHit>> = first
            .par_iter()
            .zip(&rays)
            .map(|(hit, d_cam)| {
                let hit = hit.as_ref()?;
                let d = base_from_cam.transform_vector(d_cam);
                let z = hit.t * d_cam.z;
                let shade = 0.35 + 0.65 * hit.normal.dot(&light).abs();
                let albedo = scene.albedo(hit.face, &hit.point);
                Some(PixelHit {
                    z,
                    colour: albedo.map(|a| a * shade),
                    cos: hit.normal.dot(&d).abs(),
                    skin: scene.materials[hit.face] == super::scene::Material::Skin,
                })
            })
            .collect();
        let mut depth = ImageBuffer::<Luma<u16>, Vec<u16>>::new(p.width, p.height);
        let mut rgb = ImageBuffer::<Rgb<u8>, Vec<u8>>::new(p.width, p.height);
        let pix_noise = super::gaussian("pixel noise", 2.0)?;
        let d4xx = match p.depth_model {
            DepthModel::D4xx(m) => Some((m, d4xx_depth(&hits, w, &intr, &m))),
            DepthModel::Gaussian => None,
        };
        let subpixel = match p.depth_model {
            DepthModel::D4xx(m) => super::gaussian("subpixel_rms_px", m.subpixel_rms_px)?,
            DepthModel::Gaussian => super::gaussian("unused", 0.0)?,
        };
        for (i, hit) in hits.iter().enumerate() {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            if let Some(PixelHit { z, colour: col, .. }) = hit {
                let zn = match &d4xx {
                    None => {
                        let sd =
                            p.depth_noise_base_mm + p.depth_noise_per_m2_mm * (z / 1000.0).powi(2);
                        let mut zn = z * (1.0 + p.depth_scale_error)
                            + super::gaussian("depth noise", sd)?.sample(&mut rng);
                        if rng.random::<f64>() < p.flying_pixel_fraction {
                            zn = z * rng.random_range(1.02..1.6);
                        }
                        zn
                    }
                    Some((m, zs)) => {
                        let e = subpixel.sample(&mut rng);
                        match zs[i] {
                            Some(zt) => m
                                .measure(zt, intr.fx, e)
                                .map_or(0.0, |v| v * (1.0 + p.depth_scale_error)),
                            None => 0.0,
                        }
                    }
                };
                depth.put_pixel(
                    x,
                    y,
                    Luma([(zn / DEPTH_UNIT_MM).round().clamp(0.0, 65535.0) as u16]),
                );
                let c = col.map(|v| {
                    (v * 255.0 + pix_noise.sample(&mut rng))
                        .round()
                        .clamp(0.0, 255.0) as u8
                });
                rgb.put_pixel(x, y, Rgb(c));
            }
        }
        let (rn, dn) = (format!("rgb/{k:03}.png"), format!("depth/{k:03}.png"));
        crate::io::save_png(&dir.join(&rn), |p| rgb.save(p), force)?;
        if p.depth {
            crate::io::save_png(&dir.join(&dn), |p| depth.save(p), force)?;
        }
        let mn = format!("masks/{k:03}.png");
        if p.masks {
            let mask = ImageBuffer::<Luma<u8>, Vec<u8>>::from_fn(p.width, p.height, |x, y| {
                let skin = hits[y as usize * w + x as usize].is_some_and(|h| h.skin);
                Luma([if skin { 255 } else { 0 }])
            });
            crate::io::save_png(&dir.join(&mn), |p| mask.save(p), force)?;
        }
        // the pose the robot reports: the true one with a small random error
        let base_from_flange: Pose<Base, Flange> = *base_from_cam * flange_from_cam.inverse();
        let nt = super::gaussian("robot_noise_mm", p.robot_noise_mm)?;
        let nr = super::gaussian("robot_noise_deg", p.robot_noise_deg.to_radians())?;
        let mut g = || {
            [
                nt.sample(&mut rng),
                nt.sample(&mut rng),
                nt.sample(&mut rng),
                nr.sample(&mut rng),
                nr.sample(&mut rng),
                nr.sample(&mut rng),
            ]
        };
        let e = g();
        let pose_err = Iso3::new(
            Vector3::new(e[0], e[1], e[2]),
            Vector3::new(e[3], e[4], e[5]),
        );
        let (base_from_flange, t_ns) = match poses {
            Poses::Reported(list) => (list[k].pose, list[k].t_ns.max(0) as u64),
            _ => (
                Pose::from_iso(base_from_flange.iso() * pose_err),
                k as u64 * 500_000_000,
            ),
        };
        manifest.frames.push(Frame {
            rgb: Some(rn),
            depth: p.depth.then_some(dn),
            depth_unit_mm: p.depth.then_some(DEPTH_UNIT_MM),
            mask: p.masks.then_some(mn),
            base_from_flange: base_from_flange.to_rows(),
            t_ns,
        });
    }
    manifest::write(dir, &manifest, force)?;
    Ok(RgbdTruth {
        base_from_ct,
        flange_from_cam,
        base_from_cam: views,
        head_ct: scene.head_ct,
        targets_ct: scene.targets_ct,
        intrinsics: intr,
        scene_mesh: scene.mesh,
    })
}

/// What a simulated capture's manifest states its sources are known to within: the sizes of
/// the errors the simulator injected, as one standard deviation (a hand-eye offset of size `e`
/// as `e/√3` per axis, so that the expected squared size is `e²`).
fn simulated_uncertainty(
    p: &RgbdParams,
    intr: &Intrinsics,
) -> crate::uncertainty::CaptureUncertainty {
    use crate::uncertainty as u;
    let s3 = 3f64.sqrt();
    let [focal, pp] = p
        .intrinsics_sd
        .unwrap_or([p.focal_error_rel, p.principal_point_error_px]);
    let mut k = [[0.0; 9]; 9];
    k[0][0] = (focal * intr.fx).powi(2);
    k[1][1] = (focal * intr.fy).powi(2);
    k[2][2] = pp.powi(2);
    k[3][3] = pp.powi(2);
    u::CaptureUncertainty {
        robot: Some(u::RobotAccuracy {
            translation_mm: p.robot_accuracy_mm,
            rotation_deg: p.robot_accuracy_deg,
        }),
        hand_eye: Some(u::PoseCovariance {
            covariance: match &p.believed_hand_eye {
                Some((_, c)) => *c,
                None => u::to_rows6(&u::isotropic_pose(
                    p.hand_eye_error_mm / s3,
                    p.hand_eye_error_deg / s3,
                )),
            },
            convention: u::POSE_CONVENTION.into(),
        }),
        intrinsics: Some(u::IntrinsicsCovariance {
            covariance: k,
            parameters: u::INTRINSICS_ORDER.iter().map(|s| s.to_string()).collect(),
        }),
        depth_scale_sd: p.depth.then_some(p.depth_scale_error.abs()),
    }
}

impl RgbdTruth {
    /// The true `T_base_cam` of every view with the true intrinsics.
    pub fn cameras(&self) -> Vec<(Iso3, Intrinsics)> {
        self.base_from_cam
            .iter()
            .map(|c| (*c.iso(), self.intrinsics))
            .collect()
    }

    /// Writes `truth.json` (`T_base_ct`, `T_flange_cam`, `targets_base`, the noise settings),
    /// `targets_ct.csv` (LPS), `ct_skin.ply` (the true head surface in CT) and `ct.nii.gz` (a CT
    /// synthesised from it, see [`crate::sim::ct`]) into `dir`.
    pub fn write(&self, dir: &Path, p: &RgbdParams, force: bool) -> Result<()> {
        use crate::io::json::iso_rows;
        let targets_base: Vec<[f64; 3]> = self
            .targets_ct
            .iter()
            .map(|t| self.base_from_ct.transform_point(t))
            .map(|q| [q.x, q.y, q.z])
            .collect();
        let truth = serde_json::json!({
            "T_base_ct": iso_rows(self.base_from_ct.iso()),
            "T_flange_cam": iso_rows(self.flange_from_cam.iso()),
            "T_base_cam": self.base_from_cam.iter().map(|t| iso_rows(t.iso())).collect::<Vec<_>>(),
            "targets_base": targets_base,
            "noise": {
                "depth_model": match p.depth_model {
                    DepthModel::Gaussian => serde_json::json!("gaussian"),
                    DepthModel::D4xx(m) => serde_json::json!({
                        "d4xx": {
                            "baseline_mm": m.baseline_mm,
                            "subpixel_rms_px": m.subpixel_rms_px,
                            "disparity_step_px": m.disparity_step_px,
                            "edge_fattening_px": m.edge_fattening_px,
                            "dark_below": m.dark_below,
                            "grazing_deg": m.grazing_deg,
                        }
                    }),
                },
                "depth_noise_base_mm": p.depth_noise_base_mm,
                "depth_noise_per_m2_mm": p.depth_noise_per_m2_mm,
                "flying_pixel_fraction": p.flying_pixel_fraction,
                "image_noise_sd_counts": 2.0,
                "robot_noise_mm": p.robot_noise_mm,
                "robot_noise_deg": p.robot_noise_deg,
                "hand_eye_error_mm": p.hand_eye_error_mm,
                "hand_eye_error_deg": p.hand_eye_error_deg,
                "focal_error_rel": p.focal_error_rel,
                "principal_point_error_px": p.principal_point_error_px,
                "depth_scale_error": p.depth_scale_error,
            },
            "ct_spacing_mm": p.ct_spacing_mm,
            "ct_tilt_deg": p.ct_tilt_deg,
            "patient_motion": p.patient_motion.map(|m| serde_json::json!({
                "from_view": m.from_view,
                "translation_mm": m.translation_mm,
                "rotation_deg": m.rotation_deg,
            })),
            "scene": p.scene,
            "seed": p.seed,
            "units": "mm",
        });
        crate::io::json::write_json(&dir.join("truth.json"), &truth, force)?;
        crate::io::points::write_csv(
            &dir.join("targets_ct.csv"),
            &crate::io::points::numbered(&self.targets_ct),
            force,
        )?;
        crate::io::write_mesh(
            &dir.join("ct_skin.ply"),
            &self.head_ct,
            crate::io::WriteOptions {
                ascii: false,
                force,
            },
        )?;
        let ct = super::ct::synthesize_ct_tilted(&self.head_ct, p.ct_spacing_mm, p.ct_tilt_deg)?;
        crate::ct::nifti_write::write(&dir.join("ct.nii.gz"), &ct, force)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d4xx_depth_error_grows_with_z_squared_in_disparity_steps() {
        let m = D4xxParams::default();
        let f = 600.0;
        // one disparity step near and far: the depth step grows as z²/(f·B)
        let step = |z: f64| {
            m.measure(z, f, -m.disparity_step_px / 2.0).unwrap()
                - m.measure(z, f, m.disparity_step_px / 2.0).unwrap()
        };
        let (near, far) = (step(300.0), step(900.0));
        assert!((far / near - 9.0).abs() < 0.5, "{near} {far}");
        let expect = 300.0f64.powi(2) * m.disparity_step_px / (f * m.baseline_mm);
        assert!((near - expect).abs() < 0.2 * expect, "{near} vs {expect}");
        // a true depth is reported within a step
        let z = m.measure(350.0, f, 0.0).unwrap();
        assert!((z - 350.0).abs() <= step(350.0) + 1e-9, "{z}");
    }
}
