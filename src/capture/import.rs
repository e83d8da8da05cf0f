//! Importing a folder of images and a pose file into a capture folder (`camreg capture
//! --backend files`): one `T_base_flange` per line as 16 numbers of a row-major 4×4 (the
//! `RobotPosesVec.txt` layout), in metres or mm; line i goes with the i-th image in name order.

use std::path::{Path, PathBuf};

use super::manifest::{self, Frame, Manifest, Provenance};
use crate::camera::Intrinsics;
use crate::geometry::pose::{Base, Flange};
use crate::geometry::Pose;
use crate::io::Unit;
use crate::{Error, Result};

/// Reads a pose file: one row-major 4×4 per non-empty line, translations scaled to mm.
pub fn read_pose_file(path: &Path, unit: Unit) -> Result<Vec<Pose<Base, Flange>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut poses = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
            .map(|t| {
                t.parse::<f64>().map_err(|_| {
                    Error::format(path, format!("line {}: `{t}` is not a number", ln + 1))
                })
            })
            .collect::<Result<_>>()?;
        if v.len() != 16 {
            return Err(Error::format(
                path,
                format!(
                    "line {}: {} numbers, expected 16 (a row-major 4x4)",
                    ln + 1,
                    v.len()
                ),
            ));
        }
        let mut rows = [[0.0; 4]; 4];
        for (i, x) in v.into_iter().enumerate() {
            rows[i / 4][i % 4] = x;
        }
        for row in rows.iter_mut().take(3) {
            row[3] *= unit.to_mm();
        }
        poses.push(Pose::from_rows(
            &rows,
            &format!("{} line {}", path.display(), ln + 1),
        )?);
    }
    if poses.is_empty() {
        return Err(Error::format(path, "no poses"));
    }
    Ok(poses)
}

/// Images (`.png`, `.jpg`, `.jpeg`, `.bmp`) of a folder, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase)
                .is_some_and(|e| ["png", "jpg", "jpeg", "bmp"].contains(&e.as_str()))
        })
        .collect();
    out.sort();
    Ok(out)
}

/// Builds a capture folder at `out` from images and poses (copied in, names kept in order).
pub fn import(
    images: &Path,
    poses: &Path,
    pose_unit: Unit,
    intrinsics: Intrinsics,
    flange_from_cam: Option<[[f64; 4]; 4]>,
    out: &Path,
    force: bool,
) -> Result<Manifest> {
    intrinsics.validate("camera")?;
    let files = list_images(images)?;
    let poses = read_pose_file(poses, pose_unit)?;
    if files.len() != poses.len() {
        return Err(Error::invalid(
            "capture import",
            format!(
                "{} images in {} but {} poses",
                files.len(),
                images.display(),
                poses.len()
            ),
        ));
    }
    crate::io::check_output(&out.join("manifest.json"), force)?;
    std::fs::create_dir_all(out.join("rgb")).map_err(|e| Error::io(out.join("rgb"), e))?;
    let mut m = Manifest::new(
        intrinsics,
        Provenance {
            source: "files".into(),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: None,
            notes: format!(
                "imported from {} with poses in {}",
                images.display(),
                pose_unit.name()
            ),
        },
    );
    m.flange_from_cam = flange_from_cam;
    for (k, (f, pose)) in files.iter().zip(&poses).enumerate() {
        let name = format!("rgb/{}", f.file_name().expect("a file").to_string_lossy());
        let dest = out.join(&name);
        crate::io::check_output(&dest, force)?;
        std::fs::copy(f, &dest).map_err(|e| Error::io(f, e))?;
        m.frames.push(Frame {
            rgb: Some(name),
            depth: None,
            depth_unit_mm: None,
            base_from_flange: pose.to_rows(),
            t_ns: k as u64,
        });
    }
    manifest::write(out, &m, force)?;
    Ok(m)
}
