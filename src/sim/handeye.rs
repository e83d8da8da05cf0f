//! Synthetic eye-in-hand data sets with known truth, built as the peer script
//! `../shared/anchors/bench_handeye.py` builds them: `X = T_flange_cam` 25° about a random axis
//! with t = (40, −30, 110) mm, a board ~650 mm in front of the base, stations 300–500 mm from it
//! within a 40° cone with ±30° roll, and per-axis Gaussian noise on both the robot poses and the
//! board poses (right-multiplied).

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::geometry::{Iso3, Point3};

/// A data set: the truth and the noisy stations.
#[derive(Debug, Clone)]
pub struct HandEyeSet {
    pub flange_from_cam: Iso3,
    pub base_from_target: Iso3,
    pub base_from_flange: Vec<Iso3>,
    pub cam_from_target: Vec<Iso3>,
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::from_fn(|_, _| StandardNormal.sample(rng))
}

fn perturb(p: &Iso3, rng: &mut ChaCha8Rng, mm: f64, deg: f64) -> Iso3 {
    let d = Iso3::from_parts(
        (normal3(rng) * mm).into(),
        UnitQuaternion::from_scaled_axis(normal3(rng) * deg.to_radians()),
    );
    p * d
}

/// The corners of a 9×6 board of 25 mm squares seen from `cam_from_target` by `camera`, those
/// inside the image, with Gaussian pixel noise of `pixel_sd` (no rendering: for tests of the
/// solvers' statistics).
pub fn projected_board_views(
    camera: &crate::camera::Intrinsics,
    cam_from_target: &[Iso3],
    pixel_sd: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<crate::calib::BoardView> {
    let (w, h) = (camera.width as f64, camera.height as f64);
    cam_from_target
        .iter()
        .map(|c| {
            let (mut image_px, mut board_mm) = (Vec::new(), Vec::new());
            for j in 0..6 {
                for i in 0..9 {
                    let b = Point3::new(25.0 * i as f64 - 100.0, 25.0 * j as f64 - 60.0, 0.0);
                    let Some((u, v)) = camera.project(&(c * b)) else {
                        continue;
                    };
                    if (0.0..w).contains(&u) && (0.0..h).contains(&v) {
                        let n: [f64; 2] = std::array::from_fn(|_| {
                            let z: f64 = StandardNormal.sample(&mut *rng);
                            pixel_sd * z
                        });
                        image_px.push([u + n[0], v + n[1]]);
                        board_mm.push(b);
                    }
                }
            }
            crate::calib::BoardView {
                image_px,
                board_mm,
                width: camera.width,
                height: camera.height,
                origin_ambiguous: false,
                note: None,
            }
        })
        .collect()
}

/// `n` stations with `noise_mm` / `noise_deg` per axis on robot and board poses.
pub fn handeye_set(seed: u64, n: usize, noise_mm: f64, noise_deg: f64) -> HandEyeSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let axis = normal3(&mut rng).normalize();
    let x = Iso3::from_parts(
        Vector3::new(40.0, -30.0, 110.0).into(),
        UnitQuaternion::from_scaled_axis(axis * 25f64.to_radians()),
    );
    let centre = Point3::new(650.0, 0.0, 0.0);
    let z = Iso3::from_parts(
        centre.coords.into(),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(180f64.to_radians(), 0.0, 0.0) + normal3(&mut rng) * 5f64.to_radians(),
        ),
    );
    let normal = z.rotation * Vector3::z();
    let (mut f, mut c) = (Vec::new(), Vec::new());
    while f.len() < n {
        let d = normal3(&mut rng).normalize();
        if d.dot(&-normal).clamp(-1.0, 1.0).acos().to_degrees() >= 40.0 {
            continue;
        }
        let eye = centre + d * rng.random_range(300.0..500.0);
        let aim = centre + Vector3::from_fn(|_, _| rng.random_range(-30.0..30.0));
        let zc = (aim - eye).normalize();
        let up = Vector3::z();
        let xc = {
            let x = up.cross(&zc);
            if x.norm() < 1e-6 {
                Vector3::x().cross(&zc)
            } else {
                x
            }
        }
        .normalize();
        let yc = zc.cross(&xc);
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            xc, yc, zc,
        ]));
        let roll = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            rng.random_range(-30f64..30.0).to_radians(),
        );
        let base_from_cam = Iso3::from_parts(
            eye.coords.into(),
            UnitQuaternion::from_rotation_matrix(&r) * roll,
        );
        let flange = base_from_cam * x.inverse();
        let cam_from_target = base_from_cam.inverse() * z;
        f.push(perturb(&flange, &mut rng, noise_mm, noise_deg));
        c.push(perturb(&cam_from_target, &mut rng, noise_mm, noise_deg));
    }
    HandEyeSet {
        flange_from_cam: x,
        base_from_target: z,
        base_from_flange: f,
        cam_from_target: c,
    }
}

/// How a board looks: its ink at a board-frame point (mm), 0 black … 1 white.
pub trait BoardTexture: Sync {
    fn ink(&self, x_mm: f64, y_mm: f64) -> f64;
}

/// The chessboard of a definition, drawn as [`crate::calib::Board::to_svg`] prints it (black
/// inner square at the origin), with a one-square white margin.
pub struct ChessTexture {
    pub square_mm: f64,
    pub squares: [i64; 2],
}

