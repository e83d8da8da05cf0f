//! ArUco markers in a grey image. Written here because the detector crate (`calib-targets`)
//! looks for markers only inside a chessboard grid it has found first, and on real photos (the
//! OpenCV tutorial's ChArUco picture) it finds no grid; its dictionaries (OpenCV's codes) and
//! code matcher are used as they are.
//!
//! The steps are the classical ones (Garrido-Jurado et al. 2014, as OpenCV's detector):
//! 1. adaptive thresholds at several window sizes (dark = below the local mean less a constant),
//!    so markers of any size and under uneven light have a window that separates them;
//! 2. every dark 4-connected region not touching the image border, of a plausible size;
//! 3. its convex hull simplified (Douglas–Peucker, 3 % of the perimeter) to a quadrilateral;
//! 4. the cells sampled through the quadrilateral's homography (perspective-corrected, cell
//!    margins ignored), split by Otsu's threshold; the border must be black;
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
    if w < 8 || h < 8 {
        return Vec::new();
    }
    let integral = Integral::new(img);
    let side = w.max(h) as f64;
    let (min_perim, max_perim) = (p.min_perimeter_rate * side, p.max_perimeter_rate * side);
    let max_hamming = (dict.max_correction_bits() as f64 * p.error_correction_rate).floor() as u8;
    let matcher = Matcher::new(dict, max_hamming);
    // the thresholds are independent: one per thread, merged in the windows' order
    let found: Vec<Vec<Marker>> = p
        .windows
        .par_iter()
        .map(|&win| {
            let dark = threshold(img, &integral, win.max(3) | 1, p.constant);
            regions(&dark, w, h)
                .iter()
                .filter_map(|region| {
                    let quad = quad_of(region, p.approx_rate, min_perim, max_perim)?;
                    decode(img, &quad, dict, &matcher, p)
                })
                .collect()
        })
        .collect();
    merge(found.into_iter().flatten().collect())
}

/// A summed-area table for window means.
struct Integral {
    w: usize,
    sums: Vec<u64>,
}

impl Integral {
    fn new(img: &GrayImage) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut sums = vec![0u64; (w + 1) * (h + 1)];
        let raw = img.as_raw();
        for y in 0..h {
            let mut row = 0u64;
            for x in 0..w {
                row += raw[y * w + x] as u64;
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + row;
            }
        }
        Integral { w, sums }
    }

    /// Sum over `x0..x1`, `y0..y1`.
    fn sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u64 {
        let s = |x: usize, y: usize| self.sums[y * (self.w + 1) + x];
        s(x1, y1) + s(x0, y0) - s(x1, y0) - s(x0, y1)
    }
}

/// Dark pixels: below the mean of the `win`-wide window around them (clipped at the image's
/// edges) less `c`.
fn threshold(img: &GrayImage, integral: &Integral, win: u32, c: f64) -> Vec<bool> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let r = (win / 2) as usize;
    let raw = img.as_raw();
    let mut out = vec![false; w * h];
    for y in 0..h {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for x in 0..w {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            // v < sum/n − c, multiplied out (no division a pixel)
            let n = ((x1 - x0) * (y1 - y0)) as f64;
            out[y * w + x] = (raw[y * w + x] as f64 + c) * n < integral.sum(x0, y0, x1, y1) as f64;
        }
    }
    out
}

/// A dark region's outline as the leftmost and rightmost pixel of each of its rows.
struct Region {
    rows: Vec<(u32, u32, u32)>,
}

/// The dark 4-connected regions that keep clear of the image border (3 px).
fn regions(dark: &[bool], w: u32, h: u32) -> Vec<Region> {
    let (wu, hu) = (w as usize, h as usize);
    let mut seen = vec![false; dark.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    let mut extent: Vec<(u32, u32)> = Vec::new();
    for start in 0..dark.len() {
        if !dark[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut touches = false;
        let mut count = 0usize;
        extent.clear();
        // the scan meets a region first at its top row, so rows count down from there
        let y_top = start / wu;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % wu, i / wu);
            count += 1;
            touches |= x < 3 || y < 3 || x + 3 >= wu || y + 3 >= hu;
            let row = y - y_top;
            if extent.len() <= row {
                extent.resize(row + 1, (u32::MAX, 0));
            }
            let e = &mut extent[row];
            e.0 = e.0.min(x as u32);
            e.1 = e.1.max(x as u32);
            let mut push = |j: usize| {
                if dark[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                push(i - 1);
            }
            if x + 1 < wu {
                push(i + 1);
            }
            if y > 0 {
                push(i - wu);
            }
            if y + 1 < hu {
                push(i + wu);
            }
        }
        if touches || count < 16 {
            continue;
        }
        let rows = extent
            .iter()
            .enumerate()
            .map(|(r, e)| ((y_top + r) as u32, e.0, e.1))
            .collect();
        out.push(Region { rows });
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
            let d = dist(poly[i], poly[j]);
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
fn sample(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let (x, y) = (x.clamp(0.0, w - 1.0), y.clamp(0.0, h - 1.0));
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as u32, y0 as u32);
    let (x1, y1) = (
        (x0 + 1).min(img.width() - 1),
        (y0 + 1).min(img.height() - 1),
    );
    let g = |x: u32, y: u32| img.get_pixel(x, y).0[0] as f64;
    (g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx) * (1.0 - fy)
        + (g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx) * fy
}

/// Otsu's threshold of values in 0..=255.
fn otsu(values: &[f64]) -> f64 {
    let mut hist = [0usize; 256];
    for &v in values {
        hist[v.round().clamp(0.0, 255.0) as usize] += 1;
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
    let s = cells as f64;
    let unit = [[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]];
    let h = super::intrinsics::homography(&unit, quad).ok()?;
    // 4×4 samples inside each cell, its margins left out
    const SUB: usize = 4;
    let m = p.cell_margin;
    let mut values = Vec::with_capacity(cells * cells * SUB * SUB);
    for cy in 0..cells {
        for cx in 0..cells {
            for sy in 0..SUB {
                for sx in 0..SUB {
                    let u = cx as f64 + m + (1.0 - 2.0 * m) * (sx as f64 + 0.5) / SUB as f64;
                    let v = cy as f64 + m + (1.0 - 2.0 * m) * (sy as f64 + 0.5) / SUB as f64;
                    let q = h * nalgebra::Vector3::new(u, v, 1.0);
                    values.push(sample(img, q.x / q.z, q.y / q.z));
                }
            }
        }
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt();
    if sd < 5.0 {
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
    fn otsu_splits_two_levels() {
        let v: Vec<f64> = (0..100)
            .map(|i| if i < 40 { 30.0 } else { 200.0 })
            .collect();
        let t = otsu(&v);
        assert!(t > 30.0 && t < 200.0, "{t}");
    }
}
