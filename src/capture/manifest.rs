//! `manifest.json`: writing, and a reader that validates everything and names the frame at fault.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::geometry::pose::{Base, Cam, Flange};
use crate::geometry::Pose;
use crate::{Error, Result};

/// The `format` field of every camreg capture manifest.
pub const FORMAT: &str = "camreg-capture";
/// The manifest version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// One frame: the images and the robot pose when they were taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Colour image, relative to the capture folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgb: Option<String>,
    /// 16-bit depth image, relative to the capture folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<String>,
    /// Millimetres per depth count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_unit_mm: Option<f64>,
    /// Segmentation mask of the colour image (grey, same size; above 127 is the object), as
    /// PMVS2's optional masks: stereo makes no patch where it is background and counts no view
    /// whose mask says background at a patch (depth fusion does not read it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    /// Flange pose in the robot base frame (row-major 4×4, mm).
    #[serde(rename = "T_base_flange")]
    pub base_from_flange: [[f64; 4]; 4],
    /// Acquisition time (ns, any epoch).
    #[serde(default)]
    pub t_ns: u64,
}

/// Where a capture came from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// `sim`, `files`, a device name, …
    pub source: String,
    /// Program and version that wrote the manifest.
    pub created_by: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub notes: String,
}

/// The manifest as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    /// `pinhole-brown-conrady`.
    pub camera_model: String,
    pub intrinsics: Intrinsics,
    /// Hand-eye calibration, when known (row-major 4×4, mm).
    #[serde(
        rename = "T_flange_cam",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub flange_from_cam: Option<[[f64; 4]; 4]>,
    pub frames: Vec<Frame>,
    pub provenance: Provenance,
    /// What the robot, hand-eye, intrinsics and depth are known to within (see
    /// [`crate::uncertainty`]); a missing part is assumed by the registration and named.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<crate::uncertainty::CaptureUncertainty>,
}

/// What an imported capture is calibrated with: the hand-eye (when known) and what its sources
/// are known to within.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Calibration {
    /// `T_flange_cam` (row-major 4×4, mm).
    pub flange_from_cam: Option<[[f64; 4]; 4]>,
    pub uncertainty: Option<crate::uncertainty::CaptureUncertainty>,
}

impl Calibration {
    /// Writes it into a manifest whose frames are in; a depth-scale sd is kept only for an
    /// RGB-D capture.
    pub fn apply(&self, m: &mut Manifest) {
        m.flange_from_cam = self.flange_from_cam;
        m.uncertainty = self.uncertainty.clone().map(|mut u| {
            if !m.is_rgbd() {
                u.depth_scale_sd = None;
            }
            u
        });
    }
}

/// A validated capture: the manifest with its poses parsed, rooted at its folder.
#[derive(Debug, Clone)]
pub struct Capture {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub flange_from_cam: Option<Pose<Flange, Cam>>,
    pub base_from_flange: Vec<Pose<Base, Flange>>,
}

impl Manifest {
    /// A new manifest of the current version.
    pub fn new(intrinsics: Intrinsics, provenance: Provenance) -> Self {
        Manifest {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            camera_model: "pinhole-brown-conrady".into(),
            intrinsics,
            flange_from_cam: None,
            frames: Vec::new(),
            provenance,
            uncertainty: None,
        }
    }

    /// True when every frame has depth.
    pub fn is_rgbd(&self) -> bool {
        !self.frames.is_empty() && self.frames.iter().all(|f| f.depth.is_some())
    }
}

impl Capture {
    /// Reads and validates `dir/manifest.json`: format and version, camera, every pose
    /// (orthonormal rotation), every file present with the camera's image size, depth 16-bit
    /// with a positive unit. Errors name the frame and the file at fault.
    pub fn open(dir: &Path) -> Result<Capture> {
        let path = dir.join("manifest.json");
        let (manifest, flange_from_cam, poses) = read_checked(&path)?;
        let (w, h) = (manifest.intrinsics.width, manifest.intrinsics.height);
        for (i, f) in manifest.frames.iter().enumerate() {
            let at = |what: &str| format!("{} frame {i} {what}", path.display());
            if f.rgb.is_none() && f.depth.is_none() {
                return Err(Error::invalid(
                    at(""),
                    "has neither an rgb nor a depth image",
                ));
            }
            if f.mask.is_some() && f.rgb.is_none() {
                return Err(Error::invalid(
                    at("mask"),
                    "masks a colour image the frame lacks",
                ));
            }
            for (kind, file) in [("rgb", &f.rgb), ("depth", &f.depth), ("mask", &f.mask)] {
                let Some(file) = file else { continue };
                let p = dir.join(file);
                let (iw, ih) = image::image_dimensions(&p)
                    .map_err(|e| Error::invalid(at(kind), format!("{}: {e}", p.display())))?;
                if (iw, ih) != (w, h) {
                    return Err(Error::invalid(
                        at(kind),
                        format!("{} is {iw}×{ih}, the camera is {w}×{h}", p.display()),
                    ));
                }
            }
            if let Some(d) = &f.depth {
                match f.depth_unit_mm {
                    Some(u) if u.is_finite() && u > 0.0 => {}
                    other => {
                        return Err(Error::invalid(
                            at("depth_unit_mm"),
                            format!("must be a positive number, got {other:?}"),
                        ))
                    }
                }
                let p = dir.join(d);
                let color = image::ImageReader::open(&p)
                    .and_then(|r| r.with_guessed_format())
                    .map_err(|e| Error::io(&p, e))?
                    .into_decoder()
                    .map(|dec| image::ImageDecoder::color_type(&dec))
                    .map_err(|e| Error::invalid(at("depth"), format!("{}: {e}", p.display())))?;
                if color != image::ColorType::L16 {
                    return Err(Error::invalid(
                        at("depth"),
                        format!("{} is {color:?}, depth must be 16-bit grey", p.display()),
                    ));
                }
            }
        }
        Ok(Capture {
            dir: dir.to_path_buf(),
            manifest,
            flange_from_cam,
            base_from_flange: poses,
        })
    }

