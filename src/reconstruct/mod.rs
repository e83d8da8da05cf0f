//! Reconstruction (DESIGN §5): from a capture folder to a dense coloured cloud in the robot base
//! frame. RGB-D captures are fused here ([`rgbd`]); RGB captures go through multi-view stereo.

pub mod mvs;
pub mod rgbd;

pub use rgbd::{fuse_rgbd, fuse_rgbd_halves, fuse_rgbd_parts, fuse_rgbd_streamed, FusionParams};
