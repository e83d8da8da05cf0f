//! A patient who moves while a fixed camera watches, for tracking sequences with the truth of
//! every frame (`simulate --rgbd --frames N --fps F`, `eval tracking`): breathing-like
//! oscillation, slow drift, a sudden step, and an occluder (a hand) passing between the camera
//! and the head. The camera stays at one station; each frame is the scene rendered with the
//! head at its pose at the frame's time, with the depth noise of [`super::rgbd::RgbdParams`].

use std::borrow::Cow;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;
use rayon::prelude::*;

use super::rgbd::{default_intrinsics, look_at, RgbdParams};
use super::scene::{Material, Scene};
use crate::camera::Intrinsics;
use crate::geometry::pose::{Base, Cam, Ct};
use crate::geometry::{Iso3, Point3, Pose, Vector3};
use crate::mesh::raster::first_hits;
use crate::{Error, Result};

/// A breathing-like oscillation of the head: `amplitude_mm · sin(2π t / period_s)` along
/// `direction` (base frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Breathing {
    pub amplitude_mm: f64,
    pub period_s: f64,
    pub direction: [f64; 3],
}

/// A sudden move at `at_s`: the head turned by `rotation_deg` (rotation vector, base axes)
/// about its centre and shifted by `translation_mm`, and left there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub at_s: f64,
    pub translation_mm: [f64; 3],
    pub rotation_deg: [f64; 3],
}

/// A hand (a ball of `radius_mm`) passing across the view from `from_s` to `to_s`,
/// `standoff_mm` in front of the head centre towards the camera: it enters from one side,
/// covers the head's middle half-way through, and leaves on the other side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occluder {
    pub from_s: f64,
    pub to_s: f64,
    pub radius_mm: f64,
    pub standoff_mm: f64,
}

/// How the head moves over a sequence; every part optional, all of them added.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadMotion {
    pub breathing: Option<Breathing>,
    /// Slow drift (mm per minute, base frame).
    pub drift_mm_per_min: [f64; 3],
    pub step: Option<Step>,
    pub occluder: Option<Occluder>,
}

impl HeadMotion {
    /// Errors on a non-finite or absurd parameter, naming it.
    pub fn validate(&self) -> Result<()> {
        let check = |name: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, format!("must be within {lo}..{hi}")))
            }
        };
        if let Some(b) = &self.breathing {
            check("breathing amplitude_mm", b.amplitude_mm, 0.0, 50.0)?;
            check("breathing period_s", b.period_s, 0.1, 600.0)?;
            let n = Vector3::from(b.direction).norm();
            if !(n.is_finite() && n > 1e-9) {
                return Err(Error::param(
                    "breathing direction",
                    format!("{:?}", b.direction),
                    "must be a non-zero vector",
                ));
            }
        }
        for v in self.drift_mm_per_min {
            check("drift_mm_per_min", v, -100.0, 100.0)?;
        }
        if let Some(s) = &self.step {
            check("step at_s", s.at_s, 0.0, 1e6)?;
            let t = Vector3::from(s.translation_mm).norm();
            check("step translation_mm", t, 0.0, 200.0)?;
            check(
                "step rotation_deg",
                Vector3::from(s.rotation_deg).norm(),
                0.0,
                45.0,
            )?;
        }
        if let Some(o) = &self.occluder {
            check("occluder from_s", o.from_s, 0.0, 1e6)?;
            check("occluder to_s", o.to_s, o.from_s + 1e-3, 1e6)?;
            check("occluder radius_mm", o.radius_mm, 1.0, 500.0)?;
            check("occluder standoff_mm", o.standoff_mm, 1.0, 2000.0)?;
        }
        Ok(())
    }

    /// The head's displacement at `t_s` (base frame; rotations about the head centre `c`):
    /// the moved head is `at(t) · head`.
    pub fn at(&self, t_s: f64, c: &Point3) -> Iso3 {
        let mut shift = Vector3::from(self.drift_mm_per_min) * (t_s / 60.0);
        if let Some(b) = &self.breathing {
            let phase = 2.0 * std::f64::consts::PI * t_s / b.period_s;
            shift += Vector3::from(b.direction).normalize() * b.amplitude_mm * phase.sin();
        }
        let about = Iso3::translation(c.x, c.y, c.z);
        let turned = match &self.step {
            Some(s) if t_s >= s.at_s => {
                let r = Vector3::from(s.rotation_deg).map(f64::to_radians);
                shift += Vector3::from(s.translation_mm);
                about * Iso3::new(Vector3::zeros(), r) * about.inverse()
            }
            _ => Iso3::identity(),
        };
        Iso3::translation(shift.x, shift.y, shift.z) * turned
    }

    /// The occluder's centre at `t_s` for a camera at `eye` watching a head centred at `c`,
    /// when it is in the view then.
    pub fn occluder_at(&self, t_s: f64, eye: &Point3, c: &Point3) -> Option<(Point3, f64)> {
        let o = self.occluder.as_ref()?;
        if !(o.from_s..=o.to_s).contains(&t_s) {
            return None;
        }
        let towards = (eye - c).normalize();
        let side = towards
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or(Vector3::x());
        // from 2.5 radii off one side to 2.5 off the other
        let u = (t_s - o.from_s) / (o.to_s - o.from_s);
        let across = (u * 2.0 - 1.0) * 2.5 * o.radius_mm;
        Some((c + towards * o.standoff_mm + side * across, o.radius_mm))
    }
}

