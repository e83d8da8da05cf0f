//! The experiments of seed `002` as functions over simulated scenes whose truth is known:
//! registration per patient position (Table 2), stability under mark variations (the box plots),
//! repeatability / completeness against the number of images (Figs. 8–9, RGB-D; Fig. 9 also for
//! the stereo), and seed `003`'s geometric representation and 3D localisation errors of a
//! reconstruction; and the tracker on moving heads (`tracking`). Each returns rows that `camreg eval` writes as JSON, CSV and an HTML report;
//! the tests assert on the same rows.

pub mod completeness;
pub mod error_budget;
pub mod experiments;
pub mod pages;
pub mod render;
pub mod report;
mod stats;
pub mod tracking;

pub use experiments::{
    images, positions, representation, stability, ErrorLevel, Exemplar, HeadCase, ImagesParams,
    ImagesRow, PositionRow, RepresentationRow, StabilityRow,
};
pub use stats::Quartiles;
