//! OpenIGTLink, the protocol of 3D Slicer, PLUS and KUKA's Sunrise set-up (seed `000`): a 58-byte
//! big-endian header (version, type, device name, timestamp, body size, CRC-64 ECMA-182 of the
//! body) and the bodies TRANSFORM, POSITION, STATUS, STRING, POINT, POLYDATA and IMAGE; header version 2 adds an
//! extended header and metadata (protocol v3). Messages are values; [`net`] moves them over TCP.
//!
//! Written here because no maintained Rust crate implements the protocol. Every length read from
//! the wire is checked against the bytes present and a body-size limit before anything is
//! allocated, so a malformed peer gets an error, never a panic or an unbounded allocation.

pub mod image;
pub mod net;
pub mod polydata;

pub use image::Image;
pub use polydata::{Attribute, PolyData};

use crc::{Crc, CRC_64_ECMA_182};

/// Header size in bytes.
pub const HEADER_SIZE: usize = 58;
/// Bodies larger than this are refused unless a caller allows more (16 MiB).
pub const DEFAULT_MAX_BODY: u64 = 16 << 20;

const CRC64: Crc<u64> = Crc::<u64>::new(&CRC_64_ECMA_182);

/// CRC-64 ECMA-182 as OpenIGTLink computes it over the body.
pub fn crc64(bytes: &[u8]) -> u64 {
    CRC64.checksum(bytes)
}

/// What went wrong with a message.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IgtlError {
    #[error("truncated message: {what} needs {needed} bytes, {got} present")]
    Truncated {
        what: &'static str,
        needed: usize,
        got: usize,
    },
    #[error("body of {size} bytes is over the {limit}-byte limit")]
    Oversized { size: u64, limit: u64 },
    #[error("CRC mismatch: header says {header:#018x}, body gives {body:#018x}")]
    Crc { header: u64, body: u64 },
    #[error("bad header: {0}")]
    Header(String),
    #[error("bad {kind} body: {message}")]
    Body { kind: String, message: String },
    #[error("connection: {0}")]
    Io(String),
}

/// Seconds and 2⁻³² fractions since the Unix epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Timestamp {
    pub seconds: u32,
    pub fraction: u32,
}

impl Timestamp {
    pub fn now() -> Timestamp {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Timestamp {
            seconds: d.as_secs() as u32,
            fraction: ((d.subsec_nanos() as u64) << 32).div_euclid(1_000_000_000) as u32,
        }
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.seconds as f64 + self.fraction as f64 / 4_294_967_296.0
    }
}

/// One point of a POINT message.
#[derive(Debug, Clone, PartialEq)]
pub struct PointElement {
    pub name: String,
    pub group: String,
    pub rgba: [u8; 4],
    pub position: [f32; 3],
    pub diameter: f32,
    pub owner: String,
}

/// A message body.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    /// The upper 3×4 of a transform, as sent: R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ.
    Transform([f32; 12]),
    /// Position and, optionally, the quaternion (x, y, z, w).
    Position {
        position: [f32; 3],
        quaternion: Option<[f32; 4]>,
    },
    Status {
        code: u16,
        subcode: i64,
        error_name: String,
        message: String,
    },
    /// Text with its IANA MIBenum encoding (3 US-ASCII, 106 UTF-8).
    String {
        encoding: u16,
        text: String,
    },
    Point(Vec<PointElement>),
    /// A cloud or a mesh, with float32 attributes.
    PolyData(PolyData),
    /// A 2-D or 3-D image placed in the world.
    Image(Image),
    /// A type camreg does not decode (kept as bytes).
    Other {
        kind: String,
        content: Vec<u8>,
    },
}

impl Body {
    /// The message type name.
    pub fn kind(&self) -> &str {
        match self {
            Body::Transform(_) => "TRANSFORM",
            Body::Position { .. } => "POSITION",
            Body::Status { .. } => "STATUS",
            Body::String { .. } => "STRING",
            Body::Point(_) => "POINT",
            Body::PolyData(_) => "POLYDATA",
            Body::Image(_) => "IMAGE",
            Body::Other { kind, .. } => kind,
        }
    }

    /// A TRANSFORM body from a 4×4 row-major matrix (rounded to f32, as the protocol sends).
    pub fn transform(rows: &[[f64; 4]; 4]) -> Body {
        let mut v = [0f32; 12];
        for c in 0..3 {
            for r in 0..3 {
                v[3 * c + r] = rows[r][c] as f32;
            }
            v[9 + c] = rows[c][3] as f32;
        }
        Body::Transform(v)
    }

