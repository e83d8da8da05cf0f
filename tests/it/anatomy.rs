//! Wrong anatomy never passes as `ok` (issue 16): a mirrored CT, another patient's head, a
//! deformed head and a patient who moved during the capture get named non-ok verdicts, while
//! the right pairing still registers `ok` within 1 mm.

use crate::common;
use common::{camreg, read_json, s, stderr};

use camreg::geometry::Point3;
use camreg::io::{read_mesh, write_mesh, Unit, WriteOptions};
use camreg::mesh::TriangleMesh;

fn simulate(dir: &std::path::Path, extra: &[&str]) {
    common::simulate_rgbd(dir, "4", extra);
}

/// Registers the capture in `dir` against `ct`; exit code and result.
fn register(dir: &std::path::Path, ct: &std::path::Path, name: &str) -> (i32, serde_json::Value) {
    let out = dir.join(format!("{name}.json"));
    let targets = dir.join("targets_ct.csv");
    let o = camreg(&[
        "register",
        "--capture",
        s(dir),
        "--ct",
        s(ct),
        "--targets",
        s(&targets),
        "--out",
        s(&out),
        "--force",
        "-q",
    ]);
    let code = o.status.code().unwrap();
    assert!(code == 0 || code == 1, "{}", stderr(&o));
    let r = read_json(&out);
    eprintln!(
        "{name}: verdict {} anatomy {}",
        r["verdict"],
        serde_json::to_string(&r["anatomy"]).unwrap()
    );
    (code, r)
}

/// RMS TRE of a result against the simulation's truth.
fn tre(dir: &std::path::Path, r: &serde_json::Value) -> f64 {
    let est = camreg::io::json::iso_from_value(&r["T_base_ct"], "result").unwrap();
    let truth = camreg::io::json::read_transform(&dir.join("truth.json"), "T_base_ct").unwrap();
    let ts = camreg::io::points::read_csv(&dir.join("targets_ct.csv")).unwrap();
    let e2: f64 = ts
        .iter()
        .map(|p| (est * p.position - truth * p.position).norm_squared())
        .sum();
    (e2 / ts.len() as f64).sqrt()
}

fn write(mesh: &TriangleMesh, path: &std::path::Path) {
    write_mesh(
        path,
        mesh,
        WriteOptions {
            ascii: false,
            force: true,
        },
    )
    .unwrap();
}

/// The skin reflected left to right about x = x0 (LPS), winding kept outward.
fn mirrored(m: &TriangleMesh) -> TriangleMesh {
    let x0 = m.vertices.iter().map(|p| p.x).sum::<f64>() / m.vertices.len() as f64;
    TriangleMesh {
        vertices: m
            .vertices
            .iter()
            .map(|p| Point3::new(2.0 * x0 - p.x, p.y, p.z))
            .collect(),
        faces: m.faces.iter().map(|f| [f[0], f[2], f[1]]).collect(),
        vertex_normals: None,
    }
}

/// Another head: the skin stretched per axis about its centroid and dented by a smooth bump,
/// as a different patient's differs.
fn other_head(m: &TriangleMesh, scale: [f64; 3], bump_mm: f64) -> TriangleMesh {
    let n = m.vertices.len() as f64;
    let c = m
        .vertices
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
        / n;
    TriangleMesh {
        vertices: m
            .vertices
            .iter()
            .map(|p| {
                let d = p.coords - c;
                let q = nalgebra::Vector3::new(d.x * scale[0], d.y * scale[1], d.z * scale[2]);
                // a bump on the upper left forehead
                let centre = nalgebra::Vector3::new(40.0, -70.0, 40.0);
                let w = (-(q - centre).norm_squared() / (2.0 * 35.0f64.powi(2))).exp();
                Point3::from(c + q + q.normalize() * bump_mm * w)
            })
            .collect(),
        faces: m.faces.clone(),
        vertex_normals: None,
    }
}

