//! Triangle meshes (the CT skin surface), exact closest points and ray hits on them ([`bvh`]),
//! and the first hits of a camera's rays ([`raster`]).

pub mod bvh;
pub mod raster;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::cloud::PointCloud;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::{Error, Result};

pub use bvh::{Bvh, ClosestHit, RayHit};

/// An indexed triangle mesh in millimetres; faces wind counter-clockwise seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriangleMesh {
    pub vertices: Vec<Point3>,
    pub faces: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals.
    pub vertex_normals: Option<Vec<Vector3>>,
}

impl TriangleMesh {
    /// Checks there is at least one triangle, indices are in range and coordinates finite.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.faces.is_empty() {
            return Err(Error::invalid(what, "mesh has no triangles"));
        }
        crate::cloud::check_points(&self.vertices, what, 3)?;
        let n = self.vertices.len();
        if let Some((i, f)) = self
            .faces
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|&v| v as usize >= n))
        {
            return Err(Error::invalid(
                what,
                format!("face {i} {f:?} refers to a vertex beyond the {n} vertices"),
            ));
        }
        if let Some(ns) = &self.vertex_normals {
            if ns.len() != n {
                return Err(Error::invalid(
                    what,
                    format!("{} normals for {n} vertices", ns.len()),
                ));
            }
        }
        Ok(())
    }

    /// Corners of face `i`.
    pub fn triangle(&self, i: usize) -> [Point3; 3] {
        self.faces[i].map(|v| self.vertices[v as usize])
    }

    /// Unit normal of face `i` (right-hand rule on its winding); zero for a degenerate face.
    pub fn face_normal(&self, i: usize) -> Vector3 {
        let [a, b, c] = self.triangle(i);
        (b - a)
            .cross(&(c - a))
            .try_normalize(1e-15)
            .unwrap_or_else(Vector3::zeros)
    }

    /// Area of face `i` (mm²).
    pub fn face_area(&self, i: usize) -> f64 {
        let [a, b, c] = self.triangle(i);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Total surface area (mm²).
    pub fn area(&self) -> f64 {
        (0..self.faces.len()).map(|i| self.face_area(i)).sum()
    }

    /// Area-weighted vertex normals.
    pub fn compute_vertex_normals(&self) -> Vec<Vector3> {
        let mut acc = vec![Vector3::zeros(); self.vertices.len()];
        for (i, f) in self.faces.iter().enumerate() {
            let [a, b, c] = self.triangle(i);
            let n = (b - a).cross(&(c - a)); // length = 2 · area
            for &v in f {
                acc[v as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize(1e-15).unwrap_or_else(Vector3::z))
            .collect()
    }

    /// Applies a rigid transform.
    pub fn transformed(&self, t: &Iso3) -> TriangleMesh {
        TriangleMesh {
            vertices: self.vertices.iter().map(|p| t * p).collect(),
            faces: self.faces.clone(),
            vertex_normals: self
                .vertex_normals
                .as_ref()
                .map(|ns| ns.iter().map(|n| t * n).collect()),
        }
    }

    /// Multiplies positions by `factor` (unit conversion).
    pub fn scale(&mut self, factor: f64) {
        self.vertices.iter_mut().for_each(|p| p.coords *= factor);
    }

    /// `n` points uniformly on the surface (area-weighted), each with its face normal.
    pub fn sample_surface(&self, n: usize, seed: u64) -> Result<PointCloud> {
        self.sample_surface_faces(n, seed).map(|(c, _)| c)
    }

    /// [`Self::sample_surface`] with the face each point lies on.
    pub fn sample_surface_faces(&self, n: usize, seed: u64) -> Result<(PointCloud, Vec<usize>)> {
        self.validate("mesh")?;
        let mut cdf = Vec::with_capacity(self.faces.len());
        let mut total = 0.0;
        for i in 0..self.faces.len() {
            total += self.face_area(i);
            cdf.push(total);
        }
        if total <= 0.0 {
            return Err(Error::invalid("mesh", "all triangles have zero area"));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut points = Vec::with_capacity(n);
        let mut normals = Vec::with_capacity(n);
        let mut faces = Vec::with_capacity(n);
        for _ in 0..n {
            let u = rng.random_range(0.0..total);
            let f = cdf.partition_point(|&c| c < u).min(self.faces.len() - 1);
            let [a, b, c] = self.triangle(f);
            let (mut r1, mut r2): (f64, f64) = (rng.random(), rng.random());
            if r1 + r2 > 1.0 {
                r1 = 1.0 - r1;
                r2 = 1.0 - r2;
            }
            points.push(a + (b - a) * r1 + (c - a) * r2);
            normals.push(self.face_normal(f));
            faces.push(f);
        }
        let cloud = PointCloud {
            points,
            normals: Some(normals),
            ..Default::default()
        };
        Ok((cloud, faces))
    }

    /// The vertices as a cloud, with vertex normals.
    pub fn vertex_cloud(&self) -> PointCloud {
        PointCloud {
            points: self.vertices.clone(),
            normals: Some(
                self.vertex_normals
                    .clone()
                    .unwrap_or_else(|| self.compute_vertex_normals()),
            ),
            ..Default::default()
        }
    }
}

impl TriangleMesh {
    /// Splits every triangle into four at its edge midpoints (shared edges share the new
    /// vertex), halving the edge length; the surface is unchanged.
    pub fn subdivide_midpoint(&self) -> TriangleMesh {
        use std::collections::HashMap;
        let mut vertices = self.vertices.clone();
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, vs: &mut Vec<Point3>| {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                vs.push(nalgebra::center(&vs[a as usize], &vs[b as usize]));
                (vs.len() - 1) as u32
            })
        };
        let mut faces = Vec::with_capacity(self.faces.len() * 4);
        for &[a, b, c] in &self.faces {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            faces.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        TriangleMesh {
            vertices,
            faces,
            vertex_normals: None,
        }
    }
}

/// `n` points spread through the inside of a closed mesh: a deterministic set at 40 % of the way
/// from the centre of its bounding box toward the box's faces, in Fibonacci-sphere directions.
pub fn interior_points(mesh: &TriangleMesh, n: usize) -> Vec<Point3> {
    let Some((lo, hi)) = crate::cloud::bounds(&mesh.vertices) else {
        return Vec::new();
    };
    let c = nalgebra::center(&lo, &hi);
    let half = (hi - lo) * 0.5;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            let d = Vector3::new(r * a.cos(), r * a.sin(), z);
            c + d.component_mul(&half) * 0.4
        })
        .collect()
}

