//! A registration result: the transform and how good it is.

use serde::Serialize;

use super::Target;
use crate::geometry::{Iso3, Point3};

/// Overall judgement of a registration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Converged with enough overlap and a plausible residual.
    Ok,
    /// Hit the iteration limit before the update fell below the tolerances.
    NotConverged,
    /// Too small a share of the source found a partner: the transform may be wrong.
    LowOverlap,
    /// Converged, but the residual is large for the correspondence distance, or the problem is
    /// geometrically degenerate (a plane slides on a plane).
    Suspicious,
}

impl Verdict {
    /// The verdict's name as files write it (`ok`, `not_converged`, `low_overlap`, `suspicious`).
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::NotConverged => "not_converged",
            Verdict::LowOverlap => "low_overlap",
            Verdict::Suspicious => "suspicious",
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Verdict::Ok => "ok",
            Verdict::NotConverged => "not converged",
            Verdict::LowOverlap => "low overlap",
            Verdict::Suspicious => "suspicious",
        })
    }
}

/// Limits behind the verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VerdictThresholds {
    /// Fitness below this is low overlap.
    pub min_fitness: f64,
    /// Inlier RMSE above this share of the correspondence distance is suspicious.
    pub max_rmse_fraction: f64,
}

impl Default for VerdictThresholds {
    fn default() -> Self {
        VerdictThresholds {
            min_fitness: 0.3,
            max_rmse_fraction: 0.5,
        }
    }
}

/// Fitness and inlier RMSE of a source under a transform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fit {
    /// Share of source points whose closest target point lies within the correspondence
    /// distance, in [0, 1]. This is camreg's one definition of fitness.
    pub fitness: f64,
    /// RMS distance (mm) over those points.
    pub inlier_rmse_mm: f64,
    /// Number of those points.
    pub inliers: usize,
}

/// Evaluates [`Fit`] of `source` mapped by `target_from_source` against `target`, counting a
/// partner within `max_correspondence_mm`. Point-to-point distances, whatever the ICP method.
pub fn evaluate(
    source: &[Point3],
    target: &dyn Target,
    target_from_source: &Iso3,
    max_correspondence_mm: f64,
) -> Fit {
    let d: Vec<f64> = super::target::closest_all(
        target,
        source,
        target_from_source,
        max_correspondence_mm,
        None,
    )
    .into_iter()
    .flatten()
    .map(|c| c.distance)
    .collect();
    Fit::of_distances(&d, source.len())
}

impl Fit {
    /// The fit of `sources` points of which those with a partner are at `distances`.
    pub fn of_distances(distances: &[f64], sources: usize) -> Fit {
        let n = distances.len();
        Fit {
            fitness: if sources == 0 {
                0.0
            } else {
                n as f64 / sources as f64
            },
            inlier_rmse_mm: if n == 0 {
                0.0
            } else {
                (distances.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt()
            },
            inliers: n,
        }
    }
}

/// The result of ICP: `T_target_source` and its quality.
#[derive(Debug, Clone, Serialize)]
pub struct Registration {
    /// Maps source points into the target frame: `p_target = T_target_source · p_source`.
    #[serde(
        rename = "T_target_source",
        serialize_with = "crate::io::json::ser_iso"
    )]
    pub target_from_source: Iso3,
    pub fitness: f64,
    pub inlier_rmse_mm: f64,
    /// Source points with a partner at the end.
    pub correspondences: usize,
    pub iterations: usize,
    pub converged: bool,
    /// The normal equations were rank-deficient in some direction (sliding surfaces).
    pub degenerate: bool,
    pub verdict: Verdict,
    pub max_correspondence_mm: f64,
    /// Inlier RMSE per iteration (mm), for plots and diagnosis.
    pub rmse_history_mm: Vec<f64>,
}

impl Registration {
    /// "converged" or "not converged", for reports.
    pub fn convergence(&self) -> &'static str {
        if self.converged {
            "converged"
        } else {
            "not converged"
        }
    }

    /// Judges a result from its numbers.
    pub fn judge(
        fit: &Fit,
        converged: bool,
        degenerate: bool,
        max_corr: f64,
        t: &VerdictThresholds,
    ) -> Verdict {
        if !converged {
            Verdict::NotConverged
        } else if fit.fitness < t.min_fitness {
            Verdict::LowOverlap
        } else if degenerate || fit.inlier_rmse_mm > t.max_rmse_fraction * max_corr {
            Verdict::Suspicious
        } else {
            Verdict::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::PointCloud;
    use crate::register::CloudTarget;

    #[test]
    fn fitness_is_the_share_of_source_points_with_a_partner() {
        let target = CloudTarget::new(&PointCloud::from_points(
            (0..10).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect(),
        ))
        .unwrap();
        // 3 of 4 source points lie 0.5 mm from a target point; one is 50 mm away.
        let src = vec![
            Point3::new(0.0, 0.5, 0.0),
            Point3::new(3.0, 0.5, 0.0),
            Point3::new(6.0, 0.0, 0.5),
            Point3::new(0.0, 50.0, 0.0),
        ];
        let fit = evaluate(&src, &target, &Iso3::identity(), 1.0);
        assert_eq!(fit.inliers, 3);
        assert!((fit.fitness - 0.75).abs() < 1e-12);
        assert!((fit.inlier_rmse_mm - 0.5).abs() < 1e-12);
        let moved = evaluate(&src, &target, &Iso3::translation(0.0, -0.5, 0.0), 1.0);
        assert!((moved.fitness - 0.75).abs() < 1e-12);
        assert_eq!(evaluate(&[], &target, &Iso3::identity(), 1.0).fitness, 0.0);
    }

    #[test]
    fn verdicts() {
        let t = VerdictThresholds::default();
        let good = Fit {
            fitness: 0.9,
            inlier_rmse_mm: 0.3,
            inliers: 9,
        };
        assert_eq!(
            Registration::judge(&good, true, false, 5.0, &t),
            Verdict::Ok
        );
        assert_eq!(
            Registration::judge(&good, false, false, 5.0, &t),
            Verdict::NotConverged
        );
        assert_eq!(
            Registration::judge(
                &Fit {
                    fitness: 0.1,
                    ..good
                },
                true,
                false,
                5.0,
                &t
            ),
            Verdict::LowOverlap
        );
        assert_eq!(
            Registration::judge(
                &Fit {
                    inlier_rmse_mm: 3.0,
                    ..good
                },
                true,
                false,
                5.0,
                &t
            ),
            Verdict::Suspicious
        );
        assert_eq!(
            Registration::judge(&good, true, true, 5.0, &t),
            Verdict::Suspicious
        );
    }
}
