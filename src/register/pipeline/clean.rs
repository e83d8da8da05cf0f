//! The intra-operative cloud made ready for registration: the table plane off, the largest
//! cluster kept, then the head inside a RANSAC sphere (`002`), at the coarse and the fine leaf
//! sizes.
//!
//! The table of a fused capture is a slab, not a plane: each view's pose error puts its part of
//! the table a little higher or tilted (0.7 mm and 0.15° of robot noise make it ±4 mm thick at
//! 600 mm), so the slab removed is as thick as the table measures, and a flat cluster left of it
//! is never taken for the head.

use rayon::prelude::*;

use super::{with_normals, PipelineParams};
use crate::cloud::cluster::euclidean_clusters;
use crate::cloud::downsample::leaf_centroids;
use crate::cloud::ransac::{inside_sphere, ransac, Plane, RansacParams, Sphere};
use crate::cloud::PointCloud;
use crate::geometry::Point3;
use crate::{Error, Result};

/// The head as cleaned for registration.
pub(super) struct Head {
    /// Leaf size `global.voxel_mm`, with outward normals.
    pub(super) coarse: PointCloud,
    /// Leaf size `fine_voxel_mm`, colours kept.
    pub(super) fine: PointCloud,
    /// The stereo's painted pixels of the mark's colour near the head (not in `coarse` or
    /// `fine`: they are colour, not surface).
    pub(super) ink: Option<PointCloud>,
    /// A point inside the head (centre of the fitted sphere).
    pub(super) inside: Point3,
    pub(super) table_removed: usize,
}

/// How far above the table's plane the highest point of a head lies, at least (mm): a head
/// is 120–200 mm across, and half of that at the least stands above what it rests on.
const MIN_HEAD_HEIGHT_MM: f64 = 40.0;

/// How thick the table lies in the cloud: three robust sd of the leaves within four thresholds
/// of its plane, never less than the threshold nor more than that window.
fn table_band_mm(points: &[Point3], table: &Plane, threshold_mm: f64) -> f64 {
    let window = 4.0 * threshold_mm;
    let d: Vec<f64> = points
        .par_iter()
        .map(|q| table.signed_distance(q))
        .filter(|d| d.abs() <= window)
        .collect();
    (3.0 * crate::register::anatomy::robust_sd(&d)).clamp(threshold_mm, window)
}

