//! `camreg._camreg`: the library's registration, cloud, CT and calibration calls for Python
//! (pyo3 + rust-numpy). `camreg/__init__.py` wraps it: it turns array-likes into float64 arrays
//! and paths into strings; everything else (shapes, NaNs, ranges) is checked here.
//!
//! Arrays are N×3 float64 in mm, transforms 4×4 float64 (`T_a_b` maps frame-b points into
//! frame a). Bad input raises `ValueError`, a missing file `FileNotFoundError`, other I/O
//! `OSError`, a numerical step that failed `RuntimeError`, each with camreg's message. The
//! calls that compute release the GIL.

use std::path::PathBuf;

use nalgebra::Matrix4;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use camreg::cloud::normals::{estimate_normals as normals_of, Orientation};
use camreg::cloud::ransac::{ransac, Plane, RansacParams};
use camreg::cloud::PointCloud;
use camreg::geometry::{Iso3, Point3, Vector3};
use camreg::io::Unit;
use camreg::register::{
    CloudTarget, IcpParams, KernelName, MeshTarget, Method, Registration as Reg, Target,
};

/// camreg's error as the Python exception that fits it.
fn py_err(e: camreg::Error) -> PyErr {
    use camreg::Error as E;
    let msg = e.to_string();
    match &e {
        E::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        E::Io { .. } => PyOSError::new_err(msg),
        E::OutputExists { .. } => PyFileExistsError::new_err(msg),
        E::Numerical { .. } => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

fn value_err(what: &str, message: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {message}"))
}

/// The rows of an N×3 array; any other shape is refused, naming `what` and `expected`.
fn rows3<T: numpy::Element + Copy>(
    a: &PyReadonlyArrayDyn<'_, T>,
    what: &str,
    expected: &str,
) -> PyResult<Vec<[T; 3]>> {
    let v = a.as_array();
    let shape = v.shape();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_err(
            what,
            format!("expected {expected}, got shape {shape:?}"),
        ));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// An N×3 array as points (mm): at least `min` rows, every coordinate finite.
fn points(a: &PyReadonlyArrayDyn<'_, f64>, what: &str, min: usize) -> PyResult<Vec<Point3>> {
    let pts: Vec<Point3> = rows3(a, what, "an N×3 array (mm)")?
        .into_iter()
        .map(Point3::from)
        .collect();
    camreg::cloud::check_points(&pts, what, min).map_err(py_err)?;
    Ok(pts)
}

/// An N×3 array of unit normals matching `n` points, taken as they are (as the CLI takes a
/// file's); a length off 1 by more than 10⁻³ is refused rather than silently rescaling the
/// point-to-plane residuals.
fn normals(a: &PyReadonlyArrayDyn<'_, f64>, what: &str, n: usize) -> PyResult<Vec<Vector3>> {
    let vs: Vec<Vector3> = points(a, what, 0)?.iter().map(|p| p.coords).collect();
    if vs.len() != n {
        return Err(value_err(
            what,
            format!("{} normals for {n} points", vs.len()),
        ));
    }
    match vs.iter().position(|v| (v.norm() - 1.0).abs() > 1e-3) {
        Some(i) => Err(value_err(
            what,
            format!(
                "normal {i} has length {:.6}; expected unit normals",
                vs[i].norm()
            ),
        )),
        None => Ok(vs),
    }
}

/// An N×3 array of vertex indices, each below `vertices`.
fn triangles(
    a: &PyReadonlyArrayDyn<'_, i64>,
    what: &str,
    vertices: usize,
) -> PyResult<Vec<[u32; 3]>> {
    rows3(a, what, "an M×3 array of vertex indices")?
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let mut f = [0u32; 3];
            for (k, &x) in r.iter().enumerate() {
                if x < 0 || x as usize >= vertices {
                    return Err(value_err(
                        what,
                        format!("triangle {i} names vertex {x}, there are {vertices}"),
                    ));
                }
                f[k] = x as u32;
            }
            Ok(f)
        })
        .collect()
}

