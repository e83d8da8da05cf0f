//! Files 3D Slicer opens as they are: an ITK transform (`.tfm`), a markups point list
//! (`.mrk.json`), VTK XML PolyData models (`.vtp`) and the scene that ties them together
//! (`scene.mrml`: the models and targets with their display and storage nodes, the moving ones
//! under the transform). Written here because they are small text formats and no crate writes
//! them.
//!
//! Frames: Slicer stores images, transforms, markups and (since 4.11) models in LPS, and camreg's
//! CT frame is LPS already, so coordinates are written as they are (mm) and labelled LPS. The
//! robot's base frame is written the same way: in Slicer the base frame is the scene's world,
//! and the CT sits under the registration transform.
//!
//! ITK's convention is the resampling one: an ITK transform maps points of the fixed (parent)
//! space into the moving (child) space. Slicer reads a `.tfm` as its node's transform *from*
//! parent, so a CT placed under the transform `T_ct_base` (base → CT) is shown at
//! `T_base_ct · p_ct` in the base frame, where the registration puts it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::geometry::{Iso3, Point3};
use crate::{Error, Result};

/// A model to write: a mesh when `faces` is not empty, else a cloud (a vertex cell a point).
pub struct Model<'a> {
    /// File name in the folder (`.vtp`).
    pub file: &'a str,
    pub points: &'a [Point3],
    pub faces: &'a [[u32; 3]],
    /// A point scalar (name, one value a point).
    pub scalar: Option<(&'a str, &'a [f64])>,
}

/// A registration as Slicer files: the transform from the scene's world (the fixed frame, e.g.
/// the robot base) into the moving model's frame (e.g. the CT), the models and the targets.
pub struct SlicerFolder<'a> {
    /// File name of the transform (`.tfm`), e.g. `T_ct_base.tfm`.
    pub transform_file: &'a str,
    /// World (fixed) → moving frame: what Slicer places the moving models under.
    pub t_moving_world: &'a Iso3,
    /// Models in the moving frame (to go under the transform) and in the world.
    pub moving: Vec<Model<'a>>,
    pub world: Vec<Model<'a>>,
    /// Named targets in the moving frame, as `targets.mrk.json`; none writes no markups.
    pub targets_moving: &'a [(String, Point3)],
}

/// The file names `register --slicer` uses.
pub const TRANSFORM_FILE: &str = "T_ct_base.tfm";
pub const SKIN_FILE: &str = "ct_skin.vtp";
pub const CLOUD_FILE: &str = "cloud.vtp";
pub const TARGETS_FILE: &str = "targets.mrk.json";
/// The scene file that opens the folder in Slicer.
pub const SCENE_FILE: &str = "scene.mrml";
/// The registered cloud's point scalar: each point's distance to the CT skin (mm).
pub const DISTANCE_SCALAR: &str = "distance_to_skin_mm";

/// Writes `f` into `dir` (made if missing): the transform, every model and the targets when
/// there are some. Existing files are not replaced unless `force`; inside
/// [`super::all_or_nothing`] they are written with the rest.
pub fn write_folder(dir: &Path, f: &SlicerFolder, force: bool) -> Result<Vec<PathBuf>> {
    // everything is formatted (and checked) before the first file is written
    let mut files = vec![(
        f.transform_file.to_string(),
        itk_transform_text(f.t_moving_world),
    )];
    for m in f.moving.iter().chain(&f.world) {
        files.push((
            m.file.to_string(),
            vtp_text(m.file, m.points, m.faces, m.scalar)?,
        ));
    }
    if !f.targets_moving.is_empty() {
        let j = markups_json("targets", f.targets_moving)?;
        files.push((TARGETS_FILE.to_string(), format!("{j:#}\n")));
    }
    files.push((SCENE_FILE.to_string(), mrml_text(f)));
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        write_text(&path, &text, force)?;
        written.push(path);
    }
    Ok(written)
}

