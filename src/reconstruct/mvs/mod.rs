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
//! see go ([`pieces`]). Written here because no Rust crate does MVS; PMVS2 itself is GPL C++.
//!
//! Every parallel step computes proposals from a frozen state and commits them in a fixed order,
//! so the output depends on the inputs and parameters only, not on the thread count.

pub mod features;
pub mod patch;
mod pieces;
pub mod views;

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::cloud::normals::{estimate_normals, plane_fit, Orientation};
use crate::cloud::PointCloud;
use crate::geometry::{Point3, Vector3};
use crate::{Error, Result};
use features::Feature;
use patch::{make_patch, Patch, PhotoParams};
use views::View;

/// Expansion targets handled between two commits.
const EXPANSION_CHUNK: usize = 1024;

/// How much lower each multi-view round's NCC threshold is than the round before it (PMVS2's
/// 0.05): templeSparseRing 12 436 → 13 402 points in the box (BENCHMARKS.md).
const THRESHOLD_STEP: f64 = 0.05;

/// The shape filter: patches whose normal is further than `SHAPE_ANGLE_DEG` from the PCA normal
/// of their `SHAPE_NEIGHBOURS` nearest patches are dropped.
const SHAPE_NEIGHBOURS: usize = 32;
const SHAPE_ANGLE_DEG: f64 = 50.0;

/// The final depth polish: the first step (reference pixels) and how often it is halved.
const POLISH_STEP_PX: f64 = 0.5;
const POLISH_ROUNDS: usize = 2;

/// The surface test of the final patches (`on_surface`): neighbours of the plane, the smallest
/// tolerance (pixels) and the tolerance in spreads of the cloud's residuals.
const SURFACE_NEIGHBOURS: usize = 24;
const SURFACE_TOLERANCE_PX: f64 = 0.5;
const SURFACE_SPREADS: f64 = 3.0;

/// The pose-agreement estimate (`pose_agreement`): patches sampled, the search (pixels of
/// epipolar shift either way) and the fewest pairs that tell.
const AGREEMENT_SAMPLE: usize = 1500;
const AGREEMENT_SEARCH_PX: f64 = 2.0;
const AGREEMENT_MIN_PAIRS: usize = 200;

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
    /// How far pairs of views disagree on the multi-view patches (pixels of epipolar shift, nine
    /// pairs in ten; what [`TwoView::Auto`] measures) and the two-view round's baseline
    /// (degrees; none when the round was left out).
    pub pose_agreement_px: Option<f64>,
    pub two_view_baseline_deg: Option<f64>,
    pub patches: usize,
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

/// Per view, a grid of cells holding the patches projected into them.
struct Cells {
    cell: usize,
    grid: Vec<Vec<Vec<u32>>>,
}

impl Cells {
    fn new(views: &[View], cell: usize) -> Self {
        Cells {
            cell,
            grid: views
                .iter()
                .map(|v| vec![Vec::new(); v.width.div_ceil(cell) * v.height.div_ceil(cell)])
                .collect(),
        }
    }

