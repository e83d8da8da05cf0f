//! Capture folders from ROS bag recordings (`camreg capture --backend bag`): colour, depth and
//! camera info as an Intel RealSense records them — the SDK recorder's layout
//! (`/device_0/sensor_1/Color_0/image/data`, `…/info/camera_info`, stream extrinsics `…/tf/0`,
//! `…/option/Depth Units/value`) or realsense-ros's (`/camera/color/image_raw`,
//! `/camera/aligned_depth_to_color/image_raw`, `…/camera_info`) — with the robot's flange
//! poses from a timed log (what `camreg igtl listen` wrote while the camera recorded) or from a
//! pose topic in the same bag.
//!
//! A recording streams frames while the robot moves between stations; a capture wants one view
//! per station. A frame is kept when the flange stood still (within the pairing's motion limits)
//! over a window around its mid-exposure, and of the still frames of one station (poses within
//! `station_mm` / `station_deg` of the station's first) the one with the least motion is taken.
//! Depth not recorded in the colour camera's pixels is aligned to it (`align::align_depth`)
//! with the recorded stream extrinsics. The bag is read twice, front to back: once for stamps,
//! camera info and poses, once to decode only the frames kept.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::Serialize;

use super::align::align_depth;
use super::manifest::{self, Calibration, Frame, Manifest, Provenance};
use super::timing::{motion_within, nearest_sample_ns, pose_at, PairingOptions, TimedPose};
use crate::camera::Intrinsics;
use crate::geometry::pose::{Base, Flange};
use crate::geometry::{Iso3, Pose};
use crate::io::rosbag::{self, RosImage};
use crate::{Error, Result};

/// Where the flange poses come from.
#[derive(Debug, Clone)]
pub enum PoseSource {
    /// A timed log, already read (`timing::read_pose_log`).
    Log(Vec<TimedPose>),
    /// A `geometry_msgs/PoseStamped` or `TransformStamped` topic of the bag holding
    /// `T_base_flange`, translations in metres (ROS) scaled by `to_mm`.
    Topic { topic: String, to_mm: f64 },
}

/// How frames are chosen and what the topics are.
#[derive(Debug, Clone)]
pub struct BagOptions {
    /// Colour image topic; found by name when `None`.
    pub color_topic: Option<String>,
    /// Depth image topic; found by name when `None` (none in the bag: an RGB capture).
    pub depth_topic: Option<String>,
    /// Millimetres per depth count; from the recorded `Depth Units` option when `None`, else 1.
    pub depth_unit_mm: Option<f64>,
    /// Colour and depth frames further apart than this are not paired (ns).
    pub sync_ns: i64,
    /// Latency, exposure, largest gap to a robot sample and the motion that counts as moving.
    pub pairing: PairingOptions,
    /// The flange must have stood still over this window around the mid-exposure (ns).
    pub still_ns: i64,
    /// Poses further than this from a station's first pose start a new station (mm, degrees).
    pub station_mm: f64,
    pub station_deg: f64,
    /// Keep every still frame instead of one per station.
    pub all_frames: bool,
    /// The camera a stated intrinsics covariance is of (a `calibrate` output): the bag's colour
    /// camera must be it.
    pub camera: Option<Intrinsics>,
}

impl Default for BagOptions {
    fn default() -> Self {
        BagOptions {
            color_topic: None,
            depth_topic: None,
            depth_unit_mm: None,
            sync_ns: 15_000_000,
            pairing: PairingOptions::default(),
            still_ns: 200_000_000,
            station_mm: 1.0,
            station_deg: 0.5,
            all_frames: false,
            camera: None,
        }
    }
}

/// What an import found and did.
#[derive(Debug, Clone, Serialize)]
pub struct BagSummary {
    pub color_topic: String,
    pub color_info_topic: String,
    pub depth_topic: Option<String>,
    /// Depth re-projected into the colour camera (it was recorded by its own imager).
    pub depth_aligned_here: bool,
    pub depth_unit_mm: Option<f64>,
    pub color_frames: usize,
    pub skipped_no_depth: usize,
    pub skipped_no_pose: usize,
    pub skipped_moving: usize,
    pub stations: usize,
    pub kept: usize,
}

