//! Curvature-feature registration (seed `000`, eq. 21–30): principal curvatures per point from
//! the normals of its neighbours, then an iterative matching of moved points to fixed points of
//! like Gauss and mean curvature within a shrinking radius, each step a point-pair fit.
//!
//! Curvature (eq. 21–26): in the local frame `{P, X, Y, N}` of a point, each neighbour `Qᵢ` with
//! normal `Wᵢ` gives a normal curvature `kₙⁱ = w_xy / (ρ · √(w_xy² + w_z²))` along the
//! direction `θᵢ` of its projection (ρ its distance from `P` in the tangent plane). Euler's
//! equation `kₙ = k₁ cos²(θᵢ + θ) + k₂ sin²(θᵢ + θ)` is the quadratic form
//! `a cos²θᵢ + 2b sinθᵢ cosθᵢ + c sin²θᵢ` whose eigenvalues are `k₁, k₂`; fitting `(a, b, c)` by
//! linear least squares solves eq. 25 exactly and without a starting angle. With outward normals
//! convex is positive (a sphere of radius r: `k₁ = k₂ = 1/r`).
//!
//! Matching (eq. 27–30): the distance between two points' curvatures is eq. 28's
//! `|ΔK_G| + |ΔK_H|`, taken here on the dimensionless `K_H·ℓ` and `K_G·ℓ²` (ℓ the neighbourhood
//! radius) and summed over two radii, so that neither term drowns the other in millimetre units
//! and the feature tells more places apart. The first iteration has no radius (eq. 27 does not
//! hold yet); `000` matches N random moved points over the whole fixed cloud and restarts with new
//! points when the alignment gets stuck. Here those whole-cloud matches go through the seeded
//! triplet RANSAC of [`super::global`] (a restart per rejected triplet, cheaply), and every start
//! seed gives one pose. The later iterations follow eq. 27–30: radius `Rᵢ = max(R₀ e^{−C(i−1)},
//! R_min)`, moved points with no fixed point within `Rᵢ` neglected, and a start abandoned when
//! fewer than a minimum share of the points find a partner.
//!
//! Written by hand: no crate estimates curvature from oriented points or implements `000`'s
//! scheme.

use std::num::NonZeroUsize;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::Manhattan;
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::global::{ransac_matches, GlobalParams};
use crate::cloud::{KdTree, PointCloud};
use crate::geometry::{point_pair_registration, Iso3, Point3, Vector3};
use crate::{Error, Result};

/// Principal curvatures of a surface point (1/mm), `k1 ≥ k2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curvature {
    pub k1: f64,
    pub k2: f64,
}

impl Curvature {
    /// Gauss curvature `K_G = k₁ k₂` (eq. 26).
    pub fn gauss(&self) -> f64 {
        self.k1 * self.k2
    }

    /// Mean curvature `K_H = (k₁ + k₂) / 2` (eq. 26).
    pub fn mean(&self) -> f64 {
        0.5 * (self.k1 + self.k2)
    }
}

/// Neighbours needed for a curvature fit, and how evenly round the point they must lie.
const MIN_NEIGHBOURS: usize = 5;

/// Principal curvatures of every point of `cloud` (which must have unit normals, consistently
/// oriented) from its neighbours within `radius_mm`; `None` where too few neighbours, or
/// neighbours all to one side, leave Euler's equation undetermined.
pub fn principal_curvatures(cloud: &PointCloud, radius_mm: f64) -> Result<Vec<Option<Curvature>>> {
    cloud.require_points("cloud", MIN_NEIGHBOURS + 1)?;
    let normals = cloud.require_normals("cloud", "curvature")?;
    if !(radius_mm.is_finite() && radius_mm > 0.0) {
        return Err(Error::param(
            "radius_mm",
            radius_mm,
            "must be a positive length",
        ));
    }
    let tree = KdTree::new(&cloud.points)?;
    Ok(cloud
        .points
        .par_iter()
        .zip(normals.par_iter())
        .map(|(p, n)| {
            let nb = tree.within(p, radius_mm);
            curvature_at(
                p,
                n,
                nb.iter().map(|&(j, _)| (&cloud.points[j], &normals[j])),
            )
        })
        .collect())
}

