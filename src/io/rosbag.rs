//! ROS bag v2.0, the container Intel RealSense `.bag` recordings use: a magic line, then records
//! of a header (`name=value` fields, binary values) and data; connection and message records
//! inside chunks (uncompressed, bz2 or lz4), an index at the end. Read front to back, one chunk
//! in memory at a time, so the index is not needed and a truncated recording still yields what
//! it holds up to the damage; every length is checked against what is left, so a damaged file is
//! an error naming the offset, never a huge allocation. Written by hand: no maintained pure-Rust
//! crate reads ROS 1 bags; the decompressors are crates (`bzip2` with its Rust backend,
//! `lz4_flex`).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use crate::{Error, Result};

const MAGIC: &[u8] = b"#ROSBAG V2.0\n";
/// Largest record header accepted (real ones are a few hundred bytes).
const MAX_HEADER: u32 = 1 << 20;
/// Largest uncompressed chunk accepted (rosbag's default chunk is 768 KiB).
const MAX_CHUNK: u32 = 1 << 30;

/// A topic's connection: what is published on it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Connection {
    pub id: u32,
    pub topic: String,
    /// ROS message type, e.g. `sensor_msgs/Image`.
    pub msg_type: String,
    pub md5sum: String,
    #[serde(skip)]
    pub message_definition: String,
}

/// The connections of a bag and the number of messages on each.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BagInfo {
    pub connections: Vec<Connection>,
    pub message_counts: BTreeMap<u32, usize>,
    /// Time of the first and last message (ns since the epoch), when there are messages.
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
}

fn bad(path: &Path, at: u64, what: impl std::fmt::Display) -> Error {
    Error::format(path, format!("at byte {at}: {what}"))
}

/// Header fields of a record, by name.
type Fields = BTreeMap<String, Vec<u8>>;

/// A little-endian `u32` at the start of `b` (callers took 4 bytes; shorter reads as 0).
fn le_u32(b: &[u8]) -> u32 {
    crate::io::bytes_at(b, 0).map_or(0, u32::from_le_bytes)
}

/// Header fields of a record.
fn fields(path: &Path, at: u64, mut h: &[u8]) -> Result<Fields> {
    let mut out = BTreeMap::new();
    while !h.is_empty() {
        let Some(n) = crate::io::bytes_at(h, 0).map(u32::from_le_bytes) else {
            return Err(bad(path, at, "a header field is cut short"));
        };
        let n = n as usize;
        h = &h[4..];
        if n > h.len() {
            return Err(bad(
                path,
                at,
                format!("a header field of {n} bytes runs past its header"),
            ));
        }
        let f = &h[..n];
        h = &h[n..];
        let eq = f
            .iter()
            .position(|&b| b == b'=')
            .ok_or_else(|| bad(path, at, "a header field without `=`"))?;
        out.insert(
            String::from_utf8_lossy(&f[..eq]).into_owned(),
            f[eq + 1..].to_vec(),
        );
    }
    Ok(out)
}

fn field_u32(path: &Path, at: u64, f: &Fields, name: &str) -> Result<u32> {
    f.get(name)
        .and_then(|v| v.as_slice().try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| bad(path, at, format!("field `{name}` missing or not 4 bytes")))
}

fn field_str(f: &Fields, name: &str) -> String {
    f.get(name)
        .map(|v| String::from_utf8_lossy(v).into_owned())
        .unwrap_or_default()
}

