//! RGB-D fusion: back-project every depth pixel with the intrinsics, move it into the base frame
//! with `T_base_cam = T_base_flange · T_flange_cam`, reject flying pixels at depth
//! discontinuities, and fuse by leaf-centroid averaging of points, colours and normals. Normals
//! come from each depth image (cross product of central differences, facing the camera), so
//! the fused cloud needs no neighbour search: fusion stays linear in the number of pixels.

use rayon::prelude::*;

use crate::capture::Capture;
use crate::cloud::downsample::{leaf_centroids_counted, LeafGrid};
use crate::cloud::PointCloud;
use crate::geometry::pose::{Base, Cam};
use crate::geometry::{Point3, Pose, Vector3};

use crate::{Error, Result};

/// A back-projected pixel: base-frame point, colour, normal, and the leaves its footprint
/// covers (see [`footprint_weight`]).
type Sample = (Point3, [u8; 3], Vector3, f64);

/// How many leaves of side `voxel_mm` the footprint of a pixel at depth `z_mm` covers (at least
/// one): `(z / f / voxel)²`. A leaf's support is the sum of its samples' weights, so one pixel
/// far away, whose footprint spans several leaves, backs its leaf as well as several near
/// pixels do theirs: the minimum support follows the pixel footprint, not a fixed count, and
/// far depth (1–3 m, where a pixel is 2–6 mm wide) is not thinned to what two views share.
pub fn footprint_weight(z_mm: f64, f_px: f64, voxel_mm: f64) -> f64 {
    let side = z_mm / f_px / voxel_mm;
    (side * side).max(1.0)
}

/// The support test of a leaf of `count` samples whose weights average `mean_weight`, written
/// once so the held and the streamed fusion keep the same leaves bit for bit.
fn supported(mean_weight: f64, count: usize, min_support: usize) -> bool {
    mean_weight * count as f64 >= min_support as f64
}

/// Fusion parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FusionParams {
    /// Leaf size of the fused cloud (mm).
    pub voxel_mm: f64,
    /// Depths outside this range are ignored (mm).
    pub min_depth_mm: f64,
    pub max_depth_mm: f64,
    /// A pixel farther than `edge_abs_mm + edge_rel · z` from the median of its 3×3 neighbourhood
    /// is a flying pixel or a depth edge and is dropped.
    pub edge_abs_mm: f64,
    pub edge_rel: f64,
    /// Support a leaf needs to be kept: pixels behind it, each weighted by the leaves its
    /// footprint covers ([`footprint_weight`]), so near the camera two pixels, far from it one.
    pub min_support: usize,
}

impl Default for FusionParams {
    fn default() -> Self {
        FusionParams {
            voxel_mm: 1.0,
            min_depth_mm: 100.0,
            max_depth_mm: 1500.0,
            edge_abs_mm: 1.5,
            edge_rel: 0.005,
            min_support: 2,
        }
    }
}

impl FusionParams {
    /// Every parameter finite and in its range; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        let finite = |name: &'static str, v: f64, lo: f64, hi: f64, why: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, why.to_string()))
            }
        };
        finite(
            "voxel-mm",
            self.voxel_mm,
            1e-3,
            1e3,
            "must be between 0.001 and 1000 mm",
        )?;
        finite(
            "min-depth-mm",
            self.min_depth_mm,
            0.0,
            1e6,
            "must be between 0 and 10⁶ mm",
        )?;
        finite(
            "max-depth-mm",
            self.max_depth_mm,
            0.0,
            1e6,
            "must be between 0 and 10⁶ mm",
        )?;
        if self.max_depth_mm <= self.min_depth_mm {
            return Err(Error::param(
                "max-depth-mm",
                self.max_depth_mm,
                format!("must be above the minimum depth {} mm", self.min_depth_mm),
            ));
        }
        finite(
            "edge-abs-mm",
            self.edge_abs_mm,
            0.0,
            1e4,
            "must be between 0 and 10⁴ mm",
        )?;
        finite(
            "edge-rel",
            self.edge_rel,
            0.0,
            1.0,
            "must be between 0 and 1",
        )?;
        crate::limits::check_count(
            "min-support",
            self.min_support,
            1,
            crate::limits::MAX_NEIGHBOURS,
        )
    }
}

