//! camreg — camera-based, markerless patient-to-image registration for surgical robotics.
//!
//! A camera on a robot flange looks at the patient's head from many poses; camreg turns the views
//! into a surface in the robot base frame and registers the pre-operative CT skin to it.
//!
//! The modules follow the pipeline (see `../shared/DESIGN.md` in the development tree):
//!
//! | module | stage |
//! | --- | --- |
//! | [`geometry`] | frames, rigid transforms, rotations, PCA, point-pair registration |
//! | [`io`] | point-cloud and mesh formats (PLY, PCD, STL, OBJ) with declared units |
//! | [`cloud`] | the cleaning stage: KD-tree, downsampling, outliers, normals, RANSAC, clusters |
//! | [`mesh`] | triangle meshes, closest points on triangles through a BVH |
//! | [`register`] | the registration engine: point-to-point / point-to-plane ICP with a quality report |
//! | [`metrics`] | TRE, SRE, cloud-to-mesh distances, pose errors |
//! | [`eval`] | the experiments of seed `002` on simulated heads, and reports |
//! | [`view`] | interactive 3D views (WebGL pages) of clouds, meshes, registrations and captures |
//! | [`uncertainty`] | what each error source is known to within: calibration covariances, robot accuracy, depth scale |
//!
//! Units are millimetres and radians everywhere inside. `T_a_b` (in code `a_from_b`) maps points
//! in frame `b` into frame `a`: `p_a = T_a_b · p_b`.

#![deny(clippy::unwrap_used, clippy::expect_used)]

pub mod calib;
pub mod camera;
pub mod capture;
pub mod choice;
pub mod cloud;
pub mod ct;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod guide;
pub mod igtl;
pub mod io;
pub mod limits;
pub mod mesh;
pub mod metrics;
pub mod position;
pub mod progress;
pub mod reconstruct;
pub mod register;
pub mod sim;
pub mod track;
pub mod uncertainty;
pub mod view;

pub use error::{Error, Result};
