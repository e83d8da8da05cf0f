//! A surface-registration case with known truth: the CT skin (mesh and a dense cloud with
//! normals, CT frame), and an intra-operative cloud of the part of the head a camera above the
//! face would see, with Gaussian noise, the table under the head and uniform outliers, in its
//! own frame. The layout matches `../shared/anchors/README.md` so peers run on the same case.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;

use super::head::{fsaverage_head, internal_targets};
use crate::cloud::PointCloud;
use crate::geometry::{Iso3, Point3, Vector3};
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// Point labels in the intra-operative cloud.
pub const LABEL_HEAD: i32 = 0;
pub const LABEL_TABLE: i32 = 1;
pub const LABEL_OUTLIER: i32 = 2;

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceCaseParams {
    /// Head points in the intra-operative cloud.
    pub head_points: usize,
    /// Points on the CT side (dense cloud with normals).
    pub ct_points: usize,
    /// Standard deviation of isotropic Gaussian noise on head and table points (mm).
    pub noise_mm: f64,
    /// Table points, as a share of head points (0: no table).
    pub table_fraction: f64,
    /// Uniform outliers, as a share of all points.
    pub outlier_fraction: f64,
    /// Times the bundled scalp mesh is subdivided (each halves the ≈ 9 mm edges).
    pub subdivisions: usize,
    /// Rotation (degrees) and translation (mm) of the initial guess away from the truth.
    pub init_error_deg: f64,
    pub init_error_mm: f64,
    pub seed: u64,
}

impl Default for SurfaceCaseParams {
    fn default() -> Self {
        SurfaceCaseParams {
            head_points: 60_000,
            ct_points: 200_000,
            noise_mm: 0.3,
            table_fraction: 0.25,
            outlier_fraction: 0.02,
            subdivisions: 2,
            init_error_deg: 5.0,
            init_error_mm: 5.0,
            seed: 1,
        }
    }
}

/// A generated case.
#[derive(Debug, Clone)]
pub struct SurfaceCase {
    /// CT skin mesh (CT frame, LPS mm).
    pub ct_mesh: TriangleMesh,
    /// Dense CT skin cloud with normals (CT frame).
    pub ct_cloud: PointCloud,
    /// Intra-operative cloud in its own frame, labelled head / table / outlier.
    pub intraop: PointCloud,
    /// Truth: maps intra-operative points into CT.
    pub ct_from_intraop: Iso3,
    /// A starting guess `init_error_deg` / `init_error_mm` away from the truth.
    pub ct_from_intraop_init: Iso3,
    /// 13 internal targets in CT.
    pub targets_ct: Vec<Point3>,
    /// The table plane in CT, `n · p + d = 0` as `[nx, ny, nz, d]`.
    pub table_plane_ct: [f64; 4],
}

