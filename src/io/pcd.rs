//! PCD (PCL's point-cloud format, v0.6/v0.7): `ascii`, `binary` and `binary_compressed` bodies.
//!
//! Written here: the one PCD crate on crates.io reads into fixed record types chosen at compile
//! time, while camreg must take whatever fields a file holds (Open3D writes
//! `x y z normal_x normal_y normal_z rgb`). Points whose coordinates are NaN (PCL's marker for
//! "no measurement" in organised clouds) are dropped with a warning.

use std::io::Write;
use std::path::Path;

use crate::cloud::PointCloud;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

#[derive(Debug, Clone)]
struct Field {
    name: String,
    size: usize,
    kind: char,
    count: usize,
}

impl Field {
    /// The field's value from its bytes `b` (NaN for a type PCL does not define or a short `b`).
    fn read(&self, b: &[u8]) -> f64 {
        use crate::io::bytes_at;
        let v = match (self.kind, self.size) {
            ('F', 4) => bytes_at(b, 0).map(|a| f32::from_le_bytes(a) as f64),
            ('F', 8) => bytes_at(b, 0).map(f64::from_le_bytes),
            ('U', 1) => b.first().map(|&v| v as f64),
            ('U', 2) => bytes_at(b, 0).map(|a| u16::from_le_bytes(a) as f64),
            ('U', 4) => bytes_at(b, 0).map(|a| u32::from_le_bytes(a) as f64),
            ('I', 1) => b.first().map(|&v| v as i8 as f64),
            ('I', 2) => bytes_at(b, 0).map(|a| i16::from_le_bytes(a) as f64),
            ('I', 4) => bytes_at(b, 0).map(|a| i32::from_le_bytes(a) as f64),
            ('U', 8) => bytes_at(b, 0).map(|a| u64::from_le_bytes(a) as f64),
            ('I', 8) => bytes_at(b, 0).map(|a| i64::from_le_bytes(a) as f64),
            _ => None,
        };
        v.unwrap_or(f64::NAN)
    }
    /// Packed colour: PCL stores 0x00RRGGBB in the bits of a float or an unsigned int.
    fn read_rgb(&self, b: &[u8]) -> [u8; 3] {
        let v = crate::io::bytes_at(b, 0).map_or(0, u32::from_le_bytes);
        [(v >> 16) as u8, (v >> 8) as u8, v as u8]
    }
}

/// Most values one field may hold per point (PCL's SHOT descriptor has 352).
const MAX_COUNT: usize = 4096;