impl BoardTexture for ChessTexture {
    fn ink(&self, x: f64, y: f64) -> f64 {
        let (i, j) = (
            (x / self.square_mm).floor() as i64 + 1,
            (y / self.square_mm).floor() as i64 + 1,
        );
        let inside = i >= 0 && j >= 0 && i < self.squares[0] && j < self.squares[1];
        if inside && (i + j) % 2 == 0 {
            0.0
        } else {
            1.0
        }
    }
}

/// A raster of the board (e.g. a rendered ChArUco page): `px_per_mm`, and the page position
/// of the board frame's origin (mm).
pub struct RasterTexture {
    pub image: image::GrayImage,
    pub px_per_mm: f64,
    pub origin_mm: [f64; 2],
}

impl BoardTexture for RasterTexture {
    fn ink(&self, x: f64, y: f64) -> f64 {
        let u = ((x + self.origin_mm[0]) * self.px_per_mm).floor();
        let v = ((y + self.origin_mm[1]) * self.px_per_mm).floor();
        if u < 0.0 || v < 0.0 || u >= self.image.width() as f64 || v >= self.image.height() as f64 {
            return 1.0;
        }
        self.image.get_pixel(u as u32, v as u32)[0] as f64 / 255.0
    }
}

/// Renders the board at each `T_cam_target` through `camera` (distortion included), 3×3
/// supersampled, with Gaussian pixel noise of `noise` grey levels; the viewing rays are
/// computed once for all views.
pub fn render_board_views(
    texture: &dyn BoardTexture,
    camera: &crate::camera::Intrinsics,
    cam_from_target: &[Iso3],
    noise: f64,
    seed: u64,
) -> Vec<image::GrayImage> {
    use rayon::prelude::*;
    let (w, h) = (camera.width as usize, camera.height as usize);
    const S: usize = 3;
    let rays: Vec<Vector3<f64>> = (0..w * h * S * S)
        .into_par_iter()
        .map(|k| {
            let (pix, sub) = (k / (S * S), k % (S * S));
            let u = (pix % w) as f64 + ((sub % S) as f64 + 0.5) / S as f64 - 0.5;
            let v = (pix / w) as f64 + ((sub / S) as f64 + 0.5) / S as f64 - 0.5;
            camera.back_project(u, v, 1.0).coords
        })
        .collect();
    cam_from_target
        .iter()
        .enumerate()
        .map(|(view, pose)| {
            let inv = pose.inverse();
            let o = inv.translation.vector;
            let data: Vec<u8> = (0..w * h)
                .into_par_iter()
                .map(|pix| {
                    let mut acc = 0.0;
                    for ray in &rays[pix * S * S..(pix + 1) * S * S] {
                        // The ray from the camera centre, in the board frame, meets z = 0.
                        let d = inv.rotation * ray;
                        let t = -o.z / d.z;
                        let ink = if d.z.abs() > 1e-12 && t > 0.0 {
                            texture.ink(o.x + t * d.x, o.y + t * d.y)
                        } else {
                            0.5
                        };
                        acc += 30.0 + 200.0 * ink;
                    }
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        seed ^ ((view * w * h + pix) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                    );
                    let n: f64 = StandardNormal.sample(&mut rng);
                    (acc / (S * S) as f64 + noise * n).clamp(0.0, 255.0) as u8
                })
                .collect();
            // `data` holds width × height pixels by construction: the blank fallback never runs
            image::GrayImage::from_raw(camera.width, camera.height, data)
                .unwrap_or_else(|| image::GrayImage::new(camera.width, camera.height))
        })
        .collect()
}

/// Board poses for an intrinsics calibration: `n` views of a board of `size_mm` from 350–550
/// mm, tilted up to 35° about varied axes and rolled, each with the whole board inside the
/// image (a 20 px margin).
pub fn calibration_views(
    camera: &crate::camera::Intrinsics,
    size_mm: [f64; 2],
    n: usize,
    seed: u64,
) -> Vec<Iso3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centre = Vector3::new(size_mm[0] / 2.0, size_mm[1] / 2.0, 0.0);
    let corners = [
        [0.0, 0.0],
        [size_mm[0], 0.0],
        [0.0, size_mm[1]],
        [size_mm[0], size_mm[1]],
    ];
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < n && tries < 100_000 {
        tries += 1;
        let tilt = normal3(&mut rng)
            .component_mul(&Vector3::new(1.0, 1.0, 0.0))
            .normalize()
            * rng.random_range(10f64..35.0).to_radians();
        let roll = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-0.6..0.6));
        let r = UnitQuaternion::from_scaled_axis(tilt) * roll;
        let dist = rng.random_range(350.0..550.0);
        let shift = Vector3::new(
            rng.random_range(-80.0..80.0),
            rng.random_range(-60.0..60.0),
            dist,
        );
        // Board centre at `shift` in the camera frame.
        let pose = Iso3::from_parts((shift - r * centre).into(), r);
        let inside = corners.iter().all(|c| {
            camera
                .project(&(pose * Point3::new(c[0], c[1], 0.0)))
                .is_some_and(|(u, v)| {
                    u > 20.0
                        && v > 20.0
                        && u < camera.width as f64 - 20.0
                        && v < camera.height as f64 - 20.0
                })
        });
        if inside {
            out.push(pose);
        }
    }
    out
}