/// Generates a case; the same parameters give the same case.
pub fn surface_case(p: &SurfaceCaseParams) -> Result<SurfaceCase> {
    for (name, n) in [("head_points", p.head_points), ("ct_points", p.ct_points)] {
        crate::limits::check_count(name, n, 10, crate::limits::MAX_POINTS)?;
    }
    if p.head_points < 10 || p.ct_points < 10 {
        return Err(Error::param(
            "points",
            p.head_points.min(p.ct_points),
            "need at least 10 points per side",
        ));
    }
    if !(p.noise_mm >= 0.0 && p.table_fraction >= 0.0 && (0.0..1.0).contains(&p.outlier_fraction)) {
        return Err(Error::param(
            "noise/fractions",
            p.noise_mm,
            "noise ≥ 0, table ≥ 0, outliers in [0, 1)",
        ));
    }
    let mut mesh = fsaverage_head()?;
    for _ in 0..p.subdivisions {
        mesh = mesh.subdivide_midpoint();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let ct_cloud = mesh.sample_surface(p.ct_points, rng.random())?;

    // visible part: surface facing a camera above the face (LPS: anterior −y, superior +z)
    let view = Vector3::new(0.0, -1.0, 0.35).normalize();
    let noise = super::gaussian("noise_mm", p.noise_mm)?;
    let jitter = |rng: &mut ChaCha8Rng| {
        if p.noise_mm > 0.0 {
            Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng))
        } else {
            Vector3::zeros()
        }
    };
    let mut points = Vec::with_capacity(p.head_points * 2);
    let mut labels = Vec::new();
    let mut batch_seed: u64 = rng.random();
    while points.len() < p.head_points {
        let s = mesh.sample_surface(p.head_points, batch_seed)?;
        batch_seed = batch_seed.wrapping_add(1);
        let normals = s
            .normals
            .as_ref()
            .ok_or_else(|| Error::invalid("surface sample", "has no normals"))?;
        for (q, n) in s.points.iter().zip(normals) {
            if points.len() < p.head_points && n.dot(&view) > 0.15 {
                points.push(q + jitter(&mut rng));
                labels.push(LABEL_HEAD);
            }
        }
    }
    // table: the plane under the back of the head (LPS posterior = +y), touching it
    let (lo, hi) = crate::cloud::require_bounds(&mesh.vertices, "head mesh")?;
    let table_y = hi.y + 1.0;
    let n_table = (p.head_points as f64 * p.table_fraction) as usize;
    for _ in 0..n_table {
        let q = Point3::new(
            rng.random_range(lo.x - 120.0..hi.x + 120.0),
            table_y,
            rng.random_range(lo.z - 60.0..hi.z + 60.0),
        );
        points.push(q + jitter(&mut rng));
        labels.push(LABEL_TABLE);
    }
    let n_out = ((points.len() as f64) * p.outlier_fraction / (1.0 - p.outlier_fraction)) as usize;
    for _ in 0..n_out {
        points.push(Point3::new(
            rng.random_range(lo.x - 60.0..hi.x + 60.0),
            rng.random_range(lo.y - 60.0..table_y),
            rng.random_range(lo.z - 60.0..hi.z + 60.0),
        ));
        labels.push(LABEL_OUTLIER);
    }
    // the intra-operative frame: somewhere in a robot's workspace
    let intraop_from_ct = Iso3::new(
        Vector3::new(450.0, -120.0, 300.0),
        Vector3::new(0.4, -0.9, 2.1),
    );
    let intraop = PointCloud {
        points: points.iter().map(|q| intraop_from_ct * q).collect(),
        labels: Some(labels),
        ..Default::default()
    };
    let ct_from_intraop = intraop_from_ct.inverse();
    // initial guess: perturb in CT about the head centre, along fixed seeded directions
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let dir = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let centre = nalgebra::center(&lo, &hi);
    let about_centre = Iso3::translation(centre.x, centre.y, centre.z)
        * Iso3::rotation(axis * p.init_error_deg.to_radians())
        * Iso3::translation(-centre.x, -centre.y, -centre.z);
    let perturb = Iso3::translation(
        dir.x * p.init_error_mm,
        dir.y * p.init_error_mm,
        dir.z * p.init_error_mm,
    ) * about_centre;
    Ok(SurfaceCase {
        targets_ct: internal_targets(&mesh, 13),
        ct_mesh: mesh,
        ct_cloud,
        intraop,
        ct_from_intraop,
        ct_from_intraop_init: perturb * ct_from_intraop,
        table_plane_ct: [0.0, 1.0, 0.0, -table_y],
    })
}

impl SurfaceCase {
    /// The table plane in the intra-operative frame, `[nx, ny, nz, d]`.
    pub fn table_plane_intraop(&self) -> [f64; 4] {
        let [a, b, c, d] = self.table_plane_ct;
        let intraop_from_ct = self.ct_from_intraop.inverse();
        let n = intraop_from_ct.rotation * Vector3::new(a, b, c);
        [
            n.x,
            n.y,
            n.z,
            d - n.dot(&intraop_from_ct.translation.vector),
        ]
    }

    /// Indices of the intra-operative points with `label`.
    pub fn indices_with(&self, label: i32) -> Vec<usize> {
        let l = self.intraop.labels.as_deref().unwrap_or_default();
        (0..l.len()).filter(|&i| l[i] == label).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_case_is_deterministic_and_labelled() {
        let p = SurfaceCaseParams {
            head_points: 2000,
            ct_points: 5000,
            subdivisions: 0,
            ..Default::default()
        };
        let a = surface_case(&p).unwrap();
        let b = surface_case(&p).unwrap();
        assert_eq!(a.intraop, b.intraop);
        assert_eq!(a.indices_with(LABEL_HEAD).len(), 2000);
        assert_eq!(a.indices_with(LABEL_TABLE).len(), 500);
        let n_out = a.indices_with(LABEL_OUTLIER).len() as f64;
        assert!((n_out / a.intraop.len() as f64 - 0.02).abs() < 0.001);
        let [nx, ny, nz, d] = a.table_plane_intraop();
        for i in a.indices_with(LABEL_TABLE) {
            let p = a.intraop.points[i];
            assert!((nx * p.x + ny * p.y + nz * p.z + d).abs() < 1.5);
        }
        let e = crate::metrics::pose_error(&a.ct_from_intraop_init, &a.ct_from_intraop);
        assert!((e.rotation_deg - 5.0).abs() < 1e-9);
    }
}
