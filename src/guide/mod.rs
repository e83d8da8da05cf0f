//! Live positioning guidance (`camreg guide`, seed `004`'s "visualization of how to position the
//! robot"): each flange pose the robot streams is turned into what the person at the robot
//! reads — the move `camreg position` would give from that pose, the tool against the planned
//! trajectory in CT (the translation still to go along and across the planned axis, the angle
//! between the axes), the error the registration predicts at the target, and whether the tool is
//! within tolerance. [`Guide::reading`] is pure; [`follow`] feeds the readings of a live robot
//! link to a [`Feed`], and [`tracking::watch`] the tracker's word (`camreg track --igtl`), which
//! takes every reading out of tolerance while it says the patient moved or was lost. Nothing
//! here sends the robot anything.

pub mod page;
pub mod tracking;

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::capture::robot::IgtlRobot;
use crate::geometry::pose::{Base, Ct, Flange, Tool};
use crate::geometry::{Point3, Pose, Vector3};
use crate::position::{goal, Plan, ReachBox};
use crate::register::budget::TargetPrediction;
use crate::view::serve::Feed;
use crate::{Error, Result};

/// How close the tool must be to the plan to count as there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerance {
    /// Tool origin to the planned origin (mm).
    pub mm: f64,
    /// Tool axis to the planned axis (degrees).
    pub deg: f64,
}

impl Tolerance {
    /// Checks the tolerance is a usable size: positive, finite, under 50 mm and 45°.
    pub fn new(mm: f64, deg: f64) -> Result<Tolerance> {
        if !(mm.is_finite() && mm > 0.0 && mm <= 50.0) {
            return Err(Error::invalid(
                "tolerance",
                format!("{mm} mm: expected above 0 and at most 50 mm"),
            ));
        }
        if !(deg.is_finite() && deg > 0.0 && deg <= 45.0) {
            return Err(Error::invalid(
                "tolerance",
                format!("{deg}°: expected above 0 and at most 45°"),
            ));
        }
        Ok(Tolerance { mm, deg })
    }
}

/// What the guidance compares every pose with.
#[derive(Debug, Clone)]
pub struct Guide {
    pub base_from_ct: Pose<Base, Ct>,
    pub flange_from_tool: Pose<Flange, Tool>,
    pub plan: Plan,
    pub reach: ReachBox,
    pub tolerance: Tolerance,
    /// The registration's predicted error at the plan's target (or tool origin), if known.
    pub predicted: Option<TargetPrediction>,
}

/// One streamed pose, read against the plan. Distances in mm, angles in degrees; CT is LPS.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reading {
    /// Always "reading" (status messages share the stream).
    pub kind: &'static str,
    /// Count of poses read so far.
    pub seq: u64,
    /// The robot's timestamp of the pose (s).
    pub robot_time_s: f64,
    #[serde(rename = "T_base_flange")]
    pub base_from_flange: [[f64; 4]; 4],
    /// The flange move to the goal, as `camreg position --current` gives it.
    pub distance_mm: f64,
    pub rotation_deg: f64,
    pub translation_base_mm: [f64; 3],
    /// The tool origin's way to the planned origin, along the planned axis (positive: still to
    /// advance towards the target) and across it.
    pub along_mm: f64,
    pub across_mm: f64,
    /// Tool origin to planned origin.
    pub tip_mm: f64,
    /// Tool axis to planned axis.
    pub angle_deg: f64,
    pub in_tolerance: bool,
    pub tolerance_mm: f64,
    pub tolerance_deg: f64,
    /// Whether the goal flange position is inside the reach box.
    pub reachable: bool,
    /// The tool now, in CT: its origin and its z axis.
    pub tool_origin_ct: [f64; 3],
    pub tool_axis_ct: [f64; 3],
    /// What the tracker says (`tracking`, `moved`, `lost`) when one streams to the guide;
    /// the reading is never in tolerance unless it says `tracking`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<String>,
    /// The reading is against the tracked head, not the registration (`--follow`).
    pub followed: bool,
    /// The registration's predicted error at the target: RMS and 95 % bound (mm).
    pub predicted_mm: Option<f64>,
    pub bound95_mm: Option<f64>,
}

