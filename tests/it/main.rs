//! The integration tests, one binary so the library links once: a module per area, each the
//! file of the same name; `tests/common` holds the helpers they share. The fuzz harness
//! (`tests/fuzz`, which counts every allocation through its own global allocator) and the
//! `realsense` feature's test (`tests/realsense.rs`, against the SDK's shared library) stay
//! binaries of their own.
//!
//! `cargo test --test it MODULE::` runs one area. The long, full-size experiments are
//! `#[ignore]`d with their reason and run by `tools/long_tests.sh` (BENCHMARKS.md).

#[path = "../common/mod.rs"]
mod common;

mod anatomy;
mod calibration;
mod capture_bag;
mod charuco;
mod cli;
mod cli_calibrate;
mod cli_position;
mod ct;
mod dicom;
mod error_budget;
mod eval;
mod formats;
mod guide;
mod hostile;
mod igtl;
mod mvs;
mod real_data;
mod register_positions;
mod rgbd;
mod rgbd_import;
mod rosbag;
mod slicer;
mod sweep;
mod synthetic_head;
mod track;
mod view;
