//! Pivot calibration (seed `000`): a tool held by the robot (or a tracker) is turned about its
//! tip resting in a fixed divot; every pose `T_base_tool_i` then maps the unknown tip offset
//! `p_tool` to the same unknown point `p_base`: `R_i p_tool + t_i = p_base`. Linear least
//! squares in the six unknowns, with the residual per pose and a check that the rotations span
//! enough directions to fix the tip.

use nalgebra::{Matrix3, Matrix6, Vector6};
use serde::Serialize;

use crate::geometry::{Iso3, Point3, Vector3};
use crate::{Error, Result};

/// The tip offset and the pivot point with their residuals.
#[derive(Debug, Clone, Serialize)]
pub struct Pivot {
    /// Tip in the tool (flange) frame (mm).
    pub tip_tool_mm: [f64; 3],
    /// The divot in the base frame (mm).
    pub pivot_base_mm: [f64; 3],
    /// RMS and largest distance of the per-pose tip from the pivot point (mm).
    pub rms_mm: f64,
    pub max_mm: f64,
    /// Largest angle between two poses (degrees): the tip is poorly fixed under ~20°.
    pub rotation_range_deg: f64,
    pub warnings: Vec<String>,
}

/// Solves the pivot from at least four poses.
pub fn pivot(base_from_tool: &[Iso3]) -> Result<Pivot> {
    let n = base_from_tool.len();
    if n < 4 {
        return Err(Error::invalid(
            "pivot poses",
            format!("needs at least 4 poses, got {n}"),
        ));
    }
    let mut range: f64 = 0.0;
    for a in base_from_tool {
        for b in base_from_tool {
            range = range.max(a.rotation.angle_to(&b.rotation));
        }
    }
    let range_deg = range.to_degrees();
    if range_deg < 5.0 {
        return Err(Error::invalid(
            "pivot poses",
            format!("the tool turned by only {range_deg:.1}°: pivot it by 20–40° about at least two axes"),
        ));
    }
    // Normal equations of [R_i  −I] [p_tool; p_base] = −t_i.
    let (mut ata, mut atb) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
    for p in base_from_tool {
        let r = p.rotation.to_rotation_matrix().into_inner();
        let mut a = nalgebra::SMatrix::<f64, 3, 6>::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-Matrix3::identity()));
        ata += a.transpose() * a;
        atb += a.transpose() * (-p.translation.vector);
    }
    let e = ata.symmetric_eigen();
    if e.eigenvalues.min() < 1e-6 * e.eigenvalues.max() {
        return Err(Error::invalid(
            "pivot poses",
            "the rotations are about one axis only: the tip is free along it; pivot about a second axis",
        ));
    }
    let x = ata
        .cholesky()
        .ok_or_else(|| Error::invalid("pivot poses", "singular pivot system"))?
        .solve(&atb);
    let tip = Vector3::new(x[0], x[1], x[2]);
    let pivot = Point3::new(x[3], x[4], x[5]);
    let d: Vec<f64> = base_from_tool
        .iter()
        .map(|p| (p * Point3::from(tip) - pivot).norm())
        .collect();
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let max = d.iter().copied().fold(0.0, f64::max);
    let mut warnings = Vec::new();
    if range_deg < 20.0 {
        warnings.push(format!(
            "the tool turned by only {range_deg:.1}°: the tip offset is poorly determined"
        ));
    }
    if max > 3.0 * rms.max(1e-9) && max > 0.5 {
        warnings.push(format!(
            "one pose is {max:.2} mm off the pivot (RMS {rms:.2} mm): did the tip slip?"
        ));
    }
    Ok(Pivot {
        tip_tool_mm: tip.into(),
        pivot_base_mm: pivot.coords.into(),
        rms_mm: rms,
        max_mm: max,
        rotation_range_deg: range_deg,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use rand::{Rng, SeedableRng};

    #[test]
    fn recovers_tip_and_pivot_and_refuses_one_axis() {
        let tip = Vector3::new(3.0, -2.0, 150.0);
        let divot = Point3::new(400.0, 50.0, 120.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut poses = Vec::new();
        for _ in 0..20 {
            let w = Vector3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(-3.0..3.0),
            );
            let r = UnitQuaternion::from_scaled_axis(w);
            // Place the tool so the tip sits on the pivot, plus 0.1 mm of tracking noise.
            let noise = Vector3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            );
            let t = divot.coords - r * tip + noise;
            poses.push(Iso3::from_parts(t.into(), r));
        }
        let p = pivot(&poses).unwrap();
        assert!((Vector3::from(p.tip_tool_mm) - tip).norm() < 0.2, "{p:?}");
        assert!(
            (Point3::from(p.pivot_base_mm) - divot).norm() < 0.2,
            "{p:?}"
        );
        assert!(p.rms_mm < 0.2 && p.warnings.is_empty(), "{p:?}");
        let one_axis: Vec<Iso3> = (0..8)
            .map(|i| {
                let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2 * i as f64);
                Iso3::from_parts((divot.coords - r * tip).into(), r)
            })
            .collect();
        assert!(pivot(&one_axis)
            .unwrap_err()
            .to_string()
            .contains("one axis"));
        assert!(pivot(&poses[..3]).is_err());
    }
}
