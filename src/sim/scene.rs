//! The operating-table scene shared by the simulators: the head placed in a patient position
//! (optionally turned), the cross drawn on its template region (seed `002` Fig. 3), a table, and
//! a head-frame clutter around the head; plus a point-level capture of it (what a fused
//! reconstruction would give, without rendering images) for the registration tests.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;
use rayon::prelude::*;
use serde::Serialize;

use super::head::{fsaverage_head, internal_targets};
use crate::cloud::PointCloud;
use crate::geometry::pose::{Base, Cam, Ct};
use crate::geometry::{Point3, Pose, Vector3};
use crate::mesh::{Bvh, TriangleMesh};
use crate::register::template::{PatientPosition, Template};
use crate::{Error, Result};

/// Where the head lies: a patient position, turned by `roll_deg` about its own S–I axis (a head
/// turned to one side) and by `yaw_deg` about the vertical (a patient not square to the robot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Placement {
    pub position: PatientPosition,
    pub roll_deg: f64,
    pub yaw_deg: f64,
}

impl Placement {
    pub fn new(position: PatientPosition) -> Self {
        Placement {
            position,
            roll_deg: 0.0,
            yaw_deg: 0.0,
        }
    }

    /// The eight placements of `002` Table 1 in spirit: every position square to the robot, and
    /// each again turned by about 45° (supine and prone rolled, the laterals yawed).
    pub fn table1() -> Vec<Placement> {
        use PatientPosition::*;
        let turn = |position, roll_deg, yaw_deg| Placement {
            position,
            roll_deg,
            yaw_deg,
        };
        vec![
            turn(Supine, 0.0, 0.0),
            turn(Supine, 40.0, 15.0),
            turn(Prone, 0.0, 0.0),
            turn(Prone, -35.0, -20.0),
            turn(LeftLateral, 0.0, 0.0),
            turn(LeftLateral, 10.0, 45.0),
            turn(RightLateral, 0.0, 0.0),
            turn(RightLateral, -10.0, -45.0),
        ]
    }

    /// `T_base_ct` of `head` (CT frame) in this placement: superior along base +x, the side up
    /// in this position along base +z, turned, the lowest point on the table (z = 0) and the
    /// head centred 600 mm in front of the robot.
    pub fn base_from_ct(&self, head: &TriangleMesh) -> Pose<Base, Ct> {
        let (s, u) = (Vector3::z(), self.position.up_ct());
        // rows: the CT directions that become base x, y, z
        let square = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_rows(&[
            s.transpose(),
            u.cross(&s).transpose(),
            u.transpose(),
        ]));
        let turn =
            nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians())
                * nalgebra::Rotation3::from_axis_angle(
                    &Vector3::x_axis(),
                    self.roll_deg.to_radians(),
                );
        let r = nalgebra::UnitQuaternion::from_rotation_matrix(&(turn * square));
        let rotated: Vec<Point3> = head.vertices.iter().map(|v| r * v).collect();
        // an empty mesh (refused by the scene builder) would sit at the origin
        let (lo, hi) =
            crate::cloud::bounds(&rotated).unwrap_or((Point3::origin(), Point3::origin()));
        let c = nalgebra::center(&lo, &hi);
        Pose::from_parts(r, Vector3::new(600.0 - c.x, -c.y, -lo.z))
    }
}

/// The cross a surgeon draws (seed `002`): a long line from the vertex down the template's side,
/// a short line across its middle, in ink of `colour`, `width_mm` wide.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MarkDrawing {
    pub long_mm: f64,
    pub short_mm: f64,
    pub width_mm: f64,
    /// Where the short line crosses the long one, as a share of the long line from the vertex.
    pub cross_at: f64,
    /// Angle of the short line off the perpendicular (degrees): hands are not set squares.
    pub skew_deg: f64,
    pub colour: [u8; 3],
}

impl Default for MarkDrawing {
    fn default() -> Self {
        MarkDrawing {
            long_mm: 100.0,
            short_mm: 50.0,
            width_mm: 4.0,
            cross_at: 0.5,
            skew_deg: 3.0,
            colour: [106, 61, 154], // gentian violet
        }
    }
}

