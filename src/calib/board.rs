//! Calibration board definitions (`calib-targets/*.toml`): a chessboard or a ChArUco board, its
//! size in inner corners and its square size in mm, and the board frame `target` they define.
//!
//! The board frame: origin at the inner corner whose diagonal inner square is black (see
//! [`crate::calib::detect`]), x along the `cols` side, y along the `rows` side, z = x × y into the
//! board (away from a camera that sees its face), as OpenCV's object points.

use std::path::Path;

use serde::Deserialize;

use crate::geometry::Point3;
use crate::{Error, Result};

/// What is printed on the board.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BoardKind {
    Chessboard,
    Charuco,
}

/// A calibration board, as read from its TOML definition.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    /// Free text: where the board comes from.
    #[serde(default)]
    pub name: String,
    pub kind: BoardKind,
    /// Inner corners along x (`cols`) and y (`rows`); OpenCV's `patternSize`. A ChArUco
    /// board of `C × R` squares has `(C − 1) × (R − 1)` inner corners.
    pub inner_corners: [u32; 2],
    /// Side of one square (mm).
    pub square_mm: f64,
    /// ChArUco only: side of a marker (mm) and its dictionary (e.g. `DICT_6X6_250`).
    #[serde(default)]
    pub marker_mm: Option<f64>,
    #[serde(default)]
    pub dictionary: Option<String>,
}

impl Board {
    /// A chessboard with `cols × rows` inner corners.
    pub fn chessboard(cols: u32, rows: u32, square_mm: f64) -> Result<Board> {
        let b = Board {
            name: String::new(),
            kind: BoardKind::Chessboard,
            inner_corners: [cols, rows],
            square_mm,
            marker_mm: None,
            dictionary: None,
        };
        b.validate("board")?;
        Ok(b)
    }

