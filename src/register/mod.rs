//! The registration engine: ICP of a source cloud against a prepared target (a cloud with
//! normals or a triangle mesh), returning a [`Registration`] that says how good it is.

pub mod anatomy;
pub mod budget;
pub mod coarse;
pub mod criteria;
pub mod curvature;
pub mod fpfh;
pub mod gate;
pub mod global;
pub mod icp;
pub mod kernel;
pub mod mark;
pub mod pipeline;
pub mod predict;
pub mod result;
pub mod run;
pub mod support;
pub mod target;
pub mod template;

pub use criteria::ConvergenceCriteria;
pub use icp::{icp, IcpParams, Method, Rejection};
pub use kernel::{KernelName, RobustKernel};
pub use result::{evaluate, Fit, Registration, Verdict, VerdictThresholds};
pub use target::{CloudTarget, Correspondence, MeshTarget, Target};