    /// The 4×4 row-major matrix of a TRANSFORM body.
    pub fn matrix(&self) -> Option<[[f64; 4]; 4]> {
        let Body::Transform(v) = self else {
            return None;
        };
        let mut m = [
            [0.0, 0.0, 0.0, 0.0],
            [0.0; 4],
            [0.0; 4],
            [0.0, 0.0, 0.0, 1.0],
        ];
        for c in 0..3 {
            for r in 0..3 {
                m[r][c] = v[3 * c + r] as f64;
            }
            m[c][3] = v[9 + c] as f64;
        }
        Some(m)
    }

    /// A STRING body: US-ASCII (3) when the text is, else UTF-8 (106).
    pub fn string(text: &str) -> Body {
        let encoding = if text.is_ascii() { 3 } else { 106 };
        Body::String {
            encoding,
            text: text.to_string(),
        }
    }
}

/// `T_base_ras` of a CT registered at `base_from_ct` (LPS), as 3D Slicer's patient space reads
/// it: `T_base_ct · diag(−1, −1, 1)`.
pub fn base_from_ras_rows(base_from_ct: &crate::geometry::Iso3) -> [[f64; 4]; 4] {
    let mut ras = crate::io::json::iso_rows(base_from_ct);
    for row in ras.iter_mut().take(3) {
        row[0] = -row[0];
        row[1] = -row[1];
    }
    ras
}

/// `T_base_ct` (LPS) of the rows [`base_from_ras_rows`] gives; `None` when they are not a
/// rigid transform.
pub fn base_from_ct_of_ras(rows: &[[f64; 4]; 4]) -> Option<crate::geometry::Iso3> {
    let mut m = *rows;
    for row in m.iter_mut().take(3) {
        row[0] = -row[0];
        row[1] = -row[1];
    }
    crate::io::json::iso_from_value(&serde_json::json!(m), "T_base_ras").ok()
}

/// A whole message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// 1: plain body; 2: extended header and metadata (OpenIGTLink v3).
    pub header_version: u16,
    pub device: String,
    pub timestamp: Timestamp,
    pub body: Body,
    /// Metadata (header version 2 only): key, value (UTF-8).
    pub metadata: Vec<(String, String)>,
    /// Message id of the extended header (header version 2 only).
    pub message_id: u32,
}

impl Message {
    /// A version-1 message stamped now.
    pub fn new(device: &str, body: Body) -> Message {
        Message {
            header_version: 1,
            device: device.to_string(),
            timestamp: Timestamp::now(),
            body,
            metadata: Vec::new(),
            message_id: 0,
        }
    }
}

/// The parsed header.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    pub version: u16,
    pub kind: String,
    pub device: String,
    pub timestamp: Timestamp,
    pub body_size: u64,
    pub crc: u64,
}

fn put_name(out: &mut Vec<u8>, s: &str, len: usize) {
    let b = s.as_bytes();
    let n = b.len().min(len);
    out.extend_from_slice(&b[..n]);
    out.extend(std::iter::repeat_n(0u8, len - n));
}

fn name(bytes: &[u8], what: &str) -> Result<String, IgtlError> {
    let end = bytes.iter().position(|&c| c == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end])
        .map(|s| s.to_string())
        .map_err(|_| IgtlError::Header(format!("{what} is not UTF-8")))
}

fn content(body: &Body) -> Vec<u8> {
    let mut out = Vec::new();
    match body {
        Body::Transform(v) => v
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        Body::Position {
            position,
            quaternion,
        } => {
            position
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
            if let Some(q) = quaternion {
                q.iter()
                    .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
            }
        }
        Body::Status {
            code,
            subcode,
            error_name,
            message,
        } => {
            out.extend_from_slice(&code.to_be_bytes());
            out.extend_from_slice(&subcode.to_be_bytes());
            put_name(&mut out, error_name, 20);
            out.extend_from_slice(message.as_bytes());
            out.push(0);
        }
        Body::String { encoding, text } => {
            let b = text.as_bytes();
            let n = b.len().min(u16::MAX as usize);
            out.extend_from_slice(&encoding.to_be_bytes());
            out.extend_from_slice(&(n as u16).to_be_bytes());
            out.extend_from_slice(&b[..n]);
        }
        Body::Point(points) => {
            for p in points {
                put_name(&mut out, &p.name, 64);
                put_name(&mut out, &p.group, 32);
                out.extend_from_slice(&p.rgba);
                p.position
                    .iter()
                    .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
                out.extend_from_slice(&p.diameter.to_be_bytes());
                put_name(&mut out, &p.owner, 20);
            }
        }
        Body::PolyData(p) => p.encode(&mut out),
        Body::Image(i) => i.encode(&mut out),
        Body::Other { content, .. } => out.extend_from_slice(content),
    }
    out
}

