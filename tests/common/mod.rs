//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use camreg::geometry::{Iso3, Vector3};
use camreg::metrics::{pose_error, PoseError};
use rand::{Rng, SeedableRng};

/// `../shared/data` beside the repository (CAMREG_SHARED_DATA overrides). `None` only outside
/// CI; under CI a missing data folder fails the test instead of skipping it.
pub fn shared_data() -> Option<PathBuf> {
    let p = std::env::var_os("CAMREG_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    if p.is_dir() {
        Some(p)
    } else if std::env::var_os("CI").is_some() {
        panic!("shared data folder {} is missing under CI", p.display());
    } else {
        eprintln!("skipping: shared data folder {} not found", p.display());
        None
    }
}

/// A rigid perturbation of exactly `deg` degrees and `mm` millimetres in seeded directions.
pub fn perturbation(deg: f64, mm: f64, seed: u64) -> Iso3 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize()
    };
    let axis = unit();
    let dir = unit();
    Iso3::new(dir * mm, axis * deg.to_radians())
}

/// Asserts `estimate` is within the tolerances of `truth`, printing both errors.
pub fn assert_pose_close(
    estimate: &Iso3,
    truth: &Iso3,
    max_deg: f64,
    max_mm: f64,
    what: &str,
) -> PoseError {
    let e = pose_error(estimate, truth);
    eprintln!(
        "{what}: rotation error {:.5} deg, translation error {:.5} mm",
        e.rotation_deg, e.translation_mm
    );
    assert!(
        e.rotation_deg <= max_deg && e.translation_mm <= max_mm,
        "{what}: error {:.5} deg / {:.5} mm exceeds {max_deg} deg / {max_mm} mm",
        e.rotation_deg,
        e.translation_mm
    );
    e
}