/// Eq. 21–25 at one point.
fn curvature_at<'a>(
    p: &Point3,
    n: &Vector3,
    neighbours: impl Iterator<Item = (&'a Point3, &'a Vector3)>,
) -> Option<Curvature> {
    let n = n.try_normalize(1e-12)?;
    let (x, y) = crate::geometry::tangent_basis(&n);
    // normal equations of kₙ = a c² + b (2 s c) + d s²
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = Vector3::zeros();
    let mut count = 0;
    for (q, w) in neighbours {
        let v = q - p;
        let (xi, yi) = (v.dot(&x), v.dot(&y));
        let rho = xi.hypot(yi);
        if rho < 1e-9 {
            continue;
        }
        let (wx, wy, wz) = (w.dot(&x), w.dot(&y), w.dot(&n));
        let wxy = (wx * xi + wy * yi) / rho; // eq. 23
        let norm = wxy.hypot(wz);
        if norm < 1e-12 {
            continue;
        }
        let kn = wxy / (rho * norm); // eq. 22
        let (c, s) = (xi / rho, yi / rho);
        let row = Vector3::new(c * c, 2.0 * s * c, s * s);
        ata += row * row.transpose();
        atb += row * kn;
        count += 1;
    }
    if count < MIN_NEIGHBOURS {
        return None;
    }
    // directions all on one line leave the form undetermined
    let eig = ata.symmetric_eigen();
    let (lo, hi) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &e| {
            (lo.min(e), hi.max(e))
        });
    if lo.is_nan() || lo <= 1e-3 * hi {
        return None;
    }
    let abc = ata.try_inverse()? * atb;
    let (a, b, d) = (abc.x, abc.y, abc.z);
    // eigenvalues of [[a, b], [b, d]]
    let half_trace = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let k = Curvature {
        k1: half_trace + r,
        k2: half_trace - r,
    };
    (k.k1.is_finite() && k.k2.is_finite()).then_some(k)
}

/// Radii (as multiples of the leaf size) at which curvature is measured for matching.
pub const SCALES: [f64; 2] = [3.0, 6.0];
/// Length of a curvature feature: (K_H ℓ, K_G ℓ²) per scale.
pub const FEATURE_DIM: usize = 2 * SCALES.len();

/// Parameters of the curvature registration; lengths scale with the leaf size of the inputs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurvatureParams {
    /// Leaf size the inputs were downsampled to (mm).
    pub voxel_mm: f64,
    /// Moved points matched over the whole fixed cloud in the first iteration (`000`'s N).
    pub first_points: usize,
    /// Initial radius `R₀` and floor `R_min` of eq. 30, in leaves.
    pub r0_factor: f64,
    pub r_min_factor: f64,
    /// Decay constant `C` of eq. 30.
    pub decay: f64,
    /// Iterations after the first.
    pub iterations: usize,
    /// A start is abandoned when fewer than this share of the moved points find a partner.
    pub min_valid_share: f64,
    pub seed: u64,
}

impl Default for CurvatureParams {
    fn default() -> Self {
        CurvatureParams {
            voxel_mm: 3.0,
            first_points: 2000,
            r0_factor: 5.0,
            r_min_factor: 1.0,
            decay: 0.2,
            iterations: 30,
            min_valid_share: 0.3,
            seed: 0,
        }
    }
}

/// One start's outcome.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CurvatureResult {
    #[serde(
        rename = "T_target_source",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub target_from_source: Iso3,
    /// Moved points matched in the last iteration, and the mean distance to their partners.
    pub matched: usize,
    pub mean_distance_mm: f64,
    /// Whole-cloud matches the start drew from, and those its first pose agreed with.
    pub first_matches: usize,
    pub first_inliers: usize,
    pub iterations: usize,
}

/// Curvature features of a cloud, computed once and matched from several starts.
pub struct CurvatureCloud {
    points: Vec<Point3>,
    features: Vec<[f64; FEATURE_DIM]>,
    tree: KdTree,
}

