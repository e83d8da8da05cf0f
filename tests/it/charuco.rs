//! ChArUco on real photos (issue 17): `camreg calibrate detect` on the OpenCV tutorial pictures
//! against OpenCV 5.1's `CharucoDetector` (tests/data/opencv_charuco_detections.json).

use crate::common;
use common::{camreg, read_json, s, shared_data, stderr};

use std::collections::HashMap;
use std::path::Path;

fn board() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("calib-targets/charuco-5x7-40mm-6x6.toml")
}

fn corners(v: &serde_json::Value) -> HashMap<u64, [f64; 2]> {
    v["corners"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["id"].as_u64().unwrap(),
                [c["x"].as_f64().unwrap(), c["y"].as_f64().unwrap()],
            )
        })
        .collect()
}

/// Ours and OpenCV's detections of one photo, by file name.
fn both(name: &str) -> Option<(serde_json::Value, serde_json::Value)> {
    let data = shared_data()?;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("corners.json");
    let img = data.join("opencv-charuco").join(name);
    let o = camreg(&[
        "calibrate",
        "detect",
        "--board",
        s(&board()),
        "--images",
        s(&img),
        "--out",
        s(&out),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let ours = read_json(&out)["images"][0].clone();
    let reference =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opencv_charuco_detections.json");
    let cv = read_json(&reference)["images"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["path"] == name)
        .unwrap()
        .clone();
    Some((ours, cv))
}

/// Every corner id OpenCV finds in the clean photo, within 0.15 px median of OpenCV's position,
/// and every marker.
#[test]
fn the_tutorial_photo_gives_opencvs_corners() {
    let Some((ours, cv)) = both("choriginal.jpg") else {
        return;
    };
    let (mine, theirs) = (corners(&ours), corners(&cv));
    assert_eq!(theirs.len(), 24);
    let mut d: Vec<f64> = theirs
        .iter()
        .map(|(id, p)| {
            let q = mine
                .get(id)
                .unwrap_or_else(|| panic!("corner {id} not found: {ours}"));
            (p[0] - q[0]).hypot(p[1] - q[1])
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let median = d[d.len() / 2];
    eprintln!(
        "24 corners: median {median:.3} px, max {:.3} px from OpenCV",
        d[d.len() - 1]
    );
    assert!(median <= 0.15, "median {median} px");
    assert!(d[d.len() - 1] <= 0.5, "worst {} px", d[d.len() - 1]);
    assert!(
        mine.keys().all(|id| theirs.contains_key(id)),
        "ids OpenCV does not have: {ours}"
    );
    assert_eq!(ours["markers"], cv["markers"]);
}

/// The occluded photo (a mouse over the board, the tutorial's detection drawn on it): what is
/// found is true. OpenCV's corner is found where OpenCV puts it, and every marker and corner
/// sits where the board's layout, fitted to the others, says it should.
#[test]
fn the_occluded_photo_gives_no_false_ids() {
    let Some((ours, cv)) = both("chocclusion.jpg") else {
        return;
    };
    let (mine, theirs) = (corners(&ours), corners(&cv));
    for (id, p) in &theirs {
        let q = mine[id];
        assert!(
            (p[0] - q[0]).hypot(p[1] - q[1]) < 0.5,
            "corner {id}: {q:?} vs OpenCV {p:?}"
        );
    }
    // leave-one-out: each marker against the homography of all the others
    let (sq, mk) = (40.0, 20.0);
    let squares: Vec<(f64, f64)> = (0..7)
        .flat_map(|y| (0..5).map(move |x| (x, y)))
        .filter(|(x, y)| (x + y) % 2 == 1)
        .map(|(x, y)| (x as f64, y as f64))
        .collect();
    let board_of = |id: u64| {
        let (x, y) = squares[id as usize];
        let m = (sq - mk) / 2.0;
        let (x0, y0) = (x * sq + m, y * sq + m);
        [[x0, y0], [x0 + mk, y0], [x0 + mk, y0 + mk], [x0, y0 + mk]]
    };
    let markers: Vec<(u64, Vec<[f64; 2]>)> = ours["marker_corners"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let c = m["corners"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                .collect();
            (m["id"].as_u64().unwrap(), c)
        })
        .collect();
    assert!(markers.len() >= 4, "{ours}");
    for (id, c) in &markers {
        let (b, p): (Vec<[f64; 2]>, Vec<[f64; 2]>) = markers
            .iter()
            .filter(|(o, _)| o != id)
            .flat_map(|(o, oc)| board_of(*o).into_iter().zip(oc.iter().copied()))
            .unzip();
        let h = camreg::calib::intrinsics::homography(&b, &p).unwrap();
        let side = (c[0][0] - c[1][0]).hypot(c[0][1] - c[1][1]);
        for (bp, ip) in board_of(*id).iter().zip(c) {
            let q = h * nalgebra::Vector3::new(bp[0], bp[1], 1.0);
            let off = (q.x / q.z - ip[0]).hypot(q.y / q.z - ip[1]);
            // a false id lands a square (two marker sides here) or more away
            assert!(
                off < 1.5 * side,
                "marker {id} is {off:.1} px from where the others put it"
            );
        }
    }
}
