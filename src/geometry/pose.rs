//! Rigid transforms whose type names both frames.
//!
//! `Pose<A, B>` is `T_a_b`: it maps coordinates in frame `B` into frame `A`,
//! `p_a = T_a_b · p_b`. Composition only type-checks when the inner frames agree:
//! `Pose<Base, Flange> * Pose<Flange, Cam> = Pose<Base, Cam>`, so chains cancel like the names.
//! Inside, a pose is an [`nalgebra::Isometry3`] (rotation + translation in mm).

use std::fmt;
use std::marker::PhantomData;

use nalgebra::{Matrix3, Matrix4, Translation3, UnitQuaternion};

use super::{Iso3, Point3, Vector3};
use crate::{Error, Result};

/// A coordinate frame, named as it appears in file keys (`T_base_cam`).
pub trait Frame {
    /// Lower-case name used in keys such as `T_base_flange`.
    const NAME: &'static str;
}

macro_rules! frames {
    ($($(#[$doc:meta])* $ty:ident => $name:literal),* $(,)?) => {$(
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub struct $ty;
        impl Frame for $ty { const NAME: &'static str = $name; }
    )*};
}

frames! {
    /// Robot base.
    Base => "base",
    /// Robot flange (end effector).
    Flange => "flange",
    /// Camera optical frame: x right, y down, z forward (OpenCV).
    Cam => "cam",
    /// Calibration board.
    Board => "target",
    /// CT patient coordinates, LPS mm.
    Ct => "ct",
    /// Tool (probe or needle), z along the tool.
    Tool => "tool",
}

/// `T_to_from`: maps points in frame `From` into frame `To`.
pub struct Pose<To, From> {
    iso: Iso3,
    _frames: PhantomData<(To, From)>,
}

impl<To, From> Clone for Pose<To, From> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<To, From> Copy for Pose<To, From> {}

impl<To: Frame, From: Frame> fmt::Debug for Pose<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}", Self::key(), self.iso)
    }
}

impl<To, From> PartialEq for Pose<To, From> {
    fn eq(&self, other: &Self) -> bool {
        self.iso == other.iso
    }
}

impl<To: Frame, From: Frame> Pose<To, From> {
    /// File key of this transform, e.g. `T_base_cam`.
    pub fn key() -> String {
        format!("T_{}_{}", To::NAME, From::NAME)
    }
}

impl<To, From> Pose<To, From> {
    /// Wraps an isometry that maps `From` coordinates into `To`.
    pub fn from_iso(iso: Iso3) -> Self {
        Pose {
            iso,
            _frames: PhantomData,
        }
    }

    /// The identity (both frames coincide).
    pub fn identity() -> Self {
        Self::from_iso(Iso3::identity())
    }

    /// From a rotation and a translation in mm.
    pub fn from_parts(rotation: UnitQuaternion<f64>, translation_mm: Vector3) -> Self {
        Self::from_iso(Iso3::from_parts(
            Translation3::from(translation_mm),
            rotation,
        ))
    }

    /// The underlying isometry.
    pub fn iso(&self) -> &Iso3 {
        &self.iso
    }

    /// `T_from_to`.
    pub fn inverse(&self) -> Pose<From, To> {
        Pose::from_iso(self.iso.inverse())
    }

    /// `p_to = T · p_from`.
    pub fn transform_point(&self, p_from: &Point3) -> Point3 {
        self.iso.transform_point(p_from)
    }

    /// Rotates a direction (no translation).
    pub fn transform_vector(&self, v_from: &Vector3) -> Vector3 {
        self.iso.transform_vector(v_from)
    }

    /// Homogeneous 4×4 matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        self.iso.to_homogeneous()
    }

    /// Row-major nested rows, as stored in files.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        rows_from_matrix(&self.to_matrix())
    }

    /// Validated from row-major rows; `what` names the value in errors.
    pub fn from_rows(rows: &[[f64; 4]; 4], what: &str) -> Result<Self> {
        Ok(Self::from_iso(iso_from_matrix(
            &matrix_from_rows(rows),
            what,
        )?))
    }
}

impl<A, B, C> std::ops::Mul<Pose<B, C>> for Pose<A, B> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: Pose<B, C>) -> Pose<A, C> {
        Pose::from_iso(self.iso * rhs.iso)
    }
}

/// Builds a 4×4 matrix from row-major rows.
pub fn matrix_from_rows(rows: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| rows[r][c])
}

