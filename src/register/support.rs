//! How a reconstructed point moves when the views it came from are off: for each view that
//! supports the point, the map from that view's error (the displacement `e_j` of its ray
//! through the point) to the point's own displacement, `δp = Σ_j C_j e_j`.
//!
//! A depth camera measures the point: it moves with the views that saw it, each weighted as the
//! fusion weighs its pixels (`C_j = w_j I`). The stereo triangulates it: a patch stays on the ray
//! of the view its depth was polished in (the one that faces it most squarely, `f`) and takes the
//! depth at which the other views agree with it, each as strongly as its image moves along that
//! ray. Linearised, with `d_j` view `j`'s ray direction, `P_j = I − d_j d_jᵀ`, `w_j = 1/z_j²`,
//! `g = Σ_{j≠f} w_j P_j d_f` and `S = d_fᵀ g`:
//!
//! `C_f = I − d_f gᵀ / S`, `C_j = d_f (w_j P_j d_f)ᵀ / S`.
//!
//! A displacement common to every view moves the point with it (`Σ C_j = I`); the views'
//! disagreement moves it along the front ray, amplified by about depth / baseline. Which views
//! supported a patch is the stereo's own when the cloud came from it in the same run
//! ([`PatchViews`], [`matched`]: the patch's reference and the views photo-consistent with it;
//! a leaf centroid of several patches moves with their mean, [`pooled`]);
//! otherwise it is recomputed ([`stereo`]): the views that see the point within the stereo's
//! largest angle ([`STEREO_MAX_ANGLE_DEG`]), occlusions not modelled.

use nalgebra::Matrix3;

use crate::cloud::kdtree::KdTree;
use crate::geometry::{Point3, Vector3};
use crate::Result;

/// The largest angle between a patch normal and a supporting view's direction: the stereo's
/// default (`MvsParams::max_angle_deg`).
pub const STEREO_MAX_ANGLE_DEG: f64 = 60.0;

/// One view's share in a point's displacement: `δp += map · e_view`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    pub view: usize,
    pub map: Matrix3<f64>,
}

/// A view that sees a point: its index, the fusion's weight (normalised over the point's views)
/// and the cosine between the point's outward normal and the direction to the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    pub view: usize,
    pub weight: f64,
    pub cos: f64,
}

/// A measured point (depth camera): it moves with each view by that view's weight.
pub fn measured(seen: &[Seen]) -> Vec<Support> {
    seen.iter()
        .map(|s| Support {
            view: s.view,
            map: Matrix3::identity() * s.weight,
        })
        .collect()
}

/// The views the stereo matched each patch in (capture frame indices, the reference first),
/// found for a point of the registered cloud by its nearest patch centre (base frame).
pub struct PatchViews {
    tree: KdTree,
    views: Vec<Vec<usize>>,
    reach_mm: f64,
}

impl PatchViews {
    /// Patches at `centres` with their views; a point farther than `reach_mm` from every
    /// centre has none (it did not come from these patches). Errors when the two lists differ
    /// in length, on no patches, a non-finite centre or a patch without views.
    pub fn new(centres: &[Point3], views: Vec<Vec<usize>>, reach_mm: f64) -> Result<Self> {
        if centres.len() != views.len() {
            return Err(crate::Error::invalid(
                "patch views",
                format!("{} centres but {} view lists", centres.len(), views.len()),
            ));
        }
        if let Some(i) = views.iter().position(Vec::is_empty) {
            return Err(crate::Error::invalid(
                "patch views",
                format!("patch {i} has no view"),
            ));
        }
        if !(reach_mm.is_finite() && reach_mm > 0.0) {
            return Err(crate::Error::param(
                "reach_mm",
                reach_mm,
                "must be a positive number of mm",
            ));
        }
        Ok(PatchViews {
            tree: KdTree::new(centres)?,
            views,
            reach_mm,
        })
    }

    /// The views of the patch nearest to `p`, if one lies within reach.
    pub fn of(&self, p: &Point3) -> Option<&[usize]> {
        self.tree
            .nearest_within(p, self.reach_mm)
            .map(|(i, _)| self.views[i].as_slice())
    }

