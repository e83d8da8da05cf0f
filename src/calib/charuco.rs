//! ChArUco corners from decoded markers (OpenCV's layout and numbering): the board's squares
//! alternate from a black one at the top-left, markers sit in the white squares numbered row by
//! row, and inner corner `id = row · cols + col` lies at `((col + 1)·s, (row + 1)·s)` in the
//! board frame (origin at the board's outer top-left, x along the columns, y down the rows).
//!
//! A corner is predicted through the homography of each decoded marker beside it (a corner's
//! local homographies, so lens distortion across the board does not matter) and kept when every
//! marker beside it was found, as OpenCV keeps it by default; [`super::detect`] then refines it
//! to the saddle point with the marker pixels masked out.

use image::GrayImage;

use super::aruco::{detect_markers, ArucoParams, Marker};
use super::board::Board;
use crate::{Error, Result};

/// A ChArUco board in an image: the corners predicted from the markers, and the markers.
#[derive(Debug, Clone)]
pub struct CharucoView {
    pub corners: Vec<PredictedCorner>,
    pub markers: Vec<Marker>,
}

/// An inner corner predicted from the markers beside it.
#[derive(Debug, Clone)]
pub struct PredictedCorner {
    pub id: u32,
    /// Predicted pixel position.
    pub px: [f64; 2],
    /// Board (mm) → image homography of the markers beside it, good near the corner.
    pub local: nalgebra::Matrix3<f64>,
}

/// The layout of a ChArUco board: squares per side and each marker's square.
#[derive(Debug, Clone)]
pub struct Layout {
    pub squares_x: u32,
    pub squares_y: u32,
    pub square_mm: f64,
    pub marker_mm: f64,
    /// Marker id → its square `(x, y)`.
    pub marker_square: Vec<(u32, u32)>,
}

impl Layout {
    pub fn of(board: &Board) -> Layout {
        let (sx, sy) = (board.cols() + 1, board.rows() + 1);
        let marker_square = (0..sy)
            .flat_map(|y| (0..sx).map(move |x| (x, y)))
            .filter(|(x, y)| (x + y) % 2 == 1)
            .collect();
        Layout {
            squares_x: sx,
            squares_y: sy,
            square_mm: board.square_mm,
            marker_mm: board.marker_mm.unwrap_or(0.0),
            marker_square,
        }
    }

    /// The board-frame corners of marker `id` (mm), in the marker's corner order.
    pub fn marker_corners_mm(&self, id: u32) -> Option<[[f64; 2]; 4]> {
        let &(x, y) = self.marker_square.get(id as usize)?;
        let m = (self.square_mm - self.marker_mm) / 2.0;
        let (x0, y0) = (x as f64 * self.square_mm + m, y as f64 * self.square_mm + m);
        let k = self.marker_mm;
        Some([[x0, y0], [x0 + k, y0], [x0 + k, y0 + k], [x0, y0 + k]])
    }

    /// Inner corner `id`'s board position (mm).
    pub fn corner_mm(&self, id: u32) -> [f64; 2] {
        let cols = self.squares_x - 1;
        [
            (id % cols + 1) as f64 * self.square_mm,
            (id / cols + 1) as f64 * self.square_mm,
        ]
    }

    /// The markers in the white squares around inner corner `id`.
    fn markers_beside(&self, id: u32) -> Vec<u32> {
        let cols = self.squares_x - 1;
        let (c, r) = (id % cols + 1, id / cols + 1);
        self.marker_square
            .iter()
            .enumerate()
            .filter(|(_, &(x, y))| (x == c || x + 1 == c) && (y == r || y + 1 == r))
            .map(|(i, _)| i as u32)
            .collect()
    }

    pub fn corner_count(&self) -> u32 {
        (self.squares_x - 1) * (self.squares_y - 1)
    }
}

