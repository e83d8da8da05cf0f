//! The IMAGE body: a 72-byte header (version 1, components, scalar type, endianness of the
//! pixels, coordinate system, size, the 3×4 index → world matrix whose columns carry the spacing
//! and whose last column is the image centre, the sub-volume) then the pixels, x fastest.

use super::{be_f32, be_u16, body_error, IgtlError};

/// Scalar type codes.
pub const INT8: u8 = 2;
pub const UINT8: u8 = 3;
pub const INT16: u8 = 4;
pub const UINT16: u8 = 5;
pub const INT32: u8 = 6;
pub const UINT32: u8 = 7;
pub const FLOAT32: u8 = 10;
pub const FLOAT64: u8 = 11;
/// Pixel byte orders.
pub const BIG_ENDIAN: u8 = 1;
pub const LITTLE_ENDIAN: u8 = 2;
/// Coordinate systems.
pub const RAS: u8 = 1;
pub const LPS: u8 = 2;

const KIND: &str = "IMAGE";
const HEADER: usize = 72;

/// Bytes per value of a scalar type.
pub fn scalar_bytes(scalar_type: u8) -> Option<usize> {
    match scalar_type {
        INT8 | UINT8 => Some(1),
        INT16 | UINT16 => Some(2),
        INT32 | UINT32 | FLOAT32 => Some(4),
        FLOAT64 => Some(8),
        _ => None,
    }
}

/// An IMAGE body.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub components: u8,
    pub scalar_type: u8,
    pub endian: u8,
    pub coordinates: u8,
    pub size: [u16; 3],
    /// Columns i, j, k (each a direction times its spacing, mm) then the centre of the image,
    /// as sent: `tx ty tz sx sy sz nx ny nz px py pz`.
    pub matrix: [f32; 12],
    pub subvolume_offset: [u16; 3],
    pub subvolume_size: [u16; 3],
    pub data: Vec<u8>,
}

impl Image {
    /// A 2-D frame (`width × height`, `components` values per pixel, little-endian pixels)
    /// seen by a camera with pose `world_from_cam` (mm), its pixels `pixel_mm` apart on a plane
    /// `distance_mm` in front of the camera: where Slicer shows the frame in the scene.
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        width: u16,
        height: u16,
        components: u8,
        scalar_type: u8,
        data: Vec<u8>,
        world_from_cam: &crate::geometry::Iso3,
        pixel_mm: f64,
        distance_mm: f64,
        coordinates: u8,
    ) -> Image {
        let r = world_from_cam.rotation.to_rotation_matrix();
        let (x, y) = (
            r.matrix().column(0) * pixel_mm,
            r.matrix().column(1) * pixel_mm,
        );
        let z = r.matrix().column(2);
        let centre = world_from_cam.translation.vector + z * distance_mm;
        let mut m = [0f32; 12];
        for k in 0..3 {
            m[k] = x[k] as f32;
            m[3 + k] = y[k] as f32;
            m[6 + k] = (z[k] * pixel_mm) as f32;
            m[9 + k] = centre[k] as f32;
        }
        Image {
            components,
            scalar_type,
            endian: LITTLE_ENDIAN,
            coordinates,
            size: [width, height, 1],
            matrix: m,
            subvolume_offset: [0; 3],
            subvolume_size: [width, height, 1],
            data,
        }
    }

    pub(super) fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&1u16.to_be_bytes());
        out.extend_from_slice(&[
            self.components,
            self.scalar_type,
            self.endian,
            self.coordinates,
        ]);
        self.size
            .iter()
            .for_each(|s| out.extend_from_slice(&s.to_be_bytes()));
        self.matrix
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_be_bytes()));
        self.subvolume_offset
            .iter()
            .chain(&self.subvolume_size)
            .for_each(|s| out.extend_from_slice(&s.to_be_bytes()));
        out.extend_from_slice(&self.data);
    }

    /// Decodes an IMAGE body: the pixel bytes must be exactly what the sub-volume, the
    /// components and the scalar type say, and the sub-volume must lie inside the image.
    pub(super) fn decode(c: &[u8]) -> Result<Image, IgtlError> {
        if c.len() < HEADER {
            return Err(body_error(
                KIND,
                format!("{} bytes, the header alone is {HEADER}", c.len()),
            ));
        }
        let version = be_u16(c, 0);
        if version != 1 {
            return Err(body_error(
                KIND,
                format!("header version {version}, camreg reads 1"),
            ));
        }
        let (components, scalar_type, endian, coordinates) = (c[2], c[3], c[4], c[5]);
        let bytes = scalar_bytes(scalar_type)
            .ok_or_else(|| body_error(KIND, format!("unknown scalar type {scalar_type}")))?;
        if !matches!(endian, BIG_ENDIAN | LITTLE_ENDIAN) {
            return Err(body_error(
                KIND,
                format!("unknown pixel byte order {endian}"),
            ));
        }
        let size: [u16; 3] = std::array::from_fn(|i| be_u16(c, 6 + 2 * i));
        let matrix: [f32; 12] = std::array::from_fn(|i| be_f32(c, 12 + 4 * i));
        let subvolume_offset: [u16; 3] = std::array::from_fn(|i| be_u16(c, 60 + 2 * i));
        let subvolume_size: [u16; 3] = std::array::from_fn(|i| be_u16(c, 66 + 2 * i));
        if (0..3)
            .any(|i| subvolume_offset[i] as usize + subvolume_size[i] as usize > size[i] as usize)
        {
            return Err(body_error(
                KIND,
                format!("sub-volume {subvolume_offset:?} + {subvolume_size:?} lies outside the image {size:?}"),
            ));
        }
        let want = subvolume_size
            .iter()
            .map(|&s| s as usize)
            .product::<usize>()
            * components.max(1) as usize
            * bytes;
        if c.len() - HEADER != want {
            return Err(body_error(
                KIND,
                format!("{} pixel bytes, the header says {want}", c.len() - HEADER),
            ));
        }
        Ok(Image {
            components,
            scalar_type,
            endian,
            coordinates,
            size,
            matrix,
            subvolume_offset,
            subvolume_size,
            data: c[HEADER..].to_vec(),
        })
    }
}
