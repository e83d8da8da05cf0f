//! `camreg igtl send|listen`: OpenIGTLink messages to and from 3D Slicer, PLUS or a robot.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use camreg::igtl::{self, net, Body, Message};
use camreg::io::{atomic_write, check_output, Surface, Unit};

pub const EXAMPLE: &str = "Examples:
  camreg igtl listen --port 18944 --count 2 --out messages.jsonl
  camreg igtl send --host 127.0.0.1 --port 18944 --device Registration --transform result.json --key T_base_ct
  camreg igtl send --host 127.0.0.1 --port 18944 --device Command --string 'hello'";

#[derive(Debug, Subcommand)]
pub enum IgtlCommand {
    /// Send TRANSFORM, STRING, POLYDATA and IMAGE messages (on one connection, in that order).
    Send(SendArgs),
    /// Receive messages and write them as JSON lines.
    Listen(ListenArgs),
}

#[derive(Debug, Args)]
pub struct SendArgs {
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    #[arg(long, default_value_t = 18944)]
    port: u16,
    /// Device name (up to 20 bytes).
    #[arg(long)]
    device: String,
    /// JSON file with a 4x4 row-major matrix under "matrix", or a camreg result (see --key).
    #[arg(long, required_unless_present_any = ["string", "polydata", "image"])]
    transform: Option<PathBuf>,
    /// Key of the matrix in a camreg result file (default: "matrix", else the only or first T_* key).
    #[arg(long)]
    key: Option<String>,
    #[arg(long)]
    string: Option<String>,
    /// Device name of the STRING when both are sent (default: --device).
    #[arg(long)]
    string_device: Option<String>,
    /// A cloud or mesh file (PLY, PCD, STL, OBJ) sent as POLYDATA: a mesh's triangles as
    /// polygons, a cloud's points as vertices, with a point scalar of the cloud (--scalar, or
    /// its first one), float32 mm.
    #[arg(long)]
    polydata: Option<PathBuf>,
    /// Unit of the --polydata file.
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    unit: Unit,
    /// Device name of the POLYDATA (default: --device; Slicer keeps one node per name).
    #[arg(long, requires = "polydata")]
    polydata_device: Option<String>,
    /// Name of the cloud's point scalar to send (e.g. distance_to_skin_mm).
    #[arg(long, requires = "polydata")]
    scalar: Option<String>,
    /// A capture folder: its frame --frame is sent as IMAGE (the colour frame, RGB uint8, or
    /// with --depth the depth frame, uint16), placed where the camera saw it: on the plane
    /// --image-distance-mm in front of the camera at its pose T_base_cam, one pixel
    /// distance/fx wide.
    #[arg(long)]
    image: Option<PathBuf>,
    #[arg(long, default_value_t = 0, requires = "image")]
    frame: usize,
    #[arg(long, requires = "image")]
    depth: bool,
    #[arg(long, default_value_t = 300.0, requires = "image")]
    image_distance_mm: f64,
    /// Device name of the IMAGE (default: --device).
    #[arg(long, requires = "image")]
    image_device: Option<String>,
    /// Send header version 2 (OpenIGTLink v3, with an extended header).
    #[arg(long)]
    v2_header: bool,
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
    /// Send a registration result that is not a consistent `ok` (logged).
    #[arg(long)]
    force_unverified: bool,
}

