//! Capture presets: camera poses on two arcs around a head, looking at its centre (seed `002`
//! Fig. 2), turned into flange poses the robot can play with the hand-eye transform, and
//! checked against a reach sphere.

use std::path::Path;

use serde::Serialize;

use crate::geometry::pose::{Base, Cam, Flange};
use crate::geometry::{Point3, Pose};
use crate::sim::rgbd::arc_views;
use crate::{Error, Result};

/// One preset: where the flange goes, and where the camera then is.
#[derive(Debug, Clone, Serialize)]
pub struct Preset {
    #[serde(rename = "T_base_flange")]
    pub base_from_flange: [[f64; 4]; 4],
    #[serde(rename = "T_base_cam")]
    pub base_from_cam: [[f64; 4]; 4],
    /// Distance of the flange from the base origin (mm).
    pub reach_mm: f64,
}

/// Plans `views` presets `distance_mm` from `head_centre` (base frame, z up), keeping those whose
/// flange lies within `max_reach_mm` of the base origin. Errors when none is reachable.
pub fn plan(
    head_centre: &Point3,
    distance_mm: f64,
    views: usize,
    flange_from_cam: &Pose<Flange, Cam>,
    max_reach_mm: f64,
) -> Result<Vec<Preset>> {
    if views == 0 || distance_mm.is_nan() || distance_mm <= 0.0 {
        return Err(Error::param(
            "views/distance",
            views,
            "need at least one view at a positive distance",
        ));
    }
    let all: Vec<Pose<Base, Cam>> = arc_views(head_centre, distance_mm, views);
    let presets: Vec<Preset> = all
        .iter()
        .map(|c| {
            let f: Pose<Base, Flange> = *c * flange_from_cam.inverse();
            Preset {
                base_from_flange: f.to_rows(),
                base_from_cam: c.to_rows(),
                reach_mm: f.iso().translation.vector.norm(),
            }
        })
        .filter(|p| p.reach_mm <= max_reach_mm)
        .collect();
    if presets.is_empty() {
        return Err(Error::invalid(
            "presets",
            format!(
                "no pose is within the {max_reach_mm} mm reach: move the head closer to the robot"
            ),
        ));
    }
    Ok(presets)
}

/// Writes presets as JSON (`{"format": "camreg-presets", "version": 1, "presets": [...]}`).
pub fn write(
    path: &Path,
    presets: &[Preset],
    flange_from_cam: &Pose<Flange, Cam>,
    force: bool,
) -> Result<()> {
    let doc = serde_json::json!({
        "format": "camreg-presets",
        "version": 1,
        "T_flange_cam": flange_from_cam.to_rows(),
        "presets": presets,
    });
    crate::io::json::write_json(path, &doc, force)
}
