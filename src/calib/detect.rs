//! Finding the board in an image. Chessboards: corners from the `calib-targets` detector, then
//! checked against the board definition, labelled from the board's own origin, and refined.
//! ChArUco boards: corners predicted from the markers camreg decodes itself
//! ([`super::aruco`], [`super::charuco`]) and refined the same way, with the marker pixels
//! masked out of the window.
//!
//! The detector labels a grid of its own (it once reported a 7×10 grid on a 9×6 board), so the
//! labelled grid is matched to the definition here: a larger grid is cut to its one complete
//! window of the board's size (or rejected when there is none or more than one), the labels are
//! turned so the origin is the corner whose diagonal inner square is black — the same physical
//! corner in every view when one side is odd and the other even — and each corner is refined to
//! the saddle point by the gradient-orthogonality iteration (Förstner; OpenCV's `cornerSubPix`),
//! written here because the detector's positions sit ~0.15 px from it.

use std::collections::HashMap;

use calib_targets::chessboard::ChessboardParams;
use image::GrayImage;
use rayon::prelude::*;

use super::board::{Board, BoardKind};
use crate::geometry::Point3;
use crate::{Error, Result};

/// The board as seen in one image: corners in board order with their board-frame points.
#[derive(Debug, Clone)]
pub struct BoardView {
    /// Pixel positions (OpenCV convention: pixel centres at integers).
    pub image_px: Vec<[f64; 2]>,
    /// The same corners in the board frame (mm).
    pub board_mm: Vec<Point3>,
    pub width: u32,
    pub height: u32,
    /// True when the board's symmetry leaves the origin corner undetermined.
    pub origin_ambiguous: bool,
    /// What was repaired in the detector's grid, if anything.
    pub note: Option<String>,
}

/// Finds `board` in `img`; `what` names the image in errors.
pub fn detect(img: &GrayImage, board: &Board, what: &str) -> Result<BoardView> {
    if board.kind == BoardKind::Charuco {
        return detect_charuco(img, board, what);
    }
    // ChESS corners seeded on a 3-level pyramid and refined in the full image cost a third of
    // the full-image response; where that misses corners (the grid is not the whole board),
    // the full-image response is run, whose error is the one reported
    let mut coarse = calib_targets::detect::default_chess_config();
    coarse.multiscale = chess_corners::MultiscaleConfig::pyramid_default();
    detect_chessboard(img, board, what, &coarse).or_else(|_| {
        detect_chessboard(
            img,
            board,
            what,
            &calib_targets::detect::default_chess_config(),
        )
    })
}

