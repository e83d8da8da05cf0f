//! Point-cloud and mesh formats with declared units.
//!
//! camreg works in millimetres; files from outside are often in metres, so every reader takes
//! a [`Unit`] and scales to mm. Writers always write mm. Outputs are written atomically
//! (a temporary file in the same folder, then a rename) and never replace an existing file
//! unless asked.

pub mod json;
pub mod obj;
pub mod pcd;
pub mod ply;
pub mod points;
pub mod rosbag;
pub mod slicer;
pub mod stl;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::cloud::PointCloud;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Length unit of a file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    /// Metres (Open3D, PCL, Stanford scans, robot controllers).
    M,
    /// Millimetres (CT, camreg's own files).
    Mm,
}

impl Unit {
    /// Factor that turns a value in this unit into mm.
    pub fn to_mm(self) -> f64 {
        match self {
            Unit::M => 1000.0,
            Unit::Mm => 1.0,
        }
    }

    /// Name as written on the command line.
    pub fn name(self) -> &'static str {
        crate::choice::name_of(self)
    }
}

impl crate::choice::Choice for Unit {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (
            Unit::M,
            "m",
            "Metres (Open3D, PCL, Stanford scans, robot controllers)",
        ),
        (Unit::Mm, "mm", "Millimetres (CT, camreg's own files)"),
    ];
}

/// File formats camreg reads or writes, from the extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Ply,
    Pcd,
    Stl,
    Obj,
}

/// The format of `path` from its extension.
pub fn format_of(path: &Path) -> Result<Format> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("ply") => Ok(Format::Ply),
        Some("pcd") => Ok(Format::Pcd),
        Some("stl") => Ok(Format::Stl),
        Some("obj") => Ok(Format::Obj),
        other => Err(Error::UnsupportedFormat {
            path: path.into(),
            message: format!("extension {other:?}; expected .ply, .pcd, .stl or .obj"),
        }),
    }
}

/// Reads a point cloud (a mesh file gives its vertices) and converts it to mm.
pub fn read_cloud(path: &Path, unit: Unit) -> Result<PointCloud> {
    let mut cloud = match format_of(path)? {
        Format::Ply => ply::read(path)?.0,
        Format::Pcd => pcd::read(path)?,
        Format::Stl => stl::read(path)?.vertex_cloud(),
        Format::Obj => obj::read(path)?.vertex_cloud(),
    };
    cloud.scale(unit.to_mm());
    cloud.validate(&path.display().to_string())?;
    Ok(cloud)
}

/// Reads a triangle mesh and converts it to mm; errors when the file has no triangles.
pub fn read_mesh(path: &Path, unit: Unit) -> Result<TriangleMesh> {
    let mut mesh = match format_of(path)? {
        Format::Ply => {
            let (cloud, faces) = ply::read(path)?;
            TriangleMesh {
                vertices: cloud.points,
                faces,
                vertex_normals: cloud.normals,
            }
        }
        Format::Stl => stl::read(path)?,
        Format::Obj => obj::read(path)?,
        Format::Pcd => {
            return Err(Error::UnsupportedFormat {
                path: path.into(),
                message: "PCD holds points, not a mesh".into(),
            })
        }
    };
    mesh.scale(unit.to_mm());
    mesh.validate(&path.display().to_string())?;
    Ok(mesh)
}

/// What a surface file holds: triangles when it has any, otherwise points.
#[derive(Debug, Clone)]
pub enum Surface {
    Mesh(TriangleMesh),
    Cloud(PointCloud),
}

/// Reads a file as a mesh when it holds triangles (STL, OBJ, PLY with faces), otherwise as a
/// cloud; converts to mm.
pub fn read_surface(path: &Path, unit: Unit) -> Result<Surface> {
    match format_of(path)? {
        Format::Ply => {
            let (mut cloud, faces) = ply::read(path)?;
            cloud.scale(unit.to_mm());
            if faces.is_empty() {
                cloud.validate(&path.display().to_string())?;
                Ok(Surface::Cloud(cloud))
            } else {
                let mesh = TriangleMesh {
                    vertices: cloud.points,
                    faces,
                    vertex_normals: cloud.normals,
                };
                mesh.validate(&path.display().to_string())?;
                Ok(Surface::Mesh(mesh))
            }
        }
        Format::Pcd => read_cloud(path, unit).map(Surface::Cloud),
        Format::Stl | Format::Obj => read_mesh(path, unit).map(Surface::Mesh),
    }
}

/// How to write an output.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriteOptions {
    /// ASCII instead of binary where the format has both.
    pub ascii: bool,
    /// Replace an existing file.
    pub force: bool,
}

/// Writes a cloud (mm) as PLY or PCD (by extension).
pub fn write_cloud(path: &Path, cloud: &PointCloud, opts: WriteOptions) -> Result<()> {
    cloud.validate("cloud to write")?;
    match format_of(path)? {
        Format::Ply => atomic_write(path, opts.force, |w| ply::write(w, cloud, &[], opts.ascii)),
        Format::Pcd => atomic_write(path, opts.force, |w| pcd::write(w, cloud, opts.ascii)),
        _ => Err(Error::UnsupportedFormat {
            path: path.into(),
            message: "clouds are written as .ply or .pcd".into(),
        }),
    }
}