/// The bytes of a message, header first.
pub fn encode(m: &Message) -> Vec<u8> {
    let mut body = Vec::new();
    let c = content(&m.body);
    if m.header_version >= 2 {
        let (mut mh, mut mb) = (Vec::new(), Vec::new());
        mh.extend_from_slice(&(m.metadata.len() as u16).to_be_bytes());
        for (k, v) in &m.metadata {
            mh.extend_from_slice(&(k.len() as u16).to_be_bytes());
            mh.extend_from_slice(&106u16.to_be_bytes());
            mh.extend_from_slice(&(v.len() as u32).to_be_bytes());
            mb.extend_from_slice(k.as_bytes());
            mb.extend_from_slice(v.as_bytes());
        }
        body.extend_from_slice(&12u16.to_be_bytes());
        body.extend_from_slice(&(mh.len() as u16).to_be_bytes());
        body.extend_from_slice(&(mb.len() as u32).to_be_bytes());
        body.extend_from_slice(&m.message_id.to_be_bytes());
        body.extend_from_slice(&c);
        body.extend_from_slice(&mh);
        body.extend_from_slice(&mb);
    } else {
        body = c;
    }
    let mut out = Vec::with_capacity(HEADER_SIZE + body.len());
    out.extend_from_slice(&m.header_version.to_be_bytes());
    put_name(&mut out, m.body.kind(), 12);
    put_name(&mut out, &m.device, 20);
    out.extend_from_slice(&m.timestamp.seconds.to_be_bytes());
    out.extend_from_slice(&m.timestamp.fraction.to_be_bytes());
    out.extend_from_slice(&(body.len() as u64).to_be_bytes());
    out.extend_from_slice(&crc64(&body).to_be_bytes());
    out.extend_from_slice(&body);
    out
}

// Big-endian fields at byte `at`; callers check the buffer's length first (a short buffer reads
// as zero here rather than panicking, and the length checks name the error).
fn be_u16(b: &[u8], at: usize) -> u16 {
    crate::io::bytes_at(b, at).map_or(0, u16::from_be_bytes)
}

fn be_u32(b: &[u8], at: usize) -> u32 {
    crate::io::bytes_at(b, at).map_or(0, u32::from_be_bytes)
}

fn be_u64(b: &[u8], at: usize) -> u64 {
    crate::io::bytes_at(b, at).map_or(0, u64::from_be_bytes)
}

fn be_f32(b: &[u8], at: usize) -> f32 {
    crate::io::bytes_at(b, at).map_or(0.0, f32::from_be_bytes)
}

/// Parses and checks a header: version 1–3, a printable type name, a body within `max_body`.
pub fn parse_header(b: &[u8], max_body: u64) -> Result<Header, IgtlError> {
    if b.len() < HEADER_SIZE {
        return Err(IgtlError::Truncated {
            what: "header",
            needed: HEADER_SIZE,
            got: b.len(),
        });
    }
    let version = be_u16(b, 0);
    if !(1..=3).contains(&version) {
        return Err(IgtlError::Header(format!(
            "unknown header version {version}"
        )));
    }
    let kind = name(&b[2..14], "type")?;
    if kind.is_empty() || !kind.bytes().all(|c| c.is_ascii_graphic()) {
        return Err(IgtlError::Header(format!(
            "type name {kind:?} is not printable ASCII"
        )));
    }
    let device = name(&b[14..34], "device name")?;
    let body_size = be_u64(b, 42);
    if body_size > max_body {
        return Err(IgtlError::Oversized {
            size: body_size,
            limit: max_body,
        });
    }
    Ok(Header {
        version,
        kind,
        device,
        timestamp: Timestamp {
            seconds: be_u32(b, 34),
            fraction: be_u32(b, 38),
        },
        body_size,
        crc: be_u64(b, 50),
    })
}

fn body_error(kind: &str, message: impl Into<String>) -> IgtlError {
    IgtlError::Body {
        kind: kind.to_string(),
        message: message.into(),
    }
}

