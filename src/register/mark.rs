//! The hand-drawn mark (seed `002` Fig. 4): ink found by colour in CIELAB (hue and chroma, so
//! shading and skin tone matter little), its largest connected piece, the principal axes of
//! that piece (long line, short line, surface normal pointing out of the head), and the strip
//! of head surface it delimits, shaped like the template region.
//!
//! The sRGB → CIELAB conversion (D65) is a few lines of textbook formulas, written here rather
//! than pulling a colour crate for it.

use nalgebra::{Rotation3, Unit};
use serde::Serialize;

use crate::cloud::{cluster::euclidean_clusters, PointCloud};
use crate::geometry::{pca::pca, Point3, Vector3};
use crate::{Error, Result};

/// CIELAB (D65) of an 8-bit sRGB colour: `[L*, a*, b*]`.
pub fn srgb_to_lab(c: [u8; 3]) -> [f64; 3] {
    let lin = |v: u8| {
        let v = v as f64 / 255.0;
        if v <= 0.04045 {
            v / 12.92
        } else {
            ((v + 0.055) / 1.055).powf(2.4)
        }
    };
    let (r, g, b) = (lin(c[0]), lin(c[1]), lin(c[2]));
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    let f = |t: f64| {
        if t > 216.0 / 24389.0 {
            t.cbrt()
        } else {
            (24389.0 / 27.0 * t + 16.0) / 116.0
        }
    };
    let (fx, fy, fz) = (f(x), f(y), f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// Hue angle (degrees, 0..360) and chroma of a CIELAB colour.
pub fn hue_chroma(lab: [f64; 3]) -> (f64, f64) {
    (
        lab[2].atan2(lab[1]).to_degrees().rem_euclid(360.0),
        lab[1].hypot(lab[2]),
    )
}

/// Which colours count as ink: CIELAB hue within `hue_tolerance_deg` of `hue_deg` and chroma of
/// at least `min_chroma` (skin is a low-chroma orange, hue ≈ 50–70°).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MarkColour {
    pub hue_deg: f64,
    pub hue_tolerance_deg: f64,
    pub min_chroma: f64,
}

impl Default for MarkColour {
    /// Violet/purple surgical skin markers (gentian violet): hue ≈ 310°.
    fn default() -> Self {
        MarkColour {
            hue_deg: 310.0,
            hue_tolerance_deg: 40.0,
            min_chroma: 15.0,
        }
    }
}

impl MarkColour {
    /// The colour of a marker given as `violet`, `purple`, `blue`, `green`, or `#RRGGBB`.
    pub fn parse(s: &str) -> Result<MarkColour> {
        let hex = match s.to_ascii_lowercase().as_str() {
            "violet" | "purple" => return Ok(MarkColour::default()),
            "blue" => "#1f4fbf".to_string(),
            "green" => "#1f9f3f".to_string(),
            other => other.to_string(),
        };
        let digits = hex.strip_prefix('#').unwrap_or(&hex);
        let v = (digits.len() == 6)
            .then(|| u32::from_str_radix(digits, 16).ok())
            .flatten()
            .ok_or_else(|| {
                Error::param(
                    "mark colour",
                    s,
                    "use violet, purple, blue, green or a hex colour like #7b3fa0",
                )
            })?;
        let rgb = [(v >> 16) as u8, (v >> 8) as u8, v as u8];
        let (hue_deg, chroma) = hue_chroma(srgb_to_lab(rgb));
        if chroma < 20.0 {
            return Err(Error::param(
                "mark colour",
                s,
                format!("chroma {chroma:.0} is too grey to tell from skin (need ≥ 20)"),
            ));
        }
        Ok(MarkColour {
            hue_deg,
            hue_tolerance_deg: 40.0,
            min_chroma: (0.35 * chroma).max(12.0),
        })
    }

    /// Whether an sRGB colour is ink of this colour.
    pub fn matches(&self, c: [u8; 3]) -> bool {
        let (h, chroma) = hue_chroma(srgb_to_lab(c));
        let dh = (h - self.hue_deg + 180.0).rem_euclid(360.0) - 180.0;
        chroma >= self.min_chroma && dh.abs() <= self.hue_tolerance_deg
    }
}

/// Parameters of mark extraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MarkParams {
    pub colour: MarkColour,
    /// Ink points closer than this are one piece (mm): a few point spacings, so that a line
    /// seen at a grazing angle or thinned by downsampling stays one piece.
    pub cluster_tolerance_mm: f64,
    /// The largest piece must hold this many points and be this long to count as a mark.
    pub min_points: usize,
    pub min_length_mm: f64,
    /// …and this wide across its long line: the mark is a cross, and a piece of one line alone
    /// (the rest out of view or not reconstructed) gives no frame to align by.
    pub min_width_mm: f64,
}

