//! The registration of seed `002` on head scenes with known truth: the real scalp placed in
//! each patient position (and turned), a violet cross on its template, a table, a head frame,
//! 0.3 mm noise and 1 % outliers; the CT synthesised from the same head.

mod common;

use camreg::ct::skin::{skin_surface, SkinParams};
use camreg::metrics::tre;
use camreg::register::coarse::CoarseMethod;
use camreg::register::pipeline::{register_head, PipelineParams};
use camreg::sim::ct::synthesize_ct;
use camreg::sim::scene::{capture_points, Placement, PointCaptureParams, Scene, SceneParams};

struct Case {
    scene: Scene,
    cloud: camreg::cloud::PointCloud,
    skin: camreg::mesh::TriangleMesh,
}

fn case(placement: Placement, seed: u64) -> Case {
    let scene = Scene::build(&SceneParams {
        placement,
        ..Default::default()
    })
    .unwrap();
    let cloud = capture_points(
        &scene,
        &PointCaptureParams {
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    let ct = synthesize_ct(&scene.head_ct, [1.0, 1.0, 1.0]).unwrap();
    let skin = skin_surface(&ct, &SkinParams::default()).unwrap();
    Case { scene, cloud, skin }
}

fn tre_of(c: &Case, ct_from_base: &camreg::geometry::Iso3) -> f64 {
    let truth: Vec<_> = c
        .scene
        .targets_ct
        .iter()
        .map(|t| c.scene.base_from_ct.transform_point(t))
        .collect();
    tre(&c.scene.targets_ct, &truth, &ct_from_base.inverse())
        .unwrap()
        .stats
        .mean_mm
}

#[test]
fn every_position_and_turn_registers_within_a_millimetre() {
    for (k, pl) in Placement::table1().into_iter().enumerate() {
        let c = case(pl, k as u64 + 1);
        for method in [CoarseMethod::Mark, CoarseMethod::Global] {
            let t = std::time::Instant::now();
            let r = register_head(
                &c.cloud,
                &c.skin,
                &PipelineParams {
                    coarse: method,
                    position: Some(pl.position),
                    ..Default::default()
                },
            )
            .unwrap();
            let (coarse, fine) = (tre_of(&c, &r.coarse), tre_of(&c, &r.ct_from_base));
            let predicted = r.predicted.as_ref().unwrap().tre_mm;
            println!(
                "{pl:?} {method:?}: coarse TRE {coarse:.2} mm, fine {fine:.3} mm (predicted {predicted:.3}), verdict {}, template {:?}, {:.2} s",
                r.verdict,
                r.template,
                t.elapsed().as_secs_f64(),
            );
            assert_eq!(r.verdict, "ok", "{pl:?} {method:?}: {:?}", r.warnings);
            // the scenes' errors are independent noise, which the prediction models
            assert!(
                (0.4..2.5).contains(&(predicted / fine)),
                "{pl:?} {method:?}: predicted {predicted} for {fine}"
            );
            assert!(fine < 1.0, "{pl:?} {method:?}: fine TRE {fine}");
            if method == CoarseMethod::Mark {
                assert!(
                    coarse < 4.0,
                    "{pl:?}: coarse TRE {coarse}; candidates {:#?}",
                    r.candidates
                        .iter()
                        .map(|h| (
                            h.label.clone(),
                            tre_of(&c, &h.coarse),
                            tre_of(&c, &h.wide.target_from_source)
                        ))
                        .collect::<Vec<_>>()
                );
                assert_eq!(r.template, Some(pl.position.template().number));
            }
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
        "--out",
        common::s(&dir.path().join("result.json")),
    ]);
    assert!(out.status.success(), "{}", common::stderr(&out));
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
fn registration_is_stable_under_100_mark_variations_per_position() {
    use camreg::register::mark::Strip;
    use camreg::register::pipeline::{register_prepared, PreparedCt};
    use camreg::register::template::PatientPosition;
    use rand::{Rng, SeedableRng};
    let p0 = PipelineParams::default();
    for (k, pos) in PatientPosition::ALL.into_iter().enumerate() {
        let c = case(Placement::new(pos), 20 + k as u64);
        let ct = PreparedCt::new(&c.skin, &p0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k as u64);
        let (mut coarse, mut fine) = (Vec::new(), Vec::new());
        for _ in 0..100 {
            let strip = Strip {
                along_mm: [rng.random_range(25.0..70.0), rng.random_range(25.0..70.0)],
                across_mm: [rng.random_range(5.0..30.0), rng.random_range(5.0..30.0)],
                deflection_rad: rng.random_range(-10f64..10.0).to_radians(),
            };
            let r = register_prepared(
                &c.cloud,
                &ct,
                &PipelineParams {
                    coarse: CoarseMethod::Mark,
                    position: Some(pos),
                    strip: Some(strip),
                    ..p0
                },
            )
            .unwrap();
            assert!(
                r.fine.converged && r.verdict == "ok",
                "{pos:?} {strip:?}: {}, TRE {:.3}, candidates {:?}",
                r.verdict,
                tre_of(&c, &r.ct_from_base),
                r.candidates
                    .iter()
                    .map(|c| (
                        c.label.clone(),
                        c.wide.fitness,
                        c.wide.inlier_rmse_mm,
                        c.wide.iterations
                    ))
                    .collect::<Vec<_>>()
            );
            coarse.push(tre_of(&c, &r.coarse));
            fine.push(tre_of(&c, &r.ct_from_base));
        }
        let q = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            [v[0], v[25], v[50], v[75], v[99]]
        };
        let (qc, qf) = (q(&mut coarse), q(&mut fine));
        println!(
            "{pos:?}: coarse TRE min/q1/median/q3/max {:.2?} mm; fine {:.3?} mm",
            qc, qf
        );
        assert!(qf[4] < 2.0, "{pos:?}: fine TRE max {}", qf[4]);
    }
}
