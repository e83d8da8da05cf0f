//! The `realsense` feature against the real SDK (in CI: librealsense2 from PyPI's pyrealsense2
//! wheel, `tools/realsense_from_wheel.sh`): a context opens, devices are listed, and with no
//! camera attached both the library and `camreg capture --backend realsense` say so cleanly.
#![cfg(feature = "realsense")]

mod common;

#[test]
fn the_sdk_answers_and_no_device_is_reported_cleanly() {
    let found = camreg::capture::realsense::devices().expect("a RealSense context");
    if !found.is_empty() {
        eprintln!("a camera is attached ({found:?}): the no-device checks do not apply");
        return;
    }
    let e = camreg::capture::realsense::RealSense::open(None, 640, 480, 30)
        .err()
        .expect("no device to open");
    assert!(
        e.to_string().contains("no RealSense device connected"),
        "{e}"
    );
    let e = camreg::capture::realsense::RealSense::open(Some("123456"), 640, 480, 30)
        .err()
        .expect("no device to open");
    assert!(
        e.to_string()
            .contains("no device with serial 123456; connected: none"),
        "{e}"
    );

    let dir = tempfile::tempdir().unwrap();
    let presets = dir.path().join("presets.json");
    let out = dir.path().join("cap");
    let hand_eye = dir.path().join("he.json");
    std::fs::write(
        &hand_eye,
        r#"{"T_flange_cam": [[1,0,0,0],[0,1,0,0],[0,0,1,100],[0,0,0,1]]}"#,
    )
    .unwrap();
    let o = common::camreg(&[
        "presets",
        "--head-centre",
        "600,0,200",
        "--hand-eye",
        common::s(&hand_eye),
        "--out",
        common::s(&presets),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    common::expect_error(
        &[
            "capture",
            "--backend",
            "realsense",
            "--robot",
            "127.0.0.1:9",
            "--presets",
            common::s(&presets),
            "--out",
            common::s(&out),
        ],
        &out.join("manifest.json"),
        "no RealSense device connected",
    );
}
