//! The fuzz targets: one per reader, each with valid seed files written by camreg itself (or by
//! hand, byte for byte, where camreg has no writer) and a runner that hands a mutated file to the
//! reader the way the command line does.

use std::io::Write;
use std::path::{Path, PathBuf};

use camreg::cloud::PointCloud;
use camreg::geometry::{Iso3, Point3};
use camreg::io::{Unit, WriteOptions};
use camreg::mesh::TriangleMesh;

/// A seed: the file's extension (which picks the reader) and its bytes.
pub struct Seed {
    pub ext: &'static str,
    pub bytes: Vec<u8>,
}

/// Reads one input: the work folder, the extension, the bytes; `Err` is a clean refusal.
pub type Runner = Box<dyn Fn(&Path, &str, &[u8]) -> Result<(), String>>;

pub struct Target {
    pub name: &'static str,
    pub seeds: Vec<Seed>,
    /// Keywords of the format, swapped in for words of the input.
    pub dict: &'static [&'static str],
    pub run: Runner,
}

fn seed(ext: &'static str, bytes: Vec<u8>) -> Seed {
    Seed { ext, bytes }
}

/// Writes `bytes` as `dir/input.<ext>` and returns the path.
fn input(dir: &Path, ext: &str, bytes: &[u8]) -> Result<PathBuf, String> {
    let p = dir.join(format!("input.{ext}"));
    std::fs::write(&p, bytes).map_err(|e| format!("harness: {e}"))?;
    Ok(p)
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Writes with camreg's own writer and returns the bytes.
fn written(dir: &Path, name: &str, write: impl FnOnce(&Path)) -> Vec<u8> {
    let p = dir.join(name);
    let _ = std::fs::remove_file(&p);
    write(&p);
    std::fs::read(&p).expect("seed written")
}

fn octahedron() -> TriangleMesh {
    let v = [
        [20.0, 0.0, 0.0],
        [-20.0, 0.0, 0.0],
        [0.0, 20.0, 0.0],
        [0.0, -20.0, 0.0],
        [0.0, 0.0, 20.0],
        [0.0, 0.0, -20.0],
    ];
    TriangleMesh {
        vertices: v.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect(),
        faces: vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ],
        vertex_normals: None,
    }
}

fn small_cloud() -> PointCloud {
    let mesh = octahedron();
    let mut c = mesh.sample_surface(24, 1).expect("sample");
    c.colors = Some((0..c.len()).map(|i| [i as u8, 100, 200]).collect());
    c
}

pub fn all(seeds_dir: &Path) -> Vec<Target> {
    std::fs::create_dir_all(seeds_dir).expect("seed folder");
    vec![
        ply(seeds_dir),
        pcd(seeds_dir),
        stl(seeds_dir),
        obj(seeds_dir),
        nifti(seeds_dir),
        metaimage(seeds_dir),
        nrrd(seeds_dir),
        dicom(seeds_dir),
        bag(),
        manifest(seeds_dir),
        transforms(),
        points(),
        igtl(),
        camera_files(),
        trajectories(),
        frame_lists(),
    ]
}

/// Camera files: camreg's JSON, Open3D's JSON, ROS CameraInfo YAML (file and message).
fn camera_files() -> Target {
    let camreg_json = br#"{"width": 640, "height": 480, "fx": 600.0, "fy": 601.0, "cx": 320.0, "cy": 240.0, "distortion": [0.1, -0.2, 0.001, 0.002, 0.05]}"#.to_vec();
    let open3d = br#"{"width": 640, "height": 480, "intrinsic_matrix": [525.0, 0, 0, 0, 525.0, 0, 319.5, 239.5, 1]}"#.to_vec();
    let ros_file = b"image_width: 640\nimage_height: 480\ncamera_name: rgb\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [615.1, 0, 322.5, 0, 615.7, 241.2, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.2, 0.001, 0.002, 0.05]\n".to_vec();
    let ros_msg = b"header:\n  frame_id: camera_color_optical_frame\nheight: 480\nwidth: 640\ndistortion_model: \"plumb_bob\"\nD: [0.1, -0.2, 0.001, 0.002, 0.05]\nK: [615.1, 0.0, 322.5, 0.0, 615.7, 241.2, 0.0, 0.0, 1.0]\n".to_vec();
    Target {
        name: "camera files",
        seeds: vec![
            seed("json", camreg_json),
            seed("json", open3d),
            seed("yaml", ros_file),
            seed("yaml", ros_msg),
        ],
        dict: &[
            "width",
            "height",
            "fx",
            "fy",
            "cx",
            "cy",
            "distortion",
            "intrinsic_matrix",
            "image_width",
            "image_height",
            "camera_matrix",
            "data",
            "rows",
            "cols",
            "distortion_model",
            "distortion_coefficients",
            "plumb_bob",
            "rational_polynomial",
            "equidistant",
            "K",
            "D",
            "k",
            "d",
            "uncertainty",
            "&a",
            "*a",
            "!!binary",
            "---",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            camreg::capture::camera_file::read(&p)
                .map(|_| ())
                .map_err(err)
        }),
    }
}

