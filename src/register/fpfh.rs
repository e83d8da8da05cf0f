//! Fast point feature histograms (Rusu, Blodow & Beetz 2009): for each point, histograms of the
//! Darboux-frame angles (α, φ, θ) to its neighbours within a radius (SPFH), then the FPFH as its
//! own SPFH plus the distance-weighted mean of its neighbours' SPFHs. 3 × 11 bins, each
//! histogram summing to 100, as PCL and Open3D compute them.

use rayon::prelude::*;

use crate::cloud::{KdTree, PointCloud};
use crate::geometry::Vector3;
use crate::{Error, Result};

/// Bins per angle.
pub const BINS: usize = 11;
/// Length of a feature.
pub const DIM: usize = 3 * BINS;

/// One feature per point of `cloud` (which must have normals), over neighbours within
/// `radius_mm`. Points with no neighbour get a zero feature.
pub fn fpfh(cloud: &PointCloud, radius_mm: f64) -> Result<Vec<[f32; DIM]>> {
    cloud.require_points("cloud", 2)?;
    let normals = cloud.require_normals("cloud", "FPFH")?;
    if !(radius_mm.is_finite() && radius_mm > 0.0) {
        return Err(Error::param(
            "radius_mm",
            radius_mm,
            "must be a positive length",
        ));
    }
    let tree = KdTree::new(&cloud.points)?;
    let neighbours: Vec<Vec<(usize, f64)>> = cloud
        .points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            tree.within(p, radius_mm)
                .into_iter()
                .filter(|&(j, d)| j != i && d > 0.0)
                .collect()
        })
        .collect();
    let spfh: Vec<[f32; DIM]> = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0f32; DIM];
            let nb = &neighbours[i];
            if nb.is_empty() {
                return h;
            }
            for &(j, _) in nb {
                let (a, f, t) = pair_features(
                    &cloud.points[i].coords,
                    &normals[i],
                    &cloud.points[j].coords,
                    &normals[j],
                );
                h[bin((a + 1.0) / 2.0)] += 1.0;
                h[BINS + bin((f + 1.0) / 2.0)] += 1.0;
                h[2 * BINS + bin((t + std::f64::consts::PI) / (2.0 * std::f64::consts::PI))] += 1.0;
            }
            let s = 100.0 / nb.len() as f32;
            h.iter_mut().for_each(|v| *v *= s);
            h
        })
        .collect();
    Ok((0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let mut f = spfh[i];
            let nb = &neighbours[i];
            if nb.is_empty() {
                return f;
            }
            let mut acc = [0f32; DIM];
            for &(j, d) in nb {
                let w = (1.0 / d) as f32;
                for (a, v) in acc.iter_mut().zip(&spfh[j]) {
                    *a += w * v;
                }
            }
            let k = nb.len() as f32;
            for (x, a) in f.iter_mut().zip(acc) {
                *x += a / k;
            }
            // renormalise each histogram to sum 100
            for b in 0..3 {
                let s: f32 = f[b * BINS..(b + 1) * BINS].iter().sum();
                if s > 0.0 {
                    f[b * BINS..(b + 1) * BINS]
                        .iter_mut()
                        .for_each(|v| *v *= 100.0 / s);
                }
            }
            f
        })
        .collect())
}

fn bin(t: f64) -> usize {
    ((t * BINS as f64).floor().max(0.0) as usize).min(BINS - 1)
}

/// (α, φ, θ) of a point pair in the Darboux frame of the point whose normal makes the smaller
/// angle with the connecting line (PCL's `computePairFeatures`).
fn pair_features(p1: &Vector3, n1: &Vector3, p2: &Vector3, n2: &Vector3) -> (f64, f64, f64) {
    let mut d = p2 - p1;
    let len = d.norm();
    d /= len;
    let (mut ns, mut nt) = (n1, n2);
    if n1.dot(&d).abs().acos() > n2.dot(&d).abs().acos() {
        // use the second point as the source; the line flips
        (ns, nt) = (n2, n1);
        d = -d;
    }
    let u = *ns;
    let v = match u.cross(&d).try_normalize(1e-12) {
        Some(v) => v,
        None => return (0.0, u.dot(&d), 0.0),
    };
    let w = u.cross(&v);
    (v.dot(nt), u.dot(&d), w.dot(nt).atan2(u.dot(nt)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Iso3;
    use crate::mesh::uv_sphere;

    #[test]
    fn features_are_rigid_invariant_and_normalised() {
        let m = uv_sphere(crate::geometry::Point3::origin(), 30.0, 20, 40);
        let mut c = m.sample_surface(3000, 2).unwrap();
        c.normals = Some(
            crate::cloud::normals::estimate_normals(
                &c,
                12,
                crate::cloud::normals::Orientation::Outward,
            )
            .unwrap(),
        );
        let f = fpfh(&c, 8.0).unwrap();
        let t = Iso3::new(Vector3::new(10.0, -40.0, 7.0), Vector3::new(0.4, 0.3, -1.0));
        let g = fpfh(&c.transformed(&t), 8.0).unwrap();
        // a neighbour right on the radius may fall in or out after rounding: nearly all
        // features stay put, none moves far
        let moved: Vec<f32> = f
            .iter()
            .zip(&g)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum())
            .collect();
        let still = moved.iter().filter(|&&d| d < 0.5).count() as f64 / moved.len() as f64;
        assert!(still > 0.99, "only {still} of features unchanged");
        assert!(moved.iter().all(|&d| d < 20.0));
        for a in &f {
            for k in 0..3 {
                let s: f32 = a[k * BINS..(k + 1) * BINS].iter().sum();
                assert!((s - 100.0).abs() < 1e-2 || s == 0.0);
            }
        }
    }
}
