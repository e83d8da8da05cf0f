//! Coarse pose hypotheses without an initial guess, by aligning frames found in both clouds:
//! principal axes of the mark strip and the template region (seed `002`), of the whole clouds
//! (`000`), or bounding-box landmarks (`001`). PCA fixes axes only up to sign; every proper
//! sign choice (or those the anatomical prior leaves) is returned, to be scored by the caller.

use serde::{Deserialize, Serialize};

use crate::geometry::pca::pca;
use crate::geometry::{point_pair_registration, Iso3, Point3, Vector3};
use crate::Result;

/// How the coarse pose is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CoarseMethod {
    /// The drawn mark when one is found, the mark-free global search otherwise.
    Auto,
    /// Mark strip to template region (`002`).
    Mark,
    /// Principal axes of the whole clouds (`000`).
    Pca,
    /// Bounding-box landmarks (`001`).
    Bbox,
    /// Gauss and mean curvature matching with a shrinking radius (`000`), no mark.
    Curvature,
    /// FPFH features + RANSAC, no mark.
    Global,
}

impl crate::choice::Choice for CoarseMethod {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (
            CoarseMethod::Auto,
            "auto",
            "The drawn mark when one is found, the mark-free global search otherwise",
        ),
        (
            CoarseMethod::Mark,
            "mark",
            "Mark strip to template region (002)",
        ),
        (
            CoarseMethod::Pca,
            "pca",
            "Principal axes of the whole clouds (000)",
        ),
        (CoarseMethod::Bbox, "bbox", "Bounding-box landmarks (001)"),
        (
            CoarseMethod::Curvature,
            "curvature",
            "Gauss and mean curvature matching with a shrinking radius (000), no mark",
        ),
        (
            CoarseMethod::Global,
            "global",
            "FPFH features + RANSAC, no mark",
        ),
    ];
}

impl CoarseMethod {
    pub fn name(self) -> &'static str {
        crate::choice::name_of(self)
    }
}

/// A right-handed frame: origin and orthonormal axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub origin: Point3,
    pub axes: [Vector3; 3],
}

impl Frame {
    /// The same frame with axes 0 and 1 negated (a half turn about axis 2), and so on: the
    /// four proper sign choices of a PCA frame.
    pub fn flips(&self) -> [Frame; 4] {
        let [a, b, c] = self.axes;
        [[a, b, c], [-a, -b, c], [-a, b, -c], [a, -b, -c]].map(|axes| Frame {
            origin: self.origin,
            axes,
        })
    }
}

/// `T_dst_src` taking frame `src` onto frame `dst` (axis k onto axis k, origin onto origin).
pub fn align_frames(src: &Frame, dst: &Frame) -> Iso3 {
    let m = |f: &Frame| nalgebra::Matrix3::from_columns(&f.axes);
    let r = nalgebra::Rotation3::from_matrix(&(m(dst) * m(src).transpose()));
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    let t = dst.origin.coords - q * src.origin.coords;
    Iso3::from_parts(t.into(), q)
}

/// Principal frame of a point set (centroid, axes by decreasing variance, right-handed).
pub fn principal_frame(points: &[Point3]) -> Result<Frame> {
    let p = pca(points)?;
    Ok(Frame {
        origin: p.centroid,
        axes: p.axes,
    })
}

/// `000`: principal axes of the whole clouds; four hypotheses `T_dst_src`.
pub fn pca_hypotheses(src: &[Point3], dst: &[Point3]) -> Result<Vec<Iso3>> {
    let (fs, fd) = (principal_frame(src)?, principal_frame(dst)?);
    Ok(fd.flips().iter().map(|d| align_frames(&fs, d)).collect())
}

/// `001`: landmarks from the bounding boxes in the principal frames (the box centre and where
/// the three axes leave the box), matched point to point; four hypotheses `T_dst_src`.
pub fn bbox_hypotheses(src: &[Point3], dst: &[Point3]) -> Result<Vec<Iso3>> {
    let landmarks = |pts: &[Point3], f: &Frame| -> Vec<Point3> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in pts {
            for k in 0..3 {
                let s = (p - f.origin).dot(&f.axes[k]);
                lo[k] = lo[k].min(s);
                hi[k] = hi[k].max(s);
            }
        }
        let centre = f.origin
            + (0..3).fold(Vector3::zeros(), |a, k| {
                a + f.axes[k] * 0.5 * (lo[k] + hi[k])
            });
        let mut out = vec![centre];
        out.extend((0..3).map(|k| centre + f.axes[k] * 0.5 * (hi[k] - lo[k])));
        out
    };
    let (fs, fd) = (principal_frame(src)?, principal_frame(dst)?);
    let ls = landmarks(src, &fs);
    fd.flips()
        .iter()
        .map(|d| {
            let ld = landmarks(dst, d);
            Ok(point_pair_registration(&ld, &ls, false)?.a_from_b)
        })
        .collect()
}

/// A frame on a surface patch: axis 0 along `along`, axis 2 the patch's mean outward normal
/// made orthogonal to it, origin at `origin`.
pub fn patch_frame(origin: &Point3, along: &Vector3, mean_normal: &Vector3) -> Result<Frame> {
    let a0 = along.normalize();
    let n = mean_normal - a0 * a0.dot(mean_normal);
    if !(n.norm() > 1e-6 && a0.iter().all(|v| v.is_finite())) {
        return Err(crate::Error::invalid(
            "surface patch",
            "its normal is parallel to its long axis",
        ));
    }
    let n = n.normalize();
    Ok(Frame {
        origin: *origin,
        axes: [a0, n.cross(&a0), n],
    })
}

