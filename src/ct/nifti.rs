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

/// The header's fields in the file's byte order (`sizeof_hdr` = 348 says which).
struct Header<'a> {
    b: &'a [u8],
    le: bool,
}

impl<'a> Header<'a> {
    fn new(b: &'a [u8]) -> std::result::Result<Self, String> {
        if b.len() < 348 {
            return Err(format!(
                "{} bytes: shorter than the NIfTI-1 header",
                b.len()
            ));
        }
        let word = [b[0], b[1], b[2], b[3]];
        let le = i32::from_le_bytes(word) == 348;
        if !le && i32::from_be_bytes(word) != 348 {
            return Err("sizeof_hdr is not 348: not a NIfTI-1 file".into());
        }
        Ok(Header { b, le })
    }

    fn i16(&self, o: usize) -> i16 {
        let w = [self.b[o], self.b[o + 1]];
        if self.le {
            i16::from_le_bytes(w)
        } else {
            i16::from_be_bytes(w)
        }
    }

    fn f32(&self, o: usize) -> f64 {
        let w = [self.b[o], self.b[o + 1], self.b[o + 2], self.b[o + 3]];
        (if self.le {
            f32::from_le_bytes(w)
        } else {
            f32::from_be_bytes(w)
        }) as f64
    }

    /// The bytes the file reaches by its header (`vox_offset` + voxels), bounded by
    /// [`crate::limits::MEMORY_BYTES`]: how far a compressed stream is inflated.
    fn declared_size(&self) -> std::result::Result<u64, String> {
        let n: u64 = [42, 44, 46]
            .iter()
            .map(|&o| self.i16(o).max(0) as u64)
            .product();
        let bits = self.i16(72).max(0) as u64;
        let offset = self.f32(108);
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
}

/// Reads a NIfTI-1 volume (single file, gzip or not).
pub fn read(path: &Path) -> Result<Volume> {
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // a gzip stream is inflated only as far as the header says the file reaches
    let bytes = if raw.starts_with(&[0x1f, 0x8b]) {
        let mut dec = flate2::read::GzDecoder::new(&raw[..]);
        let mut out = Vec::new();
        let gz = |e: std::io::Error| Error::format(path, format!("gzip: {e}"));
        (&mut dec).take(352).read_to_end(&mut out).map_err(gz)?;
        let want = Header::new(&out)
            .and_then(|h| h.declared_size())
            .map_err(|m| Error::format(path, m))?;
        dec.take(want.saturating_sub(out.len() as u64))
            .read_to_end(&mut out)
            .map_err(gz)?;
        out
    } else {
        raw
    };
    let fe = |m: String| Error::format(path, m);
    let h = Header::new(&bytes).map_err(fe)?;
    let le = h.le;
    let magic = &bytes[344..347];
    if magic != b"n+1" && magic != b"ni1" {
        return Err(fe("magic is not n+1 / ni1".into()));
    }
    if magic == b"ni1" {
        return Err(fe("a .hdr/.img pair: convert to a single .nii file".into()));
    }
    let ndim = h.i16(40);
    if !(3..=4).contains(&ndim) {
        return Err(fe(format!("{ndim} dimensions; only 3-D volumes are read")));
    }
    let dims = [h.i16(42), h.i16(44), h.i16(46)];
    if dims.iter().any(|&d| d < 1) || (ndim == 4 && h.i16(48) > 1) {
        return Err(fe(format!(
            "dimensions {dims:?} (and t = {}) are not a single 3-D volume",
            h.i16(48)
        )));
    }
    let dims = dims.map(|d| d as usize);
    let datatype = h.i16(70);
    let pixdim = [h.f32(80), h.f32(84), h.f32(88)];
    let qfac = if h.f32(76) < 0.0 { -1.0 } else { 1.0 };
    let vox_offset = h.f32(108);
    if !(vox_offset.is_finite() && vox_offset >= 348.0 && vox_offset.fract() == 0.0) {
        return Err(fe(format!(
            "vox_offset is {vox_offset}: voxels must start at a whole byte past the 348-byte header"
        )));
    }
    if vox_offset as f64 > bytes.len() as f64 {
        return Err(fe(format!(
            "vox_offset {vox_offset} lies past the end of the file ({} bytes)",
            bytes.len()
        )));
    }
    let vox_offset = vox_offset as usize;
    let (slope, inter) = (h.f32(112), h.f32(116));
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(fe(format!(
            "scl_slope {slope} / scl_inter {inter}: the intensity scaling must be finite"
        )));
    }
    let (qform_code, sform_code) = (h.i16(252), h.i16(254));
    let size = match datatype {
        2 | 256 => 1,
        4 | 512 => 2,
        8 | 16 | 768 => 4,
        64 => 8,
        other => return Err(fe(format!("datatype {other} is not supported"))),
    };
    let n = crate::limits::check_voxels(&path.display().to_string(), &dims, size)?;
    if vox_offset
        .checked_add(n * size)
        .is_none_or(|need| bytes.len() < need)
    {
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
        let row = |o: usize| [h.f32(o), h.f32(o + 4), h.f32(o + 8), h.f32(o + 12)];
        let (x, y, z) = (row(280), row(296), row(312));
        (
            Matrix3::new(x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]),
            Vector3::new(x[3], y[3], z[3]),
        )
    } else if qform_code > 0 {
        let (b, c, d) = (h.f32(256), h.f32(260), h.f32(264));
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let r = UnitQuaternion::from_quaternion(Quaternion::new(a, b, c, d))
            .to_rotation_matrix()
            .into_inner();
        let s = Matrix3::from_diagonal(&Vector3::new(pixdim[0], pixdim[1], pixdim[2] * qfac));
        (r * s, Vector3::new(h.f32(268), h.f32(272), h.f32(276)))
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
