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
    crate::limits::check_count("views", views, 1, crate::limits::MAX_FRAMES)?;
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

/// A presets file read back: the flange poses to play, in order, and the hand-eye they were
/// planned with.
#[derive(Debug, Clone)]
pub struct Presets {
    pub base_from_flange: Vec<Pose<Base, Flange>>,
    pub flange_from_cam: Pose<Flange, Cam>,
}

/// Reads a presets file written by [`write`], checking its format, version and every pose (the
/// preset at fault is named).
pub fn read(path: &Path) -> Result<Presets> {
    let what = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::invalid(&what, format!("not JSON: {e}")))?;
    if doc["format"] != "camreg-presets" {
        return Err(Error::invalid(
            &what,
            "not a camreg presets file (\"format\")",
        ));
    }
    if doc["version"] != 1 {
        return Err(Error::invalid(
            &what,
            format!("presets version {} (this build reads 1)", doc["version"]),
        ));
    }
    let rows = |v: &serde_json::Value, field: &str| -> Result<[[f64; 4]; 4]> {
        serde_json::from_value(v.clone())
            .map_err(|e| Error::invalid(&what, format!("{field}: not a 4x4 matrix ({e})")))
    };
    let flange_from_cam = Pose::from_rows(&rows(&doc["T_flange_cam"], "T_flange_cam")?, &what)?;
    let list = doc["presets"]
        .as_array()
        .filter(|a| !a.is_empty())
        .ok_or_else(|| Error::invalid(&what, "no presets"))?;
    let base_from_flange = list
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let at = format!("{what}: preset {i}");
            Pose::from_rows(&rows(&p["T_base_flange"], &at)?, &at)
        })
        .collect::<Result<_>>()?;
    Ok(Presets {
        base_from_flange,
        flange_from_cam,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Iso3;
    use crate::geometry::Vector3;

    #[test]
    fn presets_round_trip_and_bad_files_are_named() {
        let x = Pose::<Flange, Cam>::from_iso(Iso3::new(
            Vector3::new(30.0, -40.0, 90.0),
            Vector3::new(0.0, 0.1, 1.2),
        ));
        let ps = plan(&Point3::new(600.0, 0.0, 150.0), 350.0, 12, &x, 1000.0).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("presets.json");
        write(&path, &ps, &x, false).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back.base_from_flange.len(), ps.len());
        for (a, b) in back.base_from_flange.iter().zip(&ps) {
            let m = a.to_rows();
            for (x, y) in m.iter().flatten().zip(b.base_from_flange.iter().flatten()) {
                assert!((x - y).abs() < 1e-9);
            }
        }
        // a preset whose rotation is not one
        let mut doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        doc["presets"][3]["T_base_flange"][0][0] = serde_json::json!(2.0);
        std::fs::write(&path, doc.to_string()).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("preset 3") && e.contains("orthonormal"), "{e}");
        doc["version"] = serde_json::json!(7);
        std::fs::write(&path, doc.to_string()).unwrap();
        assert!(read(&path).unwrap_err().to_string().contains("version 7"));
        std::fs::write(&path, "{}").unwrap();
        assert!(read(&path)
            .unwrap_err()
            .to_string()
            .contains("not a camreg presets"));
    }
}
