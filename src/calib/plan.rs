//! Calibration poses: a diagnosis of a set of flange poses for `AX = XB` (seed `003`: pure
//! translations leave the problem unlocated; rotations about at least two non-parallel axes
//! are needed) and a planner that proposes well-spread stations around a board.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::capture::plan::Preset;
use crate::geometry::pose::{Base, Cam, Flange};
use crate::geometry::{Iso3, Point3, Pose};
use crate::sim::rgbd::look_at;
use crate::{Error, Result};

/// How well a set of flange poses constrains `AX = XB`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Diagnosis {
    pub stations: usize,
    /// Largest relative rotation between two stations (degrees).
    pub max_rotation_deg: f64,
    /// RMS rotation about the second-strongest axis direction (degrees): how far the motions
    /// are from rotating about one axis only. Needs to be well above the noise.
    pub second_axis_rotation_deg: f64,
    /// Ratio of the second to the first eigenvalue of Σ θ² n nᵀ (1 = axes spread evenly).
    pub axis_spread: f64,
    /// Condition number of the translation system Σ (R_A − I)ᵀ (R_A − I).
    pub translation_condition: f64,
    pub warnings: Vec<String>,
    /// Set when the poses cannot determine `X` at all.
    pub error: Option<String>,
}

/// Diagnoses flange poses `T_base_flange_i`.
pub fn diagnose(base_from_flange: &[Iso3]) -> Diagnosis {
    let n = base_from_flange.len();
    let mut d = Diagnosis {
        stations: n,
        max_rotation_deg: 0.0,
        second_axis_rotation_deg: 0.0,
        axis_spread: 0.0,
        translation_condition: f64::INFINITY,
        warnings: Vec::new(),
        error: None,
    };
    if n < 3 {
        d.error = Some(format!("needs at least 3 stations, got {n}"));
        return d;
    }
    let (mut m, mut t) = (Matrix3::zeros(), Matrix3::zeros());
    let mut pairs = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            let a = base_from_flange[i].inverse() * base_from_flange[j];
            let w = a.rotation.scaled_axis();
            d.max_rotation_deg = d.max_rotation_deg.max(w.norm().to_degrees());
            m += w * w.transpose();
            let c = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
            t += c.transpose() * c;
            pairs += 1.0;
        }
    }
    let mut ev: Vec<f64> = m.symmetric_eigen().eigenvalues.iter().copied().collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    d.axis_spread = if ev[0] > 0.0 { ev[1] / ev[0] } else { 0.0 };
    d.second_axis_rotation_deg = (ev[1].max(0.0) / pairs).sqrt().to_degrees();
    let te = t.symmetric_eigen().eigenvalues;
    d.translation_condition = if te.min() > 1e-15 {
        te.max() / te.min()
    } else {
        f64::INFINITY
    };
    if d.max_rotation_deg < 2.0 {
        d.error = Some(format!(
            "the poses are (nearly) pure translations — largest relative rotation {:.2}°: \
             AX = XB needs rotations about at least two non-parallel axes",
            d.max_rotation_deg
        ));
    } else if d.second_axis_rotation_deg < 0.5 {
        d.error = Some(format!(
            "every motion rotates about one axis (second axis {:.2}° RMS): the translation of X along it is undetermined",
            d.second_axis_rotation_deg
        ));
    } else {
        if d.second_axis_rotation_deg < 5.0 {
            d.warnings.push(format!(
                "the rotations are nearly about one axis (second axis {:.1}° RMS): add stations that tilt about another axis",
                d.second_axis_rotation_deg
            ));
        }
        if n < 8 {
            d.warnings
                .push(format!("{n} stations: 10–20 give a stable result"));
        }
        if d.translation_condition > 100.0 {
            d.warnings.push(format!(
                "the translation of X is poorly conditioned (condition number {:.0}): use larger rotations",
                d.translation_condition
            ));
        }
    }
    d
}

/// Options of the planner.
#[derive(Debug, Clone, Copy)]
pub struct PlanOptions {
    /// Camera distance from the board centre (mm).
    pub distance_mm: f64,
    /// Half-angle of the cone of viewing directions around the board normal (degrees).
    pub cone_deg: f64,
    /// Roll of the camera about its axis, alternating ± (degrees).
    pub roll_deg: f64,
    /// Flange poses farther than this from the base origin are dropped (mm).
    pub max_reach_mm: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            distance_mm: 400.0,
            cone_deg: 30.0,
            roll_deg: 25.0,
            max_reach_mm: 1200.0,
        }
    }
}

