//! ArUco markers in a grey image. Written here because the detector crate (`calib-targets`)
//! looks for markers only inside a chessboard grid it has found first, and on real photos (the
//! OpenCV tutorial's ChArUco picture) it finds no grid; its dictionaries (OpenCV's codes) and
//! code matcher are used as they are.
//!
//! The steps are the classical ones (Garrido-Jurado et al. 2014, as OpenCV's detector):
//! 1. adaptive thresholds at several window sizes (dark = below the local mean less a constant),
//!    so markers of any size and under uneven light have a window that separates them; one
//!    summed-area table and one pass give every window's mask;
//! 2. every dark 4-connected region not touching the image border, of a plausible size,
//!    labelled by runs of pixels (union–find);
//! 3. its convex hull simplified (Douglas–Peucker, 3 % of the perimeter) to a quadrilateral;
//!    the same outline found at several windows is one candidate, tried largest first;
//! 4. the cells sampled through the quadrilateral's homography (perspective-corrected, cell
//!    margins ignored), split by Otsu's threshold; the border must be black. A quad whose cell
//!    centres are already too even is not sampled further;
//! 5. the inner bits matched against the dictionary in four rotations within the dictionary's
//!    correction distance (60 % of it, OpenCV's `errorCorrectionRate`).
//!
//! Corners are in OpenCV's order (the marker's own top-left, then clockwise) and convention
//! (pixel centres at integers).

use image::GrayImage;
use rayon::prelude::*;

use calib_targets::aruco::{Dictionary, Matcher};

/// A decoded marker.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    pub id: u32,
    /// Image corners: the marker's top-left, top-right, bottom-right, bottom-left (px).
    pub corners: [[f64; 2]; 4],
    /// Bits corrected to match the dictionary.
    pub hamming: u8,
}

/// Detector settings (OpenCV's defaults where it has one).
#[derive(Debug, Clone)]
pub struct ArucoParams {
    /// Adaptive-threshold windows (px, odd) and the constant below the local mean.
    pub windows: Vec<u32>,
    pub constant: f64,
    /// Marker perimeter bounds as a fraction of the image's larger side.
    pub min_perimeter_rate: f64,
    pub max_perimeter_rate: f64,
    /// Douglas–Peucker tolerance as a fraction of the outline's perimeter.
    pub approx_rate: f64,
    /// Share of a cell's side left out at each edge when it is sampled.
    pub cell_margin: f64,
    /// Border cells that may be white, as a fraction of the marker's bit count.
    pub border_error_rate: f64,
    /// Fraction of the dictionary's correction distance used.
    pub error_correction_rate: f64,
}

impl Default for ArucoParams {
    fn default() -> Self {
        ArucoParams {
            windows: vec![3, 13, 23],
            constant: 7.0,
            min_perimeter_rate: 0.03,
            max_perimeter_rate: 4.0,
            approx_rate: 0.03,
            cell_margin: 0.13,
            border_error_rate: 0.35,
            error_correction_rate: 0.6,
        }
    }
}

