//! The RGB-D calibration target of seed `004`: an angle bracket — three mutually orthogonal
//! faces meeting at a corner — whose pose follows from its three planes in a depth cloud.
//! The planes are found one after another by RANSAC; the corner is their intersection; each
//! axis runs along one arm, named by the arm lengths of the bracket's definition (which must
//! differ, or the axes could swap between views).

use nalgebra::{Matrix3, Vector3 as V3};
use serde::Serialize;

use crate::cloud::ransac::{ransac, Plane, RansacParams};
use crate::geometry::rotation::nearest_rotation;
use crate::geometry::{Iso3, Point3};
use crate::{Error, Result};

/// The bracket's pose in the cloud's frame with what was measured.
#[derive(Debug, Clone, Serialize)]
pub struct BracketPose {
    /// `T_cam_target` when the cloud is in the camera frame: the corner and the arm axes.
    #[serde(serialize_with = "crate::io::json::ser_iso", rename = "T_cam_target")]
    pub pose: Iso3,
    /// Measured arm lengths along x, y, z (mm) and the inliers of each face.
    pub arms_mm: [f64; 3],
    pub face_points: [usize; 3],
    /// RMS distance of the face inliers from their planes (mm).
    pub plane_rms_mm: f64,
    /// Largest deviation of the three normals from orthogonal (degrees).
    pub orthogonality_deg: f64,
    pub warnings: Vec<String>,
}