/// Plans `n` stations around the board at `T_base_target` (its normal, the target z axis,
/// points away from the camera side): view directions on a Fibonacci spiral inside the cone,
/// camera roll alternating, flange poses from an approximate `T_flange_cam`.
pub fn plan(
    base_from_target: &Iso3,
    board_centre_mm: &Point3,
    n: usize,
    flange_from_cam: &Pose<Flange, Cam>,
    opts: &PlanOptions,
) -> Result<(Vec<Preset>, Diagnosis)> {
    crate::limits::check_count("stations", n, 3, crate::limits::MAX_FRAMES)?;
    if n < 3 || opts.distance_mm.is_nan() || opts.distance_mm <= 0.0 {
        return Err(Error::param(
            "stations/distance",
            n,
            "need at least 3 stations at a positive distance",
        ));
    }
    let centre = base_from_target * board_centre_mm;
    let normal = base_from_target.rotation * Vector3::z();
    // Unit vectors from the board towards the camera: −normal tilted within the cone.
    let (e1, e2) = crate::geometry::tangent_basis(&normal);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let cone = opts.cone_deg.to_radians();
    let mut presets = Vec::new();
    for i in 0..n {
        let f = (i as f64 + 0.5) / n as f64;
        let theta = (1.0 - f * (1.0 - cone.cos())).acos();
        let phi = golden * i as f64;
        let dir = -normal * theta.cos() + (e1 * phi.cos() + e2 * phi.sin()) * theta.sin();
        let eye = centre + dir * opts.distance_mm;
        let cam = look_at(&eye, &centre);
        let roll = if i % 2 == 0 {
            opts.roll_deg
        } else {
            -opts.roll_deg
        }
        .to_radians();
        let rolled = Iso3::from_parts(
            cam.iso().translation,
            cam.iso().rotation * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll),
        );
        let cam: Pose<Base, Cam> = Pose::from_iso(rolled);
        let flange: Pose<Base, Flange> = cam * flange_from_cam.inverse();
        let reach = flange.iso().translation.vector.norm();
        if reach <= opts.max_reach_mm {
            presets.push(Preset {
                base_from_flange: flange.to_rows(),
                base_from_cam: cam.to_rows(),
                reach_mm: reach,
            });
        }
    }
    if presets.len() < 3 {
        return Err(Error::invalid(
            "calibration plan",
            format!(
                "only {} stations are within the {} mm reach",
                presets.len(),
                opts.max_reach_mm
            ),
        ));
    }
    let poses: Vec<Iso3> = presets
        .iter()
        .map(|p| {
            crate::geometry::pose::iso_from_matrix(
                &crate::geometry::pose::matrix_from_rows(&p.base_from_flange),
                "preset",
            )
        })
        .collect::<Result<_>>()?;
    Ok((presets, diagnose(&poses)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(axis: Vector3<f64>, deg: f64, t: [f64; 3]) -> Iso3 {
        Iso3::from_parts(
            nalgebra::Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_scaled_axis(axis * deg.to_radians()),
        )
    }

    #[test]
    fn flags_translations_and_single_axis_sets() {
        let tr: Vec<Iso3> = (0..6)
            .map(|i| pose(Vector3::z(), 0.0, [10.0 * i as f64, 5.0, 0.0]))
            .collect();
        assert!(diagnose(&tr).error.unwrap().contains("translations"));
        let one: Vec<Iso3> = (0..6)
            .map(|i| pose(Vector3::z(), 10.0 * i as f64, [10.0 * i as f64, 0.0, 0.0]))
            .collect();
        assert!(diagnose(&one).error.unwrap().contains("one axis"));
        assert!(diagnose(&one[..2]).error.is_some());
    }

    #[test]
    fn planned_stations_are_well_conditioned_and_look_at_the_board() {
        let board = pose(Vector3::x(), 180.0, [600.0, 0.0, 0.0]);
        let x: Pose<Flange, Cam> = Pose::from_iso(pose(Vector3::y(), 20.0, [30.0, 0.0, 90.0]));
        let (presets, d) = plan(
            &board,
            &Point3::new(100.0, 75.0, 0.0),
            15,
            &x,
            &PlanOptions::default(),
        )
        .unwrap();
        assert_eq!(presets.len(), 15);
        assert!(d.error.is_none() && d.warnings.is_empty(), "{d:?}");
        assert!(
            d.second_axis_rotation_deg > 5.0 && d.translation_condition < 100.0,
            "{d:?}"
        );
        let c = board * Point3::new(100.0, 75.0, 0.0);
        for p in &presets {
            let cam = crate::geometry::pose::iso_from_matrix(
                &crate::geometry::pose::matrix_from_rows(&p.base_from_cam),
                "c",
            )
            .unwrap();
            let in_cam = cam.inverse() * c;
            assert!(
                (in_cam.z - 400.0).abs() < 1e-6 && in_cam.x.abs() < 1e-6 && in_cam.y.abs() < 1e-6
            );
        }
    }
}
