//! Reconstruction (DESIGN §5): from a capture folder to a dense coloured cloud in the robot base
//! frame. RGB-D captures are fused here, by leaf averaging ([`rgbd`]) or through a truncated
//! signed distance volume ([`tsdf`]); RGB captures go through multi-view stereo.

pub mod mvs;
pub mod rgbd;
pub mod tsdf;

pub use rgbd::{fuse_rgbd, fuse_rgbd_halves, fuse_rgbd_parts, fuse_rgbd_streamed, FusionParams};
pub use tsdf::{fuse_tsdf, TsdfParams, TsdfStats};
