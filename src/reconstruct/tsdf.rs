//! TSDF fusion of an RGB-D capture: the truncated signed distance of Curless & Levoy (1996) as
//! KinectFusion integrates it projectively, kept in a sparse grid of 8³-voxel blocks allocated
//! only around measured surface (voxel hashing, Nießner et al. 2013; Open3D's
//! `ScalableTSDFVolume`). Every frame's validated depth ([`super::rgbd::load_frame`]: range and
//! flying-pixel test) is averaged into the voxels near it, so noise along the ray averages out
//! across views where leaf averaging would keep it; the surface is read back as the zero
//! crossings between neighbouring voxels, with normals from the distance gradient and colours
//! averaged with the distances.
//!
//! Written by hand: the Rust TSDF crates found are GPU-bound or mesh-only, and this is a short
//! loop over blocks that reuses camreg's intrinsics (distortion included) and frame reading.
//!
//! The lattice is fixed in the base frame: voxel centres at `(n + ½)·voxel` on each axis, so
//! the same frames give the same voxels whatever order blocks were allocated in, and blocks
//! are integrated in parallel, each by one thread: the output is the same for any thread
//! count.

use std::collections::HashMap;

use rayon::prelude::*;

use super::rgbd::{load_frame, DepthFrame, FusionParams};
use crate::camera::Intrinsics;
use crate::capture::Capture;
use crate::cloud::PointCloud;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// TSDF fusion parameters (mm).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TsdfParams {
    /// Voxel side.
    pub voxel_mm: f64,
    /// Distances are truncated to ±this along the ray; voxels farther behind a measured surface
    /// are not updated. A few voxels, and above the depth noise.
    pub truncation_mm: f64,
    /// Depth range fused and the flying-pixel test, as for leaf fusion.
    pub min_depth_mm: f64,
    pub max_depth_mm: f64,
    pub edge_abs_mm: f64,
    pub edge_rel: f64,
    /// Frames that must have seen both voxels of a zero crossing for it to become a point.
    pub min_observations: usize,
}

/// The default truncation, in voxels.
pub const TRUNCATION_VOXELS: f64 = 4.0;

impl Default for TsdfParams {
    fn default() -> Self {
        let f = FusionParams::default();
        TsdfParams {
            voxel_mm: f.voxel_mm,
            truncation_mm: TRUNCATION_VOXELS * f.voxel_mm,
            min_depth_mm: f.min_depth_mm,
            max_depth_mm: f.max_depth_mm,
            edge_abs_mm: f.edge_abs_mm,
            edge_rel: f.edge_rel,
            min_observations: 1,
        }
    }
}

impl TsdfParams {
    /// The depth range and edge test as [`load_frame`] reads them.
    fn pixels(&self) -> FusionParams {
        FusionParams {
            voxel_mm: self.voxel_mm,
            min_depth_mm: self.min_depth_mm,
            max_depth_mm: self.max_depth_mm,
            edge_abs_mm: self.edge_abs_mm,
            edge_rel: self.edge_rel,
            min_support: 1,
        }
    }

    /// Every parameter finite and in its range; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        self.pixels().validate()?;
        let t = self.truncation_mm;
        if !(t.is_finite() && t >= self.voxel_mm && t <= 64.0 * self.voxel_mm) {
            return Err(Error::param(
                "truncation-mm",
                t,
                format!(
                    "must be between one and 64 voxels ({} to {} mm at {} mm voxels)",
                    self.voxel_mm,
                    64.0 * self.voxel_mm,
                    self.voxel_mm
                ),
            ));
        }
        crate::limits::check_count(
            "min-observations",
            self.min_observations,
            1,
            crate::limits::MAX_FRAMES,
        )
    }
}

/// What a TSDF fusion did, for `--stats`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TsdfStats {
    pub frames: usize,
    pub blocks: usize,
    pub voxels_observed: usize,
    pub points: usize,
}

