//! Camera intrinsics from board views (Zhang 2000): a homography per view, the closed-form
//! image of the absolute conic, board poses from K, then Levenberg–Marquardt over K, the
//! distortion k1 k2 p1 p2 k3 and every board pose; images whose error stands out are dropped
//! with the reason and the bundle is solved again.

use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector, Vector3 as V3};
use serde::Serialize;

use super::detect::BoardView;
use super::lm::{self, LmReport, Problem};
use super::projection::{self, IntrinsicVector};
use crate::camera::Intrinsics;
use crate::geometry::rotation::nearest_rotation;
use crate::geometry::{Iso3, Point3};
use crate::{Error, Result};

/// Which parameters the bundle estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsOptions {
    /// Keep fy / fx at its initial value (OpenCV's `CALIB_FIX_ASPECT_RATIO`).
    pub fix_aspect_ratio: bool,
    /// Estimate k3 (off for narrow lenses, where it only fits noise).
    pub k3: bool,
    /// Estimate the tangential terms p1, p2.
    pub tangential: bool,
    /// An image whose RMS exceeds this multiple of the median image RMS (and 1 px) is dropped.
    pub outlier_factor: f64,
}

impl Default for IntrinsicsOptions {
    fn default() -> Self {
        IntrinsicsOptions {
            fix_aspect_ratio: false,
            k3: true,
            tangential: true,
            outlier_factor: 4.0,
        }
    }
}

/// One image's part in the calibration.
#[derive(Debug, Clone, Serialize)]
pub struct ImageResult {
    pub image: String,
    pub corners: usize,
    /// RMS reprojection error (px) under the final model.
    pub rms_px: f64,
    pub used: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Board pose `T_cam_target` (mm), for images used.
    #[serde(skip)]
    pub cam_from_target: Option<Iso3>,
}

/// The calibration result with its quality figures.
#[derive(Debug, Clone, Serialize)]
pub struct IntrinsicsResult {
    #[serde(skip)]
    pub camera: Intrinsics,
    /// Overall RMS reprojection error of the images used (px).
    pub rms_px: f64,
    pub images: Vec<ImageResult>,
    /// Fraction of a 10×10 grid over the image that holds at least one corner.
    pub coverage: f64,
    pub warnings: Vec<String>,
    pub solver: LmReport,
    /// Covariance of `fx fy cx cy k1 k2 p1 p2 k3` from the bundle's normal equations, scaled by
    /// the residual variance (parameters held fixed have none); see [`crate::uncertainty`].
    #[serde(skip)]
    pub covariance: [[f64; 9]; 9],
}

