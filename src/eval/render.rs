//! Pictures for reports, rendered by camreg itself: a triangle mesh flat-shaded in grey through a
//! z-buffer, with coloured points drawn over the surface where they are not hidden, seen
//! orthographically from named directions. Written by hand: a viewer crate would pull a GPU
//! stack or system libraries into the default build, and this needs only a few dozen lines.

use image::{Rgb, RgbImage};

use crate::geometry::{Point3, Vector3};
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// A direction to look from: the camera looks along `forward`, with `up` up in the picture.
#[derive(Debug, Clone, Copy)]
pub struct View {
    pub name: &'static str,
    pub forward: Vector3,
    pub up: Vector3,
}

impl View {
    /// Anterior, left lateral and superior views of a head in LPS CT coordinates (x → left,
    /// y → posterior, z → superior).
    pub fn head_lps() -> [View; 3] {
        [
            View {
                name: "anterior",
                forward: Vector3::new(0.0, 1.0, 0.0),
                up: Vector3::z(),
            },
            View {
                name: "left",
                forward: Vector3::new(-1.0, 0.0, 0.0),
                up: Vector3::z(),
            },
            View {
                name: "superior",
                forward: Vector3::new(0.0, 0.0, -1.0),
                up: Vector3::new(0.0, -1.0, 0.0),
            },
        ]
    }
}

/// A point to draw, with its colour and its size in pixels.
#[derive(Debug, Clone, Copy)]
pub struct Splat {
    pub point: Point3,
    pub colour: [u8; 3],
    pub size: u32,
}

/// Renders `mesh` and `splats` from `view` into a `size × size` picture framing `frame` (the
/// points the picture must contain; the mesh's vertices when empty). Splats hidden behind the
/// surface by more than `tolerance_mm` are not drawn.
pub fn render(
    mesh: &TriangleMesh,
    splats: &[Splat],
    frame: &[Point3],
    view: &View,
    size: u32,
    tolerance_mm: f64,
) -> Result<RgbImage> {
    if size < 16 {
        return Err(Error::param(
            "size",
            size,
            "pictures are at least 16 pixels",
        ));
    }
    let f = view
        .forward
        .try_normalize(1e-12)
        .ok_or_else(|| Error::invalid("view", "zero forward direction"))?;
    let right = f
        .cross(&view.up)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::invalid("view", "up is parallel to the viewing direction"))?;
    let up = right.cross(&f);
    let framed: &[Point3] = if frame.is_empty() {
        &mesh.vertices
    } else {
        frame
    };
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in framed {
        let (x, y) = (p.coords.dot(&right), p.coords.dot(&up));
        lo = [lo[0].min(x), lo[1].min(y)];
        hi = [hi[0].max(x), hi[1].max(y)];
    }
    let framable = lo[0].is_finite() && (hi[0] > lo[0] || hi[1] > lo[1]);
    if !framable {
        return Err(Error::invalid("picture", "nothing to frame"));
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let scale = 0.92 * size as f64 / extent;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let s = size as f64;
    // pixel coordinates and depth (larger = farther)
    let project = |p: &Point3| -> (f64, f64, f64) {
        (
            s / 2.0 + (p.coords.dot(&right) - centre[0]) * scale,
            s / 2.0 - (p.coords.dot(&up) - centre[1]) * scale,
            p.coords.dot(&f),
        )
    };
    let n = size as usize;
    let mut depth = vec![f64::INFINITY; n * n];
    let mut img = RgbImage::from_pixel(size, size, Rgb([255, 255, 255]));
    let light = (-f + up * 0.5 + right * 0.3).normalize();
    for (k, tri) in mesh.faces.iter().enumerate() {
        let [a, b, c] = tri.map(|i| project(&mesh.vertices[i as usize]));
        let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
        if area.abs() < 1e-12 {
            continue;
        }
        let normal = mesh.face_normal(k);
        let shade = 0.25 + 0.7 * normal.dot(&light).abs();
        let g = (shade * 220.0).clamp(0.0, 255.0) as u8;
        let x0 = a.0.min(b.0).min(c.0).floor().max(0.0) as usize;
        let x1 = (a.0.max(b.0).max(c.0).ceil() as usize).min(n - 1);
        let y0 = a.1.min(b.1).min(c.1).floor().max(0.0) as usize;
        let y1 = (a.1.max(b.1).max(c.1).ceil() as usize).min(n - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) / area;
                let w1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * a.2 + w1 * b.2 + w2 * c.2;
                let i = y * n + x;
                if z < depth[i] {
                    depth[i] = z;
                    img.put_pixel(x as u32, y as u32, Rgb([g, g, g]));
                }
            }
        }
    }
    for sp in splats {
        let (x, y, z) = project(&sp.point);
        let r = sp.size.max(1) as i64;
        let (cx, cy) = (x.floor() as i64, y.floor() as i64);
        for yy in cy - r / 2..cy - r / 2 + r {
            for xx in cx - r / 2..cx - r / 2 + r {
                if xx < 0 || yy < 0 || xx >= n as i64 || yy >= n as i64 {
                    continue;
                }
                let i = yy as usize * n + xx as usize;
                if z <= depth[i] + tolerance_mm {
                    img.put_pixel(xx as u32, yy as u32, Rgb(sp.colour));
                }
            }
        }
    }
    Ok(img)
}

/// A diverging colour for a signed distance: blue below the surface, white on it, red above;
/// saturated at `±range_mm`.
pub fn distance_colour(d_mm: f64, range_mm: f64) -> [u8; 3] {
    let t = (d_mm / range_mm).clamp(-1.0, 1.0);
    let fade = |v: f64| (255.0 * (1.0 - v)).round() as u8;
    if t >= 0.0 {
        [255, fade(t), fade(t)]
    } else {
        [fade(-t), fade(-t), 255]
    }
}

/// PNG bytes of a picture.
pub fn png_bytes(img: &RgbImage) -> Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| Error::invalid("picture", format!("PNG encoding failed: {e}")))?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sphere_is_drawn_round_and_hidden_points_stay_hidden() {
        let s = crate::mesh::uv_sphere(Point3::origin(), 50.0, 24, 48);
        let view = View::head_lps()[0]; // looking along +y
        let front = Splat {
            point: Point3::new(0.0, -50.0, 0.0),
            colour: [255, 0, 0],
            size: 3,
        };
        let back = Splat {
            point: Point3::new(20.0, 50.0, 0.0),
            colour: [0, 0, 255],
            size: 3,
        };
        let img = render(&s, &[front, back], &[], &view, 100, 1.0).unwrap();
        // framed to 92 %: the disc spans about 92 pixels, its centre shows the front splat
        assert_eq!(img.get_pixel(50, 50).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(1, 1).0, [255, 255, 255]);
        assert_ne!(img.get_pixel(50, 10).0, [255, 255, 255]);
        // the back splat (x = 20 → right in this view is −x... either side) is never drawn
        assert!(img.pixels().all(|p| p.0 != [0, 0, 255]));
        assert!(render(&s, &[], &[], &view, 8, 1.0).is_err());
        let bad = View {
            up: view.forward,
            ..view
        };
        assert!(render(&s, &[], &[], &bad, 100, 1.0).is_err());
        assert!(png_bytes(&img).unwrap().starts_with(b"\x89PNG"));
    }

    #[test]
    fn distance_colours_diverge_from_white() {
        assert_eq!(distance_colour(0.0, 1.0), [255, 255, 255]);
        assert_eq!(distance_colour(5.0, 1.0), [255, 0, 0]);
        assert_eq!(distance_colour(-1.0, 1.0), [0, 0, 255]);
    }
}
