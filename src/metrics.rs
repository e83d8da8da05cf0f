//! Error measures used to score every stage against truth (DESIGN §9).

use rayon::prelude::*;
use serde::Serialize;

use crate::geometry::{Iso3, Point3, Vector3};
use crate::mesh::Bvh;
use crate::{Error, Result};

/// Summary of a set of distances (mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DistanceStats {
    pub count: usize,
    pub mean_mm: f64,
    pub sd_mm: f64,
    pub rms_mm: f64,
    pub median_mm: f64,
    pub p95_mm: f64,
    pub max_mm: f64,
}

impl DistanceStats {
    /// Statistics of `values`; errors when empty or not finite.
    pub fn of(values: &[f64]) -> Result<Self> {
        if values.is_empty() {
            return Err(Error::invalid("distances", "no values to summarise"));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "distances",
                "contain NaN or infinite values",
            ));
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let rms = (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let mut s = values.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |f: f64| s[((f * (s.len() - 1) as f64).round() as usize).min(s.len() - 1)];
        Ok(DistanceStats {
            count: values.len(),
            mean_mm: mean,
            sd_mm: sd,
            rms_mm: rms,
            median_mm: q(0.5),
            p95_mm: q(0.95),
            max_mm: s[s.len() - 1],
        })
    }
}

/// Unsigned distance of each point to the mesh surface (mm).
pub fn cloud_to_mesh(points: &[Point3], mesh: &Bvh) -> Vec<f64> {
    points
        .par_iter()
        .map(|p| {
            mesh.closest(p, f64::INFINITY)
                .map_or(f64::INFINITY, |h| h.distance)
        })
        .collect()
}

/// A point moved onto a surface, the surface normal at its closest surface point, and the
/// signed distance along that normal.
pub type PlaneResidual = (Point3, Vector3, f64);

/// [`PlaneResidual`]s of `points` moved by `mesh_from_points`, for those within `max_mm` of the
/// surface.
pub fn plane_residuals(
    points: &[Point3],
    mesh: &Bvh,
    mesh_from_points: &Iso3,
    max_mm: f64,
) -> Vec<PlaneResidual> {
    points
        .par_iter()
        .filter_map(|p| {
            let tp = mesh_from_points * p;
            mesh.closest(&tp, max_mm)
                .map(|h| (tp, h.normal, h.normal.dot(&(tp - h.point))))
        })
        .collect()
}

/// The point-to-plane residuals of ICP's final partners (`icp_with_partners`: the moved source
/// point and its closest target point), those whose target carries a normal.
pub fn partner_residuals(
    partners: &[(Point3, crate::register::Correspondence)],
) -> Vec<PlaneResidual> {
    partners
        .iter()
        .filter_map(|(tp, c)| c.normal.map(|n| (*tp, n, n.dot(&(tp - c.point)))))
        .collect()
}

/// Surface registration error (seed `002` eq. 4): `sqrt(mean (nᵢ · (T pᵢ − qᵢ))²)`, with `qᵢ`
/// the closest surface point to `T pᵢ` and `nᵢ` its normal, over points within `max_mm`.
pub fn sre(points: &[Point3], mesh: &Bvh, mesh_from_points: &Iso3, max_mm: f64) -> Result<f64> {
    sre_of(
        &plane_residuals(points, mesh, mesh_from_points, max_mm),
        max_mm,
    )
}

/// [`sre`] from residuals already computed.
pub fn sre_of(residuals: &[PlaneResidual], max_mm: f64) -> Result<f64> {
    if residuals.is_empty() {
        return Err(Error::invalid(
            "SRE",
            format!("no point lies within {max_mm} mm of the surface"),
        ));
    }
    Ok((residuals.iter().map(|r| r.2 * r.2).sum::<f64>() / residuals.len() as f64).sqrt())
}

/// Target registration error at internal targets.
#[derive(Debug, Clone, Serialize)]
pub struct Tre {
    /// `sqrt(mean ‖t_base − T_base_ct · t_ct‖²)` (seed `002` eq. 3).
    pub rms_mm: f64,
    pub per_target_mm: Vec<f64>,
    pub stats: DistanceStats,
}

