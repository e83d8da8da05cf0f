//! CT (and MR) volumes: voxels with the index → patient (LPS, mm) affine their header gives.
//! Readers: MetaImage ([`metaimage`], `.mha`/`.mhd` incl. multi-file slices) and NIfTI-1
//! ([`nifti`], `.nii`/`.nii.gz`, RAS converted to LPS), NRRD ([`nrrd`], `.nrrd`/`.nhdr`) and DICOM
//! series ([`dicom`], a folder of slices or one file of the series).

pub mod dicom;
pub mod dicom_lengths;
pub mod metaimage;
pub mod nifti;
pub mod nifti_write;
pub mod nrrd;
pub mod skin;

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use crate::geometry::Point3;
use crate::{Error, Result};

/// A scalar volume. `data[x + nx·(y + ny·z)]` is voxel `(x, y, z)`; its centre lies at
/// `origin + direction · diag(spacing) · (x, y, z)` in LPS mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Volume {
    pub dims: [usize; 3],
    pub spacing_mm: [f64; 3],
    /// Centre of voxel (0, 0, 0), LPS mm.
    pub origin_lps: Point3,
    /// Columns: the LPS directions of the index axes i, j, k (unit, orthogonal).
    pub direction: Matrix3<f64>,
    pub data: Vec<f32>,
}

impl Volume {
    /// A volume from an index → LPS affine `p = m · ijk + origin`: the spacing is the length of
    /// each column of `m`, the direction its unit columns. Errors on a zero column.
    pub fn from_affine(
        dims: [usize; 3],
        m: &Matrix3<f64>,
        origin_lps: Point3,
        data: Vec<f32>,
        what: &str,
    ) -> Result<Volume> {
        if m.iter()
            .chain(origin_lps.coords.iter())
            .any(|v| !v.is_finite())
        {
            return Err(Error::invalid(
                what,
                format!("the index-to-patient affine has NaN or infinite entries ({m:?}, origin {origin_lps})"),
            ));
        }
        let spacing_mm = [m.column(0).norm(), m.column(1).norm(), m.column(2).norm()];
        if spacing_mm.iter().any(|s| s.is_nan() || *s <= 0.0) {
            return Err(Error::invalid(
                what,
                "the index-to-patient affine has a zero axis",
            ));
        }
        let direction = Matrix3::from_columns(&[
            m.column(0) / spacing_mm[0],
            m.column(1) / spacing_mm[1],
            m.column(2) / spacing_mm[2],
        ]);
        Ok(Volume {
            dims,
            spacing_mm,
            origin_lps,
            direction,
            data,
        })
    }

    /// Replaces NaN and infinite voxels with the smallest finite value (background), says how
    /// many in a warning and returns the count; errors when no voxel is finite.
    pub fn mask_non_finite(&mut self, what: &str) -> Result<usize> {
        let bad = self.data.iter().filter(|v| !v.is_finite()).count();
        if bad == 0 {
            return Ok(0);
        }
        let Some(lo) = self
            .data
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .reduce(f32::min)
        else {
            return Err(Error::invalid(what, "every voxel is NaN or infinite"));
        };
        for v in self.data.iter_mut().filter(|v| !v.is_finite()) {
            *v = lo;
        }
        tracing::warn!(
            "{what}: {bad} of {} voxels are NaN or infinite; masked to the smallest finite value ({lo})",
            self.data.len()
        );
        Ok(bad)
    }