/// `002`: the strip the mark delimits onto the template region. The long axis of each is its
/// first principal axis (the strip's falls back to the ink's long line `toward_vertex` when the
/// strip is nearly as wide as long), pointing toward the vertex end of the strip and superior
/// (+z in CT) in the template; the normal axis is the mean outward surface normal of each
/// (robust where the second and third principal axes of a narrow, curved strip trade places).
/// The long line and the template both start at the vertex, so the `vertex_end` of the ink is
/// put on the template's highest point (centroids differ when the strip is cut short or seen in
/// part). Returns `T_dst_src`.
pub fn strip_hypothesis(
    strip: &[Point3],
    strip_normal: &Vector3,
    toward_vertex: &Vector3,
    vertex_end: &Point3,
    template: &[Point3],
    template_normal: &Vector3,
) -> Result<Iso3> {
    let ps = pca(strip)?;
    let along = if ps.variances[0] > 1.5 * ps.variances[1] {
        ps.axes[0] * ps.axes[0].dot(toward_vertex).signum()
    } else {
        *toward_vertex
    };
    let pt = pca(template)?;
    let up = pt.axes[0] * pt.axes[0].z.signum();
    let top = farthest_along(template, &Vector3::z())?;
    let fs = patch_frame(vertex_end, &along, strip_normal)?;
    let fd = patch_frame(&top, &up, template_normal)?;
    Ok(align_frames(&fs, &fd))
}

/// Mean of unit vectors, normalised (zero when they cancel).
pub fn mean_direction(vs: impl Iterator<Item = Vector3>) -> Vector3 {
    vs.fold(Vector3::zeros(), |a, v| a + v).normalize()
}

/// Extent of `points` along `axis`: (min, max) of the projections.
/// The point of `points` farthest along `axis` (the last of ties, as `max_by`); an error when
/// there is none.
pub fn farthest_along(points: &[Point3], axis: &Vector3) -> Result<Point3> {
    points
        .iter()
        .copied()
        .reduce(|a, b| {
            if b.coords.dot(axis) >= a.coords.dot(axis) {
                b
            } else {
                a
            }
        })
        .ok_or_else(|| crate::Error::invalid("point set", "is empty: no farthest point"))
}

pub fn extent(points: &[Point3], axis: &Vector3) -> (f64, f64) {
    points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let s = p.coords.dot(axis);
            (lo.min(s), hi.max(s))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::pose_error;
    use std::f64::consts::PI;

    fn ellipsoid_cap() -> Vec<Point3> {
        // an anisotropic patch: distinct variances along x, y, z
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..30 {
                let (u, v) = (
                    -60.0 + 2.0 * i as f64,
                    -15.0 + 1.0 * j as f64 + 0.01 * i as f64,
                );
                pts.push(Point3::new(
                    u,
                    v,
                    -0.004 * u * u - 0.01 * v * v + 0.003 * u * v,
                ));
            }
        }
        pts
    }

    #[test]
    fn one_of_the_hypotheses_is_the_truth() {
        let src = ellipsoid_cap();
        let truth = Iso3::new(
            Vector3::new(10.0, -40.0, 200.0),
            Vector3::new(0.3, 2.0, -0.7),
        );
        let dst: Vec<Point3> = src.iter().map(|p| truth * p).collect();
        for hyps in [
            pca_hypotheses(&src, &dst).unwrap(),
            bbox_hypotheses(&src, &dst).unwrap(),
        ] {
            assert_eq!(hyps.len(), 4);
            let best = hyps
                .iter()
                .map(|h| pose_error(h, &truth).rotation_deg)
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-6, "{best}");
        }
        // the strip: normals out of the heads (the cap bulges toward +z, its head lies below);
        // in the CT the long axis (x) points superior and the vertex is the top point
        let truth = Iso3::new(
            Vector3::new(10.0, -40.0, 200.0),
            Vector3::new(0.0, -0.5 * PI, 0.0),
        );
        let dst: Vec<Point3> = src.iter().map(|p| truth * p).collect();
        let vertex = *src.iter().max_by(|a, b| a.x.total_cmp(&b.x)).unwrap();
        for (toward, ok) in [(Vector3::x(), true), (-Vector3::x(), false)] {
            let h = strip_hypothesis(
                &src,
                &Vector3::z(),
                &toward,
                &vertex,
                &dst,
                &(truth.rotation * Vector3::z()),
            )
            .unwrap();
            let e = pose_error(&h, &truth);
            if ok {
                assert!(e.rotation_deg < 1e-6 && e.translation_mm < 1e-6, "{e:?}");
            } else {
                assert!((e.rotation_deg - 180.0).abs() < 1e-6, "{e:?}");
            }
        }
    }

    #[test]
    fn flips_stay_proper_rotations() {
        let f = principal_frame(&ellipsoid_cap()).unwrap();
        for g in f.flips() {
            let m = nalgebra::Matrix3::from_columns(&g.axes);
            assert!((m.determinant() - 1.0).abs() < 1e-9);
        }
    }
}
