//! RANSAC shape fitting: planes (table removal) and spheres (head extraction, seed `002`).
//!
//! A shape is a [`Model`]: fit from a minimal sample, distance of a point, least-squares refit
//! on inliers. Hypotheses are drawn from a seeded generator one after another and scored in
//! parallel, so the result depends on the seed only, not on the thread count.

use nalgebra::{Matrix4, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::check_points;
use crate::geometry::{pca, Point3, Vector3};
use crate::{Error, Result};

/// A shape RANSAC can fit.
pub trait Model: Sized + Send + Sync {
    /// Points in a minimal sample.
    const SAMPLE: usize;
    /// Model through a minimal sample; `None` when degenerate.
    fn fit_minimal(sample: &[Point3]) -> Option<Self>;
    /// Unsigned distance of `p` to the shape (mm).
    fn distance(&self, p: &Point3) -> f64;
    /// Least-squares fit to many points; `None` when degenerate.
    fn refine(points: &[Point3]) -> Option<Self>;
}

/// A plane `n · p + d = 0` with unit `n`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Plane {
    pub normal: Vector3,
    pub d: f64,
}

impl Plane {
    /// Signed distance (positive on the normal's side).
    pub fn signed_distance(&self, p: &Point3) -> f64 {
        self.normal.dot(&p.coords) + self.d
    }
}

impl Model for Plane {
    const SAMPLE: usize = 3;
    fn fit_minimal(s: &[Point3]) -> Option<Self> {
        let n = (s[1] - s[0]).cross(&(s[2] - s[0])).try_normalize(1e-9)?;
        Some(Plane {
            normal: n,
            d: -n.dot(&s[0].coords),
        })
    }
    fn distance(&self, p: &Point3) -> f64 {
        self.signed_distance(p).abs()
    }
    fn refine(points: &[Point3]) -> Option<Self> {
        let fit = pca(points).ok()?;
        let n = fit.axes[2];
        Some(Plane {
            normal: n,
            d: -n.dot(&fit.centroid.coords),
        })
    }
}

/// A sphere.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Sphere {
    pub center: Point3,
    pub radius_mm: f64,
}

impl Sphere {
    /// Algebraic least squares: `|p|² = 2 c·p + (r² − |c|²)`, linear in (c, k).
    fn algebraic(points: &[Point3]) -> Option<Self> {
        let mut ata = Matrix4::<f64>::zeros();
        let mut atb = Vector4::<f64>::zeros();
        // centre the points for conditioning
        let m = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64;
        for p in points {
            let q = p.coords - m;
            let row = Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, 1.0);
            ata += row * row.transpose();
            atb += row * q.norm_squared();
        }
        let x = ata.try_inverse()? * atb;
        let c = Vector3::new(x[0], x[1], x[2]);
        let r2 = x[3] + c.norm_squared();
        (r2 > 0.0 && r2.is_finite()).then(|| Sphere {
            center: Point3::from(c + m),
            radius_mm: r2.sqrt(),
        })
    }
}

impl Model for Sphere {
    const SAMPLE: usize = 4;
    fn fit_minimal(s: &[Point3]) -> Option<Self> {
        // reject near-coplanar samples: volume of the tetrahedron against its size
        let (a, b, c) = (s[1] - s[0], s[2] - s[0], s[3] - s[0]);
        let vol = a.cross(&b).dot(&c).abs();
        let scale = a.norm() * b.norm() * c.norm();
        if vol.is_nan() || vol <= 1e-6 * scale {
            return None;
        }
        Sphere::algebraic(s)
    }
    fn distance(&self, p: &Point3) -> f64 {
        ((p - self.center).norm() - self.radius_mm).abs()
    }
    fn refine(points: &[Point3]) -> Option<Self> {
        Sphere::algebraic(points)
    }
}

/// RANSAC parameters.
#[derive(Debug, Clone, Copy)]
pub struct RansacParams {
    /// A point within this distance of the shape is an inlier (mm).
    pub threshold_mm: f64,
    /// Hypotheses drawn.
    pub iterations: usize,
    /// Seed of the sampler.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            threshold_mm: 1.0,
            iterations: 1000,
            seed: 0,
        }
    }
}

/// A fitted shape with its inliers.
#[derive(Debug, Clone)]
pub struct RansacFit<M> {
    pub model: M,
    /// Indices of inlier points, ascending.
    pub inliers: Vec<usize>,
}

