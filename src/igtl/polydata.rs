//! The POLYDATA body: points (float32), four cell lists (vertices, lines, polygons, triangle
//! strips, each cell its count then its point indices, all big-endian u32) and float32
//! attributes, laid out as the OpenIGTLink library's `igtl_polydata.c` packs them (a 40-byte
//! count header; per attribute a 6-byte header of type, components and count; the names,
//! NUL-terminated and padded to an even length; then the values).

use super::{be_f32, be_u32, body_error, IgtlError};

/// Attribute type codes (the low bits of the type byte); `CELL_DATA` marks cell attributes.
pub const ATTR_SCALAR: u8 = 0;
pub const ATTR_VECTOR: u8 = 1;
pub const ATTR_NORMAL: u8 = 2;
pub const ATTR_TENSOR: u8 = 3;
pub const CELL_DATA: u8 = 0x10;

/// One named float32 attribute, `components` values per point (or cell).
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute {
    /// One of the `ATTR_*` codes, with `CELL_DATA` set for cell data.
    pub kind: u8,
    pub name: String,
    pub components: u8,
    pub values: Vec<f32>,
}

/// A POLYDATA body.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PolyData {
    pub points: Vec<[f32; 3]>,
    pub vertices: Vec<Vec<u32>>,
    pub lines: Vec<Vec<u32>>,
    pub polygons: Vec<Vec<u32>>,
    pub strips: Vec<Vec<u32>>,
    pub attributes: Vec<Attribute>,
}

const KIND: &str = "POLYDATA";

fn components_of(a: &Attribute) -> usize {
    match a.kind & 0x0f {
        ATTR_SCALAR => a.components.max(1) as usize,
        ATTR_TENSOR => 9,
        _ => 3,
    }
}

fn cell_bytes(cells: &[Vec<u32>]) -> usize {
    cells.iter().map(|c| 4 * (c.len() + 1)).sum()
}

impl PolyData {
    /// A cloud (one vertex cell per point) or a triangle mesh (`faces` non-empty), with an
    /// optional named point scalar, rounded to float32 as the protocol carries them.
    pub fn of(
        points: &[crate::geometry::Point3],
        faces: &[[u32; 3]],
        scalar: Option<(&str, &[f64])>,
    ) -> PolyData {
        let n = points.len() as u32;
        PolyData {
            points: points
                .iter()
                .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect(),
            vertices: if faces.is_empty() {
                (0..n).map(|i| vec![i]).collect()
            } else {
                Vec::new()
            },
            lines: Vec::new(),
            polygons: faces.iter().map(|f| f.to_vec()).collect(),
            strips: Vec::new(),
            attributes: scalar
                .map(|(name, v)| Attribute {
                    kind: ATTR_SCALAR,
                    name: name.to_string(),
                    components: 1,
                    values: v.iter().map(|&x| x as f32).collect(),
                })
                .into_iter()
                .collect(),
        }
    }

