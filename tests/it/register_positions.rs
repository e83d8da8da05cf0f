//! The registration of seed `002` on head scenes with known truth: the real scalp placed in
//! each patient position (and turned), a violet cross on its template, a table, a head frame,
//! 0.3 mm noise and 1 % outliers; the CT synthesised from the same head.

use crate::common;

use camreg::eval::HeadCase;
use camreg::register::coarse::CoarseMethod;
use camreg::register::pipeline::{register_head, PipelineParams};
use camreg::sim::scene::Placement;

fn case(placement: Placement, seed: u64) -> HeadCase {
    HeadCase::new(placement, seed).unwrap()
}

fn tre_of(c: &HeadCase, ct_from_base: &camreg::geometry::Iso3) -> f64 {
    c.tre(ct_from_base).unwrap().stats.mean_mm
}

/// `002` Table 2 through `camreg eval positions`' function: the mark and the mark-free global
/// search on all eight placements.
#[test]
#[ignore = "full size (all eight placements, ≈ 1 min on 2 cores): tools/long_tests.sh"]
fn every_position_and_turn_registers_within_a_millimetre() {
    positions_register(&Placement::table1());
}

/// The first four placements of Table 2 (supine and prone, each untilted and turned), with the
/// full run's seeds; the lateral positions' mark registrations are in the stability test.
#[test]
fn supine_and_prone_register_within_a_millimetre_untilted_and_turned() {
    positions_register(&Placement::table1()[..4]);
}

fn positions_register(placements: &[Placement]) {
    let (rows, worst) = camreg::eval::positions(
        placements,
        &[CoarseMethod::Mark, CoarseMethod::Global],
        0,
        |r| {
            println!(
                "{:?} {:?}: coarse TRE {:.2} mm, fine {:.3} mm (predicted {:?}), verdict {}, template {:?}, {:.2} s",
                r.placement, r.method, r.coarse_tre_mm, r.fine_tre_mm, r.predicted_tre_mm, r.verdict, r.template, r.time_s
            )
        },
    )
    .unwrap();
    assert_eq!(rows.len(), 2 * placements.len());
    let worst_tre = rows.iter().map(|r| r.fine_tre_mm).fold(0.0, f64::max);
    common::assert_shows_the_worst(
        &camreg::eval::pages::positions_page(&rows, worst.as_ref()).unwrap(),
        worst.as_ref(),
        worst_tre,
        &[],
    );
    for r in &rows {
        let what = format!("{:?} {:?}", r.placement, r.method);
        assert_eq!(r.verdict, "ok", "{what}: {:?}", r.error);
        assert!(r.fine_tre_mm < 1.0, "{what}: fine TRE {}", r.fine_tre_mm);
        // the scenes' errors are independent noise, which the prediction models
        let predicted = r.predicted_tre_mm.unwrap();
        assert!(
            (0.4..2.5).contains(&(predicted / r.fine_tre_mm)),
            "{what}: predicted {predicted} for {}",
            r.fine_tre_mm
        );
        if r.method == CoarseMethod::Mark {
            assert!(
                r.coarse_tre_mm < 4.0,
                "{what}: coarse TRE {}",
                r.coarse_tre_mm
            );
            assert_eq!(
                r.template,
                Some(r.placement.position.template().number),
                "{what}"
            );
        }
    }
}