/// Fits `M` to `points` by RANSAC, then refits on the inliers and recounts them.
pub fn ransac<M: Model>(points: &[Point3], params: &RansacParams) -> Result<RansacFit<M>> {
    if !(params.threshold_mm.is_finite() && params.threshold_mm > 0.0) {
        return Err(Error::param(
            "threshold_mm",
            params.threshold_mm,
            "must be a positive length",
        ));
    }
    crate::limits::check_count(
        "iterations",
        params.iterations,
        1,
        crate::limits::MAX_RANSAC_ITERATIONS,
    )?;
    check_points(points, "cloud", M::SAMPLE)?;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let samples: Vec<Vec<usize>> = (0..params.iterations)
        .map(|_| {
            let mut idx = Vec::with_capacity(M::SAMPLE);
            while idx.len() < M::SAMPLE {
                let i = rng.random_range(0..points.len());
                if !idx.contains(&i) {
                    idx.push(i);
                }
            }
            idx
        })
        .collect();
    let count = |m: &M| {
        points
            .iter()
            .filter(|p| m.distance(p) <= params.threshold_mm)
            .count()
    };
    let best = samples
        .par_iter()
        .enumerate()
        .filter_map(|(k, idx)| {
            let s: Vec<Point3> = idx.iter().map(|&i| points[i]).collect();
            M::fit_minimal(&s).map(|m| (count(&m), k, m))
        })
        // most inliers; ties to the earliest hypothesis, for determinism
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(&a.1)));
    let Some((n, _, model)) = best else {
        return Err(Error::Numerical {
            what: "RANSAC",
            message: "every sample was degenerate: no model found".into(),
        });
    };
    if n < M::SAMPLE {
        return Err(Error::Numerical {
            what: "RANSAC",
            message: "no model with enough inliers".into(),
        });
    }
    let inliers = |m: &M| -> Vec<usize> {
        (0..points.len())
            .filter(|&i| m.distance(&points[i]) <= params.threshold_mm)
            .collect()
    };
    let first = inliers(&model);
    // Least squares on the inliers, twice (the inliers of the refit, refit again): the best
    // sample maximises the count, not the fit, and leans toward whatever noise lies within
    // the threshold (PCL and Open3D refit too). Kept unless the refit loses half the support
    // (a degenerate inlier set).
    let mut fit = RansacFit {
        model,
        inliers: first,
    };
    for _ in 0..2 {
        let pts: Vec<Point3> = fit.inliers.iter().map(|&i| points[i]).collect();
        match M::refine(&pts) {
            Some(refined) if 2 * count(&refined) >= fit.inliers.len() => {
                fit = RansacFit {
                    inliers: inliers(&refined),
                    model: refined,
                };
            }
            _ => break,
        }
    }
    Ok(fit)
}

/// Indices of points within `factor · r` of a sphere's centre (seed `002`: keep the head inside a
/// sphere somewhat larger than the fitted one).
pub fn inside_sphere(points: &[Point3], sphere: &Sphere, factor: f64) -> Vec<usize> {
    let r = sphere.radius_mm * factor;
    (0..points.len())
        .filter(|&i| (points[i] - sphere.center).norm() <= r)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(seed: u64) -> (Vec<Point3>, usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        // table z = 0 with 0.2 mm noise
        for _ in 0..3000 {
            pts.push(Point3::new(
                rng.random_range(-200.0..200.0),
                rng.random_range(-200.0..200.0),
                rng.random_range(-0.2..0.2),
            ));
        }
        let n_table = pts.len();
        // half-sphere head, r 90 mm, centre 100 mm above the table
        for _ in 0..2000 {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.0..1.0),
            );
            if let Some(u) = v.try_normalize(1e-6) {
                pts.push(Point3::new(0.0, 0.0, 100.0) + u * 90.0);
            }
        }
        for _ in 0..200 {
            pts.push(Point3::new(
                rng.random_range(-300.0..300.0),
                rng.random_range(-300.0..300.0),
                rng.random_range(0.0..300.0),
            ));
        }
        (pts, n_table)
    }

    #[test]
    fn plane_finds_the_table() {
        let (pts, n_table) = scene(1);
        let fit = ransac::<Plane>(
            &pts,
            &RansacParams {
                threshold_mm: 1.0,
                iterations: 200,
                seed: 3,
            },
        )
        .unwrap();
        assert!(fit.model.normal.z.abs() > 0.9999);
        assert!(fit.model.d.abs() < 0.05);
        let table_hits = fit.inliers.iter().filter(|&&i| i < n_table).count();
        assert_eq!(table_hits, n_table);
        let again = ransac::<Plane>(
            &pts,
            &RansacParams {
                threshold_mm: 1.0,
                iterations: 200,
                seed: 3,
            },
        )
        .unwrap();
        assert_eq!(again.inliers, fit.inliers);
    }

    #[test]
    fn sphere_finds_the_head() {
        let (pts, n_table) = scene(2);
        let head: Vec<Point3> = pts[n_table..].to_vec();
        let fit = ransac::<Sphere>(
            &head,
            &RansacParams {
                threshold_mm: 1.0,
                iterations: 500,
                seed: 1,
            },
        )
        .unwrap();
        assert!((fit.model.center - Point3::new(0.0, 0.0, 100.0)).norm() < 0.1);
        assert!((fit.model.radius_mm - 90.0).abs() < 0.1);
        assert!(inside_sphere(&head, &fit.model, 1.1).len() >= 1990);
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = RansacParams::default();
        assert!(ransac::<Plane>(&[], &p).is_err());
        let line: Vec<Point3> = (0..10).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        assert!(ransac::<Plane>(&line, &p).is_err());
        assert!(ransac::<Plane>(
            &line,
            &RansacParams {
                threshold_mm: -1.0,
                ..p
            }
        )
        .is_err());
    }
}
