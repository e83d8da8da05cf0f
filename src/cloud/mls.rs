//! Moving-least-squares projection onto local quadrics (Alexa et al., "Computing and rendering
//! point set surfaces", IEEE TVCG 2003; PCL's `MovingLeastSquares` with polynomial order 2):
//! each point moves along the normal of its neighbours' plane onto the height-field quadric
//! fitted to them, and takes that quadric's normal. It removes the independent depth noise of a
//! stereo cloud of a smooth surface without the bias a plane fit has on curved skin; neighbours
//! whose normal disagrees (the other side of a silhouette, the table under the head) are left
//! out of the fit. Written here: no Rust crate does surface MLS (the `moving-least-squares`
//! crates deform images).

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use super::kdtree::KdTree;
use super::normals::plane_fit;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// Fewest agreeing neighbours (the point included) a quadric of six coefficients is fitted to;
/// a point with fewer stays where it is.
pub const MIN_SUPPORT: usize = 10;
/// Most neighbours a fit takes (beyond, the "local" quadric spans the object).
pub const MAX_NEIGHBOURS: usize = 1000;

/// Which neighbours each point's quadric is fitted to.
#[derive(Debug, Clone, Copy)]
pub struct MlsParams {
    /// Nearest points (the point itself included).
    pub neighbours: usize,
    /// Largest angle between a neighbour's normal and the point's for it to take part (rad).
    pub max_normal_angle: f64,
}

impl MlsParams {
    /// The parameters' limits: enough neighbours for a quadric, an angle in (0, 180°].
    pub fn check(&self) -> Result<()> {
        if !(MIN_SUPPORT..=MAX_NEIGHBOURS).contains(&self.neighbours) {
            return Err(Error::param(
                "MLS neighbours",
                self.neighbours,
                format!(
                    "must lie in [{MIN_SUPPORT}, {MAX_NEIGHBOURS}] (a quadric has six coefficients)"
                ),
            ));
        }
        if !(self.max_normal_angle > 0.0 && self.max_normal_angle <= std::f64::consts::PI) {
            return Err(Error::param(
                "MLS normal angle",
                self.max_normal_angle.to_degrees(),
                "must lie in (0, 180] degrees",
            ));
        }
        Ok(())
    }
}

impl Default for MlsParams {
    fn default() -> Self {
        MlsParams {
            neighbours: 24,
            max_normal_angle: 60f64.to_radians(),
        }
    }
}

/// The points projected onto their local quadrics, with the quadrics' normals (oriented as the
/// given ones). Deterministic for any thread count.
pub fn project(
    points: &[Point3],
    normals: &[Vector3],
    p: &MlsParams,
) -> Result<Vec<(Point3, Vector3)>> {
    if normals.len() != points.len() {
        return Err(Error::invalid(
            "moving least squares",
            format!("{} points but {} normals", points.len(), normals.len()),
        ));
    }
    p.check()?;
    if points.len() < MIN_SUPPORT {
        return Ok(points
            .iter()
            .copied()
            .zip(normals.iter().copied())
            .collect());
    }
    let tree = KdTree::new(points)?;
    let cos = p.max_normal_angle.cos();
    Ok(points
        .par_iter()
        .zip(normals)
        .map(|(x, n0)| {
            let near: Vec<&Point3> = tree
                .knn_indices(x, p.neighbours)
                .filter(|&j| normals[j].dot(n0) >= cos)
                .map(|j| &points[j])
                .collect();
            fit(x, n0, &near).unwrap_or((*x, *n0))
        })
        .collect())
}

