//! Template regions on the CT skin (seed `002` Fig. 3, DESIGN §7): a strip of the head surface
//! from the vertex down, on the side of the head that faces up in the patient's position. The
//! hand-drawn mark delimits the matching strip on the intra-operative surface.
//!
//! Directions are anatomical, in the CT frame (LPS: x left, y posterior, z superior); the
//! readers turn every header's affine into LPS, so nothing here guesses at axis order.

use serde::{Deserialize, Serialize};

use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

/// How the patient lies on the table.
///
/// Convention: `left-lateral` means lying on the left side, right ear up (so the mark is drawn
/// on the right side of the head and template 4 is used); `right-lateral` the mirror. Seed
/// `002`'s Table 1 pairs its "left lateral" with the left-half template 3, naming the position
/// by the side exposed; camreg names it by the side the patient lies on and picks the template
/// that faces up, which is the one a camera above can see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PatientPosition {
    /// On the back, face up.
    Supine,
    /// On the front, back of the head up.
    Prone,
    /// On the left side, right ear up.
    LeftLateral,
    /// On the right side, left ear up.
    RightLateral,
}

impl PatientPosition {
    pub const ALL: [PatientPosition; 4] = [
        PatientPosition::Supine,
        PatientPosition::Prone,
        PatientPosition::LeftLateral,
        PatientPosition::RightLateral,
    ];

    /// The anatomical direction (CT, LPS) that points away from the table.
    pub fn up_ct(self) -> Vector3 {
        match self {
            PatientPosition::Supine => -Vector3::y(),      // anterior
            PatientPosition::Prone => Vector3::y(),        // posterior
            PatientPosition::LeftLateral => -Vector3::x(), // patient's right
            PatientPosition::RightLateral => Vector3::x(), // patient's left
        }
    }

    /// The template whose strip faces up in this position.
    pub fn template(self) -> Template {
        Template::of(match self {
            PatientPosition::Supine => 1,
            PatientPosition::Prone => 2,
            PatientPosition::LeftLateral => 4,
            PatientPosition::RightLateral => 3,
        })
    }

    pub fn name(self) -> &'static str {
        crate::choice::name_of(self)
    }
}

impl crate::choice::Choice for PatientPosition {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (PatientPosition::Supine, "supine", "On the back, face up"),
        (
            PatientPosition::Prone,
            "prone",
            "On the front, back of the head up",
        ),
        (
            PatientPosition::LeftLateral,
            "left-lateral",
            "On the left side, right ear up",
        ),
        (
            PatientPosition::RightLateral,
            "right-lateral",
            "On the right side, left ear up",
        ),
    ];
}

/// One of the four templates: keep the half of the top slab on the `keep` side, then the
/// middle third along `thirds`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Template {
    pub number: u8,
    /// Direction (CT, LPS) of the half kept, e.g. anterior for template 1.
    pub keep: Vector3,
    /// Axis (CT, LPS) divided into three equal parts, the middle one kept.
    pub thirds: Vector3,
    /// Length of the slab from the vertex in the inferior direction (mm); 100 in `002`.
    pub length_mm: f64,
}

impl Template {
    /// Template 1 (anterior), 2 (posterior), 3 (left), 4 (right) by the rules of `002`.
    pub fn number(n: u8) -> Result<Template> {
        if !(1..=4).contains(&n) {
            return Err(Error::param(
                "template",
                n,
                "templates are numbered 1 (anterior), 2 (posterior), 3 (left), 4 (right)",
            ));
        }
        Ok(Self::of(n))
    }

    /// Template `n` of 1–4 (4 for anything above 3: callers check the range).
    fn of(n: u8) -> Template {
        let (keep, thirds) = match n {
            1 => (-Vector3::y(), Vector3::x()),
            2 => (Vector3::y(), Vector3::x()),
            3 => (Vector3::x(), Vector3::y()),
            _ => (-Vector3::x(), Vector3::y()),
        };
        Template {
            number: n,
            keep,
            thirds,
            length_mm: 100.0,
        }
    }

    /// The side of the head the strip lies on, for messages.
    pub fn side(&self) -> &'static str {
        match self.number {
            1 => "anterior",
            2 => "posterior",
            3 => "left",
            _ => "right",
        }
    }

    /// Indices of the skin points (CT frame) inside the template region: within `length_mm`
    /// below the highest (most superior) point, on the `keep` half of that slab, in the middle
    /// third along `thirds`. Errors when the region holds fewer than `min_points`.
    pub fn region(&self, skin: &[Point3], min_points: usize) -> Result<Vec<usize>> {
        let top = skin.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return Err(Error::invalid(
                "CT skin",
                "no points to cut a template from",
            ));
        }
        let slab: Vec<usize> = (0..skin.len())
            .filter(|&i| skin[i].z >= top - self.length_mm)
            .collect();
        let mid = midpoint(slab.iter().map(|&i| skin[i].coords.dot(&self.keep)));
        let half: Vec<usize> = slab
            .into_iter()
            .filter(|&i| skin[i].coords.dot(&self.keep) >= mid)
            .collect();
        let (lo, hi) = range(half.iter().map(|&i| skin[i].coords.dot(&self.thirds)));
        let third = (hi - lo) / 3.0;
        let region: Vec<usize> = half
            .into_iter()
            .filter(|&i| {
                let c = skin[i].coords.dot(&self.thirds);
                c >= lo + third && c <= hi - third
            })
            .collect();
        if region.len() < min_points {
            return Err(Error::invalid(
                "CT skin",
                format!(
                    "template {} ({}) holds {} skin points, fewer than {min_points}: is the whole head in the CT?",
                    self.number,
                    self.side(),
                    region.len()
                ),
            ));
        }
        Ok(region)
    }
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

fn midpoint(values: impl Iterator<Item = f64>) -> f64 {
    let (lo, hi) = range(values);
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::fsaverage_head;

    #[test]
    fn regions_lie_where_the_rules_say() {
        let head = fsaverage_head().unwrap().subdivide_midpoint();
        let pts = head.sample_surface(60_000, 3).unwrap().points;
        let (lo, hi) = crate::cloud::bounds(&pts).unwrap();
        for n in 1..=4u8 {
            let t = Template::number(n).unwrap();
            let r = t.region(&pts, 100).unwrap();
            let sel: Vec<Point3> = r.iter().map(|&i| pts[i]).collect();
            let (rlo, rhi) = crate::cloud::bounds(&sel).unwrap();
            assert!(rlo.z >= hi.z - 100.0 - 1e-9 && rhi.z > hi.z - 2.0, "{n}");
            // on the kept side of the centre of the slab, a third as wide across
            let c = crate::geometry::pca::mean_and_covariance(&sel).0;
            let centre = nalgebra::center(&lo, &hi);
            assert!((c - centre).dot(&t.keep) > 30.0, "{n}: {c}");
            let width = (rhi - rlo).dot(&t.thirds).abs();
            let full = (hi - lo).dot(&t.thirds).abs();
            assert!(
                width < 0.4 * full && width > 0.25 * full,
                "{n}: {width} of {full}"
            );
        }
        assert!(Template::number(5).is_err());
        // a surface that is too small for the region says so
        let e = Template::number(1)
            .unwrap()
            .region(&pts[..50], 100)
            .unwrap_err();
        assert!(e.to_string().contains("template 1"), "{e}");
    }

    #[test]
    fn the_template_of_each_position_faces_up() {
        for pos in PatientPosition::ALL {
            assert!(pos.template().keep.dot(&pos.up_ct()) > 0.99, "{pos:?}");
        }
        assert_eq!(PatientPosition::LeftLateral.template().number, 4);
    }
}