/// Every marker of `dict` in `img`. A marker id decoded at two places that are not the same
/// marker is ambiguous and left out, as is any quad that decodes to nothing.
pub fn detect_markers(img: &GrayImage, dict: Dictionary, p: &ArucoParams) -> Vec<Marker> {
    let (w, h) = img.dimensions();
    if w < 8 || h < 8 || p.windows.is_empty() {
        return Vec::new();
    }
    let side = w.max(h) as f64;
    let (min_perim, max_perim) = (p.min_perimeter_rate * side, p.max_perimeter_rate * side);
    let max_hamming = (dict.max_correction_bits() as f64 * p.error_correction_rate).floor() as u8;
    let matcher = Matcher::new(dict, max_hamming);
    // every window's threshold in one pass (a bit each, 8 at most), then the quads of each
    // window; windows are odd and at most 2047 px (so a window's sum fits 32 bits)
    let windows: Vec<u32> = p
        .windows
        .iter()
        .take(8)
        .map(|&win| win.clamp(3, 2047) | 1)
        .collect();
    let dark = thresholds(img, &windows, p.constant);
    let quads: Vec<Quad> = (0..windows.len())
        .into_par_iter()
        .map(|k| {
            regions(&dark, 1 << k, w, h, min_perim)
                .iter()
                .filter_map(|region| quad_of(region, p.approx_rate, min_perim, max_perim))
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .concat();
    // the same outline found at several windows is decoded once, its largest quad first (as
    // OpenCV groups too-close candidates)
    let found: Vec<Marker> = group_close(quads)
        .par_iter()
        .filter_map(|group| {
            group
                .iter()
                .find_map(|quad| decode(img, quad, dict, &matcher, p))
        })
        .collect();
    merge(found)
}

/// A quadrilateral's corners (px).
type Quad = [[f64; 2]; 4];

/// Quads grouped by place: each group's quads have corners within 1 px + 5 % of the side of
/// its first (largest) quad's, in the same cyclic order.
fn group_close(quads: Vec<Quad>) -> Vec<Vec<Quad>> {
    let mut quads: Vec<(f64, Quad)> = quads.into_iter().map(|q| (perimeter(&q), q)).collect();
    quads.sort_by(|a, b| b.0.total_cmp(&a.0));
    let centre = |q: &Quad| {
        [
            (q[0][0] + q[1][0] + q[2][0] + q[3][0]) / 4.0,
            (q[0][1] + q[1][1] + q[2][1] + q[3][1]) / 4.0,
        ]
    };
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    // each group with its first quad's squared tolerance and centre
    let mut groups: Vec<(f64, [f64; 2], Vec<Quad>)> = Vec::new();
    for (perim, q) in quads {
        let c = centre(&q);
        // corners each within tol put the centres within tol too
        let close = |(t2, rc, g): &&mut (f64, [f64; 2], Vec<Quad>)| {
            let r = &g[0];
            d2(*rc, c) < *t2
                && (0..4).any(|shift| (0..4).all(|i| d2(r[i], q[(i + shift) % 4]) < *t2))
        };
        match groups.iter_mut().find(close) {
            Some(g) => g.2.push(q),
            None => groups.push(((1.0 + 0.05 * perim / 4.0).powi(2), c, vec![q])),
        }
    }
    groups.into_iter().map(|g| g.2).collect()
}

/// Dark pixels for each window `windows[k]` as bit `k`: below the mean of the window around
/// them (clipped at the image's edges) less `c`. One summed-area table serves every window; it
/// is kept modulo 2³² (wrapping), which leaves every window's sum exact while a window holds
/// fewer than 2³²/255 pixels.
fn thresholds(img: &GrayImage, windows: &[u32], c: f64) -> Vec<u8> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw();
    let stride = w + 1;
    let mut sums = vec![0u32; stride * (h + 1)];
    for y in 0..h {
        let mut row = 0u32;
        for x in 0..w {
            row = row.wrapping_add(raw[y * w + x] as u32);
            sums[(y + 1) * stride + x + 1] = sums[y * stride + x + 1].wrapping_add(row);
        }
    }
    let mut out = vec![0u8; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, dst)| {
        let src = &raw[y * w..(y + 1) * w];
        for (k, &win) in windows.iter().enumerate() {
            let r = (win / 2) as usize;
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            let (top, bot) = (
                &sums[y0 * stride..][..stride],
                &sums[y1 * stride..][..stride],
            );
            let sum = |x0: usize, x1: usize| {
                bot[x1]
                    .wrapping_sub(bot[x0])
                    .wrapping_sub(top[x1])
                    .wrapping_add(top[x0]) as i32
            };
            // v < sum/n − c  ⇔  sum − v·n > c·n  ⇔  sum − v·n > ⌊c·n⌋ (integers on the left)
            let dark = |x: usize, x0: usize, x1: usize| {
                let n = ((x1 - x0) * (y1 - y0)) as i32;
                sum(x0, x1) - src[x] as i32 * n > (c * n as f64).floor() as i32
            };
            let inner = (r.min(w), w.saturating_sub(r).max(r.min(w)));
            for x in (0..inner.0).chain(inner.1..w) {
                dst[x] |= (dark(x, x.saturating_sub(r), (x + r + 1).min(w)) as u8) << k;
            }
            // away from the side edges the window is whole: one count and one bound, and
            // the window's sums are slices that step with x
            let n = ((2 * r + 1) * (y1 - y0)) as i32;
            let bound = (c * n as f64).floor() as i32;
            let span = inner.1 - inner.0;
            if span == 0 {
                continue;
            }
            let (tl, tr) = (&top[..span], &top[2 * r + 1..][..span]);
            let (bl, br) = (&bot[..span], &bot[2 * r + 1..][..span]);
            for (i, d) in dst[inner.0..inner.1].iter_mut().enumerate() {
                let s = br[i]
                    .wrapping_sub(bl[i])
                    .wrapping_sub(tr[i])
                    .wrapping_add(tl[i]) as i32;
                *d |= ((s - src[inner.0 + i] as i32 * n > bound) as u8) << k;
            }
        }
    });
    out
}

