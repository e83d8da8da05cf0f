//! Bounding-volume hierarchy over a triangle mesh for exact closest-point queries.
//!
//! Written here because the Rust BVH crates are built for ray casting and offer no bounded
//! closest-point query; ICP needs "closest point on the surface within d" millions of times, and
//! the bound is what keeps queries for outliers cheap. Axis-aligned boxes, median split on the
//! longest axis, up to [`LEAF_SIZE`] triangles a leaf, nearest child first.

use super::TriangleMesh;
use crate::geometry::{Point3, Vector3};
use crate::Result;

/// Triangles per leaf.
pub const LEAF_SIZE: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Node {
    min: Point3,
    max: Point3,
    /// Leaf: first triangle; inner: index of the right child (left is the next node).
    start_or_right: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

/// The closest surface point found for a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestHit {
    /// Face index in the original mesh.
    pub face: usize,
    /// Closest point on that face (mm).
    pub point: Point3,
    /// Distance from the query (mm).
    pub distance: f64,
    /// Unit normal of the face.
    pub normal: Vector3,
}

/// A BVH built once over a mesh and queried many times.
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<[Point3; 3]>,
    normals: Vec<Vector3>,
    face_ids: Vec<u32>,
    /// Inverse of `face_ids`: slot of each original face.
    slot_of_face: Vec<u32>,
}

impl Bvh {
    /// Builds the hierarchy; errors if the mesh fails [`TriangleMesh::validate`].
    pub fn new(mesh: &TriangleMesh) -> Result<Self> {
        mesh.validate("mesh")?;
        let mut ids: Vec<u32> = (0..mesh.faces.len() as u32).collect();
        let centroids: Vec<Point3> = (0..mesh.faces.len())
            .map(|i| {
                let [a, b, c] = mesh.triangle(i);
                Point3::from((a.coords + b.coords + c.coords) / 3.0)
            })
            .collect();
        let mut nodes = Vec::with_capacity(2 * mesh.faces.len() / LEAF_SIZE + 1);
        build(mesh, &centroids, &mut ids, 0, &mut nodes);
        let mut slot_of_face = vec![0u32; ids.len()];
        for (slot, &f) in ids.iter().enumerate() {
            slot_of_face[f as usize] = slot as u32;
        }
        Ok(Bvh {
            slot_of_face,
            nodes,
            tris: ids.iter().map(|&i| mesh.triangle(i as usize)).collect(),
            normals: ids.iter().map(|&i| mesh.face_normal(i as usize)).collect(),
            face_ids: ids,
        })
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// Always false: a mesh without triangles is rejected at build time.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Closest point on the surface to `p`, if one lies within `max_dist` (use `f64::INFINITY`
    /// for an unbounded query).
    pub fn closest(&self, p: &Point3, max_dist: f64) -> Option<ClosestHit> {
        self.closest_with_hint(p, max_dist, None)
    }

    /// As [`Bvh::closest`], with the search bounded from the start by the distance to face
    /// `hint` (e.g. the last answer for a nearby query). The answer does not depend on the hint.
    pub fn closest_with_hint(
        &self,
        p: &Point3,
        max_dist: f64,
        hint: Option<usize>,
    ) -> Option<ClosestHit> {
        let mut best_d2 = if max_dist.is_finite() {
            max_dist * max_dist
        } else {
            f64::INFINITY
        };
        let mut best: Option<(usize, Point3)> = None;
        if let Some(&slot) = hint.and_then(|h| self.slot_of_face.get(h)) {
            let [a, b, c] = &self.tris[slot as usize];
            let q = closest_on_triangle(p, a, b, c);
            let dq = (q - p).norm_squared();
            if dq <= best_d2 {
                best_d2 = dq;
                best = Some((slot as usize, q));
            }
        }
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        let root_d2 = box_dist2(&self.nodes[0], p);
        if root_d2 <= best_d2 {
            stack.push((0, root_d2));
        }
        while let Some((ni, d2)) = stack.pop() {
            if d2 > best_d2 {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.start_or_right as usize;
                for t in s..s + node.count as usize {
                    let [a, b, c] = &self.tris[t];
                    let q = closest_on_triangle(p, a, b, c);
                    let dq = (q - p).norm_squared();
                    if dq <= best_d2 {
                        best_d2 = dq;
                        best = Some((t, q));
                    }
                }
            } else {
                let (l, r) = (ni + 1, node.start_or_right);
                let (dl, dr) = (
                    box_dist2(&self.nodes[l as usize], p),
                    box_dist2(&self.nodes[r as usize], p),
                );
                // push the farther child first so the nearer one is searched first
                let (near, far) = if dl <= dr {
                    ((l, dl), (r, dr))
                } else {
                    ((r, dr), (l, dl))
                };
                if far.1 <= best_d2 {
                    stack.push(far);
                }
                if near.1 <= best_d2 {
                    stack.push(near);
                }
            }
        }
        best.map(|(t, q)| ClosestHit {
            face: self.face_ids[t] as usize,
            point: q,
            distance: best_d2.sqrt(),
            normal: self.normals[t],
        })
    }
}

/// The first surface a ray meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Face index in the original mesh.
    pub face: usize,
    /// Distance along the (unit) ray direction (mm).
    pub t: f64,
    pub point: Point3,
    /// Barycentric coordinates (u, v) of the hit: `point = a + u (b − a) + v (c − a)`.
    pub uv: (f64, f64),
    /// Unit normal of the face.
    pub normal: Vector3,
}

