//! DICOM CT series (through dicom-rs): one file per slice, stacked along the slice normal by
//! Image Position (Patient), never by file name or instance number. DICOM's patient coordinates
//! are LPS already; the index → LPS affine is built from Image Orientation (Patient) (row and
//! column direction cosines), Pixel Spacing (row spacing, then column spacing) and the distance
//! between slice positions. Values are Hounsfield units: stored value × Rescale Slope + Rescale
//! Intercept.
//!
//! Only uncompressed transfer syntaxes are read (implicit and explicit VR little endian, the
//! common export of scanners and PACS); a compressed series is refused with its syntax named
//! (decompress it first, e.g. with `gdcmconv --raw` or `dcmdjpeg`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dicom_core::value::{PrimitiveValue, Value};
use dicom_dictionary_std::tags;
use dicom_object::{open_file, DefaultDicomObject};
use nalgebra::{Matrix3, Vector3};

use super::Volume;
use crate::geometry::Point3;
use crate::{Error, Result};

const UNCOMPRESSED: [(&str, &str); 3] = [
    ("1.2.840.10008.1.2", "implicit VR little endian"),
    ("1.2.840.10008.1.2.1", "explicit VR little endian"),
    ("1.2.840.10008.1.2.2", "explicit VR big endian"),
];

/// One slice's header and pixels.
struct Slice {
    path: PathBuf,
    rows: usize,
    cols: usize,
    /// Row direction (increasing column index) and column direction (increasing row index).
    row_dir: Vector3<f64>,
    col_dir: Vector3<f64>,
    /// Pixel Spacing: (between rows, between columns), mm.
    spacing: [f64; 2],
    position: Point3,
    values: Vec<f32>,
}

/// True when `path` looks like a DICOM file (the "DICM" magic after the 128-byte preamble).
pub fn is_dicom(path: &Path) -> bool {
    use std::io::Read;
    let mut buf = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut buf))
        .map(|_| &buf[128..] == b"DICM")
        .unwrap_or(false)
}

/// Reads the series in folder `dir` (or the series of the file `dir` names, with its siblings).
/// Errors name the file at fault: several series in one folder, slices that disagree in size,
/// orientation or spacing, repeated or unevenly spaced positions, compressed pixels.
pub fn read_series(path: &Path) -> Result<Volume> {
    let (dir, wanted_series) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let obj = open(path)?;
        (
            path.parent().unwrap_or(Path::new(".")).to_path_buf(),
            Some(text(&obj, tags::SERIES_INSTANCE_UID, path)?),
        )
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io(&dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_dicom(p))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::format(
            &dir,
            "no DICOM files (no DICM magic) in the folder",
        ));
    }
    let mut series: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for f in files {
        let obj = open(&f)?;
        series
            .entry(text(&obj, tags::SERIES_INSTANCE_UID, &f)?)
            .or_default()
            .push(f);
    }
    let files = match wanted_series {
        Some(uid) => series.remove(&uid).unwrap_or_default(),
        None if series.len() == 1 => series.into_values().next().unwrap_or_default(),
        None => {
            return Err(Error::format(
                &dir,
                format!(
                    "{} series in one folder ({}); pass a file of the one to read",
                    series.len(),
                    series.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ))
        }
    };
    let mut slices: Vec<Slice> = files.iter().map(|f| read_slice(f)).collect::<Result<_>>()?;
    stack(&mut slices, &dir)
}

fn open(path: &Path) -> Result<DefaultDicomObject> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    super::dicom_lengths::check(&bytes)
        .map_err(|e| Error::format(path, format!("not a readable DICOM file: {e}")))?;
    open_file(path).map_err(|e| Error::format(path, format!("not a readable DICOM file: {e}")))
}

fn text(obj: &DefaultDicomObject, tag: dicom_core::Tag, path: &Path) -> Result<String> {
    obj.element(tag)
        .ok()
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim().trim_end_matches('\0').to_string())
        .ok_or_else(|| Error::format(path, format!("missing {tag}")))
}

