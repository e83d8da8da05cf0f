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
            let sample = self.next_sample(station, deadline, "settle at the goal")?;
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
            let off = goal.inverse() * sample.pose;
            let arrived = off.iso().translation.vector.norm() <= settle.arrive_mm
                && off.iso().rotation.angle().to_degrees() <= settle.arrive_deg;
            if still && arrived {
                return Ok(recent);
            }
        }
    }

    /// The next pose sample of the robot's stream (recorded in `samples`), waiting until
    /// `deadline`; `doing` says what was awaited in the timeout error.
    fn next_sample(&mut self, station: usize, deadline: Instant, doing: &str) -> Result<TimedPose> {
        let context = format!("preset {station}");
        self.poll(&context, deadline)?.ok_or_else(|| {
            Error::invalid(
                context.clone(),
                format!("the robot did not {doing} in time"),
            )
        })
    }

    /// The next pose sample, or `None` when none came within `wait` (a quiet stream is not an
    /// error here: `camreg guide` says so and keeps following). Only the latest `keep` samples
    /// stay in `samples`.
    pub fn next_pose(&mut self, wait: Duration, keep: usize) -> Result<Option<TimedPose>> {
        self.stream
            .set_read_timeout(Some(wait.max(Duration::from_millis(1))))
            .map_err(link_error)?;
        let got = self.poll("robot pose stream", Instant::now() + wait)?;
        let excess = self.samples.len().saturating_sub(keep.max(1));
        self.samples.drain(..excess);
        Ok(got)
    }

    /// Reads until a pose of `self.device` arrives (recorded in `samples`) or `deadline` passes;
    /// `context` names the wait in errors.
    fn poll(&mut self, context: &str, deadline: Instant) -> Result<Option<TimedPose>> {
        loop {
            if Instant::now() > deadline {
                return Ok(None);
            }
            let m = match read_message(&mut self.stream, 1 << 20) {
                Ok(Some(m)) => m,
                Ok(None) => {
                    return Err(Error::invalid(
                        context.to_string(),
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
            let pose = Pose::<Base, Flange>::from_rows(&rows, &format!("robot pose ({context})"))?;
            let t_ns = (m.timestamp.as_secs_f64() * 1e9) as i64;
            if self.samples.last().is_some_and(|s| t_ns < s.t_ns) {
                return Err(Error::invalid(
                    context.to_string(),
                    "the robot's pose timestamps run backwards",
                ));
            }
            let sample = TimedPose { t_ns, pose };
            self.samples.push(sample);
            return Ok(Some(sample));
        }
    }

    /// Reads the pose stream until a sample at or after robot time `t_ns`.
    pub fn read_until(&mut self, station: usize, t_ns: i64, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        while self.samples.last().is_none_or(|s| s.t_ns < t_ns) {
            self.next_sample(station, deadline, "stream poses past the image time")?;
        }
        Ok(())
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

/// Per station, the paired pose with what the camera took; and the motion warnings.
pub type Shots<S> = (Vec<(TimedPose, S)>, Vec<String>);

/// Drives the robot through `goals` with a real camera: at each station, once the pose has
/// settled, `shoot(station)` takes the picture and returns its time (camera clock, ns, start of
/// exposure) with what it took; the robot's stream is read past the exposure and the picture is
/// paired with the pose at its mid-exposure (`timing::pair`, latency and motion included).
pub fn drive_with_camera<S>(
    robot: &mut IgtlRobot,
    goals: &[Pose<Base, Flange>],
    settle: &Settle,
    opts: &PairingOptions,
    mut shoot: impl FnMut(usize) -> Result<(i64, S)>,
) -> Result<Shots<S>> {
    let mut out = Vec::with_capacity(goals.len());
    let mut warnings = Vec::new();
    for (i, g) in goals.iter().enumerate() {
        robot.move_to(i, g, settle)?;
        let (t_image, shot) = shoot(i)?;
        robot.read_until(
            i,
            t_image - opts.latency_ns + opts.exposure_ns,
            settle.timeout,
        )?;
        let (p, w) = pair(&[t_image], &robot.samples, opts)
            .map_err(|e| Error::invalid(format!("preset {i}"), e.to_string()))?;
        warnings.extend(w.into_iter().map(|w| format!("preset {i}: {w}")));
        out.push((
            TimedPose {
                t_ns: t_image,
                pose: p[0].pose,
            },
            shot,
        ));
    }
    Ok((out, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::igtl::Timestamp;
    use std::net::TcpListener;

    /// A robot on loopback that goes to each goal at once and streams its pose every 5 ms.
    fn fake_robot() -> (u16, std::thread::JoinHandle<()>) {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let h = std::thread::spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
            let mut at = [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ];
            loop {
                match read_message(&mut s, 1 << 20) {
                    Ok(Some(m)) if m.device == GOAL_DEVICE => match m.body.matrix() {
                        Some(g) => at = g,
                        None => return, // DONE
                    },
                    Ok(None) => return,
                    _ => {}
                }
                let mut msg = Message::new("T_base_flange", Body::transform(&at));
                msg.timestamp = Timestamp::now();
                if send(&mut s, &msg).is_err() {
                    return;
                }
            }
        });
        (port, h)
    }

    #[test]
    fn a_camera_shot_at_each_station_gets_the_station_pose() {
        let (port, h) = fake_robot();
        let mut robot = IgtlRobot::connect("127.0.0.1", port, "T_base_flange").unwrap();
        let goals: Vec<Pose<Base, Flange>> = (0..3)
            .map(|k| {
                Pose::from_iso(crate::geometry::Iso3::translation(
                    100.0 * k as f64,
                    20.0,
                    400.0,
                ))
            })
            .collect();
        let (shots, warnings) = drive_with_camera(
            &mut robot,
            &goals,
            &Settle::default(),
            &PairingOptions::default(),
            |i| Ok(((Timestamp::now().as_secs_f64() * 1e9) as i64, i)),
        )
        .unwrap();
        robot.finish().unwrap();
        h.join().unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        for (k, (station, shot)) in shots.iter().enumerate() {
            assert_eq!(*shot, k);
            let d = goals[k].inverse() * station.pose;
            // float32 on the wire
            assert!(d.iso().translation.vector.norm() < 1e-4, "station {k}");
        }
    }
}