/// Reads a PCD file (units as stored).
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let fe = |m: String| Error::format(path, m);
    // header: lines up to and including DATA
    let mut pos = 0;
    let mut fields: Vec<Field> = Vec::new();
    let (mut sizes, mut types, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    let (mut points, mut width, mut height) = (None, None, None);
    let data;
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map(|i| pos + i)
            .ok_or_else(|| fe("header ends before a DATA line".into()))?;
        let line = std::str::from_utf8(&bytes[pos..end])
            .map_err(|_| fe("header is not text".into()))?
            .trim();
        pos = end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut tok = line.split_whitespace();
        let key = tok.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<&str> = tok.collect();
        let num = |s: &str| {
            s.parse::<usize>()
                .map_err(|_| fe(format!("{key}: `{s}` is not a count")))
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => {
                fields = rest
                    .iter()
                    .map(|n| Field {
                        name: n.to_string(),
                        size: 4,
                        kind: 'F',
                        count: 1,
                    })
                    .collect()
            }
            "SIZE" => sizes = rest.iter().map(|s| num(s)).collect::<Result<_>>()?,
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|s| s.chars().next().unwrap_or('?').to_ascii_uppercase())
                    .collect()
            }
            "COUNT" => counts = rest.iter().map(|s| num(s)).collect::<Result<_>>()?,
            "WIDTH" => width = Some(num(rest.first().copied().unwrap_or(""))?),
            "HEIGHT" => height = Some(num(rest.first().copied().unwrap_or(""))?),
            "POINTS" => points = Some(num(rest.first().copied().unwrap_or(""))?),
            "DATA" => {
                data = rest
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                break;
            }
            other => return Err(fe(format!("unknown header line `{other}`"))),
        }
    }
    if fields.is_empty() {
        return Err(fe("no FIELDS line".into()));
    }
    for (name, v) in [("SIZE", &sizes), ("COUNT", &counts)] {
        if !v.is_empty() && v.len() != fields.len() {
            return Err(fe(format!(
                "{name} has {} entries for {} fields",
                v.len(),
                fields.len()
            )));
        }
    }
    if !types.is_empty() && types.len() != fields.len() {
        return Err(fe(format!(
            "TYPE has {} entries for {} fields",
            types.len(),
            fields.len()
        )));
    }
    for (i, f) in fields.iter_mut().enumerate() {
        f.size = sizes.get(i).copied().unwrap_or(4);
        f.kind = types.get(i).copied().unwrap_or('F');
        f.count = counts.get(i).copied().unwrap_or(1);
        if !matches!((f.kind, f.size), ('F', 4 | 8) | ('U' | 'I', 1 | 2 | 4 | 8)) {
            return Err(fe(format!(
                "field `{}`: unsupported TYPE {} SIZE {}",
                f.name, f.kind, f.size
            )));
        }
        // a point's record is a few dozen bytes; PCL's largest descriptors (FPFH, SHOT) a few kB
        if f.count == 0 || f.count > MAX_COUNT {
            return Err(fe(format!(
                "field `{}`: COUNT {} (1 to {MAX_COUNT} values per point)",
                f.name, f.count
            )));
        }
    }
    let n = match (points, width, height) {
        (Some(p), Some(w), Some(h)) if w.checked_mul(h) != Some(p) => {
            return Err(fe(format!(
                "WIDTH × HEIGHT = {w} × {h} but POINTS = {p}: the header contradicts itself"
            )))
        }
        (Some(p), _, _) => p,
        (None, Some(w), Some(h)) => w
            .checked_mul(h)
            .ok_or_else(|| fe(format!("WIDTH × HEIGHT = {w} × {h} overflows")))?,
        _ => return Err(fe("neither POINTS nor WIDTH × HEIGHT given".into())),
    };
    if n > crate::limits::MAX_POINTS {
        return Err(fe(format!(
            "POINTS {n}: more than the {} points one cloud may hold",
            crate::limits::MAX_POINTS
        )));
    }
    let idx = |name: &str| fields.iter().position(|f| f.name == name);
    let (ix, iy, iz) = match (idx("x"), idx("y"), idx("z")) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        _ => return Err(fe("fields x, y and z are required".into())),
    };
    let offsets: Vec<usize> = fields
        .iter()
        .scan(0, |o, f| {
            let s = *o;
            *o += f.size * f.count;
            Some(s)
        })
        .collect();
    let stride: usize = fields.iter().map(|f| f.size * f.count).sum();
    // one record per point, as bytes in the field layout (ASCII is converted to values directly)
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut rgbs: Vec<[u8; 3]> = Vec::new();
    let rgb_i = idx("rgb").or_else(|| idx("rgba"));
    match data.as_str() {
        "ascii" => {
            let text = std::str::from_utf8(&bytes[pos..])
                .map_err(|_| fe("ASCII body is not text".into()))?;
            let total: usize = fields.iter().map(|f| f.count).sum();
            for (li, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
                if rows.len() == n {
                    break;
                }
                let toks: Vec<&str> = line.split_whitespace().collect();
                if toks.len() != total {
                    return Err(fe(format!(
                        "body line {}: {} values, expected {total}",
                        li + 1,
                        toks.len()
                    )));
                }
                let mut row = Vec::with_capacity(fields.len());
                let mut t = 0;
                for (fi, f) in fields.iter().enumerate() {
                    if Some(fi) == rgb_i {
                        let bits = if f.kind == 'F' {
                            toks[t].parse::<f32>().map(f32::to_bits).ok()
                        } else {
                            toks[t].parse::<u32>().ok()
                        };
                        let v = bits.ok_or_else(|| {
                            fe(format!("body line {}: bad colour `{}`", li + 1, toks[t]))
                        })?;
                        rgbs.push([(v >> 16) as u8, (v >> 8) as u8, v as u8]);
                        row.push(0.0);
                    } else {
                        let v: f64 = toks[t].parse().map_err(|_| {
                            fe(format!(
                                "body line {}: `{}` is not a number",
                                li + 1,
                                toks[t]
                            ))
                        })?;
                        row.push(v);
                    }
                    t += f.count;
                }
                rows.push(row);
            }
            if rows.len() != n {
                return Err(fe(format!(
                    "header declares {n} points, body holds {}",
                    rows.len()
                )));
            }
        }
        "binary" | "binary_compressed" => {
            let body: Vec<u8> = if data == "binary" {
                let need = n
                    .checked_mul(stride)
                    .ok_or_else(|| fe("point count overflows".into()))?;
                if bytes.len() - pos < need {
                    return Err(fe(format!(
                        "binary body is truncated: {} bytes for {n} points of {stride} bytes",
                        bytes.len() - pos
                    )));
                }
                bytes[pos..pos + need].to_vec()
            } else {
                decompress_columns(&bytes[pos..], n, &fields, stride).map_err(fe)?
            };
            for k in 0..n {
                let rec = &body[k * stride..(k + 1) * stride];
                let mut row = Vec::with_capacity(fields.len());
                for (fi, f) in fields.iter().enumerate() {
                    let b = &rec[offsets[fi]..];
                    if Some(fi) == rgb_i && f.size == 4 {
                        rgbs.push(f.read_rgb(b));
                        row.push(0.0);
                    } else {
                        row.push(f.read(b));
                    }
                }
                rows.push(row);
            }
        }
        other => {
            return Err(fe(format!(
                "DATA `{other}`: expected ascii, binary or binary_compressed"
            )))
        }
    }
    let keep: Vec<usize> = (0..rows.len())
        .filter(|&k| [ix, iy, iz].iter().all(|&i| rows[k][i].is_finite()))
        .collect();
    if keep.len() < rows.len() {
        tracing::warn!(
            "{}: dropped {} points with NaN coordinates (no measurement)",
            path.display(),
            rows.len() - keep.len()
        );
    }
    let mut cloud = PointCloud {
        points: keep
            .iter()
            .map(|&k| Point3::new(rows[k][ix], rows[k][iy], rows[k][iz]))
            .collect(),
        ..Default::default()
    };
    if let (Some(a), Some(b), Some(c)) = (idx("normal_x"), idx("normal_y"), idx("normal_z")) {
        cloud.normals = Some(
            keep.iter()
                .map(|&k| {
                    let v = Vector3::new(rows[k][a], rows[k][b], rows[k][c]);
                    v.try_normalize(1e-12).unwrap_or(v)
                })
                .collect(),
        );
    }
    if rgb_i.is_some() && rgbs.len() == rows.len() {
        cloud.colors = Some(keep.iter().map(|&k| rgbs[k]).collect());
    }
    if let Some(l) = idx("label") {
        cloud.labels = Some(keep.iter().map(|&k| rows[k][l] as i32).collect());
    }
    let taken = [
        "x",
        "y",
        "z",
        "normal_x",
        "normal_y",
        "normal_z",
        "rgb",
        "rgba",
        "label",
        "curvature",
    ];
    for (fi, f) in fields.iter().enumerate() {
        if !taken.contains(&f.name.as_str()) && f.count == 1 && f.name != "_" {
            cloud
                .scalars
                .push((f.name.clone(), keep.iter().map(|&k| rows[k][fi]).collect()));
        }
    }
    Ok(cloud)
}