/// One rendered frame: depth along the optical axis (mm, 0 where nothing was measured, row
/// major) and the truth.
#[derive(Debug, Clone)]
pub struct SimFrame {
    pub t_s: f64,
    pub z: Vec<f64>,
    /// Where the head (CT) truly is at this frame.
    pub base_from_ct: Pose<Base, Ct>,
    /// The share of the head's pixels the occluder hides (0 without one).
    pub occluded: f64,
}

/// A fixed camera watching a moving head.
pub struct Sequence {
    scene: Scene,
    pub base_from_cam: Pose<Base, Cam>,
    pub intrinsics: Intrinsics,
    pub motion: HeadMotion,
    pub fps: f64,
    pub frames: usize,
    p: RgbdParams,
    rays: Vec<Vector3>,
    /// The unmoved scene's first hits (depth, whether skin), rendered once for still frames.
    still: std::sync::OnceLock<Vec<Option<(f64, bool)>>>,
}

impl Sequence {
    /// The scene of `p` (its depth noise, size, seed) watched from one station: `p.distance_mm`
    /// from the head centre, above it and 25° off to the side.
    pub fn new(p: &RgbdParams, motion: HeadMotion, frames: usize, fps: f64) -> Result<Sequence> {
        motion.validate()?;
        // 100 000 frames: about an hour at 30 frames/s
        crate::limits::check_count("frames", frames, 1, 100_000)?;
        if !(p.distance_mm.is_finite() && (50.0..=5000.0).contains(&p.distance_mm)) {
            return Err(Error::param(
                "distance_mm",
                p.distance_mm,
                "the camera must stand 50 to 5000 mm from the head",
            ));
        }
        if !(fps.is_finite() && (0.1..=1000.0).contains(&fps)) {
            return Err(Error::param("fps", fps, "must be within 0.1..1000"));
        }
        crate::limits::check_image("simulated camera", p.width, p.height)?;
        let scene = Scene::build(&p.scene)?;
        let c = scene.head_centre;
        let a = 25f64.to_radians();
        let eye = c + Vector3::new(0.0, a.sin(), a.cos()) * p.distance_mm;
        let intrinsics = default_intrinsics(p.width, p.height);
        let rays = intrinsics
            .undistortion_table()
            .into_iter()
            .map(|(xn, yn)| Vector3::new(xn, yn, 1.0).normalize())
            .collect();
        Ok(Sequence {
            scene,
            base_from_cam: look_at(&eye, &c),
            intrinsics,
            motion,
            fps,
            frames,
            p: *p,
            rays,
            still: std::sync::OnceLock::new(),
        })
    }

    /// The head's rest pose and the targets (CT).
    pub fn rest_base_from_ct(&self) -> Pose<Base, Ct> {
        self.scene.base_from_ct
    }
    pub fn head_ct(&self) -> &crate::mesh::TriangleMesh {
        &self.scene.head_ct
    }
    pub fn targets_ct(&self) -> &[Point3] {
        &self.scene.targets_ct
    }

    fn hits(&self, scene: &Scene) -> Result<Vec<Option<(f64, bool)>>> {
        let first = first_hits(&scene.mesh, self.base_from_cam.iso(), &self.rays, 5000.0)?;
        Ok(first
            .par_iter()
            .zip(&self.rays)
            .map(|(h, d)| {
                h.as_ref().map(|h| {
                    let skin = scene.materials.get(h.face) == Some(&Material::Skin);
                    (h.t * d.z, skin)
                })
            })
            .collect())
    }

