//! MetaImage (ITK's `.mha` / `.mhd`): a text header of `Key = value` lines, then raw voxels,
//! inline (`ElementDataFile = LOCAL`), in one file, in a numbered series
//! (`name.%d first last step`) or in a `LIST` of files. MetaImage world coordinates are LPS.
//! Written here: no maintained crate reads MetaImage.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Matrix3;

use super::Volume;
use crate::geometry::Point3;
use crate::{Error, Result};

/// Reads a MetaImage volume.
pub fn read(path: &Path) -> Result<Volume> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let fe = |m: String| Error::format(path, m);
    let mut h: HashMap<String, String> = HashMap::new();
    let mut pos = 0;
    let mut data_file = None;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map_or(bytes.len(), |i| pos + i);
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = (end + 1).min(bytes.len());
        if line.is_empty() {
            continue;
        }
        let (k, v) = line
            .split_once('=')
            .ok_or_else(|| fe(format!("header line `{line}` is not `Key = value`")))?;
        let (k, v) = (k.trim().to_string(), v.trim().to_string());
        if k == "ElementDataFile" {
            data_file = Some(v);
            break; // always the last header line
        }
        h.insert(k, v);
    }
    let data_file = data_file.ok_or_else(|| fe("no ElementDataFile line".into()))?;
    let nums = |k: &str| -> Result<Vec<f64>> {
        h.get(k)
            .map(|s| {
                s.split_whitespace()
                    .map(|t| {
                        t.parse::<f64>()
                            .map_err(|_| fe(format!("{k}: `{t}` is not a number")))
                    })
                    .collect()
            })
            .unwrap_or_else(|| Ok(Vec::new()))
    };
    if h.get("NDims").map(String::as_str) != Some("3") {
        return Err(fe(format!(
            "NDims is {:?}; only 3-D volumes are read",
            h.get("NDims")
        )));
    }
    let dims = nums("DimSize")?;
    if dims.len() != 3 || dims.iter().any(|d| *d < 1.0 || d.fract() != 0.0) {
        return Err(fe(format!(
            "DimSize {dims:?} is not three positive integers"
        )));
    }
    let dims = [dims[0] as usize, dims[1] as usize, dims[2] as usize];
    let spacing = match nums("ElementSpacing")? {
        v if v.len() == 3 => [v[0], v[1], v[2]],
        v if v.is_empty() => [1.0; 3],
        v => return Err(fe(format!("ElementSpacing {v:?} needs three values"))),
    };
    let origin = ["Offset", "Origin", "Position"]
        .iter()
        .map(|k| nums(k))
        .find(|v| v.as_ref().is_ok_and(|v| !v.is_empty()))
        .transpose()?
        .unwrap_or_else(|| vec![0.0; 3]);
    if origin.len() != 3 {
        return Err(fe(format!("Offset {origin:?} needs three values")));
    }
    let tm = ["TransformMatrix", "Orientation", "Rotation"]
        .iter()
        .map(|k| nums(k))
        .find(|v| v.as_ref().is_ok_and(|v| !v.is_empty()))
        .transpose()?;
    // ITK writes the direction of index axis i as values 3i..3i+3 (MetaImageIO), so the nine
    // numbers are the direction matrix's columns, one after another
    let direction = match tm {
        Some(m) if m.len() == 9 => Matrix3::from_column_slice(&m),
        Some(m) => {
            return Err(fe(format!(
                "TransformMatrix has {} values, expected 9",
                m.len()
            )))
        }
        None => {
            tracing::warn!(
                "{}: no TransformMatrix: index axes taken as L, P, S (MetaImage's default)",
                path.display()
            );
            Matrix3::identity()
        }
    };
    let msb = ["ElementByteOrderMSB", "BinaryDataByteOrderMSB"]
        .iter()
        .any(|k| h.get(*k).is_some_and(|v| v.eq_ignore_ascii_case("true")));
    if h.get("CompressedData")
        .is_some_and(|v| v.eq_ignore_ascii_case("true"))
    {
        return Err(fe(
            "CompressedData = True is not supported; store the volume uncompressed".into(),
        ));
    }
    let etype = h
        .get("ElementType")
        .cloned()
        .ok_or_else(|| fe("no ElementType".into()))?;
    let size = match etype.as_str() {
        "MET_UCHAR" | "MET_CHAR" => 1,
        "MET_USHORT" | "MET_SHORT" => 2,
        "MET_UINT" | "MET_INT" | "MET_FLOAT" => 4,
        "MET_DOUBLE" => 8,
        other => return Err(fe(format!("ElementType {other} is not supported"))),
    };
    let n = crate::limits::check_voxels(&path.display().to_string(), &dims, size)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    // data files are read only as far as the header's voxels reach (a stream that never ends,
    // or a file far longer, is not followed)
    let need = n * size;
    let read_part =
        |p: &Path, have: usize| crate::io::read_bounded(p, need.saturating_sub(have) as u64);
    let raw: Vec<u8> = if data_file == "LOCAL" {
        bytes[pos..].to_vec()
    } else if data_file.starts_with("LIST") {
        let text = String::from_utf8_lossy(&bytes[pos..]).to_string();
        let mut all = Vec::new();
        for f in text.split_whitespace() {
            let p = dir.join(f);
            all.extend(read_part(&p, all.len())?);
        }
        all
    } else if data_file.contains('%') {
        let parts: Vec<&str> = data_file.split_whitespace().collect();
        if parts.len() != 4 {
            return Err(fe(format!(
                "ElementDataFile `{data_file}`: a pattern needs `name first last step`"
            )));
        }
        let int = |s: &str| {
            s.parse::<i64>()
                .map_err(|_| fe(format!("ElementDataFile: `{s}` is not an integer")))
        };
        let (first, last, step) = (int(parts[1])?, int(parts[2])?, int(parts[3])?);
        if step == 0 {
            return Err(fe("ElementDataFile: step 0".into()));
        }
        let mut all = Vec::new();
        let mut i = first;
        while (step > 0 && i <= last) || (step < 0 && i >= last) {
            let p = dir.join(parts[0].replacen("%d", &i.to_string(), 1));
            all.extend(read_part(&p, all.len())?);
            i += step;
        }
        all
    } else {
        let p = dir.join(&data_file);
        read_part(&p, 0)?
    };
    if raw.len() < n * size {
        return Err(fe(format!(
            "{} bytes of voxel data for {n} voxels of {size} bytes",
            raw.len()
        )));
    }
    let word = |i: usize| -> [u8; 8] {
        let mut b = [0u8; 8];
        b[..size].copy_from_slice(&raw[i * size..(i + 1) * size]);
        if msb {
            b[..size].reverse();
        }
        b
    };
    let data: Vec<f32> = (0..n)
        .map(|i| {
            let b = word(i);
            match etype.as_str() {
                "MET_UCHAR" => b[0] as f32,
                "MET_CHAR" => b[0] as i8 as f32,
                "MET_USHORT" => u16::from_le_bytes([b[0], b[1]]) as f32,
                "MET_SHORT" => i16::from_le_bytes([b[0], b[1]]) as f32,
                "MET_UINT" => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                "MET_INT" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                "MET_FLOAT" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                _ => f64::from_le_bytes(b) as f32,
            }
        })
        .collect();
    Ok(Volume {
        dims,
        spacing_mm: spacing,
        origin_lps: Point3::new(origin[0], origin[1], origin[2]),
        direction,
        data,
    })
}