    fn index(&self, views: &[View], i: usize, x: &Point3) -> Option<usize> {
        let (u, v) = views[i].project(x)?;
        let (cx, cy) = (
            (u / self.cell as f64).round(),
            (v / self.cell as f64).round(),
        );
        let (gw, gh) = (
            views[i].width.div_ceil(self.cell),
            views[i].height.div_ceil(self.cell),
        );
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < gw && (cy as usize) < gh)
            .then(|| cy as usize * gw + cx as usize)
    }

    /// The patch lists of the cells within `half` cells of cell `k` of view `i`, clipped to
    /// the grid.
    fn around<'a>(
        &'a self,
        views: &[View],
        i: usize,
        k: usize,
        half: usize,
    ) -> impl Iterator<Item = &'a Vec<u32>> + 'a {
        let gw = views[i].width.div_ceil(self.cell);
        let gh = self.grid[i].len() / gw;
        let (cx, cy) = (k % gw, k / gw);
        let (xs, ys) = (
            cx.saturating_sub(half)..=(cx + half).min(gw - 1),
            cy.saturating_sub(half)..=(cy + half).min(gh - 1),
        );
        let grid = &self.grid[i];
        ys.flat_map(move |y| xs.clone().map(move |x| &grid[y * gw + x]))
    }

    fn add(&mut self, views: &[View], id: u32, p: &Patch) {
        for &i in &p.views {
            if let Some(k) = self.index(views, i, &p.centre) {
                self.grid[i][k].push(id);
            }
        }
    }

    fn rebuild(&mut self, views: &[View], patches: &[Option<Patch>]) {
        for g in &mut self.grid {
            for c in g.iter_mut() {
                c.clear();
            }
        }
        for (id, p) in patches.iter().enumerate() {
            if let Some(p) = p {
                self.add(views, id as u32, p);
            }
        }
    }
}

/// Whether two patches lie on one smooth surface (PMVS's neighbour test, ρ1 = two cells at the
/// patch's depth in its reference view).
fn neighbours(views: &[View], cell: usize, a: &Patch, b: &Patch) -> bool {
    let r = &views[a.views[0]];
    let rho = 2.0 * cell as f64 * r.depth(&a.centre) / r.fx;
    let d = b.centre - a.centre;
    d.dot(&a.normal).abs() + d.dot(&b.normal).abs() < 2.0 * rho
}

fn photo(p: &MvsParams) -> PhotoParams {
    PhotoParams {
        window: p.window,
        max_discrepancy: 1.0 - p.threshold,
        max_angle: p.max_angle_deg.to_radians(),
    }
}

/// Seeds: for every feature of every view, candidates in other views near its epipolar line,
/// triangulated and tried nearest first; the first that makes a patch is the seed.
fn seeds(views: &[View], feats: &[Vec<Feature>], p: &MvsParams) -> Vec<Patch> {
    let pp = photo(p);
    let jobs: Vec<(usize, usize)> = feats
        .iter()
        .enumerate()
        .flat_map(|(i, f)| (0..f.len()).map(move |k| (i, k)))
        .collect();
    let found: Vec<Option<Patch>> = jobs
        .par_iter()
        .map_init(Vec::new, |scratch, &(i, k)| {
            let vi = &views[i];
            let f = feats[i][k];
            let ray_i = vi.ray(f.u, f.v);
            let mut cands: Vec<(f64, Point3)> = Vec::new();
            for (j, vj) in views.iter().enumerate() {
                if j == i || vi.axis.dot(&vj.axis) < pp.max_angle.cos() {
                    continue;
                }
                // epipolar line of the feature in view j: through the projections of two
                // points on its ray
                let (Some(a), Some(b)) = (
                    vj.project(&(vi.centre + ray_i * 50.0)),
                    vj.project(&(vi.centre + ray_i * 5000.0)),
                ) else {
                    continue;
                };
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let len = (dx * dx + dy * dy).sqrt();
                if len < 1e-9 {
                    continue;
                }
                for g in feats[j].iter().filter(|g| g.kind == f.kind) {
                    let dist = ((g.u - a.0) * dy - (g.v - a.1) * dx).abs() / len;
                    if dist > p.epipolar_px {
                        continue;
                    }
                    // midpoint of the two rays' closest points
                    let ray_j = vj.ray(g.u, g.v);
                    let w0 = vi.centre - vj.centre;
                    let (b1, d1, e1) = (ray_i.dot(&ray_j), ray_i.dot(&w0), ray_j.dot(&w0));
                    let den = 1.0 - b1 * b1;
                    if den < 1e-6 {
                        continue;
                    }
                    let s = (b1 * e1 - d1) / den;
                    let t = (e1 - b1 * d1) / den;
                    if s <= 0.0 || t <= 0.0 {
                        continue;
                    }
                    let x = Point3::from(
                        (vi.centre.coords + ray_i * s + vj.centre.coords + ray_j * t) / 2.0,
                    );
                    cands.push((s, x));
                }
            }
            cands.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (_, x) in cands.into_iter().take(12) {
                let n = (vi.centre - x).normalize();
                if let Some(patch) = make_patch(views, i, x, n, &[], &pp, p.min_images, scratch) {
                    return Some(patch);
                }
            }
            None
        })
        .collect();
    found.into_iter().flatten().collect()
}

