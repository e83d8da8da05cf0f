//! The coarse pose hypotheses the pipeline refines: the drawn mark against each template,
//! both signs of whole-cloud PCA or bounding-box axes, curvature matching, or FPFH + RANSAC.

use super::{Head, PipelineParams};
use crate::cloud::PointCloud;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::register::coarse::{extent, mean_direction, strip_hypothesis, CoarseMethod};
use crate::register::curvature::{curvature_registration, CurvatureCloud, CurvatureParams};
use crate::register::global::{FeatureMatches, GlobalParams};
use crate::register::mark::{extract_mark, Mark};
use crate::register::template::Template;
use crate::register::{icp, CloudTarget, ConvergenceCriteria, IcpParams};
use crate::{Error, Result};

/// A pose hypothesis of some method, before the whole-head refinement.
pub(super) struct Hypothesis {
    pub(super) method: CoarseMethod,
    pub(super) label: String,
    pub(super) template: Option<u8>,
    pub(super) ct_from_base: Iso3,
}

/// Mark → strip → template regions → region ICP (`002`): per template, one hypothesis for each
/// end of the long line taken as the vertex. Unless a strip is given, the strip is cut to the
/// template's shape: from the vertex end along the line as far as the template reaches, as wide
/// as the template, about the long line.
pub(super) fn mark_hypotheses(
    head: &Head,
    ct_cloud: &PointCloud,
    target: &CloudTarget,
    p: &PipelineParams,
) -> Result<(Mark, Vec<Hypothesis>)> {
    let with_ink;
    let coloured = match &head.ink {
        Some(ink) => {
            with_ink = crate::cloud::PointCloud {
                colors: head
                    .fine
                    .colors
                    .as_ref()
                    .zip(ink.colors.as_ref())
                    .map(|(a, b)| [a.as_slice(), b].concat()),
                ..crate::cloud::PointCloud::from_points(
                    [&head.fine.points[..], &ink.points].concat(),
                )
            };
            &with_ink
        }
        None => &head.fine,
    };
    let mark = extract_mark(coloured, &head.inside, &p.mark)?;
    let pts = &head.coarse.points;
    let without = |what: &str| Error::invalid(what.to_string(), "has no normals");
    let normals = head
        .coarse
        .normals
        .as_deref()
        .ok_or_else(|| without("head cloud"))?;
    let templates: Vec<u8> = match (p.template, p.position) {
        (Some(n), _) => vec![n],
        (None, Some(pos)) => vec![pos.template().number],
        (None, None) => vec![1, 2, 3, 4],
    };
    let region_icp = IcpParams {
        max_correspondence_mm: 10.0,
        criteria: ConvergenceCriteria {
            max_iterations: 30,
            ..p.fine.criteria
        },
        ..p.fine
    };
    let (a0, a2) = (mark.axis(0), mark.axis(2));
    let mut out = Vec::new();
    for n in templates {
        let t = Template::number(n)?;
        let region_idx = t.region(&ct_cloud.points, 30)?;
        let region: Vec<Point3> = region_idx.iter().map(|&i| ct_cloud.points[i]).collect();
        let ct_normals = ct_cloud
            .normals
            .as_deref()
            .ok_or_else(|| without("CT skin sample"))?;
        let region_normal = mean_direction(region_idx.iter().map(|&i| ct_normals[i]));
        let tf = crate::register::coarse::principal_frame(&region)?;
        let top = crate::register::coarse::farthest_along(&region, &Vector3::z())?;
        let (lo0, hi0) = extent(&region, &tf.axes[0]);
        let (lo1, hi1) = extent(&region, &tf.axes[1]);
        for (k, sign) in [1.0, -1.0].into_iter().enumerate() {
            let toward = a0 * sign;
            let across = a2.cross(&toward);
            let vertex_end = crate::register::coarse::farthest_along(&mark.ink, &toward)?;
            let idx: Vec<usize> = match &p.strip {
                Some(strip) => mark.region(pts, normals, strip),
                None => {
                    // the long line's position across: the median of the ink (the short line
                    // spreads to both sides of it)
                    let mut off: Vec<f64> = mark
                        .ink
                        .iter()
                        .map(|q| (q - vertex_end).dot(&across))
                        .collect();
                    off.sort_by(f64::total_cmp);
                    let line = off[off.len() / 2];
                    (0..pts.len())
                        .filter(|&i| {
                            let d = pts[i] - vertex_end;
                            let (u, v) = (-d.dot(&toward), d.dot(&across) - line);
                            (-5.0..=hi0 - lo0).contains(&u)
                                && v.abs() <= 0.5 * (hi1 - lo1)
                                && d.dot(&a2).abs() <= hi0 - lo0
                                && normals[i].dot(&a2) > 0.0
                        })
                        .collect()
                }
            };
            if idx.len() < 30 {
                continue;
            }
            let strip: Vec<Point3> = idx.iter().map(|&i| pts[i]).collect();
            // two readings of the surface's normal: the mean over each region, and the
            // normal at the vertex itself (the same anatomical point on both sides)
            let strip_normal = mean_direction(idx.iter().map(|&i| normals[i]));
            let near = |q: &Point3, c: &Point3| (q - c).norm() < 12.0;
            let vertex_normal = mean_direction(
                (0..pts.len())
                    .filter(|&i| near(&pts[i], &vertex_end))
                    .map(|i| normals[i]),
            );
            let top_normal = mean_direction(
                (0..ct_cloud.len())
                    .filter(|&i| near(&ct_cloud.points[i], &top))
                    .map(|i| ct_normals[i]),
            );
            for (reading, ns, nt) in [
                ("mean normals", strip_normal, region_normal),
                ("vertex normals", vertex_normal, top_normal),
            ] {
                let Ok(h) = strip_hypothesis(&strip, &ns, &toward, &vertex_end, &region, &nt)
                else {
                    continue;
                };
                let pose = icp(&strip, target, &h, &region_icp)
                    .map(|r| r.target_from_source)
                    .unwrap_or(h);
                out.push(Hypothesis {
                    method: CoarseMethod::Mark,
                    label: format!(
                        "template {n}, vertex at the {} end of the long line, {reading}",
                        ["first", "other"][k]
                    ),
                    template: Some(n),
                    ct_from_base: pose,
                });
            }
        }
    }
    if out.is_empty() {
        return Err(Error::invalid(
            "mark",
            "the strip around the mark holds fewer than 30 head points",
        ));
    }
    Ok((mark, out))
}