/// A homography `H` with `pixel ~ H · (X, Y, 1)` from board points (z = 0) by the normalised
/// DLT.
pub fn homography(board: &[[f64; 2]], image: &[[f64; 2]]) -> Result<Matrix3<f64>> {
    if board.len() < 4 || board.len() != image.len() {
        return Err(Error::invalid("homography", "needs at least 4 point pairs"));
    }
    let norm = |pts: &[[f64; 2]]| {
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p[0]).sum::<f64>() / n,
            pts.iter().map(|p| p[1]).sum::<f64>() / n,
        );
        let d = pts
            .iter()
            .map(|p| (p[0] - mx).hypot(p[1] - my))
            .sum::<f64>()
            / n;
        let s = if d > 0.0 {
            std::f64::consts::SQRT_2 / d
        } else {
            1.0
        };
        Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
    };
    let (tb, ti) = (norm(board), norm(image));
    // AᵀA accumulated row pair by row pair: a fixed 9×9, whatever the number of points
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (b, i) in board.iter().zip(image) {
        let pb = tb * V3::new(b[0], b[1], 1.0);
        let pi = ti * V3::new(i[0], i[1], 1.0);
        let (x, y, u, v) = (pb.x, pb.y, pi.x, pi.y);
        let r1 = SVector::<f64, 9>::from([-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        let r2 = SVector::<f64, 9>::from([0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
    }
    let e = ata.symmetric_eigen();
    let smallest = e.eigenvalues.imin();
    let h = e.eigenvectors.column(smallest);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let ti_inv = ti
        .try_inverse()
        .ok_or_else(|| Error::invalid("homography", "degenerate image points"))?;
    let hm = ti_inv * hn * tb;
    if !hm.iter().all(|v| v.is_finite()) || hm[(2, 2)].abs() < 1e-300 {
        return Err(Error::invalid(
            "homography",
            "degenerate point configuration",
        ));
    }
    Ok(hm / hm[(2, 2)])
}

/// Zhang's closed form for K (zero skew) from three or more homographies; falls back to the
/// principal point at the image centre when the views leave the conic undetermined.
pub fn closed_form_k(hs: &[Matrix3<f64>], width: u32, height: u32) -> Result<Matrix3<f64>> {
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut rows: Vec<[f64; 6]> = Vec::new();
    for h in hs {
        // Scale each H so that its rows weigh alike.
        let h = h / h.column(0).norm().max(h.column(1).norm());
        rows.push(v(&h, 0, 1));
        let (a, b) = (v(&h, 0, 0), v(&h, 1, 1));
        rows.push(std::array::from_fn(|k| a[k] - b[k]));
    }
    rows.push([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
    let m = DMatrix::from_fn(rows.len(), 6, |r, c| rows[r][c]);
    let (_, vectors) = super::ascending_eigen(m.transpose() * &m);
    let b = vectors.column(0);
    let zhang = || -> Option<Matrix3<f64>> {
        let sign = if b[0] < 0.0 { -1.0 } else { 1.0 };
        let (b11, b12, b22, b13, b23, b33) = (
            sign * b[0],
            sign * b[1],
            sign * b[2],
            sign * b[3],
            sign * b[4],
            sign * b[5],
        );
        let den = b11 * b22 - b12 * b12;
        let v0 = (b12 * b13 - b11 * b23) / den;
        let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
        let alpha = (lambda / b11).sqrt();
        let beta = (lambda * b11 / den).sqrt();
        let u0 = -b13 * alpha * alpha / lambda;
        let k = Matrix3::new(alpha, 0.0, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
        let sane = k.iter().all(|x| x.is_finite())
            && alpha > 0.0
            && beta > 0.0
            && (0.0..width as f64).contains(&u0)
            && (0.0..height as f64).contains(&v0)
            && (alpha / beta - 1.0).abs() < 0.5;
        sane.then_some(k)
    };
    if hs.len() >= 3 {
        if let Some(k) = zhang() {
            return Ok(k);
        }
        tracing::debug!("Zhang's closed form is ill-posed on these views; assuming the principal point at the centre");
    }
    // Principal point at the centre, square pixels: each H gives two linear equations in 1/f².
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let t = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let (mut num, mut den) = (0.0, 0.0);
    for h in hs {
        let g = t * h;
        let (h1, h2) = (g.column(0), g.column(1));
        // h1ᵀ ω h2 = 0 and h1ᵀ ω h1 = h2ᵀ ω h2 with ω = diag(1/f², 1/f², 1).
        let eqs = [
            (h1[0] * h2[0] + h1[1] * h2[1], -h1[2] * h2[2]),
            (
                h1[0] * h1[0] + h1[1] * h1[1] - h2[0] * h2[0] - h2[1] * h2[1],
                -(h1[2] * h1[2] - h2[2] * h2[2]),
            ),
        ];
        for (a, b) in eqs {
            num += a * b;
            den += a * a;
        }
    }
    let w = num / den; // 1/f²
    if !(w.is_finite() && w > 0.0) {
        return Err(Error::invalid(
            "board views",
            "cannot estimate a focal length: the views are fronto-parallel or too few; tilt the board",
        ));
    }
    let f = 1.0 / w.sqrt();
    Ok(Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0))
}

/// The board pose `T_cam_target` from a homography and K.
pub fn pose_from_homography(h: &Matrix3<f64>, k: &Matrix3<f64>) -> Option<Iso3> {
    let m = k.try_inverse()? * h;
    let s = 1.0 / m.column(0).norm();
    let s = if m[(2, 2)] * s < 0.0 { -s } else { s };
    let (r1, r2, t) = (m.column(0) * s, m.column(1) * s, m.column(2) * s);
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let rot = nearest_rotation(&r);
    Some(Iso3::from_parts(
        nalgebra::Translation3::from(t),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// The bundle: shared intrinsics, one pose per view.
struct Bundle<'a> {
    views: Vec<&'a BoardView>,
    free: [bool; 9],
    aspect: Option<f64>,
}

#[derive(Clone)]
struct BundleState {
    k: IntrinsicVector,
    poses: Vec<Iso3>,
}

/// Applies the left-multiplied increment (ω, t) to a pose.
pub(crate) fn pose_plus(p: &Iso3, d: &[f64]) -> Iso3 {
    let rot = nalgebra::UnitQuaternion::from_scaled_axis(V3::new(d[0], d[1], d[2]));
    Iso3::from_parts(
        nalgebra::Translation3::from(p.translation.vector + V3::new(d[3], d[4], d[5])),
        rot * p.rotation,
    )
}

/// ∂p/∂(ω, t) for p = exp(ω) R X + t + δt at the increment's origin, with `rx = R X`.
pub(crate) fn d_pose(rx: &V3<f64>) -> SMatrix<f64, 3, 6> {
    SMatrix::<f64, 3, 6>::from_row_slice(&[
        0.0, rx.z, -rx.y, 1.0, 0.0, 0.0, -rx.z, 0.0, rx.x, 0.0, 1.0, 0.0, rx.y, -rx.x, 0.0, 0.0,
        0.0, 1.0,
    ])
}

impl Bundle<'_> {
    fn residuals(&self, s: &BundleState, view: usize) -> Option<Vec<f64>> {
        let v = self.views[view];
        let mut out = Vec::with_capacity(2 * v.board_mm.len());
        for (x, px) in v.board_mm.iter().zip(&v.image_px) {
            let p = s.poses[view] * x;
            let pr = projection::project(&s.k, &p)?;
            out.push(pr.pixel.x - px[0]);
            out.push(pr.pixel.y - px[1]);
        }
        Some(out)
    }
}

impl Bundle<'_> {
    /// The intrinsics' covariance at the solution `s` from `residuals` pixel residuals:
    /// `σ² [(JᵀJ)⁻¹]_K` with `σ²` the residual variance over the degrees of freedom. With the
    /// aspect ratio fixed, `fy` follows `fx`.
    fn covariance(&self, s: &BundleState, residuals: usize) -> [[f64; 9]; 9] {
        let (cost, mut jtj, _) = self.normal_equations(s);
        let mut fixed = self.free.map(|f| !f);
        if self.aspect.is_some() {
            fixed[1] = true;
        }
        for c in 0..9 {
            if fixed[c] {
                for k in 0..jtj.nrows() {
                    jtj[(c, k)] = 0.0;
                    jtj[(k, c)] = 0.0;
                }
                jtj[(c, c)] = 1.0;
            }
        }
        let n_free = jtj.nrows() - fixed.iter().filter(|f| **f).count();
        let sigma2 = cost / (residuals.saturating_sub(n_free)).max(1) as f64;
        let Some(inv) = jtj.try_inverse() else {
            return [[f64::NAN; 9]; 9];
        };
        let mut out: [[f64; 9]; 9] = std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                if fixed[i] || fixed[j] {
                    0.0
                } else {
                    sigma2 * inv[(i, j)]
                }
            })
        });
        if let Some(a) = self.aspect {
            let fx_row = out[0];
            out[1] = fx_row.map(|v| a * v);
            for row in out.iter_mut() {
                row[1] = a * row[0];
            }
        }
        out
    }
}

impl Problem for Bundle<'_> {
    type State = BundleState;

    fn dim(&self) -> usize {
        9 + 6 * self.views.len()
    }

    fn cost(&self, s: &BundleState) -> f64 {
        (0..self.views.len())
            .map(|i| match self.residuals(s, i) {
                Some(r) => r.iter().map(|x| x * x).sum(),
                None => f64::INFINITY,
            })
            .sum()
    }

    fn normal_equations(&self, s: &BundleState) -> (f64, DMatrix<f64>, DVector<f64>) {
        let n = self.dim();
        let mut jtj = DMatrix::zeros(n, n);
        let mut jtr = DVector::zeros(n);
        let mut cost = 0.0;
        for (vi, v) in self.views.iter().enumerate() {
            let pose = &s.poses[vi];
            let o = 9 + 6 * vi;
            for (x, px) in v.board_mm.iter().zip(&v.image_px) {
                let rx = pose.rotation * x.coords;
                let p = Point3::from(rx + pose.translation.vector);
                let Some(pr) = projection::project(&s.k, &p) else {
                    cost = f64::INFINITY;
                    continue;
                };
                let mut jk = pr.d_intrinsics;
                if let Some(a) = self.aspect {
                    let fy_col = jk.column(1).into_owned();
                    jk.column_mut(0).axpy(a, &fy_col, 1.0);
                }
                for c in 0..9 {
                    if !self.free[c] {
                        jk.column_mut(c).fill(0.0);
                    }
                }
                let jp = pr.d_point * d_pose(&rx);
                let r = [pr.pixel.x - px[0], pr.pixel.y - px[1]];
                cost += r[0] * r[0] + r[1] * r[1];
                // Row blocks: intrinsics (0..9) and this view's pose (o..o+6).
                let mut row = [0.0; 15];
                for d in 0..2 {
                    for c in 0..9 {
                        row[c] = jk[(d, c)];
                    }
                    for c in 0..6 {
                        row[9 + c] = jp[(d, c)];
                    }
                    let idx = |c: usize| if c < 9 { c } else { o + c - 9 };
                    for a in 0..15 {
                        if row[a] == 0.0 {
                            continue;
                        }
                        jtr[idx(a)] += row[a] * r[d];
                        for b in 0..15 {
                            jtj[(idx(a), idx(b))] += row[a] * row[b];
                        }
                    }
                }
            }
        }
        for c in 0..9 {
            if !self.free[c] {
                jtj[(c, c)] = 1.0;
            }
        }
        (cost, jtj, jtr)
    }

    fn plus(&self, s: &BundleState, d: &DVector<f64>) -> BundleState {
        let mut k = s.k;
        for c in 0..9 {
            if self.free[c] {
                k[c] += d[c];
            }
        }
        if let Some(a) = self.aspect {
            k[1] = a * k[0];
        }
        let poses = s
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| pose_plus(p, &d.as_slice()[9 + 6 * i..15 + 6 * i]))
            .collect();
        BundleState { k, poses }
    }
}