/// Pose files: camreg's, Open3D's trajectory.log, TUM's groundtruth.txt, each paired with
/// three frames as the import pairs them.
fn trajectories() -> Target {
    let camreg_txt = b"1 0 0 100 0 1 0 0 0 0 1 500 0 0 0 1\n1 0 0 110 0 1 0 0 0 0 1 500 0 0 0 1\n1 0 0 120 0 1 0 0 0 0 1 500 0 0 0 1\n".to_vec();
    let log = b"0 0 1\n1 0 0 0.1\n0 1 0 0.2\n0 0 1 0.3\n0 0 0 1\n1 1 2\n0 -1 0 1\n1 0 0 0\n0 0 1 0\n0 0 0 1\n2 2 3\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n".to_vec();
    let tum = b"# timestamp tx ty tz qx qy qz qw\n1.00 0 0 0 0 0 0 1\n1.10 0.01 0 0 0 0 0.7071067811865476 0.7071067811865476\n1.20 0.02 0 0 0 0 1 0\n".to_vec();
    Target {
        name: "trajectories",
        seeds: vec![seed("txt", camreg_txt), seed("log", log), seed("txt", tum)],
        dict: &[
            "#",
            "0",
            "1",
            "-1",
            "nan",
            "inf",
            "1e308",
            "0.7071067811865476",
            "\n",
        ],
        run: Box::new(|dir, ext, b| {
            use camreg::capture::trajectory;
            let p = input(dir, ext, b)?;
            let format = trajectory::detect(&p).map_err(err)?;
            let t = trajectory::read(&p, format, format.default_unit()).map_err(err)?;
            let times = [
                Some(1_000_000_000),
                Some(1_050_000_000),
                Some(1_150_000_000),
            ];
            trajectory::flange_poses(
                &t,
                &times,
                &camreg::geometry::Iso3::translation(0.0, 0.0, 100.0),
                100_000_000,
                &p,
            )
            .map(|_| ())
            .map_err(err)
        }),
    }
}

/// Frame lists: TUM's rgb.txt (with a depth.txt beside), TUM associations, Open3D's rgbd.match.
fn frame_lists() -> Target {
    let rgb = b"# color images\n1.000 rgb/a.png\n1.033 rgb/b.png\n".to_vec();
    let assoc = b"1.0 rgb/a.png 1.01 depth/a.png\n1.1 rgb/b.png 1.11 depth/b.png\n".to_vec();
    let matched = b"depth/00000.png color/00000.jpg\ndepth/00001.png color/00001.jpg\n".to_vec();
    Target {
        name: "frame lists",
        seeds: vec![seed("txt", rgb), seed("txt", assoc), seed("match", matched)],
        dict: &[
            "#", "rgb/", "depth/", "1.0", "-1", "nan", "1e308", "../", "\t",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            let depth = dir.join("depth.txt");
            std::fs::write(&depth, b"0.985 depth/a.png\n1.030 depth/b.png\n")
                .map_err(|e| format!("harness: {e}"))?;
            // a TUM colour list is paired with the depth list; the others refuse a second list
            let with = camreg::capture::frames::frames(&p, Some(&depth)).map(|_| ());
            let alone = camreg::capture::frames::frames(&p, None).map(|_| ());
            with.or(alone).map_err(err)
        }),
    }
}