    /// The views of every patch within `pool_mm` of `p` (in patch order), or of the nearest
    /// within reach when none is that near: the patches a leaf centroid at `p` averaged.
    pub fn near(&self, p: &Point3, pool_mm: f64) -> Vec<&[usize]> {
        let mut pooled: Vec<usize> = if pool_mm > 0.0 {
            self.tree
                .within(p, pool_mm)
                .into_iter()
                .map(|n| n.0)
                .collect()
        } else {
            Vec::new()
        };
        if pooled.is_empty() {
            return self.of(p).into_iter().collect();
        }
        pooled.sort_unstable();
        pooled.iter().map(|&i| self.views[i].as_slice()).collect()
    }
}

/// The radius of the sphere with the volume of a `leaf_mm` cube: how far from a leaf centroid
/// the points it averaged lie, on average over the leaf's shape.
pub fn leaf_pool_mm(leaf_mm: f64) -> f64 {
    leaf_mm * (3.0 / (4.0 * std::f64::consts::PI)).cbrt()
}

impl std::fmt::Debug for PatchViews {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PatchViews({} patches)", self.views.len())
    }
}

/// A stereo point `p` matched in `views` (its patch's: the reference, whose ray it lies on,
/// first; cameras at `centres`): triangulated from them. Views not among `centres` are left
/// out.
pub fn matched(p: &Point3, views: &[usize], centres: &[Point3]) -> Vec<Support> {
    let known: Vec<usize> = views
        .iter()
        .copied()
        .filter(|&v| v < centres.len())
        .collect();
    match known.split_first() {
        Some((&front, others)) => triangulated(p, front, others, centres),
        None => Vec::new(),
    }
}

/// A point `p` averaged from several stereo patches (a leaf centroid of the cloud), each matched
/// in its `patches` views: it moves by their mean displacement, so its maps are the mean of the
/// patches' [`matched`] maps, one per view. Patches of different reference views err apart,
/// and their average is bent less than any one of them.
pub fn pooled(p: &Point3, patches: &[&[usize]], centres: &[Point3]) -> Vec<Support> {
    let share = 1.0 / patches.len().max(1) as f64;
    let mut out: Vec<Support> = Vec::new();
    for views in patches {
        for s in matched(p, views, centres) {
            match out.iter_mut().find(|o| o.view == s.view) {
                Some(o) => o.map += s.map * share,
                None => out.push(Support {
                    view: s.view,
                    map: s.map * share,
                }),
            }
        }
    }
    out
}

/// A triangulated point `p` seen by `seen` (cameras at `centres`, base frame): the views within
/// [`STEREO_MAX_ANGLE_DEG`] triangulate it from the most squarely facing one's ray. With fewer
/// than two such views, or rays too near parallel to fix a depth, the point is taken as moving
/// with the front view alone.
pub fn stereo(p: &Point3, seen: &[Seen], centres: &[Point3]) -> Vec<Support> {
    let min_cos = STEREO_MAX_ANGLE_DEG.to_radians().cos();
    let used: Vec<&Seen> = seen.iter().filter(|s| s.cos >= min_cos).collect();
    let Some(front) = used
        .iter()
        .copied()
        .max_by(|a, b| a.cos.total_cmp(&b.cos).then(b.view.cmp(&a.view)))
    else {
        return measured(seen);
    };
    let others: Vec<usize> = used
        .iter()
        .map(|s| s.view)
        .filter(|&v| v != front.view)
        .collect();
    triangulated(p, front.view, &others, centres)
}