/// Calibrates from board views; `names` label the views in the report.
pub fn calibrate(
    views: &[BoardView],
    names: &[String],
    opts: &IntrinsicsOptions,
) -> Result<IntrinsicsResult> {
    if views.len() < 3 {
        return Err(Error::invalid(
            "board views",
            format!(
                "intrinsics need at least 3 images with the board, got {}",
                views.len()
            ),
        ));
    }
    let (width, height) = (views[0].width, views[0].height);
    if let Some((i, _)) = views
        .iter()
        .enumerate()
        .find(|(_, v)| (v.width, v.height) != (width, height))
    {
        return Err(Error::invalid(
            &names[i],
            format!(
                "image size {}×{} differs from the first image's {width}×{height}",
                views[i].width, views[i].height
            ),
        ));
    }
    let hs: Vec<Matrix3<f64>> = views
        .iter()
        .zip(names)
        .map(|(v, n)| {
            let b: Vec<[f64; 2]> = v.board_mm.iter().map(|p| [p.x, p.y]).collect();
            homography(&b, &v.image_px).map_err(|e| Error::invalid(n, e.to_string()))
        })
        .collect::<Result<_>>()?;
    let k0 = closed_form_k(&hs, width, height)?;
    let mut used: Vec<bool> = vec![true; views.len()];
    let mut reasons: Vec<Option<String>> = vec![None; views.len()];
    let k_init: IntrinsicVector = [
        k0[(0, 0)],
        k0[(1, 1)],
        k0[(0, 2)],
        k0[(1, 2)],
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ];
    let mut free = [true; 9];
    free[6] = opts.tangential;
    free[7] = opts.tangential;
    free[8] = opts.k3;
    let aspect = opts.fix_aspect_ratio.then_some(1.0);
    let mut k = k_init;
    if let Some(a) = aspect {
        k[1] = a * k[0];
    }
    loop {
        let idx: Vec<usize> = (0..views.len()).filter(|&i| used[i]).collect();
        let bundle = Bundle {
            views: idx.iter().map(|&i| &views[i]).collect(),
            free,
            aspect,
        };
        let kk = Matrix3::new(k[0], 0.0, k[2], 0.0, k[1], k[3], 0.0, 0.0, 1.0);
        let poses = idx
            .iter()
            .map(|&i| {
                pose_from_homography(&hs[i], &kk)
                    .ok_or_else(|| Error::invalid(&names[i], "degenerate board pose"))
            })
            .collect::<Result<Vec<_>>>()?;
        // Solve first without distortion's higher terms, then with all: distortion from a
        // pinhole start can run off otherwise.
        let mut stage = Bundle {
            free: [true, true, true, true, true, false, false, false, false],
            ..bundle
        };
        for (s, f) in stage.free.iter_mut().zip(free) {
            *s &= f;
        }
        let (s1, _) = lm::solve(&stage, BundleState { k, poses }, 50, 1e-10);
        let bundle = Bundle { free, ..stage };
        let (s, report) = lm::solve(&bundle, s1, 200, 1e-12);
        let rms: Vec<f64> = (0..idx.len())
            .map(|j| {
                let r = bundle.residuals(&s, j).unwrap_or_default();
                (r.iter().map(|x| x * x).sum::<f64>() / (r.len() / 2).max(1) as f64).sqrt()
            })
            .collect();
        let mut sorted = rms.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let limit = (opts.outlier_factor * median).max(1.0);
        let worst = rms
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(j, r)| (j, *r));
        if let Some((j, r)) = worst.filter(|(_, r)| *r > limit && idx.len() > 3) {
            let i = idx[j];
            used[i] = false;
            reasons[i] = Some(format!(
                "RMS {r:.2} px is over {:.1}× the median image's {median:.2} px: the corners or the image are off",
                opts.outlier_factor
            ));
            tracing::warn!(
                "{}: dropped from the calibration ({})",
                names[i],
                reasons[i].as_deref().unwrap_or("")
            );
            k = s.k;
            continue;
        }
        // Final per-image errors, also for the dropped images (their pose fitted with K fixed).
        let camera = projection::from_vector(&s.k, width, height);
        let kk = Matrix3::new(s.k[0], 0.0, s.k[2], 0.0, s.k[1], s.k[3], 0.0, 0.0, 1.0);
        let mut images = Vec::new();
        let mut pose_of = idx.iter().zip(&s.poses);
        for (i, v) in views.iter().enumerate() {
            let fitted = if used[i] {
                pose_of.next().map(|(_, p)| *p)
            } else {
                None
            };
            let pose = fitted.unwrap_or_else(|| {
                let p0 = pose_from_homography(&hs[i], &kk).unwrap_or_else(Iso3::identity);
                super::pose::board_pose(v, &camera, p0).unwrap_or(p0)
            });
            let e = reprojection_rms(v, &camera, &pose);
            images.push(ImageResult {
                image: names[i].clone(),
                corners: v.image_px.len(),
                rms_px: e,
                used: used[i],
                reason: reasons[i].clone(),
                cam_from_target: used[i].then_some(pose),
            });
        }
        let n_used: usize = idx.iter().map(|&i| views[i].image_px.len()).sum();
        let rms_px = (bundle.cost(&s) / n_used as f64).sqrt();
        let coverage = coverage(views, &used);
        let mut warnings = Vec::new();
        if coverage < 0.5 {
            warnings.push(format!(
                "the corners cover {:.0} % of the image: distortion is extrapolated outside; add views with the board near the edges and corners",
                100.0 * coverage
            ));
        }
        if !report.converged {
            warnings.push("the bundle adjustment did not converge".into());
        }
        if views.iter().any(|v| v.origin_ambiguous) {
            warnings.push("the board's origin corner is ambiguous (both sides odd or both even): fine for intrinsics, not for hand-eye".into());
        }
        for w in &warnings {
            tracing::warn!("{w}");
        }
        let covariance = bundle.covariance(&s, 2 * n_used);
        return Ok(IntrinsicsResult {
            camera,
            rms_px,
            images,
            coverage,
            warnings,
            solver: report,
            covariance,
        });
    }
}

