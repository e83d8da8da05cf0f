//! Robust kernels: weights for iteratively reweighted least squares, so a few large
//! residuals (clutter, outliers) cannot pull the fit.

use serde::{Deserialize, Serialize};

/// A robust kernel over a residual in mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum RobustKernel {
    /// Plain least squares.
    None,
    /// Quadratic within `k_mm`, linear beyond.
    Huber { k_mm: f64 },
    /// Tukey's biweight: residuals beyond `c_mm` get zero weight.
    Tukey { c_mm: f64 },
}

/// A kernel by the name the CLI and the Python module take (`none`, `huber`, `tukey`); its
/// scale comes apart, in mm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelName {
    None,
    Huber,
    Tukey,
}

impl crate::choice::Choice for KernelName {
    const CHOICES: &'static [(Self, &'static str, &'static str)] = &[
        (KernelName::None, "none", "Plain least squares"),
        (KernelName::Huber, "huber", "Huber: linear beyond the scale"),
        (
            KernelName::Tukey,
            "tukey",
            "Tukey's biweight: no weight beyond the scale",
        ),
    ];
}

impl KernelName {
    /// The kernel with its scale (Huber's k, Tukey's c; unused for none).
    pub fn with_scale(self, scale_mm: f64) -> RobustKernel {
        match self {
            KernelName::None => RobustKernel::None,
            KernelName::Huber => RobustKernel::Huber { k_mm: scale_mm },
            KernelName::Tukey => RobustKernel::Tukey { c_mm: scale_mm },
        }
    }
}

impl RobustKernel {
    /// IRLS weight of residual `r` (mm).
    pub fn weight(&self, r: f64) -> f64 {
        let a = r.abs();
        match *self {
            RobustKernel::None => 1.0,
            RobustKernel::Huber { k_mm } => {
                if a <= k_mm {
                    1.0
                } else {
                    k_mm / a
                }
            }
            RobustKernel::Tukey { c_mm } => {
                if a >= c_mm {
                    0.0
                } else {
                    let u = 1.0 - (a / c_mm).powi(2);
                    u * u
                }
            }
        }
    }

    /// Checks the kernel's scale is a positive length.
    pub fn validate(&self) -> crate::Result<()> {
        let s = match *self {
            RobustKernel::None => return Ok(()),
            RobustKernel::Huber { k_mm } => k_mm,
            RobustKernel::Tukey { c_mm } => c_mm,
        };
        if s.is_finite() && s > 0.0 {
            Ok(())
        } else {
            Err(crate::Error::param(
                "kernel scale",
                s,
                "must be a positive length",
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights() {
        assert_eq!(RobustKernel::None.weight(100.0), 1.0);
        let h = RobustKernel::Huber { k_mm: 1.0 };
        assert_eq!(h.weight(0.5), 1.0);
        assert_eq!(h.weight(-4.0), 0.25);
        let t = RobustKernel::Tukey { c_mm: 2.0 };
        assert_eq!(t.weight(2.5), 0.0);
        assert!((t.weight(1.0) - 0.5625).abs() < 1e-12);
        assert!(RobustKernel::Tukey { c_mm: 0.0 }.validate().is_err());
    }
}
