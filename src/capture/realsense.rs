//! Live Intel RealSense capture (`--features realsense`): colour and depth aligned to colour by
//! the SDK's own `align` block, with the device's factory intrinsics, through `realsense-rust`
//! (librealsense2 ≥ 2.54; see the README for installing Intel's SDK). Only the frame grabbing
//! lives here; driving the robot and writing the capture folder are the same as for every other
//! camera (`robot::drive_with_camera`, `manifest`).

use std::collections::HashSet;
use std::time::Duration;

use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, DepthFrame, FrameEx, PixelKind};
use realsense_rust::kind::{Rs2CameraInfo, Rs2DistortionModel, Rs2Format, Rs2StreamKind};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};
use realsense_rust::processing_blocks::align::Align;

use super::align::DepthImage;
use crate::camera::Intrinsics;
use crate::{Error, Result};

fn rs_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::invalid("RealSense", format!("{what}: {e}"))
}

/// A connected device.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DeviceInfo {
    pub name: String,
    pub serial: String,
    pub firmware: String,
}

/// The RealSense devices connected (an empty list when there are none).
pub fn devices() -> Result<Vec<DeviceInfo>> {
    let ctx = Context::new().map_err(|e| rs_error("creating a context", e))?;
    let info = |d: &realsense_rust::device::Device, k| {
        d.info(k)
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    Ok(ctx
        .query_devices(HashSet::new())
        .iter()
        .map(|d| DeviceInfo {
            name: info(d, Rs2CameraInfo::Name),
            serial: info(d, Rs2CameraInfo::SerialNumber),
            firmware: info(d, Rs2CameraInfo::FirmwareVersion),
        })
        .collect())
}

/// One frame: colour, depth in the colour camera's pixels, and the time (ns, the frame's
/// timestamp domain; global time is the host clock).
pub struct Shot {
    pub t_ns: i64,
    pub rgb: image::RgbImage,
    pub depth: DepthImage,
}

/// A streaming camera.
pub struct RealSense {
    _context: Context,
    pipeline: ActivePipeline,
    align: Align,
    pub intrinsics: Intrinsics,
    pub depth_unit_mm: f64,
    pub device: DeviceInfo,
}

/// Colour intrinsics as camreg models them: Brown–Conrady coefficients are OpenCV's; other
/// models are refused unless their coefficients are all zero.
fn intrinsics(i: &realsense_rust::base::Rs2Intrinsics) -> Result<Intrinsics> {
    let d = i.distortion();
    let coeffs = d.coeffs.map(f64::from);
    if coeffs.iter().any(|&c| c != 0.0) && d.model != Rs2DistortionModel::BrownConrady {
        return Err(Error::invalid(
            "RealSense colour stream",
            format!(
                "distortion model {:?} with coefficients {coeffs:?} is not Brown–Conrady",
                d.model
            ),
        ));
    }
    let intr = Intrinsics {
        width: i.width() as u32,
        height: i.height() as u32,
        fx: i.fx() as f64,
        fy: i.fy() as f64,
        cx: i.ppx() as f64,
        cy: i.ppy() as f64,
        distortion: coeffs,
    };
    intr.validate("RealSense colour stream")?;
    Ok(intr)
}

impl RealSense {
    /// Opens the device with `serial` (the only one when `None`) streaming colour (RGB8) and
    /// depth (Z16) at `width`×`height` and `fps`.
    pub fn open(serial: Option<&str>, width: usize, height: usize, fps: usize) -> Result<Self> {
        let found = devices()?;
        let device = match serial {
            Some(s) => found
                .iter()
                .find(|d| d.serial == s)
                .cloned()
                .ok_or_else(|| {
                    Error::invalid(
                        "RealSense",
                        format!(
                            "no device with serial {s}; connected: {}",
                            if found.is_empty() {
                                "none".to_string()
                            } else {
                                found
                                    .iter()
                                    .map(|d| format!("{} {}", d.name, d.serial))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            }
                        ),
                    )
                })?,
            None => match found.as_slice() {
                [] => {
                    return Err(Error::invalid(
                        "RealSense",
                        "no RealSense device connected (check the USB 3 cable and udev rules)",
                    ))
                }
                [d] => d.clone(),
                _ => {
                    return Err(Error::invalid(
                        "RealSense",
                        "several devices connected: choose one with --serial",
                    ))
                }
            },
        };
        let context = Context::new().map_err(|e| rs_error("creating a context", e))?;
        let pipeline =
            InactivePipeline::try_from(&context).map_err(|e| rs_error("creating a pipeline", e))?;
        let mut config = Config::new();
        let serial_c = std::ffi::CString::new(device.serial.clone())
            .map_err(|e| rs_error("serial number", e))?;
        config
            .enable_device_from_serial(&serial_c)
            .and_then(|c| {
                c.enable_stream(
                    Rs2StreamKind::Color,
                    None,
                    width,
                    height,
                    Rs2Format::Rgb8,
                    fps,
                )
            })
            .and_then(|c| {
                c.enable_stream(
                    Rs2StreamKind::Depth,
                    None,
                    width,
                    height,
                    Rs2Format::Z16,
                    fps,
                )
            })
            .map_err(|e| rs_error("configuring the streams", e))?;
        let pipeline = pipeline
            .start(Some(config))
            .map_err(|e| rs_error(&format!("starting {}×{} at {fps} fps", width, height), e))?;
        let color = pipeline
            .profile()
            .streams()
            .iter()
            .find(|s| s.kind() == Rs2StreamKind::Color)
            .ok_or_else(|| rs_error("streams", "no colour stream started"))?
            .intrinsics()
            .map_err(|e| rs_error("colour intrinsics", e))?;
        let intrinsics = intrinsics(&color)?;
        let align = Align::new(Rs2StreamKind::Color, 2).map_err(|e| rs_error("align", e))?;
        Ok(RealSense {
            _context: context,
            pipeline,
            align,
            intrinsics,
            depth_unit_mm: 1.0,
            device,
        })
    }

    /// Waits out `skip` frames (auto-exposure settling after a move), then returns the next
    /// frame pair, depth aligned to colour.
    pub fn grab(&mut self, skip: usize) -> Result<Shot> {
        let timeout = Some(Duration::from_secs(5));
        for _ in 0..skip {
            self.pipeline
                .wait(timeout)
                .map_err(|e| rs_error("waiting for a frame", e))?;
        }
        let frames = self
            .pipeline
            .wait(timeout)
            .map_err(|e| rs_error("waiting for a frame", e))?;
        self.align
            .queue(frames)
            .map_err(|e| rs_error("aligning", e))?;
        let aligned = self
            .align
            .wait(Duration::from_secs(5))
            .map_err(|e| rs_error("aligning", e))?;
        let color: Vec<ColorFrame> = aligned.frames_of_type();
        let depth: Vec<DepthFrame> = aligned.frames_of_type();
        let (Some(c), Some(d)) = (color.first(), depth.first()) else {
            return Err(rs_error("frames", "a frame set without colour or depth"));
        };
        self.depth_unit_mm =
            d.depth_units().map_err(|e| rs_error("depth units", e))? as f64 * 1000.0;
        let (w, h) = (c.width() as u32, c.height() as u32);
        let rgb = image::RgbImage::from_fn(w, h, |x, y| match c.get(x as usize, y as usize) {
            Some(PixelKind::Rgb8 { r, g, b }) => image::Rgb([*r, *g, *b]),
            Some(PixelKind::Bgr8 { b, g, r }) => image::Rgb([*r, *g, *b]),
            _ => image::Rgb([0, 0, 0]),
        });
        let depth = DepthImage::from_fn(w, h, |x, y| match d.get(x as usize, y as usize) {
            Some(PixelKind::Z16 { depth }) => image::Luma([*depth]),
            _ => image::Luma([0]),
        });
        Ok(Shot {
            t_ns: (c.timestamp() * 1e6).round() as i64,
            rgb,
            depth,
        })
    }
}
