//! JSON helpers: transforms as row-major 4×4 nested lists under frame-named keys.

use std::path::Path;

use serde::Serializer;

use crate::geometry::pose::iso_from_matrix;
use crate::geometry::{matrix_from_rows, rows_from_matrix, Iso3};
use crate::{Error, Result};

/// Serialises an isometry as row-major nested rows.
pub fn ser_iso<S: Serializer>(iso: &Iso3, s: S) -> std::result::Result<S::Ok, S::Error> {
    serde::Serialize::serialize(&rows_from_matrix(&iso.to_homogeneous()), s)
}

/// Serialises an optional isometry as row-major nested rows, or `null`.
pub fn ser_opt_iso<S: Serializer>(
    iso: &Option<Iso3>,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    serde::Serialize::serialize(&iso.map(|i| rows_from_matrix(&i.to_homogeneous())), s)
}

/// Row-major rows of an isometry, for building JSON by hand.
pub fn iso_rows(iso: &Iso3) -> [[f64; 4]; 4] {
    rows_from_matrix(&iso.to_homogeneous())
}

/// Parses a 4×4 row-major matrix from a JSON value (nested rows or 16 numbers).
pub fn iso_from_value(v: &serde_json::Value, what: &str) -> Result<Iso3> {
    let nums: Vec<f64> = match v {
        serde_json::Value::Array(rows) if rows.iter().all(|r| r.is_array()) => rows
            .iter()
            .flat_map(|r| r.as_array().cloned().unwrap_or_default())
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| Error::invalid(what, format!("{x} is not a number")))
            })
            .collect::<Result<_>>()?,
        serde_json::Value::Array(flat) => flat
            .iter()
            .map(|x| {
                x.as_f64()
                    .ok_or_else(|| Error::invalid(what, format!("{x} is not a number")))
            })
            .collect::<Result<_>>()?,
        other => {
            return Err(Error::invalid(
                what,
                format!("expected a 4x4 matrix, got {other}"),
            ))
        }
    };
    if nums.len() != 16 {
        return Err(Error::invalid(
            what,
            format!("expected 16 numbers (4x4), got {}", nums.len()),
        ));
    }
    let mut rows = [[0.0; 4]; 4];
    for (i, v) in nums.into_iter().enumerate() {
        rows[i / 4][i % 4] = v;
    }
    iso_from_matrix(&matrix_from_rows(&rows), what)
}

/// Reads the transform stored under `key` in a JSON file (or, failing that, under `"matrix"`).
pub fn read_transform(path: &Path, key: &str) -> Result<Iso3> {
    transform_of(&read_value(path)?, path, key)
}

/// A JSON file as a value; errors name the file.
pub fn read_value(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))
}

/// [`read_transform`] on a value already read from `path`.
pub fn transform_of(v: &serde_json::Value, path: &Path, key: &str) -> Result<Iso3> {
    let found = v.get(key).or_else(|| v.get("matrix")).ok_or_else(|| {
        Error::format(
            path,
            format!("no \"{key}\" (or \"matrix\") key holding a 4x4 matrix"),
        )
    })?;
    iso_from_value(found, &format!("{} \"{key}\"", path.display()))
}

/// Writes pretty JSON atomically.
pub fn write_json(path: &Path, value: &impl serde::Serialize, force: bool) -> Result<()> {
    super::atomic_write(path, force, |w| {
        serde_json::to_writer_pretty(&mut *w, value)
            .map_err(|e| Error::format(path, e.to_string()))?;
        w.write_all(b"\n").map_err(super::werr)
    })
}
