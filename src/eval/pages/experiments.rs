//! The pages of the experiments (`camreg eval`): positions, stability under mark variations,
//! number of images, completeness, representation and the error budget's runs.

use super::f3;
use super::registration::exemplar_view;
use crate::eval::report::{bars_svg, boxplot_svg, lines_svg, Report};
use crate::eval::{Exemplar, ImagesRow, PositionRow, StabilityRow};
use crate::Result;

/// The page of `camreg eval positions`.
pub fn positions_page(rows: &[PositionRow], worst: Option<&Exemplar>) -> Result<Report> {
    let mut rep = Report::new("camreg eval positions (seed 002, Table 2)");
    rep.text(
        "Each placement of Table 1 registered on a simulated head scene (table, head frame, 0.3 mm \
         noise, 1 % outliers), scored against the truth at 13 internal targets.",
    );
    let mut methods: Vec<&str> = rows.iter().map(|r| r.method.name()).collect();
    methods.dedup();
    methods.sort();
    methods.dedup();
    for m in methods {
        let sel: Vec<&PositionRow> = rows.iter().filter(|r| r.method.name() == m).collect();
        let labels: Vec<String> = sel
            .iter()
            .map(|r| {
                format!(
                    "{} {:.0}/{:.0}",
                    r.placement.position.name(),
                    r.placement.roll_deg,
                    r.placement.yaw_deg
                )
            })
            .collect();
        rep.heading(format!("method {m}")).svg(
            format!("coarse and fine TRE per placement, method {m}"),
            bars_svg(
                &labels,
                &[
                    ("coarse", sel.iter().map(|r| r.coarse_tre_mm).collect()),
                    ("fine", sel.iter().map(|r| r.fine_tre_mm).collect()),
                ],
                "mean TRE (mm)",
            )?,
        );
    }
    let table = rows
        .iter()
        .map(|r| {
            vec![
                r.placement.position.name().to_string(),
                format!("{}", r.placement.roll_deg),
                format!("{}", r.placement.yaw_deg),
                r.method.name().to_string(),
                r.error.clone().unwrap_or_else(|| r.verdict.clone()),
                r.template.map_or("-".into(), |t| t.to_string()),
                f3(r.coarse_tre_mm),
                f3(r.fine_tre_mm),
                f3(r.fine_tre_max_mm),
                r.predicted_tre_mm.map_or("-".into(), f3),
                f3(r.sre_mm),
                format!("{:.2}", r.time_s),
                r.margin.map_or("-".into(), |m| {
                    format!(
                        "{:.1}° / {:.1} mm, {:.0} %{}",
                        m.rotation_deg,
                        m.translation_mm,
                        100.0 * m.fraction,
                        if m.only_just_landed() {
                            " (only just landed)"
                        } else {
                            ""
                        }
                    )
                }),
            ]
        })
        .collect();
    rep.heading("All runs").table(
        &[
            "position",
            "roll °",
            "yaw °",
            "method",
            "verdict",
            "template",
            "coarse TRE mm",
            "fine TRE mm",
            "fine max mm",
            "predicted mm",
            "SRE mm",
            "time s",
            "fine stage moved, share of its basin",
        ],
        table,
    );
    rep.text(
        "The last column: how far the whole-head refinement rotated and moved the coarse pose, \
         and the median head point's displacement as a share of the distance the refinement \
         pairs points within (its basin, conservatively); above half, the coarse pose only just \
         landed.",
    );
    exemplar_view(&mut rep, worst)?;
    Ok(rep)
}

