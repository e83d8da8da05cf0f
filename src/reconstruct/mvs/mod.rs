//! Patch-based multi-view stereo for RGB captures (Furukawa & Ponce, "Accurate, dense, and robust
//! multiview stereopsis", PAMI 2010; DESIGN §5): seed patches from Harris/DoG features matched
//! along epipolar lines, expand them into empty neighbouring image cells, filter those that break
//! visibility consistency or stand alone, for a few rounds, each later one accepting views at a
//! lower NCC as PMVS2 does. Beyond PMVS: two filters against the fringes stereo grows at
//! silhouettes (free space: a view sees through the patch; shape: its normal disagrees with its
//! neighbours' surface); cells the filters vacated are not grown into again; a last round lets
//! two views with a wide baseline make the patches no third view sees, where the capture's own
//! pairs of views agree well enough for it ([`TwoView::Auto`]); the finished patches get a
//! sub-pixel depth polish, those off the surface their neighbours lie on are dropped, and the
//! rest are projected onto the quadric of their neighbours (moving least squares), after which
//! the same surface test runs again, and small pieces of surface at the rim of what the views
//! see go ([`pieces`]). Segmentation masks, where the capture has them (PMVS2's optional
//! input), keep features, patches and the views that count for them on the object, and the
//! finished patches outside most of the silhouettes go (the visual hull). Written here because
//! no Rust crate does MVS; PMVS2 itself is GPL C++.
//!
//! Every parallel step computes proposals from a frozen state and commits them in a fixed order,
//! so the output depends on the inputs and parameters only, not on the thread count.
//!
//! The stages: [`features`], `grow` (seeds and expansion), `filter` (the filters after each
//! round, the final surface test and quadric fit), `pieces` (the rim pieces); `cells` is the
//! per-view image grid they share, [`patch`] the photometry, [`views`] the loaded images;
//! [`paint`] casts the pixels of a mark's colour onto the finished surface. This module holds the
//! parameters and runs the rounds.

mod cells;
pub mod features;
mod filter;
mod grow;
pub mod paint;
pub mod patch;
mod pieces;
pub mod views;

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::cloud::PointCloud;
use crate::geometry::Vector3;
use crate::{Error, Result};
use cells::Cells;
use features::Feature;
use filter::{filter, masked, on_surface, smooth};
use grow::{expand, pose_agreement, seeds};
use patch::{Patch, PhotoParams};
use views::View;

/// How much lower each multi-view round's NCC threshold is than the round before it (PMVS2's
/// 0.05): templeSparseRing 12 436 → 13 402 points in the box (BENCHMARKS.md).
const THRESHOLD_STEP: f64 = 0.05;

/// The final depth polish: the first step (reference pixels) and how often it is halved.
const POLISH_STEP_PX: f64 = 0.5;
const POLISH_ROUNDS: usize = 2;

/// [`TwoView::Auto`]: the depth error (footprint pixels) a two-view patch may expect, the
/// smallest baseline (degrees) and the largest, beyond which the round is left out.
const TWO_VIEW_DEPTH_PX: f64 = 1.0;
const TWO_VIEW_MIN_DEG: f64 = 10.0;
const TWO_VIEW_MAX_DEG: f64 = 25.0;

/// The last expansion round, in which two views make the patches no third view sees (the
/// surface near silhouettes and under the brow that only two cameras reach).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum TwoView {
    /// No two-view round.
    Off,
    /// Two views at least this far apart (degrees) make a patch.
    Baseline(f64),
    /// The baseline from the capture itself: two views of the multi-view patches alone find a
    /// depth off by their pair's epipolar disagreement over the sine of their baseline, so the
    /// round runs at the baseline where that stays within a footprint pixel for nine pairs in
    /// ten (at least 10°), and not at all past 25°. Exact poses (a simulation, a calibrated
    /// rig) get it at ≈ 15°; a robot's pose noise of 0.1 mm / 0.02° does not (BENCHMARKS.md).
    Auto,
}