/// What the first pass keeps of the bag.
#[derive(Default)]
struct Scan {
    /// Header stamps of every image topic's messages, in bag order.
    images: BTreeMap<String, Vec<u64>>,
    /// First message of every camera-info, transform and Float32 topic.
    camera_info: BTreeMap<String, Vec<u8>>,
    transforms: BTreeMap<String, Vec<u8>>,
    floats: BTreeMap<String, Vec<u8>>,
    poses: Vec<TimedPose>,
}

fn scan(bag: &Path, poses: &PoseSource) -> Result<Scan> {
    let mut s = Scan::default();
    let pose_topic = match poses {
        PoseSource::Topic { topic, to_mm } => Some((topic.as_str(), *to_mm)),
        PoseSource::Log(_) => None,
    };
    let info = rosbag::read_bag(bag, |c, _, raw| {
        let first = |m: &mut BTreeMap<String, Vec<u8>>| {
            m.entry(c.topic.clone()).or_insert_with(|| raw.to_vec());
        };
        match c.msg_type.as_str() {
            "sensor_msgs/Image" => {
                let (_, stamp, _) = rosbag::Ros1::new(raw).header()?;
                s.images.entry(c.topic.clone()).or_default().push(stamp);
            }
            "sensor_msgs/CameraInfo" => first(&mut s.camera_info),
            "geometry_msgs/Transform" => first(&mut s.transforms),
            "std_msgs/Float32" => first(&mut s.floats),
            _ => {}
        }
        if let Some((topic, to_mm)) = pose_topic {
            if c.topic == topic {
                let (stamp, iso) = rosbag::decode_stamped_pose(&c.msg_type, raw)
                    .map_err(|e| Error::format(bag, format!("pose topic {topic}: {e}")))?;
                s.poses.push(TimedPose {
                    t_ns: stamp as i64,
                    pose: Pose::from_iso(scaled(&iso, to_mm)),
                });
            }
        }
        Ok(())
    })?;
    match poses {
        PoseSource::Log(p) => s.poses = p.clone(),
        PoseSource::Topic { topic, .. } if s.poses.is_empty() => {
            let topics: Vec<_> = info.connections.iter().map(|c| c.topic.as_str()).collect();
            return Err(Error::format(
                bag,
                format!(
                    "no messages on the pose topic {topic}; topics: {}",
                    topics.join(", ")
                ),
            ));
        }
        PoseSource::Topic { .. } => s.poses.sort_by_key(|p| p.t_ns),
    }
    Ok(s)
}

/// A transform with its translation scaled (metres → mm).
fn scaled(iso: &Iso3, to_mm: f64) -> Iso3 {
    let mut t = *iso;
    t.translation.vector *= to_mm;
    t
}

/// The one topic of `candidates` whose lower-cased name contains the first of `keys` that any
/// does; an error listing them when several match.
fn pick<'a>(
    candidates: &[&'a str],
    keys: &[&str],
    what: &str,
    flag: &str,
) -> Result<Option<&'a str>> {
    for key in keys {
        let hits: Vec<&str> = candidates
            .iter()
            .copied()
            .filter(|t| t.to_ascii_lowercase().contains(key))
            .collect();
        match hits.len() {
            0 => continue,
            1 => return Ok(Some(hits[0])),
            _ => {
                return Err(Error::invalid(
                    "bag",
                    format!(
                        "several {what} topics ({}): choose one with {flag}",
                        hits.join(", ")
                    ),
                ))
            }
        }
    }
    Ok(None)
}

/// The camera-info topic sharing the most leading name segments with an image topic.
fn info_topic_for<'a>(image: &str, infos: impl Iterator<Item = &'a String>) -> Option<&'a str> {
    let segs = |t: &str| {
        t.split('/')
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    let im = segs(image);
    let mut best: Option<(usize, &str)> = None;
    let mut tie = false;
    for t in infos {
        let n = im.iter().zip(segs(t)).take_while(|(a, b)| *a == b).count();
        if n == 0 {
            continue;
        }
        match best {
            Some((b, _)) if n < b => {}
            Some((b, _)) if n == b => tie = true,
            _ => {
                best = Some((n, t));
                tie = false;
            }
        }
    }
    (!tie).then_some(best?.1)
}

/// The stream prefix of an SDK-recorder image topic (`…/Color_0/image/data` → `…/Color_0`).
fn stream_prefix(image_topic: &str) -> &str {
    image_topic
        .strip_suffix("/image/data")
        .unwrap_or(image_topic)
}

