//! The bundled head: FreeSurfer fsaverage scalp (see `data/fsaverage/README.md` for provenance
//! and licence), embedded in the binary so camreg runs from the clone alone.

use std::path::Path;

use crate::geometry::{Iso3, Point3, Vector3};

use crate::mesh::TriangleMesh;
use crate::Result;

const FSAVERAGE_HEAD_PLY: &[u8] = include_bytes!("../../data/fsaverage/fsaverage-head_mm.ply");

/// The fsaverage scalp in CT coordinates (LPS, mm): the file's RAS coordinates with x and y
/// negated (a proper rotation, so the outward winding is kept).
pub fn fsaverage_head() -> Result<TriangleMesh> {
    let (cloud, faces) = crate::io::ply::read_from(
        &mut &FSAVERAGE_HEAD_PLY[..],
        Path::new("data/fsaverage/fsaverage-head_mm.ply"),
    )?;
    let mesh = TriangleMesh {
        vertices: cloud.points,
        faces,
        vertex_normals: None,
    };
    let ras_to_lps = Iso3::rotation(Vector3::new(0.0, 0.0, std::f64::consts::PI));
    let mesh = mesh.transformed(&ras_to_lps);
    mesh.validate("bundled fsaverage head")?;
    Ok(mesh)
}

/// `n` internal targets spread through the inside of a head mesh (seed `002` used 13): see
/// [`crate::mesh::interior_points`].
pub fn internal_targets(mesh: &TriangleMesh, n: usize) -> Vec<Point3> {
    crate::mesh::interior_points(mesh, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_head_is_lps_and_closed() {
        let m = fsaverage_head().unwrap();
        assert_eq!(m.faces.len(), 4062);
        // nasion lies anterior: LPS anterior is −y
        let (lo, hi) = crate::cloud::bounds(&m.vertices).unwrap();
        assert!(lo.y < -80.0 && hi.y > 100.0, "{lo} {hi}");
        // outward winding: the summed signed volume is positive
        let vol: f64 = (0..m.faces.len())
            .map(|i| {
                let [a, b, c] = m.triangle(i);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum();
        assert!(vol > 1e6, "{vol}");
        let t = internal_targets(&m, 13);
        let bvh = crate::mesh::Bvh::new(&m).unwrap();
        assert!(t
            .iter()
            .all(|p| bvh.closest(p, f64::INFINITY).unwrap().distance > 20.0));
    }
}