/// Fuses every frame of an RGB-D capture into one cloud in the base frame (mm), with colours
/// and normals. Errors when the capture has no depth or no hand-eye calibration.
pub fn fuse_rgbd(capture: &Capture, p: &FusionParams) -> Result<PointCloud> {
    fuse_rgbd_parts(capture, p, &[]).map(|(whole, _)| whole)
}

/// [`fuse_rgbd`], and the capture's two halves ([`Capture::halves`]) fused apart from the same
/// pass over the images (none for a capture too short to split).
pub fn fuse_rgbd_halves(
    capture: &Capture,
    p: &FusionParams,
) -> Result<(PointCloud, Vec<PointCloud>)> {
    let parts = capture.halves();
    fuse_rgbd_parts(capture, p, parts.as_ref().map_or(&[][..], |h| &h[..]))
}

/// [`fuse_rgbd`], and also each of `parts` (ranges of frames, capture order) fused on its own,
/// from one pass over the images. A capture whose samples would not fit under
/// [`crate::limits::MEMORY_BYTES`] is fused by [`fuse_rgbd_streamed`] instead (same result).
pub fn fuse_rgbd_parts(
    capture: &Capture,
    p: &FusionParams,
    parts: &[std::ops::Range<usize>],
) -> Result<(PointCloud, Vec<PointCloud>)> {
    require_rgbd(capture)?;
    p.validate()?;
    let k = &capture.manifest.intrinsics;
    let pixels = capture.manifest.frames.len() as u64 * k.width as u64 * k.height as u64;
    if crate::limits::check_memory("fusion", pixels, SAMPLE_BYTES).is_err() {
        tracing::info!(
            "{} frames of {}×{}: fused in two streamed passes",
            capture.manifest.frames.len(),
            k.width,
            k.height
        );
        return fuse_rgbd_streamed(capture, p, parts);
    }
    let frames = frame_samples(capture, p)?;
    let whole = fuse_samples(frames.iter(), p, capture)?;
    let each = parts
        .iter()
        .map(|r| match frames.get(r.clone()) {
            Some(f) if !f.is_empty() => fuse_samples(f.iter(), p, capture),
            _ => Err(Error::invalid(
                capture.dir.display().to_string(),
                format!("frames {r:?} of a capture of {}", frames.len()),
            )),
        })
        .collect::<Result<_>>()?;
    Ok((whole, each))
}

/// Bytes a sample costs while every frame is held until the leaves are averaged.
const SAMPLE_BYTES: u64 = (std::mem::size_of::<Sample>() + 16) as u64;

fn require_rgbd(capture: &Capture) -> Result<()> {
    if capture.manifest.is_rgbd() {
        Ok(())
    } else {
        Err(Error::invalid(
            capture.dir.display().to_string(),
            "not an RGB-D capture: some frames have no depth",
        ))
    }
}