#[test]
fn mirrored_and_other_heads_are_named_and_the_right_one_passes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("sim");
    simulate(&d, &[]);
    let skin = read_mesh(&d.join("ct_skin.ply"), Unit::Mm).unwrap();
    let (code, r) = register(&d, &d.join("ct_skin.ply"), "right");
    let e = tre(&d, &r);
    // the early and late views agree
    let m = &r["anatomy"]["moved"];
    assert_eq!(m["moved"], false, "{m}");
    assert!(
        m["disagreement_mm"].as_f64().unwrap() < 0.6 * m["allowed_mm"].as_f64().unwrap(),
        "{m}"
    );
    eprintln!("right TRE {e:.3}");
    let m = d.join("mirrored.ply");
    write(&mirrored(&skin), &m);
    let (code_m, rm) = register(&d, &m, "mirrored");
    let o = d.join("other.ply");
    write(&other_head(&skin, [1.04, 0.96, 1.02], 3.0), &o);
    let (code_o, ro) = register(&d, &o, "other");
    let o2 = d.join("other2.ply");
    write(&other_head(&skin, [1.0, 1.0, 1.0], 3.0), &o2);
    let (code_o2, ro2) = register(&d, &o2, "bump");
    let o3 = d.join("other3.ply");
    write(&other_head(&skin, [1.03, 0.97, 1.0], 0.0), &o3);
    let (code_o3, ro3) = register(&d, &o3, "scaled");
    eprintln!(
        "{code} {code_m} {code_o} {code_o2} {code_o3} {} {} {} {}",
        rm["verdict"], ro["verdict"], ro2["verdict"], ro3["verdict"]
    );
    assert_eq!((code, r["verdict"].as_str()), (0, Some("ok")));
    assert!(e < 1.0, "{e}");
    assert_eq!((code_m, rm["verdict"].as_str()), (1, Some("mirrored")));
    assert_eq!(
        (code_o, ro["verdict"].as_str()),
        (1, Some("anatomy_mismatch"))
    );
}

#[test]
fn a_patient_who_moved_during_the_capture_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("sim");
    simulate(
        &d,
        &[
            "--moves-at-view",
            "12",
            "--motion-mm",
            "1.5,-1,0",
            "--motion-deg",
            "0,0,1",
        ],
    );
    let (code, r) = register(&d, &d.join("ct_skin.ply"), "moved");
    let m = &r["anatomy"]["moved"];
    assert_eq!((code, r["verdict"].as_str()), (1, Some("moved")), "{m}");
    assert!(m["disagreement_mm"].as_f64().unwrap() > m["allowed_mm"].as_f64().unwrap());
    assert_eq!(m["groups"], serde_json::json!([10, 10]));
}

/// The same test on an RGB capture: its stereo patches are split by their reference view, so
/// the halves need no second reconstruction. A still patient stays `ok`; one who moved is named.
#[test]
fn a_patient_who_moved_during_an_rgb_capture_is_named() {
    let dir = tempfile::tempdir().unwrap();
    for (name, extra) in [
        ("still", &[][..]),
        (
            "moved",
            &[
                "--moves-at-view",
                "8",
                "--motion-mm",
                "1.5,-1,0",
                "--motion-deg",
                "0,0,1",
            ][..],
        ),
    ] {
        let mut args = vec![
            "--seed", "4", "--views", "16", "--width", "480", "--height", "360",
        ];
        args.extend(extra);
        let d = common::simulate(&dir.path().join(name), &args);
        let (code, r) = register(&d, &d.join("ct_skin.ply"), name);
        let m = &r["anatomy"]["moved"];
        assert_eq!(m["groups"], serde_json::json!([8, 8]), "{name}: {m}");
        // the budget triangulates each point from the views the stereo matched its patch in
        let stereo: Vec<&str> = r["predicted_error"]["assumed"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|a| a.as_str().filter(|a| a.starts_with("stereo:")))
            .collect();
        assert!(
            matches!(&stereo[..], [s] if s.contains("from the views its patch was matched in")),
            "{name}: {stereo:?}"
        );
        let (dis, allowed) = (
            m["disagreement_mm"].as_f64().unwrap(),
            m["allowed_mm"].as_f64().unwrap(),
        );
        if name == "still" {
            assert_eq!((code, r["verdict"].as_str()), (0, Some("ok")), "{m}");
            assert!(dis < allowed, "{m}");
        } else {
            assert_eq!((code, r["verdict"].as_str()), (1, Some("moved")), "{m}");
            assert!(dis > allowed, "{m}");
        }
    }
}

