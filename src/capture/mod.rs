//! The capture folder (DESIGN §3): `manifest.json` plus the images it names. One folder per
//! capture, human-readable and self-describing; matrices are row-major 4×4 under frame-named keys.
//!
//! ```text
//! manifest.json   format, version, camera intrinsics, optional T_flange_cam, frames, provenance
//! rgb/000.png     8-bit RGB (or grey)
//! depth/000.png   16-bit depth, `depth_unit_mm` per count, 0 = no measurement (RGB-D only)
//! ```

pub mod align;
pub mod bag;
pub mod camera_file;
pub mod frames;
pub mod import;
pub mod manifest;
pub mod middlebury;
pub mod plan;
#[cfg(feature = "realsense")]
pub mod realsense;
pub mod robot;
pub mod timing;
pub mod trajectory;

pub use manifest::{Capture, Frame, Manifest, Provenance, FORMAT, FORMAT_VERSION};
