//! Slicer-native outputs (issue 18): `register --slicer DIR` writes an ITK transform, VTK
//! models, a markups list and the scene that ties them; SimpleITK and VTK (PyPI, installed by
//! `.ci/run`) read them back as the registration says, Python's XML parser the scene.

use crate::common;
use common::{camreg, read_json, s, stderr};

use camreg::geometry::Point3;

#[test]
fn register_writes_a_slicer_folder_that_simpleitk_and_vtk_read_as_the_result() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("sim");
    common::simulate_rgbd(&d, "2", &[]);
    let out = d.join("result.json");
    let slicer = dir.path().join("slicer");
    let (ct, targets_csv) = (d.join("ct_skin.ply"), d.join("targets_ct.csv"));
    let register = |out: &std::path::Path, extra: &[&str]| {
        let mut args = vec![
            "register",
            "--capture",
            s(&d),
            "--ct",
            s(&ct),
            "--position",
            "supine",
            "--slicer",
            s(&slicer),
            "--out",
            s(out),
            "-q",
        ];
        args.extend_from_slice(extra);
        camreg(&args)
    };
    let o = register(&out, &["--targets", s(&targets_csv)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = read_json(&out);
    let t_base_ct = camreg::io::json::iso_from_value(&r["T_base_ct"], "result").unwrap();
    let t_ct_base = t_base_ct.inverse();
    for f in [
        "T_ct_base.tfm",
        "ct_skin.vtp",
        "cloud.vtp",
        "targets.mrk.json",
        "scene.mrml",
    ] {
        assert!(slicer.join(f).is_file(), "{f} missing");
    }
    check_scene(&slicer, "T_ct_base.tfm", &["ct_skin"], &["cloud"], true);
    // the markups are the targets, in CT (LPS) millimetres
    let targets = camreg::io::points::read_csv(&targets_csv).unwrap();
    let m = read_json(&slicer.join("targets.mrk.json"));
    let cps = m["markups"][0]["controlPoints"].as_array().unwrap();
    assert_eq!(cps.len(), targets.len());
    for (cp, t) in cps.iter().zip(&targets) {
        assert_eq!(cp["label"].as_str().unwrap(), t.name);
        for k in 0..3 {
            assert_eq!(cp["position"][k].as_f64().unwrap(), t.position[k]);
        }
    }
    // a second run into the same folder does not replace it
    let again = d.join("again.json");
    let o = register(&again, &[]);
    assert_ne!(o.status.code(), Some(0));
    assert!(stderr(&o).contains("T_ct_base.tfm"), "{}", stderr(&o));
    assert!(!again.exists(), "all outputs or none");

    let Some(py) = common::python_with("SimpleITK, vtk") else {
        return;
    };
    // base points spread over the head's size; where SimpleITK's reading of the .tfm sends them
    let base: Vec<Point3> = (0..8)
        .map(|i| {
            let f = i as f64;
            Point3::new(300.0 + 40.0 * f, -120.0 + 25.0 * f, 80.0 - 30.0 * f)
        })
        .collect();
    let want: Vec<[f64; 3]> = base.iter().map(|p| (t_ct_base * p).coords.into()).collect();
    let script = r#"
import json, sys
import SimpleITK as sitk
import vtk
from vtk.util.numpy_support import vtk_to_numpy
folder, base, want = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
t = sitk.ReadTransform(folder + "/T_ct_base.tfm")
err = max(max(abs(a - b) for a, b in zip(t.TransformPoint(p), w)) for p, w in zip(base, want))
out = {"tfm_max_error_mm": err}
for name in ["cloud", "ct_skin"]:
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(folder + "/" + name + ".vtp")
    r.Update()
    pd = r.GetOutput()
    pts = vtk_to_numpy(pd.GetPoints().GetData())
    entry = {"points": int(pd.GetNumberOfPoints()), "cells": int(pd.GetNumberOfCells()),
             "first": pts[0].tolist(), "last": pts[-1].tolist()}
    s = pd.GetPointData().GetScalars()
    if s is not None:
        v = vtk_to_numpy(s).tolist()
        at = [0, len(v) // 3, len(v) // 2, len(v) - 1]
        entry["scalar"] = s.GetName()
        entry["scalar_count"] = len(v)
        entry["samples"] = [[pts[i].tolist(), v[i]] for i in at]
        entry["least"] = min(v)
    out[name] = entry
print(json.dumps(out))
"#;
    let o = std::process::Command::new(&py)
        .args([
            "-c",
            script,
            s(&slicer),
            &serde_json::to_string(&base.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>())
                .unwrap(),
            &serde_json::to_string(&want).unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let err = j["tfm_max_error_mm"].as_f64().unwrap();
    assert!(
        err < 1e-9,
        "SimpleITK maps base points {err} mm from T_ct_base"
    );
    // the skin model is the CT mesh camreg read, vertex for vertex
    let skin = camreg::io::read_mesh(&ct, camreg::io::Unit::Mm).unwrap();
    let sk = &j["ct_skin"];
    assert_eq!(sk["points"].as_u64().unwrap() as usize, skin.vertices.len());
    assert_eq!(sk["cells"].as_u64().unwrap() as usize, skin.faces.len());
    let last = skin.vertices.last().unwrap();
    for k in 0..3 {
        assert!((sk["last"][k].as_f64().unwrap() - last[k]).abs() < 1e-9);
    }
    // the cloud carries one distance a point: its distance to the skin once registered
    let c = &j["cloud"];
    assert_eq!(c["scalar"], "distance_to_skin_mm");
    assert_eq!(c["scalar_count"], c["points"]);
    assert_eq!(c["cells"], c["points"], "a vertex cell a point");
    let bvh = camreg::mesh::bvh::Bvh::new(&skin).unwrap();
    for sample in c["samples"].as_array().unwrap() {
        let p: Vec<f64> = (0..3).map(|k| sample[0][k].as_f64().unwrap()).collect();
        let p = t_ct_base * Point3::new(p[0], p[1], p[2]);
        let d = bvh.closest(&p, f64::INFINITY).unwrap().distance;
        let got = sample[1].as_f64().unwrap();
        assert!(
            (got - d).abs() < 1e-9,
            "distance {got} mm, the skin is {d} mm away"
        );
    }
    // a registered cloud touches the skin (its head part; the table and the room lie off it)
    let least = c["least"].as_f64().unwrap();
    assert!(
        least < 0.05,
        "no point of the cloud within {least} mm of the skin"
    );
}

/// `align --slicer`: SimpleITK's reading of `T_source_target.tfm` maps target points as the
/// inverse of `T_target_source`, and the source model carries its distance to the target.
#[test]
fn align_writes_the_source_under_its_transform() {
    let dir = tempfile::tempdir().unwrap();
    let c = common::bench_case(dir.path());
    let init = common::bench_init(dir.path(), &c);
    let out = dir.path().join("result.json");
    let slicer = dir.path().join("slicer");
    let o = camreg(&[
        "align",
        "--source",
        s(&c.join("intraop.ply")),
        "--target",
        s(&c.join("ct_skin_mesh.ply")),
        "--init",
        s(&init),
        "--slicer",
        s(&slicer),
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = read_json(&out);
    let t_target_source =
        camreg::io::json::iso_from_value(&r["T_target_source"], "result").unwrap();
    let tfm = std::fs::read_to_string(slicer.join("T_source_target.tfm")).unwrap();
    // the result file's matrix, read back, differs in its last digits: the same to 1e-9
    let params: Vec<f64> = tfm
        .lines()
        .find_map(|l| l.strip_prefix("Parameters: "))
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    let m = t_target_source.inverse().to_homogeneous();
    for r in 0..3 {
        for k in 0..3 {
            assert!((params[3 * r + k] - m[(r, k)]).abs() < 1e-9, "{params:?}");
        }
        assert!((params[9 + r] - m[(r, 3)]).abs() < 1e-9, "{params:?}");
    }
    let source = camreg::io::read_cloud(&c.join("intraop.ply"), camreg::io::Unit::Mm).unwrap();
    let vtp = std::fs::read_to_string(slicer.join("source.vtp")).unwrap();
    assert!(vtp.contains(&format!("NumberOfPoints=\"{}\"", source.len())));
    assert!(vtp.contains("<PointData Scalars=\"distance_to_target_mm\">"));
    assert!(slicer.join("target.vtp").is_file());
    check_scene(
        &slicer,
        "T_source_target.tfm",
        &["source"],
        &["target"],
        false,
    );
    let Some(py) = common::python_with("SimpleITK") else {
        return;
    };
    let p = Point3::new(12.0, -30.0, 55.0);
    let want = t_target_source.inverse() * p;
    let o = std::process::Command::new(&py)
        .args([
            "-c",
            "import sys, SimpleITK as sitk; t = sitk.ReadTransform(sys.argv[1]); \
             print(' '.join(repr(v) for v in t.TransformPoint((12.0, -30.0, 55.0))))",
            s(&slicer.join("T_source_target.tfm")),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got: Vec<f64> = String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    for k in 0..3 {
        assert!((got[k] - want[k]).abs() < 1e-9, "{got:?} {want}");
    }
}

/// `scene.mrml` read by Python's XML parser: every reference names a node of the scene, every
/// storage file is in the folder, the transform node reads `tfm`, the `moving` models (and the
/// targets) sit under it and the `world` ones do not.
fn check_scene(dir: &std::path::Path, tfm: &str, moving: &[&str], world: &[&str], targets: bool) {
    let Some(py) = common::python_with("xml.etree.ElementTree") else {
        return;
    };
    let script = r#"
import json, os, sys, xml.etree.ElementTree as ET
root = ET.parse(os.path.join(sys.argv[1], "scene.mrml")).getroot()
assert root.tag == "MRML", root.tag
nodes = {n.get("id"): n for n in root}
out = {"tags": sorted(n.tag for n in root), "files_missing": [], "dangling": [], "parent": {}}
for n in root:
    for ref in filter(None, (n.get("references") or "").split(";")):
        role, ids = ref.split(":")
        for i in ids.split(" "):
            if i not in nodes:
                out["dangling"].append(ref)
            elif role == "transform":
                out["parent"][n.get("name")] = i
            elif role == "storage":
                f = nodes[i].get("fileName")
                if not os.path.isfile(os.path.join(sys.argv[1], f)):
                    out["files_missing"].append(f)
out["transform_file"] = [n.get("fileName") for n in root if n.tag == "TransformStorage"]
out["lps"] = [n.get("coordinateSystem") for n in root if n.tag == "ModelStorage"]
print(json.dumps(out))
"#;
    let o = std::process::Command::new(&py)
        .args(["-c", script, s(dir)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["dangling"], serde_json::json!([]), "{r}");
    assert_eq!(r["files_missing"], serde_json::json!([]), "{r}");
    assert_eq!(r["transform_file"], serde_json::json!([tfm]));
    let models = moving.len() + world.len();
    assert_eq!(r["lps"], serde_json::json!(vec!["LPS"; models]));
    let parent = r["parent"].as_object().unwrap();
    for m in moving {
        assert_eq!(
            parent.get(*m).and_then(|v| v.as_str()),
            Some("vtkMRMLLinearTransformNode1"),
            "{r}"
        );
    }
    for m in world {
        assert!(!parent.contains_key(*m), "{m} is under the transform: {r}");
    }
    assert_eq!(parent.contains_key("targets"), targets, "{r}");
    let tags: Vec<&str> = r["tags"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| t.as_str())
        .collect();
    assert_eq!(tags.iter().filter(|t| **t == "Model").count(), models);
    assert_eq!(tags.contains(&"MarkupsFiducial"), targets);
}