/// A float option as recorded (an f32) read as the decimal it was set to, e.g. 0.0001.
fn f32_decimal(v: f32) -> f64 {
    format!("{v}").parse().unwrap_or(v as f64)
}

/// Index of the stamp in `sorted` nearest to `t`, if within `tol`.
fn nearest(sorted: &[(u64, usize)], t: u64, tol: i64) -> Option<usize> {
    let k = sorted.partition_point(|(s, _)| *s < t);
    [k.checked_sub(1), Some(k)]
        .into_iter()
        .flatten()
        .filter_map(|i| sorted.get(i))
        .map(|&(s, i)| ((s as i64 - t as i64).abs(), i))
        .filter(|(d, _)| *d <= tol)
        .min()
        .map(|(_, i)| i)
}

/// A colour frame chosen for the capture.
struct Chosen {
    color: usize,
    depth: Option<usize>,
    t_ns: u64,
    pose: Pose<Base, Flange>,
}

/// Writes a capture folder at `out` from a bag recording, with the hand-eye and uncertainty of
/// `calibration`. Existing outputs are refused unless `force`.
pub fn import_bag(
    bag: &Path,
    poses: &PoseSource,
    opts: &BagOptions,
    calibration: &Calibration,
    out: &Path,
    force: bool,
    quiet: bool,
) -> Result<(Manifest, BagSummary)> {
    crate::io::check_output(&out.join("manifest.json"), force)?;
    let s = scan(bag, poses)?;
    let image_topics: Vec<&str> = s.images.keys().map(String::as_str).collect();
    if image_topics.is_empty() {
        return Err(Error::format(bag, "no sensor_msgs/Image messages"));
    }
    let listed = image_topics.join(", ");
    let color = match &opts.color_topic {
        Some(t) => Some(t.as_str()),
        None => {
            let not_depth: Vec<&str> = image_topics
                .iter()
                .copied()
                .filter(|t| !t.to_ascii_lowercase().contains("depth"))
                .collect();
            pick(&not_depth, &["color", "rgb"], "colour", "--color-topic")?
        }
    }
    .ok_or_else(|| {
        Error::format(
            bag,
            format!("no colour image topic among {listed}: name it with --color-topic"),
        )
    })?;
    let color_stamps = s.images.get(color).ok_or_else(|| {
        Error::format(bag, format!("no images on {color}; image topics: {listed}"))
    })?;
    let depth = match &opts.depth_topic {
        Some(t) => {
            if !s.images.contains_key(t) {
                return Err(Error::format(
                    bag,
                    format!("no images on {t}; image topics: {listed}"),
                ));
            }
            Some(t.as_str())
        }
        None => pick(
            &image_topics,
            &["aligned_depth", "depth"],
            "depth",
            "--depth-topic",
        )?,
    };
    let info_for = |topic: &str| -> Result<(String, Intrinsics)> {
        let t = info_topic_for(topic, s.camera_info.keys()).ok_or_else(|| {
            Error::format(
                bag,
                format!("no sensor_msgs/CameraInfo topic beside {topic}"),
            )
        })?;
        let intr = rosbag::decode_camera_info(&s.camera_info[t])
            .map_err(|e| Error::format(bag, format!("{t}: {e}")))?;
        Ok((t.to_string(), intr))
    };
    let (color_info_topic, color_cam) = info_for(color)?;
    if let Some(c) = &opts.camera {
        if !c.same_camera(&color_cam) {
            return Err(Error::format(
                bag,
                format!(
                    "the camera file's camera ({}×{}, fx {:.2} fy {:.2} cx {:.2} cy {:.2}) is not the bag's colour camera ({color_info_topic}: {}×{}, fx {:.2} fy {:.2} cx {:.2} cy {:.2}): its covariance is not this camera's",
                    c.width, c.height, c.fx, c.fy, c.cx, c.cy,
                    color_cam.width, color_cam.height, color_cam.fx, color_cam.fy, color_cam.cx, color_cam.cy
                ),
            ));
        }
    }
    // Depth: its camera, whether it needs aligning (and with what), and its unit.
    let mut align: Option<(Intrinsics, Iso3)> = None;
    let mut depth_unit_mm = None;
    if let Some(d) = depth {
        let (dt, depth_cam) = info_for(d)?;
        // `…/tf/0` is the extrinsic from the reference point to the stream:
        // p_stream = T_stream_ref · p_ref; mm here
        let tf = |image: &str| -> Option<Result<Iso3>> {
            let t = format!("{}/tf/0", stream_prefix(image));
            s.transforms.get(&t).map(|raw| {
                rosbag::decode_transform(raw)
                    .map(|iso| scaled(&iso, 1000.0))
                    .map_err(|e| Error::format(bag, format!("{t}: {e}")))
            })
        };
        let color_from_depth = match (tf(color), tf(d)) {
            (Some(c), Some(dd)) => Some(c? * dd?.inverse()),
            _ => None,
        };
        // depth needs aligning when its camera differs from colour's, in its intrinsics or
        // in where it stands (a D4xx's depth imager sits ~15 mm beside its colour one)
        let elsewhere = color_from_depth
            .is_some_and(|x| x.translation.vector.norm() > 1e-3 || x.rotation.angle() > 1e-6);
        if !depth_cam.same_camera(&color_cam) || elsewhere {
            let x = color_from_depth.ok_or_else(|| {
                Error::format(
                    bag,
                    format!(
                        "depth ({dt}) is not in the colour camera ({color_info_topic}) and the \
                         bag has no extrinsics {}/tf/0 and {}/tf/0 to align it: record aligned \
                         depth (realsense-ros `align_depth`) or with the RealSense recorder",
                        stream_prefix(color),
                        stream_prefix(d)
                    ),
                )
            })?;
            align = Some((depth_cam, x));
        }
        let unit = match opts.depth_unit_mm {
            Some(u) => u,
            None => {
                let sensor = d.split('/').take(3).collect::<Vec<_>>().join("/");
                let recorded = s
                    .floats
                    .iter()
                    .filter(|(t, _)| t.ends_with("option/Depth Units/value"))
                    .max_by_key(|(t, _)| t.starts_with(&sensor));
                match recorded {
                    Some((t, raw)) => {
                        let m = rosbag::decode_float32(raw)
                            .map_err(|e| Error::format(bag, format!("{t}: {e}")))?;
                        f32_decimal(m) * 1000.0
                    }
                    None => {
                        tracing::info!("no `Depth Units` option in the bag: depth taken as mm (realsense-ros 16UC1)");
                        1.0
                    }
                }
            }
        };
        if !(unit.is_finite() && unit > 0.0) {
            return Err(Error::format(bag, format!("depth unit {unit} mm")));
        }
        depth_unit_mm = Some(unit);
    }

    // Choose the frames.
    let mut summary = BagSummary {
        color_topic: color.to_string(),
        color_info_topic,
        depth_topic: depth.map(str::to_string),
        depth_aligned_here: align.is_some(),
        depth_unit_mm,
        color_frames: color_stamps.len(),
        skipped_no_depth: 0,
        skipped_no_pose: 0,
        skipped_moving: 0,
        stations: 0,
        kept: 0,
    };
    let mut depth_sorted: Vec<(u64, usize)> = depth
        .map(|d| s.images[d].iter().copied().zip(0..).collect())
        .unwrap_or_default();
    depth_sorted.sort_unstable();
    let mut order: Vec<(u64, usize)> = color_stamps.iter().copied().zip(0..).collect();
    order.sort_unstable();
    let p = &opts.pairing;
    let mut still: Vec<(Chosen, f64)> = Vec::new();
    for (t, i) in order {
        let d = match depth {
            Some(_) => match nearest(&depth_sorted, t, opts.sync_ns) {
                Some(k) => Some(k),
                None => {
                    summary.skipped_no_depth += 1;
                    continue;
                }
            },
            None => None,
        };
        let mid = t as i64 - p.latency_ns + p.exposure_ns / 2;
        let gap = nearest_sample_ns(&s.poses, mid);
        let pose = pose_at(&s.poses, mid).filter(|_| gap <= p.max_gap_ns);
        let motion = motion_within(&s.poses, mid - opts.still_ns / 2, mid + opts.still_ns / 2);
        let (Some(pose), Some((mm, deg))) = (pose, motion) else {
            summary.skipped_no_pose += 1;
            continue;
        };
        if mm > p.motion_mm || deg > p.motion_deg {
            summary.skipped_moving += 1;
            continue;
        }
        still.push((
            Chosen {
                color: i,
                depth: d,
                t_ns: t,
                pose,
            },
            mm + deg,
        ));
    }
    let chosen = if opts.all_frames {
        still.into_iter().map(|(c, _)| c).collect::<Vec<_>>()
    } else {
        stations(still, opts.station_mm, opts.station_deg)
    };
    summary.stations = chosen.len();
    summary.kept = chosen.len();
    if chosen.is_empty() {
        return Err(Error::invalid(
            format!("bag {}", bag.display()),
            format!(
                "no frame to keep of {} on {color}: {} without depth within {} ms, {} outside \
                 the robot poses or over {} ms from a sample (check the clocks and --latency-ms), \
                 {} taken while the robot moved",
                summary.color_frames,
                summary.skipped_no_depth,
                opts.sync_ns / 1_000_000,
                summary.skipped_no_pose,
                p.max_gap_ns / 1_000_000,
                summary.skipped_moving
            ),
        ));
    }

    // Second pass: decode and write the kept frames.
    for sub in ["rgb", "depth"]
        .iter()
        .take(if depth.is_some() { 2 } else { 1 })
    {
        let d = out.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    let mut color_frame: HashMap<usize, usize> = HashMap::new();
    let mut depth_frames: HashMap<usize, Vec<usize>> = HashMap::new();
    for (k, c) in chosen.iter().enumerate() {
        color_frame.insert(c.color, k);
        if let Some(d) = c.depth {
            depth_frames.entry(d).or_default().push(k);
        }
    }
    let pb = crate::progress::bar(
        (chosen.len() * (1 + depth.is_some() as usize)) as u64,
        "reading bag",
        quiet,
    );
    let name = |sub: &str, k: usize| format!("{sub}/{k:03}.png");
    let (mut n_color, mut n_depth) = (0usize, 0usize);
    rosbag::read_bag(bag, |c, _, raw| {
        let is_color = c.topic == color;
        let is_depth = Some(c.topic.as_str()) == depth;
        if !is_color && !is_depth {
            return Ok(());
        }
        let n = if is_color { &mut n_color } else { &mut n_depth };
        let idx = *n;
        *n += 1;
        let at = |e: Error| Error::format(bag, format!("{} message {idx}: {e}", c.topic));
        if is_color {
            let Some(&k) = color_frame.get(&idx) else {
                return Ok(());
            };
            let RosImage::Rgb(img) = rosbag::decode_image(raw).map_err(at)?.1 else {
                return Err(at(Error::invalid(
                    "image",
                    "a depth encoding on the colour topic",
                )));
            };
            if (img.width(), img.height()) != (color_cam.width, color_cam.height) {
                return Err(at(Error::invalid(
                    "image",
                    format!(
                        "{}×{}, its camera info says {}×{}",
                        img.width(),
                        img.height(),
                        color_cam.width,
                        color_cam.height
                    ),
                )));
            }
            crate::io::save_png(&out.join(name("rgb", k)), |p| img.save(p), force)?;
            pb.inc(1);
        } else if let Some(ks) = depth_frames.get(&idx) {
            let RosImage::Depth(img) = rosbag::decode_image(raw).map_err(at)?.1 else {
                return Err(at(Error::invalid(
                    "image",
                    "a colour encoding on the depth topic",
                )));
            };
            let img = match &align {
                Some((depth_cam, color_from_depth)) => {
                    if (img.width(), img.height()) != (depth_cam.width, depth_cam.height) {
                        return Err(at(Error::invalid(
                            "image",
                            "its size is not its camera info's",
                        )));
                    }
                    align_depth(
                        &img,
                        depth_cam,
                        &color_cam,
                        color_from_depth,
                        depth_unit_mm.ok_or_else(|| {
                            at(Error::invalid(
                                "image",
                                "a depth frame without a depth unit",
                            ))
                        })?,
                    )
                }
                None => img,
            };
            for &k in ks {
                crate::io::save_png(&out.join(name("depth", k)), |p| img.save(p), force)?;
                pb.inc(1);
            }
        }
        Ok(())
    })?;
    pb.finish_and_clear();

    let mut m = Manifest::new(
        color_cam,
        Provenance {
            source: "bag".into(),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: None,
            notes: format!(
                "from {}: colour {}{}",
                bag.display(),
                color,
                depth.map(|d| format!(", depth {d}")).unwrap_or_default()
            ),
        },
    );
    for (k, c) in chosen.iter().enumerate() {
        m.frames.push(Frame {
            rgb: Some(name("rgb", k)),
            depth: c.depth.map(|_| name("depth", k)),
            depth_unit_mm: c.depth.and(depth_unit_mm),
            mask: None,
            base_from_flange: c.pose.to_rows(),
            t_ns: c.t_ns,
        });
    }
    calibration.apply(&mut m);
    manifest::write(out, &m, force)?;
    Ok((m, summary))
}

/// One frame per station: consecutive still frames whose poses stay within `mm` / `deg` of the
/// station's first form a station; its frame with the least motion (the earliest on ties) is
/// kept.
fn stations(still: Vec<(Chosen, f64)>, mm: f64, deg: f64) -> Vec<Chosen> {
    let mut out: Vec<Chosen> = Vec::new();
    let mut current: Option<(Pose<Base, Flange>, Chosen, f64)> = None;
    for (c, motion) in still {
        match &mut current {
            Some((first, best, best_motion)) => {
                let d = first.inverse() * c.pose;
                let far = d.iso().translation.vector.norm() > mm
                    || d.iso().rotation.angle().to_degrees() > deg;
                if far {
                    if let Some((_, done, _)) = current.replace((c.pose, c, motion)) {
                        out.push(done);
                    }
                } else if motion < *best_motion {
                    *best = c;
                    *best_motion = motion;
                }
            }
            None => current = Some((c.pose, c, motion)),
        }
    }
    out.extend(current.map(|(_, c, _)| c));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_topics_pair_with_their_image_topics() {
        let infos: Vec<String> = [
            "/device_0/sensor_0/Depth_0/info/camera_info",
            "/device_0/sensor_1/Color_0/info/camera_info",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            info_topic_for("/device_0/sensor_1/Color_0/image/data", infos.iter()),
            Some("/device_0/sensor_1/Color_0/info/camera_info")
        );
        let ros: Vec<String> = [
            "/camera/color/camera_info",
            "/camera/aligned_depth_to_color/camera_info",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            info_topic_for("/camera/aligned_depth_to_color/image_raw", ros.iter()),
            Some("/camera/aligned_depth_to_color/camera_info")
        );
        // only `/camera` shared with both: ambiguous, none
        assert_eq!(info_topic_for("/camera/infra1/image_raw", ros.iter()), None);
        assert_eq!(
            stream_prefix("/device_0/sensor_1/Color_0/image/data"),
            "/device_0/sensor_1/Color_0"
        );
        assert_eq!(f32_decimal(0.0001), 0.0001);
        let topics = [
            "/camera/color/image_raw",
            "/camera/aligned_depth_to_color/image_raw",
            "/camera/depth/image_rect_raw",
        ];
        assert_eq!(
            pick(
                &topics,
                &["aligned_depth", "depth"],
                "depth",
                "--depth-topic"
            )
            .unwrap(),
            Some("/camera/aligned_depth_to_color/image_raw")
        );
        let e = pick(
            &topics[..1]
                .iter()
                .chain(&topics[2..])
                .copied()
                .chain(["/x/depth/b"])
                .collect::<Vec<_>>(),
            &["depth"],
            "depth",
            "--depth-topic",
        )
        .unwrap_err();
        assert!(e.to_string().contains("--depth-topic"), "{e}");
    }

    #[test]
    fn one_frame_per_station_the_stillest() {
        let at = |x: f64| Pose::from_iso(Iso3::translation(x, 0.0, 500.0));
        let c = |i: usize, x: f64, m: f64| {
            (
                Chosen {
                    color: i,
                    depth: None,
                    t_ns: i as u64,
                    pose: at(x),
                },
                m,
            )
        };
        let kept = stations(
            vec![
                c(0, 0.0, 0.1),
                c(1, 0.2, 0.01),
                c(2, 0.3, 0.05),
                c(3, 50.0, 0.0),
                c(4, 50.1, 0.0),
                c(5, 0.0, 0.2),
            ],
            1.0,
            0.5,
        );
        let ids: Vec<usize> = kept.iter().map(|c| c.color).collect();
        assert_eq!(ids, [1, 3, 5]);
    }
}