impl Default for MarkParams {
    fn default() -> Self {
        MarkParams {
            colour: MarkColour::default(),
            cluster_tolerance_mm: 6.0,
            min_points: 30,
            min_length_mm: 40.0,
            min_width_mm: 15.0,
        }
    }
}

/// The extracted mark.
#[derive(Debug, Clone, Serialize)]
pub struct Mark {
    /// Ink points of the largest piece (base frame).
    #[serde(skip)]
    pub ink: Vec<Point3>,
    /// Ink points of every colour match before keeping the largest piece.
    pub ink_points_total: usize,
    /// Centre of the mark's extent along its axes (not the centroid, which the cross biases).
    pub centre: [f64; 3],
    /// Long line, short line, and the normal pointing out of the head: a right-handed frame.
    pub axes: [[f64; 3]; 3],
    /// Extent of the ink along the long and the short axis (mm).
    pub length_mm: f64,
    pub width_mm: f64,
}

impl Mark {
    pub fn centre(&self) -> Point3 {
        Point3::from(self.centre)
    }

    pub fn axis(&self, k: usize) -> Vector3 {
        Vector3::from(self.axes[k])
    }

    /// The strip the mark delimits, as `002` extends it: the extent of the ink along both axes.
    pub fn default_strip(&self) -> Strip {
        Strip {
            along_mm: [0.5 * self.length_mm; 2],
            across_mm: [0.5 * self.width_mm; 2],
            deflection_rad: 0.0,
        }
    }

    /// Indices of the `points` (with their outward `normals`) inside `strip`: within the box
    /// about the mark's centre, on the side of the head the mark is on.
    pub fn region(&self, points: &[Point3], normals: &[Vector3], strip: &Strip) -> Vec<usize> {
        let n = Unit::new_normalize(self.axis(2));
        let turn = Rotation3::from_axis_angle(&n, strip.deflection_rad);
        let (a0, a1) = (turn * self.axis(0), turn * self.axis(1));
        let c = self.centre();
        // the strip follows the skull's curve: accept points well below the mark's tangent
        // plane, but only surfaces facing the same way
        let depth = self.length_mm.max(self.width_mm);
        (0..points.len())
            .filter(|&i| {
                let d = points[i] - c;
                let (u, v, w) = (d.dot(&a0), d.dot(&a1), d.dot(&n));
                u >= -strip.along_mm[0]
                    && u <= strip.along_mm[1]
                    && v >= -strip.across_mm[0]
                    && v <= strip.across_mm[1]
                    && w.abs() <= depth
                    && normals[i].dot(&n) > 0.0
            })
            .collect()
    }
}

/// The box that cuts the mark's strip: how far it reaches behind and ahead of the centre along
/// the long axis and either side across it, turned by `deflection_rad` about the normal (the
/// variations of `002`'s stability experiment are strips like this).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Strip {
    pub along_mm: [f64; 2],
    pub across_mm: [f64; 2],
    pub deflection_rad: f64,
}

