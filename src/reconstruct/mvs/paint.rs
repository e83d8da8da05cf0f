//! A colour the stereo's cells are too coarse for, painted on its surface at pixel resolution.
//!
//! The stereo keeps about one patch per cell (two pixels at half resolution, 3–4 mm on a head at
//! 600 mm), so a drawn mark's 4 mm lines get a patch or two across and a few dozen along the
//! whole mark, too few for the mark extraction, where an RGB-D frame has a point per pixel. Here
//! each view's pixels of the wanted colour are cast onto the plane of the patch nearest the
//! camera at that pixel (the finished patches splatted into the view as a z-buffer, those facing
//! away left out), and kept where another view sees the colour at that place too. A painted
//! point is colour, not surface: the cloud marks it (`PAINTED`), the registration finds the mark
//! with it and leaves it out of the surface it fits and of the error budget. What painting cannot
//! do is colour surface the stereo did not reconstruct: a line seen well by fewer views than a
//! patch needs stays unpainted.

use rayon::prelude::*;

use super::patch::Patch;
use super::views::View;
use crate::geometry::Point3;

/// A pixel of the wanted colour placed on the stereo's surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Painted {
    pub point: Point3,
    pub colour: [u8; 3],
    /// Index of the patch whose plane it lies on.
    pub patch: usize,
}

/// Steepest view of a patch's plane a pixel is cast at (cosine of 75°): a grazing ray's
/// intersection slides far along the plane for a small error in it.
const MIN_COS: f64 = 0.26;

/// How far (pixels) from a painted point's image in another view a pixel of the colour
/// confirms it: a pixel of pose disagreement either way.
const CONFIRM_PX: isize = 1;