    /// The geometry and uncertainty of a manifest file alone (its images need not be there):
    /// what `register --cloud … --uncertainty manifest.json` propagates.
    pub fn geometry(
        path: &Path,
    ) -> Result<(
        crate::register::budget::Views,
        Option<crate::uncertainty::CaptureUncertainty>,
    )> {
        let (manifest, flange_from_cam, poses) = read_checked(path)?;
        if flange_from_cam.is_none() {
            return Err(Error::invalid(
                path.display().to_string(),
                "has no T_flange_cam: the error budget needs the hand-eye the cloud was made with",
            ));
        }
        let cap = Capture {
            dir: path.parent().unwrap_or(Path::new(".")).to_path_buf(),
            manifest,
            flange_from_cam,
            base_from_flange: poses,
        };
        let views = cap.views()?;
        Ok((views, cap.manifest.uncertainty))
    }

    /// The cameras as the reconstruction places them, for the error budget; errors when the
    /// capture has no hand-eye calibration.
    pub fn views(&self) -> Result<crate::register::budget::Views> {
        Ok(crate::register::budget::Views {
            base_from_flange: self.base_from_flange.iter().map(|p| *p.iso()).collect(),
            flange_from_cam: *self.hand_eye()?.iso(),
            intrinsics: self.manifest.intrinsics,
            depth: self.manifest.is_rgbd(),
            patches: None,
            pool_mm: 0.0,
        })
    }

    /// The frames of the first and the second half (capture order), to register the early and
    /// the late views apart (the moved-patient test); `None` under 6 frames.
    pub fn halves(&self) -> Option<[std::ops::Range<usize>; 2]> {
        let n = self.manifest.frames.len();
        (n >= 6).then_some([0..n / 2, n / 2..n])
    }

    /// The capture restricted to the frames `range` (capture order), e.g. to register the early
    /// and the late views apart.
    pub fn frames(&self, range: std::ops::Range<usize>) -> Result<Capture> {
        if range.start >= range.end || range.end > self.manifest.frames.len() {
            return Err(Error::invalid(
                self.dir.display().to_string(),
                format!(
                    "frames {range:?} of a capture of {}",
                    self.manifest.frames.len()
                ),
            ));
        }
        let mut c = self.clone();
        c.manifest.frames = self.manifest.frames[range.clone()].to_vec();
        c.base_from_flange = self.base_from_flange[range].to_vec();
        Ok(c)
    }

    /// `T_base_cam` of frame `i`; errors when the capture has no hand-eye calibration.
    pub fn base_from_cam(&self, i: usize) -> Result<Pose<Base, Cam>> {
        Ok(self.base_from_flange[i] * self.hand_eye()?)
    }

    /// `T_flange_cam`; errors when the capture has no hand-eye calibration.
    fn hand_eye(&self) -> Result<Pose<Flange, Cam>> {
        self.flange_from_cam.ok_or_else(|| {
            Error::invalid(
                self.dir.join("manifest.json").display().to_string(),
                "has no T_flange_cam: calibrate hand-eye first",
            )
        })
    }
}

/// Reads a manifest and checks all but its images: format and version, camera, uncertainty,
/// every pose (orthonormal rotation).
#[allow(clippy::type_complexity)]
fn read_checked(
    path: &Path,
) -> Result<(Manifest, Option<Pose<Flange, Cam>>, Vec<Pose<Base, Flange>>)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let manifest: Manifest =
        serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))?;
    if manifest.format != FORMAT {
        return Err(Error::format(
            path,
            format!("format is `{}`, expected `{FORMAT}`", manifest.format),
        ));
    }
    if manifest.version != FORMAT_VERSION {
        return Err(Error::format(
            path,
            format!(
                "version {} is not one this camreg reads (it reads {FORMAT_VERSION})",
                manifest.version
            ),
        ));
    }
    if manifest.camera_model != "pinhole-brown-conrady" {
        return Err(Error::format(
            path,
            format!("camera model `{}` is unknown", manifest.camera_model),
        ));
    }
    manifest
        .intrinsics
        .validate(&format!("{} intrinsics", path.display()))?;
    if manifest.frames.is_empty() {
        return Err(Error::format(path, "no frames"));
    }
    if manifest.frames.len() > crate::limits::MAX_FRAMES {
        return Err(Error::format(
            path,
            format!(
                "{} frames, more than the {} one capture may hold",
                manifest.frames.len(),
                crate::limits::MAX_FRAMES
            ),
        ));
    }
    if let Some(u) = &manifest.uncertainty {
        u.validate(&path.display().to_string())?;
    }
    let flange_from_cam = manifest
        .flange_from_cam
        .as_ref()
        .map(|m| Pose::from_rows(m, &format!("{} T_flange_cam", path.display())))
        .transpose()?;
    let poses = manifest
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            Pose::from_rows(
                &f.base_from_flange,
                &format!("{} frame {i} T_base_flange", path.display()),
            )
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((manifest, flange_from_cam, poses))
}

/// Writes a manifest atomically into `dir` (refusing to replace one unless `force`).
pub fn write(dir: &Path, manifest: &Manifest, force: bool) -> Result<()> {
    crate::io::json::write_json(&dir.join("manifest.json"), manifest, force)
}