    /// Frame `k` (time `k / fps`), its depth noise drawn from the sequence's seed and `k`.
    pub fn frame(&self, k: usize) -> Result<SimFrame> {
        let t_s = k as f64 / self.fps;
        let c = self.scene.head_centre;
        let moved = self.motion.at(t_s, &c);
        let eye = Point3::from(self.base_from_cam.iso().translation.vector);
        let occluder = self.motion.occluder_at(t_s, &eye, &c);
        let still = moved.translation.vector.norm() < 1e-12 && moved.rotation.angle() < 1e-15;
        let moved_scene = (!still).then(|| self.scene.with_head_moved(&moved));
        let head_scene = moved_scene.as_ref().unwrap_or(&self.scene);
        // the head's own view (rendered once while it is still), then the hand in front
        let bare: Cow<[Option<(f64, bool)>]> = match (&moved_scene, self.still.get()) {
            (Some(s), _) => Cow::Owned(self.hits(s)?),
            (None, Some(h)) => Cow::Borrowed(h),
            (None, None) => {
                let h = self.hits(&self.scene)?;
                Cow::Borrowed(self.still.get_or_init(|| h))
            }
        };
        let (hits, occluded) = match occluder {
            Some((o, r)) => {
                let mut scene = head_scene.with_head_moved(&Iso3::identity());
                let ball = crate::mesh::uv_sphere(o, r, 16, 24);
                let base = scene.mesh.vertices.len() as u32;
                scene.mesh.vertices.extend(ball.vertices);
                scene
                    .mesh
                    .faces
                    .extend(ball.faces.iter().map(|f| f.map(|v| v + base)));
                scene
                    .materials
                    .extend(std::iter::repeat_n(Material::Frame, ball.faces.len()));
                let h = self.hits(&scene)?;
                let skin =
                    |v: &[Option<(f64, bool)>]| v.iter().filter(|h| h.is_some_and(|h| h.1)).count();
                let share = 1.0 - skin(&h) as f64 / skin(&bare).max(1) as f64;
                (Cow::Owned(h), share)
            }
            None => (bare, 0.0),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(
            self.p
                .seed
                .wrapping_mul(1_000_003)
                .wrapping_add(0x7ac0_0000 + k as u64),
        );
        let noise = super::gaussian("depth noise", 1.0)?;
        let z = hits
            .iter()
            .map(|h| match h {
                Some((z, _)) => {
                    let sd = self.p.depth_noise_base_mm
                        + self.p.depth_noise_per_m2_mm * (z / 1000.0).powi(2);
                    let e = noise.sample(&mut rng) * sd;
                    if rng.random::<f64>() < self.p.flying_pixel_fraction {
                        z * rng.random_range(1.02..1.6)
                    } else {
                        z + e
                    }
                }
                None => 0.0,
            })
            .collect();
        Ok(SimFrame {
            t_s,
            z,
            base_from_ct: Pose::from_iso(moved * self.scene.base_from_ct.iso()),
            occluded,
        })
    }
}

impl Sequence {
    /// The truth of the rest pose, as a simulated capture's (`truth.json`, the CT, its skin and
    /// the targets are written from it).
    pub fn rest_truth(&self) -> super::rgbd::RgbdTruth {
        super::rgbd::RgbdTruth {
            base_from_ct: self.scene.base_from_ct,
            flange_from_cam: super::rgbd::true_flange_from_cam(),
            base_from_cam: vec![self.base_from_cam],
            head_ct: self.scene.head_ct.clone(),
            targets_ct: self.scene.targets_ct.clone(),
            intrinsics: self.intrinsics,
            scene_mesh: self.scene.mesh.clone(),
        }
    }
}

/// Writes `seq` as an RGB-D capture folder (depth images only, one station, each frame's time
/// in its `t_ns`; hand-eye and pose exact) with `truth.jsonl`: each frame's time and true
/// `T_base_ct`. `on_frame` is told of every frame written (progress).
pub fn write_sequence(
    dir: &std::path::Path,
    seq: &Sequence,
    force: bool,
    mut on_frame: impl FnMut(usize),
) -> Result<()> {
    use crate::capture::manifest::{self, Frame, Manifest, Provenance};
    use image::{ImageBuffer, Luma};
    let flange_from_cam = super::rgbd::true_flange_from_cam();
    let base_from_flange = seq.base_from_cam * flange_from_cam.inverse();
    let mut m = Manifest::new(
        seq.intrinsics,
        Provenance {
            source: "sim".into(),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: Some(seq.p.seed),
            notes: format!(
                "simulated tracking sequence: {} frames at {} frames/s from one station",
                seq.frames, seq.fps
            ),
        },
    );
    m.flange_from_cam = Some(flange_from_cam.to_rows());
    std::fs::create_dir_all(dir.join("depth")).map_err(|e| Error::io(dir.join("depth"), e))?;
    let mut truth = Vec::new();
    for k in 0..seq.frames {
        let f = seq.frame(k)?;
        let (w, h) = (seq.intrinsics.width, seq.intrinsics.height);
        let img = ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
            let z = f.z[(y * w + x) as usize];
            Luma([(z / super::rgbd::DEPTH_UNIT_MM).round().clamp(0.0, 65535.0) as u16])
        });
        let name = format!("depth/{k:05}.png");
        crate::io::save_png(&dir.join(&name), |p| img.save(p), force)?;
        m.frames.push(Frame {
            rgb: None,
            depth: Some(name),
            depth_unit_mm: Some(super::rgbd::DEPTH_UNIT_MM),
            mask: None,
            base_from_flange: base_from_flange.to_rows(),
            t_ns: (f.t_s * 1e9).round() as u64,
        });
        let line = serde_json::json!({
            "frame": k,
            "t_s": f.t_s,
            "T_base_ct": crate::io::json::iso_rows(f.base_from_ct.iso()),
            "occluded": f.occluded,
        });
        truth.push(line.to_string());
        on_frame(k);
    }
    manifest::write(dir, &m, force)?;
    crate::io::atomic_write(&dir.join("truth.jsonl"), force, |w| {
        for l in &truth {
            writeln!(w, "{l}").map_err(|e| Error::io("<output>", e))?;
        }
        Ok(())
    })?;
    seq.rest_truth().write(dir, &seq.p, force)
}