fn floats(
    obj: &DefaultDicomObject,
    tag: dicom_core::Tag,
    n: usize,
    path: &Path,
) -> Result<Vec<f64>> {
    let v = obj
        .element(tag)
        .ok()
        .and_then(|e| e.to_multi_float64().ok())
        .ok_or_else(|| Error::format(path, format!("missing or unreadable {tag}")))?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::format(
            path,
            format!(
                "{tag} holds {} values, expected {n} finite numbers",
                v.len()
            ),
        ));
    }
    Ok(v)
}

fn int(obj: &DefaultDicomObject, tag: dicom_core::Tag, path: &Path) -> Result<i64> {
    obj.element(tag)
        .ok()
        .and_then(|e| e.to_int::<i64>().ok())
        .ok_or_else(|| Error::format(path, format!("missing or unreadable {tag}")))
}

fn optional_float(obj: &DefaultDicomObject, tag: dicom_core::Tag, default: f64) -> f64 {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_float64().ok())
        .unwrap_or(default)
}

fn read_slice(path: &Path) -> Result<Slice> {
    let obj = open(path)?;
    let ts = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches('\0')
        .to_string();
    if !UNCOMPRESSED.iter().any(|(uid, _)| *uid == ts) {
        return Err(Error::format(
            path,
            format!("transfer syntax {ts} (compressed pixels) is not read; decompress the series first (gdcmconv --raw, dcmdjpeg)"),
        ));
    }
    let rows = int(&obj, tags::ROWS, path)? as usize;
    let cols = int(&obj, tags::COLUMNS, path)? as usize;
    let samples = obj
        .element_opt(tags::SAMPLES_PER_PIXEL)
        .ok()
        .flatten()
        .and_then(|e| e.to_int::<i64>().ok())
        .unwrap_or(1);
    if samples != 1 || rows == 0 || cols == 0 {
        return Err(Error::format(
            path,
            format!(
                "{rows}×{cols} pixels of {samples} samples: a CT slice has one sample per pixel"
            ),
        ));
    }
    let bits = int(&obj, tags::BITS_ALLOCATED, path)?;
    let signed = int(&obj, tags::PIXEL_REPRESENTATION, path)? == 1;
    let slope = optional_float(&obj, tags::RESCALE_SLOPE, 1.0);
    let intercept = optional_float(&obj, tags::RESCALE_INTERCEPT, 0.0);
    let iop = floats(&obj, tags::IMAGE_ORIENTATION_PATIENT, 6, path)?;
    let ipp = floats(&obj, tags::IMAGE_POSITION_PATIENT, 3, path)?;
    let ps = floats(&obj, tags::PIXEL_SPACING, 2, path)?;
    let row_dir = Vector3::new(iop[0], iop[1], iop[2]);
    let col_dir = Vector3::new(iop[3], iop[4], iop[5]);
    if (row_dir.norm() - 1.0).abs() > 1e-3
        || (col_dir.norm() - 1.0).abs() > 1e-3
        || row_dir.dot(&col_dir).abs() > 1e-3
        || ps.iter().any(|s| *s <= 0.0)
    {
        return Err(Error::format(
            path,
            format!("Image Orientation (Patient) {iop:?} is not two orthonormal directions, or Pixel Spacing {ps:?} is not positive"),
        ));
    }
    let n = rows * cols;
    let elem = obj
        .element(tags::PIXEL_DATA)
        .map_err(|_| Error::format(path, "no Pixel Data"))?;
    let raw: Vec<f64> = match (elem.value(), bits) {
        (Value::Primitive(PrimitiveValue::U16(v)), 16) => v
            .iter()
            .map(|&x| if signed { x as i16 as f64 } else { x as f64 })
            .collect(),
        (Value::Primitive(PrimitiveValue::I16(v)), 16) => v.iter().map(|&x| x as f64).collect(),
        (Value::Primitive(PrimitiveValue::U8(b)), 16) => b
            .chunks_exact(2)
            .map(|c| {
                let u = u16::from_le_bytes([c[0], c[1]]);
                if signed {
                    u as i16 as f64
                } else {
                    u as f64
                }
            })
            .collect(),
        (Value::Primitive(PrimitiveValue::U8(b)), 8) => b
            .iter()
            .map(|&x| if signed { x as i8 as f64 } else { x as f64 })
            .collect(),
        (Value::Primitive(PrimitiveValue::U8(b)), 32) => b
            .chunks_exact(4)
            .map(|c| {
                let u = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                if signed {
                    u as i32 as f64
                } else {
                    u as f64
                }
            })
            .collect(),
        (Value::PixelSequence(_), _) => {
            return Err(Error::format(
                path,
                "encapsulated (compressed) Pixel Data is not read",
            ))
        }
        _ => {
            return Err(Error::format(
                path,
                format!("Pixel Data of {bits} bits allocated in an unexpected encoding"),
            ))
        }
    };
    if raw.len() < n {
        return Err(Error::format(
            path,
            format!(
                "Pixel Data holds {} values for {rows}×{cols} pixels",
                raw.len()
            ),
        ));
    }
    Ok(Slice {
        path: path.to_path_buf(),
        rows,
        cols,
        row_dir,
        col_dir,
        spacing: [ps[0], ps[1]],
        position: Point3::new(ipp[0], ipp[1], ipp[2]),
        values: raw[..n]
            .iter()
            .map(|&v| (v * slope + intercept) as f32)
            .collect(),
    })
}