/// RMS reprojection error (px) of a view under a camera and a board pose.
pub fn reprojection_rms(v: &BoardView, camera: &Intrinsics, cam_from_target: &Iso3) -> f64 {
    let k = projection::to_vector(camera);
    let mut sum = 0.0;
    for (x, px) in v.board_mm.iter().zip(&v.image_px) {
        match projection::project(&k, &(cam_from_target * x)) {
            Some(p) => sum += (p.pixel.x - px[0]).powi(2) + (p.pixel.y - px[1]).powi(2),
            None => return f64::INFINITY,
        }
    }
    (sum / v.image_px.len().max(1) as f64).sqrt()
}

/// Fraction of a 10×10 grid of image cells holding a corner of a used view.
fn coverage(views: &[BoardView], used: &[bool]) -> f64 {
    let mut cells = [[false; 10]; 10];
    for (v, _) in views.iter().zip(used).filter(|(_, u)| **u) {
        for p in &v.image_px {
            let i = ((p[0] / v.width as f64) * 10.0).clamp(0.0, 9.0) as usize;
            let j = ((p[1] / v.height as f64) * 10.0).clamp(0.0, 9.0) as usize;
            cells[j][i] = true;
        }
    }
    cells.iter().flatten().filter(|c| **c).count() as f64 / 100.0
}