/// Every pixel of every view for which `wanted` holds, on the plane of the nearest patch facing
/// that view within `splat_px` pixels of it (`max_angle` radians: the stereo's own limit of a
/// view's angle to a patch), kept where another view facing that patch sees the colour there
/// too (within a pixel): where the surface under the colour was not reconstructed, the pixel
/// lands on whatever patch is nearest, off the colour's true place, and the other views see
/// something else there. Views with no such pixel cost one pass over their pixels.
/// Deterministic: views in order, pixels row by row.
pub fn paint(
    views: &[View],
    patches: &[Patch],
    splat_px: usize,
    max_angle: f64,
    wanted: &(dyn Fn([u8; 3]) -> bool + Sync),
) -> Vec<Painted> {
    let colour: Vec<Vec<bool>> = views
        .par_iter()
        .map(|v| {
            (0..v.rgb.len())
                .map(|j| wanted(v.rgb[j]) && v.mask.as_ref().is_none_or(|m| m[j]))
                .collect()
        })
        .collect();
    let cos_max = max_angle.cos();
    let faces = |v: &View, a: &Patch| {
        let to_cam = v.centre - a.centre;
        let dist = to_cam.norm();
        dist > 0.0 && to_cam.dot(&a.normal) >= dist * cos_max
    };
    let seen_in = |j: usize, q: &Painted| {
        let v = &views[j];
        if !faces(v, &patches[q.patch]) {
            return false;
        }
        let Some((u, y)) = v.project(&q.point) else {
            return false;
        };
        let (cu, cv) = (u.round() as isize, y.round() as isize);
        (-CONFIRM_PX..=CONFIRM_PX).any(|dy| {
            (-CONFIRM_PX..=CONFIRM_PX).any(|dx| {
                let (x, yy) = (cu + dx, cv + dy);
                x >= 0
                    && yy >= 0
                    && (x as usize) < v.width
                    && (yy as usize) < v.height
                    && colour[j][yy as usize * v.width + x as usize]
            })
        })
    };
    (0..views.len())
        .into_par_iter()
        .map(|i| {
            paint_view(&views[i], &colour[i], patches, splat_px, &faces)
                .into_iter()
                .filter(|q| (0..views.len()).any(|j| j != i && seen_in(j, q)))
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .concat()
}

/// The pixels of the colour in one view, each on the plane of the nearest facing patch.
fn paint_view(
    v: &View,
    colour: &[bool],
    patches: &[Patch],
    splat_px: usize,
    faces: &(dyn Fn(&View, &Patch) -> bool + Sync),
) -> Vec<Painted> {
    if !colour.contains(&true) {
        return Vec::new();
    }
    let (w, h) = (v.width, v.height);
    // the z-buffer of the patches facing the view, each splatted over a disc of `splat_px`
    let mut depth = vec![f64::INFINITY; w * h];
    let mut owner = vec![usize::MAX; w * h];
    let r = splat_px as isize;
    for (k, a) in patches.iter().enumerate() {
        if !faces(v, a) {
            continue;
        }
        let Some((u, y)) = v.project(&a.centre) else {
            continue;
        };
        let z = v.depth(&a.centre);
        let (cu, cv) = (u.round() as isize, y.round() as isize);
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, yy) = (cu + dx, cv + dy);
                if dx * dx + dy * dy > r * r
                    || x < 0
                    || yy < 0
                    || x >= w as isize
                    || yy >= h as isize
                {
                    continue;
                }
                let j = yy as usize * w + x as usize;
                if z < depth[j] {
                    depth[j] = z;
                    owner[j] = k;
                }
            }
        }
    }
    (0..w * h)
        .filter(|&j| colour[j])
        .filter_map(|j| {
            let a = patches.get(owner[j])?;
            let ray = v.ray((j % w) as f64, (j / w) as f64);
            let cos = -ray.dot(&a.normal);
            if cos < MIN_COS {
                return None;
            }
            let t = (a.centre - v.centre).dot(&a.normal) / ray.dot(&a.normal);
            (t > 0.0).then(|| Painted {
                point: v.centre + ray * t,
                colour: v.rgb[j],
                patch: owner[j],
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::geometry::{Iso3, Vector3};

    const VIOLET: [u8; 3] = [110, 40, 160];

    /// A camera at `(x, 0, 500)` looking down the base's −z (f = 100 px: 5 mm a pixel at
    /// 500 mm), rendering the plane z = `z` grey with violet where `ink(x, y)` says so.
    fn view(x: f64, z: f64, ink: &dyn Fn(f64, f64) -> bool) -> View {
        let (w, h) = (80, 60);
        let k = Intrinsics {
            width: w as u32,
            height: h as u32,
            fx: 100.0,
            fy: 100.0,
            cx: 40.0,
            cy: 30.0,
            distortion: [0.0; 5],
        };
        let base_from_cam = Iso3::from_parts(
            nalgebra::Translation3::new(x, 0.0, 500.0),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let blank = View::new(w, h, vec![[0; 3]; w * h], &k, base_from_cam.inverse());
        let rgb = (0..w * h)
            .map(|j| {
                let ray = blank.ray((j % w) as f64, (j / w) as f64);
                let p = blank.centre + ray * ((z - blank.centre.z) / ray.z);
                if ink(p.x, p.y) {
                    VIOLET
                } else {
                    [150, 150, 150]
                }
            })
            .collect();
        View::new(w, h, rgb, &k, base_from_cam.inverse())
    }

    fn plane_patches(z: f64, normal: Vector3) -> Vec<Patch> {
        // one patch every 10 mm (2 px at 500 mm)
        (-25..=25)
            .flat_map(|i| (-15..=15).map(move |j| (i, j)))
            .map(|(i, j)| Patch {
                centre: Point3::new(i as f64 * 10.0, j as f64 * 10.0, z),
                normal,
                views: vec![0, 1],
                score: 0.1,
            })
            .collect()
    }

    fn violet(c: [u8; 3]) -> bool {
        c == VIOLET
    }

    /// A 16 mm stripe along y at x ∈ [−8, 8].
    fn stripe(x: f64, _: f64) -> bool {
        x.abs() < 8.0
    }

    #[test]
    fn the_colour_lands_on_the_surface_where_it_is_and_each_view_paints_it() {
        let views = [view(0.0, 5.0, &stripe), view(60.0, 5.0, &stripe)];
        let patches = plane_patches(5.0, Vector3::z());
        let painted = paint(&views, &patches, 2, 1.2, &violet);
        // the stripe's 3 columns × 60 rows in each view
        assert!(painted.len() >= 2 * 150, "{}", painted.len());
        for q in &painted {
            assert!((q.point.z - 5.0).abs() < 1e-9, "{q:?}");
            assert!(q.point.x.abs() < 8.0 + 2.5, "{q:?}");
            assert_eq!(q.colour, VIOLET);
            assert!((patches[q.patch].centre - q.point).xy().norm() < 15.0);
        }
    }

    #[test]
    fn the_nearest_facing_patch_owns_a_pixel_and_none_is_painted_without_one() {
        let views = [view(0.0, 50.0, &stripe), view(60.0, 50.0, &stripe)];
        // a surface 50 mm nearer the cameras in front of the first, and one facing away nearer
        // still: the pixels land on the nearer facing one
        let mut patches = plane_patches(0.0, Vector3::z());
        patches.extend(plane_patches(50.0, Vector3::z()));
        patches.extend(plane_patches(100.0, -Vector3::z()));
        let painted = paint(&views, &patches, 2, 1.2, &violet);
        assert!(painted.len() >= 300, "{}", painted.len());
        assert!(painted.iter().all(|q| (q.point.z - 50.0).abs() < 1e-9));
        // no surface, only one seen edge-on, a colour no pixel has, a single view: nothing
        assert!(paint(&views, &[], 2, 1.2, &violet).is_empty());
        let edge_on = plane_patches(0.0, Vector3::x());
        assert!(paint(&views, &edge_on, 2, 1.2, &violet).is_empty());
        assert!(paint(&views, &patches, 2, 1.2, &|_| false).is_empty());
        assert!(paint(&views[..1], &patches, 2, 1.2, &violet).is_empty());
    }

    #[test]
    fn colour_on_a_surface_the_stereo_missed_is_not_painted_on_the_one_behind() {
        // a 5 mm line drawn on a surface 60 mm above the table; only the table reconstructed:
        // cast onto the table, each view's line lands where the other sees grey (3.6 px apart)
        let line = |x: f64, _: f64| x.abs() < 2.5;
        let views = [view(-75.0, 60.0, &line), view(75.0, 60.0, &line)];
        let table = plane_patches(0.0, Vector3::z());
        assert!(views.iter().all(|v| v.rgb.contains(&VIOLET)));
        assert!(paint(&views, &table, 2, 1.2, &violet).is_empty());
        // with the surface it is on, it is painted there
        let painted = paint(&views, &plane_patches(60.0, Vector3::z()), 2, 1.2, &violet);
        assert!(!painted.is_empty());
        assert!(painted.iter().all(|q| (q.point.z - 60.0).abs() < 1e-9));
    }
}