    /// Reads and checks a board file.
    pub fn read(path: &Path) -> Result<Board> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let b: Board = toml::from_str(&text).map_err(|e| Error::format(path, e.to_string()))?;
        b.validate(&path.display().to_string())?;
        Ok(b)
    }

    fn validate(&self, what: &str) -> Result<()> {
        let [c, r] = self.inner_corners;
        if c < 3 || r < 3 {
            return Err(Error::invalid(
                what,
                format!("a board needs at least 3×3 inner corners, got {c}×{r}"),
            ));
        }
        if !(self.square_mm.is_finite() && self.square_mm > 0.0) {
            return Err(Error::invalid(what, "square_mm must be positive"));
        }
        if self.kind == BoardKind::Charuco {
            let m = self.marker_mm.unwrap_or(f64::NAN);
            if !(m.is_finite() && m > 0.0 && m < self.square_mm) || self.dictionary.is_none() {
                return Err(Error::invalid(
                    what,
                    "a ChArUco board needs marker_mm (0 < marker_mm < square_mm) and a dictionary",
                ));
            }
            self.charuco_spec(what)?;
        }
        Ok(())
    }

    pub fn cols(&self) -> u32 {
        self.inner_corners[0]
    }

    pub fn rows(&self) -> u32 {
        self.inner_corners[1]
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        (self.cols() * self.rows()) as usize
    }

    /// Corner `(u, v)` in the board frame (mm, z = 0).
    pub fn object_point(&self, u: u32, v: u32) -> Point3 {
        Point3::new(u as f64 * self.square_mm, v as f64 * self.square_mm, 0.0)
    }

    /// All inner corners in board order (row by row: index `v * cols + u`).
    pub fn object_points(&self) -> Vec<Point3> {
        (0..self.rows())
            .flat_map(|v| (0..self.cols()).map(move |u| (u, v)))
            .map(|(u, v)| self.object_point(u, v))
            .collect()
    }

    /// Whether a view fixes which physical corner is the origin. A chessboard whose sides have
    /// one odd and one even number of inner corners looks different when turned by 180°; with
    /// both odd or both even it does not, and the origin may jump between views.
    pub fn origin_is_unique(&self) -> bool {
        self.kind == BoardKind::Charuco || (self.cols() % 2) != (self.rows() % 2)
    }

    /// The detector's description of a ChArUco board (OpenCV layout: markers in the white
    /// squares, numbered row by row).
    pub fn charuco_spec(&self, what: &str) -> Result<calib_targets::charuco::CharucoBoardSpec> {
        let name = self.dictionary.as_deref().unwrap_or("");
        let dict = calib_targets::aruco::builtins::builtin_dictionary(name).ok_or_else(|| {
            Error::invalid(
                what,
                format!("unknown marker dictionary `{name}` (e.g. DICT_4X4_50, DICT_6X6_250)"),
            )
        })?;
        Ok(calib_targets::charuco::CharucoBoardSpec::new(
            self.rows() + 1,
            self.cols() + 1,
            self.square_mm as f32,
            (self.marker_mm.unwrap_or(0.0) / self.square_mm) as f32,
            dict,
        ))
    }

    /// A printable SVG at 1:1 scale (mm). Chessboards are drawn here, with a one-square white
    /// margin and a caption; ChArUco boards by the detector crate's renderer, so the printed
    /// markers are exactly those it decodes.
    pub fn to_svg(&self) -> Result<String> {
        if self.kind == BoardKind::Charuco {
            let doc = self.charuco_document()?;
            let bundle = calib_targets::printable::render_target_bundle(&doc).map_err(|e| {
                Error::Numerical {
                    what: "board rendering",
                    message: e.to_string(),
                }
            })?;
            return Ok(bundle.svg_text);
        }
        Ok(self.chessboard_svg())
    }

    /// The renderer's document of a ChArUco board, on a page of the board's size plus a 10 mm
    /// margin.
    pub fn charuco_document(&self) -> Result<calib_targets::printable::PrintableTargetDocument> {
        let spec = self.charuco_spec("board")?;
        let mut doc = calib_targets::generate::charuco_document(
            spec.rows,
            spec.cols,
            self.square_mm,
            spec.marker_size_rel as f64,
            spec.dictionary,
        );
        let margin = 10.0;
        doc.page.margin_mm = margin;
        doc.page.size = calib_targets::printable::PageSize::Custom {
            width_mm: spec.cols as f64 * self.square_mm + 2.0 * margin,
            height_mm: spec.rows as f64 * self.square_mm + 2.0 * margin,
        };
        Ok(doc)
    }

    fn chessboard_svg(&self) -> String {
        let s = self.square_mm;
        let (nx, ny) = (self.cols() + 1, self.rows() + 1);
        let (w, h) = ((nx + 2) as f64 * s, (ny + 2) as f64 * s + 10.0);
        let mut out = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}mm\" height=\"{h}mm\" \
             viewBox=\"0 0 {w} {h}\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n"
        );
        // Square (i, j) spans inner corners (i-1, j-1)..(i, j); the inner square (0, 0) (between
        // corners (0,0) and (1,1)) is square (1, 1), black by the origin convention.
        for j in 0..ny {
            for i in 0..nx {
                if (i + j) % 2 == 0 {
                    out += &format!(
                        "<rect x=\"{}\" y=\"{}\" width=\"{s}\" height=\"{s}\" fill=\"black\"/>\n",
                        (i + 1) as f64 * s,
                        (j + 1) as f64 * s
                    );
                }
            }
        }
        out += &format!(
            "<text x=\"{s}\" y=\"{}\" font-size=\"4\" font-family=\"sans-serif\">{} — {}×{} inner \
             corners, {s} mm squares; print at 100 %, origin at the top-left inner corner</text>\n</svg>\n",
            h - 3.0,
            if self.name.is_empty() { "camreg board" } else { &self.name },
            self.cols(),
            self.rows(),
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_checks_definitions() {
        let b: Board =
            toml::from_str("kind = \"chessboard\"\ninner_corners = [9, 6]\nsquare_mm = 25.0\n")
                .unwrap();
        assert_eq!(b.corner_count(), 54);
        assert!(b.origin_is_unique());
        assert_eq!(b.object_points()[10], Point3::new(25.0, 25.0, 0.0));
        assert!(!Board::chessboard(8, 6, 20.0).unwrap().origin_is_unique());
        assert!(Board::chessboard(2, 6, 20.0).is_err());
        assert!(Board::chessboard(9, 6, -1.0).is_err());
        let svg = Board::chessboard(9, 6, 25.0).unwrap().to_svg().unwrap();
        assert_eq!(svg.matches("fill=\"black\"").count(), 35);
        let ch: Board = toml::from_str(
            "kind = \"charuco\"\ninner_corners = [4, 6]\nsquare_mm = 40.0\nmarker_mm = 20.0\ndictionary = \"DICT_6X6_250\"\n",
        )
        .unwrap();
        assert!(ch.to_svg().unwrap().contains("<svg"));
        let bad = "kind = \"charuco\"\ninner_corners = [4, 6]\nsquare_mm = 40.0\nmarker_mm = 20.0\ndictionary = \"DICT_9X9_1\"\n";
        let b: Board = toml::from_str(bad).unwrap();
        assert!(b
            .validate("b")
            .unwrap_err()
            .to_string()
            .contains("unknown marker dictionary"));
    }
}
