//! The ROS bag v2.0 reader against `rosbags` (PyPI, an independent reader) on a real bag:
//! connections, counts, time span, sampled messages byte for byte, and decoded odometry.

use crate::common;

use camreg::io::rosbag::{read_bag, Ros1};

#[test]
fn mapping1_reads_as_rosbags_reads_it() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let bag = data.join("rosbag-mapping1/Mapping1.bag");
    let Some(py) = common::python_with("rosbags") else {
        return;
    };
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/rosbag_reference.py");
    let o = std::process::Command::new(py)
        .arg(&script)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();

    let mut index = std::collections::BTreeMap::<u32, usize>::new();
    let mut sampled = std::collections::BTreeMap::<u32, Vec<serde_json::Value>>::new();
    let info = read_bag(&bag, |c, t_ns, raw| {
        let k = index.entry(c.id).or_default();
        if (*k).is_multiple_of(500) {
            let sum = raw.iter().map(|&b| b as u64).sum::<u64>() % (1 << 32);
            let mut m =
                serde_json::json!({ "index": *k, "t_ns": t_ns, "len": raw.len(), "sum": sum });
            if c.msg_type == "nav_msgs/Odometry" {
                let mut r = Ros1::new(raw);
                r.header()?;
                r.string()?; // child_frame_id
                m["position"] = serde_json::json!([r.f64()?, r.f64()?, r.f64()?]);
            }
            sampled.entry(c.id).or_default().push(m);
        }
        *k += 1;
        Ok(())
    })
    .unwrap();
    let got: Vec<serde_json::Value> = info
        .connections
        .iter()
        .map(|c| {
            serde_json::json!({
                "id": c.id, "topic": c.topic, "type": c.msg_type, "md5sum": c.md5sum,
                "messages": info.message_counts[&c.id],
            })
        })
        .collect();
    assert_eq!(serde_json::Value::from(got), want["connections"]);
    assert_eq!(
        info.message_counts.values().sum::<usize>() as u64,
        want["messages"].as_u64().unwrap()
    );
    assert_eq!(info.start_ns, want["start_ns"].as_u64());
    for (id, list) in &sampled {
        let w = &want["sampled"][id.to_string()];
        assert_eq!(list.len(), w.as_array().unwrap().len());
        for (g, w) in list.iter().zip(w.as_array().unwrap()) {
            for k in ["index", "t_ns", "len", "sum"] {
                assert_eq!(g[k], w[k], "connection {id}: {k}");
            }
            if let Some(p) = w.get("position") {
                for i in 0..3 {
                    let (a, b) = (g["position"][i].as_f64().unwrap(), p[i].as_f64().unwrap());
                    assert!((a - b).abs() < 1e-12, "{a} vs {b}");
                }
            }
        }
    }
}

#[test]
fn camreg_bag_info_lists_the_topics() {
    let Some(data) = common::shared_data() else {
        return;
    };
    let o = common::camreg(&[
        "bag",
        "info",
        common::s(&data.join("rosbag-mapping1/Mapping1.bag")),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", common::stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["messages"], 3454);
    assert_eq!(v["connections"][1]["topic"], "/base_pose_ground_truth");
    // a file that is not a bag: exit 2 and a reason
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.bag");
    std::fs::write(&p, "hello").unwrap();
    let o = common::camreg(&["bag", "info", common::s(&p)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(common::stderr(&o).contains("not a ROS bag"));
}
