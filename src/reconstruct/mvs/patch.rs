//! A patch (PMVS): a small oriented square in space — centre, normal, reference view — whose
//! photometric discrepancy 1 − NCC is measured on a μ×μ grid projected into the views, and
//! refined by moving its centre along the reference ray and turning its normal (three
//! parameters, Nelder–Mead: the discrepancy is not smooth enough for gradients to pay).

use super::views::View;
use crate::geometry::{Point3, Vector3};

/// Nelder–Mead iterations per patch.
const MAX_ITERATIONS: usize = 25;

/// Views (besides the reference) the optimisation of a patch looks through.
const OPTIMISE_VIEWS: usize = 5;

/// A patch and the views that see it photo-consistently (`views[0]` is the reference).
#[derive(Debug, Clone)]
pub struct Patch {
    pub centre: Point3,
    pub normal: Vector3,
    pub views: Vec<usize>,
    /// Mean discrepancy 1 − NCC between the reference and the other views.
    pub score: f64,
}

/// Knobs with PMVS's meanings.
#[derive(Debug, Clone, Copy)]
pub struct PhotoParams {
    /// μ: samples per side of the patch grid.
    pub window: usize,
    /// Largest discrepancy for a view to count as seeing the patch (1 − PMVS's `threshold`).
    pub max_discrepancy: f64,
    /// Largest angle between the patch normal and a view's direction (radians).
    pub max_angle: f64,
}

/// The patch's grid axes: the steps on the patch plane whose images in the reference are one
/// pixel along u and along v, so the grid projects onto the reference's pixel lattice around the
/// centre (the reference's window then depends on the centre's pixel only, which moving along
/// the reference ray keeps). `None` when the plane is seen edge-on.
fn axes(reference: &View, centre: &Point3, normal: &Vector3) -> Option<(Vector3, Vector3)> {
    let rot = reference.cam_from_base.rotation;
    let x = reference.cam_from_base * centre;
    if x.z <= 1e-9 {
        return None;
    }
    let d = x.coords / x.z;
    let n = rot * normal;
    let nd = n.dot(&d);
    if nd.abs() < 1e-3 {
        return None;
    }
    let ax = (Vector3::x() - d * (n.x / nd)) * (x.z / reference.fx);
    let ay = (Vector3::y() - d * (n.y / nd)) * (x.z / reference.fy);
    let back = rot.inverse();
    Some((back * ax, back * ay))
}

/// The grid's grey values in `view`; `false` when the grid leaves it. The grid is projected
/// through the local affine map of the patch plane (its centre and the two axis directions):
/// across a patch a few pixels wide perspective is affine to far below a pixel.
fn texture(
    view: &View,
    centre: &Point3,
    ax: &Vector3,
    ay: &Vector3,
    mu: usize,
    out: &mut Vec<f32>,
) -> bool {
    let half = (mu as f64 - 1.0) / 2.0;
    let (Some(c), Some(px), Some(nx), Some(py), Some(ny)) = (
        view.project(centre),
        view.project(&(centre + ax * half)),
        view.project(&(centre - ax * half)),
        view.project(&(centre + ay * half)),
        view.project(&(centre - ay * half)),
    ) else {
        return false;
    };
    let (dxu, dxv) = ((px.0 - nx.0) / (2.0 * half), (px.1 - nx.1) / (2.0 * half));
    let (dyu, dyv) = ((py.0 - ny.0) / (2.0 * half), (py.1 - ny.1) / (2.0 * half));
    let reach_u = half * (dxu.abs() + dyu.abs());
    let reach_v = half * (dxv.abs() + dyv.abs());
    if !(view.inside(c.0 - reach_u, c.1 - reach_v, 1.0)
        && view.inside(c.0 + reach_u, c.1 + reach_v, 1.0))
    {
        return false;
    }
    let (dxu, dxv, dyu, dyv) = (dxu as f32, dxv as f32, dyu as f32, dyv as f32);
    let half = half as f32;
    out.resize(mu * mu, 0.0);
    for (j, row) in out.chunks_exact_mut(mu).enumerate() {
        let b = j as f32 - half;
        let (u0, v0) = (c.0 as f32 + b * dyu, c.1 as f32 + b * dyv);
        for (i, o) in row.iter_mut().enumerate() {
            let a = i as f32 - half;
            // inside by the test above
            *o = view.sample(u0 + a * dxu, v0 + a * dxv);
        }
    }
    true
}

/// A sample made zero-mean, with its norm, so one pass correlates it with each other sample.
pub struct Centred {
    values: Vec<f32>,
    norm: f32,
}

/// `None` when the sample is flat (below ~1 grey level of contrast there is nothing to
/// correlate).
fn centred(a: &[f32]) -> Option<Centred> {
    let n = a.len() as f32;
    let m = a.iter().sum::<f32>() / n;
    let values: Vec<f32> = a.iter().map(|x| x - m).collect();
    let ss: f32 = values.iter().map(|x| x * x).sum();
    (ss >= n).then(|| Centred {
        values,
        norm: ss.sqrt(),
    })
}

