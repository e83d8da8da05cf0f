//! PLY (ASCII and binary) through `ply-rs-bw`: vertices with optional normals, colours,
//! labels and further scalar properties; faces as vertex-index lists (polygons fanned into
//! triangles).

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Ply, Property, PropertyDef, PropertyType,
    ScalarType,
};
use ply_rs_bw::writer::Writer;

use crate::cloud::PointCloud;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};

const COLOR_KEYS: [[&str; 3]; 3] = [
    ["red", "green", "blue"],
    ["r", "g", "b"],
    ["diffuse_red", "diffuse_green", "diffuse_blue"],
];
const KNOWN: [&str; 8] = ["x", "y", "z", "nx", "ny", "nz", "label", "alpha"];

fn scalar(e: &DefaultElement, key: &str) -> Option<f64> {
    match e.get(key)? {
        Property::Char(v) => Some(*v as f64),
        Property::UChar(v) => Some(*v as f64),
        Property::Short(v) => Some(*v as f64),
        Property::UShort(v) => Some(*v as f64),
        Property::Int(v) => Some(*v as f64),
        Property::UInt(v) => Some(*v as f64),
        Property::Float(v) => Some(*v as f64),
        Property::Double(v) => Some(*v),
        _ => None,
    }
}

/// Checks the header's element counts against the bytes after `end_header`: `ply-rs` reserves
/// room for every declared element before reading one, so `element vertex 100000000` in a
/// 1 kB file would cost gigabytes. Each record takes at least its fixed-size properties' bytes
/// (binary) or one byte (ASCII).
fn check_counts(
    elements: &ply_rs_bw::ply::KeyMap<ElementDef>,
    buf: &[u8],
) -> std::result::Result<(), String> {
    let body = buf
        .windows(10)
        .position(|w| w == b"end_header")
        .and_then(|at| {
            buf[at..]
                .iter()
                .position(|&c| c == b'\n')
                .map(|n| at + n + 1)
        })
        .map_or(0, |start| buf.len() - start);
    let ascii = buf.starts_with(b"ply") && {
        let head = String::from_utf8_lossy(&buf[..buf.len().min(64)]).into_owned();
        head.contains("format ascii")
    };
    let size = |t: &ScalarType| match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    };
    let mut need: u128 = 0;
    for (name, e) in elements {
        let record: u128 = if ascii {
            1
        } else {
            e.properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(t) => size(t),
                    PropertyType::List(count, _) => size(count),
                })
                .sum::<u128>()
                .max(1)
        };
        need += e.count as u128 * record;
        if need > body as u128 {
            return Err(format!(
                "element `{name}` declares {} records: more than the {body} bytes after the header hold",
                e.count
            ));
        }
    }
    Ok(())
}

/// Reads a PLY file: the vertex element as a cloud (units as stored) and any faces.
pub fn read(path: &Path) -> Result<(PointCloud, Vec<[u32; 3]>)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    read_from(&mut BufReader::new(file), path)
}

/// Reads PLY from any reader; `path` names the source in errors.
pub fn read_from(
    reader: &mut impl std::io::Read,
    path: &Path,
) -> Result<(PointCloud, Vec<[u32; 3]>)> {
    let mut buf = Vec::new();
    reader
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    let parser = Parser::<DefaultElement>::new();
    let invalid = |e: ply_rs_bw::parser::ParseError| {
        Error::format(path, format!("not a valid PLY file: {e}"))
    };
    let header = parser.read_ply_header(&mut &buf[..]).map_err(invalid)?;
    check_counts(&header.elements, &buf).map_err(|m| Error::format(path, m))?;
    let ply = parser.read_ply(&mut &buf[..]).map_err(invalid)?;
    let def = ply
        .header
        .elements
        .get("vertex")
        .ok_or_else(|| Error::format(path, "no `vertex` element in the header"))?;
    for k in ["x", "y", "z"] {
        if !def.properties.contains_key(k) {
            return Err(Error::format(
                path,
                format!("vertex element has no `{k}` property"),
            ));
        }
    }
    let verts = ply.payload.get("vertex").map(Vec::as_slice).unwrap_or(&[]);
    if verts.len() != def.count {
        return Err(Error::format(
            path,
            format!(
                "header declares {} vertices, body holds {}",
                def.count,
                verts.len()
            ),
        ));
    }
    let get = |e: &DefaultElement, k: &str, i: usize| {
        scalar(e, k).ok_or_else(|| {
            Error::format(path, format!("vertex {i}: `{k}` missing or not a number"))
        })
    };
    let mut cloud = PointCloud::default();
    for (i, v) in verts.iter().enumerate() {
        cloud.points.push(Point3::new(
            get(v, "x", i)?,
            get(v, "y", i)?,
            get(v, "z", i)?,
        ));
    }
    if ["nx", "ny", "nz"]
        .iter()
        .all(|k| def.properties.contains_key(*k))
    {
        let mut ns = Vec::with_capacity(verts.len());
        for (i, v) in verts.iter().enumerate() {
            let n = Vector3::new(get(v, "nx", i)?, get(v, "ny", i)?, get(v, "nz", i)?);
            ns.push(n.try_normalize(1e-12).unwrap_or(n));
        }
        cloud.normals = Some(ns);
    }
    let mut color_names: Vec<&str> = Vec::new();
    if let Some(keys) = COLOR_KEYS
        .iter()
        .find(|ks| ks.iter().all(|k| def.properties.contains_key(*k)))
    {
        color_names.extend(keys);
        let float = matches!(
            def.properties[keys[0]].data_type,
            PropertyType::Scalar(ScalarType::Float | ScalarType::Double)
        );
        let mut cs = Vec::with_capacity(verts.len());
        for (i, v) in verts.iter().enumerate() {
            let mut c = [0u8; 3];
            for (k, key) in keys.iter().enumerate() {
                let x = get(v, key, i)?;
                c[k] = if float {
                    (x * 255.0).round().clamp(0.0, 255.0) as u8
                } else {
                    x.clamp(0.0, 255.0) as u8
                };
            }
            cs.push(c);
        }
        cloud.colors = Some(cs);
    }
    if def.properties.contains_key("label") {
        let mut ls = Vec::with_capacity(verts.len());
        for (i, v) in verts.iter().enumerate() {
            ls.push(get(v, "label", i)? as i32);
        }
        cloud.labels = Some(ls);
    }
    for (name, pdef) in def.properties.iter() {
        if KNOWN.contains(&name.as_str()) || color_names.contains(&name.as_str()) {
            continue;
        }
        if let PropertyType::Scalar(_) = pdef.data_type {
            let vals = verts
                .iter()
                .enumerate()
                .map(|(i, v)| get(v, name, i))
                .collect::<Result<Vec<_>>>()?;
            cloud.scalars.push((name.clone(), vals));
        }
    }
    let mut faces = Vec::new();
    if let Some(fs) = ply.payload.get("face") {
        for (i, f) in fs.iter().enumerate() {
            let list = f
                .get("vertex_indices")
                .or_else(|| f.get("vertex_index"))
                .ok_or_else(|| {
                    Error::format(path, format!("face {i} has no vertex_indices list"))
                })?;
            let idx = list.to_u32_list().ok_or_else(|| {
                let shown: String = format!("{list:?}").chars().take(80).collect();
                Error::format(
                    path,
                    format!("face {i}: vertex_indices {shown} is not a list of indices ≥ 0"),
                )
            })?;
            if idx.len() < 3 {
                return Err(Error::format(
                    path,
                    format!("face {i} has {} vertices", idx.len()),
                ));
            }
            for k in 1..idx.len() - 1 {
                faces.push([idx[0], idx[k], idx[k + 1]]);
            }
        }
    }
    Ok((cloud, faces))
}

