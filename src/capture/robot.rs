//! Driving a robot through presets over OpenIGTLink, as a KUKA Sunrise / OpenIGTLink set-up is
//! driven: camreg sends each goal flange pose as a TRANSFORM (device `Goal`), the robot streams
//! its measured flange pose as TRANSFORMs (device configurable, mm), and a station is taken once
//! the streamed pose has settled near the goal. The settled samples are paired with the image
//! time by [`super::timing::pair`], so latency and motion during the exposure are accounted for.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use super::timing::{pair, PairingOptions, TimedPose};
use crate::geometry::pose::{Base, Flange};
use crate::geometry::Pose;
use crate::igtl::net::{connect, read_message, send};
use crate::igtl::{Body, Message};
use crate::{Error, Result};

/// Device name of the goal poses camreg sends.
pub const GOAL_DEVICE: &str = "Goal";

/// When a streamed pose counts as arrived.
#[derive(Debug, Clone, Copy)]
pub struct Settle {
    /// Consecutive samples that must agree within `still_mm` / `still_deg`.
    pub samples: usize,
    pub still_mm: f64,
    pub still_deg: f64,
    /// The settled pose must be this close to the goal (the robot's accuracy).
    pub arrive_mm: f64,
    pub arrive_deg: f64,
    /// Time allowed per station.
    pub timeout: Duration,
}

impl Default for Settle {
    fn default() -> Self {
        Settle {
            samples: 3,
            still_mm: 0.05,
            still_deg: 0.01,
            arrive_mm: 2.0,
            arrive_deg: 0.5,
            timeout: Duration::from_secs(60),
        }
    }
}

/// A robot on the other end of an OpenIGTLink connection.
pub struct IgtlRobot {
    stream: TcpStream,
    device: String,
    /// Every pose sample received, in order (robot clock, ns).
    pub samples: Vec<TimedPose>,
}

fn link_error(e: impl std::fmt::Display) -> Error {
    Error::invalid("robot link", e.to_string())
}

impl IgtlRobot {
    /// Connects to the robot's OpenIGTLink server; `device` names its pose stream.
    pub fn connect(host: &str, port: u16, device: &str) -> Result<IgtlRobot> {
        let stream = connect(host, port, Duration::from_secs(5))
            .map_err(|e| link_error(format!("{host}:{port}: {e}")))?;
        Ok(IgtlRobot {
            stream,
            device: device.to_string(),
            samples: Vec::new(),
        })
    }

    /// Sends `goal` and waits until the streamed pose settles near it; returns the settled
    /// samples (the last `settle.samples` of them). `station` names the preset in errors.
    pub fn move_to(
        &mut self,
        station: usize,
        goal: &Pose<Base, Flange>,
        settle: &Settle,
    ) -> Result<Vec<TimedPose>> {
        send(
            &mut self.stream,
            &Message::new(GOAL_DEVICE, Body::transform(&goal.to_rows())),
        )
        .map_err(link_error)?;
        let deadline = Instant::now() + settle.timeout;
        let mut recent: Vec<TimedPose> = Vec::new();
        loop {
            if Instant::now() > deadline {
                return Err(Error::invalid(
                    format!("preset {station}"),
                    format!(
                        "the robot did not settle at the goal within {:.0} s",
                        settle.timeout.as_secs_f64()
                    ),
                ));
            }
            let m = match read_message(&mut self.stream, 1 << 20) {
                Ok(Some(m)) => m,
                Ok(None) => {
                    return Err(Error::invalid(
                        format!("preset {station}"),
                        "the robot closed the connection",
                    ))
                }
                // a quiet stream between messages: keep waiting until the deadline
                Err(crate::igtl::IgtlError::Io(e))
                    if ["timed out", "temporarily unavailable", "would block"]
                        .iter()
                        .any(|k| e.contains(k)) =>
                {
                    continue
                }
                Err(e) => return Err(link_error(e)),
            };
            let Some(rows) = (m.device == self.device).then(|| m.body.matrix()).flatten() else {
                continue;
            };
            let pose =
                Pose::<Base, Flange>::from_rows(&rows, &format!("robot pose of preset {station}"))?;
            let t_ns = (m.timestamp.as_secs_f64() * 1e9) as i64;
            if self.samples.last().is_some_and(|s| t_ns < s.t_ns) {
                return Err(Error::invalid(
                    format!("preset {station}"),
                    "the robot's pose timestamps run backwards",
                ));
            }
            let sample = TimedPose { t_ns, pose };
            self.samples.push(sample);
            recent.push(sample);
            if recent.len() > settle.samples {
                recent.remove(0);
            }
            let still = recent.len() == settle.samples
                && recent.windows(2).all(|w| {
                    let d = w[0].pose.inverse() * w[1].pose;
                    d.iso().translation.vector.norm() <= settle.still_mm
                        && d.iso().rotation.angle().to_degrees() <= settle.still_deg
                });
            let off = goal.inverse() * pose;
            let arrived = off.iso().translation.vector.norm() <= settle.arrive_mm
                && off.iso().rotation.angle().to_degrees() <= settle.arrive_deg;
            if still && arrived {
                return Ok(recent);
            }
        }
    }

    /// Tells the robot the run is over.
    pub fn finish(mut self) -> Result<()> {
        send(
            &mut self.stream,
            &Message::new(GOAL_DEVICE, Body::string("DONE")),
        )
        .map_err(link_error)
    }
}

/// Drives the robot through `goals` and returns, per station, the pose paired with an image
/// taken over the settled samples (the exposure ends at the last of them), with the image time
/// (robot clock) and any motion warning.
pub fn drive(
    robot: &mut IgtlRobot,
    goals: &[Pose<Base, Flange>],
    settle: &Settle,
    opts: &PairingOptions,
) -> Result<(Vec<TimedPose>, Vec<String>)> {
    let mut stations = Vec::with_capacity(goals.len());
    let mut warnings = Vec::new();
    for (i, g) in goals.iter().enumerate() {
        let settled = robot.move_to(i, g, settle)?;
        let (first, last) = (settled[0].t_ns, settled[settled.len() - 1].t_ns);
        let exposure = (last - first).min(opts.exposure_ns);
        let t_image = last - exposure + opts.latency_ns;
        let (p, w) = pair(
            &[t_image],
            &settled,
            &PairingOptions {
                exposure_ns: exposure,
                ..*opts
            },
        )
        .map_err(|e| Error::invalid(format!("preset {i}"), e.to_string()))?;
        warnings.extend(w.into_iter().map(|w| format!("preset {i}: {w}")));
        stations.push(TimedPose {
            t_ns: t_image,
            pose: p[0].pose,
        });
    }
    Ok((stations, warnings))
}
