//! Named point lists (targets, fiducials) as CSV: `name,x_mm,y_mm,z_mm` rows under an optional
//! `# coordinate_system: LPS|RAS` header, as 3D Slicer writes it. LPS is assumed when the
//! header is absent; RAS lists are converted to LPS on reading (x and y negated).

use std::path::Path;

use crate::geometry::Point3;
use crate::{Error, Result};

/// A named point (mm, LPS).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedPoint {
    pub name: String,
    pub position: Point3,
}

/// Reads a point list into LPS mm.
pub fn read_csv(path: &Path) -> Result<Vec<NamedPoint>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut ras = false;
    let mut declared: Option<(usize, bool)> = None;
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(comment) = line.strip_prefix('#') {
            if let Some(cs) = comment.trim().strip_prefix("coordinate_system:") {
                ras = match cs.trim().to_ascii_uppercase().as_str() {
                    "LPS" | "0" => false,
                    "RAS" | "1" => true,
                    other => {
                        return Err(Error::format(
                            path,
                            format!("line {}: unknown coordinate system `{other}`", ln + 1),
                        ))
                    }
                };
                match declared {
                    Some((first, was)) if was != ras => {
                        return Err(Error::format(
                            path,
                            format!(
                                "line {}: coordinate_system {} contradicts line {first} ({}): which frame are the points in?",
                                ln + 1,
                                if ras { "RAS" } else { "LPS" },
                                if was { "RAS" } else { "LPS" }
                            ),
                        ))
                    }
                    Some(_) => {}
                    None => declared = Some((ln + 1, ras)),
                }
            }
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() < 4 {
            return Err(Error::format(
                path,
                format!("line {}: expected name,x,y,z", ln + 1),
            ));
        }
        let nums: Option<Vec<f64>> = cells[1..4].iter().map(|c| c.parse().ok()).collect();
        let Some(v) = nums else {
            if out.is_empty() {
                continue; // a header row such as name,x_mm,y_mm,z_mm
            }
            return Err(Error::format(
                path,
                format!("line {}: coordinates are not numbers", ln + 1),
            ));
        };
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::format(
                path,
                format!("line {}: coordinates are not finite", ln + 1),
            ));
        }
        let (x, y) = if ras { (-v[0], -v[1]) } else { (v[0], v[1]) };
        out.push(NamedPoint {
            name: cells[0].to_string(),
            position: Point3::new(x, y, v[2]),
        });
    }
    if out.is_empty() {
        return Err(Error::format(path, "no points"));
    }
    Ok(out)
}

/// Writes a point list (LPS mm) atomically, with the coordinate-system header.
pub fn write_csv(path: &Path, points: &[NamedPoint], force: bool) -> Result<()> {
    super::atomic_write(path, force, |w| {
        let mut s = String::from("# coordinate_system: LPS\nname,x_mm,y_mm,z_mm\n");
        for p in points {
            s += &format!(
                "{},{:.4},{:.4},{:.4}\n",
                p.name, p.position.x, p.position.y, p.position.z
            );
        }
        w.write_all(s.as_bytes()).map_err(super::werr)
    })
}

/// Reads the control points of a 3D Slicer markups file (`.mrk.json`) into LPS mm; every
/// markup in the file contributes its points, `coordinateSystem` RAS is converted.
pub fn read_markups(path: &Path) -> Result<Vec<NamedPoint>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))?;
    let markups = v["markups"]
        .as_array()
        .ok_or_else(|| Error::format(path, "no `markups` list"))?;
    let mut out = Vec::new();
    for (m, mk) in markups.iter().enumerate() {
        let ras = match mk["coordinateSystem"].as_str().unwrap_or("LPS") {
            "LPS" => false,
            "RAS" => true,
            other => {
                return Err(Error::format(
                    path,
                    format!("markup {m}: coordinate system `{other}`"),
                ))
            }
        };
        if let Some(u) = mk["coordinateUnits"].as_str() {
            if u != "mm" {
                return Err(Error::format(
                    path,
                    format!("markup {m}: units `{u}`, expected mm"),
                ));
            }
        }
        for (i, cp) in mk["controlPoints"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or(&[])
            .iter()
            .enumerate()
        {
            let pos: Vec<f64> = cp["position"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            if pos.len() != 3 || pos.iter().any(|x| !x.is_finite()) {
                return Err(Error::format(
                    path,
                    format!("markup {m} point {i}: position is not three numbers"),
                ));
            }
            let (x, y) = if ras {
                (-pos[0], -pos[1])
            } else {
                (pos[0], pos[1])
            };
            let name = cp["label"]
                .as_str()
                .map(str::to_string)
                .unwrap_or_else(|| format!("P{}", i + 1));
            out.push(NamedPoint {
                name,
                position: Point3::new(x, y, pos[2]),
            });
        }
    }
    if out.is_empty() {
        return Err(Error::format(path, "no control points"));
    }
    Ok(out)
}

/// Writes points as a 3D Slicer markups file (one fiducial list, LPS mm).
pub fn write_markups(path: &Path, points: &[NamedPoint], force: bool) -> Result<()> {
    let cps: Vec<serde_json::Value> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            serde_json::json!({
                "id": (i + 1).to_string(), "label": p.name,
                "position": [p.position.x, p.position.y, p.position.z], "positionStatus": "defined",
            })
        })
        .collect();
    let doc = serde_json::json!({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [{ "type": "Fiducial", "coordinateSystem": "LPS", "coordinateUnits": "mm", "controlPoints": cps }],
    });
    super::json::write_json(path, &doc, force)
}

/// Reads a point list by extension: `.mrk.json` (Slicer markups) or CSV.
pub fn read_points(path: &Path) -> Result<Vec<NamedPoint>> {
    if path
        .to_string_lossy()
        .to_ascii_lowercase()
        .ends_with(".json")
    {
        read_markups(path)
    } else {
        read_csv(path)
    }
}

/// Names points `T01`, `T02`, … (targets).
pub fn numbered(points: &[Point3]) -> Vec<NamedPoint> {
    points
        .iter()
        .enumerate()
        .map(|(i, p)| NamedPoint {
            name: format!("T{:02}", i + 1),
            position: *p,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_ras() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        let pts = numbered(&[Point3::new(1.0, 2.0, 3.0), Point3::new(-4.0, 5.5, 6.25)]);
        write_csv(&p, &pts, false).unwrap();
        assert_eq!(read_csv(&p).unwrap(), pts);
        let r = dir.path().join("r.csv");
        std::fs::write(&r, "# coordinate_system: RAS\nA,1,2,3\n").unwrap();
        assert_eq!(
            read_csv(&r).unwrap()[0].position,
            Point3::new(-1.0, -2.0, 3.0)
        );
        std::fs::write(&r, "A,1,x,3\n").unwrap();
        assert!(read_csv(&r).unwrap_err().to_string().contains("r.csv"));
        // Slicer markups: round trip, and RAS input converted
        let m = dir.path().join("t.mrk.json");
        write_markups(&m, &pts, false).unwrap();
        assert_eq!(read_points(&m).unwrap(), pts);
        std::fs::write(&m, r#"{"markups":[{"coordinateSystem":"RAS","controlPoints":[{"label":"N","position":[1,2,3]}]}]}"#).unwrap();
        assert_eq!(
            read_markups(&m).unwrap()[0].position,
            Point3::new(-1.0, -2.0, 3.0)
        );
    }
}