/// The page of `camreg eval stability`.
pub fn stability_page(rows: &[StabilityRow], worst: Option<&Exemplar>) -> Result<Report> {
    let mut rep = Report::new("camreg eval stability (seed 002)");
    rep.text(
        "The mark's strip redrawn at random per run (length 25–70 mm and width 5–30 mm either side, \
         ±10° deflection), each registered with the mark method.",
    );
    let with: Vec<&StabilityRow> = rows.iter().filter(|r| r.fine_tre_mm.is_some()).collect();
    let labels: Vec<String> = with.iter().map(|r| r.position.name().to_string()).collect();
    if !with.is_empty() {
        rep.svg(
            "fine TRE per position (box: quartiles, whiskers: min and max)",
            boxplot_svg(
                &labels,
                &with
                    .iter()
                    .filter_map(|r| r.fine_tre_mm)
                    .collect::<Vec<_>>(),
                "fine TRE (mm)",
            )?,
        );
        let coarse: Vec<_> = with.iter().filter_map(|r| r.coarse_tre_mm).collect();
        if coarse.len() == with.len() {
            rep.svg(
                "coarse TRE per position",
                boxplot_svg(&labels, &coarse, "coarse TRE (mm)")?,
            );
        }
    }
    let table = rows
        .iter()
        .map(|r| {
            let q = |x: Option<crate::eval::Quartiles>| {
                x.map_or("-".into(), |q| {
                    format!(
                        "{:.3} / {:.3} / {:.3} / {:.3} / {:.3}",
                        q.min, q.q1, q.median, q.q3, q.max
                    )
                })
            };
            vec![
                r.position.name().to_string(),
                r.runs.to_string(),
                r.converged.to_string(),
                r.ok.to_string(),
                r.failed.to_string(),
                q(r.coarse_tre_mm),
                q(r.fine_tre_mm),
            ]
        })
        .collect();
    rep.table(
        &[
            "position",
            "runs",
            "converged",
            "ok",
            "failed",
            "coarse TRE min/q1/median/q3/max mm",
            "fine TRE min/q1/median/q3/max mm",
        ],
        table,
    );
    // a row per run, as in stability.csv
    let runs = rows
        .iter()
        .flat_map(|r| {
            r.samples.iter().map(|x| {
                vec![
                    r.position.name().to_string(),
                    format!("{:.2}", x.strip.along_mm[0]),
                    format!("{:.2}", x.strip.along_mm[1]),
                    format!("{:.2}", x.strip.across_mm[0]),
                    format!("{:.2}", x.strip.across_mm[1]),
                    format!("{:.3}", x.strip.deflection_rad.to_degrees()),
                    f3(x.coarse_tre_mm),
                    f3(x.fine_tre_mm),
                    if x.verdict_ok { "ok" } else { "not ok" }.to_string(),
                ]
            })
        })
        .collect();
    rep.heading("All runs").table(
        &[
            "position",
            "along − mm",
            "along + mm",
            "across − mm",
            "across + mm",
            "deflection °",
            "coarse TRE mm",
            "fine TRE mm",
            "verdict",
        ],
        runs,
    );
    exemplar_view(&mut rep, worst)?;
    Ok(rep)
}

/// The page of `camreg eval images`.
pub fn images_page(rows: &[ImagesRow], worst: Option<&Exemplar>) -> Result<Report> {
    let mut rep = Report::new("camreg eval images (seed 002, Figs. 8–9)");
    rep.text(
        "Simulated RGB-D captures with fewer or more views, each fused and registered; \
         repeatability is the spread of the registered targets across the captures of a count.",
    );
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let pts = |f: &dyn Fn(&ImagesRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.views as f64, f(r))).collect()
    };
    rep.svg(
        "TRE and repeatability against the number of views",
        lines_svg(
            &[
                ("mean TRE", pts(&|r| mean(&r.tre_mm))),
                ("repeatability", pts(&|r| r.repeatability_mm)),
            ],
            "views",
            "mm",
        )?,
    );
    rep.svg(
        "completeness against the number of views",
        lines_svg(
            &[("completeness", pts(&|r| mean(&r.completeness)))],
            "views",
            "share of the visible head within 2 mm",
        )?,
    );
    let table = rows
        .iter()
        .map(|r| {
            vec![
                r.views.to_string(),
                r.repeats.to_string(),
                f3(mean(&r.tre_mm)),
                r.tre.map_or("-".into(), |q| f3(q.max)),
                f3(r.repeatability_mm),
                f3(mean(&r.completeness)),
                r.verdicts.join(" "),
            ]
        })
        .collect();
    rep.table(
        &[
            "views",
            "captures",
            "TRE mean mm",
            "TRE max mm",
            "repeatability mm",
            "completeness",
            "verdicts",
        ],
        table,
    );
    exemplar_view(&mut rep, worst)?;
    Ok(rep)
}