/// Whether the two views of a two-view patch see it from directions at least the round's
/// baseline apart, enough for them to fix its depth.
fn wide_baseline(views: &[View], a: &Patch, two_view: TwoView) -> bool {
    let min_deg = match two_view {
        TwoView::Baseline(b) => b,
        _ => 0.0,
    };
    a.views.len() >= 2 && {
        let d0 = (views[a.views[0]].centre - a.centre).normalize();
        let d1 = (views[a.views[1]].centre - a.centre).normalize();
        d0.dot(&d1) <= min_deg.to_radians().cos()
    }
}

/// How well the capture's poses agree, as the images see it: over the pairs (reference, other
/// view) of a sample of the patches three or more views made, the 90th percentile of
/// [`patch::pair_shift`] (pixels). `None` with too few pairs to tell.
fn pose_agreement(views: &[View], patches: &[Option<Patch>], p: &MvsParams) -> Option<f64> {
    let multi: Vec<&Patch> = patches
        .iter()
        .flatten()
        .filter(|a| a.views.len() >= 3)
        .collect();
    let stride = multi.len().div_ceil(AGREEMENT_SAMPLE).max(1);
    let pp = photo(p);
    let mut shifts: Vec<f64> = multi
        .par_iter()
        .step_by(stride)
        .map_init(Vec::new, |scratch, a| {
            a.views[1..]
                .iter()
                .filter_map(|&j| patch::pair_shift(views, a, j, &pp, AGREEMENT_SEARCH_PX, scratch))
                .map(f64::abs)
                .collect::<Vec<f64>>()
        })
        .flatten()
        .collect();
    if shifts.len() < AGREEMENT_MIN_PAIRS {
        return None;
    }
    shifts.sort_by(f64::total_cmp);
    Some(shifts[shifts.len() * 9 / 10])
}

/// Where the ray through the centre of cell `k` of view `i` meets the plane of `src`: the
/// centre of the patch an expansion into that cell starts from.
fn cell_on_plane(views: &[View], cell: usize, src: &Patch, i: usize, k: usize) -> Option<Point3> {
    let v = &views[i];
    let gw = v.width.div_ceil(cell);
    let ray = v.ray(((k % gw) * cell) as f64, ((k / gw) * cell) as f64);
    let den = ray.dot(&src.normal);
    if den.abs() < 1e-6 {
        return None;
    }
    let t = (src.centre - v.centre).dot(&src.normal) / den;
    (t > 0.0).then(|| v.centre + ray * t)
}

/// One pass of expansion targets: each with the centre it starts from, claiming the cells the
/// patch it would make fills in every view of its source; targets in cells an earlier one of the
/// pass claimed are deferred to the next pass (made again by the claimant they would only be
/// dropped at commit), and those whose cell was filled or tried meanwhile are dropped.
#[allow(clippy::type_complexity)]
fn claim(
    views: &[View],
    cells: &Cells,
    patches: &[Option<Patch>],
    tried: &[Vec<bool>],
    pending: Vec<(u32, usize, usize)>,
) -> (Vec<(u32, usize, usize, Point3)>, Vec<(u32, usize, usize)>) {
    let mut claimed = std::collections::HashSet::new();
    let (mut targets, mut deferred) = (Vec::new(), Vec::new());
    for (id, i, k) in pending {
        if !cells.grid[i][k].is_empty() || tried[i][k] {
            continue;
        }
        if claimed.contains(&(i, k)) {
            deferred.push((id, i, k));
            continue;
        }
        let Some(src) = patches[id as usize].as_ref() else {
            continue;
        };
        let Some(c) = cell_on_plane(views, cells.cell, src, i, k) else {
            continue;
        };
        claimed.insert((i, k));
        for &j in &src.views {
            if let Some(kj) = cells.index(views, j, &c) {
                claimed.insert((j, kj));
            }
        }
        targets.push((id, i, k, c));
    }
    (targets, deferred)
}