/// `s` as an XML attribute value.
fn xml_attr(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The MRML scene of a folder: the transform node (read from its `.tfm`), each model with a
/// display node and an LPS storage node, the targets as a markups point list; the moving models
/// and the targets reference the transform, so Slicer shows them where the registration puts
/// them in the world. Node references are written as Slicer 4 and 5 write them
/// (`references="role:id;…"`).
pub fn mrml_text(f: &SlicerFolder) -> String {
    let stem = |file: &str| file.rsplit_once('.').map_or(file, |(s, _)| s).to_string();
    let transform = "vtkMRMLLinearTransformNode1";
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<MRML  version=\"Slicer4.4.0\" userTags=\"\">\n");
    let _ = writeln!(
        x,
        " <TransformStorage id=\"vtkMRMLTransformStorageNode1\" name=\"{n} storage\" fileName=\"{file}\" ></TransformStorage>\n <LinearTransform id=\"{transform}\" name=\"{n}\" references=\"storage:vtkMRMLTransformStorageNode1;\" ></LinearTransform>",
        n = xml_attr(&stem(f.transform_file)),
        file = xml_attr(f.transform_file),
    );
    let models = f
        .moving
        .iter()
        .map(|m| (m, true))
        .chain(f.world.iter().map(|m| (m, false)));
    for (i, (m, moving)) in models.enumerate() {
        let k = i + 1;
        let name = xml_attr(&stem(m.file));
        // a mesh as a surface, a cloud as points; the skin in a skin tone, clouds in blue
        let (representation, color) = if m.faces.is_empty() {
            ("0", "0.2 0.5 1")
        } else {
            ("2", "0.9 0.72 0.6")
        };
        let scalar = m.scalar.map_or(String::new(), |(s, _)| {
            format!(
                " activeScalarName=\"{}\" activeAttributeLocation=\"point\"",
                xml_attr(s)
            )
        });
        let trole = if moving {
            format!("transform:{transform};")
        } else {
            String::new()
        };
        let _ = writeln!(
            x,
            " <ModelDisplay id=\"vtkMRMLModelDisplayNode{k}\" name=\"{name} display\" color=\"{color}\" opacity=\"1\" visibility=\"true\" representation=\"{representation}\" pointSize=\"3\" scalarVisibility=\"false\"{scalar} ></ModelDisplay>\n <ModelStorage id=\"vtkMRMLModelStorageNode{k}\" name=\"{name} storage\" fileName=\"{file}\" coordinateSystem=\"LPS\" ></ModelStorage>\n <Model id=\"vtkMRMLModelNode{k}\" name=\"{name}\" references=\"display:vtkMRMLModelDisplayNode{k};storage:vtkMRMLModelStorageNode{k};{trole}\" ></Model>",
            file = xml_attr(m.file),
        );
    }
    if !f.targets_moving.is_empty() {
        let _ = writeln!(
            x,
            " <MarkupsFiducialDisplay id=\"vtkMRMLMarkupsFiducialDisplayNode1\" name=\"targets display\" visibility=\"true\" ></MarkupsFiducialDisplay>\n <MarkupsJsonStorage id=\"vtkMRMLMarkupsJsonStorageNode1\" name=\"targets storage\" fileName=\"{TARGETS_FILE}\" ></MarkupsJsonStorage>\n <MarkupsFiducial id=\"vtkMRMLMarkupsFiducialNode1\" name=\"targets\" references=\"display:vtkMRMLMarkupsFiducialDisplayNode1;storage:vtkMRMLMarkupsJsonStorageNode1;transform:{transform};\" ></MarkupsFiducial>"
        );
    }
    x.push_str("</MRML>\n");
    x
}

/// The ITK text transform file (`#Insight Transform File V1.0`) of `t_ct_base`, the map from
/// base-frame points to CT points: an `AffineTransform_double_3_3` whose parameters are the
/// rotation's rows then the translation, about the centre 0.
pub fn itk_transform_text(t_ct_base: &Iso3) -> String {
    let m = t_ct_base.to_homogeneous();
    let mut params = Vec::with_capacity(12);
    for r in 0..3 {
        for c in 0..3 {
            params.push(m[(r, c)]);
        }
    }
    params.extend((0..3).map(|r| m[(r, 3)]));
    let params: Vec<String> = params.iter().map(|v| v.to_string()).collect();
    format!(
        "#Insight Transform File V1.0\n#Transform 0\nTransform: AffineTransform_double_3_3\n\
         Parameters: {}\nFixedParameters: 0 0 0\n",
        params.join(" ")
    )
}

