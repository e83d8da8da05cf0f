//! Calibration: board definitions and detection, camera intrinsics (Zhang + bundle
//! adjustment), board poses, hand-eye `AX = XB` with several solvers and a refinement,
//! calibration-pose planning, the RGB-D angle-bracket target and pivot calibration.

pub mod board;
pub mod detect;
pub mod intrinsics;
pub mod lm;
pub mod pose;
pub mod projection;

pub use board::{Board, BoardKind};
pub use detect::{detect, BoardView};
pub use intrinsics::{calibrate, IntrinsicsOptions, IntrinsicsResult};
pub mod bracket;
pub mod handeye;
pub mod pivot;
pub mod plan;
