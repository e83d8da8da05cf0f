//! Bounds on the work one run may be asked to do, checked before anything is allocated: a
//! count or size beyond them is an absurd request (a typo, `1e12`, an attack), not a bigger
//! job, and gets a clear error instead of an allocation abort or hours of work.
//!
//! The memory ceiling of a run is [`MEMORY_BYTES`]: the large buffers (clouds, images, volumes,
//! per-frame samples) are estimated against it before they are made.

use crate::{Error, Result};

/// What one run may hold in its large buffers (8 GiB; the machine camreg targets has 24).
pub const MEMORY_BYTES: u64 = 8 << 30;
/// Points in one cloud (made or read).
pub const MAX_POINTS: usize = 50_000_000;
/// Image side (pixels) and area (pixels) of a camera.
pub const MAX_IMAGE_SIDE: u32 = 8192;
pub const MAX_IMAGE_PIXELS: u64 = 40_000_000;
/// Frames of one capture and views of one simulation.
pub const MAX_FRAMES: usize = 2000;
/// RANSAC hypotheses.
pub const MAX_RANSAC_ITERATIONS: usize = 10_000_000;
/// Neighbours of one point (normals, statistical outliers, radius counts).
pub const MAX_NEIGHBOURS: usize = 1000;
/// Iterations of a smoothing or refinement loop.
pub const MAX_ITERATIONS: usize = 10_000;
/// Worker threads one run may start (0 asks for one per core).
pub const MAX_THREADS: usize = 1024;
/// Longest wait (s) for a network peer or a timeout: a day; beyond it is a typo, not a wait.
pub const MAX_WAIT_S: f64 = 86_400.0;

/// A wait of `seconds` given as parameter `name`: finite, positive and at most
/// [`MAX_WAIT_S`] (`Duration::from_secs_f64` panics on NaN, negative or huge values).
pub fn wait(name: &'static str, seconds: f64) -> Result<std::time::Duration> {
    if seconds.is_finite() && seconds > 0.0 && seconds <= MAX_WAIT_S {
        Ok(std::time::Duration::from_secs_f64(seconds))
    } else {
        Err(Error::param(
            name,
            seconds,
            format!("must be a number of seconds above 0 and at most {MAX_WAIT_S} (a day)"),
        ))
    }
}

/// `value` of parameter `name` must lie in `lo..=hi`.
pub fn check_count(name: &'static str, value: usize, lo: usize, hi: usize) -> Result<()> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(Error::param(
            name,
            value,
            format!("must be between {lo} and {hi} (camreg's bound on one run, see limits.rs)"),
        ))
    }
}

/// `count` items of `bytes_each` bytes for `what` must fit under [`MEMORY_BYTES`].
pub fn check_memory(what: &str, count: u64, bytes_each: u64) -> Result<()> {
    let need = count.saturating_mul(bytes_each);
    if need <= MEMORY_BYTES {
        Ok(())
    } else {
        Err(Error::invalid(
            what.to_string(),
            format!(
                "would need {:.1} GiB ({count} × {bytes_each} bytes), over the {} GiB a run may use",
                need as f64 / (1u64 << 30) as f64,
                MEMORY_BYTES >> 30
            ),
        ))
    }
}

/// The voxel count of a volume of `dims` whose voxels take `bytes_each` bytes as stored (plus
/// the 4 of camreg's own copy), within [`MEMORY_BYTES`]; `what` names the file.
pub fn check_voxels(what: &str, dims: &[usize], bytes_each: usize) -> Result<usize> {
    let n = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| Error::invalid(what.to_string(), format!("dimensions {dims:?} overflow")))?;
    check_memory(what, n as u64, bytes_each as u64 + 4)?;
    Ok(n)
}

/// A camera image of `width × height` pixels must be within [`MAX_IMAGE_SIDE`] and
/// [`MAX_IMAGE_PIXELS`].
pub fn check_image(what: &str, width: u32, height: u32) -> Result<()> {
    if width == 0
        || height == 0
        || width > MAX_IMAGE_SIDE
        || height > MAX_IMAGE_SIDE
        || width as u64 * height as u64 > MAX_IMAGE_PIXELS
    {
        return Err(Error::invalid(
            what.to_string(),
            format!(
                "a {width}×{height} image: each side must be 1–{MAX_IMAGE_SIDE} pixels and the area at most {MAX_IMAGE_PIXELS}"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_say_what_and_why() {
        assert!(check_count("k", 20, 3, MAX_NEIGHBOURS).is_ok());
        let e = check_count("k", 10_000_000, 3, MAX_NEIGHBOURS)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains('k') && e.contains("10000000") && e.contains("1000"),
            "{e}"
        );
        assert!(check_memory("frames", 600, 17 << 20).is_err());
        assert!(check_memory("frames", 20, 17 << 20).is_ok());
        assert!(check_memory("x", u64::MAX, u64::MAX).is_err());
        assert!(check_image("camera", 100_000, 100_000).is_err());
        assert!(check_image("camera", 640, 480).is_ok());
    }
}