/// A drawn mark: its two lines as polylines on the skin (CT frame).
#[derive(Debug, Clone)]
pub struct DrawnMark {
    /// Set once by [`DrawnMark::draw`]: `runs` index them.
    lines: Vec<Vec<Point3>>,
    pub drawing: MarkDrawing,
    /// Runs of [`INK_RUN`] segments of the lines, each with its box grown by half the line
    /// width: [`DrawnMark::is_ink`] looks only at the runs whose box holds the point (the
    /// simulator asks it for every pixel of skin).
    runs: Vec<InkRun>,
}

/// Segments per [`InkRun`].
const INK_RUN: usize = 8;

#[derive(Debug, Clone)]
struct InkRun {
    line: usize,
    /// The run's first point in its line.
    start: usize,
    lo: Point3,
    hi: Point3,
}

/// The runs of `lines` with their boxes grown by `r`.
fn ink_runs(lines: &[Vec<Point3>], r: f64) -> Vec<InkRun> {
    let grow = Vector3::repeat(r);
    let mut runs = Vec::new();
    for (line, pts) in lines.iter().enumerate() {
        for start in (0..pts.len().saturating_sub(1)).step_by(INK_RUN) {
            let run = &pts[start..(start + INK_RUN + 1).min(pts.len())];
            let (lo, hi) = run
                .iter()
                .fold((run[0], run[0]), |(lo, hi), q| (lo.inf(q), hi.sup(q)));
            runs.push(InkRun {
                line,
                start,
                lo: lo - grow,
                hi: hi + grow,
            });
        }
    }
    runs
}

impl DrawnMark {
    /// Draws `drawing` on `head` (CT frame) on the side of `template`: the long line in the
    /// plane through the head's centre spanned by superior and the template's side, starting at
    /// the vertex; the short line across it through its `cross_at` point.
    pub fn draw(head: &TriangleMesh, template: &Template, drawing: &MarkDrawing) -> Result<Self> {
        let bvh = Bvh::new(head)?;
        let (lo, hi) = crate::cloud::require_bounds(&head.vertices, "head mesh")?;
        let c = nalgebra::center(&lo, &hi);
        let (s, k) = (Vector3::z(), template.keep);
        // the long line: from the vertex (straight up from the centre) toward `keep`
        let long = surface_curve(&bvh, &c, &s, &k, drawing.long_mm)?;
        let at = point_at_length(&long, drawing.cross_at * drawing.long_mm)?;
        let out = (at - c).normalize();
        let across = nalgebra::Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(out),
            drawing.skew_deg.to_radians(),
        ) * template.thirds;
        let half = 0.5 * drawing.short_mm;
        let mut a = surface_curve(&bvh, &c, &out, &across, half)?;
        let b = surface_curve(&bvh, &c, &out, &-across, half)?;
        a.reverse();
        a.extend(b.into_iter().skip(1));
        let lines = vec![long, a];
        Ok(DrawnMark {
            runs: ink_runs(&lines, 0.5 * drawing.width_mm),
            lines,
            drawing: *drawing,
        })
    }

    /// The two lines, polylines on the skin (CT frame).
    pub fn lines(&self) -> &[Vec<Point3>] {
        &self.lines
    }

    /// Whether a point of the skin (CT frame) is ink.
    pub fn is_ink(&self, p: &Point3) -> bool {
        let r = 0.5 * self.drawing.width_mm;
        self.runs.iter().any(|run| {
            (0..3).all(|k| (run.lo[k]..=run.hi[k]).contains(&p[k]))
                && self.lines[run.line][run.start..]
                    .windows(2)
                    .take(INK_RUN)
                    .any(|w| distance_to_segment(p, &w[0], &w[1]) <= r)
        })
    }
}

