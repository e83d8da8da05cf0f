//! When ICP stops.

use serde::{Deserialize, Serialize};

/// ICP stops when an update moves the source by less than both tolerances (converged), or
/// after `max_iterations` (not converged).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceCriteria {
    pub max_iterations: usize,
    /// Rotation of the last update below which ICP has converged (radians).
    pub rotation_tolerance_rad: f64,
    /// Translation of the last update below which ICP has converged (mm).
    pub translation_tolerance_mm: f64,
}

impl Default for ConvergenceCriteria {
    fn default() -> Self {
        ConvergenceCriteria {
            max_iterations: 50,
            rotation_tolerance_rad: 1e-6,
            translation_tolerance_mm: 1e-4,
        }
    }
}

impl ConvergenceCriteria {
    /// True when an update of this size counts as converged.
    pub fn is_converged(&self, rotation_rad: f64, translation_mm: f64) -> bool {
        rotation_rad < self.rotation_tolerance_rad && translation_mm < self.translation_tolerance_mm
    }
}