/// Row-major rows of a 4×4 matrix.
pub fn rows_from_matrix(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

/// Tolerance on `RᵀR − I` (max abs entry) accepted for a rotation read from a file.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// Checks a homogeneous matrix is a proper rigid transform and converts it; the rotation is
/// re-orthonormalised (nearest rotation) after the check so tiny rounding in files does not
/// accumulate. `what` names the value in the error.
pub fn iso_from_matrix(m: &Matrix4<f64>, what: &str) -> Result<Iso3> {
    const MAX_TRANSLATION_MM: f64 = 1e5;
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            what,
            "matrix contains NaN or infinite entries",
        ));
    }
    let last = m.fixed_view::<1, 4>(3, 0);
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-9 {
        return Err(Error::invalid(
            what,
            format!("last row must be [0 0 0 1], got {last}"),
        ));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let det = r.determinant();
    if det.abs() < 1e-9 {
        return Err(Error::invalid(
            what,
            "rotation part is singular (determinant 0)",
        ));
    }
    let dev = (r.transpose() * r - Matrix3::identity()).abs().max();
    if dev > ORTHONORMAL_TOLERANCE || det < 0.0 {
        return Err(Error::invalid(
            what,
            format!(
                "rotation part is not orthonormal with det +1 (|RᵀR − I| = {dev:.2e}, det = {det:.6})"
            ),
        ));
    }
    let rot = super::rotation::nearest_rotation(&r);
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    if t.amax() > MAX_TRANSLATION_MM {
        return Err(Error::invalid(
            what,
            format!(
                "translation ({:.3e}, {:.3e}, {:.3e}) mm is beyond {MAX_TRANSLATION_MM:.0e} mm (100 m): no robot, camera or CT frame is that far from another (wrong unit?)",
                t.x, t.y, t.z
            ),
        ));
    }
    Ok(Iso3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_compose_and_invert() {
        let base_from_flange: Pose<Base, Flange> = Pose::from_parts(
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(100.0, 0.0, 500.0),
        );
        let flange_from_cam: Pose<Flange, Cam> = Pose::from_parts(
            UnitQuaternion::from_euler_angles(-0.4, 0.0, 1.0),
            Vector3::new(0.0, 50.0, 20.0),
        );
        let base_from_cam: Pose<Base, Cam> = base_from_flange * flange_from_cam;
        let p_cam = Point3::new(1.0, 2.0, 3.0);
        let direct = base_from_flange.transform_point(&flange_from_cam.transform_point(&p_cam));
        assert!((base_from_cam.transform_point(&p_cam) - direct).norm() < 1e-12);
        let back = base_from_cam.inverse().transform_point(&direct);
        assert!((back - p_cam).norm() < 1e-12);
        assert_eq!(Pose::<Base, Cam>::key(), "T_base_cam");
    }

    #[test]
    fn rows_round_trip_and_validation() {
        let t: Pose<Ct, Base> = Pose::from_parts(
            UnitQuaternion::from_euler_angles(0.5, -0.2, 2.0),
            Vector3::new(-3.0, 4.0, 5.0),
        );
        let back = Pose::<Ct, Base>::from_rows(&t.to_rows(), "t").unwrap();
        assert!((back.to_matrix() - t.to_matrix()).abs().max() < 1e-12);
        // large rotations survive exactly too (a half turn and a quarter turn)
        for rows in [
            [
                [-1.0, 0.0, 0.0, 1.0],
                [0.0, -1.0, 0.0, 2.0],
                [0.0, 0.0, 1.0, 3.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            [
                [0.0, -1.0, 0.0, 10.0],
                [1.0, 0.0, 0.0, -50.0],
                [0.0, 0.0, 1.0, 90.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
        ] {
            let p = Pose::<Ct, Base>::from_rows(&rows, "t").unwrap();
            assert!((p.to_matrix() - matrix_from_rows(&rows)).abs().max() < 1e-12);
        }

        let mut bad = t.to_rows();
        bad[0][0] = f64::NAN;
        assert!(Pose::<Ct, Base>::from_rows(&bad, "init").is_err());
        let mut scaled = t.to_rows();
        for row in scaled.iter_mut().take(3) {
            for v in row.iter_mut().take(3) {
                *v *= 2.0;
            }
        }
        let e = Pose::<Ct, Base>::from_rows(&scaled, "init")
            .unwrap_err()
            .to_string();
        assert!(e.contains("init") && e.contains("orthonormal"), "{e}");
        let singular = [[0.0; 4], [0.0; 4], [0.0; 4], [0.0, 0.0, 0.0, 1.0]];
        let e = Pose::<Ct, Base>::from_rows(&singular, "init")
            .unwrap_err()
            .to_string();
        assert!(e.contains("singular"), "{e}");
        let mut reflect = Pose::<Ct, Base>::identity().to_rows();
        reflect[2][2] = -1.0;
        assert!(Pose::<Ct, Base>::from_rows(&reflect, "init").is_err());
    }
}