/// The next top-level record of the file at `offset`: `None` at the end. Lengths are checked
/// against what is left of the file before anything is allocated.
fn next_record(
    path: &Path,
    r: &mut impl Read,
    offset: u64,
    file_len: u64,
) -> Result<Option<(Fields, Vec<u8>)>> {
    let left = file_len.saturating_sub(offset);
    if left == 0 {
        return Ok(None);
    }
    let mut take = |n: u64, left: &mut u64| -> Result<Vec<u8>> {
        if n > *left {
            return Err(bad(path, offset, "a record runs past the end"));
        }
        *left -= n;
        let mut v = vec![0; n as usize];
        r.read_exact(&mut v)
            .map_err(|e| bad(path, offset, format!("reading a record: {e}")))?;
        Ok(v)
    };
    let mut left = left;
    let len = |b: Vec<u8>| le_u32(&b);
    let hl = len(take(4, &mut left)?);
    if hl > MAX_HEADER {
        return Err(bad(path, offset, format!("a record header of {hl} bytes")));
    }
    let h = fields(path, offset, &take(hl as u64, &mut left)?)?;
    let dl = len(take(4, &mut left)?);
    let d = take(dl as u64, &mut left)?;
    Ok(Some((h, d)))
}

/// Records of a byte buffer: `(header fields, data, offset)` each.
fn records<'a>(
    path: &'a Path,
    base: u64,
    buf: &'a [u8],
) -> impl Iterator<Item = Result<(Fields, &'a [u8])>> + 'a {
    let mut pos = 0usize;
    std::iter::from_fn(move || {
        if pos >= buf.len() {
            return None;
        }
        let at = base + pos as u64;
        let take = |pos: &mut usize, n: usize| -> Result<&'a [u8]> {
            if buf.len() - *pos < n {
                return Err(bad(path, at, "a record runs past the end"));
            }
            let s = &buf[*pos..*pos + n];
            *pos += n;
            Ok(s)
        };
        let r = (|| {
            let hl = le_u32(take(&mut pos, 4)?);
            if hl > MAX_HEADER {
                return Err(bad(path, at, format!("a record header of {hl} bytes")));
            }
            let h = fields(path, at, take(&mut pos, hl as usize)?)?;
            let dl = le_u32(take(&mut pos, 4)?);
            let d = take(&mut pos, dl as usize)?;
            Ok((h, d))
        })();
        if r.is_err() {
            pos = buf.len();
        }
        Some(r)
    })
}