/// The patch an expansion target makes: from its source `id`, into cell `k` of view `i`,
/// starting at `c` on the source's plane; `None` where the surface there is already covered or
/// no patch holds.
fn propose(
    views: &[View],
    patches: &[Option<Patch>],
    cells: &Cells,
    p: &MvsParams,
    (id, i, nk, c): (u32, usize, usize, Point3),
    scratch: &mut Vec<f32>,
) -> Option<Patch> {
    let pp = photo(p);
    // filled by an earlier chunk of this wave
    if !cells.grid[i][nk].is_empty() {
        return None;
    }
    let src = patches[id as usize].as_ref()?;
    // a surface point already covered in the reference view: nothing to add
    let r = src.views[0];
    if let Some(rk) = cells.index(views, r, &c) {
        let probe = Patch {
            centre: c,
            ..src.clone()
        };
        if cells.grid[r][rk].iter().any(|&o| {
            patches[o as usize]
                .as_ref()
                .is_some_and(|q| neighbours(views, cells.cell, &probe, q))
        }) {
            return None;
        }
    }
    // it must be seen in the view whose cell it fills: a cheap first test
    if i != r {
        let w = patch::reference_window(views, r, &c, &pp, scratch)?;
        let d = patch::discrepancies(views, r, &w, &c, &src.normal, &[i], &pp);
        if d[0] > (pp.max_discrepancy * 1.5).min(1.0) {
            return None;
        }
    }
    make_patch(
        views,
        src.views[0],
        c,
        src.normal,
        &src.views,
        &pp,
        p.min_images,
        scratch,
    )
    // seen in the view it was made for, in the cell it was made for (two views
    // only from far enough apart)
    .filter(|np| {
        np.views.contains(&i)
            && cells.index(views, i, &np.centre) == Some(nk)
            && (np.views.len() > 2 || wide_baseline(views, np, p.two_view))
    })
}

