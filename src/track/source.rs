//! Where the tracker's frames come from, each source an iterator of [`Frame`]s: a capture
//! folder played as a stream (at its own rate or as fast as it can be read) and the
//! simulator's moving-head sequences (with the truth of each frame).

use std::time::{Duration, Instant};

use crate::capture::manifest::Capture;
use crate::geometry::pose::{Base, Cam, Ct};
use crate::geometry::Pose;
use crate::reconstruct::rgbd::FusionParams;
use crate::sim::motion::Sequence;
use crate::Result;

/// One depth frame with the camera's pose when it was taken.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Its place in the stream.
    pub index: usize,
    /// Acquisition time (s, from the stream's first frame).
    pub t_s: f64,
    pub width: u32,
    pub height: u32,
    /// Depth along the optical axis (mm) per pixel, row major; 0 where nothing was measured.
    pub z: Vec<f64>,
    /// `T_base_cam`: the flange pose composed with the hand-eye.
    pub base_from_cam: Pose<Base, Cam>,
}

/// The frames of an RGB-D capture folder in order, read with the fusion's depth range and
/// edge test (flying pixels out) by a reader thread that stays two frames ahead, so decoding
/// the next frame overlaps tracking this one; with `realtime`, each is handed out no earlier
/// than its time stamp after the first (`t_ns`), as a camera would deliver it.
pub struct CaptureFrames {
    capture: Capture,
    frames: std::sync::mpsc::Receiver<(usize, Result<crate::reconstruct::rgbd::DepthFrame>)>,
    realtime: Option<Instant>,
    t0_ns: u64,
}

impl CaptureFrames {
    /// Errors when the capture has no depth images or no hand-eye.
    pub fn new(capture: Capture, realtime: bool) -> Result<CaptureFrames> {
        if !capture.manifest.is_rgbd() {
            return Err(crate::Error::invalid(
                capture.dir.display().to_string(),
                "has no depth images: tracking follows the head in RGB-D frames",
            ));
        }
        if !capture.manifest.frames.is_empty() {
            capture.base_from_cam(0)?;
        }
        let t0_ns = capture.manifest.frames.first().map_or(0, |f| f.t_ns);
        let (tx, rx) = std::sync::mpsc::sync_channel(2);
        let reader = capture.clone();
        std::thread::spawn(move || {
            let p = FusionParams::default();
            for i in 0..reader.manifest.frames.len() {
                let f = crate::reconstruct::rgbd::load_frame(&reader, &p, i);
                // the stream was dropped: stop reading
                if tx.send((i, f)).is_err() {
                    return;
                }
            }
        });
        Ok(CaptureFrames {
            capture,
            frames: rx,
            realtime: realtime.then(Instant::now),
            t0_ns,
        })
    }

    pub fn len(&self) -> usize {
        self.capture.manifest.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn capture(&self) -> &Capture {
        &self.capture
    }
}

impl Iterator for CaptureFrames {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        let (i, loaded) = self.frames.recv().ok()?;
        let t_s = self.capture.manifest.frames[i]
            .t_ns
            .saturating_sub(self.t0_ns) as f64
            * 1e-9;
        if let Some(start) = self.realtime {
            let due = Duration::from_secs_f64(t_s);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        Some(loaded.map(|d| Frame {
            index: i,
            t_s,
            width: d.width,
            height: d.height,
            z: d.z,
            base_from_cam: d.base_from_cam,
        }))
    }
}

/// The frames of a simulated sequence with the head's true pose in each: the camera is where
/// the sequence put it (its pose exact: a station's error is the same in every frame).
pub struct SimFrames<'a> {
    sequence: &'a Sequence,
    next: usize,
}

impl<'a> SimFrames<'a> {
    pub fn new(sequence: &'a Sequence) -> Self {
        SimFrames { sequence, next: 0 }
    }
}

/// What a simulated frame truly shows: the head's pose and how much of it a hand hides.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub base_from_ct: Pose<Base, Ct>,
    pub occluded: f64,
}

impl Iterator for SimFrames<'_> {
    type Item = Result<(Frame, Truth)>;

    fn next(&mut self) -> Option<Self::Item> {
        let k = self.next;
        if k >= self.sequence.frames {
            return None;
        }
        self.next += 1;
        let s = &self.sequence;
        Some(s.frame(k).map(|f| {
            (
                Frame {
                    index: k,
                    t_s: f.t_s,
                    width: s.intrinsics.width,
                    height: s.intrinsics.height,
                    z: f.z,
                    base_from_cam: s.base_from_cam,
                },
                Truth {
                    base_from_ct: f.base_from_ct,
                    occluded: f.occluded,
                },
            )
        }))
    }
}
