//! NIfTI-1 (`.nii`, `.nii.gz`): the 348-byte header, then voxels at `vox_offset`. The world
//! affine comes from the sform when set, else the qform, else the spacing alone (with a
//! warning); NIfTI's RAS world is converted to LPS (x and y negated).
//! Written here: the NIfTI crate pulls ndarray and more than the little this needs.

use std::io::Read;
use std::path::Path;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::Volume;
use crate::geometry::Point3;
use crate::{Error, Result};

/// Fills `buf` from `r` as far as it goes; the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..])? {
            0 => break,
            k => got += k,
        }
    }
    Ok(got)
}

/// The bytes a NIfTI-1 file reaches by its header (`vox_offset` + voxels), bounded by
/// [`crate::limits::MEMORY_BYTES`]: how far a compressed stream is inflated.
fn declared_size(head: &[u8]) -> std::result::Result<u64, String> {
    if head.len() < 348 {
        return Err(format!(
            "{} bytes: shorter than the NIfTI-1 header",
            head.len()
        ));
    }
    let le = i32::from_le_bytes([head[0], head[1], head[2], head[3]]) == 348;
    let i16_at = |o: usize| {
        let b = [head[o], head[o + 1]];
        if le {
            i16::from_le_bytes(b)
        } else {
            i16::from_be_bytes(b)
        }
    };
    let f32_at = |o: usize| {
        let b = [head[o], head[o + 1], head[o + 2], head[o + 3]];
        if le {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    };
    let n: u64 = [42, 44, 46]
        .iter()
        .map(|&o| i16_at(o).max(0) as u64)
        .product();
    let bits = i16_at(72).max(0) as u64;
    let offset = f32_at(108);
    let offset = if offset.is_finite() && offset > 0.0 {
        offset as u64
    } else {
        352
    };
    let want = offset.saturating_add(n.saturating_mul(bits.div_ceil(8).max(1)));
    if want > crate::limits::MEMORY_BYTES {
        return Err(format!(
            "the header declares {:.1} GiB of voxels, over the {} GiB a run may use",
            want as f64 / (1u64 << 30) as f64,
            crate::limits::MEMORY_BYTES >> 30
        ));
    }
    Ok(want)
}

/// Reads a NIfTI-1 volume (single file, gzip or not).
pub fn read(path: &Path) -> Result<Volume> {
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // a gzip stream is inflated only as far as the header says the file reaches
    let bytes = if raw.starts_with(&[0x1f, 0x8b]) {
        let mut dec = flate2::read::GzDecoder::new(&raw[..]);
        let mut head = vec![0u8; 352];
        let got = read_up_to(&mut dec, &mut head)
            .map_err(|e| Error::format(path, format!("gzip: {e}")))?;
        head.truncate(got);
        let want = declared_size(&head).map_err(|m| Error::format(path, m))?;
        let mut out = head;
        dec.take(want.saturating_sub(out.len() as u64))
            .read_to_end(&mut out)
            .map_err(|e| Error::format(path, format!("gzip: {e}")))?;
        out
    } else {
        raw
    };
    let fe = |m: String| Error::format(path, m);
    if bytes.len() < 348 {
        return Err(fe(format!(
            "{} bytes: shorter than the NIfTI-1 header",
            bytes.len()
        )));
    }
    let le = i32::from_le_bytes(bytes[0..4].try_into().unwrap()) == 348;
    if !le && i32::from_be_bytes(bytes[0..4].try_into().unwrap()) != 348 {
        return Err(fe("sizeof_hdr is not 348: not a NIfTI-1 file".into()));
    }
    let i16_at = |o: usize| {
        let b: [u8; 2] = bytes[o..o + 2].try_into().unwrap();
        if le {
            i16::from_le_bytes(b)
        } else {
            i16::from_be_bytes(b)
        }
    };
    let f32_at = |o: usize| {
        let b: [u8; 4] = bytes[o..o + 4].try_into().unwrap();
        if le {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    } as f64;
    let magic = &bytes[344..347];
    if magic != b"n+1" && magic != b"ni1" {
        return Err(fe("magic is not n+1 / ni1".into()));
    }
    if magic == b"ni1" {
        return Err(fe("a .hdr/.img pair: convert to a single .nii file".into()));
    }
    let ndim = i16_at(40);
    if !(3..=4).contains(&ndim) {
        return Err(fe(format!("{ndim} dimensions; only 3-D volumes are read")));
    }
    let dims = [i16_at(42), i16_at(44), i16_at(46)];
    if dims.iter().any(|&d| d < 1) || (ndim == 4 && i16_at(48) > 1) {
        return Err(fe(format!(
            "dimensions {dims:?} (and t = {}) are not a single 3-D volume",
            i16_at(48)
        )));
    }
    let dims = dims.map(|d| d as usize);
    let datatype = i16_at(70);
    let pixdim = [f32_at(80), f32_at(84), f32_at(88)];
    let qfac = if f32_at(76) < 0.0 { -1.0 } else { 1.0 };
    let vox_offset = f32_at(108);
    if !(vox_offset.is_finite() && vox_offset >= 348.0 && vox_offset.fract() == 0.0) {
        return Err(fe(format!(
            "vox_offset is {vox_offset}: voxels must start at a whole byte past the 348-byte header"
        )));
    }
    let vox_offset = vox_offset as usize;
    let (slope, inter) = (f32_at(112), f32_at(116));
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(fe(format!(
            "scl_slope {slope} / scl_inter {inter}: the intensity scaling must be finite"
        )));
    }
    let (qform_code, sform_code) = (i16_at(252), i16_at(254));
    let n = dims.iter().product::<usize>();
    crate::limits::check_memory(&path.display().to_string(), n as u64, 4)?;
    let size = match datatype {
        2 | 256 => 1,
        4 | 512 => 2,
        8 | 16 | 768 => 4,
        64 => 8,
        other => return Err(fe(format!("datatype {other} is not supported"))),
    };
    if bytes.len() < vox_offset + n * size {
        return Err(fe(format!(
            "voxel data is truncated: {} bytes for {n} voxels of {size} bytes",
            bytes.len().saturating_sub(vox_offset)
        )));
    }
    let mut data = Vec::with_capacity(n);
    for i in 0..n {
        let mut b = [0u8; 8];
        b[..size].copy_from_slice(&bytes[vox_offset + i * size..vox_offset + (i + 1) * size]);
        if !le {
            b[..size].reverse();
        }
        let v = match datatype {
            2 => b[0] as f64,
            256 => b[0] as i8 as f64,
            4 => i16::from_le_bytes([b[0], b[1]]) as f64,
            512 => u16::from_le_bytes([b[0], b[1]]) as f64,
            8 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            768 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            16 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            _ => f64::from_le_bytes(b),
        };
        data.push(if slope != 0.0 {
            (v * slope + inter) as f32
        } else {
            v as f32
        });
    }
    // index → RAS: sform rows, or qform quaternion + pixdim + qfac
    let (m_ras, o_ras) = if sform_code > 0 {
        let row = |o: usize| [f32_at(o), f32_at(o + 4), f32_at(o + 8), f32_at(o + 12)];
        let (x, y, z) = (row(280), row(296), row(312));
        (
            Matrix3::new(x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]),
            Vector3::new(x[3], y[3], z[3]),
        )
    } else if qform_code > 0 {
        let (b, c, d) = (f32_at(256), f32_at(260), f32_at(264));
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let r = UnitQuaternion::from_quaternion(Quaternion::new(a, b, c, d))
            .to_rotation_matrix()
            .into_inner();
        let s = Matrix3::from_diagonal(&Vector3::new(pixdim[0], pixdim[1], pixdim[2] * qfac));
        (r * s, Vector3::new(f32_at(268), f32_at(272), f32_at(276)))
    } else {
        tracing::warn!(
            "{}: neither sform nor qform is set; using the spacing alone (orientation unknown)",
            path.display()
        );
        (
            Matrix3::from_diagonal(&Vector3::new(pixdim[0], pixdim[1], pixdim[2])),
            Vector3::zeros(),
        )
    };
    // RAS → LPS: negate the first two rows
    let flip = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
    let m = flip * m_ras;
    let o = flip * o_ras;
    Volume::from_affine(dims, &m, Point3::from(o), data, &path.display().to_string())
}