#[test]
fn a_wrong_position_or_colour_is_never_a_confident_answer() {
    use camreg::register::mark::{MarkColour, MarkParams};
    use camreg::register::template::PatientPosition;
    let c = case(Placement::new(PatientPosition::Supine), 11);
    // the mark is on template 1; told the patient lies prone, the mark cannot match template 2
    let wrong = register_head(
        &c.cloud,
        &c.skin,
        &PipelineParams {
            coarse: CoarseMethod::Mark,
            position: Some(PatientPosition::Prone),
            ..Default::default()
        },
    );
    match wrong {
        Ok(r) => {
            assert_ne!(
                r.verdict,
                "ok",
                "fine TRE {:.2}",
                tre_of(&c, &r.ct_from_base)
            );
            assert!(!r.warnings.is_empty());
        }
        Err(e) => println!("wrong position refused: {e}"),
    }
    // with no position, all templates are tried and the right one wins
    let r = register_head(&c.cloud, &c.skin, &PipelineParams::default()).unwrap();
    assert_eq!((r.verdict.as_str(), r.template), ("ok", Some(1)));
    assert!(tre_of(&c, &r.ct_from_base) < 1.0);
    // a green marker that is not there: the mark method says so, auto falls back to global
    let green = MarkParams {
        colour: MarkColour::parse("green").unwrap(),
        ..Default::default()
    };
    let e = register_head(
        &c.cloud,
        &c.skin,
        &PipelineParams {
            coarse: CoarseMethod::Mark,
            mark: green,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("no drawn mark"), "{e}");
    let r = register_head(
        &c.cloud,
        &c.skin,
        &PipelineParams {
            mark: green,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.method, CoarseMethod::Global);
    assert!(r.warnings[0].contains("no drawn mark"), "{:?}", r.warnings);
    assert!(tre_of(&c, &r.ct_from_base) < 1.0);
}

#[test]
fn whole_cloud_pca_and_bbox_are_scored_and_reported() {
    use camreg::register::template::PatientPosition;
    let c = case(Placement::new(PatientPosition::Supine), 12);
    for method in [CoarseMethod::Pca, CoarseMethod::Bbox] {
        let r = register_head(
            &c.cloud,
            &c.skin,
            &PipelineParams {
                coarse: method,
                ..Default::default()
            },
        )
        .unwrap();
        let fine = tre_of(&c, &r.ct_from_base);
        println!(
            "{method:?}: verdict {}, fine TRE {fine:.2} mm, {} candidates",
            r.verdict,
            r.candidates.len()
        );
        assert_eq!(r.method, method);
        // a partial view has other principal axes than the whole CT head: these methods may
        // miss, but then they must not say ok
        assert!(
            r.verdict != "ok" || fine < 1.0,
            "{method:?}: ok with TRE {fine}"
        );
    }
}

#[test]
fn camreg_register_writes_the_result_and_the_targets() {
    use camreg::io::{write_cloud, write_mesh, WriteOptions};
    use camreg::register::template::PatientPosition;
    let c = case(Placement::new(PatientPosition::LeftLateral), 13);
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions {
        ascii: false,
        force: false,
    };
    write_cloud(&dir.path().join("head.ply"), &c.cloud, opts).unwrap();
    write_mesh(&dir.path().join("skin.ply"), &c.skin, opts).unwrap();
    camreg::io::points::write_csv(
        &dir.path().join("targets_ct.csv"),
        &camreg::io::points::numbered(&c.scene.targets_ct),
        false,
    )
    .unwrap();
    let truth = dir.path().join("truth.json");
    std::fs::write(
        &truth,
        serde_json::json!({ "T_base_ct": c.scene.base_from_ct.to_rows() }).to_string(),
    )
    .unwrap();
    let out = common::camreg(&[
        "-q",
        "register",
        "--cloud",
        common::s(&dir.path().join("head.ply")),
        "--ct",
        common::s(&dir.path().join("skin.ply")),
        "--position",
        "left-lateral",
        "--targets",
        common::s(&dir.path().join("targets_ct.csv")),
        "--truth",
        common::s(&truth),
        "--report",
        common::s(&dir.path().join("report")),
        "--out",
        common::s(&dir.path().join("result.json")),
    ]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    // the report: three views of the surface and the mark on template 4, scored against the truth
    let html = std::fs::read_to_string(dir.path().join("report/index.html")).unwrap();
    assert_eq!(common::embedded_pngs(&html).len(), 4);
    assert!(html.contains("template 4") && html.contains("TRE against the truth"));
    common::assert_view_draws(
        &dir.path().join("report/index.html"),
        &[
            "CT skin",
            "registered cloud",
            "template 4",
            "mark",
            "targets",
        ],
        true,
    );
    let v = common::read_json(&dir.path().join("result.json"));
    assert_eq!(v["coarse_method"], "mark");
    assert_eq!(v["template"], 4);
    assert_eq!(v["verdict"], "ok");
    let rows: [[f64; 4]; 4] = serde_json::from_value(v["T_base_ct"].clone()).unwrap();
    let est = camreg::geometry::Pose::<camreg::geometry::pose::Base, camreg::geometry::pose::Ct>::from_rows(&rows, "T_base_ct").unwrap();
    let e = camreg::metrics::pose_error(est.iso(), c.scene.base_from_ct.iso());
    assert!(e.rotation_deg < 0.05 && e.translation_mm < 0.5, "{e:?}");
    let mapped = camreg::io::points::read_csv(&dir.path().join("targets_base.csv")).unwrap();
    for (m, t) in mapped.iter().zip(&c.scene.targets_ct) {
        assert!((m.position - c.scene.base_from_ct.transform_point(t)).norm() < 0.5);
    }
}

/// Seed `002`'s stability experiment: the mark strip varied at random 100 times per position
/// (each end 25–70 mm from the centre along the long axis, each side 5–30 mm across, turned
/// ±10° about the normal); every registration must converge with a fine TRE under 2 mm.
#[test]
#[ignore = "full size (400 registrations, ≈ 7 min on 2 cores): tools/long_tests.sh"]
fn registration_is_stable_under_100_mark_variations_per_position() {
    stable_under_mark_variations(100);
}

/// The first 5 of the stability experiment's 100 variations per position (the same strips).
#[test]
fn registration_is_stable_under_5_mark_variations_per_position() {
    stable_under_mark_variations(5);
}

fn stable_under_mark_variations(runs: usize) {
    use camreg::register::template::PatientPosition;
    let (rows, worst) = camreg::eval::stability(&PatientPosition::ALL, runs, 0, || {}).unwrap();
    let worst_tre = rows
        .iter()
        .flat_map(|r| &r.samples)
        .map(|s| s.fine_tre_mm)
        .fold(0.0, f64::max);
    common::assert_shows_the_worst(
        &camreg::eval::pages::stability_page(&rows, worst.as_ref()).unwrap(),
        worst.as_ref(),
        worst_tre,
        &[],
    );
    for r in &rows {
        let (qc, qf) = (r.coarse_tre_mm.unwrap(), r.fine_tre_mm.unwrap());
        println!(
            "{:?}: coarse TRE min/q1/median/q3/max {:.2} {:.2} {:.2} {:.2} {:.2} mm; fine {:.3} {:.3} {:.3} {:.3} {:.3} mm",
            r.position, qc.min, qc.q1, qc.median, qc.q3, qc.max, qf.min, qf.q1, qf.median, qf.q3, qf.max
        );
        // every variation converges to an ok verdict, and none is more than 2 mm off
        assert_eq!(
            (r.failed, r.converged, r.ok),
            (0, runs, runs),
            "{:?}: {:?}",
            r.position,
            r.first_error
        );
        assert_eq!(qf.n, runs);
        assert!(qf.max < 2.0, "{:?}: fine TRE max {}", r.position, qf.max);
        // the strips really vary as 002's experiment asks
        let along: Vec<f64> = r.samples.iter().map(|s| s.strip.along_mm[0]).collect();
        let spread = along.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - along.iter().cloned().fold(f64::INFINITY, f64::min);
        // each end's draw spans 45 mm: 100 draws cover 30 of it, 5 draws 12 (expected ranges
        // 44 and 30 mm; 5 draws span less than 12 mm with probability 2 %)
        let least = if runs >= 100 { 30.0 } else { 12.0 };
        assert!(spread > least, "strips barely vary: {spread}");
    }
}

/// `000`'s curvature matching (eq. 21–30) is mark-free like the global search; on these scenes it
/// must find every pose as well.
#[test]
#[ignore = "full size (all eight placements, ≈ 2 min on 2 cores): tools/long_tests.sh"]
fn curvature_matching_registers_every_position_and_turn() {
    curvature_registers(&Placement::table1());
}

/// The curvature matching on the four positions, untilted (the first of each pair in
/// `Placement::table1`, with the same seeds).
#[test]
fn curvature_matching_registers_every_position() {
    let untilted: Vec<Placement> = Placement::table1()
        .into_iter()
        .filter(|p| p.roll_deg == 0.0 && p.yaw_deg == 0.0)
        .collect();
    assert_eq!(untilted.len(), 4);
    curvature_registers(&untilted);
}

fn curvature_registers(placements: &[Placement]) {
    let mut last: Option<HeadCase> = None;
    for pl in placements.iter().copied() {
        // the seed of the placement's place in table 1, as the full run has it
        let k = Placement::table1().iter().position(|p| *p == pl).unwrap();
        let c = match &last {
            Some(l) => HeadCase::with_ct_of(pl, k as u64 + 1, l).unwrap(),
            None => case(pl, k as u64 + 1),
        };
        let t = std::time::Instant::now();
        let r = register_head(
            &c.cloud,
            &c.skin,
            &PipelineParams {
                coarse: CoarseMethod::Curvature,
                position: Some(pl.position),
                ..Default::default()
            },
        )
        .unwrap();
        let (coarse, fine) = (tre_of(&c, &r.coarse), tre_of(&c, &r.ct_from_base));
        println!(
            "{pl:?}: coarse TRE {coarse:.2} mm, fine {fine:.3} mm, verdict {}, {:.2} s; {}",
            r.verdict,
            t.elapsed().as_secs_f64(),
            r.candidates[0].label
        );
        assert_eq!(r.method, CoarseMethod::Curvature);
        assert_eq!(r.verdict, "ok", "{pl:?}: {:?}", r.warnings);
        assert!(coarse < 4.0 && fine < 1.0, "{pl:?}: {coarse} / {fine}");
        last = Some(c);
    }
}