fn ply(d: &Path) -> Target {
    let opts = |ascii| WriteOptions { ascii, force: true };
    let mesh = octahedron();
    let cloud = small_cloud();
    Target {
        name: "PLY",
        seeds: vec![
            seed(
                "ply",
                written(d, "a.ply", |p| {
                    camreg::io::write_cloud(p, &cloud, opts(true)).unwrap()
                }),
            ),
            seed(
                "ply",
                written(d, "b.ply", |p| {
                    camreg::io::write_cloud(p, &cloud, opts(false)).unwrap()
                }),
            ),
            seed(
                "ply",
                written(d, "m.ply", |p| {
                    camreg::io::write_mesh(p, &mesh, opts(false)).unwrap()
                }),
            ),
            seed(
                "ply",
                written(d, "ma.ply", |p| {
                    camreg::io::write_mesh(p, &mesh, opts(true)).unwrap()
                }),
            ),
        ],
        dict: &[
            "ply",
            "format",
            "ascii",
            "binary_little_endian",
            "binary_big_endian",
            "element",
            "vertex",
            "face",
            "property",
            "float",
            "double",
            "uchar",
            "int",
            "uint",
            "list",
            "vertex_indices",
            "red",
            "nx",
            "end_header",
            "comment",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            let c = camreg::io::read_cloud(&p, Unit::Mm).map_err(err);
            let m = camreg::io::read_mesh(&p, Unit::Mm).map_err(err);
            // both readers run; a cloud without faces is a fine cloud
            match (c, m) {
                (Err(e), Err(_)) => Err(e),
                _ => Ok(()),
            }
        }),
    }
}

fn pcd(d: &Path) -> Target {
    let cloud = small_cloud();
    let opts = |ascii| WriteOptions { ascii, force: true };
    Target {
        name: "PCD",
        seeds: vec![
            seed(
                "pcd",
                written(d, "a.pcd", |p| {
                    camreg::io::write_cloud(p, &cloud, opts(true)).unwrap()
                }),
            ),
            seed(
                "pcd",
                written(d, "b.pcd", |p| {
                    camreg::io::write_cloud(p, &cloud, opts(false)).unwrap()
                }),
            ),
        ],
        dict: &[
            "VERSION",
            "FIELDS",
            "SIZE",
            "TYPE",
            "COUNT",
            "WIDTH",
            "HEIGHT",
            "VIEWPOINT",
            "POINTS",
            "DATA",
            "ascii",
            "binary",
            "binary_compressed",
            "rgb",
            "rgba",
            "normal_x",
            "F",
            "U",
            "I",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            camreg::io::read_cloud(&p, Unit::Mm)
                .map(|_| ())
                .map_err(err)
        }),
    }
}

fn stl(d: &Path) -> Target {
    let mesh = octahedron();
    let opts = |ascii| WriteOptions { ascii, force: true };
    Target {
        name: "STL",
        seeds: vec![
            seed(
                "stl",
                written(d, "b.stl", |p| {
                    camreg::io::write_mesh(p, &mesh, opts(false)).unwrap()
                }),
            ),
            seed(
                "stl",
                written(d, "a.stl", |p| {
                    camreg::io::write_mesh(p, &mesh, opts(true)).unwrap()
                }),
            ),
        ],
        dict: &[
            "solid", "facet", "normal", "outer", "loop", "vertex", "endloop", "endfacet",
            "endsolid",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            camreg::io::read_mesh(&p, Unit::Mm).map(|_| ()).map_err(err)
        }),
    }
}

fn obj(d: &Path) -> Target {
    let mesh = octahedron();
    Target {
        name: "OBJ",
        seeds: vec![
            seed("obj", written(d, "m.obj", |p| camreg::io::write_mesh(p, &mesh, WriteOptions { ascii: true, force: true }).unwrap())),
            seed(
                "obj",
                b"# quads, negative indices, normals and texture coordinates\nv 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nv 5 5 10\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -1 -2 -3\nf 5//1 1//1 2//1\n"
                    .to_vec(),
            ),
        ],
        dict: &["v", "vn", "vt", "f", "o", "g", "s", "usemtl", "mtllib"],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            camreg::io::read_mesh(&p, Unit::Mm).map(|_| ()).map_err(err)
        }),
    }
}

