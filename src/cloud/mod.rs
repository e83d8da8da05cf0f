//! The point cloud and the cleaning stage (DESIGN §6): nearest neighbours, leaf-centroid
//! downsampling, outlier removal, normals, moving-least-squares smoothing, RANSAC plane/sphere,
//! clusters, crops, statistics.

pub mod cluster;
pub mod crop;
pub mod downsample;
pub mod info;
pub mod kdtree;
pub mod mls;
pub mod normals;
pub mod outliers;
pub mod ransac;

use crate::geometry::{Iso3, Point3, Vector3};
use crate::{Error, Result};

pub use kdtree::KdTree;

/// A point cloud in millimetres with optional per-point attributes.
///
/// Every attribute present has exactly one entry per point ([`PointCloud::validate`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Positions (mm).
    pub points: Vec<Point3>,
    /// Unit normals.
    pub normals: Option<Vec<Vector3>>,
    /// RGB colours.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Integer labels (e.g. 0 head, 1 table, 2 outlier in simulated cases).
    pub labels: Option<Vec<i32>>,
    /// Further named scalar properties (e.g. `confidence`), kept through I/O.
    pub scalars: Vec<(String, Vec<f64>)>,
}

impl PointCloud {
    /// A cloud of bare positions.
    pub fn from_points(points: Vec<Point3>) -> Self {
        PointCloud {
            points,
            ..Default::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks attribute lengths and finiteness; `what` names the cloud in errors.
    /// Empty clouds pass: use [`PointCloud::require_points`] where points are needed.
    pub fn validate(&self, what: &str) -> Result<()> {
        let n = self.len();
        let check = |name: &str, len: Option<usize>| match len {
            Some(l) if l != n => Err(Error::invalid(what, format!("{l} {name} for {n} points"))),
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("colours", self.colors.as_ref().map(Vec::len))?;
        check("labels", self.labels.as_ref().map(Vec::len))?;
        for (name, v) in &self.scalars {
            check(name, Some(v.len()))?;
        }
        check_points(&self.points, what, 0)?;
        if let Some(ns) = &self.normals {
            if let Some(i) = ns.iter().position(|v| !is_finite(v)) {
                return Err(Error::invalid(what, format!("normal {i} is not finite")));
            }
        }
        Ok(())
    }

    /// Validates and requires at least `min` points.
    pub fn require_points(&self, what: &str, min: usize) -> Result<()> {
        self.validate(what)?;
        check_points(&self.points, what, min)
    }

    /// The normals, or an error saying `purpose` needs them.
    pub fn require_normals(&self, what: &str, purpose: &str) -> Result<&[Vector3]> {
        self.normals
            .as_deref()
            .ok_or_else(|| Error::invalid(what, format!("{purpose} needs normals")))
    }

    /// The sub-cloud at `indices`, attributes carried along.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Clone>(v: &[T], idx: &[usize]) -> Vec<T> {
            idx.iter().map(|&i| v[i].clone()).collect()
        }
        PointCloud {
            points: pick(&self.points, indices),
            normals: self.normals.as_ref().map(|v| pick(v, indices)),
            colors: self.colors.as_ref().map(|v| pick(v, indices)),
            labels: self.labels.as_ref().map(|v| pick(v, indices)),
            scalars: self
                .scalars
                .iter()
                .map(|(k, v)| (k.clone(), pick(v, indices)))
                .collect(),
        }
    }

    /// The points where `keep` is true.
    pub fn filter(&self, keep: &[bool]) -> PointCloud {
        let idx: Vec<usize> = keep
            .iter()
            .enumerate()
            .filter_map(|(i, &k)| k.then_some(i))
            .collect();
        self.select(&idx)
    }

    /// Applies a rigid transform to positions and normals (`p' = T p`).
    pub fn transformed(&self, t: &Iso3) -> PointCloud {
        let mut out = self.clone();
        out.points.iter_mut().for_each(|p| *p = t * *p);
        if let Some(ns) = &mut out.normals {
            ns.iter_mut().for_each(|n| *n = t * *n);
        }
        out
    }

    /// Multiplies positions by `factor` (unit conversion).
    pub fn scale(&mut self, factor: f64) {
        self.points.iter_mut().for_each(|p| p.coords *= factor);
    }

    /// Axis-aligned bounds `(min, max)`; `None` when empty.
    pub fn bounds(&self) -> Option<(Point3, Point3)> {
        bounds(&self.points)
    }

    /// A named scalar property.
    pub fn scalar(&self, name: &str) -> Option<&[f64]> {
        self.scalars
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_slice())
    }
}