impl std::str::FromStr for TwoView {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(TwoView::Auto),
            "off" | "none" => Ok(TwoView::Off),
            _ => match s.parse::<f64>() {
                Ok(0.0) => Ok(TwoView::Off),
                Ok(b) => Ok(TwoView::Baseline(b)),
                Err(_) => Err(format!(
                    "{s:?}: expected auto, off or a baseline in degrees"
                )),
            },
        }
    }
}

/// The baseline [`TwoView::Auto`] picks for a pose agreement of `shift` pixels, `None` past
/// the largest.
fn auto_baseline(shift: f64) -> Option<f64> {
    let sin = shift / TWO_VIEW_DEPTH_PX;
    (sin < TWO_VIEW_MAX_DEG.to_radians().sin())
        .then(|| sin.asin().to_degrees().max(TWO_VIEW_MIN_DEG))
}

/// Parameters, with PMVS2's names and defaults where it has them.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MvsParams {
    /// Pyramid level (0 full resolution, 1 half, …).
    pub level: u32,
    /// `csize`: cell size in pixels at the level.
    pub cell: usize,
    /// `threshold`: smallest NCC for a view to count as seeing a patch.
    pub threshold: f64,
    /// `wsize`: samples per side of the patch grid.
    pub window: usize,
    /// `minImageNum`: views that must see a patch (reference included).
    pub min_images: usize,
    /// Expansion and filtering rounds.
    pub rounds: usize,
    /// Largest angle between a patch's normal and a view (degrees). 75 covers more of a smooth
    /// head, and more accurately, but grows more of a backdrop (BENCHMARKS.md).
    pub max_angle_deg: f64,
    /// Feature cell (pixels) and features kept per cell and detector.
    pub feature_cell: usize,
    pub features_per_cell: usize,
    /// Epipolar distance accepted in matching (pixels).
    pub epipolar_px: f64,
    /// A last round in which two views seeing a patch from far enough apart make it, where
    /// `min_images` found no third (with robot-pose noise such patches are 1–5 mm off two to
    /// four times as often: [`TwoView::Auto`] measures whether the capture's poses allow it).
    pub two_view: TwoView,
    /// Patches each finished patch's quadric is fitted to (moving least squares, the patch
    /// included); 0 keeps the raw patches.
    pub mls_neighbours: usize,
}

impl Default for MvsParams {
    fn default() -> Self {
        MvsParams {
            level: 1,
            cell: 2,
            threshold: 0.7,
            window: 7,
            min_images: 3,
            rounds: 3,
            max_angle_deg: 60.0,
            feature_cell: 32,
            features_per_cell: 4,
            epipolar_px: 2.0,
            two_view: TwoView::Auto,
            mls_neighbours: 24,
        }
    }
}

impl MvsParams {
    /// The parameters' own limits, checked before any work.
    pub fn check(&self) -> Result<()> {
        if self.window < 3 || self.cell == 0 || !(0.0..1.0).contains(&self.threshold) {
            return Err(Error::invalid(
                "reconstruct",
                "window must be ≥ 3, cell ≥ 1 and threshold in [0, 1)",
            ));
        }
        if !(self.max_angle_deg > 0.0 && self.max_angle_deg < 90.0) {
            return Err(Error::param(
                "max angle",
                self.max_angle_deg,
                "must lie between 0 and 90 degrees",
            ));
        }
        if let TwoView::Baseline(b) = self.two_view {
            if !(b > 0.0 && b < 90.0) {
                return Err(Error::param(
                    "two-view baseline",
                    b,
                    "must lie in (0, 90) degrees (or off, auto)",
                ));
            }
        }
        if self.mls_neighbours != 0 {
            crate::cloud::mls::MlsParams {
                neighbours: self.mls_neighbours,
                ..Default::default()
            }
            .check()?;
        }
        Ok(())
    }
}