/// A 4×4 array as a rigid transform (checked as a file's would be).
fn transform(a: &PyReadonlyArrayDyn<'_, f64>, what: &str) -> PyResult<Iso3> {
    let v = a.as_array();
    if v.shape() != [4, 4] {
        return Err(value_err(
            what,
            format!("expected a 4×4 matrix, got shape {:?}", v.shape()),
        ));
    }
    let m = Matrix4::from_fn(|i, j| v[[i, j]]);
    camreg::geometry::pose::iso_from_matrix(&m, what).map_err(py_err)
}

fn matrix<'py>(py: Python<'py>, t: &Iso3) -> Bound<'py, PyArray2<f64>> {
    let rows = camreg::io::json::iso_rows(t);
    Array2::from_shape_fn((4, 4), |(i, j)| rows[i][j]).into_pyarray(py)
}

fn point_array<'py>(py: Python<'py>, pts: &[Point3]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((pts.len(), 3), |(i, j)| pts[i][j]).into_pyarray(py)
}

fn vector_array<'py>(py: Python<'py>, vs: &[Vector3]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((vs.len(), 3), |(i, j)| vs[i][j]).into_pyarray(py)
}

fn unit(s: &str) -> PyResult<Unit> {
    choice(s, "unit")
}

/// A choice's name (`point-to-plane`, `supine`, …, ASCII case ignored) as the value it names.
fn choice<T: camreg::choice::Choice>(s: &str, what: &str) -> PyResult<T> {
    camreg::choice::parse(s, what).map_err(|e| match e {
        camreg::Error::InvalidInput { message, .. } => value_err(what, message),
        e => value_err(what, e),
    })
}

/// JSON as Python objects; every `T_*` 4×4 matrix becomes a numpy array.
fn to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value as V;
    Ok(match v {
        V::Null => py.None().into_bound(py),
        V::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        V::Number(n) => match n.as_i64() {
            Some(i) => i.into_pyobject(py)?.into_any(),
            None => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        V::String(s) => s.into_pyobject(py)?.into_any(),
        V::Array(a) => PyList::new(
            py,
            a.iter()
                .map(|x| to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?,
        )?
        .into_any(),
        V::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                let item = match (k.starts_with("T_"), camreg::io::json::iso_from_value(x, k)) {
                    (true, Ok(t)) => matrix(py, &t).into_any(),
                    _ => to_py(py, x)?,
                };
                d.set_item(k, item)?;
            }
            d.into_any()
        }
    })
}

/// The quality of a registration: `T_target_source` and how good it is.
#[pyclass(module = "camreg", frozen, get_all)]
#[allow(non_snake_case)]
struct Registration {
    /// Maps source points into the target frame (4×4, mm).
    T_target_source: Py<PyArray2<f64>>,
    /// Share of the source points with a target partner within `max_correspondence_mm`.
    fitness: f64,
    /// RMS distance of those pairs (mm).
    inlier_rmse_mm: f64,
    /// Source points with a partner at the end.
    correspondences: usize,
    iterations: usize,
    converged: bool,
    /// The normal equations were rank-deficient in some direction (sliding surfaces).
    degenerate: bool,
    /// "ok", "not_converged", "low_overlap" or "suspicious".
    verdict: String,
    max_correspondence_mm: f64,
    /// Inlier RMSE per iteration (mm).
    rmse_history_mm: Vec<f64>,
}

#[pymethods]
impl Registration {
    fn __repr__(&self) -> String {
        format!(
            "Registration(verdict={:?}, fitness={:.4}, inlier_rmse_mm={:.4}, iterations={}, converged={})",
            self.verdict,
            self.fitness,
            self.inlier_rmse_mm,
            self.iterations,
            if self.converged { "True" } else { "False" }
        )
    }
}

impl Registration {
    fn of(py: Python<'_>, r: &Reg) -> PyResult<Self> {
        Ok(Registration {
            T_target_source: matrix(py, &r.target_from_source).unbind(),
            fitness: r.fitness,
            inlier_rmse_mm: r.inlier_rmse_mm,
            correspondences: r.correspondences,
            iterations: r.iterations,
            converged: r.converged,
            degenerate: r.degenerate,
            verdict: r.verdict.as_str().to_string(),
            max_correspondence_mm: r.max_correspondence_mm,
            rmse_history_mm: r.rmse_history_mm.clone(),
        })
    }
}

