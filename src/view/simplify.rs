//! Making a scene small enough for a browser to draw smoothly: meshes by vertex clustering (each
//! cell of a grid keeps one vertex, the mean of its own), clouds by an even stride. Both are for
//! display only; nothing measured goes through them.

use std::collections::HashMap;

use crate::geometry::Point3;
use crate::mesh::TriangleMesh;

/// `mesh` with at most `max_faces` triangles: vertices clustered on a grid whose cell grows
/// until the count fits. Winding is kept; collapsed and repeated triangles are dropped.
pub fn cluster_mesh(mesh: &TriangleMesh, max_faces: usize) -> TriangleMesh {
    if mesh.faces.len() <= max_faces || max_faces == 0 {
        return mesh.clone();
    }
    let area: f64 = (0..mesh.faces.len())
        .map(|i| {
            let [a, b, c] = mesh.triangle(i);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .sum();
    // a cell of side c holds about two triangles of a surface through it
    let mut cell = (2.0 * area / max_faces as f64).sqrt().max(1e-6);
    let mut out = clustered(mesh, cell);
    for _ in 0..30 {
        if out.faces.len() <= max_faces {
            break;
        }
        cell *= 1.25;
        out = clustered(mesh, cell);
    }
    out
}

fn clustered(mesh: &TriangleMesh, cell: f64) -> TriangleMesh {
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut sums: Vec<(nalgebra::Vector3<f64>, f64)> = Vec::new();
    let of_vertex: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|p| {
            let key = [0, 1, 2].map(|k| (p[k] / cell).floor() as i64);
            let i = *index.entry(key).or_insert_with(|| {
                sums.push((nalgebra::Vector3::zeros(), 0.0));
                (sums.len() - 1) as u32
            });
            sums[i as usize].0 += p.coords;
            sums[i as usize].1 += 1.0;
            i
        })
        .collect();
    let mut seen = std::collections::HashSet::new();
    let faces = mesh
        .faces
        .iter()
        .map(|f| f.map(|v| of_vertex[v as usize]))
        .filter(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
        .filter(|f| {
            let mut k = *f;
            k.sort_unstable();
            seen.insert(k)
        })
        .collect();
    TriangleMesh {
        vertices: sums.iter().map(|(s, n)| Point3::from(s / *n)).collect(),
        faces,
        vertex_normals: None,
    }
}

/// Indices of at most `max` of `n` items, evenly spread (all of them when `n ≤ max`).
pub fn stride(n: usize, max: usize) -> Vec<usize> {
    if n <= max {
        return (0..n).collect();
    }
    // item ⌊i·n/max⌋ for i < max: even, and exactly `max` of them
    (0..max)
        .map(|i| (i as u128 * n as u128 / max as u128) as usize)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{uv_sphere, Bvh};

    #[test]
    fn a_clustered_sphere_fits_the_budget_and_stays_on_the_sphere() {
        let s = uv_sphere(Point3::origin(), 80.0, 200, 400);
        assert!(s.faces.len() > 100_000);
        let c = cluster_mesh(&s, 20_000);
        assert!(
            c.faces.len() <= 20_000 && c.faces.len() > 5_000,
            "{}",
            c.faces.len()
        );
        c.validate("clustered").unwrap();
        // vertices stay within a cell of the surface: means of points on a sphere of 80 mm
        let bvh = Bvh::new(&s).unwrap();
        let worst = c
            .vertices
            .iter()
            .map(|p| bvh.closest(p, 50.0).unwrap().distance)
            .fold(0.0, f64::max);
        assert!(worst < 1.0, "{worst}");
        // and the shape stays closed-ish: its area is within 2 % of the sphere's
        let area = |m: &TriangleMesh| -> f64 {
            (0..m.faces.len())
                .map(|i| {
                    let [a, b, c] = m.triangle(i);
                    0.5 * (b - a).cross(&(c - a)).norm()
                })
                .sum()
        };
        let want = 4.0 * std::f64::consts::PI * 80.0 * 80.0;
        assert!(
            (area(&c) / want - 1.0).abs() < 0.02,
            "{} vs {want}",
            area(&c)
        );
    }

    #[test]
    fn small_meshes_are_left_alone() {
        let s = uv_sphere(Point3::origin(), 10.0, 8, 16);
        assert_eq!(cluster_mesh(&s, 10_000), s);
    }

    #[test]
    fn stride_is_even_and_exact() {
        assert_eq!(stride(5, 10), vec![0, 1, 2, 3, 4]);
        let s = stride(600_000, 300_000);
        assert_eq!(s.len(), 300_000);
        assert!(s.windows(2).all(|w| w[1] - w[0] == 2));
        assert_eq!(stride(10, 3), vec![0, 3, 6]);
    }
}