fn volume_8() -> camreg::ct::Volume {
    let mut data = vec![-1000.0f32; 8 * 8 * 6];
    for (i, v) in data.iter_mut().enumerate() {
        if (i % 8) > 2 && (i % 8) < 6 {
            *v = 40.0;
        }
    }
    camreg::ct::Volume::from_affine(
        [8, 8, 6],
        &nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.9, 0.9, 1.5)),
        Point3::new(-3.0, 4.0, 10.0),
        data,
        "seed",
    )
    .unwrap()
}

fn read_volume(dir: &Path, ext: &str, b: &[u8]) -> Result<(), String> {
    let p = input(dir, ext, b)?;
    camreg::ct::read_volume(&p).map(|_| ()).map_err(err)
}

fn nifti(d: &Path) -> Target {
    let v = volume_8();
    let raw = written(d, "v.nii", |p| {
        camreg::ct::nifti_write::write(p, &v, true).unwrap()
    });
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&raw).unwrap();
    Target {
        name: "NIfTI",
        seeds: vec![seed("nii", raw), seed("nii.gz", gz.finish().unwrap())],
        dict: &[],
        run: Box::new(read_volume),
    }
}

fn metaimage(d: &Path) -> Target {
    let voxels: Vec<u8> = (0..4 * 3 * 2i16)
        .flat_map(|v| (v * 37 - 200).to_le_bytes())
        .collect();
    // a detached data file the header points to, left next to every input
    std::fs::write(d.join("input.raw"), &voxels).unwrap();
    let header = |data: &str| {
        format!(
            "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
             CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = -10 5.5 3\n\
             CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 0.5 0.6 1.2\n\
             DimSize = 4 3 2\nElementType = MET_SHORT\nElementDataFile = {data}\n"
        )
    };
    let mut local = header("LOCAL").into_bytes();
    local.extend(&voxels);
    Target {
        name: "MetaImage",
        seeds: vec![
            seed("mha", local),
            seed("mhd", header("input.raw").into_bytes()),
        ],
        dict: &[
            "ObjectType",
            "NDims",
            "DimSize",
            "ElementSpacing",
            "ElementType",
            "MET_SHORT",
            "MET_UCHAR",
            "MET_FLOAT",
            "MET_DOUBLE",
            "MET_INT",
            "ElementDataFile",
            "LOCAL",
            "LIST",
            "TransformMatrix",
            "Offset",
            "BinaryDataByteOrderMSB",
            "True",
            "False",
            "HeaderSize",
            "ElementNumberOfChannels",
        ],
        run: Box::new(move |dir, ext, b| {
            std::fs::write(dir.join("input.raw"), &voxels).map_err(err)?;
            read_volume(dir, ext, b)
        }),
    }
}

fn nrrd(d: &Path) -> Target {
    let voxels: Vec<u8> = (0..24i16).flat_map(|v| (v - 5).to_le_bytes()).collect();
    std::fs::write(d.join("input.raw"), &voxels).unwrap();
    let header = |encoding: &str, data: Option<&str>| {
        let mut h = format!(
            "NRRD0004\n# comment\ntype: short\ndimension: 3\nspace: left-posterior-superior\n\
             sizes: 2 3 4\nspace directions: (0.5,0,0) (0,0.6,0) (0,0,0.8)\n\
             space origin: (10,20,30)\nendian: little\nencoding: {encoding}\n"
        );
        if let Some(f) = data {
            h.push_str(&format!("data file: {f}\n"));
        }
        h.push('\n');
        h.into_bytes()
    };
    let mut raw = header("raw", None);
    raw.extend(&voxels);
    let mut gz = flate2::write::GzEncoder::new(header("gzip", None), flate2::Compression::fast());
    gz.write_all(&voxels).unwrap();
    Target {
        name: "NRRD",
        seeds: vec![
            seed("nrrd", raw),
            seed("nrrd", gz.finish().unwrap()),
            seed("nhdr", header("raw", Some("input.raw"))),
        ],
        dict: &[
            "NRRD0004",
            "type",
            "short",
            "float",
            "double",
            "uchar",
            "int",
            "dimension",
            "space",
            "sizes",
            "space directions",
            "space origin",
            "endian",
            "big",
            "little",
            "encoding",
            "raw",
            "gzip",
            "data file",
            "none",
            "right-anterior-superior",
            "kinds",
            "domain",
        ],
        run: Box::new(move |dir, ext, b| {
            std::fs::write(dir.join("input.raw"), &voxels).map_err(err)?;
            read_volume(dir, ext, b)
        }),
    }
}

