//! A [`Scene`] as HTML: its layers packed as base64 little-endian buffers (positions as `f32`
//! about the scene's centre, so a base frame a metre away keeps 0.1 µm steps), inside a
//! `<script type="application/json">`, and the viewer script that draws every such block on the
//! page. Nothing is fetched: the page works from a file with the network off.

use base64::Engine;
use serde_json::{json, Value};

use super::simplify::{cluster_mesh, stride};
use super::{Paint, Scene, Shape};
use crate::geometry::Point3;
use crate::{Error, Result};

/// The viewer, embedded once per page.
pub const VIEWER_JS: &str = include_str!("viewer.js");

/// How much of a scene goes into the page.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PageOptions {
    /// Points over all cloud layers; larger clouds are thinned by an even stride (and say so).
    pub max_points: usize,
    /// Triangles per mesh; larger meshes are clustered for display.
    pub max_faces: usize,
    /// Height of the canvas (CSS pixels).
    pub height_px: u32,
}

impl Default for PageOptions {
    fn default() -> Self {
        PageOptions {
            max_points: 300_000,
            max_faces: 200_000,
            height_px: 560,
        }
    }
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn f32s(values: impl Iterator<Item = f64>) -> String {
    let mut out = Vec::new();
    for v in values {
        out.extend_from_slice(&(v as f32).to_le_bytes());
    }
    b64(&out)
}

fn positions(points: &[Point3], origin: &Point3) -> String {
    f32s(
        points
            .iter()
            .flat_map(|p| (p - origin).iter().copied().collect::<Vec<_>>()),
    )
}

/// Every position a scene holds.
fn all_points(scene: &Scene) -> impl Iterator<Item = Point3> + '_ {
    scene
        .layers
        .iter()
        .flat_map(|l| -> Box<dyn Iterator<Item = Point3>> {
            match &l.shape {
                Shape::Points { points, .. } => Box::new(points.iter().copied()),
                Shape::Mesh { mesh, .. } => Box::new(mesh.vertices.iter().copied()),
                Shape::Markers { points, .. } => Box::new(points.iter().map(|(_, p)| *p)),
                Shape::Lines { segments, .. } => Box::new(segments.iter().flatten().copied()),
            }
        })
}