/// What each stage did and how long it took.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MvsStats {
    pub views: usize,
    pub features: usize,
    pub seeds: usize,
    /// Patches after each round's expansion and after its filtering.
    pub expanded: Vec<usize>,
    pub filtered: Vec<usize>,
    /// Patches dropped at the end as off the surface their neighbours lie on (before the
    /// quadric fit and after it).
    pub off_surface: usize,
    /// Patches dropped last as small pieces of surface at the rim of what their views see.
    pub rim_pieces: usize,
    /// Views with a segmentation mask, and the finished patches their masks dropped (moved
    /// onto the background by the polish or the quadric fit, or outside most silhouettes).
    pub masked_views: usize,
    pub masked: usize,
    /// How far pairs of views disagree on the multi-view patches (pixels of epipolar shift, nine
    /// pairs in ten; what [`TwoView::Auto`] measures) and the two-view round's baseline
    /// (degrees; none when the round was left out).
    pub pose_agreement_px: Option<f64>,
    pub two_view_baseline_deg: Option<f64>,
    pub patches: usize,
    /// Pixels of a wanted colour painted onto the patches' surface ([`paint`]).
    pub painted: usize,
    pub seconds_load: f64,
    pub seconds_features: f64,
    pub seconds_matching: f64,
    pub seconds_expansion: f64,
    pub seconds_filtering: f64,
    /// Per view: of the final patches it could see (in front, inside, facing), the share that
    /// are photo-consistent in it; a view whose pose is wrong scores far below the others.
    pub view_consistency: Vec<f64>,
    /// Views whose consistency is under half the median: suspect poses or images.
    pub suspect_views: Vec<usize>,
}

impl MvsStats {
    /// The median of `view_consistency` (0 with no views).
    pub fn median_consistency(&self) -> f64 {
        let mut sorted = self.view_consistency.clone();
        sorted.sort_by(f64::total_cmp);
        sorted.get(sorted.len() / 2).copied().unwrap_or(0.0)
    }
}

fn photo(p: &MvsParams) -> PhotoParams {
    PhotoParams {
        window: p.window,
        max_discrepancy: 1.0 - p.threshold,
        max_angle: p.max_angle_deg.to_radians(),
    }
}

/// The parameters of expansion round `round` (from 0): PMVS2's (`updateThreshold`), each
/// multi-view round after the first takes views with an NCC `THRESHOLD_STEP` lower than the one
/// before it, where the surface grown so far vouches for the patch's neighbourhood; the
/// two-view round, with one view less to confirm a patch, keeps the first round's threshold.
fn round_params(p: &MvsParams, two_view: Option<&MvsParams>, round: usize) -> MvsParams {
    match two_view {
        Some(t) => *t,
        None => MvsParams {
            threshold: (p.threshold - THRESHOLD_STEP * round as f64).max(0.0),
            ..*p
        },
    }
}

/// Runs the whole stereo on loaded views. Deterministic for any thread count.
pub fn reconstruct_views(views: &[View], p: &MvsParams) -> Result<(PointCloud, MvsStats)> {
    let (kept, st) = patches(views, p)?;
    Ok((to_cloud(views, &kept, &[]), st))
}

