//! Geometry: frames and rigid transforms, rotations, PCA, point-pair registration.

pub mod pca;
pub mod point_pair;
pub mod pose;
pub mod rotation;

pub use pca::{pca, Pca};
pub use point_pair::{point_pair_registration, PointPairFit};
pub use pose::{matrix_from_rows, rows_from_matrix, Frame, Pose};

/// A 3-D point in millimetres.
pub type Point3 = nalgebra::Point3<f64>;
/// A 3-D vector (millimetres, or unitless for normals).
pub type Vector3 = nalgebra::Vector3<f64>;
/// A rigid transform `T_a_b` with unnamed frames (rotation + translation in mm).
pub type Iso3 = nalgebra::Isometry3<f64>;

/// Two unit vectors that make a right-handed orthonormal frame `(u, v, n)` with the unit
/// vector `n` (the tangent plane of a normal, the cross-section of a tube).
pub fn tangent_basis(n: &Vector3) -> (Vector3, Vector3) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&helper).normalize();
    (u, n.cross(&u))
}
