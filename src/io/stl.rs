//! STL (ASCII and binary) through `stl_io`; ASCII writing by hand (stl_io writes binary only).

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

use crate::geometry::Point3;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Reads an STL file (units as stored); shared corners are merged by `stl_io`.
pub fn read(path: &Path) -> Result<TriangleMesh> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mesh = stl_io::read_stl(&mut BufReader::new(file))
        .map_err(|e| Error::format(path, format!("not a valid STL file: {e}")))?;
    Ok(TriangleMesh {
        vertices: mesh
            .vertices
            .iter()
            .map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect(),
        faces: mesh
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
        vertex_normals: None,
    })
}

/// Writes a mesh as STL (binary unless `ascii`).
pub fn write(out: &mut dyn Write, mesh: &TriangleMesh, ascii: bool) -> Result<()> {
    let w = super::werr;
    let v = |p: &Point3| stl_io::Vertex::new([p.x as f32, p.y as f32, p.z as f32]);
    let tris: Vec<stl_io::Triangle> = (0..mesh.faces.len())
        .map(|i| {
            let n = mesh.face_normal(i);
            let [a, b, c] = mesh.triangle(i);
            stl_io::Triangle {
                normal: stl_io::Normal::new([n.x as f32, n.y as f32, n.z as f32]),
                vertices: [v(&a), v(&b), v(&c)],
            }
        })
        .collect();
    if !ascii {
        let mut buf = Vec::new();
        stl_io::write_stl(&mut buf, tris.iter()).map_err(w)?;
        return out.write_all(&buf).map_err(w);
    }
    writeln!(out, "solid camreg").map_err(w)?;
    for t in &tris {
        writeln!(
            out,
            "  facet normal {} {} {}\n    outer loop",
            t.normal[0], t.normal[1], t.normal[2]
        )
        .map_err(w)?;
        for p in &t.vertices {
            writeln!(out, "      vertex {} {} {}", p[0], p[1], p[2]).map_err(w)?;
        }
        writeln!(out, "    endloop\n  endfacet").map_err(w)?;
    }
    writeln!(out, "endsolid camreg").map_err(w)
}