impl Guide {
    /// The reading of flange pose `current` (robot time `robot_time_s`, the `seq`-th pose).
    pub fn reading(
        &self,
        current: &Pose<Base, Flange>,
        seq: u64,
        robot_time_s: f64,
    ) -> Result<Reading> {
        let g = goal(
            &self.base_from_ct,
            &self.flange_from_tool,
            &self.plan,
            Some(current),
            &self.reach,
        )?;
        let m = g
            .movement
            .ok_or_else(|| Error::invalid("guide", "no move from the current pose (internal)"))?;
        let ct_from_tool: Pose<Ct, Tool> =
            self.base_from_ct.inverse() * *current * self.flange_from_tool;
        let origin = Point3::from(ct_from_tool.iso().translation.vector);
        let axis = ct_from_tool.transform_vector(&Vector3::z());
        let planned_origin = Point3::from(g.ct_from_tool.iso().translation.vector);
        let planned_axis = g.ct_from_tool.transform_vector(&Vector3::z());
        let to_go = planned_origin - origin;
        let along = to_go.dot(&planned_axis);
        let across = (to_go - planned_axis * along).norm();
        // atan2(|a × b|, a · b) keeps its digits near 0, where acos loses half of them
        let angle = axis
            .cross(&planned_axis)
            .norm()
            .atan2(axis.dot(&planned_axis));
        let angle_deg = angle.to_degrees();
        let tip_mm = to_go.norm();
        Ok(Reading {
            kind: "reading",
            seq,
            robot_time_s,
            base_from_flange: current.to_rows(),
            distance_mm: m.distance_mm,
            rotation_deg: m.rotation_deg,
            translation_base_mm: m.translation_mm,
            along_mm: along,
            across_mm: across,
            tip_mm,
            angle_deg,
            in_tolerance: tip_mm <= self.tolerance.mm && angle_deg <= self.tolerance.deg,
            tolerance_mm: self.tolerance.mm,
            tolerance_deg: self.tolerance.deg,
            reachable: g.reachable,
            tool_origin_ct: origin.coords.into(),
            tool_axis_ct: axis.into(),
            tracking: None,
            followed: false,
            predicted_mm: self.predicted.as_ref().map(|p| p.predicted_mm),
            bound95_mm: self.predicted.as_ref().map(|p| p.bound95_mm),
        })
    }
}

/// How [`follow`] watches the link.
#[derive(Debug, Clone, Copy)]
pub struct FollowOptions {
    /// With no pose for this long the feed says the reading is stale (the indicator must not
    /// stay green on an old pose).
    pub stale_after: Duration,
    /// Read against the tracked head's pose when the tracker says `moved`.
    pub follow_tracking: bool,
}

impl Default for FollowOptions {
    fn default() -> Self {
        FollowOptions {
            stale_after: Duration::from_millis(500),
            follow_tracking: false,
        }
    }
}

/// A status message of the stream: `state` is "waiting", "stale" or "lost".
pub fn status(state: &str, detail: &str) -> String {
    serde_json::json!({"kind": "status", "state": state, "detail": detail}).to_string()
}

