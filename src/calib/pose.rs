//! The board pose `T_cam_target` in one view with the intrinsics known: a homography of the
//! undistorted, normalised corners gives the start, Levenberg–Marquardt over the six pose
//! parameters minimises the reprojection error (OpenCV's `solvePnP` on a planar target).

use nalgebra::{DMatrix, DVector, Matrix3};

use super::detect::BoardView;
use super::intrinsics::{d_pose, homography, pose_from_homography, pose_plus};
use super::lm::{self, Problem};
use super::projection::{self, IntrinsicVector};
use crate::camera::Intrinsics;
use crate::geometry::Iso3;
use crate::{Error, Result};

struct Pnp<'a> {
    view: &'a BoardView,
    k: IntrinsicVector,
}

impl Problem for Pnp<'_> {
    type State = Iso3;
    fn dim(&self) -> usize {
        6
    }
    fn cost(&self, s: &Iso3) -> f64 {
        self.view
            .board_mm
            .iter()
            .zip(&self.view.image_px)
            .map(|(x, px)| match projection::project(&self.k, &(s * x)) {
                Some(p) => (p.pixel.x - px[0]).powi(2) + (p.pixel.y - px[1]).powi(2),
                None => f64::INFINITY,
            })
            .sum()
    }
    fn normal_equations(&self, s: &Iso3) -> (f64, DMatrix<f64>, DVector<f64>) {
        let mut jtj = DMatrix::zeros(6, 6);
        let mut jtr = DVector::zeros(6);
        let mut cost = 0.0;
        for (x, px) in self.view.board_mm.iter().zip(&self.view.image_px) {
            let rx = s.rotation * x.coords;
            let Some(p) = projection::project(&self.k, &(rx + s.translation.vector).into()) else {
                return (f64::INFINITY, jtj, jtr);
            };
            let j = p.d_point * d_pose(&rx);
            let r = nalgebra::Vector2::new(p.pixel.x - px[0], p.pixel.y - px[1]);
            cost += r.norm_squared();
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        (cost, jtj, jtr)
    }
    fn plus(&self, s: &Iso3, d: &DVector<f64>) -> Iso3 {
        pose_plus(s, d.as_slice())
    }
}

/// Refines a board pose from `init`.
pub fn board_pose(view: &BoardView, camera: &Intrinsics, init: Iso3) -> Result<Iso3> {
    let pnp = Pnp {
        view,
        k: projection::to_vector(camera),
    };
    let (s, rep) = lm::solve(&pnp, init, 100, 1e-14);
    if !rep.final_cost.is_finite() {
        return Err(Error::Numerical {
            what: "board pose",
            message: "the board falls behind the camera".into(),
        });
    }
    Ok(s)
}

/// The board pose from scratch (homography start, then refinement).
pub fn estimate_board_pose(view: &BoardView, camera: &Intrinsics, what: &str) -> Result<Iso3> {
    let board: Vec<[f64; 2]> = view.board_mm.iter().map(|p| [p.x, p.y]).collect();
    let normalised: Vec<[f64; 2]> = view
        .image_px
        .iter()
        .map(|p| {
            let (x, y) = camera.undistort(
                (p[0] - camera.cx) / camera.fx,
                (p[1] - camera.cy) / camera.fy,
            );
            [x, y]
        })
        .collect();
    let h = homography(&board, &normalised).map_err(|e| Error::invalid(what, e.to_string()))?;
    let init = pose_from_homography(&h, &Matrix3::identity())
        .ok_or_else(|| Error::invalid(what, "degenerate board pose"))?;
    board_pose(view, camera, init)
}
