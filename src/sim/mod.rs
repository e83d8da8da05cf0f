//! Simulated scenes with known truth. So far: the bundled head surface and surface-registration
//! cases (CT skin, an intra-operative cloud with table and outliers, the true transform).

pub mod ct;
pub mod handeye;
pub mod head;
pub mod rgbd;
pub mod scene;
pub mod surface_case;

pub use head::{fsaverage_head, internal_targets};
pub use surface_case::{surface_case, SurfaceCase, SurfaceCaseParams};
