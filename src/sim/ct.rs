//! A synthesised CT of a head surface: air (−1000 HU) outside, soft tissue (0 HU) inside, with
//! partial-volume values across the skin from the signed distance to the surface, so the −500 HU
//! iso-surface lies on the true skin. (No skull or other inner structure yet: skin registration
//! does not see them.)

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::ct::Volume;
use crate::geometry::Point3;
use crate::mesh::{Bvh, TriangleMesh};
use crate::Result;

/// Voxelises a closed head mesh (CT frame, LPS mm) at `spacing_mm`, with NIfTI's usual RAS
/// axis order (index axes toward patient right, anterior, superior) and a 10 mm margin.
pub fn synthesize_ct(head: &TriangleMesh, spacing_mm: [f64; 3]) -> Result<Volume> {
    synthesize_ct_tilted(head, spacing_mm, [0.0; 3])
}

/// [`synthesize_ct`] with the scanner's axes turned by `tilt_deg` (rotation vector, degrees) off
/// the patient's: a head never lies exactly square in a scanner, so the affine is oblique as in
/// real headers.
pub fn synthesize_ct_tilted(
    head: &TriangleMesh,
    spacing_mm: [f64; 3],
    tilt_deg: [f64; 3],
) -> Result<Volume> {
    head.validate("head mesh")?;
    if spacing_mm.iter().any(|s| !(s.is_finite() && *s >= 0.05)) {
        return Err(crate::Error::param(
            "ct spacing",
            format!("{spacing_mm:?}"),
            "voxel sizes must be at least 0.05 mm",
        ));
    }
    let bvh = Bvh::new(head)?;
    let margin = 10.0;
    // index axes: i → patient right (LPS −x), j → anterior (LPS −y), k → superior (+z), turned
    let tilt = nalgebra::Rotation3::from_scaled_axis(Vector3::from(tilt_deg).map(f64::to_radians));
    let direction = tilt.matrix() * Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0));
    // the head's extent along the index axes
    let along: Vec<Vector3<f64>> = head
        .vertices
        .iter()
        .map(|p| direction.transpose() * p.coords)
        .collect();
    let lo = along
        .iter()
        .fold(Vector3::repeat(f64::INFINITY), |a, v| a.inf(v));
    let hi = along
        .iter()
        .fold(Vector3::repeat(f64::NEG_INFINITY), |a, v| a.sup(v));
    let origin = Point3::from(direction * (lo - Vector3::repeat(margin)));
    let dims =
        [0, 1, 2].map(|k| (((hi[k] - lo[k]) + 2.0 * margin) / spacing_mm[k]).ceil() as usize + 1);
    let mut v = Volume {
        dims,
        spacing_mm,
        origin_lps: origin,
        direction,
        data: vec![-1000.0; dims.iter().product()],
    };
    let dk: Vector3<f64> = direction.column(2).into();
    let [nx, ny, nz] = dims;
    let h = spacing_mm.iter().cloned().fold(f64::MAX, f64::min);
    // pass 1: inside/outside by ray parity along each k column
    let inside_cols: Vec<Vec<bool>> = (0..nx * ny)
        .into_par_iter()
        .map(|c| {
            let (i, j) = (c % nx, c / nx);
            let base = v.index_to_lps(&Vector3::new(i as f64, j as f64, 0.0));
            // the ray runs along the k axis; it is nudged off the grid so it cannot run exactly
            // through mesh edges or vertices, where a crossing would count twice
            let start = base + Vector3::new(1.37e-4, 2.11e-4, 0.0) - dk;
            let mut from = start;
            let mut hits = Vec::new();
            while let Some(hit) = bvh.ray_cast(&from, &dk, 1e4) {
                hits.push((hit.point - start).dot(&dk) - 1.0);
                from = hit.point + dk * 1e-6;
            }
            (0..nz)
                .map(|k| {
                    hits.iter()
                        .filter(|&&t| t < k as f64 * spacing_mm[2])
                        .count()
                        % 2
                        == 1
                })
                .collect()
        })
        .collect();
    let inside = |i: usize, j: usize, k: usize| inside_cols[i + nx * j][k];
    // pass 2: values; voxels whose 6-neighbours disagree get a partial-volume value from their
    // signed distance to the surface (−500 HU exactly on it)
    let values: Vec<Vec<f32>> = (0..nx * ny)
        .into_par_iter()
        .map(|c| {
            let (i, j) = (c % nx, c / nx);
            (0..nz)
                .map(|k| {
                    let me = inside(i, j, k);
                    let boundary = [
                        (1i64, 0i64, 0i64),
                        (-1, 0, 0),
                        (0, 1, 0),
                        (0, -1, 0),
                        (0, 0, 1),
                        (0, 0, -1),
                    ]
                    .iter()
                    .any(|&(a, b, d)| {
                        v.voxel(i as i64 + a, j as i64 + b, k as i64 + d)
                            .is_some_and(|n| inside_cols[n % (nx * ny)][n / (nx * ny)] != me)
                    });
                    if !boundary {
                        return if me { 0.0 } else { -1000.0 };
                    }
                    let p = v.index_to_lps(&Vector3::new(i as f64, j as f64, k as f64));
                    let d = bvh.closest(&p, 3.0 * h).map_or(3.0 * h, |q| q.distance);
                    let sd = if me { d } else { -d };
                    (-500.0 + 500.0 * (sd / h).clamp(-1.0, 1.0)) as f32
                })
                .collect()
        })
        .collect();
    for (c, col) in values.into_iter().enumerate() {
        for (k, val) in col.into_iter().enumerate() {
            v.data[c + nx * ny * k] = val;
        }
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ct::skin::{skin_surface, SkinParams};
    use crate::mesh::uv_sphere;

    #[test]
    fn skin_of_the_synthesised_ct_is_the_surface() {
        let m = uv_sphere(Point3::new(5.0, -10.0, 20.0), 60.0, 40, 80);
        for tilt in [[0.0; 3], [2.0, -1.5, 3.0]] {
            check_skin(
                &m,
                &synthesize_ct_tilted(&m, [1.0, 1.0, 1.5], tilt).unwrap(),
            );
        }
    }

    fn check_skin(m: &crate::mesh::TriangleMesh, v: &Volume) {
        assert_eq!(v.axis_codes(), ["R", "A", "S"]);
        let skin = skin_surface(
            v,
            &SkinParams {
                threshold: -500.0,
                smoothing_iterations: 5,
                ..Default::default()
            },
        )
        .unwrap();
        let bvh = Bvh::new(m).unwrap();
        let d: Vec<f64> = skin
            .vertices
            .iter()
            .map(|p| bvh.closest(p, f64::INFINITY).unwrap().distance)
            .collect();
        let max = d.iter().cloned().fold(0.0, f64::max);
        assert!(max < 1.0, "farthest skin vertex {max} mm off the surface");
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        assert!(mean < 0.25, "mean distance of the extracted skin {mean} mm");
    }
}