/// The fusion of [`fuse_rgbd_parts`] for a capture too large to hold: a first pass over the
/// images finds each part's bounds (the leaf grid is anchored at them, as when held), a second
/// folds batches of frames into per-leaf sums in frame order. Memory grows with the leaves, not
/// the pixels, and the clouds are the held fusion's bit for bit (the same sums in the same
/// order); it reads every image twice.
pub fn fuse_rgbd_streamed(
    capture: &Capture,
    p: &FusionParams,
    parts: &[std::ops::Range<usize>],
) -> Result<(PointCloud, Vec<PointCloud>)> {
    require_rgbd(capture)?;
    p.validate()?;
    let n = capture.manifest.frames.len();
    let table = capture.manifest.intrinsics.undistortion_table();
    let groups: Vec<std::ops::Range<usize>> =
        std::iter::once(0..n).chain(parts.iter().cloned()).collect();
    for r in &groups {
        if r.is_empty() || r.end > n {
            return Err(Error::invalid(
                capture.dir.display().to_string(),
                format!("frames {r:?} of a capture of {n}"),
            ));
        }
    }
    // pass 1: each frame's bounds
    let frame_bounds: Vec<Option<(Point3, Point3)>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let s = frame_sample(capture, p, &table, i)?;
            Ok(s.iter()
                .fold(None, |b: Option<(Point3, Point3)>, &(q, _, _, _)| {
                    Some(b.map_or((q, q), |(lo, hi)| (lo.inf(&q), hi.sup(&q))))
                }))
        })
        .collect::<Result<_>>()?;
    let mut leaves: Vec<Leaves> = groups
        .iter()
        .map(|r| {
            let b = frame_bounds[r.clone()]
                .iter()
                .flatten()
                .fold(None, |acc, &(lo, hi)| {
                    Some(match acc {
                        None => (lo, hi),
                        Some((a, b)) => (lo.inf(&a), hi.sup(&b)),
                    })
                });
            Leaves::new(b, p.voxel_mm)
        })
        .collect::<Result<_>>()?;
    // pass 2: batches of frames back-projected in parallel, summed in frame order
    let batch = 2 * rayon::current_num_threads().max(1);
    for start in (0..n).step_by(batch) {
        let samples: Vec<Vec<Sample>> = (start..(start + batch).min(n))
            .into_par_iter()
            .map(|i| frame_sample(capture, p, &table, i))
            .collect::<Result<_>>()?;
        for (k, s) in samples.iter().enumerate() {
            for (r, l) in groups.iter().zip(leaves.iter_mut()) {
                if r.contains(&(start + k)) {
                    l.add(s);
                }
            }
        }
    }
    let mut clouds = leaves
        .into_iter()
        .map(|l| l.finish(p.min_support, capture))
        .collect::<Result<Vec<_>>>()?;
    let whole = clouds.remove(0);
    Ok((whole, clouds))
}

/// Running sums of one leaf.
#[derive(Clone, Copy)]
struct Leaf {
    point: Vector3,
    normal: Vector3,
    first_normal: Vector3,
    colour: [u32; 3],
    weight: f64,
    count: u32,
}

/// The leaves of a streamed fusion, keyed as `leaf_centroids_counted` keys them.
struct Leaves {
    grid: LeafGrid,
    sums: std::collections::HashMap<u64, Leaf>,
    samples: usize,
}

impl Leaves {
    fn new(bounds: Option<(Point3, Point3)>, leaf_mm: f64) -> Result<Self> {
        let (lo, hi) = bounds.unwrap_or((Point3::origin(), Point3::origin()));
        Ok(Leaves {
            grid: LeafGrid::new(lo, hi, leaf_mm)?,
            sums: Default::default(),
            samples: 0,
        })
    }

    fn add(&mut self, samples: &[Sample]) {
        for &(q, c, v, w) in samples {
            let l = self.sums.entry(self.grid.key(&q)).or_insert(Leaf {
                point: Vector3::zeros(),
                normal: Vector3::zeros(),
                first_normal: v,
                colour: [0; 3],
                weight: -0.0,
                count: 0,
            });
            l.point += q.coords;
            l.normal += v;
            l.weight += w;
            for (s, c) in l.colour.iter_mut().zip(c) {
                *s += c as u32;
            }
            l.count += 1;
        }
        self.samples += samples.len();
    }

    /// The leaves backed by at least `min_support` pixels, in key order.
    fn finish(self, min_support: usize, capture: &Capture) -> Result<PointCloud> {
        if self.samples < 3 {
            return Err(Error::invalid(
                capture.dir.display().to_string(),
                "no valid depth pixels in any frame",
            ));
        }
        let mut leaves: Vec<(u64, Leaf)> = self
            .sums
            .into_iter()
            .filter(|(_, l)| supported(l.weight / l.count as f64, l.count as usize, min_support))
            .collect();
        leaves.sort_unstable_by_key(|(k, _)| *k);
        Ok(PointCloud {
            points: leaves
                .iter()
                .map(|(_, l)| Point3::from(l.point / l.count as f64))
                .collect(),
            normals: Some(
                leaves
                    .iter()
                    .map(|(_, l)| l.normal.try_normalize(1e-12).unwrap_or(l.first_normal))
                    .collect(),
            ),
            colors: Some(
                leaves
                    .iter()
                    .map(|(_, l)| l.colour.map(|v| ((v + l.count / 2) / l.count) as u8))
                    .collect(),
            ),
            ..Default::default()
        })
    }
}

