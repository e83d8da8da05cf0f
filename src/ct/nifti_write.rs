//! Writing NIfTI-1 (`.nii` or `.nii.gz`): int16 voxels, the LPS affine stored as an RAS sform
//! (x and y rows negated), so any NIfTI reader (ITK, Slicer, nibabel) puts voxels where camreg does.

use std::io::Write;
use std::path::Path;

use super::Volume;
use crate::{Error, Result};

/// Writes `v` rounded to int16 (HU), atomically; `.gz` in the name compresses.
pub fn write(path: &Path, v: &Volume, force: bool) -> Result<()> {
    v.validate("volume to write")?;
    let mut h = vec![0u8; 352];
    let put_i16 = |h: &mut Vec<u8>, o: usize, x: i16| h[o..o + 2].copy_from_slice(&x.to_le_bytes());
    let put_f32 = |h: &mut Vec<u8>, o: usize, x: f32| h[o..o + 4].copy_from_slice(&x.to_le_bytes());
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    put_i16(&mut h, 40, 3);
    for k in 0..3 {
        put_i16(&mut h, 42 + 2 * k, v.dims[k] as i16);
    }
    for k in 3..7 {
        put_i16(&mut h, 42 + 2 * k, 1);
    }
    put_i16(&mut h, 70, 4); // datatype: int16
    put_i16(&mut h, 72, 16); // bitpix
    put_f32(&mut h, 76, 1.0); // qfac
    for k in 0..3 {
        put_f32(&mut h, 80 + 4 * k, v.spacing_mm[k] as f32);
    }
    put_f32(&mut h, 108, 352.0); // vox_offset
    put_f32(&mut h, 112, 1.0); // scl_slope
    h[123] = 2 | 8; // xyzt_units: mm, s
    put_i16(&mut h, 252, 0); // qform_code
    put_i16(&mut h, 254, 1); // sform_code: scanner
                             // sform rows in RAS: negate the LPS x and y rows
    let m = v.direction * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(v.spacing_mm));
    for (r, sign) in [(0usize, -1.0), (1, -1.0), (2, 1.0)] {
        for c in 0..3 {
            put_f32(&mut h, 280 + 16 * r + 4 * c, (sign * m[(r, c)]) as f32);
        }
        put_f32(&mut h, 280 + 16 * r + 12, (sign * v.origin_lps[r]) as f32);
    }
    h[148..148 + 22].copy_from_slice(b"camreg synthesised CT\0");
    h[344..348].copy_from_slice(b"n+1\0");
    let mut body = h;
    body.reserve(v.data.len() * 2);
    for &x in &v.data {
        body.extend((x.round().clamp(-32768.0, 32767.0) as i16).to_le_bytes());
    }
    let gz = path.to_string_lossy().ends_with(".gz");
    crate::io::atomic_write(path, force, |w| {
        if gz {
            let mut enc = flate2::write::GzEncoder::new(w, flate2::Compression::fast());
            enc.write_all(&body).map_err(|e| Error::io(path, e))?;
            enc.finish().map_err(|e| Error::io(path, e))?;
            Ok(())
        } else {
            w.write_all(&body).map_err(|e| Error::io(path, e))
        }
    })
}
