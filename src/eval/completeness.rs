//! Seed `002`'s completeness experiment (Fig. 9) for the stereo: one simulated RGB capture of
//! many views on the two arcs (80 in the paper), reconstructed with all of them and with subsets
//! of `n` views drawn a quarter from each side of the head; the completeness of a subset's
//! reconstruction is the share of the all-view reconstruction's head points with one of its
//! points within 2 mm (the paper's definition), and, because the truth is known here, also the
//! share of the head surface any camera sees that it covers, and its accuracy against the true
//! head. Every subset runs the stereo's two-view round as the all-view run chose it
//! ([`TwoView::Auto`] decides once, from all the views), so the runs differ by their views only.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::experiments::{head_points, keep_worst, VisibleHead};
use super::{Exemplar, Quartiles};
use crate::capture::Capture;
use crate::cloud::{KdTree, PointCloud};
use crate::geometry::Point3;
use crate::mesh::Bvh;
use crate::reconstruct::mvs::views::{load_views, View};
use crate::reconstruct::mvs::{reconstruct_views, MvsParams, TwoView};
use crate::sim::rgbd::{arc_groups, simulate_rgbd, RgbdParams};
use crate::{Error, Result};

/// A reconstructed point covers a reference point within this distance (mm), as in `002`.
pub const WITHIN_MM: f64 = 2.0;

/// The experiment's set-up.
#[derive(Debug, Clone)]
pub struct CompletenessParams {
    /// The capture (its `views` is the whole set the subsets are drawn from; its depth is not
    /// used).
    pub capture: RgbdParams,
    pub mvs: MvsParams,
    /// Subset sizes, each between the views a patch needs and the whole set.
    pub counts: Vec<usize>,
    /// Subsets drawn per size (the whole set is reconstructed once).
    pub repeats: usize,
    pub seed: u64,
}

/// One reconstruction.
#[derive(Debug, Clone, Serialize)]
pub struct CompletenessRun {
    /// The views used (indices into the capture's frames).
    pub views: Vec<usize>,
    /// Share of the all-view reconstruction's head points with a point of this one within 2 mm.
    pub of_reference: f64,
    /// Share of the head surface any of the capture's cameras sees with a point within 2 mm.
    pub of_visible: f64,
    /// Mean distance of its head points to the true head (mm).
    pub accuracy_mm: f64,
    pub points_head: usize,
    /// Wall time of the stereo (features to filtering), seconds.
    pub seconds: f64,
}

/// The runs of one subset size and their summaries.
#[derive(Debug, Clone, Serialize)]
pub struct CompletenessRow {
    pub views: usize,
    pub runs: Vec<CompletenessRun>,
    pub of_reference: Option<Quartiles>,
    pub of_visible: Option<Quartiles>,
}

/// The whole experiment: the all-view reconstruction and the rows per subset size.
#[derive(Debug, Clone, Serialize)]
pub struct Completeness {
    pub all: CompletenessRun,
    /// The two-view round's baseline every run used (degrees; none: no round).
    pub two_view_baseline_deg: Option<f64>,
    pub rows: Vec<CompletenessRow>,
}

/// `n` of the `total` arc views, a quarter from each side of the head (the rest spread over
/// the sides with room), drawn at random and sorted.
pub fn draw_views(total: usize, n: usize, rng: &mut ChaCha8Rng) -> Result<Vec<usize>> {
    if n == 0 || n > total {
        return Err(Error::param(
            "views",
            n,
            format!("must be between 1 and {total}"),
        ));
    }
    let groups = arc_groups(total);
    let mut quota: Vec<usize> = (0..4).map(|g| n / 4 + usize::from(g < n % 4)).collect();
    // a side with too few views passes its excess round the others
    let mut excess = 0;
    for (q, g) in quota.iter_mut().zip(&groups) {
        excess += q.saturating_sub(g.len());
        *q = (*q).min(g.len());
    }
    while excess > 0 {
        for (q, g) in quota.iter_mut().zip(&groups) {
            if excess > 0 && *q < g.len() {
                *q += 1;
                excess -= 1;
            }
        }
    }
    let mut out: Vec<usize> = groups
        .iter()
        .zip(&quota)
        .flat_map(|(g, &q)| {
            rand::seq::index::sample(rng, g.len(), q)
                .into_iter()
                .map(|i| g.start + i)
                .collect::<Vec<_>>()
        })
        .collect();
    out.sort_unstable();
    Ok(out)
}

/// What one reconstruction is scored against.
struct Truth {
    visible: VisibleHead,
    head: Bvh,
    scene: Bvh,
}

/// Reconstructs `chosen` of `views`: its head points and their score (against `reference`'s
/// head points; none for the all-view run itself, which scores 1), and the two-view round's
/// baseline.
fn run(
    views: &[View],
    chosen: Vec<usize>,
    p: &MvsParams,
    t: &Truth,
    reference: Option<&[Point3]>,
) -> Result<(CompletenessRun, Vec<Point3>, Option<f64>)> {
    let subset: Vec<View> = chosen.iter().map(|&i| views[i].clone()).collect();
    let start = Instant::now();
    let (cloud, stats) = reconstruct_views(&subset, p)?;
    let seconds = start.elapsed().as_secs_f64();
    let head = head_points(&cloud.points, 1, &t.head, &t.scene);
    let accuracy_mm = if head.is_empty() {
        f64::NAN
    } else {
        head.par_iter()
            .filter_map(|x| t.head.closest(x, 5.0).map(|h| h.distance))
            .sum::<f64>()
            / head.len() as f64
    };
    let of_reference = match reference {
        None => 1.0,
        Some(_) if head.is_empty() => 0.0,
        Some(r) => {
            let tree = KdTree::new(&head)?;
            r.par_iter()
                .filter(|x| tree.nearest_within(x, WITHIN_MM).is_some())
                .count() as f64
                / r.len() as f64
        }
    };
    let of_visible = t
        .visible
        .covered(&PointCloud::from_points(head.clone()), WITHIN_MM)?;
    Ok((
        CompletenessRun {
            views: chosen,
            of_reference,
            of_visible,
            accuracy_mm,
            points_head: head.len(),
            seconds,
        },
        head,
        stats.two_view_baseline_deg,
    ))
}