/// [`detect`] of a chessboard with the ChESS corner detector set as `cfg`.
fn detect_chessboard(
    img: &GrayImage,
    board: &Board,
    what: &str,
    cfg: &calib_targets::detect::DetectorConfig,
) -> Result<BoardView> {
    // the sweep's first (default) setting alone when it already holds the whole board: the
    // others have nothing to add, and each costs a grid search
    let sweep = ChessboardParams::sweep_default();
    let whole = |d: &calib_targets::chessboard::ChessboardDetection| {
        d.corners.len() >= board.corner_count()
    };
    let first =
        calib_targets::detect::detect_chessboard_best(img, cfg, &sweep[..sweep.len().min(1)]);
    let det = match first {
        Ok(d) if whole(&d) => d,
        _ => calib_targets::detect::detect_chessboard_best(img, cfg, &sweep)
            .map_err(|e| Error::invalid(what, format!("no chessboard found ({e})")))?,
    };
    let mut grid: HashMap<(i32, i32), [f64; 2]> = det
        .corners
        .iter()
        .map(|c| {
            (
                (c.grid.u, c.grid.v),
                [c.position.x as f64, c.position.y as f64],
            )
        })
        .collect();
    let cell = det.cell_size.map(f64::from).unwrap_or(20.0);
    let found = grid_extent(&grid);
    ensure_right_handed(&mut grid);
    let (window, note) = complete_window(&grid, board, what)?;
    let (labelled, origin_ambiguous) = orient(&window, board, img, what)?;
    let half = (0.3 * cell).clamp(2.0, 11.0).round() as i32;
    // the corners refined in parallel, then checked in the board's order
    let cells: Vec<(u32, u32)> = (0..board.rows())
        .flat_map(|v| (0..board.cols()).map(move |u| (u, v)))
        .collect();
    let refined: Vec<([f64; 2], [f64; 2])> = cells
        .par_iter()
        .map(|&(u, v)| {
            let p = labelled[&(u as i32, v as i32)];
            (p, refine_corner(img, p, half))
        })
        .collect();
    let mut image_px = Vec::with_capacity(board.corner_count());
    let mut board_mm = Vec::with_capacity(board.corner_count());
    for (&(u, v), &(p, q)) in cells.iter().zip(&refined) {
        if (q[0] - p[0]).hypot(q[1] - p[1]) > 0.5 * cell {
            return Err(Error::invalid(
                what,
                format!(
                    "corner ({u}, {v}) at ({:.1}, {:.1}) px is not a saddle point",
                    p[0], p[1]
                ),
            ));
        }
        image_px.push(q);
        board_mm.push(board.object_point(u, v));
    }
    let note = note.map(|n| format!("detector reported {}×{} corners; {n}", found.0, found.1));
    if let Some(n) = &note {
        tracing::warn!("{what}: {n}");
    }
    Ok(BoardView {
        image_px,
        board_mm,
        width: img.width(),
        height: img.height(),
        origin_ambiguous,
        note,
    })
}