impl CurvatureCloud {
    /// Features of `cloud` (downsampled to `voxel_mm`, with outward normals); points where a
    /// curvature is undetermined are dropped.
    pub fn new(cloud: &PointCloud, voxel_mm: f64) -> Result<Self> {
        let per_scale: Vec<Vec<Option<Curvature>>> = SCALES
            .iter()
            .map(|s| principal_curvatures(cloud, s * voxel_mm))
            .collect::<Result<_>>()?;
        let mut points = Vec::new();
        let mut features = Vec::new();
        for (i, p) in cloud.points.iter().enumerate() {
            let mut f = [0.0; FEATURE_DIM];
            let mut ok = true;
            for (k, (s, ks)) in SCALES.iter().zip(&per_scale).enumerate() {
                let Some(c) = ks[i] else {
                    ok = false;
                    break;
                };
                let l = s * voxel_mm;
                f[2 * k] = c.mean() * l;
                f[2 * k + 1] = c.gauss() * l * l;
            }
            if ok {
                points.push(*p);
                features.push(f);
            }
        }
        if points.len() < MIN_NEIGHBOURS + 1 {
            return Err(Error::invalid(
                "cloud",
                format!(
                    "curvature is undetermined at all but {} of {} points",
                    points.len(),
                    cloud.len()
                ),
            ));
        }
        let tree = KdTree::new(&points)?;
        Ok(CurvatureCloud {
            points,
            features,
            tree,
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Eq. 28 on the features.
fn feature_distance(a: &[f64; FEATURE_DIM], b: &[f64; FEATURE_DIM]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

/// Registers the moved cloud `source` to the fixed `target` from the start `seed` (`000`).
pub fn curvature_registration(
    source: &CurvatureCloud,
    target: &CurvatureCloud,
    p: &CurvatureParams,
) -> Result<CurvatureResult> {
    let v = p.voxel_mm;
    if !(v.is_finite() && v > 0.0) {
        return Err(Error::param("voxel_mm", v, "must be a positive length"));
    }
    // first iteration: N random moved points, each matched over the whole fixed cloud
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let n = p.first_points.clamp(3, source.len());
    let chosen = sample(&mut rng, source.len(), n).into_vec();
    let ftree: ImmutableKdTree<f64, u32, FEATURE_DIM, 32> =
        ImmutableKdTree::new_from_slice(&target.features);
    let one = NonZeroUsize::MIN;
    let (src, tgt): (Vec<Point3>, Vec<Point3>) = chosen
        .par_iter()
        .map(|&i| {
            let j = ftree.nearest_n::<Manhattan>(&source.features[i], one)[0].item as usize;
            (source.points[i], target.points[j])
        })
        .unzip();
    let first = ransac_matches(
        &src,
        &tgt,
        &GlobalParams {
            voxel_mm: v,
            seed: p.seed,
            ..GlobalParams::default()
        },
    )?;
    let mut t = first.target_from_source;
    let min_valid = ((p.min_valid_share * source.len() as f64).ceil() as usize).max(3);
    let (mut matched, mut mean_distance_mm) = (0, f64::INFINITY);
    let mut iterations = 1;
    for i in 1..=p.iterations {
        let r = (p.r0_factor * v * (-p.decay * (i - 1) as f64).exp()).max(p.r_min_factor * v);
        let pairs: Vec<(Point3, Point3, f64)> = source
            .points
            .par_iter()
            .zip(source.features.par_iter())
            .filter_map(|(m, fm)| {
                let q = t * m;
                target
                    .tree
                    .within(&q, r)
                    .into_iter()
                    .map(|(j, d)| (feature_distance(fm, &target.features[j]), j, d))
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                    .map(|(_, j, d)| (target.points[j], *m, d))
            })
            .collect();
        iterations = i + 1;
        if pairs.len() < min_valid {
            return Err(Error::Numerical {
                what: "curvature registration",
                message: format!(
                    "stuck at iteration {}: {} of {} moved points have a fixed point within \
                     {r:.1} mm (need {min_valid})",
                    i + 1,
                    pairs.len(),
                    source.len()
                ),
            });
        }
        let a: Vec<Point3> = pairs.iter().map(|x| x.0).collect();
        let b: Vec<Point3> = pairs.iter().map(|x| x.1).collect();
        let next = point_pair_registration(&a, &b, false)?.a_from_b;
        let step = next * t.inverse();
        t = next;
        matched = pairs.len();
        mean_distance_mm = pairs.iter().map(|x| x.2).sum::<f64>() / matched as f64;
        let settled = r <= p.r_min_factor * v + 1e-9
            && step.rotation.angle() < 1e-4
            && step.translation.vector.norm() < 1e-3 * v;
        if settled {
            break;
        }
    }
    Ok(CurvatureResult {
        target_from_source: t,
        matched,
        mean_distance_mm,
        first_matches: first.matches,
        first_inliers: first.inliers,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::downsample::leaf_centroids;
    use crate::cloud::normals::{estimate_normals, Orientation};
    use crate::geometry::rotation::from_axis_angle;

    fn sphere(r: f64, n: usize) -> PointCloud {
        // Fibonacci sphere with exact outward normals
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let rr = (1.0 - z * z).sqrt();
            let th = golden * i as f64;
            let u = Vector3::new(rr * th.cos(), rr * th.sin(), z);
            pts.push(Point3::from(u * r));
            nrm.push(u);
        }
        let mut c = PointCloud::from_points(pts);
        c.normals = Some(nrm);
        c
    }

    #[test]
    fn sphere_and_cylinder_curvatures_match_the_analytic_values() {
        let c = sphere(50.0, 20_000);
        let k = principal_curvatures(&c, 8.0).unwrap();
        for x in k.iter().take(2000) {
            let x = x.unwrap();
            assert!(
                (x.k1 - 0.02).abs() < 2e-4 && (x.k2 - 0.02).abs() < 2e-4,
                "{x:?}"
            );
        }
        // cylinder of radius 30 along z: k1 = 1/30, k2 = 0; inward normals flip the sign
        let (mut pts, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..200 {
            for j in 0..100 {
                let th = i as f64 / 200.0 * std::f64::consts::TAU;
                let u = Vector3::new(th.cos(), th.sin(), 0.0);
                pts.push(Point3::from(u * 30.0 + Vector3::z() * (j as f64)));
                nrm.push(u);
            }
        }
        let mut cyl = PointCloud::from_points(pts);
        cyl.normals = Some(nrm.clone());
        let k = principal_curvatures(&cyl, 6.0).unwrap();
        let mid = &k[100 * 100 + 50];
        let mid = mid.unwrap();
        assert!((mid.k1 - 1.0 / 30.0).abs() < 5e-4, "{mid:?}");
        assert!(mid.k2.abs() < 5e-4, "{mid:?}");
        assert!(mid.gauss().abs() < 2e-5);
        cyl.normals = Some(nrm.iter().map(|n| -n).collect());
        let inv = principal_curvatures(&cyl, 6.0).unwrap()[100 * 100 + 50].unwrap();
        assert!(
            (inv.k2 + 1.0 / 30.0).abs() < 5e-4 && inv.k1.abs() < 5e-4,
            "{inv:?}"
        );
    }

    #[test]
    fn curvature_needs_normals_neighbours_and_a_radius() {
        let mut c = sphere(50.0, 500);
        assert!(principal_curvatures(&c, 0.0).is_err());
        assert!(principal_curvatures(&c, f64::NAN).is_err());
        // a radius smaller than the spacing: no neighbours, every point undetermined
        assert!(principal_curvatures(&c, 0.1)
            .unwrap()
            .iter()
            .all(|k| k.is_none()));
        assert!(CurvatureCloud::new(&c, 0.01).is_err());
        c.normals = None;
        assert!(principal_curvatures(&c, 10.0).is_err());
    }

    #[test]
    fn registers_an_ellipsoid_with_bumps_from_any_pose() {
        // a bumpy ellipsoid: curvature differs from place to place
        let base = sphere(1.0, 12_000);
        let f = |u: &Vector3| {
            let bump =
                1.0 + 0.08 * (3.0 * u.x).sin() * (2.0 * u.y).cos() + 0.05 * (4.0 * u.z).sin();
            Vector3::new(90.0 * u.x, 70.0 * u.y, 60.0 * u.z) * bump
        };
        let pts: Vec<Point3> = base
            .points
            .iter()
            .map(|q| Point3::from(f(&q.coords)))
            .collect();
        let mut cloud = PointCloud::from_points(pts);
        cloud = leaf_centroids(&cloud, 3.0).unwrap();
        cloud.normals = Some(estimate_normals(&cloud, 20, Orientation::Outward).unwrap());
        let target = CurvatureCloud::new(&cloud, 3.0).unwrap();
        // the moved cloud: the part with x > -20, turned 120° and shifted
        let truth = Iso3::from_parts(
            nalgebra::Translation3::new(40.0, -250.0, 300.0),
            from_axis_angle(&Vector3::new(0.3, 1.0, -0.4), 2.1).unwrap(),
        );
        let keep: Vec<bool> = cloud.points.iter().map(|q| q.x > -20.0).collect();
        let part = cloud.filter(&keep).transformed(&truth.inverse());
        let source = CurvatureCloud::new(&part, 3.0).unwrap();
        let p = CurvatureParams::default();
        let r = curvature_registration(&source, &target, &p).unwrap();
        let err = r.target_from_source * truth.inverse();
        assert!(err.rotation.angle().to_degrees() < 3.0, "{r:?}");
        assert!(err.translation.vector.norm() < 5.0, "{r:?}");
        // same seed, same answer
        let again = curvature_registration(&source, &target, &p).unwrap();
        assert_eq!(again.target_from_source, r.target_from_source);
    }
}