#[cfg(test)]
mod covariance_tests {
    use super::*;
    use rand::SeedableRng;

    /// Board corners seen from the stations of a synthetic hand-eye set, with Gaussian pixel
    /// noise: the spread of the calibrated fx and cx over noise draws is what the bundle's
    /// covariance says.
    #[test]
    fn the_stated_covariance_matches_the_spread_over_noise_draws() {
        let truth = crate::sim::rgbd::default_intrinsics(640, 480);
        let set = crate::sim::handeye::handeye_set(4, 15, 0.0, 0.0);
        let (mut fx, mut cx, mut sd_fx, mut sd_cx) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for draw in 0..40 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(draw);
            let views = crate::sim::handeye::projected_board_views(
                &truth,
                &set.cam_from_target,
                0.3,
                &mut rng,
            );
            let names: Vec<String> = (0..views.len()).map(|i| format!("view {i}")).collect();
            let r = calibrate(&views, &names, &IntrinsicsOptions::default()).unwrap();
            fx.push(r.camera.fx);
            cx.push(r.camera.cx);
            sd_fx.push(r.covariance[0][0].sqrt());
            sd_cx.push(r.covariance[2][2].sqrt());
        }
        let sd = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        for (what, spread, stated) in [("fx", sd(&fx), mean(&sd_fx)), ("cx", sd(&cx), mean(&sd_cx))]
        {
            // 40 draws give the spread to about ±11 % (1 sd)
            eprintln!("{what}: spread {spread:.4} px, stated {stated:.4} px");
            assert!(
                (0.7..1.4).contains(&(spread / stated)),
                "{what}: spread {spread:.4} px over the draws, stated sd {stated:.4} px"
            );
        }
    }
}