/// A closed, outward-wound UV sphere: handy for tests and examples.
pub fn uv_sphere(center: Point3, radius_mm: f64, stacks: usize, slices: usize) -> TriangleMesh {
    use std::f64::consts::PI;
    let mut vertices = vec![center + Vector3::z() * radius_mm];
    for i in 1..stacks {
        let th = PI * i as f64 / stacks as f64;
        for j in 0..slices {
            let ph = 2.0 * PI * j as f64 / slices as f64;
            vertices.push(
                center
                    + Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()) * radius_mm,
            );
        }
    }
    vertices.push(center - Vector3::z() * radius_mm);
    let bottom = (vertices.len() - 1) as u32;
    let ring = |i: usize, j: usize| (1 + (i - 1) * slices + j % slices) as u32;
    let mut faces = Vec::new();
    for j in 0..slices {
        faces.push([0, ring(1, j), ring(1, j + 1)]);
        faces.push([bottom, ring(stacks - 1, j + 1), ring(stacks - 1, j)]);
    }
    for i in 1..stacks - 1 {
        for j in 0..slices {
            faces.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
            faces.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
        }
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_mesh_is_outward_and_has_the_right_area() {
        let m = uv_sphere(Point3::new(1.0, 2.0, 3.0), 50.0, 40, 80);
        m.validate("sphere").unwrap();
        let a = m.area();
        let truth = 4.0 * std::f64::consts::PI * 2500.0;
        assert!((a - truth).abs() / truth < 0.01, "{a} vs {truth}");
        for i in 0..m.faces.len() {
            let [p, ..] = m.triangle(i);
            if m.face_area(i) > 1e-9 {
                assert!(m.face_normal(i).dot(&(p - Point3::new(1.0, 2.0, 3.0))) > 0.0);
            }
        }
        let s = m.sample_surface(1000, 4).unwrap();
        assert!(s
            .points
            .iter()
            .all(|p| ((p - Point3::new(1.0, 2.0, 3.0)).norm() - 50.0).abs() < 0.2));
        assert_eq!(s, m.sample_surface(1000, 4).unwrap());
    }

    #[test]
    fn subdivision_keeps_the_surface() {
        let m = uv_sphere(Point3::origin(), 10.0, 6, 12);
        let s = m.subdivide_midpoint();
        assert_eq!(s.faces.len(), 4 * m.faces.len());
        assert!((s.area() - m.area()).abs() < 1e-9);
        // every edge is shared by two faces in a closed mesh: V - E + F = 2
        let e = s.faces.len() * 3 / 2;
        assert_eq!(s.vertices.len() + s.faces.len(), e + 2);
    }

    #[test]
    fn validation_names_the_fault() {
        let mut m = uv_sphere(Point3::origin(), 1.0, 4, 4);
        m.faces.push([0, 1, 999]);
        assert!(m.validate("ct").unwrap_err().to_string().contains("face"));
        let empty = TriangleMesh {
            vertices: m.vertices.clone(),
            ..Default::default()
        };
        assert!(empty
            .validate("ct")
            .unwrap_err()
            .to_string()
            .contains("no triangles"));
    }
}