/// A dark region's outline as the leftmost and rightmost pixel of each of its rows.
struct Region {
    rows: Vec<(u32, u32, u32)>,
}

/// A run of dark pixels in a row, `x0..=x1`.
#[derive(Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// The runs of pixels with `bit` set in `row`, eight pixels at a time (a byte per pixel
/// gathered into a bit per pixel) so that stretches without a transition are skipped.
fn row_runs(row: &[u8], bit: u8, y: u32, runs: &mut Vec<Run>) {
    let k = bit.trailing_zeros();
    let mut open: Option<u32> = None;
    let mut at = |x: u32, set: bool, open: &mut Option<u32>| match (*open, set) {
        (None, true) => *open = Some(x),
        (Some(x0), false) => {
            runs.push(Run { y, x0, x1: x - 1 });
            *open = None;
        }
        _ => {}
    };
    let chunks = row.chunks_exact(8);
    let tail = chunks.remainder();
    for (c, bytes) in chunks.enumerate() {
        let v = u64::from_le_bytes(std::array::from_fn(|i| bytes[i]));
        // pixel i's bit to bit i of the top byte (no two products meet, so nothing carries)
        let m =
            (((v >> k) & 0x0101_0101_0101_0101).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8;
        // bit i set where pixel i differs from the one before it
        let mut flips = m ^ ((m << 1) | open.is_some() as u8);
        while flips != 0 {
            let i = flips.trailing_zeros();
            at(8 * c as u32 + i, m >> i & 1 != 0, &mut open);
            flips &= flips - 1;
        }
    }
    let base = row.len() - tail.len();
    for (i, &b) in tail.iter().enumerate() {
        at((base + i) as u32, b & bit != 0, &mut open);
    }
    if let Some(x0) = open {
        runs.push(Run {
            y,
            x0,
            x1: row.len() as u32 - 1,
        });
    }
}

/// The 4-connected regions of the pixels with `bit` set that keep clear of the image border
/// (3 px), of 16 pixels or more and a box whose perimeter reaches `min_perim`, in the raster
/// order of their first pixel. Labelled by runs:
/// a run joins every run of the row above that shares a column (union–find).
fn regions(dark: &[u8], bit: u8, w: u32, h: u32, min_perim: f64) -> Vec<Region> {
    let wu = w as usize;
    let mut runs: Vec<Run> = Vec::new();
    // the first run of each row, so the row above's runs are a slice
    let mut row_start = Vec::with_capacity(h as usize + 1);
    for (y, row) in dark.chunks_exact(wu).enumerate() {
        row_start.push(runs.len());
        row_runs(row, bit, y as u32, &mut runs);
    }
    row_start.push(runs.len());
    let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    for y in 1..h as usize {
        let (above, here) = (
            row_start[y - 1]..row_start[y],
            row_start[y]..row_start[y + 1],
        );
        let mut a = above.start;
        for i in here {
            let r = runs[i];
            while a < above.end && runs[a].x1 < r.x0 {
                a += 1;
            }
            let mut j = a;
            while j < above.end && runs[j].x0 <= r.x1 {
                let (ra, rb) = (root(&mut parent, j as u32), root(&mut parent, i as u32));
                // the earlier run is the root, so a region's root is its first run
                if ra != rb {
                    let (lo, hi) = (ra.min(rb), ra.max(rb));
                    parent[hi as usize] = lo;
                }
                j += 1;
            }
        }
    }
    // each region's size, box and border contact at its root; runs are in raster order, so a
    // region's root comes before its other runs
    #[derive(Clone, Copy)]
    struct Stats {
        count: usize,
        touches: bool,
        x0: u32,
        x1: u32,
        y1: u32,
    }
    let mut stats = vec![
        Stats {
            count: 0,
            touches: false,
            x0: u32::MAX,
            x1: 0,
            y1: 0,
        };
        runs.len()
    ];
    for i in 0..runs.len() {
        let r = runs[i];
        let top = root(&mut parent, i as u32) as usize;
        parent[i] = top as u32;
        let s = &mut stats[top];
        s.count += (r.x1 - r.x0 + 1) as usize;
        s.touches |= r.x0 < 3 || r.y < 3 || r.x1 + 3 >= w || r.y + 3 >= h;
        s.x0 = s.x0.min(r.x0);
        s.x1 = s.x1.max(r.x1);
        s.y1 = s.y1.max(r.y);
    }
    // a hull's perimeter is at most its box's: a region whose box is too small has no quad
    let kept = |i: usize| {
        let s = &stats[i];
        parent[i] as usize == i
            && !s.touches
            && s.count >= 16
            && 2.0 * ((s.x1 - s.x0) as f64 + (s.y1 - runs[i].y) as f64) >= min_perim
    };
    let mut slot = vec![u32::MAX; runs.len()];
    let mut out: Vec<Region> = Vec::new();
    for i in 0..runs.len() {
        if kept(i) {
            slot[i] = out.len() as u32;
            let rows = (runs[i].y..=stats[i].y1)
                .map(|y| (y, u32::MAX, 0))
                .collect();
            out.push(Region { rows });
        }
    }
    for (i, r) in runs.iter().enumerate() {
        let k = slot[parent[i] as usize];
        if k != u32::MAX {
            let region = &mut out[k as usize];
            let row = (r.y - region.rows[0].0) as usize;
            let e = &mut region.rows[row];
            e.1 = e.1.min(r.x0);
            e.2 = e.2.max(r.x1);
        }
    }
    out
}

/// The quadrilateral of a region (its hull simplified), clockwise in the image (y down), or
/// `None` when it is not one or its perimeter is out of bounds.
fn quad_of(r: &Region, approx_rate: f64, min_perim: f64, max_perim: f64) -> Option<[[f64; 2]; 4]> {
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(2 * r.rows.len());
    for &(y, x0, x1) in &r.rows {
        pts.push([x0 as f64, y as f64]);
        if x1 != x0 {
            pts.push([x1 as f64, y as f64]);
        }
    }
    let hull = convex_hull(pts);
    if hull.len() < 4 {
        return None;
    }
    let perim = perimeter(&hull);
    if perim < min_perim || perim > max_perim {
        return None;
    }
    let poly = simplify_closed(&hull, approx_rate * perim);
    if poly.len() != 4 {
        return None;
    }
    let mut q = [poly[0], poly[1], poly[2], poly[3]];
    // the shortest side must not be tiny against the perimeter (OpenCV's minCornerDistanceRate)
    let side = (0..4)
        .map(|i| dist(q[i], q[(i + 1) % 4]))
        .fold(f64::INFINITY, f64::min);
    if side < 0.05 * perim {
        return None;
    }
    if signed_area(&q) < 0.0 {
        q.reverse();
    }
    Some(q)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn perimeter(poly: &[[f64; 2]]) -> f64 {
    (0..poly.len())
        .map(|i| dist(poly[i], poly[(i + 1) % poly.len()]))
        .sum()
}

/// Twice the signed area; positive when the polygon turns clockwise in an image (y down).
fn signed_area(poly: &[[f64; 2]]) -> f64 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// Andrew's monotone chain.
fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Douglas–Peucker on a closed polygon, anchored at its two farthest vertices.
fn simplify_closed(poly: &[[f64; 2]], eps: f64) -> Vec<[f64; 2]> {
    let n = poly.len();
    let (mut a, mut b, mut best) = (0, 0, -1.0);
    for i in 0..n {
        for j in i + 1..n {
            let d = (poly[i][0] - poly[j][0]).powi(2) + (poly[i][1] - poly[j][1]).powi(2);
            if d > best {
                (a, b, best) = (i, j, d);
            }
        }
    }
    let chain = |from: usize, to: usize| -> Vec<[f64; 2]> {
        let mut c = Vec::new();
        let mut i = from;
        loop {
            c.push(poly[i]);
            if i == to {
                break;
            }
            i = (i + 1) % n;
        }
        c
    };
    let mut out = Vec::new();
    for (from, to) in [(a, b), (b, a)] {
        let c = chain(from, to);
        let mut keep = vec![false; c.len()];
        keep[0] = true;
        dp(&c, 0, c.len() - 1, eps, &mut keep);
        // the chain's last vertex is the next chain's first
        out.extend(
            c.iter()
                .zip(&keep)
                .take(c.len() - 1)
                .filter(|(_, &k)| k)
                .map(|(p, _)| *p),
        );
    }
    out
}

fn dp(c: &[[f64; 2]], i: usize, j: usize, eps: f64, keep: &mut [bool]) {
    if j <= i + 1 {
        return;
    }
    let (a, b) = (c[i], c[j]);
    let len = dist(a, b).max(1e-12);
    let (mut far, mut dmax) = (i, -1.0);
    for (k, p) in c.iter().enumerate().take(j).skip(i + 1) {
        let d = ((b[0] - a[0]) * (a[1] - p[1]) - (a[0] - p[0]) * (b[1] - a[1])).abs() / len;
        if d > dmax {
            (far, dmax) = (k, d);
        }
    }
    if dmax > eps {
        keep[far] = true;
        dp(c, i, far, eps, keep);
        dp(c, far, j, eps, keep);
    }
}

/// Bilinear sample at `(x, y)` (pixel centres at integers), clamped to the image.
fn sample(raw: &[u8], w: usize, h: usize, x: f64, y: f64) -> f64 {
    // clamped into the last full 2×2 cell; its far pixels weigh nothing at the image's edge
    let (x, y) = (x.clamp(0.0, (w - 1) as f64), y.clamp(0.0, (h - 1) as f64));
    let (x0, y0) = ((x as usize).min(w - 2), (y as usize).min(h - 2));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let i = y0 * w + x0;
    let (a, b, c, d) = (raw[i], raw[i + 1], raw[i + w], raw[i + w + 1]);
    let top = a as f64 + (b as f64 - a as f64) * fx;
    let bottom = c as f64 + (d as f64 - c as f64) * fx;
    top + (bottom - top) * fy
}

/// Otsu's threshold of values in 0..=255.
fn otsu(values: &[f64]) -> f64 {
    let mut hist = [0usize; 256];
    for &v in values {
        // rounded half up (the samples are not negative)
        hist[(v.clamp(0.0, 255.0) + 0.5) as usize] += 1;
    }
    let total = values.len() as f64;
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut w0, mut sum0, mut best, mut at) = (0.0, 0.0, -1.0, 0.0);
    for (i, &c) in hist.iter().enumerate() {
        w0 += c as f64;
        sum0 += i as f64 * c as f64;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            (best, at) = (between, i as f64 + 0.5);
        }
    }
    at
}

