//! Interactive 3D views: a [`Scene`] (meshes, clouds coloured by signed distance, targets,
//! camera frusta, a planned trajectory, all in one frame) and the self-contained WebGL page that
//! shows it ([`page`]). Reports embed it; `camreg view` writes or serves it; `camreg guide`
//! updates it live.
//!
//! The viewer is written by hand (`viewer.js`, plain WebGL 1, a few hundred lines): the page must
//! open from a file with the network off, and a general 3D library would be a megabyte of script
//! to embed for orbit, zoom, points, lines and a shaded mesh.

pub mod load;
pub mod page;
pub mod serve;
pub mod simplify;

use crate::camera::Intrinsics;
use crate::geometry::{Iso3, Point3};
use crate::mesh::{Bvh, TriangleMesh};

/// Grey of the CT skin.
pub const SKIN_RGB: [u8; 3] = [190, 190, 190];

/// How the points of a layer are coloured.
#[derive(Debug, Clone, PartialEq)]
pub enum Paint {
    Uniform([u8; 3]),
    /// One colour per point.
    Rgb(Vec<[u8; 3]>),
    /// A signed value per point (e.g. distance to the skin, mm), blue below zero, white at zero,
    /// red above, saturating at `±range`; picking reads the value back.
    Signed {
        name: String,
        unit: String,
        values: Vec<f64>,
        range: f64,
    },
}

/// What a layer draws.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Points {
        points: Vec<Point3>,
        paint: Paint,
        size_px: f32,
        /// Where the whole cloud is, when the page shows a decimated copy (a relative link).
        full: Option<String>,
    },
    Mesh {
        mesh: TriangleMesh,
        rgb: [u8; 3],
    },
    /// Named points drawn large, with labels.
    Markers {
        points: Vec<(String, Point3)>,
        rgb: [u8; 3],
    },
    Lines {
        segments: Vec<[Point3; 2]>,
        rgb: [u8; 3],
    },
}

/// One named, toggleable part of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub name: String,
    pub shape: Shape,
    /// Shown when the page opens.
    pub visible: bool,
}

/// Everything one view shows, in one frame (named for the legend, e.g. `CT (LPS)`, `base`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    pub frame: String,
    pub layers: Vec<Layer>,
}

impl Scene {
    pub fn new(frame: impl Into<String>) -> Scene {
        Scene {
            frame: frame.into(),
            layers: Vec::new(),
        }
    }

    /// True when no layer has anything to draw.
    pub fn is_empty(&self) -> bool {
        self.layers.iter().all(|l| l.shape.len() == 0)
    }

    fn push(&mut self, name: impl Into<String>, shape: Shape) -> &mut Self {
        self.layers.push(Layer {
            name: name.into(),
            shape,
            visible: true,
        });
        self
    }

    pub fn points(
        &mut self,
        name: impl Into<String>,
        points: Vec<Point3>,
        paint: Paint,
    ) -> &mut Self {
        self.push(
            name,
            Shape::Points {
                points,
                paint,
                size_px: 2.0,
                full: None,
            },
        )
    }

    pub fn mesh(&mut self, name: impl Into<String>, mesh: TriangleMesh, rgb: [u8; 3]) -> &mut Self {
        self.push(name, Shape::Mesh { mesh, rgb })
    }

    pub fn markers(
        &mut self,
        name: impl Into<String>,
        points: Vec<(String, Point3)>,
        rgb: [u8; 3],
    ) -> &mut Self {
        self.push(name, Shape::Markers { points, rgb })
    }

    pub fn lines(
        &mut self,
        name: impl Into<String>,
        segments: Vec<[Point3; 2]>,
        rgb: [u8; 3],
    ) -> &mut Self {
        self.push(name, Shape::Lines { segments, rgb })
    }

    /// The last layer added (to set its size, link or visibility).
    pub fn last(&mut self) -> Option<&mut Layer> {
        self.layers.last_mut()
    }

    /// Points coloured by their signed distance to `skin` along its normal (mm; positive
    /// outside), within `max_mm` of it; farther points are left out. Returns how many are shown.
    pub fn signed_distance_points(
        &mut self,
        name: impl Into<String>,
        points: &[Point3],
        skin: &Bvh,
        max_mm: f64,
        range_mm: f64,
    ) -> usize {
        let (near, values) = signed_distances(points, skin, max_mm);
        let n = near.len();
        self.points(
            name,
            near,
            Paint::Signed {
                name: "signed distance to the skin".into(),
                unit: "mm".into(),
                values,
                range: range_mm,
            },
        );
        n
    }