impl Bvh {
    /// First intersection of the ray `origin + t · dir` (`dir` unit, `0 < t ≤ t_max`) with the
    /// surface (Möller–Trumbore per triangle, slab test per box, nearer child first).
    pub fn ray_cast(&self, origin: &Point3, dir: &Vector3, t_max: f64) -> Option<RayHit> {
        let inv = Vector3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z);
        let mut best_t = t_max;
        let mut best: Option<(usize, f64, f64)> = None;
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        if let Some(t0) = ray_box(&self.nodes[0], origin, &inv, best_t) {
            stack.push((0, t0));
        }
        while let Some((ni, t_enter)) = stack.pop() {
            if t_enter > best_t {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.start_or_right as usize;
                for t in s..s + node.count as usize {
                    if let Some((tt, u, v)) = ray_triangle(origin, dir, &self.tris[t]) {
                        if tt < best_t {
                            best_t = tt;
                            best = Some((t, u, v));
                        }
                    }
                }
            } else {
                let (l, r) = (ni + 1, node.start_or_right);
                let tl = ray_box(&self.nodes[l as usize], origin, &inv, best_t);
                let tr = ray_box(&self.nodes[r as usize], origin, &inv, best_t);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b {
                            ((l, a), (r, b))
                        } else {
                            ((r, b), (l, a))
                        };
                        stack.push(far);
                        stack.push(near);
                    }
                    (Some(a), None) => stack.push((l, a)),
                    (None, Some(b)) => stack.push((r, b)),
                    (None, None) => {}
                }
            }
        }
        best.map(|(t, u, v)| RayHit {
            face: self.face_ids[t] as usize,
            t: best_t,
            point: origin + dir * best_t,
            uv: (u, v),
            normal: self.normals[t],
        })
    }
}

/// Entry distance of a ray into a node's box, if it enters before `t_max`.
fn ray_box(n: &Node, o: &Point3, inv: &Vector3, t_max: f64) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, t_max);
    for k in 0..3 {
        let a = (n.min[k] - o[k]) * inv[k];
        let b = (n.max[k] - o[k]) * inv[k];
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        // NaN (a ray parallel to and on a slab face) leaves the interval unchanged
        t0 = if lo > t0 { lo } else { t0 };
        t1 = if hi < t1 { hi } else { t1 };
        if t0 > t1 {
            return None;
        }
    }
    Some(t0)
}

/// Möller–Trumbore: `(t, u, v)` of the hit with triangle `[a, b, c]`, both sides, `t > 0`.
pub(super) fn ray_triangle(
    o: &Point3,
    d: &Vector3,
    [a, b, c]: &[Point3; 3],
) -> Option<(f64, f64, f64)> {
    let (e1, e2) = (b - a, c - a);
    let pv = d.cross(&e2);
    let det = e1.dot(&pv);
    if det.abs() < 1e-14 {
        return None;
    }
    let inv = 1.0 / det;
    let tv = o - a;
    let u = tv.dot(&pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = tv.cross(&e1);
    let v = d.dot(&qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&qv) * inv;
    (t > 1e-9).then_some((t, u, v))
}

fn build(
    mesh: &TriangleMesh,
    centroids: &[Point3],
    ids: &mut [u32],
    offset: usize,
    nodes: &mut Vec<Node>,
) -> usize {
    let (mut min, mut max) = (
        Point3::from([f64::INFINITY; 3]),
        Point3::from([f64::NEG_INFINITY; 3]),
    );
    let (mut cmin, mut cmax) = (min, max);
    for &i in ids.iter() {
        for v in mesh.triangle(i as usize) {
            min = min.inf(&v);
            max = max.sup(&v);
        }
        cmin = cmin.inf(&centroids[i as usize]);
        cmax = cmax.sup(&centroids[i as usize]);
    }
    let me = nodes.len();
    nodes.push(Node {
        min,
        max,
        start_or_right: offset as u32,
        count: ids.len() as u32,
    });
    if ids.len() <= LEAF_SIZE {
        return me;
    }
    let ext = cmax - cmin;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = ids.len() / 2;
    ids.select_nth_unstable_by(mid, |&a, &b| {
        centroids[a as usize][axis]
            .total_cmp(&centroids[b as usize][axis])
            .then(a.cmp(&b))
    });
    let (left, right) = ids.split_at_mut(mid);
    build(mesh, centroids, left, offset, nodes);
    let r = build(mesh, centroids, right, offset + mid, nodes);
    nodes[me].count = 0;
    nodes[me].start_or_right = r as u32;
    me
}

fn box_dist2(n: &Node, p: &Point3) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let v = p[k];
        let d = if v < n.min[k] {
            n.min[k] - v
        } else if v > n.max[k] {
            v - n.max[k]
        } else {
            0.0
        };
        d2 += d * d;
    }
    d2
}