/// The stereo's patches (centre, normal, the views that see them) and what each stage did.
pub fn patches(views: &[View], p: &MvsParams) -> Result<(Vec<Patch>, MvsStats)> {
    if views.len() < p.min_images {
        return Err(Error::invalid(
            "reconstruct",
            format!(
                "{} views, fewer than the {} a patch needs",
                views.len(),
                p.min_images
            ),
        ));
    }
    p.check()?;
    let mut st = MvsStats {
        views: views.len(),
        masked_views: views.iter().filter(|v| v.mask.is_some()).count(),
        ..Default::default()
    };
    let t = Instant::now();
    let feats: Vec<Vec<Feature>> = views
        .par_iter()
        .map(|v| features::detect(v, p.feature_cell, p.features_per_cell))
        .collect();
    st.features = feats.iter().map(Vec::len).sum();
    st.seconds_features = t.elapsed().as_secs_f64();
    tracing::info!(
        "mvs: {} features in {:.2} s",
        st.features,
        st.seconds_features
    );

    let t = Instant::now();
    let mut cells = Cells::new(views, p.cell);
    let mut patches: Vec<Option<Patch>> = Vec::new();
    for s in seeds(views, &feats, p) {
        // one seed per reference cell
        let r = s.views[0];
        if let Some(k) = cells.index(views, r, &s.centre) {
            if cells.grid[r][k].is_empty() {
                let id = patches.len() as u32;
                cells.add(views, id, &s);
                patches.push(Some(s));
            }
        }
    }
    st.seeds = patches.len();
    st.seconds_matching = t.elapsed().as_secs_f64();
    tracing::info!(
        "mvs: {} seed patches in {:.2} s",
        st.seeds,
        st.seconds_matching
    );

    // cells the filters vacated are not expanded into again: the next rounds would grow the
    // same outlier into them from the same neighbours, only to filter it again — or keep it
    let mut blocked: Vec<Vec<bool>> = cells.grid.iter().map(|g| vec![false; g.len()]).collect();
    // a last round lets two views make a patch where they see it from far enough apart: the
    // surface only two cameras see (near silhouettes, under the brow) stays empty otherwise
    let mut two_view = None;
    let last = (p.two_view != TwoView::Off && p.min_images > 2) as usize;
    for round in 0..p.rounds + last {
        if round == p.rounds {
            st.pose_agreement_px = pose_agreement(views, &patches, p);
            let baseline = match p.two_view {
                TwoView::Baseline(b) => Some(b),
                _ => st.pose_agreement_px.and_then(auto_baseline),
            };
            tracing::info!(
                "mvs: pose agreement {:?} px, two-view round at {:?}°",
                st.pose_agreement_px,
                baseline
            );
            st.two_view_baseline_deg = baseline;
            let Some(b) = baseline else {
                break;
            };
            two_view = Some(MvsParams {
                min_images: 2,
                two_view: TwoView::Baseline(b),
                ..*p
            });
        }
        let p = &round_params(p, two_view.as_ref(), round);
        let t = Instant::now();
        expand(views, &mut patches, &mut cells, &blocked, p);
        st.expanded.push(patches.iter().flatten().count());
        st.seconds_expansion += t.elapsed().as_secs_f64();
        let t = Instant::now();
        for a in filter(views, &mut patches, &mut cells, p) {
            for &i in &a.views {
                if let Some(k) = cells.index(views, i, &a.centre) {
                    blocked[i][k] |= cells.grid[i][k].is_empty();
                }
            }
        }
        // compact ids so the next round starts from the survivors only
        patches.retain(Option::is_some);
        cells.rebuild(views, &patches);
        st.filtered.push(patches.len());
        st.seconds_filtering += t.elapsed().as_secs_f64();
        tracing::info!(
            "mvs: round {}: expanded to {}, {} after filtering ({:.2} s expanding, {:.2} s filtering so far)",
            st.filtered.len(),
            st.expanded[st.expanded.len() - 1],
            patches.len(),
            st.seconds_expansion,
            st.seconds_filtering
        );
    }
    // sub-pixel depth, then the patches off the surface their neighbours lie on
    let pp = photo(p);
    let kept: Vec<Patch> = patches
        .into_par_iter()
        .flatten()
        .map_init(Vec::new, |scratch, a| {
            patch::polish_depth(views, &a, &pp, POLISH_STEP_PX, POLISH_ROUNDS, scratch)
        })
        .collect();
    let before = kept.len();
    let (kept, tau) = on_surface(views, kept, None);
    let kept = smooth(kept, p.mls_neighbours)?;
    // the quadric fit brings the skin's patches nearer their neighbours' plane, not a floater
    // whose neighbours are the skin: the same test with the same tolerance again finds most of
    // what the first left (head floaters 0.35 → 0.13 %; BENCHMARKS.md)
    let kept = if p.mls_neighbours > 0 {
        on_surface(views, kept, Some(tau)).0
    } else {
        kept
    };
    st.off_surface = before - kept.len();
    let before = kept.len();
    // the two-view round's patches keep two views (it runs only when min_images > 2)
    let least = if st.two_view_baseline_deg.is_some() {
        2
    } else {
        p.min_images
    };
    let kept = masked(views, kept, least);
    st.masked = before - kept.len();
    let before = kept.len();
    let kept = pieces::drop_rim_pieces(views, kept, p.cell, tau);
    st.rim_pieces = before - kept.len();
    st.patches = kept.len();

    // per-view consistency: seen photo-consistently / could be seen
    st.view_consistency = (0..views.len())
        .map(|i| {
            let (mut could, mut did) = (0usize, 0usize);
            for a in &kept {
                let v = &views[i];
                let facing = (v.centre - a.centre).normalize().dot(&a.normal) >= pp.max_angle.cos();
                let inside = v
                    .project(&a.centre)
                    .is_some_and(|(u, w)| v.inside(u, w, p.window as f64));
                if facing && inside {
                    could += 1;
                    did += a.views.contains(&i) as usize;
                }
            }
            if could == 0 {
                0.0
            } else {
                did as f64 / could as f64
            }
        })
        .collect();
    let median = st.median_consistency();
    st.suspect_views = (0..views.len())
        .filter(|&i| st.view_consistency[i] < 0.5 * median)
        .collect();

    Ok((kept, st))
}