/// Sorts slices along their normal and builds the volume; checks they form one regular grid.
fn stack(slices: &mut [Slice], dir: &Path) -> Result<Volume> {
    let normal = slices[0].row_dir.cross(&slices[0].col_dir);
    let first = &slices[0];
    for s in slices.iter() {
        let same = s.rows == first.rows
            && s.cols == first.cols
            && (s.row_dir - first.row_dir).norm() < 1e-4
            && (s.col_dir - first.col_dir).norm() < 1e-4
            && (s.spacing[0] - first.spacing[0]).abs() < 1e-4
            && (s.spacing[1] - first.spacing[1]).abs() < 1e-4;
        if !same {
            return Err(Error::format(
                &s.path,
                format!(
                    "slice differs from {} in size, orientation or pixel spacing",
                    first.path.display()
                ),
            ));
        }
    }
    slices.sort_by(|a, b| {
        a.position
            .coords
            .dot(&normal)
            .total_cmp(&b.position.coords.dot(&normal))
    });
    let first = &slices[0];
    let along: Vec<f64> = slices
        .iter()
        .map(|s| s.position.coords.dot(&normal))
        .collect();
    if slices.len() < 2 {
        return Err(Error::format(
            &first.path,
            "a series of one slice: a CT volume needs at least two (the slice spacing is unknown)",
        ));
    }
    let step = (along[along.len() - 1] - along[0]) / (slices.len() - 1) as f64;
    // a repeated slice first: it also skews the average step the gaps are judged by
    for (k, w) in along.windows(2).enumerate() {
        if w[1] - w[0] < 1e-3 {
            return Err(Error::format(
                &slices[k + 1].path,
                format!("same slice position as {}", slices[k].path.display()),
            ));
        }
    }
    for (k, w) in along.windows(2).enumerate() {
        let gap = w[1] - w[0];
        if (gap - step).abs() > 0.01 * step.abs().max(1e-3) + 1e-3 {
            return Err(Error::format(
                &slices[k + 1].path,
                format!("slice gap {gap:.3} mm where the series averages {step:.3} mm: a missing slice or a variable spacing"),
            ));
        }
    }
    // slices must sit on one line along the normal (no gantry tilt)
    let origin = slices[0].position;
    let slice_axis = if slices.len() > 1 {
        (slices[slices.len() - 1].position - origin) / (slices.len() - 1) as f64
    } else {
        normal * step
    };
    if slices.len() > 1 && slice_axis.normalize().dot(&normal) < 0.9999 {
        return Err(Error::format(
            dir,
            "slice positions do not step along the slice normal (gantry tilt): resample the series first",
        ));
    }
    let (nx, ny, nz) = (first.cols, first.rows, slices.len());
    let mut data = Vec::with_capacity(nx * ny * nz);
    for s in slices.iter() {
        data.extend_from_slice(&s.values);
    }
    // index i: columns (along the row direction), j: rows (along the column direction), k: slices
    let m = Matrix3::from_columns(&[
        first.row_dir * first.spacing[1],
        first.col_dir * first.spacing[0],
        slice_axis,
    ]);
    Volume::from_affine([nx, ny, nz], &m, origin, data, &dir.display().to_string())
}