/// Table plane off, largest cluster, then the `002` sphere: points within a multiple of the
/// radius of a RANSAC sphere fitted to the cluster.
pub(super) fn clean(input: &PointCloud, p: &PipelineParams) -> Result<Head> {
    // the stereo's painted pixels are colour for the mark, not surface
    let painted = crate::reconstruct::mvs::painted_mask(input);
    let surface = crate::reconstruct::mvs::surface_of(input);
    let cloud: &PointCloud = &surface;
    // one pass over the input per leaf size: the plane is found on the coarse leaves, and the
    // leaves of both sizes are judged by it (a leaf whose centroid lies on the table goes)
    let mut coarse_all = leaf_centroids(cloud, p.global.voxel_mm)?;
    let mut table = None;
    if let Ok(plane) = ransac::<Plane>(
        &coarse_all.points,
        &RansacParams {
            threshold_mm: p.table_threshold_mm,
            iterations: 500,
            seed: p.seed,
        },
    ) {
        if plane.inliers.len() as f64 >= p.table_min_share * coarse_all.len() as f64 {
            table = Some(plane.model);
        }
    }
    let band = table.as_ref().map_or(p.table_threshold_mm, |t| {
        table_band_mm(&coarse_all.points, t, p.table_threshold_mm)
    });
    if band > p.table_threshold_mm {
        tracing::info!(
            "the table lies {band:.1} mm either side of its plane (more than the {} mm threshold): the views' poses disagree; removing that slab",
            p.table_threshold_mm
        );
    }
    let off_table = |c: &PointCloud| -> Vec<bool> {
        c.points
            .par_iter()
            .map(|q| {
                table
                    .as_ref()
                    .is_none_or(|t| t.signed_distance(q).abs() > band)
            })
            .collect()
    };
    let mut table_removed = 0;
    if let Some(t) = &table {
        // reported in input points, as the user counts them
        table_removed = cloud
            .points
            .par_iter()
            .filter(|q| t.signed_distance(q).abs() <= band)
            .count();
        coarse_all = coarse_all.filter(&off_table(&coarse_all));
    }
    if coarse_all.is_empty() {
        return Err(Error::invalid(
            "intra-operative cloud",
            format!(
                "all of its {} points lie on the table plane: no head in view",
                cloud.len()
            ),
        ));
    }
    let clusters = euclidean_clusters(
        &coarse_all.points,
        p.cluster_tolerance_mm.max(1.5 * p.global.voxel_mm),
        10,
        usize::MAX,
    )?;
    // a head stands far off the table in every position; a cluster that does not is what is
    // left of the table
    let standing = |c: &&Vec<usize>| {
        table.as_ref().is_none_or(|t| {
            let h = c
                .iter()
                .map(|&i| t.signed_distance(&coarse_all.points[i]).abs())
                .fold(0.0, f64::max);
            h > MIN_HEAD_HEIGHT_MM
        })
    };
    let Some(largest) = clusters.iter().find(standing) else {
        return Err(Error::invalid(
            "intra-operative cloud",
            if clusters.is_empty() {
                "nothing left after removing the table: no head in view".to_string()
            } else {
                format!(
                    "none of the {} clusters left after removing the table stands {MIN_HEAD_HEIGHT_MM} mm above it: no head in view",
                    clusters.len()
                )
            },
        ));
    };
    let mut coarse = coarse_all.select(largest);
    let sphere = ransac::<Sphere>(
        &coarse.points,
        &RansacParams {
            threshold_mm: 2.0 * p.global.voxel_mm,
            iterations: 300,
            seed: p.seed,
        },
    );
    let inside = match sphere {
        Ok(s) if (40.0..200.0).contains(&s.model.radius_mm) => {
            let keep = inside_sphere(&coarse.points, &s.model, p.head_sphere_factor);
            coarse = coarse.select(&keep);
            s.model.center
        }
        _ => {
            tracing::warn!("no head-sized sphere fits the largest cluster; keeping it whole");
            crate::geometry::pca::mean_and_covariance(&coarse.points).0
        }
    };
    coarse.require_points("head (after table and clutter removal)", 50)?;
    let coarse = with_normals(coarse)?;
    // the fine cloud: leaves of the head's neighbourhood at the fine leaf size, off the table
    let fine_all = leaf_centroids(cloud, p.fine_voxel_mm)?;
    let tree = crate::cloud::KdTree::new(&coarse.points)?;
    let near = 2.0 * p.global.voxel_mm;
    // what lies near the head's coarse surface, off the table
    let near_head = |c: &PointCloud| -> PointCloud {
        let keep: Vec<bool> = c
            .points
            .par_iter()
            .zip(off_table(c))
            .map(|(q, off)| off && tree.nearest_within(q, near).is_some())
            .collect();
        c.filter(&keep)
    };
    Ok(Head {
        coarse,
        fine: near_head(&fine_all),
        // the painted pixels there
        ink: painted.map(|m| near_head(&input.filter(&m))),
        inside,
        table_removed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 600 mm table whose fused views disagree (1.8 mm sd across it, a 0.5 mm grid: more
    /// table than head) under a 90 mm hemisphere resting on it.
    fn slab_and_head(table_sd_mm: f64) -> (PointCloud, Point3) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut pts = Vec::new();
        for i in 0..600 {
            for j in 0..600 {
                let (x, y) = (i as f64 - 300.0, j as f64 - 300.0);
                if x.hypot(y) < 95.0 {
                    continue;
                }
                let z: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
                pts.push(Point3::new(x, y, table_sd_mm * z));
            }
        }
        let centre = Point3::new(0.0, 0.0, 10.0);
        for k in 0..60_000 {
            let u = rng.random::<f64>();
            let a = k as f64 * 2.399_963;
            let r = (1.0 - u * u).sqrt();
            pts.push(centre + crate::geometry::Vector3::new(r * a.cos(), r * a.sin(), u) * 90.0);
        }
        (PointCloud::from_points(pts), centre)
    }

    #[test]
    fn a_thick_fused_table_is_removed_as_the_slab_it_is_and_the_head_kept() {
        let p = PipelineParams::default();
        for sd in [0.2, 1.8] {
            let (cloud, centre) = slab_and_head(sd);
            let head = clean(&cloud, &p).expect("a head on the table");
            // the sphere fitted (not the fallback centroid of a table remnant), near the truth
            assert!(
                (head.inside - centre).norm() < 5.0,
                "sd {sd}: {:?}",
                head.inside
            );
            let low = head.coarse.points.iter().filter(|q| q.z < 3.0).count();
            assert!(
                low * 50 < head.coarse.len(),
                "sd {sd}: {low} of {} head points lie in the table",
                head.coarse.len()
            );
        }
    }

    #[test]
    fn painted_pixels_are_colour_for_the_mark_not_surface() {
        let p = PipelineParams::default();
        let (cloud, centre) = slab_and_head(0.2);
        let plain = clean(&cloud, &p).unwrap();
        assert!(plain.ink.is_none());
        // 300 violet pixels painted on the head's top, 50 in the air above it
        let mut painted = cloud.clone();
        let n = painted.len();
        for k in 0..350 {
            let a = k as f64 * 0.1;
            let r = if k < 300 { 90.0 } else { 150.0 };
            painted.points.push(
                centre
                    + crate::geometry::Vector3::new(0.2 * a.cos(), 0.2 * a.sin(), 1.0).normalize()
                        * r,
            );
        }
        painted.colors = Some(
            vec![[200, 180, 160]; n]
                .into_iter()
                .chain(vec![[110, 40, 160]; 350])
                .collect(),
        );
        painted.scalars.push((
            crate::reconstruct::mvs::PAINTED.into(),
            (0..n + 350).map(|i| (i >= n) as u8 as f64).collect(),
        ));
        let head = clean(&painted, &p).unwrap();
        // the surface is the same as without them; the ones on the head are the ink
        assert_eq!(head.coarse.points, plain.coarse.points);
        assert_eq!(head.fine.points, plain.fine.points);
        assert_eq!(head.ink.as_ref().map(PointCloud::len), Some(300));
    }

    #[test]
    fn a_cloud_of_table_alone_is_refused_by_name() {
        let (cloud, _) = slab_and_head(1.8);
        let table: Vec<Point3> = cloud.points.into_iter().filter(|q| q.z < 9.0).collect();
        let e = clean(&PointCloud::from_points(table), &PipelineParams::default())
            .err()
            .expect("no head")
            .to_string();
        assert!(e.contains("no head in view"), "{e}");
    }
}
