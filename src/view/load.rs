//! The scene of files camreg reads, as `camreg view` shows them: clouds, meshes, CT volumes (their
//! skin), point lists, capture folders (their cameras) and registration results.
//!
//! Frames: with a registration result (`result.json`, or a folder holding one) among the inputs,
//! the scene is in CT: meshes, volumes and point lists are taken as CT (LPS), clouds and
//! captures as base and moved in by the result's `T_ct_base`, and clouds are coloured by their
//! signed distance to the first mesh. Without one, every file is shown as its coordinates are.

use std::path::{Path, PathBuf};

use super::{Paint, Scene, SKIN_RGB};
use crate::capture::Capture;
use crate::cloud::PointCloud;
use crate::geometry::{Iso3, Point3};
use crate::io::{Surface, Unit};
use crate::mesh::{Bvh, TriangleMesh};
use crate::{Error, Result};

/// How `camreg view` reads its inputs.
#[derive(Debug, Clone, Copy)]
pub struct LoadOptions {
    /// Unit of cloud and mesh files.
    pub unit: Unit,
    /// Skin iso-level for CT volumes (HU).
    pub skin_threshold: f32,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            unit: Unit::Mm,
            skin_threshold: -500.0,
        }
    }
}

/// One input, read.
enum Item {
    Cloud(String, PathBuf, PointCloud),
    Mesh(String, TriangleMesh),
    Points(String, Vec<(String, Point3)>),
    Capture(String, Box<Capture>),
    Result(PathBuf, Iso3),
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn lower(p: &Path) -> String {
    name_of(p).to_ascii_lowercase()
}

/// A result file's `T_ct_base`, and the inputs it names (`cloud`, `capture`, `ct`), resolved
/// beside it when not found as given.
fn read_result(path: &Path) -> Result<(Iso3, Vec<PathBuf>)> {
    let v = crate::io::json::read_value(path)?;
    let t = crate::io::json::transform_of(&v, path, "T_ct_base")
        .or_else(|_| crate::io::json::transform_of(&v, path, "T_base_ct").map(|t| t.inverse()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let named = ["capture", "cloud", "ct"]
        .iter()
        .filter_map(|k| v.get(*k).and_then(|s| s.as_str()))
        .map(PathBuf::from)
        .filter_map(|p| {
            if p.exists() {
                Some(p)
            } else {
                let beside = dir.join(&p);
                beside.exists().then_some(beside)
            }
        })
        .collect();
    Ok((t, named))
}

fn read_item(path: &Path, opts: &LoadOptions, out: &mut Vec<Item>) -> Result<()> {
    let name = lower(path);
    if !path.exists() {
        return Err(Error::invalid(
            path.display().to_string(),
            "no such file or folder",
        ));
    }
    if path.is_dir() && path.join("result.json").is_file() {
        read_item(&path.join("result.json"), opts, out)?;
        if path.join("manifest.json").is_file()
            && !out.iter().any(|i| matches!(i, Item::Capture(..)))
        {
            let cap = Capture::open(path)?;
            out.push(Item::Capture(name_of(path), Box::new(cap)));
        }
        return Ok(());
    }
    if path.is_dir() && path.join("manifest.json").is_file() {
        out.push(Item::Capture(name_of(path), Box::new(Capture::open(path)?)));
        return Ok(());
    }
    if name == "manifest.json" {
        let dir = path.parent().unwrap_or(Path::new("."));
        out.push(Item::Capture(name_of(dir), Box::new(Capture::open(dir)?)));
        return Ok(());
    }
    if name.ends_with(".json") && !name.ends_with(".mrk.json") {
        let (t, named) = read_result(path)?;
        out.push(Item::Result(path.to_path_buf(), t));
        for p in named {
            read_item(&p, opts, out)?;
        }
        return Ok(());
    }
    if name.ends_with(".mrk.json") || name.ends_with(".csv") {
        let pts = crate::io::points::read_points(path)?;
        out.push(Item::Points(
            name_of(path),
            pts.into_iter().map(|p| (p.name, p.position)).collect(),
        ));
        return Ok(());
    }
    if crate::ct::is_volume_path(path) {
        let skin = crate::ct::skin::read_skin(path, opts.skin_threshold)?;
        out.push(Item::Mesh(format!("{} skin", name_of(path)), skin));
        return Ok(());
    }
    match crate::io::read_surface(path, opts.unit)? {
        Surface::Mesh(m) => out.push(Item::Mesh(name_of(path), m)),
        Surface::Cloud(c) => out.push(Item::Cloud(name_of(path), path.to_path_buf(), c)),
    }
    Ok(())
}

/// A cloud's own paint: its colours, else a signed scalar it carries (a distance), else grey.
fn own_paint(c: &PointCloud) -> Paint {
    if let Some(cs) = &c.colors {
        return Paint::Rgb(cs.clone());
    }
    if let Some((name, values)) = c.scalars.iter().find(|(n, _)| n.contains("dist")) {
        let mut abs: Vec<f64> = values
            .iter()
            .map(|v| v.abs())
            .filter(|v| v.is_finite())
            .collect();
        abs.sort_by(f64::total_cmp);
        let range = abs
            .get(abs.len() * 95 / 100)
            .copied()
            .unwrap_or(1.0)
            .max(1e-3);
        if values.iter().all(|v| v.is_finite()) {
            return Paint::Signed {
                name: name.clone(),
                unit: "mm".into(),
                values: values.clone(),
                range,
            };
        }
    }
    Paint::Uniform([60, 110, 200])
}

/// The scene of `paths`, in the frame the module doc describes. A cloud layer's `full` holds the
/// path of the file it came from (the caller turns it into a link).
pub fn scene_of(paths: &[PathBuf], opts: &LoadOptions) -> Result<Scene> {
    if paths.is_empty() {
        return Err(Error::invalid("view", "no file to show"));
    }
    let mut items = Vec::new();
    for p in paths {
        read_item(p, opts, &mut items)?;
    }
    // surfaces first: they are drawn under the clouds and listed first
    items.sort_by_key(|i| !matches!(i, Item::Mesh(..)));
    let result = items.iter().find_map(|i| match i {
        Item::Result(p, t) => Some((p.clone(), *t)),
        _ => None,
    });
    let ct_from_base = result.as_ref().map(|r| r.1);
    let mut s = Scene::new(if result.is_some() {
        "CT (LPS)"
    } else {
        "file coordinates"
    });
    let skin = items.iter().find_map(|i| match i {
        Item::Mesh(_, m) => Some(m),
        _ => None,
    });
    let bvh = match (ct_from_base, skin) {
        (Some(_), Some(m)) => Some(Bvh::new(m)?),
        _ => None,
    };
    let mut first_mesh = true;
    for item in &items {
        match item {
            Item::Mesh(name, m) => {
                let rgb = if first_mesh {
                    SKIN_RGB
                } else {
                    [150, 170, 200]
                };
                first_mesh = false;
                s.mesh(name.clone(), m.clone(), rgb);
            }
            Item::Cloud(name, path, c) => {
                match (ct_from_base, &bvh) {
                    (Some(t), Some(b)) => {
                        let moved: Vec<Point3> = c.points.iter().map(|p| t * p).collect();
                        let n = s.signed_distance_points(name.clone(), &moved, b, 10.0, 1.0);
                        let far: Vec<Point3> = moved
                            .iter()
                            .filter(|p| b.closest(p, 10.0).is_none())
                            .copied()
                            .collect();
                        tracing::info!(
                            "{name}: {n} points within 10 mm of the skin, {} farther",
                            far.len()
                        );
                        if !far.is_empty() {
                            s.points(
                                format!("{name}: over 10 mm from the skin"),
                                far,
                                Paint::Uniform([90, 90, 90]),
                            );
                            if let Some(l) = s.last() {
                                l.visible = false;
                            }
                        }
                    }
                    (t, _) => {
                        let t = t.unwrap_or_else(Iso3::identity);
                        let moved: Vec<Point3> = c.points.iter().map(|p| t * p).collect();
                        s.points(name.clone(), moved, own_paint(c));
                    }
                }
                // the whole cloud, for when the page thins it
                let layer = s.layers.iter_mut().rev().find(|l| &l.name == name);
                if let Some(super::Layer {
                    shape: super::Shape::Points { full, .. },
                    ..
                }) = layer
                {
                    *full = Some(
                        path.canonicalize()
                            .unwrap_or_else(|_| path.clone())
                            .display()
                            .to_string(),
                    );
                }
            }
            Item::Points(name, pts) => {
                s.markers(name.clone(), pts.clone(), [230, 120, 0]);
            }
            Item::Capture(name, cap) => {
                let t = ct_from_base.unwrap_or_else(Iso3::identity);
                let cams: Vec<(Iso3, crate::camera::Intrinsics)> = (0..cap.base_from_flange.len())
                    .filter_map(|i| cap.base_from_cam(i).ok())
                    .map(|c| (t * c.iso(), cap.manifest.intrinsics))
                    .collect();
                if cams.is_empty() {
                    // no hand-eye: the flange origins are all that is known
                    let flanges = cap
                        .base_from_flange
                        .iter()
                        .enumerate()
                        .map(|(i, f)| {
                            (
                                format!("flange {i}"),
                                t * Point3::from(f.iso().translation.vector),
                            )
                        })
                        .collect();
                    s.markers(
                        format!("{name}: flange poses (no T_flange_cam)"),
                        flanges,
                        [30, 30, 30],
                    );
                } else {
                    s.frusta(format!("{name}: cameras"), &cams, 40.0);
                }
            }
            Item::Result(..) => {}
        }
    }
    if s.is_empty() {
        return Err(Error::invalid("view", "the inputs hold nothing to draw"));
    }
    if let Some((p, _)) = &result {
        if bvh.is_none() && items.iter().any(|i| matches!(i, Item::Cloud(..))) {
            tracing::warn!(
                "{}: no CT mesh or volume among the inputs; the cloud is moved into CT but not \
                 coloured by distance",
                p.display()
            );
        }
    }
    Ok(s)
}