/// Expansion: from each patch of the wave, into the 4-neighbouring cells of its projections
/// that hold no patch; proposals are committed in order while their cell is still empty.
fn expand(
    views: &[View],
    patches: &mut Vec<Option<Patch>>,
    cells: &mut Cells,
    blocked: &[Vec<bool>],
    p: &MvsParams,
) {
    let mut wave: Vec<u32> = (0..patches.len() as u32)
        .filter(|&i| patches[i as usize].is_some())
        .collect();
    let mut tried: Vec<Vec<bool>> = blocked.to_vec();
    while !wave.is_empty() {
        // targets first (cheap, in order, each empty untried cell once), then the patches for
        // them in parallel
        let mut seen = std::collections::HashSet::new();
        let mut pending: Vec<(u32, usize, usize)> = Vec::new();
        for &id in &wave {
            let Some(src) = patches[id as usize].as_ref() else {
                continue;
            };
            for &i in &src.views {
                let Some(k) = cells.index(views, i, &src.centre) else {
                    continue;
                };
                let gw = views[i].width.div_ceil(cells.cell);
                let gh = cells.grid[i].len() / gw;
                let (cx, cy) = (k % gw, k / gw);
                let n4 = [
                    (cx.wrapping_sub(1), cy),
                    (cx + 1, cy),
                    (cx, cy.wrapping_sub(1)),
                    (cx, cy + 1),
                ];
                for (nx, ny) in n4 {
                    if nx >= gw || ny >= gh {
                        continue;
                    }
                    let nk = ny * gw + nx;
                    if cells.grid[i][nk].is_empty() && !tried[i][nk] && seen.insert((i, nk)) {
                        pending.push((id, i, nk));
                    }
                }
            }
        }
        let mut next = Vec::new();
        let (mut n_targets, mut made) = (0usize, 0usize);
        while !pending.is_empty() {
            let (targets, deferred) = claim(views, cells, patches, &tried, pending);
            pending = deferred;
            // in fixed-size chunks, committed in order: later chunks see the cells earlier ones
            // filled (fewer duplicates), and the result does not depend on the thread count
            for chunk in targets.chunks(EXPANSION_CHUNK) {
                let proposals: Vec<(usize, usize, Option<Patch>)> = chunk
                    .par_iter()
                    .map_init(Vec::new, |scratch, &(id, i, nk, c)| {
                        let made = propose(views, patches, cells, p, (id, i, nk, c), scratch);
                        (i, nk, made)
                    })
                    .collect();
                n_targets += proposals.len();
                made += proposals.iter().filter(|p| p.2.is_some()).count();
                for (i, nk, np) in proposals {
                    // a cell is tried once per round, whether or not a patch came of it
                    tried[i][nk] = true;
                    let Some(np) = np else {
                        continue;
                    };
                    if !cells.grid[i][nk].is_empty() {
                        continue;
                    }
                    let id = patches.len() as u32;
                    cells.add(views, id, &np);
                    patches.push(Some(np));
                    next.push(id);
                }
            }
        }
        tracing::debug!(
            "mvs: expansion wave of {}: {} cells tried, {} made a patch, {} new",
            wave.len(),
            n_targets,
            made,
            next.len()
        );
        wave = next;
    }
}

