//! The first surface each pixel of one camera sees: the rays share an eye, so each triangle is
//! projected once and tested against the pixels whose rays fall in its projected box.
//!
//! The simulator renders every pixel of every view; descending the [`Bvh`](super::Bvh) once per
//! pixel visits ≈ 30 boxes before its hit, while a triangle of the head covers a few pixels. The
//! test per pixel is the hierarchy's own ray–triangle test on the same `f64` triangle, and the
//! nearest hit wins, so a pixel gets the hit [`Bvh::ray_cast`](super::Bvh::ray_cast) returns for
//! its ray (where a ray runs through an edge two triangles share, either may be named). The rays
//! are any set through one eye (a distorted lens's included): they are binned by where they cross
//! the plane one unit in front of the eye, so no pixel grid is assumed. Written here: the Rust
//! rasterisers work on a regular pixel grid in `f32`, and this one must agree with ray casting.

use rayon::prelude::*;

use super::bvh::{ray_triangle, RayHit};
use super::TriangleMesh;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::{Error, Result};

/// Nearest depth along the viewing axis a triangle is kept in front of the eye at (mm): the part
/// of a triangle behind it is clipped off, so only hits within a nanometre of the eye are lost.
const NEAR_MM: f64 = 1e-6;

/// A ray's nearest hit so far: distance, face, barycentric (u, v).
type Nearest = (f64, usize, f64, f64);

/// Most bins along a side of the grid.
const MAX_SIDE: usize = 1 << 14;

/// Bands of bin rows the image is split into for the threads (the result does not depend on it).
const BANDS: usize = 32;

/// The first hit of each ray `mesh_from_eye * rays[i]` from the eye (`rays` unit vectors in the
/// eye's frame, each pointing forward: `z > 0`, at most 89.9999° off the axis), nearer than
/// `t_max` (mm); `None` where a ray meets nothing. Errors on a mesh failing [`TriangleMesh::validate`], a ray that is not finite or
/// not forward, or a `t_max` that is not positive.
pub fn first_hits(
    mesh: &TriangleMesh,
    mesh_from_eye: &Iso3,
    rays: &[Vector3],
    t_max: f64,
) -> Result<Vec<Option<RayHit>>> {
    mesh.validate("mesh")?;
    if t_max.is_nan() || t_max <= 0.0 {
        return Err(Error::param("t_max", t_max, "must be positive"));
    }
    // forward: within 89.9999° of the viewing axis, so it crosses the plane z = 1 within 10⁶
    if let Some(i) = rays
        .iter()
        .position(|r| !(r.iter().all(|v| v.is_finite()) && r.z > 1e-6 * r.norm()))
    {
        return Err(Error::invalid(
            "rays",
            format!(
                "ray {i} {:?} is not finite or does not point forward (z > 0)",
                rays[i]
            ),
        ));
    }
    if rays.is_empty() {
        return Ok(Vec::new());
    }
    if rays.len() > u32::MAX as usize {
        return Err(Error::invalid(
            "rays",
            format!("{} rays, more than 2³² − 1", rays.len()),
        ));
    }
    let bins = Bins::new(rays);
    let origin = Point3::from(mesh_from_eye.translation.vector);
    let dirs: Vec<Vector3> = rays
        .par_iter()
        .map(|r| mesh_from_eye.transform_vector(r))
        .collect();
    let eye_from_mesh = mesh_from_eye.inverse();
    let boxes: Vec<Option<[usize; 4]>> = (0..mesh.faces.len())
        .into_par_iter()
        .map(|f| {
            let corners = mesh.triangle(f).map(|v| eye_from_mesh * v);
            bins.cells_of(&projected_box(&corners)?)
        })
        .collect();
    // each band keeps, for the rays binned in its rows, the nearest (t, face, u, v) so far
    let per_band = bins.rows.div_ceil(BANDS).max(1);
    let bands: Vec<Vec<Option<Nearest>>> = (0..bins.rows.div_ceil(per_band))
        .into_par_iter()
        .map(|band| {
            let (r0, r1) = (band * per_band, ((band + 1) * per_band).min(bins.rows));
            let first = bins.start[r0 * bins.cols];
            let mut best: Vec<Option<Nearest>> = vec![None; bins.start[r1 * bins.cols] - first];
            for (f, cells) in boxes.iter().enumerate() {
                let Some([c0, c1, rr0, rr1]) = *cells else {
                    continue;
                };
                if rr1 < r0 || rr0 >= r1 {
                    continue;
                }
                let tri = mesh.triangle(f);
                for row in rr0.max(r0)..=rr1.min(r1 - 1) {
                    let cell = row * bins.cols;
                    for slot in bins.start[cell + c0]..bins.start[cell + c1 + 1] {
                        let ray = bins.ray[slot] as usize;
                        let Some((t, u, v)) = ray_triangle(&origin, &dirs[ray], &tri) else {
                            continue;
                        };
                        let b = &mut best[slot - first];
                        if t < b.map_or(t_max, |b| b.0) {
                            *b = Some((t, f, u, v));
                        }
                    }
                }
            }
            best
        })
        .collect();
    let mut hits = vec![None; rays.len()];
    for (slot, b) in bands.into_iter().flatten().enumerate() {
        if let Some((t, face, u, v)) = b {
            let ray = bins.ray[slot] as usize;
            hits[ray] = Some(RayHit {
                face,
                t,
                point: origin + dirs[ray] * t,
                uv: (u, v),
                normal: mesh.face_normal(face),
            });
        }
    }
    Ok(hits)
}