/// The homography taking the square `(0, 0), (s, 0), (s, s), (0, s)` onto `quad`'s corners in
/// that order, in closed form (Heckbert 1989, §2.2.3); `None` when corners 1, 2 and 3 are in
/// line (no projective map exists).
fn square_to_quad(quad: &[[f64; 2]; 4], s: f64) -> Option<nalgebra::Matrix3<f64>> {
    let [[x0, y0], [x1, y1], [x2, y2], [x3, y3]] = *quad;
    let (dx1, dx2, dx3) = (x1 - x2, x3 - x2, x0 - x1 + x2 - x3);
    let (dy1, dy2, dy3) = (y1 - y2, y3 - y2, y0 - y1 + y2 - y3);
    let det = dx1 * dy2 - dx2 * dy1;
    if det.abs() < 1e-9 * (dx1.abs() + dx2.abs() + dy1.abs() + dy2.abs()).powi(2) {
        return None;
    }
    let g = (dx3 * dy2 - dx2 * dy3) / det;
    let h = (dx1 * dy3 - dx3 * dy1) / det;
    let unit = nalgebra::Matrix3::new(
        x1 - x0 + g * x1,
        x3 - x0 + h * x3,
        x0,
        y1 - y0 + g * y1,
        y3 - y0 + h * y3,
        y0,
        g,
        h,
        1.0,
    );
    Some(unit * nalgebra::Matrix3::new(1.0 / s, 0.0, 0.0, 0.0, 1.0 / s, 0.0, 0.0, 0.0, 1.0))
}