/// Reads a bag front to back, handing every message to `on_message` with its connection, its
/// time (ns since the epoch) and its serialised ROS 1 bytes. Returns the connections and counts.
pub fn read_bag(
    path: &Path,
    mut on_message: impl FnMut(&Connection, u64, &[u8]) -> Result<()>,
) -> Result<BagInfo> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut file = std::io::BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; MAGIC.len()];
    if file.read_exact(&mut magic).is_err() || magic != MAGIC {
        return Err(Error::format(
            path,
            "not a ROS bag v2.0 (no `#ROSBAG V2.0` line)",
        ));
    }
    let mut info = BagInfo {
        connections: Vec::new(),
        message_counts: BTreeMap::new(),
        start_ns: None,
        end_ns: None,
    };
    let mut conns: BTreeMap<u32, Connection> = BTreeMap::new();
    let mut handle = |f: &Fields,
                      d: &[u8],
                      at: u64,
                      conns: &mut BTreeMap<u32, Connection>,
                      info: &mut BagInfo|
     -> Result<()> {
        match f.get("op").map(|v| v.as_slice()) {
            Some([0x07]) => {
                let id = field_u32(path, at, f, "conn")?;
                let d = fields(path, at, d)?;
                conns.entry(id).or_insert_with(|| Connection {
                    id,
                    topic: field_str(f, "topic"),
                    msg_type: field_str(&d, "type"),
                    md5sum: field_str(&d, "md5sum"),
                    message_definition: field_str(&d, "message_definition"),
                });
            }
            Some([0x02]) => {
                let id = field_u32(path, at, f, "conn")?;
                let t = f
                    .get("time")
                    .filter(|v| v.len() == 8)
                    .ok_or_else(|| bad(path, at, "message without an 8-byte `time`"))?;
                let (sec, nsec) = (le_u32(t) as u64, le_u32(&t[4..]) as u64);
                let t_ns = sec * 1_000_000_000 + nsec;
                let c = conns
                    .get(&id)
                    .ok_or_else(|| bad(path, at, format!("message on unknown connection {id}")))?;
                *info.message_counts.entry(id).or_default() += 1;
                info.start_ns = Some(info.start_ns.map_or(t_ns, |s| s.min(t_ns)));
                info.end_ns = Some(info.end_ns.map_or(t_ns, |e| e.max(t_ns)));
                on_message(c, t_ns, d)?;
            }
            _ => {}
        }
        Ok(())
    };
    // Top-level records are read one at a time from the file (a recording may be many GB);
    // `offset` names them in errors.
    let mut offset = MAGIC.len() as u64;
    while let Some((f, d)) = next_record(path, &mut file, offset, file_len)? {
        let d = d.as_slice();
        let at = offset;
        match f.get("op").map(|v| v.as_slice()) {
            Some([0x05]) => {
                let size = field_u32(path, at, &f, "size")?;
                if size > MAX_CHUNK {
                    return Err(bad(path, at, format!("a chunk of {size} bytes")));
                }
                let compression = field_str(&f, "compression");
                // reserved up to what the record could plausibly hold: a header may claim any
                // size up to MAX_CHUNK, the decompressor fills (and take() bounds) the rest
                let mut chunk = Vec::with_capacity((size as usize).min(d.len().max(1 << 16) * 4));
                match compression.as_str() {
                    "none" => chunk.extend_from_slice(d),
                    "bz2" => {
                        bzip2::read::BzDecoder::new(d)
                            .take(size as u64)
                            .read_to_end(&mut chunk)
                            .map_err(|e| bad(path, at, format!("bz2 chunk: {e}")))?;
                    }
                    "lz4" => {
                        lz4_flex::frame::FrameDecoder::new(d)
                            .take(size as u64)
                            .read_to_end(&mut chunk)
                            .map_err(|e| bad(path, at, format!("lz4 chunk: {e}")))?;
                    }
                    other => {
                        return Err(bad(
                            path,
                            at,
                            format!("chunk compression `{other}` is not bz2, lz4 or none"),
                        ))
                    }
                }
                if chunk.len() != size as usize {
                    return Err(bad(
                        path,
                        at,
                        format!("chunk holds {} bytes, its header says {size}", chunk.len()),
                    ));
                }
                for r in records(path, at, &chunk) {
                    let (f, d) = r?;
                    handle(&f, d, at, &mut conns, &mut info)?;
                }
            }
            _ => handle(&f, d, at, &mut conns, &mut info)?,
        }
        offset += 8 + d.len() as u64 + header_len(&f);
    }
    info.connections = conns.into_values().collect();
    Ok(info)
}

/// Serialised length of a header (for offsets in messages).
fn header_len(f: &Fields) -> u64 {
    f.iter()
        .map(|(k, v)| 4 + k.len() as u64 + 1 + v.len() as u64)
        .sum()
}

/// Reads ROS 1 serialised fields in order (little-endian, strings and arrays length-prefixed).
pub struct Ros1<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Ros1<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Ros1 { buf, pos: 0 }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.buf.len() - self.pos < n {
            return Err(Error::invalid(
                "ROS message",
                format!(
                    "{n} bytes wanted at byte {} of {}",
                    self.pos,
                    self.buf.len()
                ),
            ));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    pub fn u32(&mut self) -> Result<u32> {
        Ok(le_u32(self.take(4)?))
    }

    pub fn f64(&mut self) -> Result<f64> {
        Ok(crate::io::bytes_at(self.take(8)?, 0).map_or(f64::NAN, f64::from_le_bytes))
    }

    pub fn string(&mut self) -> Result<String> {
        let n = self.u32()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }

    /// A `uint8[]` (e.g. image data).
    pub fn bytes(&mut self) -> Result<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    /// `std_msgs/Header`: seq, stamp (ns), frame id.
    pub fn header(&mut self) -> Result<(u32, u64, String)> {
        let seq = self.u32()?;
        let sec = self.u32()? as u64;
        let nsec = self.u32()? as u64;
        Ok((seq, sec * 1_000_000_000 + nsec, self.string()?))
    }
}