/// The reference's μ×μ window around the pixel of `centre` (the patch grid's image there,
/// whatever the normal), centred; `None` off the image or flat.
pub fn reference_window(
    views: &[View],
    reference: usize,
    centre: &Point3,
    p: &PhotoParams,
    scratch: &mut Vec<f32>,
) -> Option<Centred> {
    let r = &views[reference];
    let (ax, ay) = axes(r, centre, &(r.centre - centre).normalize())?;
    texture(r, centre, &ax, &ay, p.window, scratch).then_some(())?;
    centred(scratch)
}

/// NCC of a centred sample (`centred`) with another; -1 for a flat one.
fn ncc_centred(a: &Centred, b: &[f32]) -> f64 {
    let n = b.len() as f32;
    let (mut sb, mut sbb, mut sab) = (0.0f32, 0.0f32, 0.0f32);
    for (&x, &y) in a.values.iter().zip(b) {
        sb += y;
        sbb += y * y;
        sab += x * y;
    }
    let var = sbb - sb * sb / n;
    if var < n {
        return -1.0;
    }
    (sab / (a.norm * var.sqrt())) as f64
}

/// Normalised cross-correlation of two equal-length samples; flat ones correlate with nothing.
#[cfg(test)]
fn ncc(a: &[f32], b: &[f32]) -> f64 {
    centred(a).map_or(-1.0, |c| ncc_centred(&c, b))
}

/// Discrepancy 1 − NCC of the patch between its reference window (`reference_window` at the
/// centre's pixel) and each of `others` (`f64::INFINITY` where the grid leaves a view or the
/// view looks at its back).
#[allow(clippy::too_many_arguments)]
pub fn discrepancies(
    views: &[View],
    reference: usize,
    window: &Centred,
    centre: &Point3,
    normal: &Vector3,
    others: &[usize],
    p: &PhotoParams,
    scratch: &mut Vec<f32>,
) -> Vec<f64> {
    let Some((ax, ay)) = axes(&views[reference], centre, normal) else {
        return vec![f64::INFINITY; others.len()];
    };
    others
        .iter()
        .map(|&j| {
            let v = &views[j];
            let to = (v.centre - centre).normalize();
            if to.dot(normal) < p.max_angle.cos()
                || !texture(v, centre, &ax, &ay, p.window, scratch)
            {
                return f64::INFINITY;
            }
            1.0 - ncc_centred(window, scratch)
        })
        .collect()
}

/// Views (other than the reference) that can see the patch: in front, inside, and facing it
/// within the angle limit.
pub fn candidate_views(
    views: &[View],
    reference: usize,
    centre: &Point3,
    normal: &Vector3,
    p: &PhotoParams,
) -> Vec<usize> {
    (0..views.len())
        .filter(|&j| j != reference)
        .filter(|&j| {
            let v = &views[j];
            let to = (v.centre - centre).normalize();
            to.dot(normal) >= p.max_angle.cos()
                && v.project(centre)
                    .is_some_and(|(u, w)| v.inside(u, w, p.window as f64))
        })
        .collect()
}

/// Spherical angles of a unit normal, and back.
fn to_angles(n: &Vector3) -> (f64, f64) {
    (n.z.clamp(-1.0, 1.0).acos(), n.y.atan2(n.x))
}

fn from_angles(theta: f64, phi: f64) -> Vector3 {
    Vector3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    )
}

/// Mean of the discrepancies below `cut` — the score of a patch over the views that see it.
fn mean_below(d: &[f64], cut: f64) -> Option<(f64, usize)> {
    let ok: Vec<f64> = d.iter().copied().filter(|&x| x <= cut).collect();
    (!ok.is_empty()).then(|| (ok.iter().sum::<f64>() / ok.len() as f64, ok.len()))
}