/// `x` on the quadric height field over the plane of `near`, and that quadric's normal there;
/// `None` when there is too little support or the fit is degenerate.
fn fit(x: &Point3, n0: &Vector3, near: &[&Point3]) -> Option<(Point3, Vector3)> {
    if near.len() < MIN_SUPPORT {
        return None;
    }
    let (_, mut n) = plane_fit(near.iter().copied());
    if n.dot(n0) < 0.0 {
        n = -n;
    }
    let (u, v) = crate::geometry::tangent_basis(&n);
    // tangential coordinates in units of the neighbourhood's size, for conditioning
    let size = near.iter().map(|q| (*q - x).norm()).fold(0.0, f64::max);
    if size.is_nan() || size <= 0.0 {
        return None;
    }
    let (mut ata, mut atb) = (Matrix6::zeros(), Vector6::zeros());
    for q in near {
        let d = *q - x;
        let (a, b) = (d.dot(&u) / size, d.dot(&v) / size);
        let row = Vector6::new(1.0, a, b, a * a, a * b, b * b);
        ata += row * row.transpose();
        atb += row * d.dot(&n);
    }
    let c = ata.cholesky()?.solve(&atb);
    // a quadric that moves the point beyond its own neighbourhood is not a fit of it
    if !(c.iter().all(|v| v.is_finite()) && c[0].abs() < size) {
        return None;
    }
    let normal = (n - u * (c[1] / size) - v * (c[2] / size)).normalize();
    Some((x + n * c[0], normal))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Points on a sphere of radius `r` (a head's curvature) with radial noise `sd`, and their
    /// normals tilted by up to 10° (a stereo patch's normal is a few degrees off).
    fn noisy_sphere(r: f64, sd: f64, n: usize) -> (Vec<Point3>, Vec<Vector3>) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for _ in 0..n {
            // a cap of 40° around +z, sampled evenly in area
            let z = rng.random_range(40f64.to_radians().cos()..1.0);
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let s = (1.0 - z * z).sqrt();
            let dir = Vector3::new(s * phi.cos(), s * phi.sin(), z);
            let e: f64 = rng.random_range(-1.0..1.0) * sd * 3f64.sqrt();
            pts.push(Point3::from(dir * (r + e)));
            let tilt = Vector3::new(
                rng.random_range(-0.12..0.12),
                rng.random_range(-0.12..0.12),
                0.0,
            );
            nrm.push((dir + tilt).normalize());
        }
        (pts, nrm)
    }

    #[test]
    fn removes_noise_on_a_sphere_without_shrinking_it() {
        let r = 80.0;
        let (pts, nrm) = noisy_sphere(r, 0.1, 6000);
        let out = project(&pts, &nrm, &MlsParams::default()).unwrap();
        // the cap's rim has one-sided neighbourhoods: score the inner 30°
        let inner = |p: &Point3| p.coords.normalize().z > 30f64.to_radians().cos();
        let err = |p: &Point3| p.coords.norm() - r;
        let before: Vec<f64> = pts.iter().filter(|p| inner(p)).map(err).collect();
        let after: Vec<f64> = out
            .iter()
            .map(|o| o.0)
            .filter(inner)
            .map(|p| err(&p))
            .collect();
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        let bias = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!((rms(&before) - 0.1).abs() < 0.01, "{}", rms(&before));
        // 24 points average the noise down by about √(24/6); a plane fit would also shrink the
        // sphere by ≈ a²/(4r) ≈ 0.03 mm at this density — the quadric does not
        assert!(rms(&after) < 0.06, "rms {} after", rms(&after));
        assert!(bias(&after).abs() < 0.01, "bias {}", bias(&after));
        // the quadric's normals are the sphere's to about a degree (the given ones: ≈ 4°)
        let off = |(p, n): (&Point3, &Vector3)| {
            n.dot(&p.coords.normalize())
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        };
        let given = pts.iter().zip(&nrm).filter(|o| inner(o.0)).map(off);
        let given = given.clone().sum::<f64>() / given.count() as f64;
        let angles: Vec<f64> = out
            .iter()
            .filter(|o| inner(&o.0))
            .map(|(p, n)| off((p, n)))
            .collect();
        let mean = angles.iter().sum::<f64>() / angles.len() as f64;
        let worst = angles.iter().copied().fold(0.0, f64::max);
        assert!(given > 3.0, "{given}");
        assert!(
            mean < 1.5 && worst < 8.0,
            "normals {mean}° mean, {worst}° worst"
        );
    }

    #[test]
    fn keeps_two_surfaces_apart_and_refuses_bad_input() {
        // a plane z = 0 facing up with a second one 0.3 mm under it facing down (a thin shell):
        // the normal test keeps each point on its own sheet
        let mut pts = Vec::new();
        let mut nrm = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (x, y) = (i as f64 * 0.5, j as f64 * 0.5);
                pts.push(Point3::new(x, y, 0.0));
                nrm.push(Vector3::z());
                pts.push(Point3::new(x + 0.25, y + 0.25, -0.3));
                nrm.push(-Vector3::z());
            }
        }
        let out = project(&pts, &nrm, &MlsParams::default()).unwrap();
        for ((p, _), (q, n)) in pts.iter().zip(&nrm).zip(&out) {
            assert!((q.z - p.z).abs() < 1e-9, "{p} moved to {q}");
            assert!(n.dot(&nrm[0]).abs() > 0.999);
        }
        let p = MlsParams::default();
        assert!(project(&pts, &nrm[1..], &p).is_err());
        let few = MlsParams { neighbours: 5, ..p };
        assert!(project(&pts, &nrm, &few).is_err());
        assert!(project(&[], &[], &p).unwrap().is_empty());
    }
}
