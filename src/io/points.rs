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
    }
}