/// The skin curve cut by the plane through `c` spanned by `start` and `toward`, from where
/// `start` meets the skin, turning toward `toward`, until `length_mm` of arc.
fn surface_curve(
    bvh: &Bvh,
    c: &Point3,
    start: &Vector3,
    toward: &Vector3,
    length_mm: f64,
) -> Result<Vec<Point3>> {
    let (e0, e1) = (
        start.normalize(),
        (toward - start * start.dot(toward)).normalize(),
    );
    let mut pts: Vec<Point3> = Vec::new();
    let mut arc = 0.0;
    let step = 0.25f64.to_radians();
    let mut theta = 0.0f64;
    while arc < length_mm {
        if theta > std::f64::consts::PI {
            return Err(Error::invalid(
                "mark drawing",
                format!("the head is too small for a {length_mm:.0} mm line"),
            ));
        }
        let d = e0 * theta.cos() + e1 * theta.sin();
        let hit = bvh.ray_cast(c, &d, 1000.0).ok_or_else(|| {
            Error::invalid(
                "head mesh",
                "a ray from the centre left the head: not closed",
            )
        })?;
        if let Some(last) = pts.last() {
            arc += (hit.point - last).norm();
        }
        pts.push(hit.point);
        theta += step;
    }
    Ok(pts)
}

fn point_at_length(line: &[Point3], length: f64) -> Result<Point3> {
    let mut acc = 0.0;
    for w in line.windows(2) {
        let l = (w[1] - w[0]).norm();
        if acc + l >= length {
            return Ok(w[0] + (w[1] - w[0]) * ((length - acc) / l.max(1e-12)));
        }
        acc += l;
    }
    line.last()
        .copied()
        .ok_or_else(|| Error::invalid("mark drawing", "the line is empty (its length must be > 0)"))
}

fn distance_to_segment(p: &Point3, a: &Point3, b: &Point3) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Material of a scene triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    Skin,
    Table,
    Frame,
}

/// What the scene holds besides the head.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SceneParams {
    pub placement: Placement,
    /// Times the bundled scalp is subdivided (2: ≈ 2 mm edges).
    pub subdivisions: usize,
    /// The mark, or none (mark-free registration).
    pub mark: Option<MarkDrawing>,
    /// Which template the mark is drawn on; the position's own when `None`.
    pub mark_template: Option<u8>,
    pub table: bool,
    pub head_frame: bool,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            placement: Placement::new(PatientPosition::Supine),
            subdivisions: 2,
            mark: Some(MarkDrawing::default()),
            mark_template: None,
            table: true,
            head_frame: true,
        }
    }
}

/// The scene in the base frame, with the truth behind it.
pub struct Scene {
    /// Everything, base frame; `materials[f]` says what face `f` is.
    pub mesh: TriangleMesh,
    pub materials: Vec<Material>,
    pub base_from_ct: Pose<Base, Ct>,
    /// The head surface in CT.
    pub head_ct: TriangleMesh,
    pub mark: Option<DrawnMark>,
    pub targets_ct: Vec<Point3>,
    /// Centre of the head's bounding box (base).
    pub head_centre: Point3,
}

impl Scene {
    pub fn build(p: &SceneParams) -> Result<Scene> {
        let mut head = fsaverage_head()?;
        for _ in 0..p.subdivisions {
            head = head.subdivide_midpoint();
        }
        let targets_ct = internal_targets(&head, 13);
        let template = match p.mark_template {
            Some(n) => Template::number(n)?,
            None => p.placement.position.template(),
        };
        let mark = p
            .mark
            .map(|d| DrawnMark::draw(&head, &template, &d))
            .transpose()?;
        let base_from_ct = p.placement.base_from_ct(&head);
        let mut mesh = head.transformed(base_from_ct.iso());
        let mut materials = vec![Material::Skin; mesh.faces.len()];
        let (lo, hi) = crate::cloud::require_bounds(&mesh.vertices, "head mesh")?;
        let head_centre = nalgebra::center(&lo, &hi);
        if p.table {
            let v0 = mesh.vertices.len() as u32;
            for (dx, dy) in [
                (-300.0, -300.0),
                (300.0, -300.0),
                (300.0, 300.0),
                (-300.0, 300.0),
            ] {
                mesh.vertices
                    .push(Point3::new(head_centre.x + dx, head_centre.y + dy, -0.5));
            }
            mesh.faces
                .extend([[v0, v0 + 1, v0 + 2], [v0, v0 + 2, v0 + 3]]);
            materials.extend([Material::Table; 2]);
        }
        if p.head_frame {
            let frame = head_frame(&head_centre, &lo, &hi);
            let v0 = mesh.vertices.len() as u32;
            materials.extend(std::iter::repeat_n(Material::Frame, frame.faces.len()));
            mesh.vertices.extend(frame.vertices);
            mesh.faces
                .extend(frame.faces.iter().map(|f| f.map(|i| i + v0)));
        }
        Ok(Scene {
            mesh,
            materials,
            base_from_ct,
            head_ct: head,
            mark,
            targets_ct,
            head_centre,
        })
    }

