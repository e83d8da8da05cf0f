//! The report pages of camreg's commands: one registration (with the truth when it is known),
//! the experiments of `002` and the others `camreg eval` runs, and one stereo reconstruction.

mod experiments;
mod registration;
mod stereo;
mod tracking;

pub use experiments::{
    completeness_page, error_budget_page, images_page, positions_page, representation_page,
    stability_page,
};
pub use registration::{registration_page, Context, FULL_CLOUD, VIEW_POINTS};
pub use stereo::stereo_page;
pub use tracking::tracking_page;

/// Side of the report's pictures (pixels).
const PICTURE: u32 = 420;
/// Colour range of the distance pictures (± mm).
const RANGE_MM: f64 = 1.0;

fn f3(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

/// The value a fraction `f` of the way up a sorted, non-empty sample (the order statistic below).
fn at_fraction(sorted: &[f64], f: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * f) as usize]
}
