//! Depth aligned to the colour camera: a capture folder's depth image must be in the colour
//! camera's pixels (DESIGN §3), but a RealSense records depth from its own imager. Each depth
//! pixel is back-projected with the depth intrinsics, moved into the colour camera by
//! `T_color_depth`, and splatted over the colour pixels its footprint covers (the projections of
//! its corners), nearest surface winning, as librealsense's `align` does. Written by hand: the
//! SDK's aligner is C++ behind the `realsense` feature; recordings are read without it.

use image::{ImageBuffer, Luma};

use crate::camera::Intrinsics;
use crate::geometry::{Iso3, Point3};

/// A 16-bit depth image (counts of `depth_unit_mm`, 0 = no measurement).
pub type DepthImage = ImageBuffer<Luma<u16>, Vec<u16>>;

/// Depth from the `depth` camera re-rendered in the `color` camera's pixels; `color_from_depth`
/// maps depth-camera points into the colour camera (mm). Same units in and out.
pub fn align_depth(
    depth: &DepthImage,
    depth_cam: &Intrinsics,
    color_cam: &Intrinsics,
    color_from_depth: &Iso3,
    depth_unit_mm: f64,
) -> DepthImage {
    let (w, h) = (color_cam.width as i64, color_cam.height as i64);
    let mut out = DepthImage::new(color_cam.width, color_cam.height);
    for (u, v, px) in depth.enumerate_pixels() {
        let count = px.0[0];
        if count == 0 {
            continue;
        }
        let z = count as f64 * depth_unit_mm;
        // the footprint: the projections of the pixel's two opposite corners
        let corner = |du: f64| -> Option<(f64, f64, f64)> {
            let p: Point3 =
                color_from_depth * depth_cam.back_project(u as f64 + du, v as f64 + du, z);
            color_cam.project(&p).map(|(x, y)| (x, y, p.z))
        };
        let (Some(a), Some(b)) = (corner(-0.5), corner(0.5)) else {
            continue;
        };
        let zc = 0.5 * (a.2 + b.2);
        let c = ((zc / depth_unit_mm).round()).clamp(1.0, 65535.0) as u16;
        let (x0, x1) = (a.0.min(b.0).round() as i64, a.0.max(b.0).round() as i64);
        let (y0, y1) = (a.1.min(b.1).round() as i64, a.1.max(b.1).round() as i64);
        for y in y0.max(0)..=y1.min(h - 1) {
            for x in x0.max(0)..=x1.min(w - 1) {
                let q = &mut out.get_pixel_mut(x as u32, y as u32).0[0];
                if *q == 0 || c < *q {
                    *q = c;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// Depth counts of the plane `n·p = d` (colour or depth frame as given) seen by `cam`.
    fn plane_depth(cam: &Intrinsics, n: Vector3<f64>, d: f64, unit: f64) -> DepthImage {
        DepthImage::from_fn(cam.width, cam.height, |u, v| {
            let ray = cam.back_project(u as f64, v as f64, 1.0).coords;
            Luma([((d / n.dot(&ray)) / unit).round() as u16])
        })
    }

    #[test]
    fn aligned_depth_matches_the_plane_seen_by_the_colour_camera() {
        let depth_cam = Intrinsics {
            width: 320,
            height: 240,
            fx: 190.0,
            fy: 190.0,
            cx: 160.5,
            cy: 119.0,
            distortion: [0.0; 5],
        };
        let color_cam = Intrinsics {
            width: 640,
            height: 480,
            fx: 610.0,
            fy: 608.0,
            cx: 322.0,
            cy: 238.0,
            distortion: [0.05, -0.02, 0.0, 0.0, 0.0],
        };
        // the colour imager 15 mm to the side, turned 1°
        let color_from_depth = Iso3::from_parts(
            Translation3::new(-15.0, 0.3, 0.2),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1f64.to_radians()),
        );
        let unit = 0.1;
        // a tilted plane about 400 mm away, in the depth frame
        let n_d = Vector3::new(0.2, -0.1, 1.0).normalize();
        let d_d = 400.0;
        let depth = plane_depth(&depth_cam, n_d, d_d, unit);
        let aligned = align_depth(&depth, &depth_cam, &color_cam, &color_from_depth, unit);
        // the same plane in the colour frame: n_c = R n_d, d_c = d_d + n_c·t
        let n_c = color_from_depth.rotation * n_d;
        let d_c = d_d + n_c.dot(&color_from_depth.translation.vector);
        let truth = plane_depth(&color_cam, n_c, d_c, unit);
        let (mut filled, mut inside, mut worst) = (0, 0, 0.0f64);
        for (x, y, t) in truth.enumerate_pixels() {
            // colour pixels that the depth camera sees (away from its border)
            let p = color_from_depth.inverse()
                * color_cam.back_project(x as f64, y as f64, t.0[0] as f64 * unit);
            let Some((u, v)) = depth_cam.project(&p) else {
                continue;
            };
            if u < 2.0 || v < 2.0 || u > 317.0 || v > 237.0 {
                continue;
            }
            inside += 1;
            let a = aligned.get_pixel(x, y).0[0];
            if a != 0 {
                filled += 1;
                worst = worst.max((a as f64 - t.0[0] as f64).abs() * unit);
            }
        }
        assert!(inside > 100_000, "{inside}");
        assert_eq!(filled, inside, "holes in the aligned depth");
        // a depth pixel covers ~3 colour pixels on a tilted plane: the splat's depth is the
        // footprint's mean, within the plane's depth change across one depth pixel
        assert!(worst < 1.0, "worst depth error {worst} mm");
    }
}