/// Voxels per block side.
const SIDE: usize = 8;
const PER_BLOCK: usize = SIDE * SIDE * SIDE;

#[derive(Clone, Copy, Default)]
struct Voxel {
    /// Running mean of the truncated distance, in units of the truncation (−1…1).
    tsdf: f32,
    /// Frames averaged in.
    weight: f32,
    rgb: [f32; 3],
}

struct Block {
    key: [i32; 3],
    voxels: Box<[Voxel; PER_BLOCK]>,
}

/// Bytes a block costs (voxels and its index entry).
const BLOCK_BYTES: u64 = (PER_BLOCK * std::mem::size_of::<Voxel>() + 64) as u64;

/// The sparse volume: blocks in allocation order and their index by block coordinates.
struct Volume {
    voxel: f64,
    trunc: f64,
    /// `edge_abs_mm`, `edge_rel`: four pixels whose depths spread more are a depth edge, not
    /// one surface to interpolate.
    edge: (f64, f64),
    blocks: Vec<Block>,
    index: HashMap<[i32; 3], usize>,
}

/// Fuses every frame of an RGB-D capture into a TSDF and returns its surface points in the base
/// frame (mm) with normals (outward: toward the cameras) and colours. Errors when the capture
/// has no depth or no hand-eye calibration, when no frame has valid depth, or when the volume
/// would not fit in [`crate::limits::MEMORY_BYTES`] (a larger voxel or a nearer depth limit).
pub fn fuse_tsdf(capture: &Capture, p: &TsdfParams) -> Result<(PointCloud, TsdfStats)> {
    if !capture.manifest.is_rgbd() {
        return Err(Error::invalid(
            capture.dir.display().to_string(),
            "not an RGB-D capture: some frames have no depth",
        ));
    }
    p.validate()?;
    let n = capture.manifest.frames.len();
    let k = &capture.manifest.intrinsics;
    let table = k.undistortion_table();
    let mut vol = Volume::new(p.voxel_mm, p.truncation_mm, (p.edge_abs_mm, p.edge_rel));
    // frames are read and validated in parallel batches, integrated one after another
    let batch = 2 * rayon::current_num_threads().max(1);
    let pixels = p.pixels();
    for start in (0..n).step_by(batch) {
        let frames: Vec<DepthFrame> = (start..(start + batch).min(n))
            .into_par_iter()
            .map(|i| load_frame(capture, &pixels, i))
            .collect::<Result<_>>()?;
        for (j, f) in frames.iter().enumerate() {
            vol.integrate(f, k, &table, start + j)?;
        }
    }
    let observed = vol
        .blocks
        .par_iter()
        .map(|b| b.voxels.iter().filter(|v| v.weight > 0.0).count())
        .sum();
    if observed == 0 {
        return Err(Error::invalid(
            capture.dir.display().to_string(),
            "no valid depth pixels in any frame",
        ));
    }
    let cloud = vol.surface(p.min_observations as f32);
    let stats = TsdfStats {
        frames: n,
        blocks: vol.blocks.len(),
        voxels_observed: observed,
        points: cloud.len(),
    };
    tracing::debug!("{stats:?}");
    Ok((cloud, stats))
}

impl Volume {
    fn block_side(&self) -> f64 {
        self.voxel * SIDE as f64
    }

    fn new(voxel_mm: f64, truncation_mm: f64, edge: (f64, f64)) -> Self {
        Volume {
            voxel: voxel_mm,
            trunc: truncation_mm,
            edge,
            blocks: Vec::new(),
            index: HashMap::new(),
        }
    }