/// The four sign choices of a frame-alignment method as hypotheses.
pub(super) fn sign_choices(method: CoarseMethod, poses: Vec<Iso3>) -> Vec<Hypothesis> {
    poses
        .into_iter()
        .enumerate()
        .map(|(k, h)| Hypothesis {
            method,
            label: format!("axis signs {k}"),
            template: None,
            ct_from_base: h,
        })
        .collect()
}

pub(super) fn global_hypotheses(
    head: &Head,
    ct_cloud: &PointCloud,
    p: &PipelineParams,
) -> Result<Vec<Hypothesis>> {
    let features = FeatureMatches::new(&head.coarse, ct_cloud, &p.global)?;
    Ok((0..p.global_starts.max(1))
        .filter_map(|k| {
            let seed = p.seed.wrapping_add(k as u64);
            let g = features.ransac(&GlobalParams { seed, ..p.global }).ok()?;
            Some(Hypothesis {
                method: CoarseMethod::Global,
                label: format!(
                    "seed {seed}: {} of {} feature matches agree",
                    g.inliers, g.matches
                ),
                template: None,
                ct_from_base: g.target_from_source,
            })
        })
        .collect())
}

/// `000`'s curvature registration from `global_starts` seeds, each start a hypothesis; starts
/// that get stuck are dropped (all stuck is an error naming the last reason).
pub(super) fn curvature_hypotheses(
    head: &Head,
    ct_cloud: &PointCloud,
    p: &PipelineParams,
) -> Result<Vec<Hypothesis>> {
    let v = p.global.voxel_mm;
    let source = CurvatureCloud::new(&head.coarse, v)?;
    let target = CurvatureCloud::new(ct_cloud, v)?;
    let mut last_error = None;
    let hyps: Vec<Hypothesis> = (0..p.global_starts.max(1))
        .filter_map(|k| {
            let seed = p.seed.wrapping_add(k as u64);
            let cp = CurvatureParams {
                voxel_mm: v,
                seed,
                ..CurvatureParams::default()
            };
            match curvature_registration(&source, &target, &cp) {
                Ok(c) => Some(Hypothesis {
                    method: CoarseMethod::Curvature,
                    label: format!(
                        "seed {seed}: {} of {} first matches agree, {} points matched at \
                         {:.2} mm after {} iterations",
                        c.first_inliers,
                        c.first_matches,
                        c.matched,
                        c.mean_distance_mm,
                        c.iterations
                    ),
                    template: None,
                    ct_from_base: c.target_from_source,
                }),
                Err(e) => {
                    tracing::debug!("curvature start {seed}: {e}");
                    last_error = Some(e);
                    None
                }
            }
        })
        .collect();
    match (hyps.is_empty(), last_error) {
        (true, Some(e)) => Err(e),
        _ => Ok(hyps),
    }
}