#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (source, target, init=None, method="point-to-plane", max_correspondence_mm=10.0,
    target_normals=None, target_triangles=None, rejection_factor=2.5, kernel="none",
    kernel_scale_mm=1.0, max_iterations=50, normals_k=20))]
fn align(
    py: Python<'_>,
    source: PyReadonlyArrayDyn<'_, f64>,
    target: PyReadonlyArrayDyn<'_, f64>,
    init: Option<PyReadonlyArrayDyn<'_, f64>>,
    method: &str,
    max_correspondence_mm: f64,
    target_normals: Option<PyReadonlyArrayDyn<'_, f64>>,
    target_triangles: Option<PyReadonlyArrayDyn<'_, i64>>,
    rejection_factor: f64,
    kernel: &str,
    kernel_scale_mm: f64,
    max_iterations: usize,
    normals_k: usize,
) -> PyResult<Registration> {
    let method: Method = choice(method, "method")?;
    let src = points(&source, "source", 1)?;
    let tgt = points(&target, "target", 1)?;
    let init = match &init {
        Some(a) => transform(a, "init")?,
        None => Iso3::identity(),
    };
    let kernel: KernelName = choice(kernel, "kernel")?;
    let params = IcpParams::with_options(
        method,
        max_correspondence_mm,
        rejection_factor,
        kernel.with_scale(kernel_scale_mm),
        max_iterations,
    );
    let faces = target_triangles
        .as_ref()
        .map(|t| triangles(t, "target_triangles", tgt.len()))
        .transpose()?;
    let given_normals = match (&target_normals, &faces) {
        (Some(_), Some(_)) => {
            return Err(value_err(
                "target_normals",
                "a mesh target (target_triangles) uses its face normals; pass one or the other",
            ))
        }
        (Some(n), None) => Some(normals(n, "target_normals", tgt.len())?),
        _ => None,
    };
    let r = py
        .detach(move || -> camreg::Result<Reg> {
            let target: Box<dyn Target> = match faces {
                Some(faces) => Box::new(MeshTarget::new(&camreg::mesh::TriangleMesh {
                    vertices: tgt,
                    faces,
                    vertex_normals: None,
                })?),
                None => {
                    let mut c = PointCloud::from_points(tgt);
                    c.normals = match given_normals {
                        Some(n) => Some(n),
                        None if method == Method::PointToPlane => {
                            Some(normals_of(&c, normals_k, Orientation::None)?)
                        }
                        None => None,
                    };
                    Box::new(CloudTarget::new(&c)?)
                }
            };
            camreg::register::icp(&src, target.as_ref(), &init, &params)
        })
        .map_err(py_err)?;
    Registration::of(py, &r)
}

/// The cloud argument of `register`: an array in base mm, or a path (a cloud file, or a
/// capture folder reconstructed first).
#[derive(FromPyObject)]
enum CloudArg<'py> {
    Array(PyReadonlyArrayDyn<'py, f64>),
    Path(PathBuf),
}

/// The targets argument of `register`: a CSV / `.mrk.json` file or an N×3 array (CT, LPS mm).
#[derive(FromPyObject)]
enum TargetsArg<'py> {
    Array(PyReadonlyArrayDyn<'py, f64>),
    Path(PathBuf),
}

#[allow(clippy::too_many_arguments)]
#[pyfunction]
#[pyo3(signature = (cloud, colors, ct, position=None, coarse="auto", targets=None, *,
    normals=None, template=None, mark_colour="violet", seed=0, skin_threshold=-500.0, max_tre_mm=2.0,
    manifest=None, unit="mm", quiet=true))]