/// A decoded `sensor_msgs/Image`: colour as RGB, depth as 16-bit counts.
#[derive(Debug, Clone)]
pub enum RosImage {
    Rgb(image::RgbImage),
    Depth(image::ImageBuffer<image::Luma<u16>, Vec<u16>>),
}

/// Decodes a `sensor_msgs/Image` (rgb8, bgr8, rgba8, bgra8, mono8; 16UC1 and mono16 depth, as
/// RealSense records them); returns its header stamp (ns) too.
pub fn decode_image(raw: &[u8]) -> Result<(u64, RosImage)> {
    let mut r = Ros1::new(raw);
    let (_, stamp, _) = r.header()?;
    let (height, width) = (r.u32()?, r.u32()?);
    let encoding = r.string()?;
    let bad = |m: String| Error::invalid("sensor_msgs/Image", m);
    let bpp = match encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono8" => 1,
        "16UC1" | "mono16" => 2,
        other => return Err(bad(format!("encoding `{other}` is not supported"))),
    };
    let big_endian = r.u8()? != 0;
    let step = r.u32()? as usize;
    let data = r.bytes()?;
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || step < w * bpp || data.len() < step * (h - 1) + w * bpp {
        return Err(bad(format!(
            "{width}×{height} {encoding} with step {step} needs more than the {} bytes given",
            data.len()
        )));
    }
    let px = |x: usize, y: usize| &data[y * step + x * bpp..y * step + (x + 1) * bpp];
    let img = if bpp == 2 {
        RosImage::Depth(image::ImageBuffer::from_fn(width, height, |x, y| {
            let b = px(x as usize, y as usize);
            let v = if big_endian {
                u16::from_be_bytes([b[0], b[1]])
            } else {
                u16::from_le_bytes([b[0], b[1]])
            };
            image::Luma([v])
        }))
    } else {
        let bgr = encoding.starts_with("bgr");
        RosImage::Rgb(image::RgbImage::from_fn(width, height, |x, y| {
            let b = px(x as usize, y as usize);
            image::Rgb(match (bpp, bgr) {
                (1, _) => [b[0]; 3],
                (_, true) => [b[2], b[1], b[0]],
                _ => [b[0], b[1], b[2]],
            })
        }))
    };
    Ok((stamp, img))
}

/// Decodes a `sensor_msgs/CameraInfo` into camreg intrinsics ([`crate::camera::Intrinsics::from_ros`]).
pub fn decode_camera_info(raw: &[u8]) -> Result<crate::camera::Intrinsics> {
    let mut r = Ros1::new(raw);
    r.header()?;
    let (height, width) = (r.u32()?, r.u32()?);
    let model = r.string()?;
    let n = r.u32()? as usize;
    if n > 64 {
        return Err(Error::invalid(
            "sensor_msgs/CameraInfo",
            format!("{n} distortion coefficients"),
        ));
    }
    let d: Vec<f64> = (0..n).map(|_| r.f64()).collect::<Result<_>>()?;
    let k: Vec<f64> = (0..9).map(|_| r.f64()).collect::<Result<_>>()?;
    crate::camera::Intrinsics::from_ros(width, height, &model, &d, &k, "sensor_msgs/CameraInfo")
}