/// The least standard deviation of a marker's samples (grey levels; OpenCV's
/// `minOtsuStdDev`).
const MIN_SPREAD: f64 = 5.0;

/// Standard deviation.
fn spread(values: &[f64]) -> f64 {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt()
}

/// The marker a quad holds, if any.
fn decode(
    img: &GrayImage,
    quad: &[[f64; 2]; 4],
    dict: Dictionary,
    matcher: &Matcher,
    p: &ArucoParams,
) -> Option<Marker> {
    let n = dict.marker_size();
    let cells = n + 2;
    let h = square_to_quad(quad, cells as f64)?;
    // 4×4 samples inside each cell, its margins left out
    const SUB: usize = 4;
    let m = p.cell_margin;
    let (raw, w, ht) = (img.as_raw(), img.width() as usize, img.height() as usize);
    let offset = |i: usize| m + (1.0 - 2.0 * m) * (i as f64 + 0.5) / SUB as f64;
    let at: Vec<f64> = (0..cells * SUB)
        .map(|k| (k / SUB) as f64 + offset(k % SUB))
        .collect();
    // the cell centres first: their spread is a marker's at least (samples nearer the cells'
    // edges are blurred toward the mean), so a quad whose centres fail the spread test below
    // holds no marker and is not sampled further
    let centres: Vec<f64> = (0..cells * cells)
        .map(|i| {
            let q =
                h * nalgebra::Vector3::new((i % cells) as f64 + 0.5, (i / cells) as f64 + 0.5, 1.0);
            sample(raw, w, ht, q.x / q.z, q.y / q.z)
        })
        .collect();
    if spread(&centres) < MIN_SPREAD {
        return None;
    }
    // a row of samples at fixed v is a line in the homogeneous image plane: step along it
    let mut values = vec![0.0; cells * cells * SUB * SUB];
    let step = h.column(0).into_owned();
    for (j, &v) in at.iter().enumerate() {
        let (cy, sy) = (j / SUB, j % SUB);
        let row = h * nalgebra::Vector3::new(0.0, v, 1.0);
        for (k, &u) in at.iter().enumerate() {
            let (cx, sx) = (k / SUB, k % SUB);
            let q = row + step * u;
            let inv = 1.0 / q.z;
            values[(cy * cells + cx) * SUB * SUB + sy * SUB + sx] =
                sample(raw, w, ht, q.x * inv, q.y * inv);
        }
    }
    if spread(&values) < MIN_SPREAD {
        return None;
    }
    let t = otsu(&values);
    let black = |cx: usize, cy: usize| {
        let base = (cy * cells + cx) * SUB * SUB;
        let dark = values[base..base + SUB * SUB]
            .iter()
            .filter(|&&v| v < t)
            .count();
        2 * dark > SUB * SUB
    };
    let edge = |i: usize| i == 0 || i == cells - 1;
    let border_white = (0..cells * cells)
        .map(|i| (i % cells, i / cells))
        .filter(|&(x, y)| (edge(x) || edge(y)) && !black(x, y))
        .count();
    if border_white as f64 > (n * n) as f64 * p.border_error_rate {
        return None;
    }
    let mut code = 0u64;
    for y in 0..n {
        for x in 0..n {
            if black(x + 1, y + 1) {
                code |= 1 << (y * n + x);
            }
        }
    }
    let hit = matcher.match_code(code)?;
    let r = hit.rotation as usize;
    Some(Marker {
        id: hit.id,
        corners: std::array::from_fn(|k| quad[(k + r) % 4]),
        hamming: hit.hamming,
    })
}