fn register<'py>(
    py: Python<'py>,
    cloud: CloudArg<'py>,
    colors: Option<PyReadonlyArrayDyn<'py, u8>>,
    ct: PathBuf,
    position: Option<&str>,
    coarse: &str,
    targets: Option<TargetsArg<'py>>,
    normals: Option<PyReadonlyArrayDyn<'py, f64>>,
    template: Option<u8>,
    mark_colour: &str,
    seed: u64,
    skin_threshold: f32,
    max_tre_mm: f64,
    manifest: Option<PathBuf>,
    unit: &str,
    quiet: bool,
) -> PyResult<Bound<'py, PyAny>> {
    use camreg::register::mark::{MarkColour, MarkParams};
    use camreg::register::pipeline::PipelineParams;
    use camreg::register::run::{self, Scan};
    let unit = self::unit(unit)?;
    run::check_max_tre_mm(max_tre_mm).map_err(py_err)?;
    if template.is_some_and(|t| !(1..=4).contains(&t)) {
        return Err(value_err("template", "must be 1, 2, 3 or 4"));
    }
    let pp = PipelineParams {
        seed,
        coarse: choice(coarse, "coarse")?,
        position: position.map(|p| choice(p, "position")).transpose()?,
        template,
        mark: MarkParams {
            colour: MarkColour::parse(mark_colour).map_err(py_err)?,
            ..Default::default()
        },
        ..Default::default()
    };
    enum Source {
        Cloud(PointCloud),
        File(PathBuf),
        Capture(PathBuf),
    }
    let source = match cloud {
        CloudArg::Array(a) => {
            let mut c = PointCloud::from_points(points(&a, "cloud", 1)?);
            if let Some(col) = &colors {
                let v = col.as_array();
                if v.shape() != [c.len(), 3] {
                    return Err(value_err(
                        "colors",
                        format!(
                            "expected {}×3 uint8 RGB, got shape {:?}",
                            c.len(),
                            v.shape()
                        ),
                    ));
                }
                c.colors = Some(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect());
            }
            if let Some(n) = &normals {
                c.normals = Some(self::normals(n, "normals", c.len())?);
            }
            Source::Cloud(c)
        }
        CloudArg::Path(p) if colors.is_some() || normals.is_some() => {
            return Err(value_err(
                if colors.is_some() {
                    "colors"
                } else {
                    "normals"
                },
                format!(
                    "{}: a cloud read from a file brings its own colours and normals",
                    p.display()
                ),
            ))
        }
        CloudArg::Path(p) if p.is_dir() => Source::Capture(p),
        CloudArg::Path(p) => Source::File(p),
    };
    let named = match targets {
        None => None,
        Some(TargetsArg::Path(p)) => Some(camreg::io::points::read_points(&p).map_err(py_err)?),
        Some(TargetsArg::Array(a)) => {
            Some(camreg::io::points::numbered(&points(&a, "targets", 1)?))
        }
    };
    let value = py
        .detach(move || -> camreg::Result<serde_json::Value> {
            let scan = match source {
                Source::Cloud(c) => Scan::of_cloud(c),
                Source::File(p) => Scan::of_cloud(camreg::io::read_cloud(&p, unit)?),
                Source::Capture(p) => Scan::of_capture(&p, quiet, &pp.mark.colour)?,
            };
            let scan = match &manifest {
                Some(m) => scan.with_manifest(m)?,
                None => scan,
            };
            let skin = camreg::ct::skin::read_skin(&ct, skin_threshold)?;
            let o = run::register(&scan, &skin, named.as_deref(), &pp, max_tre_mm)?;
            Ok(run::result_json(
                &o,
                serde_json::json!({"reconstruct_s": scan.reconstruct_s, "ct": ct.display().to_string()}),
            ))
        })
        .map_err(py_err)?;
    to_py(py, &value)
}

/// A cloud file as a dict: `points` (N×3 mm) and, when the file has them, `normals`,
/// `colors` (N×3 uint8) and further scalars by name.
#[pyfunction]
#[pyo3(signature = (path, unit="mm"))]
fn read_cloud<'py>(py: Python<'py>, path: PathBuf, unit: &str) -> PyResult<Bound<'py, PyDict>> {
    let unit = self::unit(unit)?;
    let c = py
        .detach(|| camreg::io::read_cloud(&path, unit))
        .map_err(py_err)?;
    cloud_dict(py, &c)
}

