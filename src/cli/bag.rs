//! `camreg bag`: what a ROS bag v2.0 recording holds.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Connections (topic, type, md5sum), message counts and time span as JSON on stdout.
    Info(InfoArgs),
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    bag: PathBuf,
}

pub fn run(c: BagCommand) -> Result<i32> {
    match c {
        BagCommand::Info(a) => {
            let info = camreg::io::rosbag::read_bag(&a.bag, |_, _, _| Ok(()))?;
            let connections: Vec<serde_json::Value> = info
                .connections
                .iter()
                .map(|c| {
                    serde_json::json!({
                        "id": c.id, "topic": c.topic, "type": c.msg_type, "md5sum": c.md5sum,
                        "messages": info.message_counts.get(&c.id).copied().unwrap_or(0),
                    })
                })
                .collect();
            let v = serde_json::json!({
                "bag": a.bag.display().to_string(),
                "connections": connections,
                "messages": info.message_counts.values().sum::<usize>(),
                "start_ns": info.start_ns,
                "end_ns": info.end_ns,
            });
            println!("{}", serde_json::to_string_pretty(&v)?);
            Ok(0)
        }
    }
}