/// Refines a patch over `others` (views that may see it): centre along the reference ray and the
/// normal's two angles, minimising the mean discrepancy over the views below the relaxed cut.
#[allow(clippy::too_many_arguments)]
pub fn optimise(
    views: &[View],
    reference: usize,
    window: &Centred,
    centre: Point3,
    normal: Vector3,
    others: &[usize],
    p: &PhotoParams,
    scratch: &mut Vec<f32>,
) -> (Point3, Vector3) {
    let r = &views[reference];
    let ray = (centre - r.centre).normalize();
    let t0 = (centre - r.centre).norm();
    let pixel = t0 / r.fx;
    let (th0, ph0) = to_angles(&normal);
    let cut = (p.max_discrepancy * 1.5).min(1.0);
    let cost = |x: &[f64; 3], scratch: &mut Vec<f32>| -> f64 {
        let c = r.centre + ray * (t0 + x[0] * pixel);
        let n = from_angles(th0 + x[1], ph0 + x[2]);
        if ray.dot(&n) > -0.1 {
            return 2.0; // facing away from the reference
        }
        let d = discrepancies(views, reference, window, &c, &n, others, p, scratch);
        match mean_below(&d, cut) {
            Some((m, k)) => m - 0.01 * k as f64,
            None => 2.0,
        }
    };
    // Nelder–Mead in (depth in reference pixels, θ, φ)
    let mut simplex: Vec<([f64; 3], f64)> = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ]
    .into_iter()
    .map(|x| {
        let f = cost(&x, scratch);
        (x, f)
    })
    .collect();
    for _ in 0..MAX_ITERATIONS {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        if (simplex[3].1 - simplex[0].1).abs() < 1e-3 {
            break;
        }
        let c: [f64; 3] =
            std::array::from_fn(|k| simplex[..3].iter().map(|s| s.0[k]).sum::<f64>() / 3.0);
        let at =
            |a: f64| -> [f64; 3] { std::array::from_fn(|k| c[k] + a * (simplex[3].0[k] - c[k])) };
        let xr = at(-1.0);
        let fr = cost(&xr, scratch);
        if fr < simplex[0].1 {
            let xe = at(-2.0);
            let fe = cost(&xe, scratch);
            simplex[3] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[2].1 {
            simplex[3] = (xr, fr);
        } else {
            let xc = at(0.5);
            let fc = cost(&xc, scratch);
            if fc < simplex[3].1 {
                simplex[3] = (xc, fc);
            } else {
                let best = simplex[0].0;
                for s in simplex.iter_mut().skip(1) {
                    s.0 = std::array::from_fn(|k| best[k] + 0.5 * (s.0[k] - best[k]));
                    s.1 = cost(&s.0, scratch);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let x = simplex[0].0;
    (
        r.centre + ray * (t0 + x[0] * pixel),
        from_angles(th0 + x[1], ph0 + x[2]),
    )
}

/// Builds a patch from a starting centre and normal: optimise, then keep the views within the
/// discrepancy limit; `None` with fewer than `min_views` (reference included).
#[allow(clippy::too_many_arguments)]
pub fn make_patch(
    views: &[View],
    reference: usize,
    centre: Point3,
    normal: Vector3,
    extra: &[usize],
    p: &PhotoParams,
    min_views: usize,
    scratch: &mut Vec<f32>,
) -> Option<Patch> {
    let window = reference_window(views, reference, &centre, p, scratch)?;
    let mut others = candidate_views(views, reference, &centre, &normal, p);
    for &e in extra {
        if e != reference && !others.contains(&e) {
            others.push(e);
        }
    }
    others.sort_unstable();
    // a cheap first look with the relaxed cut before optimising
    let d0 = discrepancies(
        views, reference, &window, &centre, &normal, &others, p, scratch,
    );
    let mut keep0: Vec<(f64, usize)> = others
        .iter()
        .zip(&d0)
        .filter(|(_, &d)| d <= (p.max_discrepancy * 1.5).min(1.0))
        .map(|(&j, &d)| (d, j))
        .collect();
    if keep0.len() + 1 < min_views {
        return None;
    }
    // the optimisation looks through the best-agreeing few views (the final visibility test
    // uses them all): beyond a handful, more views cost time and barely move the optimum
    keep0.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    keep0.truncate(OPTIMISE_VIEWS);
    let keep0: Vec<usize> = keep0.into_iter().map(|(_, j)| j).collect();
    let (c, n) = optimise(
        views, reference, &window, centre, normal, &keep0, p, scratch,
    );
    // the reference must face the patch as every other view must (grazing patches sit on
    // silhouettes, half on the background)
    if (views[reference].centre - c).normalize().dot(&n) < p.max_angle.cos() {
        return None;
    }
    let others = candidate_views(views, reference, &c, &n, p);
    let d = discrepancies(views, reference, &window, &c, &n, &others, p, scratch);
    let seen: Vec<(usize, f64)> = others
        .iter()
        .zip(&d)
        .filter(|(_, &x)| x <= p.max_discrepancy)
        .map(|(&j, &x)| (j, x))
        .collect();
    if seen.len() + 1 < min_views {
        return None;
    }
    let score = seen.iter().map(|s| s.1).sum::<f64>() / seen.len() as f64;
    let mut v = vec![reference];
    v.extend(seen.iter().map(|s| s.0));
    Some(Patch {
        centre: c,
        normal: n,
        views: v,
        score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ncc_is_one_for_affine_copies_and_refuses_flat_samples() {
        let a: Vec<f32> = (0..49).map(|i| ((i * 37) % 11) as f32 * 10.0).collect();
        let b: Vec<f32> = a.iter().map(|x| 0.5 * x + 20.0).collect();
        assert!((ncc(&a, &b) - 1.0).abs() < 1e-5);
        let c: Vec<f32> = a.iter().map(|x| 255.0 - x).collect();
        assert!((ncc(&a, &c) + 1.0).abs() < 1e-5);
        assert_eq!(ncc(&a, &[7.0; 49]), -1.0);
        let n = Vector3::new(0.3, -0.2, 0.9).normalize();
        let (t, p) = to_angles(&n);
        assert!((from_angles(t, p) - n).norm() < 1e-12);
    }
}
