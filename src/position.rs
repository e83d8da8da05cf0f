//! The robot-positioning helper (REMS, seed `004`): from the registration `T_base_ct`, the tool
//! calibration `T_flange_tool` and a plan in CT — a tool pose, or an entry point and a target
//! with a stand-off `d` (seed `000` Fig. 3: the tool's z axis points from entry to target and its
//! origin stops `d` short of the target) — the flange goal pose in the base frame, the move from
//! the current flange pose, and whether the goal lies in the robot's reach box.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use serde::Serialize;

use crate::geometry::pose::{Base, Ct, Flange, Tool};
use crate::geometry::{Iso3, Point3, Pose, Vector3};
use crate::{Error, Result};

/// A plan in CT (LPS mm).
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// The tool pose itself.
    ToolPose(Pose<Ct, Tool>),
    /// A straight path: the tool axis from `entry` to `target`, its origin `standoff_mm` short.
    Trajectory {
        entry: Point3,
        target: Point3,
        standoff_mm: f64,
    },
}

impl Plan {
    /// The planned path in CT as (entry, target); for a bare tool pose, a point 60 mm back along
    /// its z axis and its origin.
    pub fn path(&self) -> (Point3, Point3) {
        match self {
            Plan::Trajectory { entry, target, .. } => (*entry, *target),
            Plan::ToolPose(p) => {
                let origin = Point3::from(p.iso().translation.vector);
                (origin - p.transform_vector(&Vector3::z()) * 60.0, origin)
            }
        }
    }
}

/// The registration's predicted error (its stored pose covariance, `register::budget`) at the
/// plan's own points: the entry and the target, or a bare tool pose's origin.
pub fn predicted_at_plan(
    covariance: &crate::register::budget::StoredCovariance,
    plan: &Plan,
) -> Result<Vec<crate::register::budget::TargetPrediction>> {
    let points = match plan {
        Plan::Trajectory { entry, target, .. } => vec![("entry", *entry), ("target", *target)],
        Plan::ToolPose(p) => vec![("tool", Point3::from(p.iso().translation.vector))],
    };
    points.iter().map(|(n, p)| covariance.at(n, p)).collect()
}

/// An axis-aligned box in the base frame (mm) the flange origin must stay in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReachBox {
    pub min_mm: [f64; 3],
    pub max_mm: [f64; 3],
}

impl Default for ReachBox {
    /// A box inside the 800 mm reach of a KUKA LBR Med 7 R800 mounted upright.
    fn default() -> Self {
        ReachBox {
            min_mm: [-800.0, -800.0, -300.0],
            max_mm: [800.0, 800.0, 1100.0],
        }
    }
}

impl ReachBox {
    pub fn contains(&self, p: &Point3) -> bool {
        (0..3).all(|i| p[i] >= self.min_mm[i] && p[i] <= self.max_mm[i])
    }
}

/// The move from the current flange pose to the goal, in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Move {
    pub translation_mm: [f64; 3],
    pub distance_mm: f64,
    /// Rotation `R_goal · R_currentᵀ` as a unit axis (base frame) and an angle.
    pub rotation_axis_base: [f64; 3],
    pub rotation_deg: f64,
}

/// The goal and what it takes to get there.
#[derive(Debug, Clone)]
pub struct Goal {
    pub base_from_flange: Pose<Base, Flange>,
    pub base_from_tool: Pose<Base, Tool>,
    pub ct_from_tool: Pose<Ct, Tool>,
    pub movement: Option<Move>,
    pub reachable: bool,
}

/// The tool pose in CT for a plan; the roll about the tool axis is taken from `roll_hint_ct`
/// (a direction in CT, e.g. the current tool x axis), else from the CT axes.
pub fn tool_pose(plan: &Plan, roll_hint_ct: Option<Vector3>) -> Result<Pose<Ct, Tool>> {
    let (entry, target, d) = match plan {
        Plan::ToolPose(p) => return Ok(*p),
        Plan::Trajectory {
            entry,
            target,
            standoff_mm,
        } => (entry, target, *standoff_mm),
    };
    let vals = entry
        .coords
        .iter()
        .chain(target.coords.iter())
        .chain(std::iter::once(&d));
    if vals.into_iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "plan",
            "entry, target and stand-off must be finite",
        ));
    }
    if d < 0.0 {
        return Err(Error::invalid(
            "plan",
            format!("stand-off {d} mm is negative"),
        ));
    }
    let z = (target - entry).try_normalize(1e-9).ok_or_else(|| {
        Error::invalid(
            "plan",
            "entry and target coincide: the tool axis is undefined",
        )
    })?;
    // Roll: the hint, else CT x, else CT y, made perpendicular to the axis.
    let candidates = roll_hint_ct.into_iter().chain([Vector3::x(), Vector3::y()]);
    let x = candidates
        .filter_map(|h| (h - z * z.dot(&h)).try_normalize(1e-6))
        .next()
        .ok_or_else(|| Error::invalid("plan", "the tool axis is not finite"))?;
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let origin = target - z * d;
    Ok(Pose::from_iso(Iso3::from_parts(
        origin.coords.into(),
        UnitQuaternion::from_rotation_matrix(&r),
    )))
}

