//! The experiments of seed `002` as functions over simulated scenes whose truth is known:
//! registration per patient position (Table 2), stability under mark variations (the box plots),
//! and repeatability / completeness against the number of images (Figs. 8–9). Each returns rows
//! that `camreg eval` writes as JSON and CSV; the tests assert on the same rows.

pub mod experiments;
pub mod report;
mod stats;

pub use experiments::{
    images, positions, stability, HeadCase, ImagesParams, ImagesRow, PositionRow, StabilityRow,
};
pub use stats::Quartiles;
