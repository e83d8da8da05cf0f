//! The camera model: pinhole with Brown–Conrady distortion (OpenCV's k1 k2 p1 p2 k3), in the
//! camera frame `cam` (x right, y down, z forward). Pixel centres are at integer coordinates
//! (OpenCV's convention).

use serde::{Deserialize, Serialize};

use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// Intrinsics of a pinhole camera with Brown–Conrady distortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    /// Focal lengths and principal point (pixels).
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]` (`dist` in a camera file).
    #[serde(default, alias = "dist")]
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// The same camera: image size, focal lengths, principal point and distortion equal within
    /// 1e-6 (relative, or absolute below 1).
    pub fn same_camera(&self, other: &Intrinsics) -> bool {
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(1.0);
        self.width == other.width
            && self.height == other.height
            && close(self.fx, other.fx)
            && close(self.fy, other.fy)
            && close(self.cx, other.cx)
            && close(self.cy, other.cy)
            && self
                .distortion
                .iter()
                .zip(&other.distortion)
                .all(|(x, y)| close(*x, *y))
    }

    /// Intrinsics from a ROS `CameraInfo` (message or calibration file): `k` the row-major
    /// 3×3 camera matrix, `d` the coefficients of distortion `model`. Plumb-bob (and
    /// rational-polynomial whose k4–k6 are zero) is OpenCV's `k1 k2 p1 p2 k3`; any model
    /// whose coefficients are all zero is a pinhole; other models are refused rather than read
    /// wrongly. `what` names the source in errors.
    pub fn from_ros(
        width: u32,
        height: u32,
        model: &str,
        d: &[f64],
        k: &[f64],
        what: &str,
    ) -> Result<Intrinsics> {
        if k.len() != 9 {
            return Err(Error::invalid(
                what,
                format!("the camera matrix has {} numbers, not 9", k.len()),
            ));
        }
        let mut distortion = [0.0; 5];
        match model {
            "plumb_bob" | "rational_polynomial" if d.len() >= 5 => {
                if d[5..].iter().any(|&c| c != 0.0) {
                    return Err(Error::invalid(
                        what,
                        "rational-polynomial coefficients k4–k6 are not zero: not a Brown–Conrady camera",
                    ));
                }
                distortion.copy_from_slice(&d[..5]);
            }
            _ if d.iter().all(|&c| c == 0.0) => {}
            other => {
                return Err(Error::invalid(
                    what,
                    format!(
                        "distortion model `{other}` with {} coefficients is not supported",
                        d.len()
                    ),
                ))
            }
        }
        let intr = Intrinsics {
            width,
            height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            distortion,
        };
        intr.validate(what)?;
        Ok(intr)
    }

    /// Checks sizes and focal lengths; `what` names the camera in errors.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::invalid(
                what,
                format!("image size {}×{} is empty", self.width, self.height),
            ));
        }
        let vals = [self.fx, self.fy, self.cx, self.cy];
        if vals.iter().chain(&self.distortion).any(|v| !v.is_finite())
            || self.fx <= 0.0
            || self.fy <= 0.0
        {
            return Err(Error::invalid(
                what,
                "focal lengths must be positive and all intrinsics finite",
            ));
        }
        crate::limits::check_image(what, self.width, self.height)?;
        let (w, h) = (self.width as f64, self.height as f64);
        let side = w.max(h);
        // generous bounds that only an absurd or corrupted calibration leaves
        for (name, v, lo, hi) in [
            ("fx", self.fx, 0.01 * side, 100.0 * side),
            ("fy", self.fy, 0.01 * side, 100.0 * side),
            ("cx", self.cx, -w, 2.0 * w),
            ("cy", self.cy, -h, 2.0 * h),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(Error::invalid(
                    what,
                    format!(
                        "{name} = {v} px is implausible for a {}×{} image (expected {lo}–{hi})",
                        self.width, self.height
                    ),
                ));
            }
        }
        for (name, v) in ["k1", "k2", "p1", "p2", "k3"].iter().zip(self.distortion) {
            if v.abs() > 1e4 {
                return Err(Error::invalid(
                    what,
                    format!("distortion {name} = {v} is implausible (|{name}| ≤ 10⁴)"),
                ));
            }
        }
        Ok(())
    }

    /// Applies the distortion to normalised coordinates `(x, y) = (X/Z, Y/Z)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Inverts [`Intrinsics::distort`] by fixed-point iteration (as OpenCV's `undistortPoints`).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.distortion == [0.0; 5] {
            return (xd, yd);
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            (x, y) = ((xd - dx) / radial, (yd - dy) / radial);
        }
        (x, y)
    }

    /// Pixel of a point in the camera frame; `None` behind the camera.
    pub fn project(&self, p: &Point3) -> Option<(f64, f64)> {
        if p.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// The point at depth `z` (along the optical axis, mm) seen at pixel `(u, v)`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Point3 {
        let (x, y) = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        Point3::new(x * z, y * z, z)
    }

    /// Undistorted normalised coordinates `(X/Z, Y/Z)` of every pixel, row-major: computed once
    /// per camera, so back-projecting an image costs two multiplications a pixel.
    pub fn undistortion_table(&self) -> Vec<(f64, f64)> {
        use rayon::prelude::*;
        let w = self.width as usize;
        (0..w * self.height as usize)
            .into_par_iter()
            .map(|i| {
                self.undistort(
                    ((i % w) as f64 - self.cx) / self.fx,
                    ((i / w) as f64 - self.cy) / self.fy,
                )
            })
            .collect()
    }

    /// Unit viewing ray through pixel `(u, v)` in the camera frame.
    pub fn ray(&self, u: f64, v: f64) -> Vector3 {
        self.back_project(u, v, 1.0).coords.normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 605.0,
            cx: 319.5,
            cy: 241.0,
            distortion: [-0.12, 0.05, 0.001, -0.0005, -0.01],
        }
    }

    #[test]
    fn projection_round_trips_through_distortion() {
        let c = cam();
        for (u, v) in [(0.0, 0.0), (639.0, 479.0), (320.0, 240.0), (100.0, 400.0)] {
            let p = c.back_project(u, v, 350.0);
            let (u2, v2) = c.project(&p).unwrap();
            assert!(
                (u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6,
                "{u},{v} -> {u2},{v2}"
            );
            assert!((p.z - 350.0).abs() < 1e-12);
        }
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(Intrinsics { fx: 0.0, ..c }.validate("cam").is_err());
    }
}
