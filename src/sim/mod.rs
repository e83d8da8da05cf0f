//! Simulated scenes with known truth. So far: the bundled head surface and surface-registration
//! cases (CT skin, an intra-operative cloud with table and outliers, the true transform).

pub mod ct;
pub mod handeye;
pub mod head;
pub mod motion;
pub mod rgbd;
pub mod scene;
pub mod surface_case;

pub use head::{fsaverage_head, internal_targets};

/// A zero-mean normal of standard deviation `sd` (a zero sd is kept as a tiny one, so the draw
/// sequence of a seed does not depend on it); an error naming `name` when `sd` is negative or
/// not finite.
pub fn gaussian(name: &'static str, sd: f64) -> crate::Result<rand_distr::Normal<f64>> {
    if !(sd.is_finite() && sd >= 0.0) {
        return Err(crate::Error::param(
            name,
            sd,
            "a standard deviation must be finite and ≥ 0",
        ));
    }
    rand_distr::Normal::new(0.0, sd.max(1e-12))
        .map_err(|e| crate::Error::param(name, sd, e.to_string()))
}
pub use surface_case::{surface_case, SurfaceCase, SurfaceCaseParams};