/// Oriented points of the patches, coloured from their reference views, then the painted
/// pixels (each with its patch's normal), with a `confidence` (mean NCC over the views that see
/// the patch), the patch's reference view and whether the point is painted.
fn to_cloud(views: &[View], kept: &[Patch], painted: &[paint::Painted]) -> PointCloud {
    let owner = |k: usize| &kept[painted[k - kept.len()].patch];
    let patch_of = |k: usize| if k < kept.len() { &kept[k] } else { owner(k) };
    let n = kept.len() + painted.len();
    let mut points: Vec<crate::geometry::Point3> = kept.iter().map(|a| a.centre).collect();
    points.extend(painted.iter().map(|q| q.point));
    let mut cloud = PointCloud::from_points(points);
    cloud.normals = Some((0..n).map(|k| patch_of(k).normal).collect::<Vec<Vector3>>());
    cloud.colors = Some(
        kept.iter()
            .map(|a| {
                let v = &views[a.views[0]];
                let (u, w) = v.project(&a.centre).unwrap_or((0.0, 0.0));
                v.colour(u, w)
            })
            .chain(painted.iter().map(|q| q.colour))
            .collect(),
    );
    cloud.scalars.push((
        "confidence".into(),
        (0..n).map(|k| 1.0 - patch_of(k).score).collect(),
    ));
    cloud.scalars.push((
        REFERENCE_VIEW.into(),
        (0..n).map(|k| patch_of(k).views[0] as f64).collect(),
    ));
    cloud.scalars.push((
        PAINTED.into(),
        (0..n).map(|k| (k >= kept.len()) as u8 as f64).collect(),
    ));
    cloud
}

/// The scalar of a reconstructed cloud that is 1 on the painted pixels ([`paint`]): colour for
/// the mark, not surface (the registration leaves them out of its geometry).
pub const PAINTED: &str = "painted";

/// Which points of `cloud` are painted pixels; `None` without the scalar or without one.
pub fn painted_mask(cloud: &PointCloud) -> Option<Vec<bool>> {
    cloud
        .scalar(PAINTED)
        .map(|s| s.iter().map(|&v| v > 0.5).collect::<Vec<bool>>())
        .filter(|m| m.contains(&true))
}

/// `cloud` without its painted pixels (itself when it has none): the surface.
pub fn surface_of(cloud: &PointCloud) -> std::borrow::Cow<'_, PointCloud> {
    match painted_mask(cloud) {
        Some(m) => {
            std::borrow::Cow::Owned(cloud.filter(&m.iter().map(|&x| !x).collect::<Vec<_>>()))
        }
        None => std::borrow::Cow::Borrowed(cloud),
    }
}

