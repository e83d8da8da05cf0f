//! Crops: keep points inside an axis-aligned box or a sphere.

use crate::geometry::Point3;

/// Indices of points inside the box `[min, max]` (inclusive).
pub fn in_box(points: &[Point3], min: &Point3, max: &Point3) -> Vec<usize> {
    (0..points.len())
        .filter(|&i| {
            let p = points[i];
            (0..3).all(|k| p[k] >= min[k] && p[k] <= max[k])
        })
        .collect()
}

/// Indices of points within `radius_mm` of `center`.
pub fn in_sphere(points: &[Point3], center: &Point3, radius_mm: f64) -> Vec<usize> {
    (0..points.len())
        .filter(|&i| (points[i] - center).norm() <= radius_mm)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_and_sphere() {
        let pts: Vec<Point3> = (0..10).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        assert_eq!(
            in_box(
                &pts,
                &Point3::new(2.0, -1.0, -1.0),
                &Point3::new(4.0, 1.0, 1.0)
            ),
            vec![2, 3, 4]
        );
        assert_eq!(
            in_sphere(&pts, &Point3::new(5.0, 0.0, 0.0), 1.0),
            vec![4, 5, 6]
        );
    }
}