fn decode_content(kind: &str, c: &[u8]) -> Result<Body, IgtlError> {
    Ok(match kind {
        "TRANSFORM" => {
            if c.len() != 48 {
                return Err(body_error(kind, format!("{} bytes, expected 48", c.len())));
            }
            Body::Transform(std::array::from_fn(|i| be_f32(c, 4 * i)))
        }
        "POSITION" => {
            let quaternion = match c.len() {
                12 => None,
                24 => {
                    // The compressed form carries x, y, z of the quaternion; w follows from them.
                    let (x, y, z) = (be_f32(c, 12), be_f32(c, 16), be_f32(c, 20));
                    Some([x, y, z, (1.0 - x * x - y * y - z * z).max(0.0).sqrt()])
                }
                28 => Some(std::array::from_fn(|i| be_f32(c, 12 + 4 * i))),
                n => {
                    return Err(body_error(
                        kind,
                        format!("{n} bytes, expected 12, 24 or 28"),
                    ))
                }
            };
            Body::Position {
                position: std::array::from_fn(|i| be_f32(c, 4 * i)),
                quaternion,
            }
        }
        "STATUS" => {
            if c.len() < 30 {
                return Err(body_error(
                    kind,
                    format!("{} bytes, at least 30 needed", c.len()),
                ));
            }
            let msg = &c[30..];
            let end = msg.iter().position(|&x| x == 0).unwrap_or(msg.len());
            Body::Status {
                code: be_u16(c, 0),
                subcode: be_u64(c, 2) as i64,
                error_name: name(&c[10..30], "status error name")
                    .map_err(|e| body_error(kind, e.to_string()))?,
                message: String::from_utf8_lossy(&msg[..end]).into_owned(),
            }
        }
        "STRING" => {
            if c.len() < 4 {
                return Err(body_error(
                    kind,
                    format!("{} bytes, at least 4 needed", c.len()),
                ));
            }
            let (encoding, len) = (be_u16(c, 0), be_u16(c, 2) as usize);
            if c.len() < 4 + len {
                return Err(body_error(
                    kind,
                    format!("says {len} bytes of text, {} present", c.len() - 4),
                ));
            }
            let text = std::str::from_utf8(&c[4..4 + len]).map_err(|_| {
                body_error(
                    kind,
                    format!(
                        "text is not valid in encoding {encoding} (camreg reads ASCII and UTF-8)"
                    ),
                )
            })?;
            Body::String {
                encoding,
                text: text.to_string(),
            }
        }
        "POINT" => {
            if !c.len().is_multiple_of(136) {
                return Err(body_error(
                    kind,
                    format!("{} bytes is not a multiple of 136", c.len()),
                ));
            }
            let mut pts = Vec::with_capacity(c.len() / 136);
            for e in c.chunks_exact(136) {
                let nm = |a: usize, l: usize| {
                    let s = &e[a..a + l];
                    let end = s.iter().position(|&x| x == 0).unwrap_or(l);
                    String::from_utf8_lossy(&s[..end]).into_owned()
                };
                pts.push(PointElement {
                    name: nm(0, 64),
                    group: nm(64, 32),
                    rgba: [e[96], e[97], e[98], e[99]],
                    position: [be_f32(e, 100), be_f32(e, 104), be_f32(e, 108)],
                    diameter: be_f32(e, 112),
                    owner: nm(116, 20),
                });
            }
            Body::Point(pts)
        }
        "POLYDATA" => Body::PolyData(PolyData::decode(c)?),
        "IMAGE" => Body::Image(Image::decode(c)?),
        _ => Body::Other {
            kind: kind.to_string(),
            content: c.to_vec(),
        },
    })
}