/// TRE of `base_from_ct` at targets known in both frames (`targets_base[i]` is the true
/// position of `targets_ct[i]`).
pub fn tre(targets_ct: &[Point3], targets_base: &[Point3], base_from_ct: &Iso3) -> Result<Tre> {
    if targets_ct.len() != targets_base.len() {
        return Err(Error::invalid(
            "targets",
            format!(
                "{} CT targets against {} base targets",
                targets_ct.len(),
                targets_base.len()
            ),
        ));
    }
    let d: Vec<f64> = targets_ct
        .iter()
        .zip(targets_base)
        .map(|(c, b)| (b - base_from_ct * c).norm())
        .collect();
    let stats = DistanceStats::of(&d)?;
    Ok(Tre {
        rms_mm: stats.rms_mm,
        per_target_mm: d,
        stats,
    })
}

/// Difference between an estimated and a true transform `T_a_b`, taken as the error transform
/// `E = T_est · T_true⁻¹` in frame `a` (as `../shared/anchors` measures it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseError {
    /// Rotation angle of `E` (degrees).
    pub rotation_deg: f64,
    /// Translation of `E` (mm): how far the origin of frame `a` is moved by the error. Put that
    /// origin where the error matters (the CT origin, the head centre).
    pub translation_mm: f64,
}

/// Rotation and translation error of `estimate` against `truth` (same frames).
pub fn pose_error(estimate: &Iso3, truth: &Iso3) -> PoseError {
    let e = estimate * truth.inverse();
    PoseError {
        rotation_deg: e.rotation.angle().to_degrees(),
        translation_mm: e.translation.vector.norm(),
    }
}

/// Largest displacement between `estimate` and `truth` over `points` (source frame), mm: the
/// error that matters at the patient, unlike the origin-dependent translation error.
pub fn max_displacement(estimate: &Iso3, truth: &Iso3, points: &[Point3]) -> f64 {
    points
        .iter()
        .map(|p| (estimate * p - truth * p).norm())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::uv_sphere;

    #[test]
    fn tre_and_pose_error() {
        let truth = Iso3::new(Vector3::new(10.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.1));
        let ct = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(50.0, 0.0, 0.0),
            Point3::new(0.0, 50.0, 20.0),
        ];
        let base: Vec<Point3> = ct.iter().map(|p| truth * p).collect();
        let est = Iso3::translation(1.0, 0.0, 0.0) * truth;
        let t = tre(&ct, &base, &est).unwrap();
        assert!((t.rms_mm - 1.0).abs() < 1e-12 && t.per_target_mm.len() == 3);
        let e = pose_error(&est, &truth);
        assert!(e.rotation_deg < 1e-9 && (e.translation_mm - 1.0).abs() < 1e-12);
        assert!(tre(&ct, &base[..2], &est).is_err());
    }

    #[test]
    fn sre_and_distances_on_a_sphere() {
        let m = uv_sphere(Point3::origin(), 50.0, 60, 120);
        let bvh = Bvh::new(&m).unwrap();
        let pts = m.sample_surface(2000, 9).unwrap().points;
        assert!(sre(&pts, &bvh, &Iso3::identity(), 5.0).unwrap() < 1e-9);
        // push points 0.5 mm outward: SRE and distances are 0.5 mm
        let out: Vec<Point3> = pts.iter().map(|p| p + p.coords.normalize() * 0.5).collect();
        let s = sre(&out, &bvh, &Iso3::identity(), 5.0).unwrap();
        assert!((s - 0.5).abs() < 0.02, "{s}");
        let st = DistanceStats::of(&cloud_to_mesh(&out, &bvh)).unwrap();
        assert!((st.mean_mm - 0.5).abs() < 0.02);
        assert!(DistanceStats::of(&[]).is_err());
    }
}

