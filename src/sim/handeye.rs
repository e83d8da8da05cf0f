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