/// Finds the mark in a coloured head cloud (base frame). `inside` is a point inside the head
/// (e.g. the centre of a fitted sphere), which orients the normal outward. Errors, saying what
/// was seen, when the cloud has no colours or no piece of ink of the size of a mark.
pub fn extract_mark(cloud: &PointCloud, inside: &Point3, p: &MarkParams) -> Result<Mark> {
    let Some(colors) = &cloud.colors else {
        return Err(Error::invalid(
            "head cloud",
            "has no colours, so no drawn mark can be found",
        ));
    };
    let ink: Vec<Point3> = cloud
        .points
        .iter()
        .zip(colors)
        .filter(|(_, c)| p.colour.matches(**c))
        .map(|(q, _)| *q)
        .collect();
    let no_mark = |why: String| {
        Error::invalid(
            "mark",
            format!("no drawn mark of hue {:.0}° found: {why}", p.colour.hue_deg),
        )
    };
    if ink.len() < p.min_points {
        return Err(no_mark(format!(
            "{} of {} points have that colour (need {})",
            ink.len(),
            cloud.len(),
            p.min_points
        )));
    }
    let clusters = euclidean_clusters(&ink, p.cluster_tolerance_mm, 1, usize::MAX)?;
    let piece: Vec<Point3> = clusters[0].iter().map(|&i| ink[i]).collect();
    if piece.len() < p.min_points {
        return Err(no_mark(format!(
            "the largest piece of ink holds {} points (need {})",
            piece.len(),
            p.min_points
        )));
    }
    let frame = pca(&piece)?;
    let mut a0 = frame.axes[0];
    let mut a2 = frame.axes[2];
    if (frame.centroid - inside).dot(&a2) < 0.0 {
        a2 = -a2;
        a0 = -a0; // keep the frame right-handed with a1 unchanged
    }
    let a1 = a2.cross(&a0);
    // extents along the axes, relative to the centroid
    let extent = |a: &Vector3| {
        let (lo, hi) = super::coarse::extent(&piece, a);
        let c = frame.centroid.coords.dot(a);
        (lo - c, hi - c)
    };
    let ((lo0, hi0), (lo1, hi1)) = (extent(&a0), extent(&a1));
    let length_mm = hi0 - lo0;
    if length_mm < p.min_length_mm {
        return Err(no_mark(format!(
            "the largest piece of ink is {length_mm:.0} mm long (need {:.0})",
            p.min_length_mm
        )));
    }
    let width_mm = hi1 - lo1;
    if width_mm < p.min_width_mm {
        return Err(no_mark(format!(
            "the largest piece of ink is one line ({length_mm:.0} mm long, {width_mm:.0} mm across; need {:.0} across): the cross's other line is not in it",
            p.min_width_mm
        )));
    }
    let centre = frame.centroid + a0 * 0.5 * (lo0 + hi0) + a1 * 0.5 * (lo1 + hi1);
    Ok(Mark {
        ink_points_total: ink.len(),
        ink: piece,
        centre: centre.coords.into(),
        axes: [a0.into(), a1.into(), a2.into()],
        length_mm,
        width_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lab_matches_reference_values() {
        // reference values of the sRGB primaries (D65)
        let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 0.3);
        assert!(close(srgb_to_lab([255, 255, 255]), [100.0, 0.0, 0.0]));
        assert!(close(srgb_to_lab([255, 0, 0]), [53.24, 80.09, 67.20]));
        assert!(close(srgb_to_lab([0, 0, 255]), [32.30, 79.19, -107.86]));
        assert!(close(srgb_to_lab([0, 0, 0]), [0.0, 0.0, 0.0]));
    }

    #[test]
    fn violet_ink_is_told_from_skin_table_and_shadow() {
        let violet = MarkColour::default();
        for ink in [
            [106, 61, 154],
            [70, 40, 100],
            [140, 90, 190],
            [120, 50, 130],
        ] {
            assert!(violet.matches(ink), "{ink:?}");
        }
        for other in [
            [219, 171, 143], // skin
            [120, 90, 75],   // skin in shadow
            [140, 148, 158], // grey table
            [200, 60, 60],   // red
            [40, 160, 60],   // green
            [30, 30, 32],    // near black
        ] {
            assert!(!violet.matches(other), "{other:?}");
        }
        let green = MarkColour::parse("green").unwrap();
        assert!(green.matches([40, 160, 60]) && !green.matches([106, 61, 154]));
        assert!(MarkColour::parse("#808080").is_err());
        assert!(MarkColour::parse("lavender").is_err());
    }

    /// A cross of ink on a sphere of radius 90 mm around the origin, seen from +z.
    fn sphere_with_cross() -> PointCloud {
        let mut pts = Vec::new();
        let mut cols = Vec::new();
        let r = 90.0;
        for i in 0..200 {
            for j in 0..200 {
                let (u, v) = (-80.0 + 0.8 * i as f64, -80.0 + 0.8 * j as f64);
                let p = Point3::new(u, v, (r * r - u * u - v * v).max(0.0).sqrt());
                if p.z < 30.0 {
                    continue;
                }
                let ink = (v.abs() < 1.5 && (-50.0..50.0).contains(&u))
                    || (u.abs() < 1.5 && (-25.0..25.0).contains(&v));
                pts.push(p);
                cols.push(if ink { [106, 61, 154] } else { [219, 171, 143] });
            }
        }
        let normals = pts.iter().map(|p| p.coords.normalize()).collect();
        PointCloud {
            normals: Some(normals),
            colors: Some(cols),
            ..PointCloud::from_points(pts)
        }
    }

    #[test]
    fn a_cross_is_found_with_its_axes_and_strip() {
        let cloud = sphere_with_cross();
        let m = extract_mark(&cloud, &Point3::origin(), &MarkParams::default()).unwrap();
        // long line along x, normal up (out of the sphere), right-handed
        assert!(m.axis(0).x.abs() > 0.99, "{:?}", m.axes);
        assert!(m.axis(2).z > 0.99, "{:?}", m.axes);
        assert!((m.axis(0).cross(&m.axis(1)) - m.axis(2)).norm() < 1e-9);
        assert!((m.length_mm - 100.0).abs() < 8.0, "{}", m.length_mm);
        assert!((m.width_mm - 50.0).abs() < 6.0, "{}", m.width_mm);
        let normals = cloud.normals.as_ref().unwrap();
        let strip = m.region(&cloud.points, normals, &m.default_strip());
        assert!(strip.len() > 3000, "{}", strip.len());
        assert!(strip.iter().all(|&i| cloud.points[i].y.abs() < 27.0));
        // a narrower, deflected strip is a subset of a different shape
        let narrow = m.region(
            &cloud.points,
            normals,
            &Strip {
                along_mm: [30.0, 30.0],
                across_mm: [10.0, 10.0],
                deflection_rad: 0.1,
            },
        );
        assert!(narrow.len() < strip.len() / 3);
    }

    #[test]
    fn no_mark_is_reported_not_guessed() {
        let mut cloud = sphere_with_cross();
        let e = extract_mark(
            &cloud,
            &Point3::origin(),
            &MarkParams {
                colour: MarkColour::parse("green").unwrap(),
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("no drawn mark"), "{e}");
        cloud.colors = None;
        let e = extract_mark(&cloud, &Point3::origin(), &MarkParams::default()).unwrap_err();
        assert!(e.to_string().contains("no colours"), "{e}");
    }

    #[test]
    fn one_line_of_the_cross_alone_is_no_mark() {
        // the short line out of view: 80 mm of the long line, well over the length and count
        let mut cloud = sphere_with_cross();
        let skin = [219, 171, 143];
        for (q, c) in cloud.points.iter().zip(cloud.colors.as_mut().unwrap()) {
            if q.x.abs() < 10.0 {
                *c = skin;
            }
        }
        let e = extract_mark(&cloud, &Point3::origin(), &MarkParams::default()).unwrap_err();
        assert!(e.to_string().contains("is one line"), "{e}");
    }
}