/// Writes a mesh (mm) as PLY, STL or OBJ (by extension).
pub fn write_mesh(path: &Path, mesh: &TriangleMesh, opts: WriteOptions) -> Result<()> {
    mesh.validate("mesh to write")?;
    match format_of(path)? {
        Format::Ply => {
            let cloud = PointCloud {
                points: mesh.vertices.clone(),
                normals: mesh.vertex_normals.clone(),
                ..Default::default()
            };
            atomic_write(path, opts.force, |w| {
                ply::write(w, &cloud, &mesh.faces, opts.ascii)
            })
        }
        Format::Stl => atomic_write(path, opts.force, |w| stl::write(w, mesh, opts.ascii)),
        Format::Obj => atomic_write(path, opts.force, |w| obj::write(w, mesh)),
        Format::Pcd => Err(Error::UnsupportedFormat {
            path: path.into(),
            message: "PCD holds points, not a mesh".into(),
        }),
    }
}

/// Saves an image atomically (temporary name, then rename), refusing to replace one unless `force`.
pub fn save_png(
    path: &Path,
    save: impl FnOnce(&Path) -> image::ImageResult<()>,
    force: bool,
) -> Result<()> {
    check_output(path, force)?;
    let tmp = path.with_extension("tmp.png");
    save(&tmp).map_err(|e| Error::io(&tmp, std::io::Error::other(e.to_string())))?;
    if stage(&tmp, path) {
        return Ok(());
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Reads `path` up to `max_bytes` (and no further): a reader whose header says how much data
/// follows never follows an endless stream or a far longer file.
pub fn read_bounded(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let f = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    f.take(max_bytes)
        .read_to_end(&mut out)
        .map_err(|e| Error::io(path, e))?;
    Ok(out)
}

/// Refuses to replace an existing `path` unless `force`.
pub fn check_output(path: &Path, force: bool) -> Result<()> {
    if !force && path.exists() {
        return Err(Error::OutputExists { path: path.into() });
    }
    Ok(())
}

/// Writes through `body` into a temporary file beside `path`, then renames it into place, so a
/// failure never leaves a partial file. Refuses to replace an existing file unless `force`.
pub fn atomic_write(
    path: &Path,
    force: bool,
    body: impl FnOnce(&mut dyn Write) -> Result<()>,
) -> Result<()> {
    check_output(path, force)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // the output's folder is made as the user named it (`--out run3/result.json`)
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        // errors name the output asked for, not the temporary beside it
        let file = File::create(&tmp).map_err(|e| Error::io(path, e))?;
        let mut w = BufWriter::new(file);
        body(&mut w).map_err(|e| match e {
            Error::Io { path: p, source } if p.as_os_str() == "<output>" => Error::io(path, source),
            other => other,
        })?;
        let file = w
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(path, e))?;
        if stage(&tmp, path) {
            return Ok(());
        }
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

thread_local! {
    /// The outputs staged by [`all_or_nothing`] on this thread: (temporary file, destination).
    static STAGED: std::cell::RefCell<Option<Vec<(PathBuf, PathBuf)>>> =
        const { std::cell::RefCell::new(None) };
}

/// Inside [`all_or_nothing`]: keeps the finished temporary `tmp` for `path` instead of
/// renaming it now. False outside.
fn stage(tmp: &Path, path: &Path) -> bool {
    STAGED.with(|s| match s.borrow_mut().as_mut() {
        Some(v) => {
            v.push((tmp.to_path_buf(), path.to_path_buf()));
            true
        }
        None => false,
    })
}

/// Runs `body`, whose outputs (every [`atomic_write`] and [`save_png`] on this thread) are
/// written all or none: each goes to a temporary file beside its destination, and only when
/// `body` succeeds are they renamed into place. On an error nothing is left behind: the
/// temporaries are removed, and should a rename fail, the outputs already renamed are too.
pub fn all_or_nothing<T, E: From<Error>>(
    body: impl FnOnce() -> std::result::Result<T, E>,
) -> std::result::Result<T, E> {
    let outer = STAGED.with(|s| s.borrow_mut().replace(Vec::new()));
    if outer.is_some() {
        // nested: the outer transaction commits everything
        STAGED.with(|s| *s.borrow_mut() = outer);
        return body();
    }
    let result = body();
    let staged = STAGED.with(|s| s.borrow_mut().take()).unwrap_or_default();
    let value = match result {
        Ok(v) => v,
        Err(e) => {
            for (tmp, _) in &staged {
                let _ = std::fs::remove_file(tmp);
            }
            return Err(e);
        }
    };
    for (k, (tmp, path)) in staged.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            for (_, p) in &staged[..k] {
                let _ = std::fs::remove_file(p);
            }
            for (t, _) in &staged[k..] {
                let _ = std::fs::remove_file(t);
            }
            return Err(Error::io(path, e).into());
        }
    }
    Ok(value)
}

/// The `N` bytes of `b` at `at`, or `None` when the buffer ends first: the binary readers
/// (PCD, ROS bag, OpenIGTLink) decode fixed-width fields through it, so a short buffer is an
/// error they name instead of a panic.
pub(crate) fn bytes_at<const N: usize>(b: &[u8], at: usize) -> Option<[u8; N]> {
    b.get(at..at.checked_add(N)?)?.try_into().ok()
}

/// Maps an I/O error while writing to an [`Error`] naming `what`.
pub(crate) fn werr(e: std::io::Error) -> Error {
    Error::io("<output>", e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_or_nothing_leaves_nothing_on_error_and_everything_on_success() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
        let write = |p: &Path| json::write_json(p, &serde_json::json!({"x": 1}), false);
        let r: Result<()> = all_or_nothing(|| {
            write(&a)?;
            assert!(!a.exists(), "staged, not yet in place");
            Err(Error::invalid("report", "could not be written"))
        });
        assert!(r.is_err());
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert!(left.is_empty(), "{left:?}");
        all_or_nothing(|| {
            write(&a)?;
            write(&b)
        })
        .unwrap();
        assert!(a.exists() && b.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }
}