    /// Allocates the blocks within the truncation of frame `f`'s points, then averages the
    /// frame's distances into every voxel of those blocks.
    fn integrate(
        &mut self,
        f: &DepthFrame,
        k: &Intrinsics,
        table: &[(f64, f64)],
        i: usize,
    ) -> Result<()> {
        let f_px = k.fx.min(k.fy);
        // pixels sampled every `stride`: the cube of ± truncation around each sampled point
        // still covers its unsampled neighbours, whose lateral spacing is z/f a pixel
        let z_far = f.z.iter().cloned().fold(0.0, f64::max);
        if z_far == 0.0 {
            return Ok(());
        }
        let stride = ((self.trunc * f_px / z_far).floor() as u32).clamp(1, 8);
        let side = self.block_side();
        let (w, h) = (f.width, f.height);
        let t = self.trunc;
        // the keys are gathered before they are deduplicated: bound them first (a sub-micrometre
        // voxel with a long truncation would ask for billions)
        let sampled = (0..h)
            .step_by(stride as usize)
            .map(|y| {
                (0..w)
                    .step_by(stride as usize)
                    .filter(|&x| f.z[(y * w + x) as usize] > 0.0)
                    .count() as u64
            })
            .sum::<u64>();
        let per_axis = (2.0 * t / side).ceil() as u64 + 1;
        crate::limits::check_memory(
            &format!(
                "the TSDF blocks of frame {i} ({} mm voxels, {} mm truncation)",
                self.voxel, self.trunc
            ),
            sampled.saturating_mul(per_axis.pow(3)),
            std::mem::size_of::<[i32; 3]>() as u64,
        )?;
        let mut keys: Vec<[i32; 3]> = (0..h)
            .into_par_iter()
            .step_by(stride as usize)
            .flat_map_iter(|y| {
                let mut row = Vec::new();
                for x in (0..w).step_by(stride as usize) {
                    let z = f.z[(y * w + x) as usize];
                    if z == 0.0 {
                        continue;
                    }
                    let (xn, yn) = table[(y * w + x) as usize];
                    let q = f
                        .base_from_cam
                        .transform_point(&Point3::new(xn * z, yn * z, z));
                    let lo = (q.coords.add_scalar(-t) / side).map(|c| c.floor() as i32);
                    let hi = (q.coords.add_scalar(t) / side).map(|c| c.floor() as i32);
                    for a in lo.x..=hi.x {
                        for b in lo.y..=hi.y {
                            for c in lo.z..=hi.z {
                                row.push([a, b, c]);
                            }
                        }
                    }
                }
                row.sort_unstable();
                row.dedup();
                row
            })
            .collect();
        keys.par_sort_unstable();
        keys.dedup();
        let fresh = keys
            .iter()
            .filter(|key| !self.index.contains_key(*key))
            .count();
        crate::limits::check_memory(
            &format!(
                "the TSDF volume at frame {i} ({} mm voxels, {} mm truncation)",
                self.voxel, self.trunc
            ),
            (self.blocks.len() + fresh) as u64,
            BLOCK_BYTES,
        )?;
        let mut touched = vec![false; self.blocks.len() + fresh];
        for key in &keys {
            let next = self.blocks.len();
            let at = *self.index.entry(*key).or_insert(next);
            if at == next {
                self.blocks.push(Block {
                    key: *key,
                    voxels: Box::new([Voxel::default(); PER_BLOCK]),
                });
            }
            touched[at] = true;
        }
        let m = f.base_from_cam.inverse().to_matrix();
        let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
        let step: [Vector3; 3] = std::array::from_fn(|a| rot.column(a) * self.voxel);
        let voxel = self.voxel;
        let plain = k.distortion == [0.0; 5];
        let edge = self.edge;
        self.blocks
            .par_iter_mut()
            .zip(touched.par_iter())
            .filter(|(_, &t)| t)
            .for_each(|(b, _)| {
                // camera-frame centres stepped from the block's first voxel
                let c0 = centre(b.key, 0, voxel);
                let q0 = rot * c0.coords + m.fixed_view::<3, 1>(0, 3);
                for (j, v) in b.voxels.iter_mut().enumerate() {
                    let (x, y, z) = (j % SIDE, (j / SIDE) % SIDE, j / (SIDE * SIDE));
                    let q = q0 + step[0] * x as f64 + step[1] * y as f64 + step[2] * z as f64;
                    if q.z <= 1e-9 {
                        continue;
                    }
                    let (xn, yn) = (q.x / q.z, q.y / q.z);
                    let (xd, yd) = if plain { (xn, yn) } else { k.distort(xn, yn) };
                    let (uf, vf) = (k.fx * xd + k.cx, k.fy * yd + k.cy);
                    // nearest pixel; a cast truncates, which is the floor of a positive value
                    // (round and floor are library calls without SSE4.1)
                    let (u, vv) = (uf + 0.5, vf + 0.5);
                    if !(u >= 0.0 && vv >= 0.0 && u < w as f64 && vv < h as f64) {
                        continue;
                    }
                    let (u, vv) = (u as u32, vv as u32);
                    let Some(z) = depth_at(f, uf, vf, u, vv, edge) else {
                        continue;
                    };
                    // distance along the ray, not along the optical axis
                    let sdf = (z - q.z) * (1.0 + xn * xn + yn * yn).sqrt();
                    if sdf < -t {
                        continue;
                    }
                    let d = (sdf / t).min(1.0) as f32;
                    let wt = v.weight;
                    v.tsdf = (v.tsdf * wt + d) / (wt + 1.0);
                    let rgb = f.colour(u, vv);
                    for (s, c) in v.rgb.iter_mut().zip(rgb) {
                        *s = (*s * wt + c as f32) / (wt + 1.0);
                    }
                    v.weight = wt + 1.0;
                }
            });
        Ok(())
    }

