//! NRRD (`.nrrd`, `.nhdr` + detached data): header fields `type`, `dimension`, `sizes`,
//! `space`, `space directions`, `space origin`, `endian`, `encoding` (raw, gzip), `data file`.
//! RAS spaces are converted to LPS. Written here: no maintained crate reads NRRD.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use super::Volume;
use crate::geometry::Point3;
use crate::{Error, Result};

/// Reads a 3-D scalar NRRD volume.
pub fn read(path: &Path) -> Result<Volume> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let fe = |m: String| Error::format(path, m);
    if !bytes.starts_with(b"NRRD000") {
        return Err(fe("no NRRD000x magic".into()));
    }
    let mut h: HashMap<String, String> = HashMap::new();
    let mut pos = 0;
    let mut first = true;
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map(|i| pos + i);
        let Some(end) = end else {
            break; // header to the end of the file (detached data)
        };
        let line = String::from_utf8_lossy(&bytes[pos..end])
            .trim_end_matches('\r')
            .to_string();
        pos = end + 1;
        if first {
            first = false;
            continue;
        }
        if line.is_empty() {
            break; // blank line: inline data follows
        }
        if line.starts_with('#') {
            continue;
        }
        if let Some((k, v)) = line.split_once(": ") {
            h.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
        } else if let Some((k, v)) = line.split_once(":=") {
            h.insert(format!("kv:{}", k.trim()), v.trim().to_string());
        } else {
            return Err(fe(format!("header line `{line}` is not `field: value`")));
        }
    }
    let get = |k: &str| h.get(k).map(String::as_str);
    if get("dimension") != Some("3") {
        return Err(fe(format!(
            "dimension {:?}: only 3-D scalar volumes are read",
            get("dimension")
        )));
    }
    let sizes: Vec<usize> = get("sizes")
        .ok_or_else(|| fe("no sizes".into()))?
        .split_whitespace()
        .map(|t| t.parse().map_err(|_| fe(format!("sizes: `{t}`"))))
        .collect::<Result<_>>()?;
    if sizes.len() != 3 || sizes.contains(&0) {
        return Err(fe(format!("sizes {sizes:?} are not three positive counts")));
    }
    let ras = match get("space").map(str::to_ascii_lowercase).as_deref() {
        Some("left-posterior-superior") | Some("lps") | None => false,
        Some("right-anterior-superior") | Some("ras") => true,
        Some(other) => return Err(fe(format!("space `{other}` is not LPS or RAS"))),
    };
    let (mut m, mut o) = match get("space directions") {
        Some(dirs) => {
            let vecs: Vec<Vector3<f64>> = dirs
                .split(')')
                .filter(|s| s.contains('('))
                .map(|s| {
                    let v: Vec<f64> = s
                        .trim()
                        .trim_start_matches('(')
                        .split(',')
                        .filter_map(|t| t.trim().parse().ok())
                        .collect();
                    if v.len() == 3 {
                        Ok(Vector3::new(v[0], v[1], v[2]))
                    } else {
                        Err(fe(format!("space directions: `{s})`")))
                    }
                })
                .collect::<Result<_>>()?;
            if vecs.len() != 3 {
                return Err(fe(format!(
                    "space directions has {} vectors, expected 3",
                    vecs.len()
                )));
            }
            let origin = get("space origin")
                .map(|s| {
                    s.trim_matches(|c| c == '(' || c == ')')
                        .split(',')
                        .filter_map(|t| t.trim().parse().ok())
                        .collect::<Vec<f64>>()
                })
                .unwrap_or_else(|| vec![0.0; 3]);
            if origin.len() != 3 {
                return Err(fe("space origin needs three values".into()));
            }
            (
                Matrix3::from_columns(&vecs),
                Vector3::new(origin[0], origin[1], origin[2]),
            )
        }
        None => {
            let sp: Vec<f64> = get("spacings")
                .map(|s| {
                    s.split_whitespace()
                        .filter_map(|t| t.parse().ok())
                        .collect()
                })
                .unwrap_or_else(|| vec![1.0; 3]);
            if sp.len() != 3 {
                return Err(fe("spacings needs three values".into()));
            }
            tracing::warn!(
                "{}: no space directions: axes taken as L, P, S",
                path.display()
            );
            (
                Matrix3::from_diagonal(&Vector3::new(sp[0], sp[1], sp[2])),
                Vector3::zeros(),
            )
        }
    };
    if ras {
        let flip = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
        m = flip * m;
        o = flip * o;
    }
    let ty = get("type")
        .ok_or_else(|| fe("no type".into()))?
        .to_ascii_lowercase();
    let size = match ty.as_str() {
        "uchar" | "unsigned char" | "uint8" | "uint8_t" | "signed char" | "int8" | "int8_t" => 1,
        "short" | "short int" | "signed short" | "int16" | "int16_t" | "ushort"
        | "unsigned short" | "uint16" | "uint16_t" => 2,
        "int" | "signed int" | "int32" | "int32_t" | "uint" | "unsigned int" | "uint32"
        | "uint32_t" | "float" => 4,
        "double" => 8,
        other => return Err(fe(format!("type `{other}` is not supported"))),
    };
    let big = get("endian") == Some("big");
    let n = crate::limits::check_voxels(&path.display().to_string(), &sizes, size)?;
    let need = (n * size) as u64;
    let encoding = get("encoding").unwrap_or("raw");
    let payload: Vec<u8> = match get("data file").or(get("datafile")) {
        // a detached raw file may hold a skipped header before the voxels: read what its
        // length says, a compressed one as far as the inflated voxels need
        Some(f) => {
            let p = path.parent().unwrap_or(Path::new(".")).join(f);
            let len = std::fs::metadata(&p).map_err(|e| Error::io(&p, e))?.len();
            crate::io::read_bounded(&p, len.min(crate::limits::MEMORY_BYTES))?
        }
        None => bytes[pos..].to_vec(),
    };
    let data = match encoding {
        "raw" => payload,
        "gzip" | "gz" => {
            let mut out = Vec::new();
            flate2::read::GzDecoder::new(&payload[..])
                .take(need)
                .read_to_end(&mut out)
                .map_err(|e| fe(format!("gzip: {e}")))?;
            out
        }
        other => {
            return Err(fe(format!(
                "encoding `{other}` is not supported (raw, gzip)"
            )))
        }
    };
    if data.len() < n * size {
        return Err(fe(format!(
            "{} bytes of voxel data for {n} voxels of {size} bytes",
            data.len()
        )));
    }
    // raw data may be preceded by a skipped header in detached files: take the last n·size bytes
    let data = &data[data.len() - n * size..];
    let signed = !(ty.starts_with('u') || ty.starts_with("unsigned"));
    let values: Vec<f32> = data
        .chunks_exact(size)
        .map(|c| {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(c);
            if big {
                b[..size].reverse();
            }
            match (size, ty.as_str()) {
                (1, _) if signed => b[0] as i8 as f32,
                (1, _) => b[0] as f32,
                (2, _) if signed => i16::from_le_bytes([b[0], b[1]]) as f32,
                (2, _) => u16::from_le_bytes([b[0], b[1]]) as f32,
                (4, "float") => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                (4, _) if signed => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                (4, _) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                _ => f64::from_le_bytes(b) as f32,
            }
        })
        .collect();
    Volume::from_affine(
        [sizes[0], sizes[1], sizes[2]],
        &m,
        Point3::from(o),
        values,
        &path.display().to_string(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(space: &str, encoding: &str) -> String {
        format!(
            "NRRD0004\n# comment\ntype: short\ndimension: 3\nspace: {space}\nsizes: 2 3 4\nspace directions: (0.5,0,0) (0,0.6,0) (0,0,0.8)\nspace origin: (10,20,30)\nendian: little\nencoding: {encoding}\n\n"
        )
    }

    #[test]
    fn raw_and_gzip_lps_and_ras() {
        let dir = tempfile::tempdir().unwrap();
        let vals: Vec<u8> = (0..24i16).flat_map(|v| (v - 5).to_le_bytes()).collect();
        let p = dir.path().join("v.nrrd");
        let mut f = header("left-posterior-superior", "raw").into_bytes();
        f.extend(&vals);
        std::fs::write(&p, &f).unwrap();
        let v = read(&p).unwrap();
        assert_eq!(v.dims, [2, 3, 4]);
        assert!((v.spacing_mm[2] - 0.8).abs() < 1e-12);
        assert_eq!(v.origin_lps, Point3::new(10.0, 20.0, 30.0));
        assert_eq!(v.at(1, 2, 3), 18.0);
        // gzip, RAS: x and y of origin and directions flip
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut enc, &vals).unwrap();
        let mut f = header("right-anterior-superior", "gzip").into_bytes();
        f.extend(enc.finish().unwrap());
        std::fs::write(&p, &f).unwrap();
        let v = read(&p).unwrap();
        assert_eq!(v.origin_lps, Point3::new(-10.0, -20.0, 30.0));
        assert_eq!(v.axis_codes(), ["R", "A", "S"]);
        assert_eq!(v.at(0, 0, 0), -5.0);
        std::fs::write(&p, header("lps", "raw")).unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("bytes"));
    }
}
