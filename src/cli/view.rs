//! `camreg view`: any cloud, mesh, CT, point list, capture or registration result in the
//! interactive 3D viewer, written as one offline page or served on loopback.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use camreg::io::Unit;
use camreg::view::load::{scene_of, LoadOptions};
use camreg::view::page::{standalone, PageOptions};
use camreg::view::{serve, Shape};

pub const EXAMPLE: &str = "Examples:
  camreg view head.ply                              # writes head.view.html, prints its path
  camreg view out/result.json out/head.ply out/ct.nii.gz -o registration.html
  camreg view captures/demo --serve 127.0.0.1:8080  # the capture's cameras, served

With a registration result among the inputs the scene is in CT: meshes, volumes and point lists
are CT, clouds and captures are moved in from base by T_ct_base and coloured by their signed
distance to the first mesh. A folder holding result.json brings the cloud and CT it names.";

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Files or folders: clouds and meshes (.ply, .pcd, .stl, .obj), CT volumes (their skin),
    /// points (.csv, .mrk.json), capture folders, registration results (result.json).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// The page to write (default: beside the first input, `NAME.view.html`).
    #[arg(long, short, conflicts_with = "serve")]
    out: Option<PathBuf>,
    /// Serve the page on HOST:PORT instead of writing it (port 0 picks one; loopback only
    /// unless you name another address).
    #[arg(long)]
    serve: Option<String>,
    /// Unit of cloud and mesh files.
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    unit: Unit,
    /// Skin iso-level of CT volumes (HU).
    #[arg(long, default_value_t = -500.0, allow_negative_numbers = true)]
    skin_threshold: f32,
    /// Points drawn at most; larger clouds are thinned evenly, the full file linked.
    #[arg(long, default_value_t = 300_000)]
    max_points: usize,
    /// Title of the page.
    #[arg(long)]
    title: Option<String>,
    #[arg(long)]
    force: bool,
}

pub fn run(a: ViewArgs) -> Result<i32> {
    if a.max_points == 0 || a.max_points > camreg::limits::MAX_POINTS {
        bail!(
            "--max-points {}: expected 1 to {}",
            a.max_points,
            camreg::limits::MAX_POINTS
        );
    }
    let out = match (&a.out, &a.serve) {
        (Some(o), _) => Some(o.clone()),
        (None, None) => {
            let first = &a.inputs[0];
            let stem = first
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "view".into());
            let dir = if first.is_dir() {
                first.clone()
            } else {
                first.parent().map(PathBuf::from).unwrap_or_default()
            };
            Some(dir.join(format!("{}.view.html", stem.trim_end_matches(".json"))))
        }
        (None, Some(_)) => None,
    };
    if let Some(o) = &out {
        camreg::io::check_output(o, a.force)?;
    }
    let mut scene = scene_of(
        &a.inputs,
        &LoadOptions {
            unit: a.unit,
            skin_threshold: a.skin_threshold,
        },
    )
    .context("reading the inputs")?;
    // links to the whole clouds: file URLs on disk, routes of the server when serving
    let mut site = serve::Site::default();
    for (i, l) in scene.layers.iter_mut().enumerate() {
        if let Shape::Points { full: Some(f), .. } = &mut l.shape {
            if a.serve.is_some() {
                let route = format!("/full/{i}/{}", l.name);
                site.file(&route, PathBuf::from(&*f));
                *f = route;
            } else {
                *f = format!("file://{f}");
            }
        }
    }
    let title = a.title.clone().unwrap_or_else(|| {
        format!(
            "camreg view: {}",
            a.inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    });
    let opts = PageOptions {
        max_points: a.max_points,
        ..Default::default()
    };
    let html = standalone(&title, &[], &scene, &opts)?;
    tracing::info!("{}", camreg::view::summary(&scene));
    match (&out, &a.serve) {
        (Some(o), _) => {
            camreg::io::atomic_write(o, a.force, |w| {
                w.write_all(html.as_bytes())
                    .map_err(|e| camreg::Error::io("<output>", e))
            })?;
            println!("{}", o.display());
        }
        (None, Some(addr)) => {
            let server = serve::bind(addr)?;
            site.body("/", "text/html; charset=utf-8", html.into_bytes());
            println!("serving {}/ (Ctrl-C to stop)", serve::url_of(&server));
            use std::io::Write;
            std::io::stdout().flush().ok();
            serve::serve(&server, &site)?;
        }
        (None, None) => unreachable!("an output or a server"),
    }
    Ok(0)
}