    /// The cameras as frusta (apex at the optical centre, the image rectangle `depth_mm` in
    /// front), each given as `T_frame_cam` and its intrinsics.
    pub fn frusta(
        &mut self,
        name: impl Into<String>,
        cameras: &[(Iso3, Intrinsics)],
        depth_mm: f64,
    ) -> &mut Self {
        let segments = cameras
            .iter()
            .flat_map(|(frame_from_cam, k)| frustum(frame_from_cam, k, depth_mm))
            .collect();
        self.lines(name, segments, [30, 30, 30])
    }

    /// A planned straight path from `entry` to `target`, drawn through and a little beyond both.
    pub fn trajectory(
        &mut self,
        name: impl Into<String>,
        entry: Point3,
        target: Point3,
    ) -> &mut Self {
        let name = name.into();
        let beyond = (entry - target) * 0.5;
        self.lines(name.clone(), vec![[target, entry + beyond]], [0, 150, 60]);
        self.markers(
            format!("{name} points"),
            vec![("entry".into(), entry), ("target".into(), target)],
            [0, 150, 60],
        )
    }
}

impl Shape {
    /// Points, triangles, markers or segments it holds.
    pub fn len(&self) -> usize {
        match self {
            Shape::Points { points, .. } => points.len(),
            Shape::Mesh { mesh, .. } => mesh.faces.len(),
            Shape::Markers { points, .. } => points.len(),
            Shape::Lines { segments, .. } => segments.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The points within `max_mm` of the surface and their signed distances along its normal.
pub fn signed_distances(points: &[Point3], skin: &Bvh, max_mm: f64) -> (Vec<Point3>, Vec<f64>) {
    use rayon::prelude::*;
    points
        .par_iter()
        .filter_map(|p| {
            skin.closest(p, max_mm)
                .map(|h| (*p, h.normal.dot(&(p - h.point))))
        })
        .unzip()
}

/// The eight edges of a camera's viewing pyramid, cut `depth_mm` in front of it.
pub fn frustum(frame_from_cam: &Iso3, k: &Intrinsics, depth_mm: f64) -> Vec<[Point3; 2]> {
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    let corner = |u: f64, v: f64| frame_from_cam * k.back_project(u, v, depth_mm);
    let c = [
        corner(0.0, 0.0),
        corner(w, 0.0),
        corner(w, h),
        corner(0.0, h),
    ];
    let apex = frame_from_cam * Point3::origin();
    let mut s: Vec<[Point3; 2]> = c.iter().map(|&p| [apex, p]).collect();
    s.extend((0..4).map(|i| [c[i], c[(i + 1) % 4]]));
    // a tick along the image's up direction (−v), so the frustum's roll reads
    let top = frame_from_cam * k.back_project(w / 2.0, -0.25 * h, depth_mm);
    s.push([corner(w / 2.0, 0.0), top]);
    s
}

/// A one-line summary of a scene for logs.
pub fn summary(scene: &Scene) -> String {
    scene
        .layers
        .iter()
        .map(|l| format!("{} ({})", l.name, l.shape.len()))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_corners_lie_at_the_depth_in_front_of_the_camera() {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            distortion: [0.0; 5],
        };
        let t = Iso3::translation(10.0, 20.0, 30.0);
        let s = frustum(&t, &k, 100.0);
        assert_eq!(s.len(), 9);
        for e in &s[..4] {
            assert!((e[0] - Point3::new(10.0, 20.0, 30.0)).norm() < 1e-12);
            assert!((e[1].z - 130.0).abs() < 1e-9);
        }
        // the image's half-width at 100 mm: 320 px / 500 px · 100 mm
        assert!((s[1][1].x - (10.0 + 64.0)).abs() < 1e-9, "{:?}", s[1][1]);
    }

    #[test]
    fn signed_distance_is_positive_outside_a_sphere() {
        let sphere = crate::mesh::uv_sphere(Point3::origin(), 50.0, 40, 80);
        let bvh = Bvh::new(&sphere).unwrap();
        let pts = vec![
            Point3::new(52.0, 0.0, 0.0),
            Point3::new(0.0, -48.0, 0.0),
            Point3::new(0.0, 0.0, 80.0),
        ];
        let (near, d) = signed_distances(&pts, &bvh, 5.0);
        assert_eq!(near.len(), 2, "the point 30 mm off is left out");
        assert!((d[0] - 2.0).abs() < 0.05, "{d:?}");
        assert!((d[1] + 2.0).abs() < 0.05, "{d:?}");
    }
}