/// Closest point to `p` on triangle `abc` (Ericson, Real-Time Collision Detection §5.1.5):
/// region tests on barycentric coordinates, no square roots.
pub fn closest_on_triangle(p: &Point3, a: &Point3, b: &Point3, c: &Point3) -> Point3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom.abs() < 1e-300 {
        // degenerate triangle: nearest of its corners
        let d = |x: &Point3| (*x - p).norm_squared();
        return *[b, c]
            .into_iter()
            .fold(a, |best, x| if d(x) < d(best) { x } else { best });
    }
    let (v, w) = (vb / denom, vc / denom);
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::uv_sphere;
    use rand::{Rng, SeedableRng};

    fn brute(mesh: &TriangleMesh, p: &Point3) -> (usize, f64) {
        (0..mesh.faces.len())
            .map(|i| {
                let [a, b, c] = mesh.triangle(i);
                (i, (closest_on_triangle(p, &a, &b, &c) - p).norm())
            })
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap()
    }

    #[test]
    fn triangle_regions() {
        let (a, b, c) = (
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        );
        assert!(
            (closest_on_triangle(&Point3::new(0.2, 0.2, 5.0), &a, &b, &c)
                - Point3::new(0.2, 0.2, 0.0))
            .norm()
                < 1e-12
        );
        assert_eq!(
            closest_on_triangle(&Point3::new(-1.0, -1.0, 0.0), &a, &b, &c),
            a
        );
        assert_eq!(
            closest_on_triangle(&Point3::new(0.5, -2.0, 1.0), &a, &b, &c),
            Point3::new(0.5, 0.0, 0.0)
        );
        let q = closest_on_triangle(&Point3::new(1.0, 1.0, 0.0), &a, &b, &c);
        assert!((q - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn matches_brute_force_and_respects_the_bound() {
        let mesh = uv_sphere(Point3::new(5.0, -3.0, 2.0), 80.0, 24, 48);
        let bvh = Bvh::new(&mesh).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..300 {
            let p = Point3::new(
                rng.random_range(-150.0..150.0),
                rng.random_range(-150.0..150.0),
                rng.random_range(-150.0..150.0),
            );
            let (_, d) = brute(&mesh, &p);
            let hit = bvh.closest(&p, f64::INFINITY).unwrap();
            assert!((hit.distance - d).abs() < 1e-9, "{} vs {d}", hit.distance);
            assert!(((hit.point - p).norm() - d).abs() < 1e-9);
            assert!(bvh.closest(&p, d * 0.99).is_none() || d == 0.0);
            assert!(bvh.closest(&p, d * 1.01 + 1e-12).is_some());
        }
    }

    #[test]
    fn rays_hit_the_sphere_where_geometry_says() {
        let c = Point3::new(5.0, -3.0, 2.0);
        let mesh = uv_sphere(c, 80.0, 48, 96);
        let bvh = Bvh::new(&mesh).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let o = Point3::new(0.0, 0.0, 400.0);
        for _ in 0..300 {
            let aim = c + Vector3::new(
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
                0.0,
            );
            let d = (aim - o).normalize();
            let hit = bvh
                .ray_cast(&o, &d, 1e4)
                .expect("aimed inside the silhouette");
            // analytic sphere intersection (nearer root)
            let oc = o - c;
            let b = oc.dot(&d);
            let t = -b - (b * b - (oc.norm_squared() - 80.0 * 80.0)).sqrt();
            assert!((hit.t - t).abs() < 0.5, "{} vs {t}", hit.t); // faceted sphere
            assert!(hit.normal.dot(&d) < 0.0, "front face");
            // brute force over all triangles agrees exactly
            let brute = (0..mesh.faces.len())
                .filter_map(|i| ray_triangle(&o, &d, &mesh.triangle(i)))
                .map(|x| x.0)
                .fold(f64::INFINITY, f64::min);
            assert!((hit.t - brute).abs() < 1e-9);
        }
        assert!(bvh.ray_cast(&o, &Vector3::z(), 1e4).is_none());
        assert!(
            bvh.ray_cast(&o, &-Vector3::z(), 100.0).is_none(),
            "beyond t_max"
        );
    }

    #[test]
    fn rejects_a_mesh_without_faces() {
        let m = TriangleMesh {
            vertices: vec![Point3::origin(); 3],
            ..Default::default()
        };
        assert!(Bvh::new(&m).is_err());
    }
}