#[derive(Debug, Args)]
pub struct ListenArgs {
    #[arg(long, default_value_t = 18944)]
    port: u16,
    /// Address to listen on (127.0.0.1 keeps it local).
    #[arg(long, default_value = "127.0.0.1")]
    bind: String,
    /// Stop after this many messages.
    #[arg(long)]
    count: Option<usize>,
    /// Stop after this many seconds.
    #[arg(long)]
    timeout_s: Option<f64>,
    /// Largest body accepted (bytes).
    #[arg(long, default_value_t = igtl::DEFAULT_MAX_BODY)]
    max_body: u64,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn run(c: IgtlCommand) -> Result<i32> {
    match c {
        IgtlCommand::Send(a) => send(a),
        IgtlCommand::Listen(a) => listen(a),
    }
}

/// The matrix to send: "matrix", the given key, or the only / first `T_*` key. A camreg
/// registration result passes the safety gate first ([`camreg::register::gate`]).
fn read_matrix(
    path: &std::path::Path,
    key: Option<&str>,
    force_unverified: bool,
) -> Result<[[f64; 4]; 4]> {
    let v = camreg::io::json::read_value(path)?;
    if camreg::register::gate::is_registration(&v) {
        camreg::register::gate::require(
            &v,
            &path.display().to_string(),
            "send this registration",
            force_unverified,
        )?;
    }
    let key = match key {
        Some(k) => k.to_string(),
        None if v.get("matrix").is_some() => "matrix".to_string(),
        None => {
            let mut keys: Vec<&String> = v
                .as_object()
                .map(|o| o.keys().filter(|k| k.starts_with("T_")).collect())
                .unwrap_or_default();
            keys.sort();
            match keys.first() {
                Some(k) => {
                    if keys.len() > 1 {
                        tracing::info!(
                            "{}: sending {k} (of {}); choose with --key",
                            path.display(),
                            keys.len()
                        );
                    }
                    k.to_string()
                }
                None => bail!("{}: no \"matrix\" and no T_* key", path.display()),
            }
        }
    };
    // Checked as a rigid transform, but sent as written: re-deriving it from a quaternion
    // would change the last bits.
    let what = format!("{} \"{key}\"", path.display());
    let value = v
        .get(&key)
        .with_context(|| format!("{}: no \"{key}\"", path.display()))?;
    camreg::io::json::iso_from_value(value, &what)?;
    let rows: Vec<[f64; 4]> = match value {
        serde_json::Value::Array(r) if r.len() == 4 => serde_json::from_value(value.clone())?,
        _ => serde_json::from_value::<Vec<f64>>(value.clone())?
            .chunks(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect(),
    };
    rows.try_into()
        .map_err(|_| anyhow::anyhow!("{what}: not a 4x4 matrix"))
}

/// A cloud or mesh file as a POLYDATA body.
fn polydata(path: &std::path::Path, unit: Unit, scalar: Option<&str>) -> Result<igtl::PolyData> {
    let surface = camreg::io::read_surface(path, unit)
        .with_context(|| format!("reading --polydata {}", path.display()))?;
    Ok(match &surface {
        Surface::Mesh(m) => {
            if let Some(s) = scalar {
                bail!(
                    "--scalar {s}: {} is a mesh, which has no point scalars",
                    path.display()
                );
            }
            m.validate(&path.display().to_string())?;
            igtl::PolyData::of(&m.vertices, &m.faces, None)
        }
        Surface::Cloud(c) => {
            c.require_points(&path.display().to_string(), 1)?;
            let chosen = match scalar {
                Some(s) => Some(c.scalars.iter().find(|(n, _)| n == s).with_context(|| {
                    let names: Vec<&str> = c.scalars.iter().map(|(n, _)| n.as_str()).collect();
                    format!(
                        "{}: no point scalar {s:?} (it has {names:?})",
                        path.display()
                    )
                })?),
                None => c.scalars.first(),
            };
            igtl::PolyData::of(
                &c.points,
                &[],
                chosen.map(|(n, v)| (n.as_str(), v.as_slice())),
            )
        }
    })
}

/// Frame `i` of a capture as an IMAGE body placed in the base frame.
fn image_of_frame(
    dir: &std::path::Path,
    i: usize,
    depth: bool,
    distance_mm: f64,
) -> Result<igtl::Image> {
    let cap = camreg::capture::Capture::open(dir)
        .with_context(|| format!("opening capture {}", dir.display()))?;
    let n = cap.manifest.frames.len();
    let frame = cap
        .manifest
        .frames
        .get(i)
        .with_context(|| format!("--frame {i}: {} has {n} frames", dir.display()))?;
    if !(distance_mm.is_finite() && distance_mm > 0.0) {
        bail!("--image-distance-mm must be a positive length, got {distance_mm}");
    }
    let file = if depth { &frame.depth } else { &frame.rgb };
    let file = file.as_ref().with_context(|| {
        format!(
            "{} frame {i} has no {} image",
            dir.display(),
            if depth { "depth" } else { "colour" }
        )
    })?;
    let path = dir.join(file);
    let img = image::open(&path).with_context(|| format!("reading {}", path.display()))?;
    let (w, h) = (img.width(), img.height());
    let (w16, h16) = (u16::try_from(w), u16::try_from(h));
    let (Ok(w16), Ok(h16)) = (w16, h16) else {
        bail!(
            "{}: {w}×{h} is larger than IMAGE's 65535 pixels a side",
            path.display()
        );
    };
    let (components, scalar_type, data) = if depth {
        let d = img.to_luma16();
        let bytes = d.as_raw().iter().flat_map(|v| v.to_le_bytes()).collect();
        (1, igtl::image::UINT16, bytes)
    } else {
        (3, igtl::image::UINT8, img.to_rgb8().into_raw())
    };
    let base_from_cam = cap.base_from_cam(i)?;
    let pixel_mm = distance_mm / cap.manifest.intrinsics.fx;
    Ok(igtl::Image::frame(
        w16,
        h16,
        components,
        scalar_type,
        data,
        base_from_cam.iso(),
        pixel_mm,
        distance_mm,
        igtl::image::RAS,
    ))
}

fn send(a: SendArgs) -> Result<i32> {
    let mut bodies = Vec::new();
    if let Some(p) = &a.transform {
        bodies.push((
            a.device.clone(),
            Body::transform(&read_matrix(p, a.key.as_deref(), a.force_unverified)?),
        ));
    }
    if let Some(s) = &a.string {
        bodies.push((
            a.string_device.clone().unwrap_or_else(|| a.device.clone()),
            Body::string(s),
        ));
    }
    if let Some(p) = &a.polydata {
        bodies.push((
            a.device.clone(),
            Body::PolyData(polydata(p, a.unit, a.scalar.as_deref())?),
        ));
    }
    if let Some(dir) = &a.image {
        bodies.push((
            a.image_device.clone().unwrap_or_else(|| a.device.clone()),
            Body::Image(image_of_frame(dir, a.frame, a.depth, a.image_distance_mm)?),
        ));
    }
    if let Some((d, _)) = bodies.iter().find(|(d, _)| d.len() > 20) {
        bail!("device name `{d}` is longer than the protocol's 20 bytes");
    }
    if bodies.is_empty() {
        bail!("give --transform, --string, --polydata or --image");
    }
    let mut stream = net::connect(
        &a.host,
        a.port,
        camreg::limits::wait("timeout-s", a.timeout_s)?,
    )?;
    for (device, body) in bodies {
        let mut m = Message::new(&device, body);
        if a.v2_header {
            m.header_version = 2;
        }
        net::send(&mut stream, &m)?;
        println!(
            "sent {} \"{device}\" to {}:{}",
            m.body.kind(),
            a.host,
            a.port
        );
    }
    Ok(0)
}

/// One message as a JSON object (the `listen` output line).
pub fn message_json(m: &Message) -> serde_json::Value {
    let mut o = json!({
        "type": m.body.kind(),
        "device": m.device,
        "timestamp": m.timestamp.as_secs_f64(),
        "header_version": m.header_version,
    });
    let body = match &m.body {
        Body::Transform(_) => json!({"matrix": m.body.matrix()}),
        Body::String { encoding, text } => json!({"string": text, "encoding": encoding}),
        Body::Position {
            position,
            quaternion,
        } => json!({"position": position, "quaternion": quaternion}),
        Body::Status {
            code,
            subcode,
            error_name,
            message,
        } => {
            json!({"code": code, "subcode": subcode, "error_name": error_name, "message": message})
        }
        Body::Point(p) => json!({"points": p.iter().map(|e| json!({
            "name": e.name, "group": e.group, "rgba": e.rgba, "position": e.position,
            "diameter": e.diameter, "owner": e.owner,
        })).collect::<Vec<_>>()}),
        Body::PolyData(p) => json!({
            "points": p.points, "vertices": p.vertices, "lines": p.lines, "polygons": p.polygons,
            "triangle_strips": p.strips,
            "attributes": p.attributes.iter().map(|a| json!({
                "name": a.name, "kind": a.kind, "components": a.components, "values": a.values,
            })).collect::<Vec<_>>(),
        }),
        Body::Image(i) => {
            use base64::Engine as _;
            json!({
                "components": i.components, "scalar_type": i.scalar_type, "endian": i.endian,
                "coordinates": i.coordinates, "size": i.size, "matrix": i.matrix,
                "subvolume_offset": i.subvolume_offset, "subvolume_size": i.subvolume_size,
                "pixels_base64": base64::engine::general_purpose::STANDARD.encode(&i.data),
            })
        }
        Body::Other { content, .. } => json!({"body_bytes": content.len()}),
    };
    for (k, v) in body.as_object().into_iter().flatten() {
        o[k] = v.clone();
    }
    if !m.metadata.is_empty() {
        o["metadata"] = m
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), json!(v)))
            .collect::<serde_json::Map<_, _>>()
            .into();
    }
    o
}