/// The three PMVS filters: weaker than the patches it conflicts with in its cells; seen
/// unoccluded by too few views; too few neighbours around it in its reference view. Besides
/// them, free space (a patch is dropped when a view it faces sees through it) and shape (its
/// normal far from the surface its neighbours in space lie on). Returns the dropped patches.
fn filter(
    views: &[View],
    patches: &mut [Option<Patch>],
    cells: &mut Cells,
    p: &MvsParams,
) -> Vec<Patch> {
    let mut dropped = Vec::new();
    let cell = cells.cell;
    let cos_max = p.max_angle_deg.to_radians().cos();
    // 1 and 2: visibility consistency
    let drop: Vec<bool> = (0..patches.len())
        .into_par_iter()
        .map(|id| {
            let Some(a) = patches[id].as_ref() else {
                return false;
            };
            let mut conflict = 0.0;
            let mut unoccluded = 0;
            for &i in &a.views {
                let Some(k) = cells.index(views, i, &a.centre) else {
                    continue;
                };
                let da = views[i].depth(&a.centre);
                let tol = 2.0 * cell as f64 * da / views[i].fx;
                let mut occluded = false;
                for &o in &cells.grid[i][k] {
                    if o as usize == id {
                        continue;
                    }
                    let Some(b) = patches[o as usize].as_ref() else {
                        continue;
                    };
                    if neighbours(views, cell, a, b) {
                        continue;
                    }
                    conflict += 1.0 - b.score;
                    if views[i].depth(&b.centre) < da - tol {
                        occluded = true;
                    }
                }
                if !occluded {
                    unoccluded += 1;
                }
            }
            // free space: a view that `a` faces but that does not see it, and that sees
            // patches right behind it — `a` would hide them, so it hangs in the air in front of
            // what that view saw (the occluding-contour "fattening" of stereo, where windows
            // across a silhouette match at the visual hull a few mm outside the surface)
            let free_space = views.iter().enumerate().any(|(i, v)| {
                // views that `a` faces (at a view's silhouette, where `a` is grazed, its cell
                // also holds the background beyond the rim)
                let facing = (v.centre - a.centre).normalize().dot(&a.normal) >= cos_max;
                if !facing || a.views.contains(&i) {
                    return false;
                }
                let Some(k) = cells.index(views, i, &a.centre) else {
                    return false;
                };
                let da = v.depth(&a.centre);
                let tol = 2.0 * cell as f64 * da / v.fx;
                da > 0.0
                    && cells.grid[i][k].iter().any(|&o| {
                        patches[o as usize].as_ref().is_some_and(|b| {
                            v.depth(&b.centre) > da + tol && !neighbours(views, cell, a, b)
                        })
                    })
            });
            (a.views.len() as f64) * (1.0 - a.score) < conflict
                || unoccluded < p.min_images
                || free_space
        })
        .collect();
    for (id, d) in drop.into_iter().enumerate() {
        if d {
            dropped.extend(patches[id].take());
        }
    }
    cells.rebuild(views, patches);
    let by_visibility = dropped.len();
    // 3: neighbours in the 3×3 cells around it in its reference view
    let drop: Vec<bool> = (0..patches.len())
        .into_par_iter()
        .map(|id| {
            let Some(a) = patches[id].as_ref() else {
                return false;
            };
            let r = a.views[0];
            let Some(k) = cells.index(views, r, &a.centre) else {
                return true;
            };
            let (mut near, mut all) = (0usize, 0usize);
            for &o in cells.around(views, r, k, 1).flatten() {
                if o as usize == id {
                    continue;
                }
                if let Some(b) = patches[o as usize].as_ref() {
                    all += 1;
                    near += neighbours(views, cell, a, b) as usize;
                }
            }
            all == 0 || (near as f64) < 0.25 * all as f64
        })
        .collect();
    for (id, d) in drop.into_iter().enumerate() {
        if d {
            dropped.extend(patches[id].take());
        }
    }
    let by_neighbours = dropped.len() - by_visibility;
    // 4: shape — a patch must face as the surface its neighbours in space sketch does; the
    // visual-hull fringes stereo grows along silhouettes are sheets edge-on to the cameras
    // whose patches face the cameras, square to the sheet
    let alive: Vec<(usize, Point3, Vector3)> = (0..patches.len())
        .filter_map(|i| patches[i].as_ref().map(|a| (i, a.centre, a.normal)))
        .collect();
    if alive.len() > SHAPE_NEIGHBOURS {
        let centres = PointCloud::from_points(alive.iter().map(|a| a.1).collect());
        if let Ok(shape) = estimate_normals(&centres, SHAPE_NEIGHBOURS + 1, Orientation::None) {
            let cos_shape = SHAPE_ANGLE_DEG.to_radians().cos();
            for (&(i, _, normal), n) in alive.iter().zip(shape) {
                if normal.dot(&n).abs() < cos_shape {
                    dropped.extend(patches[i].take());
                }
            }
        }
    }
    cells.rebuild(views, patches);
    tracing::debug!(
        "mvs: filters dropped {by_visibility} (visibility and free space), {by_neighbours} \
         (neighbours), {} (shape)",
        dropped.len() - by_visibility - by_neighbours
    );
    dropped
}