/// Box `[x0, x1, y0, y1]` on the plane `z = 1` of the part of a triangle (eye frame) in front of
/// [`NEAR_MM`]; `None` if it is all behind.
fn projected_box(corners: &[Point3; 3]) -> Option<[f64; 4]> {
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut add = |p: &Point3| {
        let (x, y) = (p.x / p.z, p.y / p.z);
        b = [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)];
    };
    // clip the triangle's edges at the near plane (Sutherland–Hodgman against one plane)
    for k in 0..3 {
        let (p, q) = (&corners[k], &corners[(k + 1) % 3]);
        if p.z >= NEAR_MM {
            add(p);
        }
        if (p.z >= NEAR_MM) != (q.z >= NEAR_MM) {
            let s = (NEAR_MM - p.z) / (q.z - p.z);
            add(&Point3::from(p.coords + (q - p) * s));
        }
    }
    if !(b[0] <= b[1] && b[2] <= b[3]) {
        return None;
    }
    // a box a little larger than the rounding of its corners' projection: the ray test decides
    let pad = 1e-9 * (1.0 + b.iter().fold(0.0f64, |m, v| m.max(v.abs())));
    Some([b[0] - pad, b[1] + pad, b[2] - pad, b[3] + pad])
}

/// The rays binned on a grid over where they cross the plane `z = 1` (compressed rows: the rays
/// of cell `c` are `ray[start[c]..start[c + 1]]`, cells row-major).
struct Bins {
    x0: f64,
    y0: f64,
    /// Cell side on the plane.
    cell: f64,
    cols: usize,
    rows: usize,
    start: Vec<usize>,
    ray: Vec<u32>,
}