/// Reads each image and finds the board in it (in parallel; results in input order). An
/// unreadable image is an error; an image without the board is reported in its slot.
pub fn detect_files(
    paths: &[std::path::PathBuf],
    board: &Board,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<Result<BoardView>>> {
    use rayon::prelude::*;
    paths
        .par_iter()
        .map(|p| {
            let img = image::open(p)
                .map_err(|e| Error::format(p, format!("cannot read the image: {e}")))?
                .to_luma8();
            let r = detect(&img, board, &p.display().to_string());
            progress.inc(1);
            Ok(r)
        })
        .collect()
}

/// A ChArUco board: every corner carries its id, so partial views are fine (at least 6
/// corners) and the origin never jumps. The board frame is OpenCV's: origin at the board's
/// outer top-left corner, x along the columns, y along the rows.
fn detect_charuco(img: &GrayImage, board: &Board, what: &str) -> Result<BoardView> {
    let found = charuco_corners(img, board, what)?;
    if found.corners.len() < 6 {
        return Err(Error::invalid(
            what,
            format!(
                "only {} ChArUco corners found ({} markers); at least 6 are needed for a pose",
                found.corners.len(),
                found.markers.len()
            ),
        ));
    }
    let layout = super::charuco::Layout::of(board);
    Ok(BoardView {
        image_px: found.corners.iter().map(|c| c.1).collect(),
        board_mm: found
            .corners
            .iter()
            .map(|c| {
                let b = layout.corner_mm(c.0);
                Point3::new(b[0], b[1], 0.0)
            })
            .collect(),
        width: img.width(),
        height: img.height(),
        origin_ambiguous: false,
        note: None,
    })
}

/// Board corners of an image with their ids (OpenCV's numbering), and the ChArUco markers found.
#[derive(Debug, Clone)]
pub struct BoardCorners {
    /// `(id, pixel)`, by id.
    pub corners: Vec<(u32, [f64; 2])>,
    pub markers: Vec<super::aruco::Marker>,
}

/// The corners of ChArUco `board` in `img`: predicted from the decoded markers
/// ([`super::charuco::detect`]) and refined to the saddle point with the marker pixels (by the
/// corner's local homography, 1 mm margin) masked out of the window. No corner at all is not an
/// error here: the caller decides how many it needs.
pub fn charuco_corners(img: &GrayImage, board: &Board, what: &str) -> Result<BoardCorners> {
    let view = super::charuco::detect(img, board, what)?;
    let layout = super::charuco::Layout::of(board);
    let (sq, mk) = (board.square_mm, board.marker_mm.unwrap_or(0.0));
    let (lo, hi) = ((sq - mk) / 2.0 - 1.0, (sq + mk) / 2.0 + 1.0);
    let px: Vec<[f64; 2]> = view.corners.iter().map(|c| c.px).collect();
    // the window: 30 % of the median corner spacing, within 2–11 px
    let mut nearest: Vec<f64> = px
        .iter()
        .enumerate()
        .map(|(i, p)| {
            px.iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .filter(|d| d.is_finite())
        .collect();
    nearest.sort_by(f64::total_cmp);
    let spacing = nearest.get(nearest.len() / 2).copied();
    // each corner on its own: in parallel, in the predicted order
    let corners = view
        .corners
        .par_iter()
        .filter_map(|c| {
            // a lone corner: its square side through the markers' homography
            let cell = spacing.unwrap_or_else(|| {
                let b = layout.corner_mm(c.id);
                let q = c.local * nalgebra::Vector3::new(b[0] + sq, b[1], 1.0);
                (q.x / q.z - c.px[0]).hypot(q.y / q.z - c.px[1])
            });
            let half = (0.3 * cell).clamp(2.0, 11.0).round() as i32;
            // a window that leaves the image pulls the saddle one way: such a corner is not kept
            let m = half as f64 + 1.0;
            if c.px[0] < m
                || c.px[1] < m
                || c.px[0] > img.width() as f64 - 1.0 - m
                || c.px[1] > img.height() as f64 - 1.0 - m
            {
                return None;
            }
            // the mask through the homography of the predicted corners within two squares (four
            // at least), else of the markers beside the corner
            let b = layout.corner_mm(c.id);
            let (bm, ip): (Vec<[f64; 2]>, Vec<[f64; 2]>) = view
                .corners
                .iter()
                .filter(|o| {
                    let q = layout.corner_mm(o.id);
                    (q[0] - b[0]).abs().max((q[1] - b[1]).abs()) <= 2.0 * sq + 1e-6
                })
                .map(|o| (layout.corner_mm(o.id), o.px))
                .unzip();
            let local = (bm.len() >= 4)
                .then(|| super::intrinsics::homography(&bm, &ip).ok())
                .flatten()
                .unwrap_or(c.local);
            let inv = local.try_inverse()?;
            let on_marker = |x: f64, y: f64| {
                let q = inv * nalgebra::Vector3::new(x, y, 1.0);
                let (bx, by) = (wrap(q.x / q.z, sq), wrap(q.y / q.z, sq));
                bx > lo && bx < hi && by > lo && by < hi
            };
            Some((c.id, refine_corner_masked(img, c.px, half, &on_marker)))
        })
        .collect();
    Ok(BoardCorners {
        corners,
        markers: view.markers,
    })
}

/// `v` modulo `m` in `0..=m` (as `rem_euclid`, without its library call: this runs for every
/// pixel of every refinement window).
fn wrap(v: f64, m: f64) -> f64 {
    let k = v / m;
    // truncation toward zero, then down for negatives: the floor, for |k| < 2⁶³
    let t = k as i64 as f64;
    let f = if t > k { t - 1.0 } else { t };
    (v - f * m).clamp(0.0, m)
}

type Grid = HashMap<(i32, i32), [f64; 2]>;

fn grid_extent(grid: &Grid) -> (i32, i32) {
    let nu = grid.keys().map(|k| k.0).max().unwrap_or(-1) + 1;
    let nv = grid.keys().map(|k| k.1).max().unwrap_or(-1) + 1;
    (nu, nv)
}

/// Makes the labels right-handed in the image (u → right, v → down, as a board seen from its
/// front projects), transposing them otherwise.
fn ensure_right_handed(grid: &mut Grid) {
    let mut votes = 0i64;
    for (&(u, v), p) in grid.iter() {
        if let (Some(pu), Some(pv)) = (grid.get(&(u + 1, v)), grid.get(&(u, v + 1))) {
            let (a, b) = ([pu[0] - p[0], pu[1] - p[1]], [pv[0] - p[0], pv[1] - p[1]]);
            votes += if a[0] * b[1] - a[1] * b[0] > 0.0 {
                1
            } else {
                -1
            };
        }
    }
    if votes < 0 {
        *grid = grid.iter().map(|(&(u, v), &p)| ((v, u), p)).collect();
    }
}

/// The window of the board's size (either way round) that the labelled grid fills best,
/// re-based to (0, 0). A few corners the detector missed inside it (at most 5 %, at least one)
/// are predicted from a homography of the others, to be refined like the rest; a window that is
/// not unique, or misses more, is an error.
fn complete_window(grid: &Grid, board: &Board, what: &str) -> Result<(Grid, Option<String>)> {
    let (nu, nv) = grid_extent(grid);
    let (c, r) = (board.cols() as i32, board.rows() as i32);
    let mut sizes = vec![(c, r)];
    if c != r {
        sizes.push((r, c));
    }
    let mut windows = Vec::new();
    for &(wu, wv) in &sizes {
        for ou in 0..=(nu - wu).max(-1) {
            for ov in 0..=(nv - wv).max(-1) {
                let present = (0..wu)
                    .flat_map(|a| (0..wv).map(move |b| (a, b)))
                    .filter(|(a, b)| grid.contains_key(&(ou + a, ov + b)))
                    .count();
                windows.push((present, ou, ov, wu, wv));
            }
        }
    }
    let best = windows.iter().map(|w| w.0).max().unwrap_or(0);
    let n = (c * r) as usize;
    let allowed_missing = (n / 20).max(1);
    let top: Vec<_> = windows.iter().filter(|w| w.0 == best).collect();
    if best + allowed_missing < n {
        return Err(Error::invalid(
            what,
            format!(
                "the board is not fully in view: found {} labelled corners spanning {nu}×{nv}, \
                 the board has {c}×{r} inner corners",
                grid.len()
            ),
        ));
    }
    if top.len() > 1 {
        return Err(Error::invalid(
            what,
            format!(
                "the detector's {nu}×{nv} grid fits the {c}×{r} board in {} places: cannot tell which is the board",
                top.len()
            ),
        ));
    }
    let &(present, ou, ov, wu, wv) = top[0];
    let mut window: Grid = (0..wu)
        .flat_map(|a| (0..wv).map(move |b| (a, b)))
        .filter_map(|(a, b)| grid.get(&(ou + a, ov + b)).map(|p| ((a, b), *p)))
        .collect();
    let mut notes = Vec::new();
    if present < n {
        let (keys, px): (Vec<[f64; 2]>, Vec<[f64; 2]>) = window
            .iter()
            .map(|(&(a, b), p)| ([a as f64, b as f64], *p))
            .unzip();
        let h = super::intrinsics::homography(&keys, &px)
            .map_err(|e| Error::invalid(what, format!("cannot repair the grid: {e}")))?;
        for a in 0..wu {
            for b in 0..wv {
                if let std::collections::hash_map::Entry::Vacant(e) = window.entry((a, b)) {
                    let q = h * nalgebra::Vector3::new(a as f64, b as f64, 1.0);
                    e.insert([q.x / q.z, q.y / q.z]);
                }
            }
        }
        notes.push(format!(
            "filled {} missed corner(s) from the grid",
            n - present
        ));
    }
    if grid.len() > present {
        notes.push(format!(
            "dropped {} corner(s) outside the board",
            grid.len() - present
        ));
    }
    Ok((window, (!notes.is_empty()).then(|| notes.join(", "))))
}

/// Relabels a complete window so that (0, 0) is the origin corner of the board frame and
/// (u, v) run along (cols, rows), keeping the labels right-handed (rotations only).
fn orient(window: &Grid, board: &Board, img: &GrayImage, what: &str) -> Result<(Grid, bool)> {
    let (wu, wv) = grid_extent(window);
    let (c, r) = (board.cols() as i32, board.rows() as i32);
    // Each map takes window labels to board labels.
    type Relabel = fn(i32, i32, i32, i32) -> (i32, i32);
    let mut candidates: Vec<Relabel> = Vec::new();
    if (wu, wv) == (c, r) {
        candidates.push(|a, b, _, _| (a, b));
        candidates.push(|a, b, c, r| (c - 1 - a, r - 1 - b));
    }
    if (wu, wv) == (r, c) {
        candidates.push(|a, b, _, r| (b, r - 1 - a));
        candidates.push(|a, b, c, _| (c - 1 - b, a));
    }
    let relabel = |f: Relabel| -> Grid {
        window
            .iter()
            .map(|(&(a, b), &p)| (f(a, b, c, r), p))
            .collect()
    };
    let mut black = Vec::new();
    for &f in &candidates {
        let g = relabel(f);
        let dark = square_mean(img, &g, 0, 0);
        let next = square_mean(img, &g, 1, 0);
        match (dark, next) {
            (Some(d), Some(n)) if d < n => black.push(g),
            (Some(_), Some(_)) => {}
            _ => {
                return Err(Error::invalid(
                    what,
                    "board squares fall outside the image: cannot read their colours",
                ))
            }
        }
    }
    let ambiguous = black.len() != 1;
    match black.into_iter().next() {
        Some(g) => Ok((g, ambiguous)),
        None => Err(Error::invalid(
            what,
            "no labelling puts a black square at the origin: the board's squares do not read as a chessboard",
        )),
    }
}

/// Mean intensity inside inner square (i, j) (between corners (i, j) and (i+1, j+1)), sampled
/// away from its edges.
fn square_mean(img: &GrayImage, g: &Grid, i: i32, j: i32) -> Option<f64> {
    let q = [
        g.get(&(i, j))?,
        g.get(&(i + 1, j))?,
        g.get(&(i + 1, j + 1))?,
        g.get(&(i, j + 1))?,
    ];
    let mut sum = 0.0;
    let mut n = 0.0;
    for s in [0.3, 0.5, 0.7] {
        for t in [0.3, 0.5, 0.7] {
            // Bilinear blend of the quad's corners.
            let x = (1.0 - s) * (1.0 - t) * q[0][0]
                + s * (1.0 - t) * q[1][0]
                + s * t * q[2][0]
                + (1.0 - s) * t * q[3][0];
            let y = (1.0 - s) * (1.0 - t) * q[0][1]
                + s * (1.0 - t) * q[1][1]
                + s * t * q[2][1]
                + (1.0 - s) * t * q[3][1];
            sum += sample(img, x, y)?;
            n += 1.0;
        }
    }
    Some(sum / n)
}

/// Bilinear intensity at `(x, y)`; `None` outside the image.
fn sample(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (img.width() as f64, img.height() as f64);
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (
        x.floor().min(w - 2.0).max(0.0),
        y.floor().min(h - 2.0).max(0.0),
    );
    let (fx, fy) = (x - x0, y - y0);
    let px = |xx: f64, yy: f64| img.get_pixel(xx as u32, yy as u32)[0] as f64;
    Some(
        (1.0 - fx) * (1.0 - fy) * px(x0, y0)
            + fx * (1.0 - fy) * px(x0 + 1.0, y0)
            + (1.0 - fx) * fy * px(x0, y0 + 1.0)
            + fx * fy * px(x0 + 1.0, y0 + 1.0),
    )
}

/// Moves `p` to the point where every image gradient in a (2·half+1)² window is orthogonal to
/// the line from the point to the pixel: the saddle of a chessboard corner.
pub fn refine_corner(img: &GrayImage, p: [f64; 2], half: i32) -> [f64; 2] {
    refine_corner_masked(img, p, half, &|_, _| false)
}

/// [`refine_corner`] leaving out the pixels for which `skip(x, y)` holds.
///
/// Every window pixel sits at the same sub-pixel offset from the integer grid, so each
/// iteration resamples the window (and a one-pixel rim for the central differences) once with
/// one set of bilinear weights, rather than four bilinear reads a pixel; the Gaussian weights
/// are tabulated once. A window reaching the image border takes the per-pixel path, which
/// leaves out the pixels whose differences would read outside.
pub fn refine_corner_masked(
    img: &GrayImage,
    p: [f64; 2],
    half: i32,
    skip: &dyn Fn(f64, f64) -> bool,
) -> [f64; 2] {
    let mut q = p;
    let sigma2 = (half as f64 * 0.6).powi(2).max(1.0);
    let side = (2 * half + 1) as usize;
    let weight: Vec<f64> = (0..side * side)
        .map(|i| {
            let (dx, dy) = ((i % side) as i32 - half, (i / side) as i32 - half);
            (-((dx * dx + dy * dy) as f64) / (2.0 * sigma2)).exp()
        })
        .collect();
    let rim = side + 2;
    let mut patch = vec![0.0f64; rim * rim];
    let (w, h) = (img.width() as f64, img.height() as f64);
    let raw = img.as_raw();
    let stride = img.width() as usize;
    for _ in 0..40 {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        // the patch's first sample is at q − (half + 1) on both axes
        let (x_lo, y_lo) = (q[0] - (half + 1) as f64, q[1] - (half + 1) as f64);
        let inside = x_lo >= 0.0
            && y_lo >= 0.0
            && x_lo + (rim - 1) as f64 <= w - 2.0
            && y_lo + (rim - 1) as f64 <= h - 2.0;
        if inside {
            let (x0, y0) = (x_lo.floor(), y_lo.floor());
            let (fx, fy) = (x_lo - x0, y_lo - y0);
            let (w00, w10, w01, w11) = (
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            );
            let (x0, y0) = (x0 as usize, y0 as usize);
            for j in 0..rim {
                let r0 = (y0 + j) * stride + x0;
                let r1 = r0 + stride;
                for i in 0..rim {
                    patch[j * rim + i] = w00 * raw[r0 + i] as f64
                        + w10 * raw[r0 + i + 1] as f64
                        + w01 * raw[r1 + i] as f64
                        + w11 * raw[r1 + i + 1] as f64;
                }
            }
        }
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (q[0] + dx as f64, q[1] + dy as f64);
                if skip(x, y) {
                    continue;
                }
                let (gx, gy) = if inside {
                    let c = (dy + half + 1) as usize * rim + (dx + half + 1) as usize;
                    (
                        0.5 * (patch[c + 1] - patch[c - 1]),
                        0.5 * (patch[c + rim] - patch[c - rim]),
                    )
                } else {
                    let (Some(xl), Some(xr), Some(yu), Some(yd)) = (
                        sample(img, x - 1.0, y),
                        sample(img, x + 1.0, y),
                        sample(img, x, y - 1.0),
                        sample(img, x, y + 1.0),
                    ) else {
                        continue;
                    };
                    (0.5 * (xr - xl), 0.5 * (yd - yu))
                };
                let w = weight[(dy + half) as usize * side + (dx + half) as usize];
                let (gxx, gxy, gyy) = (w * gx * gx, w * gx * gy, w * gy * gy);
                a11 += gxx;
                a12 += gxy;
                a22 += gyy;
                b1 += gxx * x + gxy * y;
                b2 += gxy * x + gyy * y;
            }
        }
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-12 {
            return q;
        }
        let n = [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det];
        let step = (n[0] - q[0]).hypot(n[1] - q[1]);
        q = n;
        if step < 1e-3 {
            break;
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic, anti-aliased chessboard image with a known affine map board → pixels.
    fn render(board: &Board, origin: [f64; 2], ax: [f64; 2], ay: [f64; 2]) -> GrayImage {
        let (w, h) = (400u32, 320u32);
        let det = ax[0] * ay[1] - ax[1] * ay[0];
        GrayImage::from_fn(w, h, |x, y| {
            let mut acc = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let px = x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5 - origin[0];
                    let py = y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5 - origin[1];
                    // Invert the affine map to board squares.
                    let u = (ay[1] * px - ay[0] * py) / det;
                    let v = (-ax[1] * px + ax[0] * py) / det;
                    let (i, j) = ((u + 1.0).floor() as i64, (v + 1.0).floor() as i64);
                    let inside =
                        i >= 0 && j >= 0 && i <= board.cols() as i64 && j <= board.rows() as i64;
                    acc += if inside && (i + j) % 2 == 0 {
                        20.0
                    } else {
                        230.0
                    };
                }
            }
            image::Luma([(acc / 16.0) as u8])
        })
    }

    #[test]
    fn finds_the_origin_and_refines_to_the_true_corners() {
        let board = Board::chessboard(7, 4, 20.0).unwrap();
        // Board turned by 180° and by 90° in the image: the origin must follow the black square.
        for (ax, ay) in [
            ([30.0, 3.0], [-3.0, 30.0]),
            ([-30.0, -3.0], [3.0, -30.0]),
            ([3.0, 30.0], [-30.0, 3.0]),
        ] {
            let origin = [
                200.0 - 3.0 * ax[0] - 1.5 * ay[0] + 0.37,
                160.0 - 3.0 * ax[1] - 1.5 * ay[1] - 0.21,
            ];
            let img = render(&board, origin, ax, ay);
            let view = detect(&img, &board, "synthetic").unwrap();
            assert!(!view.origin_ambiguous);
            for (px, obj) in view.image_px.iter().zip(&view.board_mm) {
                let (u, v) = (obj.x / 20.0, obj.y / 20.0);
                let truth = [
                    origin[0] + u * ax[0] + v * ay[0],
                    origin[1] + u * ax[1] + v * ay[1],
                ];
                let err = (px[0] - truth[0]).hypot(px[1] - truth[1]);
                assert!(err < 0.05, "corner ({u}, {v}) off by {err} px");
            }
        }
    }

    #[test]
    fn a_rendered_charuco_board_is_found_whole_in_board_millimetres() {
        let board: Board = toml::from_str(
            "kind = \"charuco\"\ninner_corners = [6, 4]\nsquare_mm = 30.0\nmarker_mm = 22.0\ndictionary = \"DICT_4X4_50\"\n",
        )
        .unwrap();
        let mut doc = board.charuco_document().unwrap();
        // 127 dpi = 5 px/mm: square edges on pixel edges (the renderer does not anti-alias).
        doc.render.png_dpi = 127;
        let layout = doc.resolve_layout().unwrap();
        let png = calib_targets::printable::render_target_bundle(&doc)
            .unwrap()
            .png_bytes;
        let img = image::load_from_memory(&png).unwrap().to_luma8();
        let view = detect(&img, &board, "rendered").unwrap();
        assert_eq!(view.image_px.len(), 24);
        let s = 127.0 / 25.4;
        for (px, mm) in view.image_px.iter().zip(&view.board_mm) {
            // Pixel centres at integers: the page point (x mm) is at pixel x·s − 0.5.
            let ex = (layout.board_origin_mm[0] + mm.x) * s - 0.5;
            let ey = (layout.board_origin_mm[1] + mm.y) * s - 0.5;
            assert!(
                (px[0] - ex).hypot(px[1] - ey) < 0.3,
                "{px:?} vs ({ex}, {ey}) for {mm:?}"
            );
        }
    }

    #[test]
    fn a_blank_image_or_the_wrong_board_is_a_clear_error() {
        let blank = GrayImage::from_pixel(200, 200, image::Luma([128]));
        let board = Board::chessboard(7, 4, 20.0).unwrap();
        let e = detect(&blank, &board, "blank.png").unwrap_err().to_string();
        assert!(
            e.contains("blank.png") && e.contains("no chessboard"),
            "{e}"
        );
        let img = render(&board, [100.0, 100.0], [30.0, 0.0], [0.0, 30.0]);
        let wrong = Board::chessboard(9, 6, 20.0).unwrap();
        let e = detect(&img, &wrong, "img").unwrap_err().to_string();
        assert!(e.contains("not fully in view"), "{e}");
    }
}