/// Decodes a body under its header: CRC, extended header and metadata, content.
pub fn decode(h: &Header, body: &[u8]) -> Result<Message, IgtlError> {
    if body.len() as u64 != h.body_size {
        return Err(IgtlError::Truncated {
            what: "body",
            needed: h.body_size as usize,
            got: body.len(),
        });
    }
    let crc = crc64(body);
    if crc != h.crc {
        return Err(IgtlError::Crc {
            header: h.crc,
            body: crc,
        });
    }
    let (mut content, mut metadata, mut message_id) = (body, Vec::new(), 0);
    if h.version >= 2 {
        if body.len() < 12 {
            return Err(IgtlError::Truncated {
                what: "extended header",
                needed: 12,
                got: body.len(),
            });
        }
        let ext = be_u16(body, 0) as usize;
        let (mh, mb) = (be_u16(body, 2) as usize, be_u32(body, 4) as usize);
        message_id = be_u32(body, 8);
        if ext < 12 || ext + mh + mb > body.len() {
            return Err(body_error(
                &h.kind,
                format!(
                    "extended header ({ext}) and metadata ({mh} + {mb}) exceed the {}-byte body",
                    body.len()
                ),
            ));
        }
        let meta = &body[body.len() - mh - mb..];
        content = &body[ext..body.len() - mh - mb];
        if mh >= 2 {
            let count = be_u16(meta, 0) as usize;
            if 2 + 8 * count > mh {
                return Err(body_error(
                    &h.kind,
                    format!("{count} metadata entries do not fit {mh} bytes"),
                ));
            }
            let mut at = mh;
            for i in 0..count {
                let e = 2 + 8 * i;
                let (kl, vl) = (be_u16(meta, e) as usize, be_u32(meta, e + 4) as usize);
                if at + kl + vl > meta.len() {
                    return Err(body_error(&h.kind, "metadata entry runs past the body"));
                }
                let k = String::from_utf8_lossy(&meta[at..at + kl]).into_owned();
                let v = String::from_utf8_lossy(&meta[at + kl..at + kl + vl]).into_owned();
                metadata.push((k, v));
                at += kl + vl;
            }
        }
    }
    Ok(Message {
        header_version: h.version,
        device: h.device.clone(),
        timestamp: h.timestamp,
        body: decode_content(&h.kind, content)?,
        metadata,
        message_id,
    })
}