/// A CT slice as a scanner writes it: explicit VR little endian, 16-bit signed pixels.
fn dicom_slice(z: f64, instance: i32) -> Vec<u8> {
    use dicom_core::{DataElement, PrimitiveValue, VR};
    use dicom_dictionary_std::tags;
    use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
    let mut o = InMemDicomObject::new_empty();
    let text = |o: &mut InMemDicomObject, tag, vr, s: &str| {
        o.put(DataElement::new(tag, vr, PrimitiveValue::from(s)));
    };
    text(
        &mut o,
        tags::SOP_CLASS_UID,
        VR::UI,
        "1.2.840.10008.5.1.4.1.1.2",
    );
    text(
        &mut o,
        tags::SOP_INSTANCE_UID,
        VR::UI,
        &format!("1.2.3.4.{instance}"),
    );
    text(&mut o, tags::SERIES_INSTANCE_UID, VR::UI, "1.2.3.4.100");
    text(&mut o, tags::MODALITY, VR::CS, "CT");
    text(
        &mut o,
        tags::IMAGE_POSITION_PATIENT,
        VR::DS,
        &format!("-3\\4\\{z}"),
    );
    text(
        &mut o,
        tags::IMAGE_ORIENTATION_PATIENT,
        VR::DS,
        "1\\0\\0\\0\\1\\0",
    );
    text(&mut o, tags::PIXEL_SPACING, VR::DS, "0.9\\0.9");
    text(&mut o, tags::RESCALE_SLOPE, VR::DS, "1");
    text(&mut o, tags::RESCALE_INTERCEPT, VR::DS, "-1024");
    text(
        &mut o,
        tags::PHOTOMETRIC_INTERPRETATION,
        VR::CS,
        "MONOCHROME2",
    );
    o.put(DataElement::new(
        tags::INSTANCE_NUMBER,
        VR::IS,
        PrimitiveValue::from(instance.to_string()),
    ));
    for (tag, v) in [
        (tags::ROWS, 6u16),
        (tags::COLUMNS, 5),
        (tags::SAMPLES_PER_PIXEL, 1),
        (tags::BITS_ALLOCATED, 16),
        (tags::BITS_STORED, 16),
        (tags::HIGH_BIT, 15),
        (tags::PIXEL_REPRESENTATION, 1),
    ] {
        o.put(DataElement::new(tag, VR::US, PrimitiveValue::from(v)));
    }
    let px: Vec<i16> = (0..30).map(|i| (i * 40 - 100) as i16).collect();
    o.put(DataElement::new(
        tags::PIXEL_DATA,
        VR::OW,
        PrimitiveValue::I16(px.into()),
    ));
    let file = o
        .with_meta(
            FileMetaTableBuilder::new()
                .transfer_syntax("1.2.840.10008.1.2.1")
                .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.2")
                .media_storage_sop_instance_uid(format!("1.2.3.4.{instance}")),
        )
        .unwrap();
    let mut out = Vec::new();
    file.write_all(&mut out).unwrap();
    out
}

fn dicom(_d: &Path) -> Target {
    let (a, b) = (dicom_slice(10.0, 1), dicom_slice(11.5, 2));
    Target {
        name: "DICOM",
        seeds: vec![seed("dcm", b.clone())],
        dict: &[],
        run: Box::new(move |dir, _, input| {
            // a series folder: one good slice, one slice under attack
            let s = dir.join("series");
            std::fs::create_dir_all(&s).map_err(err)?;
            std::fs::write(s.join("1.dcm"), &a).map_err(err)?;
            std::fs::write(s.join("2.dcm"), input).map_err(err)?;
            camreg::ct::read_volume(&s).map(|_| ()).map_err(err)
        }),
    }
}