/// The wrong-anatomy cases on an RGB capture (the stereo's cloud, its budget from the stereo's
/// own views): the right CT `ok` within 1 mm, the mirrored CT `mirrored`, a head stretched by
/// 4 % / 4 % / 2 % never `ok` and its fit's residual named (its halves, each sliding to fit the
/// wrong shape, may disagree enough that the verdict names the motion instead).
#[test]
fn mirrored_and_other_heads_are_named_on_an_rgb_capture() {
    let dir = tempfile::tempdir().unwrap();
    let d = common::simulate(&dir.path().join("rgb"), &["--seed", "4"]);
    let skin = read_mesh(&d.join("ct_skin.ply"), Unit::Mm).unwrap();
    let (code, r) = register(&d, &d.join("ct_skin.ply"), "right");
    let e = tre(&d, &r);
    assert_eq!((code, r["verdict"].as_str()), (0, Some("ok")), "TRE {e}");
    assert!(e < 1.0, "{e}");
    let m = d.join("mirrored.ply");
    write(&mirrored(&skin), &m);
    let (code_m, rm) = register(&d, &m, "mirrored");
    assert_eq!((code_m, rm["verdict"].as_str()), (1, Some("mirrored")));
    let o = d.join("other.ply");
    write(&other_head(&skin, [1.04, 0.96, 1.02], 3.0), &o);
    let (code_o, ro) = register(&d, &o, "other");
    assert_eq!(code_o, 1, "{}", ro["verdict"]);
    assert!(
        matches!(ro["verdict"].as_str(), Some("anatomy_mismatch" | "moved")),
        "{}",
        ro["verdict"]
    );
    let findings = ro["anatomy"]["findings"].to_string();
    assert!(
        findings.contains("is this the patient of this CT?"),
        "{findings}"
    );
}

/// Real other heads (the VTK headsq CT, the MNI avg152 T1 MRI) registered to a simulated
/// patient's capture: never `ok`.
#[test]
#[ignore = "full size (the MRI head too, ≈ 1 min on 2 cores): tools/long_tests.sh"]
fn real_other_heads_are_not_this_patient() {
    other_heads_are_not_this_patient(&OTHER_HEADS);
}

/// The first of the real other heads, the VTK headsq CT.
#[test]
fn a_real_other_head_is_not_this_patient() {
    other_heads_are_not_this_patient(&OTHER_HEADS[..1]);
}

/// The real heads (file under `../shared/data`, skin threshold, name) that are not the
/// simulated patient.
const OTHER_HEADS: [(&str, &str, &str); 2] = [
    ("head-ct-vtk-headsq/headsq_quarter.mhd", "500", "headsq"),
    ("head-mri-avg152t1/avg152T1_RL_nifti.nii.gz", "40", "avg152"),
];

fn other_heads_are_not_this_patient(heads: &[(&str, &str, &str)]) {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("sim");
    simulate(&d, &[]);
    for &(ct, threshold, name) in heads {
        let out = d.join(format!("{name}.json"));
        let o = camreg(&[
            "register",
            "--capture",
            s(&d),
            "--ct",
            s(&shared.join(ct)),
            "--skin-threshold",
            threshold,
            "--out",
            s(&out),
            "-q",
        ]);
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        let r = read_json(&out);
        assert_ne!(r["verdict"], "ok", "{name}");
        // the exit says why on stderr (issue 21)
        let verdict = r["verdict"].as_str().unwrap();
        assert!(
            stderr(&o).contains(&format!("camreg register: verdict {verdict}")),
            "{name}: {}",
            stderr(&o)
        );
        assert!(
            r["anatomy"]["verdict"].is_string(),
            "{name}: {}",
            r["anatomy"]
        );
    }
}
