//! Wavefront OBJ meshes: reading through `tobj` (polygons triangulated, all objects merged),
//! writing by hand (`v`, `vn`, `f`).

use std::io::Write;
use std::path::Path;

use crate::geometry::{Point3, Vector3};
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Reads an OBJ file (units as stored).
pub fn read(path: &Path) -> Result<TriangleMesh> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    check_indices(&bytes).map_err(|m| Error::format(path, m))?;
    // materials are not used: a `mtllib` line is not followed
    let (models, _) = tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &opts, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| Error::format(path, format!("not a valid OBJ file: {e}")))?;
    let mut mesh = TriangleMesh::default();
    let mut normals = Vec::new();
    let mut all_have_normals = true;
    for m in &models {
        let base = mesh.vertices.len() as u32;
        let p = &m.mesh.positions;
        mesh.vertices.extend(
            p.chunks_exact(3)
                .map(|c| Point3::new(c[0] as f64, c[1] as f64, c[2] as f64)),
        );
        if m.mesh.normals.len() == p.len() {
            normals.extend(
                m.mesh
                    .normals
                    .chunks_exact(3)
                    .map(|c| Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64)),
            );
        } else {
            all_have_normals = false;
        }
        mesh.faces.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|f| [base + f[0], base + f[1], base + f[2]]),
        );
    }
    if all_have_normals && !normals.is_empty() {
        mesh.vertex_normals = Some(normals);
    }
    Ok(mesh)
}

/// Checks every index of every `f` line against the number of `v`, `vt` and `vn` lines before
/// `tobj` sees them: it multiplies indices unchecked, so a huge one overflows (a panic in a
/// debug build, a wrapped index in a release one).
fn check_indices(bytes: &[u8]) -> std::result::Result<(), String> {
    let text = String::from_utf8_lossy(bytes);
    let mut counts = [0i64; 3];
    for line in text.lines() {
        let mut t = line.split_whitespace();
        match t.next() {
            Some("v") => counts[0] += 1,
            Some("vt") => counts[1] += 1,
            Some("vn") => counts[2] += 1,
            _ => {}
        }
    }
    for (n, line) in text.lines().enumerate() {
        let mut t = line.split_whitespace();
        if t.next() != Some("f") {
            continue;
        }
        for corner in t {
            for (k, part) in corner.split('/').take(3).enumerate() {
                if part.is_empty() {
                    continue;
                }
                let i: i64 = part.parse().map_err(|_| {
                    format!("line {}: face index `{part}` is not an integer", n + 1)
                })?;
                if i == 0 || i.unsigned_abs() > counts[k].unsigned_abs() {
                    let kind = ["v", "vt", "vn"][k];
                    return Err(format!(
                        "line {}: face index {i}, but the file has {} `{kind}` lines",
                        n + 1,
                        counts[k]
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Writes a mesh as OBJ.
pub fn write(out: &mut dyn Write, mesh: &TriangleMesh) -> Result<()> {
    let w = super::werr;
    writeln!(out, "# written by camreg; units: mm").map_err(w)?;
    for p in &mesh.vertices {
        writeln!(out, "v {} {} {}", p.x, p.y, p.z).map_err(w)?;
    }
    if let Some(ns) = &mesh.vertex_normals {
        for n in ns {
            writeln!(out, "vn {} {} {}", n.x, n.y, n.z).map_err(w)?;
        }
    }
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| i + 1);
        if mesh.vertex_normals.is_some() {
            writeln!(out, "f {a}//{a} {b}//{b} {c}//{c}").map_err(w)?;
        } else {
            writeln!(out, "f {a} {b} {c}").map_err(w)?;
        }
    }
    Ok(())
}