/// `binary_compressed`: u32 compressed size, u32 raw size, LZF data holding each field's
/// values for all points one after another; re-interleaved into records here.
fn decompress_columns(
    b: &[u8],
    n: usize,
    fields: &[Field],
    stride: usize,
) -> std::result::Result<Vec<u8>, String> {
    let (Some(csize), Some(usize_)) = (crate::io::bytes_at(b, 0), crate::io::bytes_at(b, 4)) else {
        return Err("binary_compressed body is shorter than its 8-byte size header".into());
    };
    let (csize, usize_) = (
        u32::from_le_bytes(csize) as usize,
        u32::from_le_bytes(usize_) as usize,
    );
    if usize_ != n * stride {
        return Err(format!(
            "binary_compressed raw size {usize_} ≠ {n} points × {stride} bytes"
        ));
    }
    if b.len() < 8 + csize {
        return Err("binary_compressed body is truncated".into());
    }
    let cols = lzf_decompress(&b[8..8 + csize], usize_)?;
    let mut out = vec![0u8; usize_];
    let mut col_off = 0;
    let mut rec_off = 0;
    for f in fields {
        let w = f.size * f.count;
        for k in 0..n {
            out[k * stride + rec_off..k * stride + rec_off + w]
                .copy_from_slice(&cols[col_off + k * w..col_off + (k + 1) * w]);
        }
        col_off += w * n;
        rec_off += w;
    }
    Ok(out)
}