/// Follows the robot's pose stream, publishing every pose's reading to `feed` (and a "stale"
/// status while the stream is quiet), until the link fails: then the feed closes with a "lost"
/// status and the error is returned. Never returns otherwise.
pub fn follow(
    robot: &mut IgtlRobot,
    guide: &Guide,
    feed: &Feed,
    opts: &FollowOptions,
    tracked: Option<&std::sync::Mutex<tracking::Tracked>>,
) -> Result<()> {
    feed.publish(status("waiting", "no pose from the robot yet"));
    let mut seq = 0;
    let mut last_pose = Instant::now();
    let mut stale = false;
    loop {
        let sample = match robot.next_pose(opts.stale_after, 2) {
            Ok(s) => s,
            Err(e) => {
                feed.close(status("lost", &e.to_string()));
                return Err(e);
            }
        };
        let Some(sample) = sample else {
            if !stale {
                stale = true;
                let quiet = last_pose.elapsed().as_secs_f64();
                tracing::warn!("no robot pose for {quiet:.1} s");
                feed.publish(status(
                    "stale",
                    &format!("no pose from the robot for over {quiet:.1} s"),
                ));
            }
            continue;
        };
        seq += 1;
        stale = false;
        last_pose = Instant::now();
        let said = tracked.and_then(|t| t.lock().ok().map(|t| t.clone()));
        let followed = match &said {
            Some(t) if opts.follow_tracking && t.state.as_deref() == Some("moved") => {
                t.base_from_ct
            }
            _ => None,
        };
        let mut r = match followed {
            Some(p) => Guide {
                base_from_ct: Pose::from_iso(p),
                ..guide.clone()
            }
            .reading(&sample.pose, seq, sample.t_ns as f64 / 1e9)?,
            None => guide.reading(&sample.pose, seq, sample.t_ns as f64 / 1e9)?,
        };
        if let Some(t) = &said {
            r.tracking = t.state.clone();
            r.followed = followed.is_some();
            // a moved head followed is read against where it is; otherwise only tracking holds
            r.in_tolerance &= t.holds() || r.followed;
        }
        let text = serde_json::to_string(&r)
            .map_err(|e| Error::invalid("guide", format!("a reading as JSON: {e}")))?;
        feed.publish(text);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Iso3;
    use nalgebra::UnitQuaternion;

    fn guide() -> Guide {
        Guide {
            base_from_ct: Pose::from_iso(Iso3::from_parts(
                Vector3::new(400.0, -50.0, 200.0).into(),
                UnitQuaternion::from_euler_angles(0.2, -0.4, 1.1),
            )),
            flange_from_tool: Pose::from_iso(Iso3::translation(0.0, 0.0, 120.0)),
            plan: Plan::Trajectory {
                entry: Point3::new(10.0, 80.0, 40.0),
                target: Point3::new(5.0, 30.0, 20.0),
                standoff_mm: 15.0,
            },
            reach: ReachBox::default(),
            tolerance: Tolerance::new(1.0, 1.0).unwrap(),
            predicted: None,
        }
    }

    /// At the goal every remaining figure is zero and the tool is in tolerance; moved 2 mm
    /// along the planned axis, it is 2 mm short along and 0 across, and out of tolerance.
    #[test]
    fn the_reading_splits_the_way_to_go_along_and_across_the_axis() {
        let g = guide();
        let at = goal(
            &g.base_from_ct,
            &g.flange_from_tool,
            &g.plan,
            None,
            &g.reach,
        )
        .unwrap();
        let r = g.reading(&at.base_from_flange, 1, 0.0).unwrap();
        assert!(r.tip_mm < 1e-9 && r.angle_deg < 1e-6 && r.distance_mm < 1e-9);
        assert!(r.in_tolerance);
        // back off 2 mm along the tool axis (base frame), and 0.5 mm sideways
        let axis_base = at.base_from_tool.transform_vector(&Vector3::z());
        let side_base = at.base_from_tool.transform_vector(&Vector3::x());
        let shift = -axis_base * 2.0 + side_base * 0.5;
        let moved = Pose::from_iso(Iso3::from_parts(
            (at.base_from_flange.iso().translation.vector + shift).into(),
            at.base_from_flange.iso().rotation,
        ));
        let r = g.reading(&moved, 2, 0.0).unwrap();
        assert!((r.along_mm - 2.0).abs() < 1e-9, "{}", r.along_mm);
        assert!((r.across_mm - 0.5).abs() < 1e-9, "{}", r.across_mm);
        assert!((r.distance_mm - shift.norm()).abs() < 1e-9);
        assert!(!r.in_tolerance);
        // tilted by 2° about the tool origin: the angle reads 2°, out of tolerance
        let tilt = UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(side_base),
            2f64.to_radians(),
        );
        let tool = Iso3::from_parts(
            at.base_from_tool.iso().translation,
            tilt * at.base_from_tool.iso().rotation,
        );
        let flange = Pose::from_iso(tool * g.flange_from_tool.iso().inverse());
        let r = g.reading(&flange, 3, 0.0).unwrap();
        assert!((r.angle_deg - 2.0).abs() < 1e-9, "{}", r.angle_deg);
        assert!(r.tip_mm < 1e-9);
        assert!(!r.in_tolerance);
    }

    #[test]
    fn absurd_tolerances_are_refused() {
        for (mm, deg) in [
            (0.0, 1.0),
            (f64::NAN, 1.0),
            (1.0, -1.0),
            (500.0, 1.0),
            (1.0, 90.0),
        ] {
            assert!(Tolerance::new(mm, deg).is_err(), "{mm} {deg}");
        }
    }
}
