//! Middlebury multi-view stereo sets (`*_par.txt`: per line an image name, `K` (9), `R` (9) and
//! `t` (3), with `x = K [R | t] X` in metres) as capture folders (`camreg capture --backend
//! middlebury`), so the stereo stage runs on real calibrated images. The scene frame becomes the
//! base frame and each camera its own flange (`T_flange_cam` = identity, `T_base_flange` =
//! `T_base_cam`), in millimetres.
//!
//! What the capture states it knows ([`stated_uncertainty`]): the set's poses are camera poses,
//! so there is no hand-eye to be wrong (stated exact: a pose's error is all in the per-view pose
//! error, the robot term); the accuracy of those poses only when the user states it (the set
//! documents none, so the registration assumes camreg's default and names it as assumed); the
//! camera's covariance when a camera file with one is given.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

use super::manifest::{self, Frame, Manifest, Provenance};
use crate::camera::Intrinsics;
use crate::geometry::pose::{Base, Cam};
use crate::geometry::{Iso3, Pose};
use crate::uncertainty::{CaptureUncertainty, IntrinsicsCovariance, PoseCovariance, RobotAccuracy};
use crate::{Error, Result};

/// The uncertainty a Middlebury capture states: the camera poses' accuracy when known, the
/// hand-eye exact (`T_flange_cam` is the identity by construction), the camera's covariance
/// when known; nothing about depth (an RGB capture).
pub fn stated_uncertainty(
    pose_accuracy: Option<RobotAccuracy>,
    intrinsics: Option<IntrinsicsCovariance>,
) -> CaptureUncertainty {
    CaptureUncertainty {
        robot: pose_accuracy,
        hand_eye: Some(PoseCovariance {
            covariance: [[0.0; 6]; 6],
            convention: crate::uncertainty::POSE_CONVENTION.into(),
        }),
        intrinsics,
        depth_scale_sd: None,
    }
}

/// Reads a `_par.txt` and writes a capture folder at `out` (images copied as `rgb/NNN.png`)
/// with `uncertainty` (see [`stated_uncertainty`]). `camera`, when given, is the camera the
/// stated intrinsics covariance belongs to: the set's `K` must be it.
pub fn import_par(
    par: &Path,
    out: &Path,
    uncertainty: &CaptureUncertainty,
    camera: Option<&Intrinsics>,
    force: bool,
) -> Result<Manifest> {
    uncertainty.validate("middlebury import")?;
    let text = std::fs::read_to_string(par).map_err(|e| Error::io(par, e))?;
    let dir = par.parent().unwrap_or(Path::new("."));
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let count: usize = lines
        .next()
        .and_then(|l| l.parse().ok())
        .ok_or_else(|| Error::format(par, "the first line must be the number of images"))?;
    let mut views = Vec::new();
    for (k, line) in lines.enumerate() {
        let bad = |m: String| Error::format(par, format!("image line {}: {m}", k + 1));
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 22 {
            return Err(bad(format!(
                "{} fields, expected 22 (name, K, R, t)",
                f.len()
            )));
        }
        let v: Vec<f64> = f[1..]
            .iter()
            .map(|t| {
                t.parse::<f64>()
                    .map_err(|_| bad(format!("`{t}` is not a number")))
            })
            .collect::<Result<_>>()?;
        let kk = Matrix3::from_row_slice(&v[0..9]);
        let r = Matrix3::from_row_slice(&v[9..18]);
        if (r * r.transpose() - Matrix3::identity()).abs().max() > 1e-5 || r.determinant() < 0.0 {
            return Err(bad("R is not a rotation".into()));
        }
        if kk[(1, 0)] != 0.0 || kk[(2, 0)] != 0.0 || kk[(2, 1)] != 0.0 || kk[(2, 2)] != 1.0 {
            return Err(bad("K is not upper triangular with K33 = 1".into()));
        }
        if kk[(0, 1)].abs() > 1e-9 * kk[(0, 0)] {
            return Err(bad(
                "K has skew, which camreg's camera model does not".into()
            ));
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        // p_cam = R p_world + t (m) → T_cam_base in mm
        let cam_from_base = Iso3::from_parts(
            Translation3::new(v[18] * 1000.0, v[19] * 1000.0, v[20] * 1000.0),
            rot,
        );
        views.push((f[0].to_string(), kk, cam_from_base));
    }
    if views.len() != count {
        return Err(Error::format(
            par,
            format!("says {count} images but lists {}", views.len()),
        ));
    }
    let Some((first_name, k0, _)) = views.first().cloned() else {
        return Err(Error::format(par, "no images"));
    };
    if let Some((name, _, _)) = views.iter().find(|(_, k, _)| (k - k0).abs().max() > 1e-9) {
        return Err(Error::format(
            par,
            format!("{name} has other intrinsics than {first_name}: one camera per capture"),
        ));
    }
    let img0 = dir.join(&first_name);
    let (width, height) =
        image::image_dimensions(&img0).map_err(|e| Error::format(&img0, e.to_string()))?;
    let intrinsics = Intrinsics {
        width,
        height,
        fx: k0[(0, 0)],
        fy: k0[(1, 1)],
        cx: k0[(0, 2)],
        cy: k0[(1, 2)],
        distortion: [0.0; 5],
    };
    if let Some(c) = camera {
        if !c.same_camera(&intrinsics) {
            return Err(Error::format(
                par,
                format!(
                    "the camera file is another camera ({}×{}, fx {} fy {} cx {} cy {}, distortion {:?}) than the set's K ({width}×{height}, fx {} fy {} cx {} cy {}, no distortion): its covariance is not this camera's",
                    c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.distortion,
                    intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
                ),
            ));
        }
    }
    crate::io::check_output(&out.join("manifest.json"), force)?;
    std::fs::create_dir_all(out.join("rgb")).map_err(|e| Error::io(out.join("rgb"), e))?;
    let mut m = Manifest::new(
        intrinsics,
        Provenance {
            source: "middlebury".into(),
            created_by: format!("camreg {}", env!("CARGO_PKG_VERSION")),
            seed: None,
            notes: format!(
                "from {} (metres → mm); the scene frame is the base frame, T_flange_cam = I",
                par.display()
            ),
        },
    );
    m.flange_from_cam = Some(Pose::<Base, Base>::from_iso(Iso3::identity()).to_rows());
    m.uncertainty = Some(uncertainty.clone());
    for (k, (name, _, cam_from_base)) in views.iter().enumerate() {
        let src = dir.join(name);
        let rel = format!("rgb/{k:03}.png");
        let img = image::open(&src).map_err(|e| Error::format(&src, e.to_string()))?;
        if (img.width(), img.height()) != (width, height) {
            return Err(Error::format(
                &src,
                format!("{}×{}, not {width}×{height}", img.width(), img.height()),
            ));
        }
        crate::io::save_png(&out.join(&rel), |p| img.to_rgb8().save(p), force)?;
        let base_from_cam: Pose<Base, Cam> = Pose::from_iso(cam_from_base.inverse());
        m.frames.push(Frame {
            rgb: Some(rel),
            depth: None,
            depth_unit_mm: None,
            mask: None,
            base_from_flange: base_from_cam.to_rows(),
            t_ns: k as u64,
        });
    }
    manifest::write(out, &m, force)?;
    Ok(m)
}
