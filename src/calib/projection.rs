//! The pinhole + Brown–Conrady projection (as [`crate::camera::Intrinsics::project`]) with its
//! derivatives, for the calibration solvers.

use nalgebra::{Matrix2x3, SMatrix, Vector2};

use crate::camera::Intrinsics;
use crate::geometry::Point3;

/// Intrinsic parameters in solver order: fx fy cx cy k1 k2 p1 p2 k3.
pub type IntrinsicVector = [f64; 9];

pub fn to_vector(k: &Intrinsics) -> IntrinsicVector {
    let [k1, k2, p1, p2, k3] = k.distortion;
    [k.fx, k.fy, k.cx, k.cy, k1, k2, p1, p2, k3]
}

pub fn from_vector(v: &IntrinsicVector, width: u32, height: u32) -> Intrinsics {
    Intrinsics {
        width,
        height,
        fx: v[0],
        fy: v[1],
        cx: v[2],
        cy: v[3],
        distortion: [v[4], v[5], v[6], v[7], v[8]],
    }
}

/// A projected point with ∂pixel/∂point (camera frame) and ∂pixel/∂intrinsics.
pub struct Projection {
    pub pixel: Vector2<f64>,
    pub d_point: Matrix2x3<f64>,
    pub d_intrinsics: SMatrix<f64, 2, 9>,
}

/// Projects `p` (camera frame, mm); `None` when it is not in front of the camera.
pub fn project(k: &IntrinsicVector, p: &Point3) -> Option<Projection> {
    if p.z <= 1e-9 || !p.coords.iter().all(|c| c.is_finite()) {
        return None;
    }
    let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = *k;
    let (x, y) = (p.x / p.z, p.y / p.z);
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    // ∂radial/∂r2, then the 2×2 Jacobian of (xd, yd) by (x, y).
    let dr = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4;
    let dxd_dx = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x;
    let dxd_dy = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyd_dx = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyd_dy = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x;
    let iz = 1.0 / p.z;
    let dn = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
    let dd = nalgebra::Matrix2::new(fx * dxd_dx, fx * dxd_dy, fy * dyd_dx, fy * dyd_dy);
    let d_intrinsics = SMatrix::<f64, 2, 9>::from_row_slice(&[
        xd,
        0.0,
        1.0,
        0.0,
        fx * x * r2,
        fx * x * r4,
        fx * 2.0 * x * y,
        fx * (r2 + 2.0 * x * x),
        fx * x * r6,
        0.0,
        yd,
        0.0,
        1.0,
        fy * y * r2,
        fy * y * r4,
        fy * (r2 + 2.0 * y * y),
        fy * 2.0 * x * y,
        fy * y * r6,
    ]);
    Some(Projection {
        pixel: Vector2::new(fx * xd + cx, fy * yd + cy),
        d_point: dd * dn,
        d_intrinsics,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences_and_the_camera_model() {
        let k = [
            610.0, 605.0, 320.5, 241.0, -0.21, 0.08, 0.0013, -0.0007, -0.02,
        ];
        let cam = from_vector(&k, 640, 480);
        let p = Point3::new(40.0, -25.0, 180.0);
        let pr = project(&k, &p).unwrap();
        let (u, v) = cam.project(&p).unwrap();
        assert!((pr.pixel.x - u).abs() < 1e-9 && (pr.pixel.y - v).abs() < 1e-9);
        let h = 1e-6;
        for i in 0..3 {
            let mut q = p;
            q[i] += h;
            let d = (project(&k, &q).unwrap().pixel - pr.pixel) / h;
            assert!((d - pr.d_point.column(i)).norm() < 1e-4, "point {i}");
        }
        for i in 0..9 {
            let mut kk = k;
            kk[i] += h;
            let d = (project(&kk, &p).unwrap().pixel - pr.pixel) / h;
            assert!(
                (d - pr.d_intrinsics.column(i)).norm() < 1e-3 * (1.0 + d.norm()),
                "intrinsic {i}"
            );
        }
        assert!(project(&k, &Point3::new(1.0, 1.0, -5.0)).is_none());
    }
}
