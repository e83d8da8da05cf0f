//! Importing a folder of images and a pose file into a capture folder (`camreg capture
//! --backend files`): one `T_base_flange` per line as 16 numbers of a row-major 4×4 (the
//! `RobotPosesVec.txt` layout), in metres or mm; line i goes with the i-th image in name order.

use std::path::{Path, PathBuf};

use super::manifest::{self, Calibration, Frame, Manifest, Provenance};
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
        let at = format!("{} line {}", path.display(), ln + 1);
        if let Some(p) = parse_pose_line(line, unit, &at).map_err(|m| Error::format(path, m))? {
            poses.push(p);
        }
    }
    if poses.is_empty() {
        return Err(Error::format(path, "no poses"));
    }
    Ok(poses)
}

/// One line of a pose file: 16 numbers (row-major `T_base_flange`, translation in `unit`)
/// separated by spaces or commas; `None` for a blank line or a `#` comment. The error message
/// names `at`.
pub fn parse_pose_line(
    line: &str,
    unit: Unit,
    at: &str,
) -> std::result::Result<Option<Pose<Base, Flange>>, String> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(None);
    }
    let v: Vec<f64> = line
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("{at}: `{t}` is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    if v.len() != 16 {
        return Err(format!(
            "{at}: {} numbers, expected 16 (a row-major 4x4)",
            v.len()
        ));
    }
    let mut rows = [[0.0; 4]; 4];
    for (i, x) in v.into_iter().enumerate() {
        rows[i / 4][i % 4] = x;
    }
    for row in rows.iter_mut().take(3) {
        row[3] *= unit.to_mm();
    }
    Pose::from_rows(&rows, at)
        .map(Some)
        .map_err(|e| e.to_string())
}

/// Poses typed at a prompt, one per image, for a robot guided by hand: the user reads the
/// flange pose off the controller and types its 16 numbers. A line that does not parse is
/// explained and asked for again; the input ending early is an error naming the image.
pub fn read_poses_prompted(
    images: &[PathBuf],
    unit: Unit,
    input: &mut impl std::io::BufRead,
    prompt: &mut impl std::io::Write,
) -> Result<Vec<Pose<Base, Flange>>> {
    let io = |e| Error::io("<prompt>", e);
    let mut poses = Vec::with_capacity(images.len());
    for img in images {
        let name = img.file_name().unwrap_or_default().to_string_lossy();
        loop {
            write!(
                prompt,
                "T_base_flange for {name} (16 numbers, row-major, translation in {}): ",
                unit.name()
            )
            .and_then(|_| prompt.flush())
            .map_err(io)?;
            let mut line = String::new();
            if input.read_line(&mut line).map_err(io)? == 0 {
                return Err(Error::invalid(
                    "typed poses",
                    format!("the input ended before the pose of {name}"),
                ));
            }
            match parse_pose_line(&line, unit, &name) {
                Ok(Some(p)) => {
                    poses.push(p);
                    break;
                }
                Ok(None) => {}
                Err(m) => writeln!(prompt, "  {m}; type it again").map_err(io)?,
            }
        }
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

/// Builds a capture folder at `out` from images and poses (copied in, names kept in order),
/// with the hand-eye and uncertainty of `calibration`.
pub fn import(
    images: &Path,
    poses: &Path,
    pose_unit: Unit,
    intrinsics: Intrinsics,
    calibration: &Calibration,
    out: &Path,
    force: bool,
) -> Result<Manifest> {
    intrinsics.validate("camera")?;
    let files = list_images(images)?;
    // `-`: typed at the prompt, one per image
    let poses = if poses.as_os_str() == "-" {
        let stdin = std::io::stdin();
        read_poses_prompted(&files, pose_unit, &mut stdin.lock(), &mut std::io::stderr())?
    } else {
        read_pose_file(poses, pose_unit)?
    };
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
    for (k, (f, pose)) in files.iter().zip(&poses).enumerate() {
        let file = f
            .file_name()
            .ok_or_else(|| Error::invalid(f.display().to_string(), "is not a file name"))?;
        let name = format!("rgb/{}", file.to_string_lossy());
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
    calibration.apply(&mut m);
    manifest::write(out, &m, force)?;
    Ok(m)
}

#[cfg(test)]
mod prompt_tests {
    use super::*;

    #[test]
    fn typed_poses_are_asked_again_when_wrong_and_refused_when_missing() {
        let images: Vec<PathBuf> = ["a.png", "b.png"].map(PathBuf::from).to_vec();
        let typed =
            "1 0 0 0.1 0 1 0 0.2 0 0 1 0.3 0 0 0 1\n1 2 3\n\n1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1\n";
        let mut out = Vec::new();
        let poses = read_poses_prompted(&images, Unit::M, &mut typed.as_bytes(), &mut out).unwrap();
        assert_eq!(poses.len(), 2);
        // metres → mm
        let t = poses[0].iso().translation.vector;
        assert!((t - crate::geometry::Vector3::new(100.0, 200.0, 300.0)).norm() < 1e-9);
        let said = String::from_utf8(out).unwrap();
        assert!(said.contains("b.png: 3 numbers, expected 16"), "{said}");
        assert_eq!(said.matches("T_base_flange for b.png").count(), 3);
        let e = read_poses_prompted(
            &images,
            Unit::Mm,
            &mut "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n".as_bytes(),
            &mut Vec::new(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ended before the pose of b.png"), "{e}");
    }
}