/// A Slicer markups point list (`.mrk.json`, schema 1.0.3) named `name`, its points labelled,
/// in LPS millimetres.
pub fn markups_json(name: &str, points: &[(String, Point3)]) -> Result<serde_json::Value> {
    if let Some((label, _)) = points
        .iter()
        .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
    {
        return Err(Error::invalid(
            name,
            format!("point `{label}` is not finite: no markups written"),
        ));
    }
    let control: Vec<serde_json::Value> = points
        .iter()
        .enumerate()
        .map(|(i, (label, p))| {
            serde_json::json!({
                "id": (i + 1).to_string(),
                "label": label,
                "position": [p.x, p.y, p.z],
                "positionStatus": "defined",
                "locked": true,
                "visibility": true,
            })
        })
        .collect();
    Ok(serde_json::json!({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [{
            "type": "Fiducial",
            "name": name,
            "coordinateSystem": "LPS",
            "coordinateUnits": "mm",
            "locked": true,
            "controlPoints": control,
        }],
    }))
}

/// A VTK XML PolyData model (`.vtp`) of `points` (LPS mm): triangles when `triangles` is not
/// empty, else each point a vertex cell so a cloud shows; `scalar` (name, one value a point) as
/// the active point scalar, e.g. the distance to the skin. Arrays are inline binary (base64 of
/// a 64-bit byte count, then of the little-endian values): exact, and a third of ASCII's size.
pub fn vtp_text(
    what: &str,
    points: &[Point3],
    triangles: &[[u32; 3]],
    scalar: Option<(&str, &[f64])>,
) -> Result<String> {
    if points.is_empty() {
        return Err(Error::invalid(what, "no points: no model written"));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(what, format!("point {i} is not finite")));
    }
    if let Some(t) = triangles
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= points.len()))
    {
        return Err(Error::invalid(
            what,
            format!("triangle {t:?} names a vertex past the {}", points.len()),
        ));
    }
    if let Some((name, values)) = scalar {
        if values.len() != points.len() {
            return Err(Error::invalid(
                what,
                format!(
                    "scalar `{name}` has {} values for {} points",
                    values.len(),
                    points.len()
                ),
            ));
        }
    }
    let f64s = |v: &mut dyn Iterator<Item = f64>| binary(v.flat_map(f64::to_le_bytes).collect());
    let i64s = |v: &mut dyn Iterator<Item = i64>| binary(v.flat_map(i64::to_le_bytes).collect());
    let (section, cells, connectivity, offsets) = if triangles.is_empty() {
        let n = points.len() as i64;
        ("Verts", points.len(), i64s(&mut (0..n)), i64s(&mut (1..=n)))
    } else {
        let n = triangles.len() as i64;
        (
            "Polys",
            triangles.len(),
            i64s(&mut triangles.iter().flatten().map(|&i| i as i64)),
            i64s(&mut (1..=n).map(|k| 3 * k)),
        )
    };
    let (verts, polys) = if triangles.is_empty() {
        (cells, 0)
    } else {
        (0, cells)
    };
    let mut s = String::new();
    // writing to a String cannot fail
    let _ = writeln!(
        s,
        "<?xml version=\"1.0\"?>\n<!-- camreg model, SPACE=LPS, mm -->\n\
         <VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n<PolyData>\n\
         <Piece NumberOfPoints=\"{}\" NumberOfVerts=\"{verts}\" NumberOfLines=\"0\" \
         NumberOfStrips=\"0\" NumberOfPolys=\"{polys}\">",
        points.len()
    );
    if let Some((name, values)) = scalar {
        let _ = writeln!(
            s,
            "<PointData Scalars=\"{name}\">\n<DataArray type=\"Float64\" Name=\"{name}\" \
             format=\"binary\">{}</DataArray>\n</PointData>",
            f64s(&mut values.iter().copied())
        );
    }
    let _ = writeln!(
        s,
        "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"binary\">{}\
         </DataArray>\n</Points>",
        f64s(&mut points.iter().flat_map(|p| [p.x, p.y, p.z]))
    );
    let _ = write!(
        s,
        "<{section}>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"binary\">\
         {connectivity}</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" \
         format=\"binary\">{offsets}</DataArray>\n</{section}>\n</Piece>\n</PolyData>\n\
         </VTKFile>\n"
    );
    Ok(s)
}