fn cloud_dict<'py>(py: Python<'py>, c: &PointCloud) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("points", point_array(py, &c.points))?;
    d.set_item("normals", c.normals.as_deref().map(|n| vector_array(py, n)))?;
    d.set_item(
        "colors",
        c.colors
            .as_ref()
            .map(|cs| Array2::from_shape_fn((cs.len(), 3), |(i, j)| cs[i][j]).into_pyarray(py)),
    )?;
    let scalars = PyDict::new(py);
    for (name, v) in &c.scalars {
        scalars.set_item(name, v.clone().into_pyarray(py))?;
    }
    d.set_item("scalars", scalars)?;
    Ok(d)
}

/// A CT or MR volume: `(data, affine)`, `data[k, j, i]` (C order, i fastest) as float32 and
/// `affine` the 4×4 that maps `(i, j, k, 1)` to LPS mm.
#[pyfunction]
fn read_volume<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let v = py
        .detach(|| camreg::ct::read_volume(&path))
        .map_err(py_err)?;
    let [nx, ny, nz] = v.dims;
    let m = v.direction * nalgebra::Matrix3::from_diagonal(&Vector3::from(v.spacing_mm));
    let origin = v.origin_lps;
    let data = Array3::from_shape_vec((nz, ny, nx), v.data)
        .map_err(|e| value_err(&path.display().to_string(), e))?;
    let affine = Array2::from_shape_fn((4, 4), |(i, j)| match (i, j) {
        (3, 3) => 1.0,
        (3, _) => 0.0,
        (_, 3) => origin[i],
        _ => m[(i, j)],
    });
    (data.into_pyarray(py), affine.into_pyarray(py))
        .into_pyobject(py)
        .map(|t| t.into_any())
}

/// The CT skin as `(vertices N×3 LPS mm, triangles M×3)`: a mesh file as it is, a volume
/// through camreg's skin extraction at `threshold` (HU).
#[pyfunction]
#[pyo3(signature = (path, threshold=-500.0))]
fn ct_skin<'py>(py: Python<'py>, path: PathBuf, threshold: f32) -> PyResult<Bound<'py, PyAny>> {
    let m = py
        .detach(|| camreg::ct::skin::read_skin(&path, threshold))
        .map_err(py_err)?;
    let faces = Array2::from_shape_fn((m.faces.len(), 3), |(i, j)| i64::from(m.faces[i][j]));
    (point_array(py, &m.vertices), faces.into_pyarray(py))
        .into_pyobject(py)
        .map(|t| t.into_any())
}

/// One centroid per occupied `leaf_mm` cube (N×3 in, M×3 out, deterministic order).
#[pyfunction]
fn downsample<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    leaf_mm: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = PointCloud::from_points(self::points(&points, "points", 1)?);
    let d = py
        .detach(|| camreg::cloud::downsample::leaf_centroids(&c, leaf_mm))
        .map_err(py_err)?;
    Ok(point_array(py, &d.points))
}

/// Unit normals by PCA of the `k` nearest neighbours, oriented toward `viewpoint` (3 mm
/// coordinates), away from the centroid (`outward=True`) or left as PCA gives them.
#[pyfunction]
#[pyo3(signature = (points, k=20, viewpoint=None, outward=false))]
fn estimate_normals<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    k: usize,
    viewpoint: Option<[f64; 3]>,
    outward: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = PointCloud::from_points(self::points(&points, "points", 3)?);
    let orientation = match (viewpoint, outward) {
        (Some(_), true) => {
            return Err(value_err(
                "viewpoint",
                "orient toward a viewpoint or outward, not both",
            ))
        }
        (Some(v), false) => {
            let p = Point3::from(v);
            camreg::cloud::check_points(&[p], "viewpoint", 1).map_err(py_err)?;
            Orientation::TowardViewpoint(p)
        }
        (None, true) => Orientation::Outward,
        (None, false) => Orientation::None,
    };
    let n = py
        .detach(|| normals_of(&c, k, orientation))
        .map_err(py_err)?;
    Ok(vector_array(py, &n))
}