    /// Albedo (linear 0..1) of a point of face `face` (base frame).
    /// The scene with the head (its skin faces, the first of the mesh, and its mark) moved by
    /// `motion` (base frame); table and frame stay.
    pub fn with_head_moved(&self, motion: &crate::geometry::Iso3) -> Scene {
        let mut mesh = self.mesh.clone();
        for v in mesh.vertices.iter_mut().take(self.head_ct.vertices.len()) {
            *v = motion * *v;
        }
        Scene {
            mesh,
            materials: self.materials.clone(),
            base_from_ct: Pose::from_iso(motion * self.base_from_ct.iso()),
            head_ct: self.head_ct.clone(),
            mark: self.mark.clone(),
            targets_ct: self.targets_ct.clone(),
            head_centre: motion * self.head_centre,
        }
    }

    pub fn albedo(&self, face: usize, p: &Point3) -> [f64; 3] {
        match self.materials[face] {
            Material::Skin => {
                let q = self.base_from_ct.inverse().transform_point(p);
                match &self.mark {
                    Some(m) if m.is_ink(&q) => m.drawing.colour.map(|c| c as f64 / 255.0),
                    _ => super::rgbd::skin_albedo(&q),
                }
            }
            Material::Table => [0.55, 0.58, 0.62],
            Material::Frame => [0.30, 0.31, 0.33],
        }
    }
}

/// A head-frame-like clutter (base frame): a C-shaped bar around the head at ear level, 30 mm
/// off the skin, its two arms standing on posts from the table, with a pin from the top of each
/// arm reaching toward the skin; 6 mm thick.
fn head_frame(c: &Point3, lo: &Point3, hi: &Point3) -> TriangleMesh {
    let half = (hi - lo) * 0.5;
    let (ry, rz) = (half.y + 30.0, half.z + 30.0);
    let x = c.x - 0.15 * half.x;
    let mut out = TriangleMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
        vertex_normals: None,
    };
    let mut add = |m: TriangleMesh| {
        let v0 = out.vertices.len() as u32;
        out.vertices.extend(m.vertices);
        out.faces.extend(m.faces.iter().map(|f| f.map(|i| i + v0)));
    };
    for side in [1.0, -1.0] {
        // one arm of the C: from above the centre down the side until the table
        let arm: Vec<Point3> = (0..=24)
            .map(|i| {
                let a = std::f64::consts::PI * (-0.1 + 0.6 * i as f64 / 24.0);
                Point3::new(x, c.y + side * ry * a.cos(), c.z - rz * a.sin())
            })
            .take_while(|p| p.z > 2.0)
            .collect();
        if arm.len() < 2 {
            continue;
        }
        add(tube(&arm, 6.0, 10));
        let (top, foot) = (arm[0], arm[arm.len() - 1]);
        add(tube(&[Point3::new(foot.x, foot.y, 0.0), foot], 6.0, 10));
        let pin = Point3::new(top.x, c.y + (top.y - c.y) * 0.85, top.z);
        add(tube(&[top, pin], 3.0, 8));
    }
    out
}