/// The scene as the JSON the viewer reads.
pub fn scene_json(scene: &Scene, opts: &PageOptions) -> Result<Value> {
    // a bad mesh says what is wrong with it before the scene is found empty for want of it
    for l in &scene.layers {
        if let Shape::Mesh { mesh, .. } = &l.shape {
            mesh.validate(&format!("view layer {}", l.name))?;
        }
    }
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for p in all_points(scene) {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(
                "view",
                format!("a non-finite position {p:?} in the scene"),
            ));
        }
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    if lo.x > hi.x {
        return Err(Error::invalid(
            "view",
            "the scene is empty: nothing to show",
        ));
    }
    let origin = nalgebra::center(&lo, &hi);
    let budget = point_budget(scene, opts.max_points);
    // the view opens on the surfaces and clouds, not on cameras a metre away
    let (mut flo, mut fhi) = (lo, hi);
    let solid = scene
        .layers
        .iter()
        .filter(|l| !matches!(l.shape, Shape::Lines { .. }));
    let mut any = false;
    for p in solid.flat_map(|l| -> Box<dyn Iterator<Item = &Point3>> {
        match &l.shape {
            Shape::Points { points, .. } => Box::new(points.iter()),
            Shape::Mesh { mesh, .. } => Box::new(mesh.vertices.iter()),
            Shape::Markers { points, .. } => Box::new(points.iter().map(|(_, p)| p)),
            Shape::Lines { .. } => Box::new(std::iter::empty()),
        }
    }) {
        if !any {
            (flo, fhi, any) = (*p, *p, true);
        }
        flo = flo.inf(p);
        fhi = fhi.sup(p);
    }
    let focus = nalgebra::center(&flo, &fhi) - origin;
    let mut layers = Vec::new();
    for (l, keep) in scene.layers.iter().zip(&budget) {
        let mut v = json!({ "name": l.name, "visible": l.visible });
        match &l.shape {
            Shape::Points {
                points,
                paint,
                size_px,
                full,
            } => {
                let idx = stride(points.len(), *keep);
                let shown: Vec<Point3> = idx.iter().map(|&i| points[i]).collect();
                v["kind"] = "points".into();
                v["positions"] = positions(&shown, &origin).into();
                v["count"] = shown.len().into();
                v["total"] = points.len().into();
                v["size"] = (*size_px).into();
                if let Some(f) = full {
                    v["full"] = f.clone().into();
                }
                match paint {
                    Paint::Uniform(rgb) => v["rgb"] = json!(rgb),
                    Paint::Rgb(c) => {
                        check_len(&l.name, "colours", c.len(), points.len())?;
                        let bytes: Vec<u8> = idx.iter().flat_map(|&i| c[i]).collect();
                        v["colors"] = b64(&bytes).into();
                    }
                    Paint::Signed {
                        name,
                        unit,
                        values,
                        range,
                    } => {
                        check_len(&l.name, "values", values.len(), points.len())?;
                        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
                            return Err(Error::invalid(
                                format!("view layer {}", l.name),
                                format!("{name} of point {i} is not finite"),
                            ));
                        }
                        if !(range.is_finite() && *range > 0.0) {
                            return Err(Error::invalid(
                                format!("view layer {}", l.name),
                                format!("colour range {range} must be positive"),
                            ));
                        }
                        v["values"] = f32s(idx.iter().map(|&i| values[i])).into();
                        v["valueName"] = name.clone().into();
                        v["unit"] = unit.clone().into();
                        v["range"] = (*range).into();
                    }
                }
            }
            Shape::Mesh { mesh, rgb } => {
                let m = cluster_mesh(mesh, opts.max_faces);
                let idx: Vec<u8> = m
                    .faces
                    .iter()
                    .flatten()
                    .flat_map(|i| i.to_le_bytes())
                    .collect();
                v["kind"] = "mesh".into();
                v["positions"] = positions(&m.vertices, &origin).into();
                v["count"] = m.vertices.len().into();
                v["indices"] = b64(&idx).into();
                v["triangles"] = m.faces.len().into();
                v["totalTriangles"] = mesh.faces.len().into();
                v["rgb"] = json!(rgb);
            }
            Shape::Markers { points, rgb } => {
                let pts: Vec<Point3> = points.iter().map(|(_, p)| *p).collect();
                v["kind"] = "markers".into();
                v["positions"] = positions(&pts, &origin).into();
                v["count"] = pts.len().into();
                v["labels"] = points
                    .iter()
                    .map(|(n, _)| n.clone())
                    .collect::<Vec<_>>()
                    .into();
                v["rgb"] = json!(rgb);
            }
            Shape::Lines { segments, rgb } => {
                let pts: Vec<Point3> = segments.iter().flatten().copied().collect();
                v["kind"] = "lines".into();
                v["positions"] = positions(&pts, &origin).into();
                v["count"] = pts.len().into();
                v["rgb"] = json!(rgb);
            }
        }
        layers.push(v);
    }
    Ok(json!({
        "frame": scene.frame,
        "origin": [origin.x, origin.y, origin.z],
        "extent": (hi - lo).norm(),
        "focus": [focus.x, focus.y, focus.z],
        "focusExtent": (fhi - flo).norm().max(1e-3),
        "layers": layers,
    }))
}

/// Points each layer keeps (non-cloud layers: all): the clouds shown on opening share
/// `max_points` in proportion to their sizes, and the hidden ones share what is left.
fn point_budget(scene: &Scene, max_points: usize) -> Vec<usize> {
    let size = |l: &super::Layer| match &l.shape {
        Shape::Points { points, .. } => Some(points.len()),
        _ => None,
    };
    let share = |visible: bool, budget: usize| -> (Vec<Option<usize>>, usize) {
        let total: usize = scene
            .layers
            .iter()
            .filter(|l| l.visible == visible)
            .filter_map(size)
            .sum();
        let kept: Vec<Option<usize>> = scene
            .layers
            .iter()
            .map(|l| {
                size(l).filter(|_| l.visible == visible).map(|n| {
                    if total <= budget {
                        n
                    } else {
                        (n as u128 * budget as u128 / total as u128) as usize
                    }
                })
            })
            .collect();
        let used = kept.iter().flatten().sum();
        (kept, used)
    };
    let (shown, used) = share(true, max_points);
    let (hidden, _) = share(false, max_points - used.min(max_points));
    scene
        .layers
        .iter()
        .zip(shown.iter().zip(&hidden))
        .map(|(l, (a, b))| a.or(*b).unwrap_or(l.shape.len()))
        .collect()
}