/// The patches near the plane through their `SURFACE_NEIGHBOURS` nearest patches: within
/// `SURFACE_SPREADS` robust spreads of every patch's distance to its plane (in pixels of its
/// reference view at its depth), and never closer than `SURFACE_TOLERANCE_PX`. What is left of
/// the floaters after the filters sits 1–5 mm off the skin, a patch or a few on their own where
/// the surface around them is well sampled. `tolerance` (pixels) replaces the one measured
/// from the residuals; returns the patches kept and the tolerance used.
fn on_surface(views: &[View], kept: Vec<Patch>, tolerance: Option<f64>) -> (Vec<Patch>, f64) {
    if kept.len() <= SURFACE_NEIGHBOURS {
        return (kept, f64::INFINITY);
    }
    let centres: Vec<Point3> = kept.iter().map(|a| a.centre).collect();
    let Ok(tree) = crate::cloud::kdtree::KdTree::new(&centres) else {
        return (kept, f64::INFINITY);
    };
    let resid: Vec<f64> = centres
        .par_iter()
        .enumerate()
        .map(|(i, x)| {
            let near = tree
                .knn_indices(x, SURFACE_NEIGHBOURS + 1)
                .filter(|&j| j != i)
                .map(|j| &centres[j]);
            let (mean, normal) = plane_fit(near);
            let r = &views[kept[i].views[0]];
            (x - mean).dot(&normal).abs() / (r.depth(x) / r.fx)
        })
        .collect();
    // the spread of a clean cloud's residuals (robust: the median of |r| is 0.674 σ for a
    // normal r); a cloud of fine detail (the temple's fluting) has a wider one than a head's skin
    let mut sorted = resid.clone();
    sorted.sort_by(f64::total_cmp);
    let sigma = sorted[sorted.len() / 2] / 0.674;
    let tau = tolerance.unwrap_or(SURFACE_TOLERANCE_PX.max(SURFACE_SPREADS * sigma));
    tracing::debug!("mvs: surface residuals σ {sigma:.3} px, patches beyond {tau:.3} px dropped");
    (
        kept.into_iter()
            .zip(resid)
            .filter_map(|(a, r)| (r <= tau).then_some(a))
            .collect(),
        tau,
    )
}

/// The patches' centres and normals projected onto the quadrics of their `neighbours` nearest
/// patches ([`crate::cloud::mls`]): the depth noise of single patches averaged out (head mean
/// error 0.11 → 0.09 mm at 482×362; BENCHMARKS.md); 0 leaves the patches as they are.
fn smooth(kept: Vec<Patch>, neighbours: usize) -> Result<Vec<Patch>> {
    if neighbours == 0 {
        return Ok(kept);
    }
    let centres: Vec<Point3> = kept.iter().map(|a| a.centre).collect();
    let normals: Vec<Vector3> = kept.iter().map(|a| a.normal).collect();
    let params = crate::cloud::mls::MlsParams {
        neighbours,
        ..Default::default()
    };
    let fitted = crate::cloud::mls::project(&centres, &normals, &params)?;
    Ok(kept
        .into_iter()
        .zip(fitted)
        .map(|(a, (centre, normal))| Patch {
            centre,
            normal,
            ..a
        })
        .collect())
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
    Ok((to_cloud(views, &kept), st))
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

/// Oriented points of the patches, coloured from their reference views, with a `confidence`
/// (mean NCC over the views that see them).
fn to_cloud(views: &[View], kept: &[Patch]) -> PointCloud {
    let mut cloud = PointCloud::from_points(kept.iter().map(|a| a.centre).collect());
    cloud.normals = Some(kept.iter().map(|a| a.normal).collect::<Vec<Vector3>>());
    cloud.colors = Some(
        kept.iter()
            .map(|a| {
                let v = &views[a.views[0]];
                let (u, w) = v.project(&a.centre).unwrap_or((0.0, 0.0));
                v.colour(u, w)
            })
            .collect(),
    );
    cloud.scalars.push((
        "confidence".into(),
        kept.iter().map(|a| 1.0 - a.score).collect(),
    ));
    cloud.scalars.push((
        REFERENCE_VIEW.into(),
        kept.iter().map(|a| a.views[0] as f64).collect(),
    ));
    cloud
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
    let t = Instant::now();
    let views = views::load_views(capture, p.level)?;
    let load = t.elapsed().as_secs_f64();
    let (cloud, mut st) = reconstruct_views(&views, p)?;
    st.seconds_load = load;
    Ok((cloud, st))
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