/// A closed-sided tube of `radius` along a polyline (open ends; clutter, not a solid).
fn tube(line: &[Point3], radius: f64, sides: usize) -> TriangleMesh {
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    for (i, p) in line.iter().enumerate() {
        let t = if i + 1 < line.len() {
            line[i + 1] - p
        } else {
            p - line[i - 1]
        }
        .normalize();
        let (u, v) = crate::geometry::tangent_basis(&t);
        for k in 0..sides {
            let a = 2.0 * std::f64::consts::PI * k as f64 / sides as f64;
            vertices.push(p + (u * a.cos() + v * a.sin()) * radius);
        }
    }
    for i in 0..line.len().saturating_sub(1) {
        for k in 0..sides {
            let a = (i * sides + k) as u32;
            let b = (i * sides + (k + 1) % sides) as u32;
            let (c, d) = (a + sides as u32, b + sides as u32);
            faces.extend([[a, b, d], [a, d, c]]);
        }
    }
    TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
    }
}

/// Labels of the points of a [`capture_points`] cloud.
pub const LABEL_HEAD: i32 = 0;
pub const LABEL_TABLE: i32 = 1;
pub const LABEL_FRAME: i32 = 2;
pub const LABEL_OUTLIER: i32 = 3;

/// How the point-level capture samples the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PointCaptureParams {
    /// Surface points drawn per mm² before the visibility test.
    pub density_per_mm2: f64,
    /// Isotropic Gaussian noise (mm).
    pub noise_mm: f64,
    /// Uniform outliers in the scene's box, as a share of the points.
    pub outlier_fraction: f64,
    /// Viewpoints on the capture arcs a point must be seen from (any one).
    pub views: usize,
    pub distance_mm: f64,
    pub seed: u64,
}

impl Default for PointCaptureParams {
    fn default() -> Self {
        PointCaptureParams {
            density_per_mm2: 0.6,
            noise_mm: 0.3,
            outlier_fraction: 0.01,
            views: 20,
            distance_mm: 350.0,
            seed: 1,
        }
    }
}

/// What a fused reconstruction of the scene would be, without rendering: points on every
/// surface seen unoccluded from at least one viewpoint on the capture arcs (within 78° of the
/// view direction), coloured by the scene, with noise and outliers; labelled head / table /
/// frame / outlier. Base frame. Deterministic in the seed.
pub fn capture_points(scene: &Scene, p: &PointCaptureParams) -> Result<PointCloud> {
    let bvh = Bvh::new(&scene.mesh)?;
    let views = super::rgbd::arc_views(&scene.head_centre, p.distance_mm, p.views);
    // only the table near the head is in view
    let near = |q: &Point3| (q - scene.head_centre).xy().norm() < 200.0;
    let n = (scene.mesh.area() * p.density_per_mm2) as usize;
    let (samples, face_of) = scene.mesh.sample_surface_faces(n.max(1), p.seed)?;
    let normals = samples
        .normals
        .as_ref()
        .ok_or_else(|| Error::invalid("surface sample", "has no normals"))?;
    let candidates: Vec<bool> = samples.points.iter().map(near).collect();
    let seen = seen_from(
        &scene.mesh,
        &bvh,
        &views,
        &samples.points,
        normals,
        &candidates,
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x5eed);
    let noise = super::gaussian("noise_mm", p.noise_mm)?;
    let (mut colors, mut labels) = (Vec::new(), Vec::new());
    let mut cloud = PointCloud::default();
    for i in (0..samples.len()).filter(|&i| seen[i]) {
        let (q, f) = (samples.points[i], face_of[i]);
        let jitter = Vector3::new(
            noise.sample(&mut rng),
            noise.sample(&mut rng),
            noise.sample(&mut rng),
        );
        let col = scene
            .albedo(f, &q)
            .map(|a| (a * 255.0).round().clamp(0.0, 255.0) as u8);
        let label = match scene.materials[f] {
            Material::Skin => LABEL_HEAD,
            Material::Table => LABEL_TABLE,
            Material::Frame => LABEL_FRAME,
        };
        cloud.points.push(
            q + if p.noise_mm > 0.0 {
                jitter
            } else {
                Vector3::zeros()
            },
        );
        colors.push(col);
        labels.push(label);
    }
    let (lo, hi) = crate::cloud::bounds(&cloud.points)
        .ok_or_else(|| Error::invalid("scene", "no surface is seen from the viewpoints"))?;
    let outliers = (p.outlier_fraction * cloud.len() as f64).round() as usize;
    for _ in 0..outliers {
        let q = Point3::new(
            rng.random_range(lo.x..=hi.x),
            rng.random_range(lo.y..=hi.y),
            rng.random_range(lo.z..=hi.z),
        );
        cloud.points.push(q);
        colors.push([rng.random(), rng.random(), rng.random()]);
        labels.push(LABEL_OUTLIER);
    }
    cloud.colors = Some(colors);
    cloud.labels = Some(labels);
    Ok(cloud)
}