fn check_len(layer: &str, what: &str, n: usize, points: usize) -> Result<()> {
    if n == points {
        Ok(())
    } else {
        Err(Error::invalid(
            format!("view layer {layer}"),
            format!("{n} {what} for {points} points"),
        ))
    }
}

/// JSON that may sit inside a `<script>` element: `</` and `<!--` cannot end or open anything.
fn script_safe(v: &Value) -> String {
    v.to_string()
        .replace("</", "<\\/")
        .replace("<!--", "<\\!--")
}

/// The view's block: a container the viewer fills, and the scene's data. `caption` goes under.
pub fn fragment(scene: &Scene, caption: &str, opts: &PageOptions) -> Result<String> {
    let data = scene_json(scene, opts)?;
    Ok(format!(
        "<figure class=\"camreg-view-figure\"><div class=\"camreg-view\" style=\"height:{}px\">\
         <script type=\"application/json\" class=\"camreg-scene\">{}</script></div>\
         <figcaption>{}</figcaption></figure>\n",
        opts.height_px,
        script_safe(&data),
        escape(caption)
    ))
}

/// The viewer's style and script, once per page, after every view block.
pub fn viewer_script() -> String {
    format!("<style>{STYLE}</style>\n<script>\n{VIEWER_JS}\n</script>\n")
}

const STYLE: &str = ".camreg-view-figure{display:block;margin:1em 0}\
.camreg-view{position:relative;width:100%;border:1px solid #bbb;background:#f4f4f4;overflow:hidden}\
.camreg-view canvas{width:100%;height:100%;display:block;cursor:grab}\
.camreg-view .cv-panel{position:absolute;top:6px;left:6px;background:rgba(255,255,255,.85);\
padding:4px 8px;font:12px sans-serif;border-radius:3px;max-width:45%}\
.camreg-view .cv-pick{position:absolute;bottom:6px;left:6px;background:rgba(255,255,255,.9);\
padding:4px 8px;font:12px monospace;border-radius:3px}\
.camreg-view .cv-legend{position:absolute;top:6px;right:6px;background:rgba(255,255,255,.85);\
padding:4px 8px;font:12px sans-serif;border-radius:3px;text-align:center}\
.camreg-view .cv-bar{width:160px;height:10px;background:linear-gradient(90deg,#00f,#fff,#f00)}\
.camreg-view .cv-label{position:absolute;font:11px sans-serif;color:#000;pointer-events:none;\
text-shadow:0 0 3px #fff}\
.camreg-view .cv-error{padding:1em;color:#a00}";

/// A whole page holding one view (`camreg view`): the title, notes and the scene.
pub fn standalone(
    title: &str,
    notes: &[String],
    scene: &Scene,
    opts: &PageOptions,
) -> Result<String> {
    let mut h = String::new();
    h.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n\
         <link rel=\"icon\" href=\"data:,\">\n",
    );
    h.push_str(&format!("<title>{}</title>\n", escape(title)));
    h.push_str(
        "<style>body{font-family:sans-serif;margin:1em 2em;color:#222}</style>\n</head><body>\n",
    );
    h.push_str(&format!("<h1>{}</h1>\n", escape(title)));
    for n in notes {
        h.push_str(&format!("<p>{}</p>\n", escape(n)));
    }
    let opts = PageOptions {
        height_px: opts.height_px.max(640),
        ..*opts
    };
    h.push_str(&fragment(scene, &format!("frame: {}", scene.frame), &opts)?);
    h.push_str(&viewer_script());
    h.push_str(&format!(
        "<p><small>camreg {}: drag to orbit, right-drag or shift-drag to pan, wheel to zoom, \
         click a point to read it</small></p>\n</body></html>\n",
        env!("CARGO_PKG_VERSION")
    ));
    Ok(h)
}