impl Bins {
    fn new(rays: &[Vector3]) -> Self {
        let xy: Vec<(f64, f64)> = rays.iter().map(|r| (r.x / r.z, r.y / r.z)).collect();
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in &xy {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        // about one ray a cell (the grid as fine as the rays are dense), at most MAX_SIDE a side
        let area = (x1 - x0) * (y1 - y0);
        let mut cell = (area / xy.len() as f64)
            .sqrt()
            .max((x1 - x0) / MAX_SIDE as f64)
            .max((y1 - y0) / MAX_SIDE as f64);
        if !(cell > 0.0 && cell.is_finite()) {
            // every ray the same
            cell = 1.0;
        }
        let (cols, rows) = (
            ((x1 - x0) / cell) as usize + 1,
            ((y1 - y0) / cell) as usize + 1,
        );
        let mut bins = Bins {
            x0,
            y0,
            cell,
            cols,
            rows,
            start: vec![0; cols * rows + 1],
            ray: vec![0; xy.len()],
        };
        let of: Vec<usize> = xy
            .iter()
            .map(|&(x, y)| {
                bins.index(x, bins.x0, bins.cols) + bins.cols * bins.index(y, bins.y0, bins.rows)
            })
            .collect();
        for &c in &of {
            bins.start[c + 1] += 1;
        }
        for c in 0..cols * rows {
            bins.start[c + 1] += bins.start[c];
        }
        let mut next = bins.start.clone();
        for (i, &c) in of.iter().enumerate() {
            bins.ray[next[c]] = i as u32;
            next[c] += 1;
        }
        bins
    }

    /// The bin along one axis of coordinate `v` (clamped to the grid).
    fn index(&self, v: f64, origin: f64, n: usize) -> usize {
        (((v - origin) / self.cell).floor().max(0.0) as usize).min(n - 1)
    }

    /// Cells `[c0, c1, r0, r1]` (inclusive) a box on the plane overlaps; `None` if it misses
    /// the grid.
    fn cells_of(&self, b: &[f64; 4]) -> Option<[usize; 4]> {
        let (x1, y1) = (
            self.x0 + self.cell * self.cols as f64,
            self.y0 + self.cell * self.rows as f64,
        );
        if b[1] < self.x0 || b[0] > x1 || b[3] < self.y0 || b[2] > y1 {
            return None;
        }
        Some([
            self.index(b[0], self.x0, self.cols),
            self.index(b[1], self.x0, self.cols),
            self.index(b[2], self.y0, self.rows),
            self.index(b[3], self.y0, self.rows),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{uv_sphere, Bvh};
    use rand::{Rng, SeedableRng};

    /// Every ray's hit is the hierarchy's: same face (or the same point on a shared edge), `t`;
    /// the number of hits, and of those that named the other face of a shared edge.
    fn agree(mesh: &TriangleMesh, eye: &Iso3, rays: &[Vector3], t_max: f64) -> (usize, usize) {
        let bvh = Bvh::new(mesh).unwrap();
        let hits = first_hits(mesh, eye, rays, t_max).unwrap();
        let origin = Point3::from(eye.translation.vector);
        let (mut seen, mut other_face) = (0, 0);
        for (r, h) in rays.iter().zip(&hits) {
            let want = bvh.ray_cast(&origin, &eye.transform_vector(r), t_max);
            match (want, h) {
                (None, None) => {}
                (Some(a), Some(b)) => {
                    seen += 1;
                    assert!((a.t - b.t).abs() <= 1e-9 * a.t, "{a:?} {b:?}");
                    if a.face == b.face {
                        assert_eq!(&a, b);
                    } else {
                        other_face += 1;
                    }
                }
                (a, b) => panic!("ray {r:?}: bvh {a:?}, raster {b:?}"),
            }
        }
        assert!(seen > 0);
        (seen, other_face)
    }

    #[test]
    fn the_simulators_scene_through_its_lens_is_what_ray_casting_finds() {
        // the head, mark and table from two arc views through the distorted lens, pixel by pixel
        use crate::sim::rgbd::{arc_views, default_intrinsics};
        use crate::sim::scene::{Scene, SceneParams};
        let scene = Scene::build(&SceneParams::default()).unwrap();
        let rays: Vec<Vector3> = default_intrinsics(160, 120)
            .undistortion_table()
            .into_iter()
            .map(|(xn, yn)| Vector3::new(xn, yn, 1.0).normalize())
            .collect();
        let (mut hits, mut other_face) = (0, 0);
        for view in arc_views(&scene.head_centre, 400.0, 6).iter().step_by(3) {
            let (h, o) = agree(&scene.mesh, view.iso(), &rays, 5000.0);
            (hits, other_face) = (hits + h, other_face + o);
        }
        // the head and table fill most of the view; a shared edge is a rare tie
        assert!(hits > rays.len(), "{hits}");
        assert!(other_face * 1000 < hits, "{other_face} of {hits}");
    }

    #[test]
    fn agrees_with_the_bvh_on_a_pixel_grid_and_on_scattered_rays() {
        let sphere = uv_sphere(Point3::origin(), 50.0, 24, 48);
        let eye = Iso3::translation(3.0, -2.0, -200.0);
        let grid: Vec<Vector3> = (0..120 * 90)
            .map(|i| {
                let (u, v) = ((i % 120) as f64 - 60.0, (i / 120) as f64 - 45.0);
                Vector3::new(u / 150.0, v / 150.0, 1.0).normalize()
            })
            .collect();
        agree(&sphere, &eye, &grid, 5000.0);
        // a distorted lens's rays: no grid, denser at the edge
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let scattered: Vec<Vector3> = (0..5000)
            .map(|_| {
                let (x, y): (f64, f64) = (rng.random_range(-0.4..0.4), rng.random_range(-0.3..0.3));
                let s = 1.0 + 0.8 * (x * x + y * y);
                Vector3::new(x * s, y * s, 1.0).normalize()
            })
            .collect();
        agree(&sphere, &eye, &scattered, 5000.0);
        // nearer than t_max only: the far side of the sphere is cut off
        agree(&sphere, &eye, &grid, 180.0);
    }

    #[test]
    fn a_triangle_reaching_behind_the_eye_is_clipped_not_lost() {
        // a floor under the eye running from behind it to far ahead
        let floor = TriangleMesh {
            vertices: vec![
                Point3::new(-500.0, 100.0, -300.0),
                Point3::new(500.0, 100.0, -300.0),
                Point3::new(0.0, 100.0, 3000.0),
            ],
            faces: vec![[0, 1, 2]],
            vertex_normals: None,
        };
        let rays: Vec<Vector3> = (0..400)
            .map(|i| {
                let (u, v) = ((i % 20) as f64 - 10.0, (i / 20) as f64 - 10.0);
                Vector3::new(u / 20.0, v / 20.0, 1.0).normalize()
            })
            .collect();
        agree(&floor, &Iso3::identity(), &rays, 1e4);
    }

    #[test]
    fn bad_rays_and_bounds_are_refused() {
        let sphere = uv_sphere(Point3::origin(), 50.0, 8, 16);
        let eye = Iso3::translation(0.0, 0.0, -200.0);
        let fwd = Vector3::z();
        for (rays, t_max) in [
            (vec![fwd, -fwd], 100.0),
            (vec![Vector3::new(f64::NAN, 0.0, 1.0)], 100.0),
            (vec![fwd], 0.0),
            (vec![fwd], f64::NAN),
        ] {
            assert!(first_hits(&sphere, &eye, &rays, t_max).is_err());
        }
        assert!(first_hits(&TriangleMesh::default(), &eye, &[fwd], 10.0).is_err());
        assert!(first_hits(&sphere, &eye, &[], 10.0).unwrap().is_empty());
    }
}