fn listen(a: ListenArgs) -> Result<i32> {
    check_output(&a.out, a.force)?;
    let wait = a
        .timeout_s
        .map(|s| camreg::limits::wait("timeout-s", s))
        .transpose()?;
    let listener = std::net::TcpListener::bind((a.bind.as_str(), a.port))
        .with_context(|| format!("cannot listen on {}:{}", a.bind, a.port))?;
    tracing::info!("listening on {}:{}", a.bind, a.port);
    let deadline = wait.map(|w| Instant::now() + w);
    let mut lines = Vec::new();
    let report = net::listen(&listener, a.count, deadline, a.max_body, |m| {
        tracing::info!("received {} \"{}\"", m.body.kind(), m.device);
        lines.push(message_json(&m).to_string());
    })?;
    let text = lines.iter().map(|l| format!("{l}\n")).collect::<String>();
    atomic_write(&a.out, a.force, |w| {
        std::io::Write::write_all(w, text.as_bytes()).map_err(|e| camreg::Error::io(&a.out, e))
    })?;
    println!(
        "{} messages -> {}{}{}",
        report.received,
        a.out.display(),
        if report.rejected.is_empty() {
            String::new()
        } else {
            format!(", {} rejected", report.rejected.len())
        },
        if report.timed_out { " (timed out)" } else { "" }
    );
    match a.count {
        Some(c) if report.received < c => {
            // a non-zero exit says why, in one line
            Ok(super::not_ok(
                "igtl listen",
                format!(
                    "{} of {c} messages received: {}",
                    report.received,
                    if report.timed_out {
                        format!("--timeout-s {} ran out", a.timeout_s.unwrap_or_default())
                    } else {
                        "the sender closed the connection".to_string()
                    }
                ),
            ))
        }
        _ => Ok(0),
    }
}