/// The errors of one placed tool against its plan (all in the base frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlacementError {
    /// `000` eq. 7: distance from the target to the measured tool origin pushed `d` along its
    /// axis (mm).
    pub e_p_mm: f64,
    /// `000` eq. 8: angle between the planned direction (entry → target) and the measured tool
    /// axis (degrees). `000` writes it with the needle's −z; here the tool's z points at the
    /// target, so it is +z.
    pub e_v_deg: f64,
    /// `001` eq. 4: base-frame x–y distance between the planned entry point and the measured
    /// trajectory's point nearest to it (mm).
    pub e_t_mm: f64,
    /// `001` eq. 5: √(Δroll² + Δpitch²) of the planned and measured tool frames (ZYX angles,
    /// degrees).
    pub e_r_deg: f64,
}

/// Roll (about x) and pitch (about y) of a rotation, `R = Rz · Ry · Rx`.
fn roll_pitch(r: &nalgebra::UnitQuaternion<f64>) -> (f64, f64) {
    let m = r.to_rotation_matrix().into_inner();
    (
        (m[(2, 1)]).atan2(m[(2, 2)]),
        (-m[(2, 0)]).clamp(-1.0, 1.0).asin(),
    )
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

/// Placement errors of a measured tool pose `T_base_tool` against the planned one, the planned
/// entry and target (base frame) and the stand-off `d` (mm).
pub fn placement_error(
    planned: &Iso3,
    entry: &Point3,
    target: &Point3,
    standoff_mm: f64,
    measured: &Iso3,
) -> PlacementError {
    let axis = measured.rotation * nalgebra::Vector3::z();
    let origin = Point3::from(measured.translation.vector);
    let tip = origin + axis * standoff_mm;
    let dir = (target - entry).normalize();
    let e_v = axis.cross(&dir).norm().atan2(axis.dot(&dir));
    let nearest = origin + axis * axis.dot(&(entry - origin));
    let e_t = (nearest.x - entry.x).hypot(nearest.y - entry.y);
    let (rp, pp) = roll_pitch(&planned.rotation);
    let (rm, pm) = roll_pitch(&measured.rotation);
    PlacementError {
        e_p_mm: (target - tip).norm(),
        e_v_deg: e_v.to_degrees(),
        e_t_mm: e_t,
        e_r_deg: wrap(rp - rm).hypot(wrap(pp - pm)).to_degrees(),
    }
}

#[cfg(test)]
mod placement_tests {
    use super::*;

    #[test]
    fn placement_errors_of_a_known_offset() {
        // Planned: tool pointing down (−z base) onto a target 20 mm below the entry, d = 5 mm.
        let planned = Iso3::from_parts(
            nalgebra::Vector3::new(100.0, 50.0, 25.0).into(),
            nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::x_axis(),
                std::f64::consts::PI,
            ),
        );
        let (entry, target) = (
            Point3::new(100.0, 50.0, 40.0),
            Point3::new(100.0, 50.0, 20.0),
        );
        let e = placement_error(&planned, &entry, &target, 5.0, &planned);
        assert!(
            e.e_p_mm < 1e-12 && e.e_v_deg < 1e-9 && e.e_t_mm < 1e-12 && e.e_r_deg < 1e-9,
            "{e:?}"
        );
        // Shifted by (1, 2, 3) mm.
        let shifted = nalgebra::Translation3::new(1.0, 2.0, 3.0) * planned;
        let e = placement_error(&planned, &entry, &target, 5.0, &shifted);
        assert!(
            (e.e_p_mm - 14f64.sqrt()).abs() < 1e-12 && (e.e_t_mm - 5f64.sqrt()).abs() < 1e-12,
            "{e:?}"
        );
        assert!(e.e_v_deg < 1e-9 && e.e_r_deg < 1e-9);
        // Turned by 1° about its own x axis.
        let turned = planned
            * nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::x_axis(),
                1f64.to_radians(),
            );
        let e = placement_error(&planned, &entry, &target, 5.0, &turned);
        assert!(
            (e.e_v_deg - 1.0).abs() < 1e-9 && (e.e_r_deg - 1.0).abs() < 1e-9,
            "{e:?}"
        );
    }
}