/// The maps of a point `p` on the ray of view `front`, its depth fixed by views `others`
/// (cameras at `centres`), as the module docs derive them.
pub fn triangulated(
    p: &Point3,
    front: usize,
    others: &[usize],
    centres: &[Point3],
) -> Vec<Support> {
    let ray = |v: usize| -> (Vector3, f64) {
        let d = p - centres[v];
        let z = d.norm();
        (d / z.max(1e-12), z)
    };
    let (d_f, _) = ray(front);
    let mut g = Vector3::zeros();
    let mut weight_sum = 0.0;
    let across: Vec<(usize, Vector3)> = others
        .iter()
        .map(|&j| {
            let (d_j, z_j) = ray(j);
            let w = 1.0 / (z_j * z_j).max(1e-12);
            // w_j P_j d_f
            let u = (d_f - d_j * d_j.dot(&d_f)) * w;
            g += u;
            weight_sum += w;
            (j, u)
        })
        .collect();
    let s = d_f.dot(&g);
    // parallel rays (or none): no depth from the others, the point moves with its front view
    if across.is_empty() || s <= 1e-6 * weight_sum {
        return vec![Support {
            view: front,
            map: Matrix3::identity(),
        }];
    }
    let mut out = Vec::with_capacity(across.len() + 1);
    out.push(Support {
        view: front,
        map: Matrix3::identity() - d_f * g.transpose() / s,
    });
    out.extend(across.into_iter().map(|(j, u)| Support {
        view: j,
        map: d_f * u.transpose() / s,
    }));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two or three cameras 350 mm from a point, a baseline of `b` mm between the first two.
    fn cameras(b: f64) -> (Point3, Vec<Point3>) {
        let p = Point3::new(0.0, 0.0, 0.0);
        let c = vec![
            Point3::new(0.0, 0.0, 350.0),
            Point3::new(b, 0.0, 350.0),
            Point3::new(0.0, -b, 350.0),
        ];
        (p, c)
    }

    /// The least-squares depth on the front ray after every ray moved: the point the maps
    /// predict, found directly.
    fn retriangulate(p: &Point3, c: &[Point3], e: &[Vector3]) -> Point3 {
        let d: Vec<Vector3> = c.iter().map(|ci| (p - ci).normalize()).collect();
        // front ray moved by e_0: p0 + t d_0; the others' rays through p + e_j along d_j
        let p0 = p + e[0];
        let (mut num, mut den) = (0.0, 0.0);
        for j in 1..c.len() {
            let w = 1.0 / (p - c[j]).norm_squared();
            let pj = Matrix3::identity() - d[j] * d[j].transpose();
            let a = pj * d[0];
            let r = pj * (p + e[j] - p0);
            num += w * a.dot(&r);
            den += w * a.dot(&a);
        }
        p0 + d[0] * (num / den)
    }

    #[test]
    fn the_maps_predict_the_retriangulated_point() {
        let (p, c) = cameras(60.0);
        let e = [
            Vector3::new(0.02, -0.01, 0.03),
            Vector3::new(-0.015, 0.02, 0.0),
            Vector3::new(0.01, 0.01, -0.02),
        ];
        let s = triangulated(&p, 0, &[1, 2], &c);
        let predicted: Vector3 = s.iter().map(|x| x.map * e[x.view]).sum();
        let direct = retriangulate(&p, &c, &e) - p;
        assert!(
            (predicted - direct).norm() < 1e-9,
            "{predicted:?} vs {direct:?}"
        );
    }

    #[test]
    fn a_common_displacement_moves_the_point_with_it() {
        let (p, c) = cameras(40.0);
        let s = triangulated(&p, 0, &[1, 2], &c);
        let sum: Matrix3<f64> = s.iter().map(|x| x.map).sum();
        assert!((sum - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn disagreement_is_amplified_by_depth_over_baseline() {
        // view 1 off by 0.1 mm across its ray in the baseline's direction: the point slides
        // along the front ray by about 0.1 · z / b
        let p = Point3::origin();
        for b in [20.0, 80.0] {
            let c = vec![Point3::new(0.0, 0.0, 350.0), Point3::new(b, 0.0, 350.0)];
            let s = triangulated(&p, 0, &[1], &c);
            let e = Vector3::new(0.1, 0.0, 0.0);
            let dp = s[1].map * e;
            let expected = 0.1 * 350.0 / b;
            assert!(
                (dp.norm() / expected - 1.0).abs() < 0.02,
                "baseline {b}: {} vs {expected}",
                dp.norm()
            );
        }
    }

    #[test]
    fn the_stereo_uses_views_within_its_angle_and_falls_back_without_a_baseline() {
        let (p, c) = cameras(60.0);
        let seen = |cos: [f64; 3]| -> Vec<Seen> {
            (0..3)
                .map(|v| Seen {
                    view: v,
                    weight: 1.0 / 3.0,
                    cos: cos[v],
                })
                .collect()
        };
        // view 2 grazes the patch: left out; view 1 faces it most: the front
        let s = stereo(&p, &seen([0.9, 0.95, 0.3]), &c);
        assert_eq!(s.iter().map(|x| x.view).collect::<Vec<_>>(), vec![1, 0]);
        // a single view within the angle: it alone moves the point
        let s = stereo(&p, &seen([0.9, 0.4, 0.3]), &c);
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].view, s[0].map), (0, Matrix3::identity()));
        // none within it: measured by the fusion's weights
        let s = stereo(&p, &seen([0.3, 0.4, 0.2]), &c);
        assert_eq!(s, measured(&seen([0.3, 0.4, 0.2])));
        // the default of the stereo this module assumes
        assert_eq!(
            crate::reconstruct::mvs::MvsParams::default().max_angle_deg,
            STEREO_MAX_ANGLE_DEG
        );
    }

    #[test]
    fn the_stereos_own_views_triangulate_from_the_reference_and_reach_only_near_patches() {
        let (p, c) = cameras(60.0);
        let pv = PatchViews::new(
            &[p, p + Vector3::new(0.0, 0.0, 20.0)],
            vec![vec![2, 0], vec![1]],
            1.0,
        )
        .unwrap();
        // the nearest patch's views, the reference first: view 2's ray holds the point
        let near = pv.of(&(p + Vector3::new(0.3, 0.0, 0.0))).unwrap();
        assert_eq!(near, &[2, 0]);
        assert_eq!(matched(&p, near, &c), triangulated(&p, 2, &[0], &c));
        // a lone view moves the point alone; a point off every patch has none
        assert_eq!(pv.of(&(p + Vector3::new(0.0, 0.0, 20.5))).unwrap(), &[1]);
        assert!(pv.of(&(p + Vector3::new(5.0, 0.0, 0.0))).is_none());
        // a view the capture does not have is left out
        assert_eq!(matched(&p, &[7, 2, 0], &c), triangulated(&p, 2, &[0], &c));
        assert!(matched(&p, &[9], &c).is_empty());
        // malformed lists are refused by name
        let e = PatchViews::new(&[p], vec![], 1.0).unwrap_err().to_string();
        assert!(e.contains("1 centres but 0 view lists"), "{e}");
        let e = PatchViews::new(&[p], vec![vec![]], 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("patch 0 has no view"), "{e}");
        assert!(PatchViews::new(&[p], vec![vec![0]], f64::NAN).is_err());
    }

    #[test]
    fn a_leaf_centroid_moves_with_the_mean_of_the_patches_it_averaged() {
        let (p, c) = cameras(60.0);
        let pv = PatchViews::new(
            &[
                p,
                p + Vector3::new(0.5, 0.0, 0.0),
                p + Vector3::new(9.0, 0.0, 0.0),
            ],
            vec![vec![0, 1], vec![2, 0], vec![1]],
            3.0,
        )
        .unwrap();
        // the two patches within the pool, in patch order; none near: the nearest within reach
        assert_eq!(pv.near(&p, 1.0), vec![&[0, 1][..], &[2, 0][..]]);
        assert_eq!(
            pv.near(&(p + Vector3::new(7.0, 0.0, 0.0)), 1.0),
            vec![&[1][..]]
        );
        assert_eq!(pv.near(&p, 0.0), vec![&[0, 1][..]]);
        assert!(pv.near(&(p + Vector3::new(0.0, 30.0, 0.0)), 1.0).is_empty());
        // one map per view, the mean of the patches' own: any common error moves it whole,
        // and a view's error moves it by the mean of what it does to each patch
        let a = matched(&p, &[0, 1], &c);
        let b = matched(&p, &[2, 0], &c);
        let s = pooled(&p, &[&[0, 1], &[2, 0]], &c);
        assert_eq!(s.iter().map(|x| x.view).collect::<Vec<_>>(), vec![0, 1, 2]);
        let of = |v: &[Support], i: usize| {
            v.iter()
                .find(|x| x.view == i)
                .map_or(Matrix3::zeros(), |x| x.map)
        };
        for i in 0..3 {
            assert!((of(&s, i) - (of(&a, i) + of(&b, i)) / 2.0).norm() < 1e-12);
        }
        let sum: Matrix3<f64> = s.iter().map(|x| x.map).sum();
        assert!((sum - Matrix3::identity()).norm() < 1e-9);
        // a single patch is its own triangulation
        assert_eq!(pooled(&p, &[&[0, 1]], &c), a);
        // the pool of a 2 mm leaf holds a sphere of the leaf's volume
        let r = leaf_pool_mm(2.0);
        assert!((4.0 / 3.0 * std::f64::consts::PI * r.powi(3) - 8.0).abs() < 1e-9);
    }
}