/// Writes a cloud and optional triangles as PLY (binary little-endian unless `ascii`).
/// Positions and normals as float, colours as uchar, labels as int, scalars as float.
pub fn write(
    out: &mut dyn Write,
    cloud: &PointCloud,
    faces: &[[u32; 3]],
    ascii: bool,
) -> Result<()> {
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = if ascii {
        Encoding::Ascii
    } else {
        Encoding::BinaryLittleEndian
    };
    ply.header
        .comments
        .push("written by camreg; units: mm".into());
    let mut vdef = ElementDef::new("vertex".into());
    let float = || PropertyType::Scalar(ScalarType::Float);
    let mut names: Vec<String> = vec!["x".into(), "y".into(), "z".into()];
    if cloud.normals.is_some() {
        names.extend(["nx", "ny", "nz"].map(String::from));
    }
    for n in &names {
        vdef.properties.add(PropertyDef::new(n.clone(), float()));
    }
    if cloud.colors.is_some() {
        for n in ["red", "green", "blue"] {
            vdef.properties.add(PropertyDef::new(
                n.into(),
                PropertyType::Scalar(ScalarType::UChar),
            ));
        }
    }
    if cloud.labels.is_some() {
        vdef.properties.add(PropertyDef::new(
            "label".into(),
            PropertyType::Scalar(ScalarType::Int),
        ));
    }
    for (n, _) in &cloud.scalars {
        vdef.properties.add(PropertyDef::new(n.clone(), float()));
    }
    ply.header.elements.add(vdef);
    let mut verts = Vec::with_capacity(cloud.len());
    for i in 0..cloud.len() {
        let mut e = DefaultElement::new();
        let p = cloud.points[i];
        e.insert("x".into(), Property::Float(p.x as f32));
        e.insert("y".into(), Property::Float(p.y as f32));
        e.insert("z".into(), Property::Float(p.z as f32));
        if let Some(ns) = &cloud.normals {
            e.insert("nx".into(), Property::Float(ns[i].x as f32));
            e.insert("ny".into(), Property::Float(ns[i].y as f32));
            e.insert("nz".into(), Property::Float(ns[i].z as f32));
        }
        if let Some(cs) = &cloud.colors {
            e.insert("red".into(), Property::UChar(cs[i][0]));
            e.insert("green".into(), Property::UChar(cs[i][1]));
            e.insert("blue".into(), Property::UChar(cs[i][2]));
        }
        if let Some(ls) = &cloud.labels {
            e.insert("label".into(), Property::Int(ls[i]));
        }
        for (n, v) in &cloud.scalars {
            e.insert(n.clone(), Property::Float(v[i] as f32));
        }
        verts.push(e);
    }
    ply.payload.insert("vertex".into(), verts);
    if !faces.is_empty() {
        let mut fdef = ElementDef::new("face".into());
        fdef.properties.add(PropertyDef::new(
            "vertex_indices".into(),
            PropertyType::List(ScalarType::UChar, ScalarType::UInt),
        ));
        ply.header.elements.add(fdef);
        let fs = faces
            .iter()
            .map(|f| {
                let mut e = DefaultElement::new();
                e.insert("vertex_indices".into(), Property::ListUInt(f.to_vec()));
                e
            })
            .collect();
        ply.payload.insert("face".into(), fs);
    }
    Writer::new()
        .write_ply(&mut WriteAdapter(out), &mut ply)
        .map_err(|e| Error::io("<output>", e))?;
    Ok(())
}

/// `ply-rs` wants a sized writer.
struct WriteAdapter<'a>(&'a mut dyn Write);

impl Write for WriteAdapter<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}