/// The page of `camreg eval completeness` (seed `002` Fig. 9, for the stereo).
pub fn completeness_page(
    c: &crate::eval::completeness::Completeness,
    p: &crate::eval::completeness::CompletenessParams,
    worst: Option<&Exemplar>,
) -> Result<Report> {
    use crate::eval::completeness::CompletenessRun;
    let mut rep = Report::new("camreg eval completeness (seed 002, Fig. 9, stereo)");
    rep.text(format!(
        "One simulated RGB capture of {} views on the two arcs ({}×{} px, stereo at level {}; \
         robot noise {} mm, hand-eye error {} mm), reconstructed with all of them and with subsets drawn a quarter from each side of the \
         head. Completeness is the share of the all-view reconstruction's head points with a \
         point of the subset's within 2 mm (seed 002's definition; the paper reached about 95 % \
         with 20 of 80 images), and, with the truth known, the share of the head surface any of \
         the {} cameras sees that the subset covers. Accuracy is the mean distance of the \
         subset's head points to the true head. The all-view reconstruction: {} head points, \
         {:.1} % of the visible head, accuracy {:.3} mm, {:.1} s; {}.",
        p.capture.views,
        p.capture.width,
        p.capture.height,
        p.mvs.level,
        p.capture.robot_noise_mm,
        p.capture.hand_eye_error_mm,
        p.capture.views,
        c.all.points_head,
        100.0 * c.all.of_visible,
        c.all.accuracy_mm,
        c.all.seconds,
        c.two_view_baseline_deg.map_or(
            "no two-view round (in any run)".to_string(),
            |b| format!("every run with the two-view round at {b:.1}°")
        )
    ));
    let mean = |runs: &[CompletenessRun], f: fn(&CompletenessRun) -> f64| {
        runs.iter().map(f).sum::<f64>() / runs.len().max(1) as f64
    };
    let pts = |f: fn(&CompletenessRun) -> f64, scale: f64| -> Vec<(f64, f64)> {
        c.rows
            .iter()
            .map(|r| (r.views as f64, scale * mean(&r.runs, f)))
            .collect()
    };
    rep.svg(
        "completeness against the number of views (mean over the subsets)",
        lines_svg(
            &[
                (
                    "of the all-view reconstruction",
                    pts(|r| r.of_reference, 100.0),
                ),
                ("of the head any view sees", pts(|r| r.of_visible, 100.0)),
            ],
            "views",
            "% within 2 mm",
        )?,
    );
    rep.svg(
        "stereo time against the number of views (seed 002 Fig. 11a)",
        lines_svg(&[("seconds", pts(|r| r.seconds, 1.0))], "views", "s")?,
    );
    let pct = |q: Option<crate::eval::Quartiles>, f: fn(&crate::eval::Quartiles) -> f64| {
        q.map_or("-".into(), |q| format!("{:.1}", 100.0 * f(&q)))
    };
    let all = &c.all;
    let reference = vec![
        p.capture.views.to_string(),
        "all views (the reference)".into(),
        "100.0".into(),
        "-".into(),
        "-".into(),
        format!("{:.1}", 100.0 * all.of_visible),
        f3(all.accuracy_mm),
        all.points_head.to_string(),
        format!("{:.2}", all.seconds),
    ];
    let table = std::iter::once(reference)
        .chain(c.rows.iter().map(|r| {
            vec![
                r.views.to_string(),
                r.runs.len().to_string(),
                pct(r.of_reference, |q| q.mean),
                pct(r.of_reference, |q| q.min),
                pct(r.of_reference, |q| q.max),
                pct(r.of_visible, |q| q.mean),
                f3(mean(&r.runs, |r| r.accuracy_mm)),
                format!("{:.0}", mean(&r.runs, |r| r.points_head as f64)),
                format!("{:.2}", mean(&r.runs, |r| r.seconds)),
            ]
        }))
        .collect();
    rep.table(
        &[
            "views",
            "subsets",
            "of all-view % mean",
            "min",
            "max",
            "of visible head % mean",
            "accuracy mm",
            "head points",
            "seconds",
        ],
        table,
    );
    exemplar_view(&mut rep, worst)?;
    Ok(rep)
}