    /// The voxel at local coordinates `l` of block `b`, which may step into a neighbouring
    /// block (looked up only then); `None` where that block does not exist.
    fn at<'a>(&'a self, b: &'a Block, l: [i64; 3]) -> Option<&'a Voxel> {
        let s = SIDE as i64;
        if l.iter().all(|&c| (0..s).contains(&c)) {
            return Some(&b.voxels[((l[2] * s + l[1]) * s + l[0]) as usize]);
        }
        let key: [i32; 3] = std::array::from_fn(|a| b.key[a] + l[a].div_euclid(s) as i32);
        let [x, y, z] = l.map(|c| c.rem_euclid(s) as usize);
        self.index
            .get(&key)
            .map(|&i| &self.blocks[i].voxels[(z * SIDE + y) * SIDE + x])
    }

    /// Gradient of the distance at local voxel `l` of block `b` by central differences
    /// (one-sided where a neighbour is unobserved); `None` where neither side is known on some
    /// axis.
    fn gradient(&self, b: &Block, l: [i64; 3], here: f32) -> Option<Vector3> {
        let mut out = Vector3::zeros();
        for a in 0..3 {
            let side = |d: i64| {
                let mut n = l;
                n[a] += d;
                self.at(b, n).filter(|v| v.weight > 0.0).map(|v| v.tsdf)
            };
            out[a] = match (side(-1), side(1)) {
                (Some(m), Some(p)) => (p - m) as f64 / 2.0,
                (None, Some(p)) => (p - here) as f64,
                (Some(m), None) => (here - m) as f64,
                (None, None) => return None,
            };
        }
        Some(out)
    }