/// Every frame back-projected: validated base-frame samples with colour and normal.
fn frame_samples(capture: &Capture, p: &FusionParams) -> Result<Vec<Vec<Sample>>> {
    let table = capture.manifest.intrinsics.undistortion_table();
    (0..capture.manifest.frames.len())
        .into_par_iter()
        .map(|i| frame_sample(capture, p, &table, i))
        .collect()
}

/// One RGB-D frame as fusion reads it.
pub(crate) struct DepthFrame {
    pub width: u32,
    pub height: u32,
    /// Depth along the optical axis (mm) of each pixel, row-major; 0 where the camera measured
    /// nothing, or the depth is outside the range, or the pixel is a flying pixel or a depth
    /// edge ([`FusionParams::edge_abs_mm`]).
    pub z: Vec<f64>,
    pub rgb: Option<image::RgbImage>,
    pub base_from_cam: Pose<Base, Cam>,
}

impl DepthFrame {
    /// Colour of pixel `(x, y)`; mid grey for a frame without colour.
    pub fn colour(&self, x: u32, y: u32) -> [u8; 3] {
        self.rgb
            .as_ref()
            .map_or([200, 200, 200], |im| im.get_pixel(x, y).0)
    }
}

/// Frame `i` of `capture` read and its depth validated with `p`'s range and edge test. Errors
/// name the frame and the file: a missing or unreadable image, a depth image of another size
/// than the camera's.
pub(crate) fn load_frame(capture: &Capture, p: &FusionParams, i: usize) -> Result<DepthFrame> {
    let f = &capture.manifest.frames[i];
    let base_from_cam = capture.base_from_cam(i)?;
    let depth_of = |what: &str| {
        Error::invalid(
            format!("frame {i}"),
            format!("has no {what}; RGB-D fusion needs it"),
        )
    };
    let dpath = capture
        .dir
        .join(f.depth.as_ref().ok_or_else(|| depth_of("depth image"))?);
    let depth = image::open(&dpath)
        .map_err(|e| {
            Error::invalid(
                format!("frame {i} depth"),
                format!("{}: {e}", dpath.display()),
            )
        })?
        .into_luma16();
    let k = &capture.manifest.intrinsics;
    let (w, h) = depth.dimensions();
    if (w, h) != (k.width, k.height) {
        return Err(Error::invalid(
            dpath.display().to_string(),
            format!("is {w}×{h}, the camera {}×{}", k.width, k.height),
        ));
    }
    let rgb = match &f.rgb {
        Some(r) => {
            let rp = capture.dir.join(r);
            let im = image::open(&rp)
                .map_err(|e| {
                    Error::invalid(format!("frame {i} rgb"), format!("{}: {e}", rp.display()))
                })?
                .into_rgb8();
            if im.dimensions() != (w, h) {
                return Err(Error::invalid(
                    rp.display().to_string(),
                    format!("is {}×{}, its depth {w}×{h}", im.width(), im.height()),
                ));
            }
            Some(im)
        }
        None => None,
    };
    let unit = f.depth_unit_mm.ok_or_else(|| depth_of("depth_unit_mm"))?;
    let z_at = |x: u32, y: u32| depth.get_pixel(x, y).0[0] as f64 * unit;
    let mut z = vec![0.0; (w * h) as usize];
    let mut neigh = Vec::with_capacity(9);
    for y in 0..h {
        for x in 0..w {
            let d = z_at(x, y);
            // 0 is "no measurement", whatever the range
            if !(d > 0.0 && d >= p.min_depth_mm && d <= p.max_depth_mm) {
                continue;
            }
            neigh.clear();
            for yy in y.saturating_sub(1)..(y + 2).min(h) {
                for xx in x.saturating_sub(1)..(x + 2).min(w) {
                    let zz = z_at(xx, yy);
                    if zz > 0.0 {
                        neigh.push(zz);
                    }
                }
            }
            if neigh.len() < 5 {
                continue;
            }
            let mid = neigh.len() / 2;
            neigh.select_nth_unstable_by(mid, f64::total_cmp);
            if (d - neigh[mid]).abs() <= p.edge_abs_mm + p.edge_rel * d {
                z[(y * w + x) as usize] = d;
            }
        }
    }
    Ok(DepthFrame {
        width: w,
        height: h,
        z,
        rgb,
        base_from_cam,
    })
}