/// The markers that sit where the others say they should: with four or more, each is predicted
/// by the homography of all the others, and the one farthest off, when more than a square's
/// side (in its own pixels) away, is dropped, again until all agree. A marker decoded with
/// the wrong id lands at least a square from where its id belongs, so this removes false ids;
/// the tolerance leaves room for lens distortion and a curled sheet.
fn consistent(mut markers: Vec<Marker>, layout: &Layout) -> Vec<Marker> {
    let side_px = |m: &Marker| {
        (0..4)
            .map(|i| {
                let (a, b) = (m.corners[i], m.corners[(i + 1) % 4]);
                (a[0] - b[0]).hypot(a[1] - b[1])
            })
            .sum::<f64>()
            / 4.0
    };
    while markers.len() >= 4 {
        let worst = (0..markers.len())
            .filter_map(|i| {
                let (mut b, mut px) = (Vec::new(), Vec::new());
                for (j, o) in markers.iter().enumerate() {
                    if j != i {
                        b.extend(layout.marker_corners_mm(o.id)?);
                        px.extend(o.corners);
                    }
                }
                let h = super::intrinsics::homography(&b, &px).ok()?;
                let m = &markers[i];
                let own = layout.marker_corners_mm(m.id)?;
                let off = own
                    .iter()
                    .zip(&m.corners)
                    .map(|(b, p)| {
                        let q = h * nalgebra::Vector3::new(b[0], b[1], 1.0);
                        (q.x / q.z - p[0]).hypot(q.y / q.z - p[1])
                    })
                    .fold(0.0, f64::max);
                let square_px = side_px(m) * layout.square_mm / layout.marker_mm.max(1e-9);
                Some((i, off / square_px))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match worst {
            Some((i, r)) if r > 1.0 => {
                tracing::debug!(
                    "marker {} is {r:.1} squares from where the others put it: dropped",
                    markers[i].id
                );
                markers.remove(i);
            }
            _ => break,
        }
    }
    markers
}

/// Finds the markers of `board` in `img` and predicts the corners beside them.
pub fn detect(img: &GrayImage, board: &Board, what: &str) -> Result<CharucoView> {
    let name = board.dictionary.as_deref().unwrap_or("");
    let dict = calib_targets::aruco::builtins::builtin_dictionary(name)
        .ok_or_else(|| Error::invalid(what, format!("unknown marker dictionary `{name}`")))?;
    let layout = Layout::of(board);
    let markers: Vec<Marker> = detect_markers(img, dict, &ArucoParams::default())
        .into_iter()
        .filter(|m| (m.id as usize) < layout.marker_square.len())
        .collect();
    let markers = consistent(markers, &layout);
    let by_id: std::collections::HashMap<u32, &Marker> =
        markers.iter().map(|m| (m.id, m)).collect();
    let (w, h) = (img.width() as f64, img.height() as f64);
    let corners = (0..layout.corner_count())
        .filter_map(|id| {
            let beside = layout.markers_beside(id);
            let found: Vec<u32> = beside
                .iter()
                .copied()
                .filter(|m| by_id.contains_key(m))
                .collect();
            // every marker beside it found (OpenCV's default): a corner next to a hidden marker
            // may itself be hidden, and a test of its crossing is fooled by what hides it
            if found.is_empty() || found.len() < beside.len() {
                return None;
            }
            // one homography of every corner of the markers found beside it
            let (mut board_pts, mut image_pts) = (Vec::new(), Vec::new());
            for m in &found {
                board_pts.extend(layout.marker_corners_mm(*m)?);
                image_pts.extend(by_id[m].corners);
            }
            let local = super::intrinsics::homography(&board_pts, &image_pts).ok()?;
            let b = layout.corner_mm(id);
            let q = local * nalgebra::Vector3::new(b[0], b[1], 1.0);
            let px = [q.x / q.z, q.y / q.z];
            let inside = px[0] >= 2.0 && px[1] >= 2.0 && px[0] <= w - 3.0 && px[1] <= h - 3.0;
            inside.then_some(PredictedCorner { id, px, local })
        })
        .collect();
    Ok(CharucoView { corners, markers })
}