    /// Zero crossings between each observed voxel and its +x, +y, +z neighbours, linearly
    /// interpolated; both voxels seen by at least `min_weight` frames and neither truncated
    /// (a crossing from a truncated +1 is the edge of a view, not a surface).
    fn surface(&self, min_weight: f32) -> PointCloud {
        let ok = |v: &Voxel| v.weight >= min_weight && v.tsdf.abs() < 0.999;
        let found: Vec<Vec<(Point3, Vector3, [u8; 3])>> = self
            .blocks
            .par_iter()
            .map(|b| {
                let mut out = Vec::new();
                for (j, v0) in b.voxels.iter().enumerate() {
                    if !ok(v0) {
                        continue;
                    }
                    let l0 = [j % SIDE, (j / SIDE) % SIDE, j / (SIDE * SIDE)].map(|c| c as i64);
                    for a in 0..3 {
                        let mut l1 = l0;
                        l1[a] += 1;
                        let Some(v1) = self.at(b, l1).filter(|v| ok(v)) else {
                            continue;
                        };
                        if (v0.tsdf > 0.0) == (v1.tsdf > 0.0) {
                            continue;
                        }
                        let r = (v0.tsdf / (v0.tsdf - v1.tsdf)) as f64;
                        let mut q = centre(b.key, j, self.voxel);
                        q[a] += r * self.voxel;
                        let (Some(n0), Some(n1)) =
                            (self.gradient(b, l0, v0.tsdf), self.gradient(b, l1, v1.tsdf))
                        else {
                            continue;
                        };
                        let Some(n) = (n0 * (1.0 - r) + n1 * r).try_normalize(1e-12) else {
                            continue;
                        };
                        let rgb = std::array::from_fn(|c| {
                            (v0.rgb[c] as f64 * (1.0 - r) + v1.rgb[c] as f64 * r)
                                .round()
                                .clamp(0.0, 255.0) as u8
                        });
                        out.push((q, n, rgb));
                    }
                }
                out
            })
            .collect();
        let all: Vec<_> = found.into_iter().flatten().collect();
        PointCloud {
            points: all.iter().map(|a| a.0).collect(),
            normals: Some(all.iter().map(|a| a.1).collect()),
            colors: Some(all.iter().map(|a| a.2).collect()),
            ..Default::default()
        }
    }
}

/// Depth (mm) of frame `f` at pixel position `(uf, vf)`: interpolated bilinearly between the
/// four pixels around it when all four measured one surface (a spread within `edge`), so a
/// voxel reads the depth along its own ray; else the depth of the nearest pixel `(u, v)`, if
/// any.
fn depth_at(f: &DepthFrame, uf: f64, vf: f64, u: u32, v: u32, edge: (f64, f64)) -> Option<f64> {
    let (w, h) = (f.width, f.height);
    let near = f.z[(v * w + u) as usize];
    if near == 0.0 {
        return None;
    }
    if uf < 0.0 || vf < 0.0 || uf + 1.0 >= w as f64 || vf + 1.0 >= h as f64 {
        return Some(near);
    }
    let (x0, y0) = (uf as u32, vf as u32);
    let i = (y0 * w + x0) as usize;
    let q = [
        f.z[i],
        f.z[i + 1],
        f.z[i + w as usize],
        f.z[i + w as usize + 1],
    ];
    let (lo, hi) = q.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &z| {
        (lo.min(z), hi.max(z))
    });
    if lo == 0.0 || hi - lo > edge.0 + edge.1 * near {
        return Some(near);
    }
    let (a, b) = (uf - x0 as f64, vf - y0 as f64);
    Some((q[0] * (1.0 - a) + q[1] * a) * (1.0 - b) + (q[2] * (1.0 - a) + q[3] * a) * b)
}