/// ROS bag v2.0 records, written by hand (camreg reads bags, it does not write them).
fn record(fields: &[(&str, &[u8])], data: &[u8]) -> Vec<u8> {
    let mut h = Vec::new();
    for (k, v) in fields {
        h.extend(((k.len() + 1 + v.len()) as u32).to_le_bytes());
        h.extend(k.as_bytes());
        h.push(b'=');
        h.extend(*v);
    }
    let mut r = (h.len() as u32).to_le_bytes().to_vec();
    r.extend(h);
    r.extend((data.len() as u32).to_le_bytes());
    r.extend(data);
    r
}

fn ros_string(s: &str) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend(s.as_bytes());
    v
}

/// A `sensor_msgs/Image` of `w`×`h` in `encoding`.
fn ros_image(w: u32, h: u32, encoding: &str, bpp: u32) -> Vec<u8> {
    let mut m = Vec::new();
    m.extend(7u32.to_le_bytes()); // seq
    m.extend(100u32.to_le_bytes());
    m.extend(5u32.to_le_bytes());
    m.extend(ros_string("camera"));
    m.extend(h.to_le_bytes());
    m.extend(w.to_le_bytes());
    m.extend(ros_string(encoding));
    m.push(0);
    m.extend((w * bpp).to_le_bytes());
    let data: Vec<u8> = (0..w * h * bpp).map(|i| i as u8).collect();
    m.extend((data.len() as u32).to_le_bytes());
    m.extend(data);
    m
}

fn ros_camera_info() -> Vec<u8> {
    let mut m = Vec::new();
    m.extend(1u32.to_le_bytes());
    m.extend(100u32.to_le_bytes());
    m.extend(5u32.to_le_bytes());
    m.extend(ros_string("camera"));
    m.extend(48u32.to_le_bytes());
    m.extend(64u32.to_le_bytes());
    m.extend(ros_string("plumb_bob"));
    m.extend(5u32.to_le_bytes());
    for v in [0.1f64, -0.05, 0.0, 0.0, 0.01] {
        m.extend(v.to_le_bytes());
    }
    for v in [60.0f64, 0.0, 32.0, 0.0, 60.0, 24.0, 0.0, 0.0, 1.0] {
        m.extend(v.to_le_bytes());
    }
    m
}

fn bag_file(compression: &str) -> Vec<u8> {
    let time = |s: u32| {
        let mut t = s.to_le_bytes().to_vec();
        t.extend(0u32.to_le_bytes());
        t
    };
    let conn = |id: u32, topic: &str, ty: &str| {
        let inner = record(
            &[
                ("topic", topic.as_bytes()),
                ("type", ty.as_bytes()),
                ("md5sum", b"060021388200f6f0f447d0fcd9c64743"),
                ("message_definition", b"..."),
            ],
            &[],
        );
        // the connection's data is a header block without the leading length
        let data = inner[4..inner.len() - 4].to_vec();
        record(
            &[
                ("op", &[0x07]),
                ("conn", &id.to_le_bytes()),
                ("topic", topic.as_bytes()),
            ],
            &data,
        )
    };
    let msg = |id: u32, s: u32, data: &[u8]| {
        record(
            &[
                ("op", &[0x02]),
                ("conn", &id.to_le_bytes()),
                ("time", &time(s)),
            ],
            data,
        )
    };
    let mut chunk = Vec::new();
    chunk.extend(conn(0, "/camera/color/image_raw", "sensor_msgs/Image"));
    chunk.extend(conn(1, "/camera/depth/image_rect_raw", "sensor_msgs/Image"));
    chunk.extend(conn(
        2,
        "/camera/color/camera_info",
        "sensor_msgs/CameraInfo",
    ));
    chunk.extend(msg(2, 100, &ros_camera_info()));
    chunk.extend(msg(0, 100, &ros_image(4, 3, "rgb8", 3)));
    chunk.extend(msg(1, 101, &ros_image(4, 3, "16UC1", 2)));
    let size = (chunk.len() as u32).to_le_bytes();
    let body = match compression {
        "bz2" => {
            let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
            e.write_all(&chunk).unwrap();
            e.finish().unwrap()
        }
        "lz4" => {
            let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
            e.write_all(&chunk).unwrap();
            e.finish().unwrap()
        }
        _ => chunk,
    };
    let mut f = b"#ROSBAG V2.0\n".to_vec();
    f.extend(record(
        &[
            ("op", &[0x03]),
            ("index_pos", &0u64.to_le_bytes()),
            ("conn_count", &3u32.to_le_bytes()),
            ("chunk_count", &1u32.to_le_bytes()),
        ],
        &[b' '; 64],
    ));
    f.extend(record(
        &[
            ("op", &[0x05]),
            ("compression", compression.as_bytes()),
            ("size", &size),
        ],
        &body,
    ));
    f
}