/// Checks `points` has at least `min` entries, all finite; `what` names the set in errors.
pub fn check_points(points: &[Point3], what: &str, min: usize) -> Result<()> {
    if points.len() < min {
        return Err(Error::invalid(
            what,
            format!("needs at least {min} points, has {}", points.len()),
        ));
    }
    if let Some(i) = points.iter().position(|p| !is_finite(&p.coords)) {
        return Err(Error::invalid(
            what,
            format!(
                "point {i} has a non-finite coordinate {:?}",
                points[i].coords.as_slice()
            ),
        ));
    }
    Ok(())
}

/// Indices of `points` in Morton (z-curve) order over a grid of 64 cells per axis of the
/// bounds: consecutive points are close in space, so batches of nearest-neighbour queries in
/// this order reuse the same tree nodes from cache. Stable for equal keys (deterministic).
pub fn spatial_order(points: &[Point3]) -> Vec<usize> {
    let Some((lo, hi)) = bounds(points) else {
        return Vec::new();
    };
    let ext = (hi - lo).max().max(1e-9);
    let scale = 1023.0 / ext;
    // interleave 10 bits of each axis: bit b of x, y, z goes to bits 3b, 3b+1, 3b+2
    let spread = |v: f64| {
        let x = v.clamp(0.0, 1023.0) as u64;
        (0..10).fold(0u64, |acc, b| acc | (((x >> b) & 1) << (3 * b)))
    };
    let mut keyed: Vec<(u64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let c = (p - lo) * scale;
            (spread(c.x) | (spread(c.y) << 1) | (spread(c.z) << 2), i)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// [`bounds`], or an error naming `what` when there are no points.
pub fn require_bounds(points: &[Point3], what: &str) -> Result<(Point3, Point3)> {
    bounds(points).ok_or_else(|| Error::invalid(what.to_string(), "has no points"))
}

/// Axis-aligned bounds of points; `None` when empty.
pub fn bounds(points: &[Point3]) -> Option<(Point3, Point3)> {
    let first = *points.first()?;
    Some(
        points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
    )
}

fn is_finite(v: &Vector3) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_fault() {
        let mut c = PointCloud::from_points(vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, f64::NAN, 0.0),
        ]);
        let e = c.validate("source").unwrap_err().to_string();
        assert!(e.contains("source") && e.contains("point 1"), "{e}");
        c.points[1].y = 0.0;
        c.normals = Some(vec![Vector3::z()]);
        assert!(c
            .validate("source")
            .unwrap_err()
            .to_string()
            .contains("1 normals for 2 points"));
        assert!(PointCloud::default().require_points("target", 1).is_err());
    }

    #[test]
    fn select_keeps_attributes_aligned() {
        let c = PointCloud {
            points: (0..4).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect(),
            labels: Some(vec![0, 1, 2, 3]),
            scalars: vec![("confidence".into(), vec![0.1, 0.2, 0.3, 0.4])],
            ..Default::default()
        };
        let s = c.filter(&[false, true, false, true]);
        assert_eq!(s.labels, Some(vec![1, 3]));
        assert_eq!(s.scalar("confidence").unwrap(), &[0.2, 0.4]);
        assert_eq!(s.points[1].x, 3.0);
    }
}