    /// Checks sizes, spacing and direction; `what` names the volume in errors.
    pub fn validate(&self, what: &str) -> Result<()> {
        let n: usize = self.dims.iter().product();
        if n == 0 || self.data.len() != n {
            return Err(Error::invalid(
                what,
                format!("{:?} voxels but {} values", self.dims, self.data.len()),
            ));
        }
        if self.spacing_mm.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::invalid(
                what,
                format!("spacing {:?} must be positive", self.spacing_mm),
            ));
        }
        let dev = (self.direction.transpose() * self.direction - Matrix3::identity())
            .abs()
            .max();
        if dev.is_nan() || dev >= 1e-3 {
            return Err(Error::invalid(
                what,
                "direction cosines are not orthonormal",
            ));
        }
        Ok(())
    }

    /// LPS position (mm) of a continuous voxel index.
    pub fn index_to_lps(&self, ijk: &Vector3<f64>) -> Point3 {
        self.origin_lps + self.direction * ijk.component_mul(&Vector3::from(self.spacing_mm))
    }

    /// Trilinear value at an LPS position; `None` outside the voxel grid.
    pub fn sample_lps(&self, p: &Point3) -> Option<f32> {
        let ijk = (self.direction.transpose() * (p - self.origin_lps))
            .component_div(&Vector3::from(self.spacing_mm));
        let [nx, ny, nz] = self.dims;
        let f = [ijk.x.floor(), ijk.y.floor(), ijk.z.floor()];
        if f.iter()
            .zip([nx, ny, nz])
            .any(|(&v, n)| v < 0.0 || v as usize + 1 >= n)
        {
            return None;
        }
        let (x, y, z) = (f[0] as usize, f[1] as usize, f[2] as usize);
        let (tx, ty, tz) = (
            (ijk.x - f[0]) as f32,
            (ijk.y - f[1]) as f32,
            (ijk.z - f[2]) as f32,
        );
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let plane = |z: usize| {
            lerp(
                lerp(self.at(x, y, z), self.at(x + 1, y, z), tx),
                lerp(self.at(x, y + 1, z), self.at(x + 1, y + 1, z), tx),
                ty,
            )
        };
        Some(lerp(plane(z), plane(z + 1), tz))
    }

    /// Linear index of voxel `(x, y, z)` given as signed coordinates; `None` outside the grid
    /// (so callers can treat the outside as padding).
    pub fn voxel(&self, x: i64, y: i64, z: i64) -> Option<usize> {
        let [nx, ny, nz] = self.dims;
        (x >= 0 && y >= 0 && z >= 0 && (x as usize) < nx && (y as usize) < ny && (z as usize) < nz)
            .then(|| x as usize + nx * (y as usize + ny * z as usize))
    }

    /// Value of voxel `(x, y, z)`.
    pub fn at(&self, x: usize, y: usize, z: usize) -> f32 {
        self.data[x + self.dims[0] * (y + self.dims[1] * z)]
    }

    /// The patient direction (unit, LPS) of each index axis, named as the header gives it:
    /// e.g. `["L", "P", "S"]` for an LPS-ordered volume. The largest LPS component decides.
    pub fn axis_codes(&self) -> [&'static str; 3] {
        let mut out = ["?"; 3];
        for (k, code) in out.iter_mut().enumerate() {
            let c = self.direction.column(k);
            let i = c.iamax();
            *code = match (i, c[i] > 0.0) {
                (0, true) => "L",
                (0, false) => "R",
                (1, true) => "P",
                (1, false) => "A",
                (2, true) => "S",
                _ => "I",
            };
        }
        out
    }
}

/// True when `path` names something [`read_volume`] reads: a volume file by extension, a DICOM
/// file, or a folder (of DICOM slices).
pub fn is_volume_path(path: &Path) -> bool {
    let name = path.to_string_lossy().to_ascii_lowercase();
    path.is_dir()
        || [".nii", ".nii.gz", ".mha", ".mhd", ".nrrd", ".nhdr", ".dcm"]
            .iter()
            .any(|e| name.ends_with(e))
        || dicom::is_dicom(path)
}

/// Reads a volume by extension: `.mha`, `.mhd`, `.nii`, `.nii.gz`, `.nrrd`, `.nhdr`; a folder or
/// a file of a DICOM series.
pub fn read_volume(path: &Path) -> Result<Volume> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let v = if path.is_dir() || name.ends_with(".dcm") || dicom::is_dicom(path) {
        dicom::read_series(path)?
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        metaimage::read(path)?
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti::read(path)?
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        nrrd::read(path)?
    } else {
        return Err(Error::UnsupportedFormat {
            path: path.into(),
            message: "expected .mha, .mhd, .nii, .nii.gz, .nrrd, .nhdr, or a DICOM series (folder or file)".into(),
        });
    };
    let mut v = v;
    v.validate(&path.display().to_string())?;
    v.mask_non_finite(&path.display().to_string())?;
    Ok(v)
}