/// Which of the surface points (with their normals) are seen from any of the views: facing it
/// (within 78° of its normal) with nothing in between; only the `candidates` are tested.
fn seen_from(
    mesh: &TriangleMesh,
    bvh: &Bvh,
    views: &[Pose<Base, Cam>],
    points: &[Point3],
    normals: &[Vector3],
    candidates: &[bool],
) -> Result<Vec<bool>> {
    // nothing between the sample at `q` and the eye `dist` along `dir`, from the sample's side
    let clear_from_sample = |q: &Point3, dir: &Vector3, dist: f64| {
        bvh.ray_cast(&(q + dir * 0.05), dir, dist)
            .is_none_or(|h| h.t >= dist - 0.1)
    };
    // each eye tests its samples at once from its own side (the first surface each ray from
    // the eye meets), the same segment: clear if that surface is within 0.05 mm of the sample
    let mut seen = vec![false; points.len()];
    for view in views {
        let eye = Point3::from(view.iso().translation.vector);
        let eye_from_base = view.iso().inverse();
        let todo: Vec<(usize, f64, Vector3)> = (0..points.len())
            .into_par_iter()
            .filter(|&i| !seen[i] && candidates[i])
            .filter_map(|i| {
                let d = eye - points[i];
                let dist = d.norm();
                let dir = d / dist;
                // facing the camera
                (dir.dot(&normals[i]).abs() > 0.2).then_some((i, dist, dir))
            })
            .collect();
        // rays from the eye in its frame; one it cannot bin (beside or behind it) is tested
        // from the sample
        let (front, beside): (Vec<_>, Vec<_>) = todo
            .iter()
            .map(|&(i, dist, dir)| (i, dist, dir, eye_from_base.transform_vector(&-dir)))
            .partition(|t| t.3.z > 1e-6);
        let rays: Vec<Vector3> = front.iter().map(|t| t.3).collect();
        let far = front.iter().fold(0.0f64, |m, t| m.max(t.1)) + 1.0;
        let hits = crate::mesh::raster::first_hits(mesh, view.iso(), &rays, far)?;
        let clear: Vec<(usize, bool)> = front
            .par_iter()
            .zip(&hits)
            .map(|(&(i, dist, dir, _), hit)| {
                let q = points[i];
                let ok = match hit {
                    None => true,
                    // a surface at the eye itself hides what the segment test sees
                    Some(h) if h.t <= 0.05 => clear_from_sample(&q, &dir, dist),
                    Some(h) => h.t >= dist - 0.05,
                };
                (i, ok)
            })
            .chain(
                beside
                    .par_iter()
                    .map(|&(i, dist, dir, _)| (i, clear_from_sample(&points[i], &dir, dist))),
            )
            .collect();
        for (i, ok) in clear {
            seen[i] |= ok;
        }
    }
    Ok(seen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_an_eye_sees_is_what_ray_casting_from_the_samples_finds() {
        let scene = Scene::build(&SceneParams::default()).unwrap();
        let bvh = Bvh::new(&scene.mesh).unwrap();
        let views = super::super::rgbd::arc_views(&scene.head_centre, 350.0, 6);
        let (samples, _) = scene.mesh.sample_surface_faces(20_000, 3).unwrap();
        let normals = samples.normals.as_ref().unwrap();
        let all = vec![true; samples.len()];
        let seen = seen_from(&scene.mesh, &bvh, &views, &samples.points, normals, &all).unwrap();
        let want: Vec<bool> = samples
            .points
            .par_iter()
            .zip(normals)
            .map(|(q, nq)| {
                views.iter().any(|v| {
                    let d = Point3::from(v.iso().translation.vector) - q;
                    let (dist, dir) = (d.norm(), d.normalize());
                    dir.dot(nq).abs() > 0.2
                        && bvh
                            .ray_cast(&(q + dir * 0.05), &dir, dist)
                            .is_none_or(|h| h.t >= dist - 0.1)
                })
            })
            .collect();
        let differ = seen.iter().zip(&want).filter(|(a, b)| a != b).count();
        let n_seen = want.iter().filter(|&&w| w).count();
        // the same segment from its two ends: only a ray grazing an edge may differ
        assert!(n_seen > samples.len() / 4, "{n_seen}");
        assert!(differ * 2000 < n_seen, "{differ} of {n_seen}");
    }

    #[test]
    fn placements_put_the_up_side_up_and_the_head_on_the_table() {
        let head = fsaverage_head().unwrap();
        for pl in Placement::table1() {
            let t = pl.base_from_ct(&head);
            let up = t.transform_vector(&pl.position.up_ct());
            let expect = if pl.roll_deg == 0.0 { 0.999 } else { 0.7 };
            assert!(up.z > expect, "{pl:?}: {up}");
            let lowest = head
                .vertices
                .iter()
                .map(|v| t.transform_point(v).z)
                .fold(f64::INFINITY, f64::min);
            assert!(lowest.abs() < 1e-9);
            // a proper rotation
            assert!(
                (t.iso().rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-9
            );
        }
    }

    #[test]
    fn the_drawn_cross_has_the_asked_lengths_on_the_template_side() {
        let head = fsaverage_head().unwrap().subdivide_midpoint();
        for n in 1..=4u8 {
            let t = Template::number(n).unwrap();
            let m = DrawnMark::draw(&head, &t, &MarkDrawing::default()).unwrap();
            let len = |l: &[Point3]| l.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
            assert!((len(&m.lines[0]) - 100.0).abs() < 2.0);
            assert!((len(&m.lines[1]) - 50.0).abs() < 3.0);
            let (lo, hi) = crate::cloud::bounds(&head.vertices).unwrap();
            let c = nalgebra::center(&lo, &hi);
            let end = m.lines[0].last().unwrap();
            assert!((end - c).dot(&t.keep) > 40.0, "{n}: {end}");
            assert!(m.is_ink(&m.lines[1][3]) && !m.is_ink(&(c + Vector3::z() * 0.0)));
        }
    }

    #[test]
    fn the_point_capture_sees_head_mark_table_and_frame() {
        let scene = Scene::build(&SceneParams::default()).unwrap();
        let cloud = capture_points(
            &scene,
            &PointCaptureParams {
                density_per_mm2: 0.2,
                ..Default::default()
            },
        )
        .unwrap();
        let labels = cloud.labels.as_ref().unwrap();
        let count = |l: i32| labels.iter().filter(|&&x| x == l).count();
        assert!(count(LABEL_HEAD) > 5000, "{}", count(LABEL_HEAD));
        assert!(count(LABEL_TABLE) > 1000 && count(LABEL_FRAME) > 100);
        let violet = crate::register::mark::MarkColour::default();
        let ink = cloud
            .colors
            .as_ref()
            .unwrap()
            .iter()
            .filter(|c| violet.matches(**c))
            .count();
        assert!(ink > 100, "{ink}");
        // the back of the head (on the table) is not seen
        let back = scene
            .base_from_ct
            .transform_point(&Point3::new(0.0, 90.0, 30.0));
        let tree = crate::cloud::KdTree::new(&cloud.points).unwrap();
        assert!(tree.nearest_within(&back, 20.0).is_none());
    }
}