/// The page of `camreg eval representation` (seed `003`'s two criteria).
pub fn representation_page(
    rows: &[crate::eval::RepresentationRow],
    worst: Option<&Exemplar>,
) -> Result<Report> {
    let mut rep = Report::new("camreg eval representation (seed 003)");
    rep.text(
        "One RGB-D capture per calibration error level, fused in the base frame. Geometric \
         representation error: distances of the reconstructed head points to the true head after \
         ICP has aligned them (shape only). 3D localisation error: the same distances where the \
         reconstruction lies in the base frame (shape and placement). Calibration errors move the \
         reconstruction; they barely change its shape.",
    );
    let labels: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "{:.2} mm / {:.2}°",
                r.hand_eye_error_mm, r.hand_eye_error_deg
            )
        })
        .collect();
    rep.svg(
        "RMSE per hand-eye error level",
        bars_svg(
            &labels,
            &[
                (
                    "representation",
                    rows.iter().map(|r| r.representation.rms_mm).collect(),
                ),
                (
                    "localisation",
                    rows.iter().map(|r| r.localisation.rms_mm).collect(),
                ),
            ],
            "RMSE (mm)",
        )?,
    );
    let table = rows
        .iter()
        .map(|r| {
            vec![
                format!("{:.2} / {:.3}", r.hand_eye_error_mm, r.hand_eye_error_deg),
                format!("{:.2} / {:.3}", r.robot_noise_mm, r.robot_noise_deg),
                r.points.to_string(),
                f3(r.representation.rms_mm),
                f3(r.representation.mean_mm),
                f3(r.representation.sd_mm),
                f3(r.localisation.rms_mm),
                f3(r.localisation.mean_mm),
                f3(r.localisation.sd_mm),
            ]
        })
        .collect();
    rep.table(
        &[
            "hand-eye error mm / °",
            "robot noise mm / °",
            "points",
            "repr. RMSE",
            "repr. mean",
            "repr. sd",
            "loc. RMSE",
            "loc. mean",
            "loc. sd",
        ],
        table,
    );
    exemplar_view(&mut rep, worst)?;
    Ok(rep)
}

/// The page of `camreg eval error-budget`: predicted against true error per target, the
/// figures the prediction is judged by, and every run.
pub fn error_budget_page(
    runs: &[crate::eval::error_budget::BudgetRun],
    summaries: &[crate::eval::error_budget::BudgetSummary],
    worst: &crate::eval::error_budget::Worst,
) -> Result<Report> {
    use crate::eval::error_budget::CapturePath;
    use crate::eval::report::scatter_svg;
    let mut rep = Report::new("camreg eval error-budget: predicted against true target error");
    rep.text(
        "Each run calibrates the hand-eye from simulated board stations (robot and corner noise \
         varied), captures the head with the true mount and camera while the manifest holds the \
         calibrated mount and intrinsics off by a drawn error (with their covariances), \
         registers as camreg register --capture does, and scores the predicted error and its \
         95 % bound against the truth at every target. Each capture path is judged apart.",
    );
    for s in summaries {
        let runs: Vec<_> = runs.iter().filter(|r| r.path == s.path).collect();
        rep.heading(match s.path {
            CapturePath::Rgbd => "RGB-D captures (depth fusion)",
            CapturePath::Rgb => "RGB captures (multi-view stereo)",
        });
        rep.verdict(s.line());
        let per_target: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| !r.flagged())
            .flat_map(|r| r.targets.iter().map(|t| (t.predicted_mm, t.true_mm)))
            .collect();
        rep.svg(
            "per target: true error against predicted (mm, log–log; the line is equality)",
            scatter_svg(&per_target, "predicted mm", "true mm")?,
        );
        let per_run: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| r.error.is_none() && !r.flagged())
            .map(|r| (r.predicted_rms_mm, r.true_rms_mm))
            .collect();
        rep.svg(
            "per run: true RMS TRE against predicted (mm)",
            scatter_svg(&per_run, "predicted RMS mm", "true RMS mm")?,
        );
        let table = runs
            .iter()
            .map(|r| {
                vec![
                    r.run.to_string(),
                    r.position.clone(),
                    r.views.to_string(),
                    format!(
                        "{} / {:.2} px / {:.2} mm",
                        r.stations, r.pixel_sd, r.calib_robot_mm
                    ),
                    format!(
                        "{:.2} mm / {:.3}°",
                        r.hand_eye_error_mm, r.hand_eye_error_deg
                    ),
                    format!(
                        "{:.3} % / {:.2} px",
                        100.0 * r.focal_error_rel,
                        r.principal_point_error_px
                    ),
                    format!("{:.2} mm", r.capture_robot_mm),
                    f3(r.predicted_rms_mm),
                    f3(r.true_rms_mm),
                    r.error.clone().unwrap_or_else(|| r.verdict.clone()),
                ]
            })
            .collect();
        rep.table(
            &[
                "run",
                "position",
                "views",
                "calibration: stations / corner sd / robot sd",
                "hand-eye error",
                "focal / principal point error",
                "capture robot sd",
                "predicted RMS mm",
                "true RMS mm",
                "verdict",
            ],
            table,
        );
        exemplar_view(&mut rep, worst.iter().find(|w| w.0 == s.path).map(|w| &w.1))?;
    }
    Ok(rep)
}