/// RANSAC plane: `(normal, d, inliers)` with `normal · p + d = 0` (unit normal, d in mm) and
/// the inlier indices ascending.
#[pyfunction]
#[pyo3(signature = (points, threshold_mm=1.0, iterations=1000, seed=0))]
fn segment_plane<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    threshold_mm: f64,
    iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let pts = self::points(&points, "points", 3)?;
    let p = RansacParams {
        threshold_mm,
        iterations,
        seed,
    };
    let fit = py.detach(|| ransac::<Plane>(&pts, &p)).map_err(py_err)?;
    let inliers: Vec<i64> = fit.inliers.iter().map(|&i| i as i64).collect();
    let n = fit.model.normal;
    (
        numpy::ndarray::arr1(&[n.x, n.y, n.z]).into_pyarray(py),
        fit.model.d,
        inliers.into_pyarray(py),
    )
        .into_pyobject(py)
        .map(|t| t.into_any())
}

/// Poses as N×4×4.
fn poses(a: &PyReadonlyArrayDyn<'_, f64>, what: &str) -> PyResult<Vec<Iso3>> {
    let v = a.as_array();
    let shape = v.shape();
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(value_err(
            what,
            format!("expected an N×4×4 array of poses, got shape {shape:?}"),
        ));
    }
    (0..shape[0])
        .map(|i| {
            let m = Matrix4::from_fn(|r, c| v[[i, r, c]]);
            camreg::geometry::pose::iso_from_matrix(&m, &format!("{what}[{i}]")).map_err(py_err)
        })
        .collect()
}

/// Hand-eye calibration `AX = XB` from flange poses and board poses (N×4×4 each): every
/// classic solver, compared, with residuals and a verdict; the same dict `camreg calibrate
/// hand-eye --robot-poses … --target-poses …` writes. `method` names the solver whose
/// `T_flange_cam` is returned (default: the recommended one).
#[pyfunction]
#[pyo3(signature = (T_base_flange, T_cam_target, method=None))]
#[allow(non_snake_case)]
fn calibrate_hand_eye<'py>(
    py: Python<'py>,
    T_base_flange: PyReadonlyArrayDyn<'py, f64>,
    T_cam_target: PyReadonlyArrayDyn<'py, f64>,
    method: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    use camreg::calib::handeye;
    let robot = poses(&T_base_flange, "T_base_flange")?;
    let target = poses(&T_cam_target, "T_cam_target")?;
    if let Some(m) = method {
        if !handeye::Method::ALL.iter().any(|k| k.name() == m) {
            let names: Vec<&str> = handeye::Method::ALL.iter().map(|k| k.name()).collect();
            return Err(value_err(
                "method",
                format!("{m:?}: expected one of {}", names.join(", ")),
            ));
        }
    }
    let r = py
        .detach(|| handeye::calibrate_poses(&robot, &target))
        .map_err(py_err)?;
    let mut v = r.to_json().map_err(py_err)?;
    if let Some(m) = method {
        let chosen = r.methods.iter().find(|(name, _)| name == m);
        match chosen {
            Some((_, Ok(res))) => {
                v["T_flange_cam"] =
                    serde_json::json!(camreg::io::json::iso_rows(&res.flange_from_cam));
                v["recommended"] = serde_json::json!(m);
            }
            Some((_, Err(e))) => {
                return Err(PyRuntimeError::new_err(format!("hand-eye method {m}: {e}")))
            }
            None => return Err(value_err("method", format!("{m} did not run"))),
        }
    }
    to_py(py, &v)
}

#[pymodule]
fn _camreg(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Registration>()?;
    m.add_function(wrap_pyfunction!(align, m)?)?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(read_volume, m)?)?;
    m.add_function(wrap_pyfunction!(ct_skin, m)?)?;
    m.add_function(wrap_pyfunction!(downsample, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_normals, m)?)?;
    m.add_function(wrap_pyfunction!(segment_plane, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_hand_eye, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