/// Runs the experiment in `work` (the capture is rendered there); `progress` is called after
/// each reconstruction. Also returns the subset of the lowest completeness, for the page to
/// draw.
pub fn completeness_experiment(
    p: &CompletenessParams,
    work: &Path,
    mut progress: impl FnMut(),
) -> Result<(Completeness, Option<Exemplar>)> {
    let total = p.capture.views;
    crate::limits::check_count(
        "views",
        total,
        p.mvs.min_images.max(4),
        crate::limits::MAX_FRAMES,
    )?;
    crate::limits::check_count("repeats", p.repeats, 1, 1000)?;
    p.mvs.check()?;
    crate::limits::check_count("view counts", p.counts.len(), 1, 1000)?;
    for &n in &p.counts {
        if n < p.mvs.min_images || n > total {
            return Err(Error::param(
                "views",
                n,
                format!(
                    "a subset must hold between the {} views a patch needs and the {total} \
                     captured",
                    p.mvs.min_images
                ),
            ));
        }
    }
    let cp = RgbdParams {
        depth: false,
        ..p.capture
    };
    let dir = work.join("capture");
    let truth = simulate_rgbd(&dir, &cp, false)?;
    let views = load_views(&Capture::open(&dir)?, p.mvs.level)?;
    let t = Truth {
        head: Bvh::new(&truth.head_ct.transformed(truth.base_from_ct.iso()))?,
        scene: Bvh::new(&truth.scene_mesh)?,
        visible: VisibleHead::new(&truth)?,
    };
    let cameras = truth.cameras();
    let (all, reference, baseline) = run(&views, (0..total).collect(), &p.mvs, &t, None)?;
    let mvs = MvsParams {
        two_view: baseline.map_or(TwoView::Off, TwoView::Baseline),
        ..p.mvs
    };
    crate::cloud::check_points(&reference, "all-view reconstruction's head", 100)?;
    progress();
    let (mut rows, mut worst) = (Vec::new(), None);
    for &n in &p.counts {
        let repeats = if n == total { 1 } else { p.repeats };
        let mut runs = Vec::with_capacity(repeats);
        for rep in 0..repeats {
            let mut rng = ChaCha8Rng::seed_from_u64(
                p.seed
                    .wrapping_mul(1_000_003)
                    .wrapping_add((n * 1000 + rep) as u64),
            );
            let chosen = draw_views(total, n, &mut rng)?;
            let (r, head, _) = run(&views, chosen, &mvs, &t, Some(&reference))?;
            keep_worst(&mut worst, 1.0 - r.of_reference, || Exemplar {
                caption: format!(
                    "The subset of the lowest completeness: {n} views (draw {}), {:.1} % of the \
                     all-view head and {:.1} % of the head any view sees within {WITHIN_MM} mm; \
                     its head points where the stereo puts them, by signed distance to the true \
                     head (base frame), and its cameras.",
                    rep + 1,
                    100.0 * r.of_reference,
                    100.0 * r.of_visible
                ),
                cloud: PointCloud::from_points(head),
                skin: truth.head_ct.clone(),
                registration: None,
                targets_ct: truth.targets_ct.clone(),
                base_from_ct: *truth.base_from_ct.iso(),
                cameras: r.views.iter().map(|&i| cameras[i]).collect(),
            });
            runs.push(r);
            progress();
        }
        let q =
            |f: fn(&CompletenessRun) -> f64| Quartiles::of(&runs.iter().map(f).collect::<Vec<_>>());
        rows.push(CompletenessRow {
            views: n,
            of_reference: q(|r| r.of_reference),
            of_visible: q(|r| r.of_visible),
            runs,
        });
    }
    Ok((
        Completeness {
            all,
            two_view_baseline_deg: baseline,
            rows,
        },
        worst.map(|(_, e)| e),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_take_a_quarter_from_each_side_and_are_seeded() {
        let groups = arc_groups(80);
        assert_eq!(groups.iter().map(|g| g.len()).sum::<usize>(), 80);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let v = draw_views(80, 20, &mut rng).unwrap();
        assert_eq!(v.len(), 20);
        assert!(v.windows(2).all(|w| w[0] < w[1]));
        for g in &groups {
            assert_eq!(v.iter().filter(|i| g.contains(*i)).count(), 5);
        }
        let again = draw_views(80, 20, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        assert_eq!(v, again);
        // sides too small for their quarter pass the rest on: 80 of 80 takes every view
        let all = draw_views(80, 80, &mut rng).unwrap();
        assert_eq!(all, (0..80).collect::<Vec<_>>());
        let some = draw_views(30, 29, &mut rng).unwrap();
        assert_eq!(some.len(), 29);
        assert!(draw_views(30, 31, &mut rng).is_err() && draw_views(30, 0, &mut rng).is_err());
    }
}