/// HTML text escaping (shared with the reports).
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::uv_sphere;

    fn decode_f32(s: &str) -> Vec<f32> {
        let bytes = base64::engine::general_purpose::STANDARD.decode(s).unwrap();
        bytes
            .chunks(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn positions_round_trip_about_the_centre() {
        let mut s = Scene::new("base");
        let pts = vec![
            Point3::new(1000.0, 0.0, 0.0),
            Point3::new(1000.5, 1.25, -3.0),
        ];
        s.points("p", pts.clone(), Paint::Uniform([1, 2, 3]));
        let v = scene_json(&s, &PageOptions::default()).unwrap();
        let o: Vec<f64> = serde_json::from_value(v["origin"].clone()).unwrap();
        let xyz = decode_f32(v["layers"][0]["positions"].as_str().unwrap());
        for (i, p) in pts.iter().enumerate() {
            for k in 0..3 {
                assert!((f64::from(xyz[3 * i + k]) + o[k] - p[k]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn clouds_are_thinned_to_the_budget_with_their_values() {
        let mut s = Scene::new("CT");
        let n = 1000;
        let pts: Vec<Point3> = (0..n).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        let values: Vec<f64> = (0..n).map(|i| i as f64 / 100.0).collect();
        s.points(
            "d",
            pts,
            Paint::Signed {
                name: "d".into(),
                unit: "mm".into(),
                values,
                range: 1.0,
            },
        );
        let opts = PageOptions {
            max_points: 250,
            ..Default::default()
        };
        let v = scene_json(&s, &opts).unwrap();
        let l = &v["layers"][0];
        assert_eq!(l["count"], 250);
        assert_eq!(l["total"], 1000);
        let xyz = decode_f32(l["positions"].as_str().unwrap());
        let d = decode_f32(l["values"].as_str().unwrap());
        let o = v["origin"][0].as_f64().unwrap();
        // each value stays with its point: x/100
        for i in 0..250 {
            let x = f64::from(xyz[3 * i]) + o;
            assert!((f64::from(d[i]) - x / 100.0).abs() < 1e-5);
        }
    }

    #[test]
    fn shown_clouds_come_first_in_the_budget() {
        let line =
            |n: usize| -> Vec<Point3> { (0..n).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect() };
        let mut s = Scene::new("CT");
        s.points("near", line(300), Paint::Uniform([0; 3]));
        s.points("far", line(900), Paint::Uniform([0; 3]));
        s.last().unwrap().visible = false;
        s.points("mark", line(100), Paint::Uniform([0; 3]));
        assert_eq!(point_budget(&s, 1000), vec![300, 600, 100]);
        assert_eq!(point_budget(&s, 200), vec![150, 0, 50]);
        assert_eq!(point_budget(&s, 10_000), vec![300, 900, 100]);
    }

    #[test]
    fn bad_scenes_are_errors() {
        let empty = Scene::new("CT");
        assert!(scene_json(&empty, &PageOptions::default())
            .unwrap_err()
            .to_string()
            .contains("empty"));
        let mut s = Scene::new("CT");
        s.points(
            "p",
            vec![Point3::new(f64::NAN, 0.0, 0.0)],
            Paint::Uniform([0; 3]),
        );
        assert!(scene_json(&s, &PageOptions::default()).is_err());
        let mut s = Scene::new("CT");
        s.points("p", vec![Point3::origin()], Paint::Rgb(vec![]));
        assert!(scene_json(&s, &PageOptions::default())
            .unwrap_err()
            .to_string()
            .contains("0 colours for 1 points"));
        let mut s = Scene::new("CT");
        s.mesh("m", crate::mesh::TriangleMesh::default(), [0; 3]);
        assert!(scene_json(&s, &PageOptions::default())
            .unwrap_err()
            .to_string()
            .contains("no triangles"));
    }

    #[test]
    fn labels_cannot_close_the_script() {
        let mut s = Scene::new("CT");
        s.markers(
            "t",
            vec![("</script><b>x".into(), Point3::origin())],
            [0; 3],
        );
        s.mesh("m", uv_sphere(Point3::origin(), 5.0, 4, 8), [0; 3]);
        let h = fragment(&s, "c", &PageOptions::default()).unwrap();
        assert_eq!(h.matches("</script>").count(), 1, "{h}");
    }
}