fn bag() -> Target {
    Target {
        name: "ROS bag",
        seeds: vec![
            seed("bag", bag_file("none")),
            seed("bag", bag_file("bz2")),
            seed("bag", bag_file("lz4")),
        ],
        dict: &[
            "op",
            "conn",
            "time",
            "topic",
            "type",
            "size",
            "compression",
            "none",
            "bz2",
            "lz4",
            "rgb8",
            "16UC1",
            "mono16",
            "bgra8",
            "plumb_bob",
        ],
        run: Box::new(|dir, ext, b| {
            use camreg::io::rosbag;
            let p = input(dir, ext, b)?;
            rosbag::read_bag(&p, |c, _, raw| {
                // every decoder the capture import uses, on every message
                let _ = rosbag::decode_image(raw);
                let _ = rosbag::decode_camera_info(raw);
                let _ = rosbag::decode_transform(raw);
                let _ = rosbag::decode_stamped_pose(&c.msg_type, raw);
                let _ = rosbag::decode_float32(raw);
                Ok(())
            })
            .map(|_| ())
            .map_err(err)
        }),
    }
}

fn manifest(d: &Path) -> Target {
    let cap = d.join("capture");
    let p = camreg::sim::rgbd::RgbdParams {
        views: 6,
        width: 64,
        height: 48,
        ..Default::default()
    };
    if !cap.join("manifest.json").exists() {
        camreg::sim::rgbd::simulate_rgbd(&cap, &p, true).unwrap();
    }
    let text = std::fs::read(cap.join("manifest.json")).unwrap();
    Target {
        name: "capture manifest",
        seeds: vec![seed("json", text)],
        dict: &[
            "format",
            "version",
            "intrinsics",
            "frames",
            "rgb",
            "depth",
            "depth_unit_mm",
            "T_base_flange",
            "T_flange_cam",
            "fx",
            "fy",
            "cx",
            "cy",
            "width",
            "height",
            "distortion",
            "null",
            "true",
            "uncertainty",
            "provenance",
        ],
        run: Box::new(move |_, _, b| {
            let m = cap.join("manifest.json");
            std::fs::write(&m, b).map_err(err)?;
            let opened = camreg::capture::Capture::open(&cap).map(|c| {
                let _ = c.views();
                let _ = c.halves();
            });
            let geometry = camreg::capture::Capture::geometry(&m);
            opened.map_err(err).and(geometry.map(|_| ()).map_err(err))
        }),
    }
}

fn transforms() -> Target {
    let rows = camreg::io::json::iso_rows(&Iso3::new(
        nalgebra::Vector3::new(600.0, -20.0, 150.5),
        nalgebra::Vector3::new(0.1, -0.2, 1.3),
    ));
    let text = serde_json::to_vec_pretty(&serde_json::json!({
        "T_base_ct": rows,
        "T_flange_cam": rows,
        "T_flange_tool": rows,
        "units": "mm",
        "verdict": "ok",
    }))
    .unwrap();
    Target {
        name: "transforms",
        seeds: vec![seed("json", text)],
        dict: &[
            "T_base_ct",
            "T_flange_cam",
            "T_flange_tool",
            "units",
            "m",
            "mm",
            "null",
            "true",
            "[]",
            "{}",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            let mut first = Ok(());
            for key in ["T_base_ct", "T_flange_cam", "T_flange_tool"] {
                if let Err(e) = camreg::io::json::read_transform(&p, key) {
                    first = first.and(Err(err(e)));
                }
            }
            if let Ok(v) = camreg::io::json::read_value(&p) {
                let _ = camreg::register::gate::check(&v, "input.json");
            }
            first
        }),
    }
}