/// Frame `i` back-projected (see [`frame_samples`]); `table` is the intrinsics' undistortion.
fn frame_sample(
    capture: &Capture,
    p: &FusionParams,
    table: &[(f64, f64)],
    i: usize,
) -> Result<Vec<Sample>> {
    let frame = load_frame(capture, p, i)?;
    let (w, h) = (frame.width, frame.height);
    let k = &capture.manifest.intrinsics;
    let f_px = (k.fx * k.fy).sqrt();
    // validated camera-frame points
    let pts: Vec<Option<Point3>> = frame
        .z
        .iter()
        .zip(table)
        .map(|(&z, &(xn, yn))| (z > 0.0).then(|| Point3::new(xn * z, yn * z, z)))
        .collect();
    // normals from the image neighbours two pixels away (central differences), facing the
    // camera; pixels without a full stencil get none and are skipped
    let at = |x: i64, y: i64| -> Option<Point3> {
        (x >= 0 && y >= 0 && x < w as i64 && y < h as i64)
            .then(|| pts[(y as u32 * w + x as u32) as usize])
            .flatten()
    };
    let mut out = Vec::new();
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let Some(pc) = at(x, y) else { continue };
            let (Some(l), Some(r), Some(u), Some(d)) =
                (at(x - 2, y), at(x + 2, y), at(x, y - 2), at(x, y + 2))
            else {
                continue;
            };
            let Some(mut n) = (r - l).cross(&(d - u)).try_normalize(1e-12) else {
                continue;
            };
            if n.dot(&pc.coords) > 0.0 {
                n = -n;
            }
            out.push((
                frame.base_from_cam.transform_point(&pc),
                frame.colour(x as u32, y as u32),
                frame.base_from_cam.transform_vector(&n),
                footprint_weight(pc.z, f_px, p.voxel_mm),
            ));
        }
    }
    Ok(out)
}

/// Leaf averaging of the samples of `frames` (see [`fuse_rgbd`]).
fn fuse_samples<'a>(
    frames: impl Iterator<Item = &'a Vec<Sample>>,
    p: &FusionParams,
    capture: &Capture,
) -> Result<PointCloud> {
    let (mut points, mut colors, mut normals, mut weights) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for frame in frames {
        for &(pt, c, v, w) in frame {
            points.push(pt);
            colors.push(c);
            normals.push(v);
            weights.push(w);
        }
    }
    let cloud = PointCloud {
        points,
        normals: Some(normals),
        colors: Some(colors),
        scalars: vec![("support".into(), weights)],
        ..Default::default()
    };
    if cloud.len() < 3 {
        return Err(Error::invalid(
            capture.dir.display().to_string(),
            "no valid depth pixels in any frame",
        ));
    }
    tracing::debug!("back-projected {} points", cloud.len());
    // leaf averaging of points, colours and image normals; a leaf with less support than
    // `min_support` is a straggler (a flying pixel that passed the edge test, or a grazing
    // view) and is dropped
    let (mut fused, count) = leaf_centroids_counted(&cloud, p.voxel_mm)?;
    let (_, mean_weight) = fused.scalars.remove(0);
    let keep: Vec<bool> = mean_weight
        .iter()
        .zip(&count)
        .map(|(&w, &n)| supported(w, n, p.min_support))
        .collect();
    Ok(fused.filter(&keep))
}