/// The scalar of a reconstructed cloud holding each patch's reference view (its frame index).
pub const REFERENCE_VIEW: &str = "reference_view";

/// The patches of `cloud` (from [`reconstruct`]) whose reference view lies in each of `parts`
/// (frame ranges): the early and late views' own surfaces, for the moved-patient test, without
/// a second reconstruction.
pub fn split_by_reference(
    cloud: &PointCloud,
    parts: &[std::ops::Range<usize>],
) -> Result<Vec<PointCloud>> {
    let refs = cloud.scalar(REFERENCE_VIEW).ok_or_else(|| {
        Error::invalid(
            "reconstructed cloud",
            format!("has no `{REFERENCE_VIEW}` scalar: it was not made by camreg's stereo"),
        )
    })?;
    Ok(parts
        .iter()
        .map(|r| {
            let keep: Vec<bool> = refs.iter().map(|&v| r.contains(&(v as usize))).collect();
            cloud.filter(&keep)
        })
        .collect())
}

/// Loads an RGB capture at `p.level` and reconstructs it.
pub fn reconstruct(
    capture: &crate::capture::Capture,
    p: &MvsParams,
) -> Result<(PointCloud, MvsStats)> {
    reconstruct_with_views(capture, p, None).map(|(cloud, _, st)| (cloud, st))
}

/// A colour to paint onto the surface at pixel resolution ([`paint`]): a drawn mark's ink.
pub type Wanted<'a> = &'a (dyn Fn([u8; 3]) -> bool + Sync);

/// [`reconstruct`], with the views each point's patch was matched in (capture frame indices,
/// its reference first), for the error budget's triangulation; the pixels of the `paint`
/// colour, when given, added on the patches' surface ([`paint`]: each with its patch's views).
pub fn reconstruct_with_views(
    capture: &crate::capture::Capture,
    p: &MvsParams,
    paint: Option<Wanted>,
) -> Result<(PointCloud, Vec<Vec<usize>>, MvsStats)> {
    let t = Instant::now();
    let views = views::load_views(capture, p.level)?;
    let load = t.elapsed().as_secs_f64();
    let (kept, mut st) = patches(&views, p)?;
    st.seconds_load = load;
    let painted = match paint {
        Some(wanted) => paint::paint(&views, &kept, p.cell, p.max_angle_deg.to_radians(), wanted),
        None => Vec::new(),
    };
    st.painted = painted.len();
    let cloud = to_cloud(&views, &kept, &painted);
    let painted_views: Vec<Vec<usize>> = painted
        .iter()
        .map(|q| kept[q.patch].views.clone())
        .collect();
    let matched = kept.into_iter().map(|a| a.views).chain(painted_views);
    Ok((cloud, matched.collect(), st))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_view_round_is_parsed_and_its_auto_baseline_follows_the_agreement() {
        assert_eq!("auto".parse::<TwoView>(), Ok(TwoView::Auto));
        assert_eq!("off".parse::<TwoView>(), Ok(TwoView::Off));
        assert_eq!("0".parse::<TwoView>(), Ok(TwoView::Off));
        assert_eq!("12.5".parse::<TwoView>(), Ok(TwoView::Baseline(12.5)));
        assert!("wide".parse::<TwoView>().is_err());
        // a pixel of depth at most: sin θ = shift / 1 px, never under 10°, none past 25°
        let b = auto_baseline(0.26).unwrap();
        assert!((b - 0.26f64.asin().to_degrees()).abs() < 1e-9 && (15.0..15.1).contains(&b));
        assert_eq!(auto_baseline(0.05), Some(10.0));
        assert_eq!(auto_baseline(0.5), None);
        let bad = MvsParams {
            two_view: TwoView::Baseline(95.0),
            ..Default::default()
        };
        assert!(bad.check().is_err());
    }
}
