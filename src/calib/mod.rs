//! Calibration: board definitions and detection, camera intrinsics (Zhang + bundle
//! adjustment), board poses, hand-eye `AX = XB` with several solvers and a refinement,
//! calibration-pose planning, the RGB-D angle-bracket target and pivot calibration.

pub mod aruco;
pub mod board;
pub mod charuco;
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

/// Eigenvalues of a symmetric matrix in ascending order, with the eigenvectors as columns in
/// the same order: the null-space fits of dynamic size (Zhang's conic, the hand-eye solvers)
/// take the first column and judge degeneracy by the second value. The homography's fixed
/// 9×9 takes its smallest directly.
pub(crate) fn ascending_eigen(m: nalgebra::DMatrix<f64>) -> (Vec<f64>, nalgebra::DMatrix<f64>) {
    let e = m.symmetric_eigen();
    let mut idx: Vec<usize> = (0..e.eigenvalues.len()).collect();
    idx.sort_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]));
    let values = idx.iter().map(|&i| e.eigenvalues[i]).collect();
    let vectors = nalgebra::DMatrix::from_fn(e.eigenvectors.nrows(), idx.len(), |r, c| {
        e.eigenvectors[(r, idx[c])]
    });
    (values, vectors)
}