/// LZF decompression (liblzf's format, as PCL uses), bounded by the declared output size.
fn lzf_decompress(input: &[u8], out_len: usize) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(out_len);
    let mut i = 0;
    let bad = || "corrupt LZF data in binary_compressed body".to_string();
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            if i + len > input.len() || out.len() + len > out_len {
                return Err(bad());
            }
            out.extend_from_slice(&input[i..i + len]);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(i).ok_or_else(bad)? as usize;
                i += 1;
            }
            len += 2;
            let back = ((ctrl & 0x1f) << 8) + *input.get(i).ok_or_else(bad)? as usize + 1;
            i += 1;
            if back > out.len() || out.len() + len > out_len {
                return Err(bad());
            }
            let start = out.len() - back;
            for k in 0..len {
                out.push(out[start + k]);
            }
        }
    }
    if out.len() != out_len {
        return Err(bad());
    }
    Ok(out)
}

/// Writes a cloud as PCD v0.7 (`binary` unless `ascii`): x y z, normals, rgb, label.
pub fn write(out: &mut dyn Write, cloud: &PointCloud, ascii: bool) -> Result<()> {
    let w = |e| super::werr(e);
    let mut names = vec!["x", "y", "z"];
    let mut types = vec!["F", "F", "F"];
    if cloud.normals.is_some() {
        names.extend(["normal_x", "normal_y", "normal_z"]);
        types.extend(["F", "F", "F"]);
    }
    if cloud.colors.is_some() {
        names.push("rgb");
        types.push("U");
    }
    if cloud.labels.is_some() {
        names.push("label");
        types.push("I");
    }
    let n = cloud.len();
    let k = names.len();
    write!(
        out,
        "# .PCD v0.7 - written by camreg, units mm\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        names.join(" "),
        vec!["4"; k].join(" "),
        types.join(" "),
        vec!["1"; k].join(" "),
        if ascii { "ascii" } else { "binary" }
    )
    .map_err(w)?;
    for i in 0..n {
        let p = cloud.points[i];
        let mut fl: Vec<f32> = vec![p.x as f32, p.y as f32, p.z as f32];
        if let Some(ns) = &cloud.normals {
            fl.extend([ns[i].x as f32, ns[i].y as f32, ns[i].z as f32]);
        }
        let rgb = cloud
            .colors
            .as_ref()
            .map(|c| ((c[i][0] as u32) << 16) | ((c[i][1] as u32) << 8) | c[i][2] as u32);
        let label = cloud.labels.as_ref().map(|l| l[i]);
        if ascii {
            let mut s: Vec<String> = fl.iter().map(|v| v.to_string()).collect();
            s.extend(rgb.map(|v| v.to_string()));
            s.extend(label.map(|v| v.to_string()));
            writeln!(out, "{}", s.join(" ")).map_err(w)?;
        } else {
            for v in fl {
                out.write_all(&v.to_le_bytes()).map_err(w)?;
            }
            if let Some(v) = rgb {
                out.write_all(&v.to_le_bytes()).map_err(w)?;
            }
            if let Some(v) = label {
                out.write_all(&v.to_le_bytes()).map_err(w)?;
            }
        }
    }
    Ok(())
}