/// The flange goal for a plan.
pub fn goal(
    base_from_ct: &Pose<Base, Ct>,
    flange_from_tool: &Pose<Flange, Tool>,
    plan: &Plan,
    current: Option<&Pose<Base, Flange>>,
    reach: &ReachBox,
) -> Result<Goal> {
    // Keep the roll of the tool the robot holds now, if known.
    let hint = current.map(|c| {
        let base_from_tool = *c * *flange_from_tool;
        base_from_ct
            .inverse()
            .transform_vector(&base_from_tool.transform_vector(&Vector3::x()))
    });
    let ct_from_tool = tool_pose(plan, hint)?;
    let base_from_tool = *base_from_ct * ct_from_tool;
    let base_from_flange = base_from_tool * flange_from_tool.inverse();
    let movement = current.map(|c| {
        let t = base_from_flange.iso().translation.vector - c.iso().translation.vector;
        let dr = base_from_flange.iso().rotation * c.iso().rotation.inverse();
        let (axis, angle) = dr
            .axis_angle()
            .map(|(a, g)| (a.into_inner(), g))
            .unwrap_or((Vector3::z(), 0.0));
        Move {
            translation_mm: t.into(),
            distance_mm: t.norm(),
            rotation_axis_base: axis.into(),
            rotation_deg: angle.to_degrees(),
        }
    });
    let reachable = reach.contains(&Point3::from(base_from_flange.iso().translation.vector));
    Ok(Goal {
        base_from_flange,
        base_from_tool,
        ct_from_tool,
        movement,
        reachable,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_pose<A, B>(rng: &mut impl Rng) -> Pose<A, B> {
        let w = Vector3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
        );
        let t = Vector3::new(
            rng.random_range(-500.0..500.0),
            rng.random_range(-500.0..500.0),
            rng.random_range(-500.0..500.0),
        );
        Pose::from_iso(Iso3::from_parts(
            t.into(),
            UnitQuaternion::from_scaled_axis(w),
        ))
    }

    /// On random plans and registrations the tool origin lands `d` short of the target on the
    /// planned axis, to 1e-9 mm and 1e-9 rad.
    #[test]
    fn the_tool_reaches_the_target_minus_the_standoff() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..1000 {
            let base_from_ct: Pose<Base, Ct> = random_pose(&mut rng);
            let flange_from_tool: Pose<Flange, Tool> = random_pose(&mut rng);
            let current: Pose<Base, Flange> = random_pose(&mut rng);
            let entry = Point3::new(
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
            );
            let target = entry
                + Vector3::new(
                    rng.random_range(-80.0..80.0),
                    rng.random_range(-80.0..80.0),
                    rng.random_range(-80.0..80.0),
                );
            let d = rng.random_range(0.0..50.0);
            let plan = Plan::Trajectory {
                entry,
                target,
                standoff_mm: d,
            };
            let g = goal(
                &base_from_ct,
                &flange_from_tool,
                &plan,
                Some(&current),
                &ReachBox::default(),
            )
            .unwrap();
            // Where the flange goal puts the tool, in CT.
            let tool_in_ct = base_from_ct.inverse() * g.base_from_flange * flange_from_tool;
            let origin = Point3::from(tool_in_ct.iso().translation.vector);
            let axis = tool_in_ct.transform_vector(&Vector3::z());
            let dir = (target - entry).normalize();
            let scale = 1.0 + target.coords.norm() + base_from_ct.iso().translation.vector.norm();
            assert!(
                (origin - (target - dir * d)).norm() < 1e-9 * scale,
                "{}",
                (origin - (target - dir * d)).norm()
            );
            // atan2 of |a × b| and a · b: acos loses half the digits near 0.
            let angle = axis.cross(&dir).norm().atan2(axis.dot(&dir));
            assert!(angle < 1e-9, "{angle}");
            // The move takes the current flange to the goal.
            let m = g.movement.unwrap();
            let rot = UnitQuaternion::from_scaled_axis(
                Vector3::from(m.rotation_axis_base) * m.rotation_deg.to_radians(),
            );
            let moved = rot * current.iso().rotation;
            assert!(moved.angle_to(&g.base_from_flange.iso().rotation) < 1e-9);
            let t = current.iso().translation.vector + Vector3::from(m.translation_mm);
            assert!((t - g.base_from_flange.iso().translation.vector).norm() < 1e-9 * scale);
        }
    }

    #[test]
    fn bad_plans_are_errors() {
        let p = Plan::Trajectory {
            entry: Point3::origin(),
            target: Point3::origin(),
            standoff_mm: 5.0,
        };
        assert!(tool_pose(&p, None)
            .unwrap_err()
            .to_string()
            .contains("coincide"));
        let p = Plan::Trajectory {
            entry: Point3::origin(),
            target: Point3::new(0.0, 0.0, 1.0),
            standoff_mm: f64::NAN,
        };
        assert!(tool_pose(&p, None).is_err());
    }
}