    pub(super) fn encode(&self, out: &mut Vec<u8>) {
        let cells = [&self.vertices, &self.lines, &self.polygons, &self.strips];
        out.extend_from_slice(&(self.points.len() as u32).to_be_bytes());
        for c in cells {
            out.extend_from_slice(&(c.len() as u32).to_be_bytes());
            out.extend_from_slice(&(cell_bytes(c) as u32).to_be_bytes());
        }
        out.extend_from_slice(&(self.attributes.len() as u32).to_be_bytes());
        for p in &self.points {
            p.iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
        }
        for c in cells {
            for cell in c {
                out.extend_from_slice(&(cell.len() as u32).to_be_bytes());
                cell.iter()
                    .for_each(|i| out.extend_from_slice(&i.to_be_bytes()));
            }
        }
        for a in &self.attributes {
            out.push(a.kind);
            out.push(components_of(a) as u8);
            let n = a.values.len() / components_of(a);
            out.extend_from_slice(&(n as u32).to_be_bytes());
        }
        let mut names = 0;
        for a in &self.attributes {
            out.extend_from_slice(a.name.as_bytes());
            out.push(0);
            names += a.name.len() + 1;
        }
        if names % 2 == 1 {
            out.push(0);
        }
        for a in &self.attributes {
            a.values
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes()));
        }
    }

    /// Decodes a POLYDATA body; every count is checked against the bytes present before
    /// anything is allocated, and every index against the points.
    pub(super) fn decode(c: &[u8]) -> Result<PolyData, IgtlError> {
        let need = |at: usize, n: usize, what: &str| -> Result<(), IgtlError> {
            match at.checked_add(n) {
                Some(end) if end <= c.len() => Ok(()),
                _ => Err(body_error(
                    KIND,
                    format!("{what} needs {n} bytes at {at}, the body has {}", c.len()),
                )),
            }
        };
        need(0, 40, "the header")?;
        let h: Vec<usize> = (0..10).map(|i| be_u32(c, 4 * i) as usize).collect();
        let npoints = h[0];
        let mut at = 40;
        need(at, npoints.saturating_mul(12), "the points")?;
        let points = (0..npoints)
            .map(|i| std::array::from_fn(|k| be_f32(c, at + 12 * i + 4 * k)))
            .collect();
        at += 12 * npoints;
        let names = ["vertices", "lines", "polygons", "triangle strips"];
        let mut lists: Vec<Vec<Vec<u32>>> = Vec::with_capacity(4);
        for (k, what) in names.iter().enumerate() {
            let (count, size) = (h[1 + 2 * k], h[2 + 2 * k]);
            if size % 4 != 0 {
                return Err(body_error(
                    KIND,
                    format!("{what}: {size} bytes is not whole u32s"),
                ));
            }
            need(at, size, what)?;
            let words: Vec<u32> = (0..size / 4).map(|i| be_u32(c, at + 4 * i)).collect();
            let mut cells = Vec::new();
            let mut w = 0;
            while w < words.len() {
                let n = words[w] as usize;
                let cell = words.get(w + 1..w + 1 + n).ok_or_else(|| {
                    body_error(
                        KIND,
                        format!("{what}: cell {} runs past its list", cells.len()),
                    )
                })?;
                if let Some(&bad) = cell.iter().find(|&&i| i as usize >= npoints) {
                    return Err(body_error(
                        KIND,
                        format!("{what}: index {bad} with {npoints} points"),
                    ));
                }
                cells.push(cell.to_vec());
                w += n + 1;
            }
            if cells.len() != count {
                return Err(body_error(
                    KIND,
                    format!(
                        "{what}: header says {count} cells, the list holds {}",
                        cells.len()
                    ),
                ));
            }
            lists.push(cells);
            at += size;
        }
        let nattr = h[9];
        need(at, nattr.saturating_mul(6), "the attribute headers")?;
        let heads: Vec<(u8, u8, usize)> = (0..nattr)
            .map(|i| {
                (
                    c[at + 6 * i],
                    c[at + 6 * i + 1],
                    be_u32(c, at + 6 * i + 2) as usize,
                )
            })
            .collect();
        at += 6 * nattr;
        let mut attr_names = Vec::with_capacity(nattr);
        let start = at;
        for i in 0..nattr {
            let end = c[at..]
                .iter()
                .position(|&b| b == 0)
                .ok_or_else(|| body_error(KIND, format!("attribute name {i} has no terminator")))?;
            attr_names.push(String::from_utf8_lossy(&c[at..at + end]).into_owned());
            at += end + 1;
        }
        if (at - start) % 2 == 1 {
            at += 1;
        }
        let mut attributes = Vec::with_capacity(nattr);
        for ((kind, comps, n), name) in heads.into_iter().zip(attr_names) {
            let mut a = Attribute {
                kind,
                name,
                components: comps,
                values: Vec::new(),
            };
            let values = n.saturating_mul(components_of(&a));
            need(at, values.saturating_mul(4), "an attribute's values")?;
            a.values = (0..values).map(|i| be_f32(c, at + 4 * i)).collect();
            at += 4 * values;
            attributes.push(a);
        }
        let mut lists = lists.into_iter();
        Ok(PolyData {
            points,
            vertices: lists.next().unwrap_or_default(),
            lines: lists.next().unwrap_or_default(),
            polygons: lists.next().unwrap_or_default(),
            strips: lists.next().unwrap_or_default(),
            attributes,
        })
    }
}