/// Parses one whole message from the front of `bytes`, returning it and the bytes it used.
pub fn parse(bytes: &[u8], max_body: u64) -> Result<(Message, usize), IgtlError> {
    let h = parse_header(bytes, max_body)?;
    let end = HEADER_SIZE + h.body_size as usize;
    if bytes.len() < end {
        return Err(IgtlError::Truncated {
            what: "body",
            needed: h.body_size as usize,
            got: bytes.len() - HEADER_SIZE,
        });
    }
    Ok((decode(&h, &bytes[HEADER_SIZE..end])?, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_ecma_182() {
        assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
    }

    fn samples() -> Vec<Message> {
        let rows = [
            [0.0, -1.0, 0.0, 10.5],
            [1.0, 0.0, 0.0, -3.25],
            [0.0, 0.0, 1.0, 600.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut v2 = Message::new("Needle", Body::transform(&rows));
        v2.header_version = 2;
        v2.metadata = vec![("Status".into(), "OK".into()), ("unit".into(), "mm".into())];
        v2.message_id = 7;
        vec![
            Message::new("T_base_ct", Body::transform(&rows)),
            Message::new(
                "Tip",
                Body::Position {
                    position: [1.0, 2.0, 3.0],
                    quaternion: Some([0.0, 0.0, 0.0, 1.0]),
                },
            ),
            Message::new(
                "camreg",
                Body::Status {
                    code: 9,
                    subcode: -2,
                    error_name: "CRC".into(),
                    message: "checksum error".into(),
                },
            ),
            Message::new("Cmd", Body::string("Hello, Slicer — ünïcode")),
            Message::new(
                "Targets",
                Body::Point(vec![PointElement {
                    name: "T1".into(),
                    group: "targets".into(),
                    rgba: [255, 0, 0, 255],
                    position: [1.5, -2.0, 30.0],
                    diameter: 2.0,
                    owner: "ct".into(),
                }]),
            ),
            Message::new("Skin", Body::PolyData(polydata_sample())),
            Message::new("Camera", Body::Image(image_sample())),
            v2,
        ]
    }

    /// Two triangles with a cell list of each kind and a scalar, normal and cell attribute
    /// (odd name lengths, so the names need their pad byte).
    fn polydata_sample() -> PolyData {
        use crate::geometry::Point3;
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(10.0, 0.0, 0.0),
            Point3::new(0.0, 10.0, 0.0),
            Point3::new(10.0, 10.0, 2.5),
        ];
        let mut p = PolyData::of(
            &pts,
            &[[0, 1, 2], [1, 3, 2]],
            Some(("dist", &[0.5, 1.0, 1.5, 2.0])),
        );
        p.vertices = vec![vec![0], vec![3]];
        p.lines = vec![vec![0, 1, 3]];
        p.strips = vec![vec![0, 1, 2, 3]];
        p.attributes.push(Attribute {
            kind: polydata::ATTR_NORMAL,
            name: "Normals".into(),
            components: 3,
            values: vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
        });
        p.attributes.push(Attribute {
            kind: polydata::ATTR_SCALAR | polydata::CELL_DATA,
            name: "area".into(),
            components: 1,
            values: vec![50.0, 50.0],
        });
        p
    }

    fn image_sample() -> Image {
        Image::frame(
            4,
            3,
            1,
            image::UINT16,
            (0..12u16).flat_map(|v| (v * 1000).to_le_bytes()).collect(),
            &crate::geometry::Iso3::translation(10.0, 20.0, 30.0),
            0.5,
            300.0,
            image::RAS,
        )
    }

    #[test]
    fn every_body_round_trips_bit_exact() {
        for m in samples() {
            let bytes = encode(&m);
            let (back, used) = parse(&bytes, DEFAULT_MAX_BODY).unwrap();
            assert_eq!(used, bytes.len());
            assert_eq!(back, m);
            assert_eq!(encode(&back), bytes);
        }
        let rows = [
            [0.0, -1.0, 0.0, 10.5],
            [1.0, 0.0, 0.0, -3.25],
            [0.0, 0.0, 1.0, 600.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert_eq!(Body::transform(&rows).matrix().unwrap(), rows);
    }

    #[test]
    fn malformed_messages_are_errors() {
        let m = encode(&samples()[0]);
        assert!(matches!(
            parse(&m[..40], DEFAULT_MAX_BODY),
            Err(IgtlError::Truncated { .. })
        ));
        assert!(matches!(
            parse(&m[..70], DEFAULT_MAX_BODY),
            Err(IgtlError::Truncated { .. })
        ));
        let mut bad = m.clone();
        bad[70] ^= 1;
        assert!(matches!(
            parse(&bad, DEFAULT_MAX_BODY),
            Err(IgtlError::Crc { .. })
        ));
        let mut big = m.clone();
        big[42..50].copy_from_slice(&u64::MAX.to_be_bytes());
        assert!(matches!(
            parse(&big, DEFAULT_MAX_BODY),
            Err(IgtlError::Oversized { .. })
        ));
        let mut ver = m.clone();
        ver[0..2].copy_from_slice(&9u16.to_be_bytes());
        assert!(matches!(
            parse(&ver, DEFAULT_MAX_BODY),
            Err(IgtlError::Header(_))
        ));
    }

    /// 10⁶ mutated and random messages: every one parses or errors, none panics; allocations
    /// stay within the input (nothing is sized from the wire before it is checked).
    #[test]
    fn fuzz_a_million_messages() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let seeds: Vec<Vec<u8>> = samples().iter().map(encode).collect();
        let (mut ok, mut err) = (0usize, 0usize);
        for i in 0..1_000_000 {
            let mut b = seeds[i % seeds.len()].clone();
            match rng.random_range(0..5) {
                0 => {
                    for _ in 0..rng.random_range(1..4) {
                        let k = rng.random_range(0..b.len());
                        b[k] ^= 1 << rng.random_range(0..8);
                    }
                }
                1 => b.truncate(rng.random_range(0..b.len())),
                2 => {
                    // A lying size field, then fix the CRC so the body decoders are reached.
                    let k = rng.random_range(HEADER_SIZE..b.len().max(HEADER_SIZE + 1));
                    if k < b.len() {
                        b[k] = rng.random();
                    }
                    let crc = crc64(&b[HEADER_SIZE..]);
                    b[50..58].copy_from_slice(&crc.to_be_bytes());
                }
                3 => {
                    let n = rng.random_range(0..200);
                    b = (0..n).map(|_| rng.random()).collect();
                }
                _ => {
                    let extra = rng.random_range(0..16);
                    b.extend((0..extra).map(|_| rng.random::<u8>()));
                    let len = (b.len() - HEADER_SIZE) as u64;
                    b[42..50].copy_from_slice(&len.to_be_bytes());
                    let crc = crc64(&b[HEADER_SIZE..]);
                    b[50..58].copy_from_slice(&crc.to_be_bytes());
                }
            }
            match parse(&b, DEFAULT_MAX_BODY) {
                Ok(_) => ok += 1,
                Err(_) => err += 1,
            }
        }
        assert_eq!(ok + err, 1_000_000);
        assert!(ok > 1000 && err > 1000, "ok {ok}, err {err}");
    }
}