/// Base-frame centre of voxel `j` (x fastest) of block `key`.
fn centre(key: [i32; 3], j: usize, voxel: f64) -> Point3 {
    let local = [j % SIDE, (j / SIDE) % SIDE, j / (SIDE * SIDE)];
    Point3::from(std::array::from_fn::<f64, 3, _>(|a| {
        ((key[a] as i64 * SIDE as i64 + local[a] as i64) as f64 + 0.5) * voxel
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Iso3, Pose};

    fn camera() -> Intrinsics {
        Intrinsics {
            width: 160,
            height: 120,
            fx: 150.0,
            fy: 150.0,
            cx: 79.5,
            cy: 59.5,
            distortion: [0.0; 5],
        }
    }

    /// A frame of a plane `z = d` in the camera frame (a tilt `slope` mm per mm along x), the
    /// camera at `base_from_cam`.
    fn plane(k: &Intrinsics, d: f64, slope: f64, base_from_cam: Iso3) -> DepthFrame {
        let table = k.undistortion_table();
        let z = table
            .iter()
            .map(|&(xn, _)| d / (1.0 - slope * xn))
            .collect();
        DepthFrame {
            width: k.width,
            height: k.height,
            z,
            rgb: None,
            base_from_cam: Pose::from_iso(base_from_cam),
        }
    }

    #[test]
    fn a_plane_seen_twice_is_its_own_surface_with_normals_toward_the_camera() {
        let k = camera();
        let table = k.undistortion_table();
        let mut vol = Volume::new(1.0, 4.0, (1.5, 0.005));
        let at = Iso3::translation(3.0, -2.0, 10.0);
        for _ in 0..2 {
            vol.integrate(&plane(&k, 400.0, 0.3, at), &k, &table, 0)
                .unwrap();
        }
        let cloud = vol.surface(2.0);
        assert!(cloud.len() > 10_000, "{} points", cloud.len());
        let normals = cloud.normals.as_ref().unwrap();
        // the plane z_cam = 400 + 0.3 x_cam, moved by `at`
        let n_true = Vector3::new(0.3, 0.0, -1.0).normalize();
        let mut worst = 0.0f64;
        let mut inside = 0;
        for (p, n) in cloud.points.iter().zip(normals) {
            let q = at.inverse_transform_point(p);
            let off = (q.z - 400.0 - 0.3 * q.x) / (1.0f64 + 0.09).sqrt();
            // away from the image border, where the field is seen on one side only
            let (u, v) = k.project(&q).unwrap();
            if u > 8.0 && v > 8.0 && u < 151.0 && v < 111.0 {
                inside += 1;
                worst = worst.max(off.abs());
                assert!(n.dot(&n_true) > 0.9999, "normal {n:?} at {q:?}");
            }
        }
        assert!(inside > 10_000, "{inside} points inside");
        // a linear distance field is interpolated exactly (up to f32 rounding)
        assert!(worst < 1e-3, "{worst} mm off the plane");
    }

    #[test]
    fn voxels_seen_by_fewer_frames_than_asked_give_no_surface() {
        let k = camera();
        let table = k.undistortion_table();
        let mut vol = Volume::new(2.0, 8.0, (1.5, 0.005));
        vol.integrate(&plane(&k, 300.0, 0.0, Iso3::identity()), &k, &table, 0)
            .unwrap();
        assert!(!vol.surface(1.0).is_empty());
        assert!(vol.surface(2.0).is_empty());
    }

    #[test]
    fn the_volume_is_the_same_for_any_thread_count() {
        let k = camera();
        let table = k.undistortion_table();
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut vol = Volume::new(1.5, 6.0, (1.5, 0.005));
                for (i, s) in [0.0, 0.2, -0.4].iter().enumerate() {
                    let at = Iso3::translation(i as f64 * 7.0, 0.0, 0.0);
                    vol.integrate(&plane(&k, 350.0, *s, at), &k, &table, i)
                        .unwrap();
                }
                vol.surface(1.0)
            })
        };
        let (a, b) = (run(1), run(3));
        assert!(!a.is_empty());
        assert_eq!(a.points, b.points);
        assert_eq!(a.normals, b.normals);
    }

    #[test]
    fn parameters_out_of_range_are_refused_by_name() {
        for (p, name) in [
            (
                TsdfParams {
                    truncation_mm: 0.5,
                    ..Default::default()
                },
                "truncation-mm",
            ),
            (
                TsdfParams {
                    truncation_mm: f64::NAN,
                    ..Default::default()
                },
                "truncation-mm",
            ),
            (
                TsdfParams {
                    voxel_mm: 0.0,
                    ..Default::default()
                },
                "voxel-mm",
            ),
            (
                TsdfParams {
                    min_observations: 0,
                    ..Default::default()
                },
                "min-observations",
            ),
        ] {
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
        }
        TsdfParams::default().validate().unwrap();
    }
}