/// One marker per place (the same marker found at several windows merged: the fewest corrected
/// bits, then the largest); an id found at two places is dropped.
fn merge(mut found: Vec<Marker>) -> Vec<Marker> {
    let centre = |m: &Marker| {
        let c = m
            .corners
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [c[0] / 4.0, c[1] / 4.0]
    };
    let size = |m: &Marker| perimeter(&m.corners) / 4.0;
    found.sort_by(|a, b| {
        a.id.cmp(&b.id)
            .then(a.hamming.cmp(&b.hamming))
            .then(size(b).total_cmp(&size(a)))
    });
    let mut out: Vec<Marker> = Vec::new();
    let mut ambiguous = std::collections::HashSet::new();
    for m in found {
        match out.iter().find(|o| o.id == m.id) {
            None => out.push(m),
            Some(o) if dist(centre(o), centre(&m)) < 0.5 * size(o) => {}
            Some(_) => {
                ambiguous.insert(m.id);
            }
        }
    }
    out.retain(|m| !ambiguous.contains(&m.id));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_and_simplification_find_a_quad() {
        let r = Region {
            rows: (10..40)
                .map(|y| (y, 10 + (y - 10) / 10, 50 - (y - 10) / 15))
                .collect(),
        };
        let q = quad_of(&r, 0.03, 10.0, 1000.0).unwrap();
        assert!(signed_area(&q) > 0.0);
        let corners = [[10.0, 10.0], [50.0, 10.0], [49.0, 39.0], [12.0, 39.0]];
        for c in corners {
            assert!(q.iter().any(|p| dist(*p, c) < 1.5), "{c:?} not in {q:?}");
        }
    }

    #[test]
    fn square_to_quad_is_the_fitted_homography() {
        let quad = [[102.3, 40.1], [181.0, 52.7], [170.2, 139.9], [95.5, 121.4]];
        let s = 8.0;
        let h = square_to_quad(&quad, s).unwrap();
        let fit =
            crate::calib::intrinsics::homography(&[[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]], &quad)
                .unwrap();
        for (u, v) in [
            (0.0, 0.0),
            (s, 0.0),
            (s, s),
            (0.0, s),
            (2.5, 5.5),
            (7.0, 1.0),
        ] {
            let (a, b) = (
                h * nalgebra::Vector3::new(u, v, 1.0),
                fit * nalgebra::Vector3::new(u, v, 1.0),
            );
            let (a, b) = ([a.x / a.z, a.y / a.z], [b.x / b.z, b.y / b.z]);
            assert!(dist(a, b) < 1e-9, "{a:?} {b:?}");
        }
        assert!(square_to_quad(&[[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [4.0, 4.0]], s).is_none());
    }

    #[test]
    fn otsu_splits_two_levels() {
        let v: Vec<f64> = (0..100)
            .map(|i| if i < 40 { 30.0 } else { 200.0 })
            .collect();
        let t = otsu(&v);
        assert!(t > 30.0 && t < 200.0, "{t}");
    }
}