/// A rigid transform read from a ROS geometry message: translation (metres, as ROS keeps them)
/// and a unit quaternion.
fn ros_pose(r: &mut Ros1) -> Result<crate::geometry::Iso3> {
    use nalgebra::{Quaternion, Translation3, UnitQuaternion};
    let t = [r.f64()?, r.f64()?, r.f64()?];
    let (x, y, z, w) = (r.f64()?, r.f64()?, r.f64()?, r.f64()?);
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(t.iter().all(|v| v.is_finite()) && n.is_finite() && (n - 1.0).abs() < 1e-3) {
        return Err(Error::invalid(
            "ROS pose",
            format!("translation {t:?}, quaternion (x {x}, y {y}, z {z}, w {w}) is not a rigid transform"),
        ));
    }
    Ok(crate::geometry::Iso3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// Decodes `geometry_msgs/Transform` (RealSense's stream extrinsics, `…/tf/N`): metres.
pub fn decode_transform(raw: &[u8]) -> Result<crate::geometry::Iso3> {
    ros_pose(&mut Ros1::new(raw))
}

/// Decodes a stamped pose, `geometry_msgs/PoseStamped` or `geometry_msgs/TransformStamped`
/// (by `msg_type`), into its header stamp (ns) and the transform (metres).
pub fn decode_stamped_pose(msg_type: &str, raw: &[u8]) -> Result<(u64, crate::geometry::Iso3)> {
    let mut r = Ros1::new(raw);
    let (_, stamp, _) = r.header()?;
    match msg_type {
        "geometry_msgs/PoseStamped" => {}
        "geometry_msgs/TransformStamped" => {
            r.string()?; // child_frame_id
        }
        other => {
            return Err(Error::invalid(
                "pose topic",
                format!("`{other}` is not geometry_msgs/PoseStamped or TransformStamped"),
            ))
        }
    }
    Ok((stamp, ros_pose(&mut r)?))
}

/// Decodes `std_msgs/Float32` (RealSense's sensor options, e.g. `Depth Units`).
pub fn decode_float32(raw: &[u8]) -> Result<f32> {
    let b: [u8; 4] = raw
        .get(..4)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| Error::invalid("std_msgs/Float32", "fewer than 4 bytes"))?;
    Ok(f32::from_le_bytes(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(out: &mut Vec<u8>, stamp_s: u32) {
        out.extend_from_slice(&7u32.to_le_bytes());
        out.extend_from_slice(&stamp_s.to_le_bytes());
        out.extend_from_slice(&500u32.to_le_bytes());
        out.extend_from_slice(&5u32.to_le_bytes());
        out.extend_from_slice(b"color");
    }

    fn string(out: &mut Vec<u8>, s: &str) {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }

    #[test]
    fn images_and_camera_info_decode_as_ros_serialises_them() {
        // a 2×2 bgr8 image with a padded row
        let mut m = Vec::new();
        header(&mut m, 12);
        m.extend_from_slice(&2u32.to_le_bytes()); // height
        m.extend_from_slice(&2u32.to_le_bytes()); // width
        string(&mut m, "bgr8");
        m.push(0);
        m.extend_from_slice(&8u32.to_le_bytes()); // step: 6 bytes + 2 padding
        let data = [1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
        m.extend_from_slice(&(data.len() as u32).to_le_bytes());
        m.extend_from_slice(&data);
        let (stamp, img) = decode_image(&m).unwrap();
        assert_eq!(stamp, 12_000_000_500);
        let RosImage::Rgb(img) = img else {
            panic!("colour")
        };
        assert_eq!(img.get_pixel(0, 0).0, [3, 2, 1]);
        assert_eq!(img.get_pixel(1, 1).0, [12, 11, 10]);
        // 16UC1 depth, little-endian
        let mut m = Vec::new();
        header(&mut m, 1);
        m.extend_from_slice(&1u32.to_le_bytes());
        m.extend_from_slice(&2u32.to_le_bytes());
        string(&mut m, "16UC1");
        m.push(0);
        m.extend_from_slice(&4u32.to_le_bytes());
        m.extend_from_slice(&4u32.to_le_bytes());
        m.extend_from_slice(&[0x10, 0x27, 0xff, 0x00]);
        let RosImage::Depth(d) = decode_image(&m).unwrap().1 else {
            panic!("depth")
        };
        assert_eq!(
            (d.get_pixel(0, 0).0[0], d.get_pixel(1, 0).0[0]),
            (10_000, 255)
        );
        // too little data, an unknown encoding
        let short = &m[..m.len() - 1];
        assert!(decode_image(short).is_err());
        let mut odd = Vec::new();
        header(&mut odd, 1);
        odd.extend_from_slice(&[1, 0, 0, 0, 1, 0, 0, 0]);
        string(&mut odd, "yuv422");
        assert!(decode_image(&odd)
            .unwrap_err()
            .to_string()
            .contains("yuv422"));

        // camera info: plumb_bob
        let mut c = Vec::new();
        header(&mut c, 1);
        c.extend_from_slice(&480u32.to_le_bytes());
        c.extend_from_slice(&640u32.to_le_bytes());
        string(&mut c, "plumb_bob");
        let d = [0.1, -0.05, 0.001, -0.002, 0.01];
        c.extend_from_slice(&5u32.to_le_bytes());
        for v in d {
            c.extend_from_slice(&f64::to_le_bytes(v));
        }
        for v in [615.0, 0.0, 320.5, 0.0, 614.0, 240.5, 0.0, 0.0, 1.0] {
            c.extend_from_slice(&f64::to_le_bytes(v));
        }
        let intr = decode_camera_info(&c).unwrap();
        assert_eq!((intr.width, intr.height), (640, 480));
        assert_eq!(
            (intr.fx, intr.fy, intr.cx, intr.cy),
            (615.0, 614.0, 320.5, 240.5)
        );
        assert_eq!(intr.distortion, d);
    }

    #[test]
    fn poses_and_options_decode() {
        let mut m = Vec::new();
        for v in [
            0.1,
            -0.2,
            0.3,
            0.0,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        ] {
            m.extend_from_slice(&f64::to_le_bytes(v));
        }
        let t = decode_transform(&m).unwrap();
        assert!((t.translation.vector - nalgebra::Vector3::new(0.1, -0.2, 0.3)).norm() < 1e-15);
        // 90° about z: x → y
        let x = t.rotation * nalgebra::Vector3::x();
        assert!((x - nalgebra::Vector3::y()).norm() < 1e-12);
        let mut s = Vec::new();
        header(&mut s, 3);
        s.extend_from_slice(&m);
        let (stamp, p) = decode_stamped_pose("geometry_msgs/PoseStamped", &s).unwrap();
        assert_eq!(stamp, 3_000_000_500);
        assert_eq!(p, t);
        let mut ts = Vec::new();
        header(&mut ts, 3);
        string(&mut ts, "flange");
        ts.extend_from_slice(&m);
        assert_eq!(
            decode_stamped_pose("geometry_msgs/TransformStamped", &ts).unwrap(),
            (stamp, t)
        );
        // not a rotation
        let mut bad = m.clone();
        bad[24..32].copy_from_slice(&f64::to_le_bytes(3.0));
        assert!(decode_transform(&bad).is_err());
        assert_eq!(decode_float32(&0.001f32.to_le_bytes()).unwrap(), 0.001);
        assert!(decode_float32(&[0, 1]).is_err());
    }

    #[test]
    fn damaged_bags_are_errors_that_say_where() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.bag");
        std::fs::write(&p, b"not a bag").unwrap();
        assert!(read_bag(&p, |_, _, _| Ok(()))
            .unwrap_err()
            .to_string()
            .contains("not a ROS bag"));
        // a record claiming a 4 GiB header
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        let e = read_bag(&p, |_, _, _| Ok(())).unwrap_err().to_string();
        assert!(e.contains("at byte 13"), "{e}");
        // a message on a connection never declared
        let mut b = MAGIC.to_vec();
        let mut h = Vec::new();
        for f in [
            &b"op=\x02"[..],
            b"conn=\x05\x00\x00\x00",
            b"time=\x01\x00\x00\x00\x02\x00\x00\x00",
        ] {
            h.extend_from_slice(&(f.len() as u32).to_le_bytes());
            h.extend_from_slice(f);
        }
        b.extend_from_slice(&(h.len() as u32).to_le_bytes());
        b.extend_from_slice(&h);
        b.extend_from_slice(&0u32.to_le_bytes());
        std::fs::write(&p, &b).unwrap();
        let e = read_bag(&p, |_, _, _| Ok(())).unwrap_err().to_string();
        assert!(e.contains("unknown connection 5"), "{e}");
    }
}