/// A VTK inline binary array: base64 of the byte count (`UInt64`), then base64 of the bytes.
fn binary(bytes: Vec<u8>) -> String {
    use base64::Engine;
    let b64 = &base64::engine::general_purpose::STANDARD;
    let mut out = b64.encode((bytes.len() as u64).to_le_bytes());
    out.push_str(&b64.encode(&bytes));
    out
}

/// Writes `text` to `path` atomically, refusing to replace a file unless `force`.
pub fn write_text(path: &Path, text: &str, force: bool) -> Result<()> {
    super::atomic_write(path, force, |w| {
        w.write_all(text.as_bytes()).map_err(super::werr)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::Engine;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn the_itk_parameters_map_base_points_as_t_ct_base() {
        let t = Iso3::from_parts(
            Translation3::new(12.5, -3.25, 100.0),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        let text = itk_transform_text(&t);
        assert!(text.starts_with("#Insight Transform File V1.0\n"));
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix("Parameters: "))
            .unwrap();
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 12);
        // ITK: y = A·x + t (centre 0)
        let p = Point3::new(-40.0, 7.0, 33.0);
        let y =
            [0, 1, 2].map(|r| v[3 * r] * p.x + v[3 * r + 1] * p.y + v[3 * r + 2] * p.z + v[9 + r]);
        let want = t * p;
        for r in 0..3 {
            assert!((y[r] - want[r]).abs() < 1e-12, "{y:?} {want:?}");
        }
        assert!(text.contains("FixedParameters: 0 0 0"));
    }

    #[test]
    fn markups_are_lps_millimetres_and_refuse_nan() {
        let pts = vec![
            ("T1".to_string(), Point3::new(1.0, 2.0, 3.0)),
            ("T2".to_string(), Point3::new(-4.5, 0.0, 9.0)),
        ];
        let j = markups_json("targets", &pts).unwrap();
        let m = &j["markups"][0];
        assert_eq!(m["coordinateSystem"], "LPS");
        assert_eq!(m["coordinateUnits"], "mm");
        assert_eq!(m["controlPoints"][1]["label"], "T2");
        assert_eq!(m["controlPoints"][1]["position"][0], -4.5);
        let bad = vec![("T3".to_string(), Point3::new(f64::NAN, 0.0, 0.0))];
        let e = markups_json("targets", &bad).unwrap_err().to_string();
        assert!(e.contains("T3"), "{e}");
    }

    #[test]
    fn a_vtp_holds_the_points_cells_and_scalar() {
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.5),
        ];
        let mesh = vtp_text(
            "skin",
            &pts,
            &[[0, 1, 2]],
            Some(("distance_mm", &[0.1, 0.2, 0.3])),
        )
        .unwrap();
        assert!(mesh.contains("NumberOfPoints=\"3\""));
        assert!(mesh.contains("NumberOfPolys=\"1\""));
        assert!(mesh.contains("<PointData Scalars=\"distance_mm\">"));
        // the points array decodes to the points: a byte count, then the values
        let b64 = &base64::engine::general_purpose::STANDARD;
        let arr = mesh
            .split("NumberOfComponents=\"3\" format=\"binary\">")
            .nth(1)
            .and_then(|r| r.split("</DataArray>").next())
            .unwrap();
        let (head, body) = arr.split_at(12);
        let n = u64::from_le_bytes(b64.decode(head).unwrap()[..8].try_into().unwrap());
        let bytes = b64.decode(body).unwrap();
        assert_eq!(n as usize, bytes.len());
        let v: Vec<f64> = bytes
            .chunks(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(v, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.5]);
        let cloud = vtp_text("cloud", &pts, &[], None).unwrap();
        assert!(cloud.contains("NumberOfVerts=\"3\""));
        assert!(cloud.contains("<Verts>"));
        // every opened element is closed
        for tag in ["VTKFile", "PolyData", "Piece", "Points", "DataArray"] {
            let open = cloud.matches(&format!("<{tag}")).count();
            let close = cloud.matches(&format!("</{tag}>")).count();
            assert_eq!(open, close, "{tag}");
        }
        assert!(vtp_text("x", &[], &[], None).is_err());
        assert!(vtp_text("x", &pts, &[[0, 1, 3]], None).is_err());
        assert!(vtp_text("x", &pts, &[], Some(("d", &[1.0]))).is_err());
    }
}
