//! Skin surface from a CT: threshold, keep the largest 6-connected component, fill enclosed
//! holes, extract the iso-surface (naive surface nets: one vertex per boundary cell at the mean of
//! its edge crossings, one quad per crossing edge), Taubin-smooth, and map to LPS mm.
//! Written here: the iso-surface crates work on signed-distance closures in their own frames;
//! camreg needs the volume's affine, the component and hole logic, and a watertight result.

use std::collections::VecDeque;

use nalgebra::Vector3;
use rayon::prelude::*;

use super::Volume;
use crate::geometry::Point3;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Skin extraction parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkinParams {
    /// Iso-level between air and skin (HU for CT; −500 HU is midway between air and soft tissue).
    pub threshold: f32,
    /// Taubin smoothing iterations (λ = 0.5, μ = −0.53): smooths without shrinking.
    pub smoothing_iterations: usize,
    /// Voxel size the surface is extracted at (mm): finer CTs are block-averaged by whole
    /// factors down to about this (0.5 mm in-plane → 1 mm), which keeps the surface where it is
    /// and the mesh a size registration can use. 0 keeps the CT's voxels.
    pub resolution_mm: f64,
}

impl Default for SkinParams {
    fn default() -> Self {
        SkinParams {
            threshold: -500.0,
            smoothing_iterations: 10,
            resolution_mm: 1.0,
        }
    }
}

/// The CT skin as a mesh in LPS mm: a mesh file (.ply, .stl, .obj) as it is, a volume (see
/// [`super::is_volume_path`]) through [`skin_surface`] at `threshold` (HU).
pub fn read_skin(path: &std::path::Path, threshold: f32) -> Result<TriangleMesh> {
    if super::is_volume_path(path) {
        let v = super::read_volume(path)?;
        tracing::info!(
            "CT {}: {:?} voxels, axes {:?}; skin at {threshold}",
            path.display(),
            v.dims,
            v.axis_codes()
        );
        skin_surface(
            &v,
            &SkinParams {
                threshold,
                ..Default::default()
            },
        )
    } else {
        let m = crate::io::read_mesh(path, crate::io::Unit::Mm)?;
        tracing::info!(
            "CT skin mesh {}: {} triangles, LPS mm",
            path.display(),
            m.faces.len()
        );
        Ok(m)
    }
}

/// Averages `f[k]` voxels per block along each axis (the last block may be partial): the volume
/// the surface is extracted from when the CT is finer than the skin needs. Averaging HU keeps the
/// partial-volume information, so the iso-surface stays where it was to well below a voxel.
pub fn block_average(v: &Volume, f: [usize; 3]) -> Volume {
    if f == [1, 1, 1] {
        return v.clone();
    }
    let [nx, ny, nz] = v.dims;
    let d = [0, 1, 2].map(|k| v.dims[k].div_ceil(f[k]));
    let data: Vec<f32> = (0..d[2])
        .into_par_iter()
        .flat_map_iter(|bz| {
            let mut out = Vec::with_capacity(d[0] * d[1]);
            for by in 0..d[1] {
                for bx in 0..d[0] {
                    let (mut sum, mut n) = (0.0f64, 0u32);
                    for z in bz * f[2]..((bz + 1) * f[2]).min(nz) {
                        for y in by * f[1]..((by + 1) * f[1]).min(ny) {
                            for x in bx * f[0]..((bx + 1) * f[0]).min(nx) {
                                sum += v.data[x + nx * (y + ny * z)] as f64;
                                n += 1;
                            }
                        }
                    }
                    out.push((sum / n as f64) as f32);
                }
            }
            out
        })
        .collect();
    // the first block's centre: the mean of its voxel centres
    let a = v.direction * nalgebra::Matrix3::from_diagonal(&Vector3::from(v.spacing_mm));
    let shift = Vector3::new(
        (f[0].min(nx) - 1) as f64 / 2.0,
        (f[1].min(ny) - 1) as f64 / 2.0,
        (f[2].min(nz) - 1) as f64 / 2.0,
    );
    Volume {
        dims: d,
        spacing_mm: [0, 1, 2].map(|k| v.spacing_mm[k] * f[k] as f64),
        origin_lps: v.origin_lps + a * shift,
        direction: v.direction,
        data,
    }
}