fn points() -> Target {
    let csv =
        b"# camreg targets, LPS mm\nname,x,y,z\nentry,10.5,-20,30\ntarget,0,0,0\nT3,1e1,2,3\n"
            .to_vec();
    let mrk = serde_json::to_vec_pretty(&serde_json::json!({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [{
            "type": "Fiducial",
            "coordinateSystem": "RAS",
            "coordinateUnits": "mm",
            "controlPoints": [
                {"id": "1", "label": "entry", "position": [10.5, -20.0, 30.0]},
                {"id": "2", "label": "target", "position": [0.0, 0.0, 0.0]}
            ]
        }]
    }))
    .unwrap();
    Target {
        name: "point lists",
        seeds: vec![seed("csv", csv), seed("mrk.json", mrk)],
        dict: &[
            "name",
            "x",
            "y",
            "z",
            "RAS",
            "LPS",
            "ras",
            "markups",
            "controlPoints",
            "position",
            "coordinateSystem",
            "label",
            "coordinateUnits",
            "um",
        ],
        run: Box::new(|dir, ext, b| {
            let p = input(dir, ext, b)?;
            camreg::io::points::read_points(&p).map(|_| ()).map_err(err)
        }),
    }
}

fn igtl() -> Target {
    use camreg::igtl::{encode, Body, Message, PointElement};
    let rows = camreg::io::json::iso_rows(&Iso3::new(
        nalgebra::Vector3::new(600.0, -20.0, 150.5),
        nalgebra::Vector3::new(0.1, -0.2, 1.3),
    ));
    let bodies = [
        Body::transform(&rows),
        Body::string("camreg registration ok"),
        Body::Status {
            code: 1,
            subcode: 0,
            error_name: "".into(),
            message: "ready".into(),
        },
        Body::Position {
            position: [1.0, 2.0, 3.0],
            quaternion: Some([0.0, 0.0, 0.0, 1.0]),
        },
        Body::Point(vec![PointElement {
            name: "target".into(),
            group: "Fiducial".into(),
            rgba: [255, 0, 0, 255],
            position: [1.0, 2.0, 3.0],
            diameter: 2.0,
            owner: "".into(),
        }]),
        Body::PolyData(camreg::igtl::PolyData::of(
            &[
                camreg::geometry::Point3::new(0.0, 0.0, 0.0),
                camreg::geometry::Point3::new(1.0, 0.0, 0.0),
                camreg::geometry::Point3::new(0.0, 1.0, 0.0),
            ],
            &[[0, 1, 2]],
            Some(("distance_to_skin_mm", &[0.0, 0.5, 1.0])),
        )),
        Body::Image(camreg::igtl::Image::frame(
            2,
            2,
            3,
            camreg::igtl::image::UINT8,
            vec![7; 12],
            &Iso3::identity(),
            0.5,
            300.0,
            camreg::igtl::image::RAS,
        )),
    ];
    let seeds = bodies
        .into_iter()
        .map(|b| {
            let mut m = Message::new("camreg", b);
            m.header_version = 2;
            m.timestamp = camreg::igtl::Timestamp {
                seconds: 1_800_000_000,
                fraction: 12345,
            };
            m.metadata.push(("unit".into(), "mm".into()));
            seed("igtl", encode(&m))
        })
        .collect();
    Target {
        name: "OpenIGTLink",
        seeds,
        dict: &[
            "TRANSFORM",
            "STRING",
            "STATUS",
            "POSITION",
            "POINT",
            "GET_TRANSFORM",
            "camreg",
        ],
        run: Box::new(|_, _, b| {
            // a stream of messages: parse one after another until the bytes end or are refused
            let mut at = 0;
            while at < b.len() {
                match camreg::igtl::parse(&b[at..], 1 << 20) {
                    Ok((_, n)) if n > 0 => at += n,
                    Ok(_) => return Err("parse consumed nothing".into()),
                    Err(e) => return Err(err(e)),
                }
            }
            Ok(())
        }),
    }
}