/// Finds the bracket with arms `arms_mm` (x, y, z) in `points`, seen from `viewpoint`.
pub fn bracket_pose(
    points: &[Point3],
    arms_mm: [f64; 3],
    viewpoint: &Point3,
    params: &RansacParams,
) -> Result<BracketPose> {
    let mut sorted = arms_mm;
    sorted.sort_by(f64::total_cmp);
    if sorted[0] <= 0.0
        || sorted[1] - sorted[0] < 0.1 * sorted[2]
        || sorted[2] - sorted[1] < 0.1 * sorted[2]
    {
        return Err(Error::invalid(
            "bracket",
            format!("arm lengths {arms_mm:?} mm must be positive and differ by at least 10 % of the longest, or the axes cannot be told apart"),
        ));
    }
    crate::cloud::check_points(points, "bracket cloud", 30)?;
    // Three planes, each from what the previous ones left.
    let mut left: Vec<usize> = (0..points.len()).collect();
    let mut faces: Vec<(Plane, Vec<usize>)> = Vec::new();
    for k in 0..3 {
        let pts: Vec<Point3> = left.iter().map(|&i| points[i]).collect();
        let fit = ransac::<Plane>(
            &pts,
            &RansacParams {
                seed: params.seed.wrapping_add(k),
                ..*params
            },
        )
        .map_err(|e| Error::invalid("bracket cloud", format!("face {}: {e}", k + 1)))?;
        if fit.inliers.len() < 10 {
            return Err(Error::invalid(
                "bracket cloud",
                format!("face {} has only {} points", k + 1, fit.inliers.len()),
            ));
        }
        let idx: Vec<usize> = fit.inliers.iter().map(|&j| left[j]).collect();
        let mut plane = fit.model;
        if plane.signed_distance(viewpoint) < 0.0 {
            plane = Plane {
                normal: -plane.normal,
                d: -plane.d,
            };
        }
        let taken: std::collections::HashSet<usize> = idx.iter().copied().collect();
        left.retain(|i| !taken.contains(i));
        faces.push((plane, idx));
    }
    // Points near an edge lie on two planes and tilt whichever took them first: refit each face
    // on the points within the threshold of it and clear of the other two.
    let band = 2.0 * params.threshold_mm;
    for k in 0..3 {
        let own: Vec<Point3> = points
            .iter()
            .filter(|p| {
                faces[k].0.signed_distance(p).abs() <= params.threshold_mm
                    && (0..3)
                        .filter(|&j| j != k)
                        .all(|j| faces[j].0.signed_distance(p).abs() > band)
            })
            .copied()
            .collect();
        if own.len() >= 10 {
            if let Ok(fit) = crate::geometry::pca::pca(&own) {
                let mut nn = fit.axes[2];
                if nn.dot(&faces[k].0.normal) < 0.0 {
                    nn = -nn;
                }
                faces[k].0 = Plane {
                    normal: nn,
                    d: -nn.dot(&fit.centroid.coords),
                };
            }
        }
    }
    let n: Vec<V3<f64>> = faces.iter().map(|f| f.0.normal).collect();
    let mut ortho: f64 = 0.0;
    for a in 0..3 {
        for b in a + 1..3 {
            ortho = ortho.max((n[a].dot(&n[b]).abs()).asin().to_degrees());
        }
    }
    if ortho > 10.0 {
        return Err(Error::invalid(
            "bracket cloud",
            format!("the three largest planes are {ortho:.1}° from orthogonal: not a bracket (table or clutter in the cloud?)"),
        ));
    }
    // The corner: the point on all three planes.
    let m = Matrix3::from_rows(&[n[0].transpose(), n[1].transpose(), n[2].transpose()]);
    let d = V3::new(-faces[0].0.d, -faces[1].0.d, -faces[2].0.d);
    let corner = Point3::from(
        m.try_inverse()
            .ok_or_else(|| Error::invalid("bracket cloud", "the planes do not meet in a point"))?
            * d,
    );
    // Arm along the normal of face i: where the other two faces extend, from the corner.
    let mut arm_dir = [V3::zeros(); 3];
    let mut arm_len = [0.0; 3];
    for i in 0..3 {
        let mut proj: Vec<f64> = (0..3)
            .filter(|&j| j != i)
            .flat_map(|j| faces[j].1.iter().map(|&p| n[i].dot(&(points[p] - corner))))
            .collect();
        proj.sort_by(f64::total_cmp);
        let (lo, hi) = (
            proj[proj.len() / 50],
            proj[proj.len() - 1 - proj.len() / 50],
        );
        let sign = if hi.abs() >= lo.abs() { 1.0 } else { -1.0 };
        arm_dir[i] = n[i] * sign;
        arm_len[i] = if sign > 0.0 { hi } else { -lo };
    }
    // Name the arms by length: the longest measured goes with the longest defined, etc.
    let order_of = |v: &[f64; 3]| {
        let mut o = [0usize, 1, 2];
        o.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        o
    };
    let (om, od) = (order_of(&arm_len), order_of(&arms_mm));
    let mut axes = [V3::zeros(); 3];
    let mut lens = [0.0; 3];
    let mut counts = [0usize; 3];
    for r in 0..3 {
        axes[od[r]] = arm_dir[om[r]];
        lens[od[r]] = arm_len[om[r]];
        counts[od[r]] = faces[om[r]].1.len();
    }
    let mut rot = Matrix3::from_columns(&axes);
    let mut warnings = Vec::new();
    if rot.determinant() < 0.0 {
        rot.column_mut(2).neg_mut();
        warnings.push(
            "the arms x, y, z form a left-handed set on this bracket: z points away from its arm"
                .into(),
        );
    }
    for a in 0..3 {
        if (lens[a] / arms_mm[a] - 1.0).abs() > 0.15 {
            warnings.push(format!(
                "arm {} measures {:.1} mm against {:.1} mm defined: partly out of view or another object",
                ["x", "y", "z"][a],
                lens[a],
                arms_mm[a]
            ));
        }
    }
    let (mut ss, mut cnt) = (0.0, 0usize);
    for (pl, idx) in &faces {
        for &i in idx {
            ss += pl.signed_distance(&points[i]).powi(2);
            cnt += 1;
        }
    }
    let r = nearest_rotation(&rot);
    Ok(BracketPose {
        pose: Iso3::from_parts(
            corner.coords.into(),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        ),
        arms_mm: lens,
        face_points: counts,
        plane_rms_mm: (ss / cnt.max(1) as f64).sqrt(),
        orthogonality_deg: ortho,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Points on the three inner faces of a bracket with arms `arms` at `pose`, with noise.
    fn bracket_cloud(pose: &Iso3, arms: [f64; 3], noise: f64, seed: u64) -> Vec<Point3> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        for face in 0..3 {
            let (a, b) = ((face + 1) % 3, (face + 2) % 3);
            for _ in 0..1500 {
                let mut p = V3::zeros();
                p[a] = rng.random_range(0.0..arms[a]);
                p[b] = rng.random_range(0.0..arms[b]);
                p[face] = rng.random_range(-noise..noise);
                pts.push(pose * Point3::from(p));
            }
        }
        pts
    }

    #[test]
    fn recovers_the_corner_and_the_named_axes() {
        let arms = [120.0, 80.0, 50.0];
        for (k, ax) in [
            V3::new(0.3, -0.2, 0.1),
            V3::new(2.5, 0.4, -0.3),
            V3::new(-0.2, 2.9, 0.5),
        ]
        .iter()
        .enumerate()
        {
            let pose = Iso3::from_parts(
                V3::new(20.0, -30.0, 600.0).into(),
                nalgebra::UnitQuaternion::from_scaled_axis(*ax),
            );
            let pts = bracket_cloud(&pose, arms, 0.3, k as u64);
            // Look from where the inner faces are visible: out along the diagonal.
            let eye = pose * Point3::new(400.0, 400.0, 400.0);
            let b = bracket_pose(&pts, arms, &eye, &RansacParams::default()).unwrap();
            let dt = (b.pose.translation.vector - pose.translation.vector).norm();
            let da = b.pose.rotation.angle_to(&pose.rotation).to_degrees();
            assert!(
                dt < 0.5 && da < 0.3,
                "case {k}: {dt:.3} mm, {da:.3}°, {b:?}"
            );
        }
        let pose = Iso3::translation(0.0, 0.0, 500.0);
        let pts = bracket_cloud(&pose, arms, 0.3, 9);
        assert!(bracket_pose(
            &pts,
            [100.0, 100.0, 50.0],
            &Point3::origin(),
            &RansacParams::default()
        )
        .is_err());
    }
}