/// The skin surface of `volume` as a closed mesh in LPS mm, outward-wound.
pub fn skin_surface(volume: &Volume, p: &SkinParams) -> Result<TriangleMesh> {
    volume.validate("volume")?;
    crate::limits::check_count(
        "smoothing_iterations",
        p.smoothing_iterations,
        0,
        crate::limits::MAX_ITERATIONS,
    )?;
    if !p.threshold.is_finite() {
        return Err(Error::param(
            "threshold",
            p.threshold,
            "must be a finite HU value",
        ));
    }
    if !(p.resolution_mm.is_finite() && p.resolution_mm >= 0.0) {
        return Err(Error::param(
            "resolution_mm",
            p.resolution_mm,
            "must be a length ≥ 0 (0: the CT's own voxels)",
        ));
    }
    let f = volume
        .spacing_mm
        .map(|s| ((p.resolution_mm / s).floor() as usize).max(1));
    let reduced;
    let volume = if f == [1, 1, 1] {
        volume
    } else {
        reduced = block_average(volume, f);
        &reduced
    };
    let [nx, ny, nz] = volume.dims;
    let inside: Vec<bool> = volume.data.iter().map(|&v| v > p.threshold).collect();
    let mask = largest_component(&inside, volume.dims);
    if !mask.iter().any(|&m| m) {
        return Err(Error::invalid(
            "CT",
            format!(
                "no voxel above the skin threshold {}: is this a CT, and in HU?",
                p.threshold
            ),
        ));
    }
    let mask = fill_holes(&mask, volume.dims);
    // padded grid, one voxel of air around the volume so the surface closes
    let (px, py, pz) = (nx + 2, ny + 2, nz + 2);
    let pad = |x: usize, y: usize, z: usize| x + px * (y + py * z);
    let mut occ = vec![false; px * py * pz];
    let mut val = vec![f32::MIN; px * py * pz];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let i = x + nx * (y + ny * z);
                let j = pad(x + 1, y + 1, z + 1);
                occ[j] = mask[i];
                val[j] = if mask[i] {
                    volume.data[i].max(p.threshold + 1e-3)
                } else {
                    volume.data[i].min(p.threshold)
                };
            }
        }
    }
    const CORNERS: [(usize, usize, usize); 8] = [
        (0, 0, 0),
        (1, 0, 0),
        (0, 1, 0),
        (1, 1, 0),
        (0, 0, 1),
        (1, 0, 1),
        (0, 1, 1),
        (1, 1, 1),
    ];
    const EDGES: [(usize, usize); 12] = [
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];
    // cells are indexed by their lowest padded corner, 0..=n on each axis (index −1..n−1)
    let (cx, cy, cz) = (nx + 1, ny + 1, nz + 1);
    let cell = |x: usize, y: usize, z: usize| x + cx * (y + cy * z);
    let threshold = p.threshold as f64;
    // one vertex per boundary cell, layer by layer in parallel, numbered in cell order
    let layers: Vec<Vec<(usize, Point3)>> = (0..cz)
        .into_par_iter()
        .map(|z| {
            let mut out = Vec::new();
            for y in 0..cy {
                for x in 0..cx {
                    let mut bits = 0u8;
                    for (k, &(a, b, c)) in CORNERS.iter().enumerate() {
                        bits |= (occ[pad(x + a, y + b, z + c)] as u8) << k;
                    }
                    if bits == 0 || bits == 0xff {
                        continue;
                    }
                    let v = CORNERS.map(|(a, b, c)| val[pad(x + a, y + b, z + c)].max(-1e6) as f64);
                    let (mut sum, mut n) = (Vector3::zeros(), 0.0);
                    for &(a, b) in &EDGES {
                        if (bits >> a) & 1 != (bits >> b) & 1 {
                            let t = ((threshold - v[a]) / (v[b] - v[a])).clamp(0.0, 1.0);
                            let pa = Vector3::new(
                                CORNERS[a].0 as f64,
                                CORNERS[a].1 as f64,
                                CORNERS[a].2 as f64,
                            );
                            let pb = Vector3::new(
                                CORNERS[b].0 as f64,
                                CORNERS[b].1 as f64,
                                CORNERS[b].2 as f64,
                            );
                            sum += pa + (pb - pa) * t;
                            n += 1.0;
                        }
                    }
                    // voxel index space: padded index − 1
                    let ijk =
                        Vector3::new(x as f64 - 1.0, y as f64 - 1.0, z as f64 - 1.0) + sum / n;
                    out.push((cell(x, y, z), Point3::from(ijk)));
                }
            }
            out
        })
        .collect();
    let mut vert_of_cell = vec![u32::MAX; cx * cy * cz];
    let mut vertices: Vec<Point3> = Vec::with_capacity(layers.iter().map(Vec::len).sum());
    for (c, v) in layers.into_iter().flatten() {
        vert_of_cell[c] = vertices.len() as u32;
        vertices.push(v);
    }
    // one quad per voxel edge whose ends differ, between the four cells around the edge; the
    // edge from padded voxel (x, y, z) toward +x is shared by the cells with lowest corners
    // (x, y−1, z−1), (x, y, z−1), (x, y, z), (x, y−1, z), and so on
    type Around = ((usize, usize, usize), [(usize, usize, usize); 4]);
    const AROUND: [Around; 3] = [
        ((1, 0, 0), [(0, 1, 1), (0, 0, 1), (0, 0, 0), (0, 1, 0)]),
        ((0, 1, 0), [(1, 0, 1), (1, 0, 0), (0, 0, 0), (0, 0, 1)]),
        ((0, 0, 1), [(1, 1, 0), (0, 1, 0), (0, 0, 0), (1, 0, 0)]),
    ];
    let vertex_at = |x: usize, y: usize, z: usize, (a, b, c): (usize, usize, usize)| {
        let (ux, uy, uz) = (x.checked_sub(a)?, y.checked_sub(b)?, z.checked_sub(c)?);
        (ux < cx && uy < cy && uz < cz)
            .then(|| vert_of_cell[cell(ux, uy, uz)])
            .filter(|&v| v != u32::MAX)
    };
    let faces: Vec<[u32; 3]> = (0..pz - 1)
        .into_par_iter()
        .flat_map_iter(|z| {
            let mut out = Vec::new();
            for y in 0..py - 1 {
                for x in 0..px - 1 {
                    let here = occ[pad(x, y, z)];
                    for ((dx, dy, dz), cells) in AROUND {
                        if here == occ[pad(x + dx, y + dy, z + dz)] {
                            continue;
                        }
                        // the cells' lowest corners are (x, y, z) minus the offsets
                        let Some(q) = cells
                            .iter()
                            .map(|&o| vertex_at(x, y, z, o))
                            .collect::<Option<Vec<u32>>>()
                        else {
                            continue;
                        };
                        // winding: outward = from inside toward outside
                        if here {
                            out.push([q[0], q[1], q[2]]);
                            out.push([q[0], q[2], q[3]]);
                        } else {
                            out.push([q[0], q[2], q[1]]);
                            out.push([q[0], q[3], q[2]]);
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut mesh = TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
    };
    taubin(&mut mesh, p.smoothing_iterations);
    // index → LPS (a proper or improper affine; fix the winding if it mirrors)
    let a = volume.direction * nalgebra::Matrix3::from_diagonal(&Vector3::from(volume.spacing_mm));
    for v in mesh.vertices.iter_mut() {
        *v = volume.origin_lps + a * v.coords;
    }
    if a.determinant() < 0.0 {
        mesh.faces.iter_mut().for_each(|f| f.swap(1, 2));
    }
    mesh.vertex_normals = Some(mesh.compute_vertex_normals());
    mesh.validate("skin surface")?;
    Ok(mesh)
}

/// The largest 6-connected component of `mask`.
pub fn largest_component(mask: &[bool], dims: [usize; 3]) -> Vec<bool> {
    let [nx, ny, nz] = dims;
    let mut label = vec![0u32; mask.len()];
    let (mut best, mut best_size, mut next) = (0u32, 0usize, 0u32);
    let mut queue = VecDeque::new();
    for start in 0..mask.len() {
        if !mask[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        queue.push_back(start);
        let mut size = 0;
        while let Some(i) = queue.pop_front() {
            size += 1;
            for j in neighbours6(i, nx, ny, nz) {
                if mask[j] && label[j] == 0 {
                    label[j] = next;
                    queue.push_back(j);
                }
            }
        }
        if size > best_size {
            (best, best_size) = (next, size);
        }
    }
    label.iter().map(|&l| l != 0 && l == best).collect()
}

/// Fills background regions not connected (6-neighbourhood) to the volume's border.
pub fn fill_holes(mask: &[bool], dims: [usize; 3]) -> Vec<bool> {
    let [nx, ny, nz] = dims;
    let mut outside = vec![false; mask.len()];
    let mut queue = VecDeque::new();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let border =
                    x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1;
                let i = x + nx * (y + ny * z);
                if border && !mask[i] {
                    outside[i] = true;
                    queue.push_back(i);
                }
            }
        }
    }
    while let Some(i) = queue.pop_front() {
        for j in neighbours6(i, nx, ny, nz) {
            if !mask[j] && !outside[j] {
                outside[j] = true;
                queue.push_back(j);
            }
        }
    }
    outside.iter().map(|&o| !o).collect()
}

fn neighbours6(i: usize, nx: usize, ny: usize, nz: usize) -> impl Iterator<Item = usize> {
    let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
    let mut out = [usize::MAX; 6];
    if x > 0 {
        out[0] = i - 1;
    }
    if x + 1 < nx {
        out[1] = i + 1;
    }
    if y > 0 {
        out[2] = i - nx;
    }
    if y + 1 < ny {
        out[3] = i + nx;
    }
    if z > 0 {
        out[4] = i - nx * ny;
    }
    if z + 1 < nz {
        out[5] = i + nx * ny;
    }
    out.into_iter().filter(|&j| j != usize::MAX)
}

/// Taubin λ|μ smoothing over the mesh's vertex neighbours (in index space, before the affine).
fn taubin(mesh: &mut TriangleMesh, iterations: usize) {
    if iterations == 0 {
        return;
    }
    let n = mesh.vertices.len();
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); n];
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            nbrs[a as usize].push(b);
            nbrs[b as usize].push(a);
        }
    }
    for l in nbrs.iter_mut() {
        l.sort_unstable();
        l.dedup();
    }
    for _ in 0..iterations {
        for factor in [0.5, -0.53] {
            let cur = mesh.vertices.clone();
            for (i, l) in nbrs.iter().enumerate() {
                if l.is_empty() {
                    continue;
                }
                let mean = l
                    .iter()
                    .fold(Vector3::zeros(), |a, &j| a + cur[j as usize].coords)
                    / l.len() as f64;
                mesh.vertices[i] = cur[i] + (mean - cur[i].coords) * factor;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3};

    /// A ball of radius 40 mm in a rotated, anisotropic volume (values: 1000 inside, −1000 out,
    /// linear across the boundary), with a cavity inside and a speck outside.
    fn ball() -> Volume {
        let dims = [70, 64, 56];
        let spacing = [1.5, 1.4, 1.8];
        let direction: Matrix3<f64> = *Rotation3::from_euler_angles(0.2, -0.3, 0.5).matrix();
        let origin = Point3::new(-40.0, 20.0, 5.0);
        let mut v = Volume {
            dims,
            spacing_mm: spacing,
            origin_lps: origin,
            direction,
            data: vec![0.0; dims.iter().product()],
        };
        let centre = v.index_to_lps(&Vector3::new(35.0, 32.0, 28.0));
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let p = v.index_to_lps(&Vector3::new(x as f64, y as f64, z as f64));
                    let r = (p - centre).norm();
                    let mut val = ((40.0 - r) * 500.0).clamp(-1000.0, 1000.0);
                    if r < 10.0 || (x < 3 && y < 3 && z < 3) {
                        val = if r < 10.0 { -1000.0 } else { 1000.0 };
                    }
                    v.data[x + dims[0] * (y + dims[1] * z)] = val as f32;
                }
            }
        }
        v
    }

    #[test]
    fn ball_surface_is_closed_outward_and_on_the_radius() {
        let v = ball();
        let centre = v.index_to_lps(&Vector3::new(35.0, 32.0, 28.0));
        let m = skin_surface(
            &v,
            &SkinParams {
                threshold: 0.0,
                smoothing_iterations: 5,
                ..Default::default()
            },
        )
        .unwrap();
        for p in &m.vertices {
            let r = (p - centre).norm();
            assert!((r - 40.0).abs() < 0.6, "vertex at radius {r}");
        }
        // watertight: every edge in exactly two faces; outward: positive volume
        let mut edges = std::collections::HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]));
                *edges.entry((a, b)).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2));
        let vol: f64 = (0..m.faces.len())
            .map(|i| {
                let [a, b, c] = m.triangle(i);
                (a - centre).dot(&(b - centre).cross(&(c - centre))) / 6.0
            })
            .sum();
        let truth = 4.0 / 3.0 * std::f64::consts::PI * 40f64.powi(3);
        assert!((vol - truth).abs() / truth < 0.02, "{vol} vs {truth}");
    }

    #[test]
    fn no_skin_is_an_error() {
        let mut v = ball();
        v.data.iter_mut().for_each(|x| *x = -1000.0);
        assert!(skin_surface(&v, &SkinParams::default())
            .unwrap_err()
            .to_string()
            .contains("threshold"));
    }
}
