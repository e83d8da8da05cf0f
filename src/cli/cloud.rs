//! `camreg cloud <op>`: the cleaning stage as commands.

use anyhow::Result;
use clap::{Args, Subcommand};

use camreg::cloud::normals::{with_normals, Orientation};
use camreg::cloud::ransac::{inside_sphere, ransac, Plane, RansacParams, Sphere};
use camreg::cloud::{cluster, crop, downsample, info, outliers, PointCloud};
use camreg::geometry::Point3;
use camreg::io;

use super::{parse_numbers, read_cloud, Global, Input, Output};

#[derive(Debug, Subcommand)]
pub enum CloudCommand {
    /// Counts, attributes, bounds, point spacing (JSON on stdout).
    #[command(after_help = "Example:\n  camreg cloud info scan.pcd --unit m")]
    Info(Input),
    /// One centroid per occupied leaf of a fixed size (colours and normals averaged).
    #[command(
        after_help = "Example:\n  camreg cloud downsample head.ply --leaf-mm 1 --out head_1mm.ply"
    )]
    Downsample {
        #[command(flatten)]
        input: Input,
        #[arg(long)]
        leaf_mm: f64,
        #[command(flatten)]
        output: Output,
    },
    /// Remove outliers: radius (--radius-mm, --min-neighbors) or statistical (--k, --std-ratio).
    #[command(
        after_help = "Example:\n  camreg cloud outliers head.ply --radius-mm 2 --min-neighbors 5 --out clean.ply\n  camreg cloud outliers head.ply --k 20 --std-ratio 2 --out clean.ply"
    )]
    Outliers {
        #[command(flatten)]
        input: Input,
        #[arg(long, requires = "min_neighbors", conflicts_with_all = ["k", "std_ratio"])]
        radius_mm: Option<f64>,
        #[arg(long)]
        min_neighbors: Option<usize>,
        #[arg(long, requires = "std_ratio")]
        k: Option<usize>,
        #[arg(long)]
        std_ratio: Option<f64>,
        #[command(flatten)]
        output: Output,
    },
    /// Normals from PCA over k neighbours, oriented toward a viewpoint or outward.
    #[command(
        after_help = "Example:\n  camreg cloud normals head.ply --k 20 --toward 0,0,1000 --out head_n.ply"
    )]
    Normals {
        #[command(flatten)]
        input: Input,
        #[arg(long, default_value_t = 20)]
        k: usize,
        /// Viewpoint x,y,z (mm) the normals should face.
        #[arg(long, conflicts_with = "outward")]
        toward: Option<String>,
        /// Orient away from the centroid (closed surfaces).
        #[arg(long)]
        outward: bool,
        #[command(flatten)]
        output: Output,
    },
    /// RANSAC plane (e.g. the table): writes the cloud without the plane's inliers.
    #[command(
        after_help = "Example:\n  camreg cloud plane scene.ply --threshold-mm 2 --seed 1 --out no_table.ply"
    )]
    Plane {
        #[command(flatten)]
        input: Input,
        #[command(flatten)]
        ransac: RansacArgs,
        /// Also write the plane's inliers here.
        #[arg(long)]
        inliers_out: Option<std::path::PathBuf>,
        #[command(flatten)]
        output: Output,
    },
    /// RANSAC sphere (the head): fit, then keep points within --keep-factor × radius of its centre.
    #[command(
        after_help = "Example:\n  camreg cloud sphere no_table.ply --threshold-mm 3 --keep-factor 1.3 --out head.ply"
    )]
    Sphere {
        #[command(flatten)]
        input: Input,
        #[command(flatten)]
        ransac: RansacArgs,
        #[arg(long, default_value_t = 1.3)]
        keep_factor: f64,
        #[command(flatten)]
        output: Output,
    },
    /// Euclidean clustering: writes the largest cluster.
    #[command(
        after_help = "Example:\n  camreg cloud cluster head.ply --tolerance-mm 3 --out largest.ply"
    )]
    Cluster {
        #[command(flatten)]
        input: Input,
        #[arg(long)]
        tolerance_mm: f64,
        #[arg(long, default_value_t = 10)]
        min_size: usize,
        #[command(flatten)]
        output: Output,
    },
    /// Keep points inside a box (--box x0,y0,z0,x1,y1,z1) or a sphere (--sphere cx,cy,cz,r), mm.
    #[command(
        after_help = "Example:\n  camreg cloud crop scene.ply --sphere 0,0,100,150 --out roi.ply"
    )]
    Crop {
        #[command(flatten)]
        input: Input,
        #[arg(long = "box", conflicts_with = "sphere")]
        box_mm: Option<String>,
        #[arg(long)]
        sphere: Option<String>,
        #[command(flatten)]
        output: Output,
    },
    /// Convert format and unit (output always in mm).
    #[command(
        after_help = "Example:\n  camreg cloud convert cloud_bin_0.pcd --unit m --out cloud_bin_0_mm.ply"
    )]
    Convert {
        #[command(flatten)]
        input: Input,
        #[command(flatten)]
        output: Output,
    },
}

#[derive(Debug, Args)]
pub struct RansacArgs {
    /// Inlier distance (mm).
    #[arg(long, default_value_t = 1.0)]
    threshold_mm: f64,
    #[arg(long, default_value_t = 1000)]
    iterations: usize,
    /// Seed of the sampler: the same seed gives the same result.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl RansacArgs {
    fn params(&self) -> RansacParams {
        RansacParams {
            threshold_mm: self.threshold_mm,
            iterations: self.iterations,
            seed: self.seed,
        }
    }
}

fn save(cloud: &PointCloud, out: &Output, what: &str) -> Result<()> {
    io::write_cloud(&out.out, cloud, out.options())?;
    println!(
        "{what}: wrote {} points to {}",
        cloud.len(),
        out.out.display()
    );
    Ok(())
}

pub fn run(cmd: CloudCommand, _g: &Global) -> Result<i32> {
    // refuse an existing output before any work
    let out = match &cmd {
        CloudCommand::Info(_) => None,
        CloudCommand::Downsample { output, .. }
        | CloudCommand::Outliers { output, .. }
        | CloudCommand::Normals { output, .. }
        | CloudCommand::Plane { output, .. }
        | CloudCommand::Sphere { output, .. }
        | CloudCommand::Cluster { output, .. }
        | CloudCommand::Crop { output, .. }
        | CloudCommand::Convert { output, .. } => Some(output),
    };
    if let Some(o) = out {
        io::check_output(&o.out, o.force)?;
        io::format_of(&o.out)?;
    }
    let source = match &cmd {
        CloudCommand::Info(i) => i.input.clone(),
        CloudCommand::Downsample { input, .. }
        | CloudCommand::Outliers { input, .. }
        | CloudCommand::Normals { input, .. }
        | CloudCommand::Plane { input, .. }
        | CloudCommand::Sphere { input, .. }
        | CloudCommand::Cluster { input, .. }
        | CloudCommand::Crop { input, .. }
        | CloudCommand::Convert { input, .. } => input.input.clone(),
    };
    run_on(cmd).map_err(|e| super::naming(e, &source))
}

fn run_on(cmd: CloudCommand) -> Result<i32> {
    match cmd {
        CloudCommand::Info(i) => {
            let c = read_cloud(&i.input, i.unit)?;
            println!("{}", serde_json::to_string_pretty(&info::info(&c)?)?);
        }
        CloudCommand::Downsample {
            input,
            leaf_mm,
            output,
        } => {
            let c = read_cloud(&input.input, input.unit)?;
            save(
                &downsample::leaf_centroids(&c, leaf_mm)?,
                &output,
                "downsample",
            )?;
        }
        CloudCommand::Outliers {
            input,
            radius_mm,
            min_neighbors,
            k,
            std_ratio,
            output,
        } => {
            let c = read_cloud(&input.input, input.unit)?;
            let keep = match (radius_mm, min_neighbors, k, std_ratio) {
                (Some(r), Some(m), None, None) => outliers::radius_inliers(&c, r, m)?,
                (None, None, Some(k), Some(s)) => outliers::statistical_inliers(&c, k, s)?,
                _ => anyhow::bail!(
                    "give either --radius-mm with --min-neighbors, or --k with --std-ratio"
                ),
            };
            tracing::info!("removed {} of {} points", c.len() - keep.len(), c.len());
            save(&c.select(&keep), &output, "outliers")?;
        }
        CloudCommand::Normals {
            input,
            k,
            toward,
            outward,
            output,
        } => {
            let orientation = match (toward, outward) {
                (Some(t), _) => {
                    Orientation::TowardViewpoint(Point3::from(parse_numbers::<3>(&t, "--toward")?))
                }
                (None, true) => Orientation::Outward,
                (None, false) => Orientation::None,
            };
            let c = read_cloud(&input.input, input.unit)?;
            save(&with_normals(c, k, orientation)?, &output, "normals")?;
        }
        CloudCommand::Plane {
            input,
            ransac: r,
            inliers_out,
            output,
        } => {
            if let Some(p) = &inliers_out {
                io::check_output(p, output.force)?;
            }
            let c = read_cloud(&input.input, input.unit)?;
            let fit = ransac::<Plane>(&c.points, &r.params())?;
            println!(
                "plane: normal ({:.5}, {:.5}, {:.5}), d {:.3} mm, {} inliers within {} mm",
                fit.model.normal.x,
                fit.model.normal.y,
                fit.model.normal.z,
                fit.model.d,
                fit.inliers.len(),
                r.threshold_mm
            );
            let mut keep = vec![true; c.len()];
            fit.inliers.iter().for_each(|&i| keep[i] = false);
            io::all_or_nothing(|| {
                if let Some(p) = inliers_out {
                    io::write_cloud(&p, &c.select(&fit.inliers), output.options())?;
                }
                save(&c.filter(&keep), &output, "plane removed")
            })?;
        }
        CloudCommand::Sphere {
            input,
            ransac: r,
            keep_factor,
            output,
        } => {
            let c = read_cloud(&input.input, input.unit)?;
            let fit = ransac::<Sphere>(&c.points, &r.params())?;
            println!(
                "sphere: centre ({:.2}, {:.2}, {:.2}) mm, radius {:.2} mm, {} inliers within {} mm",
                fit.model.center.x,
                fit.model.center.y,
                fit.model.center.z,
                fit.model.radius_mm,
                fit.inliers.len(),
                r.threshold_mm
            );
            save(
                &c.select(&inside_sphere(&c.points, &fit.model, keep_factor)),
                &output,
                "inside sphere",
            )?;
        }
        CloudCommand::Cluster {
            input,
            tolerance_mm,
            min_size,
            output,
        } => {
            let c = read_cloud(&input.input, input.unit)?;
            let clusters =
                cluster::euclidean_clusters(&c.points, tolerance_mm, min_size, usize::MAX)?;
            let sizes: Vec<usize> = clusters.iter().take(10).map(Vec::len).collect();
            println!(
                "cluster: {} clusters of ≥ {min_size} points; largest sizes {sizes:?}",
                clusters.len()
            );
            let Some(largest) = clusters.first() else {
                anyhow::bail!(
                    "no cluster has at least {min_size} points at tolerance {tolerance_mm} mm"
                );
            };
            save(&c.select(largest), &output, "largest cluster")?;
        }
        CloudCommand::Crop {
            input,
            box_mm,
            sphere,
            output,
        } => {
            let c = read_cloud(&input.input, input.unit)?;
            let keep = match (box_mm, sphere) {
                (Some(b), None) => {
                    let v = parse_numbers::<6>(&b, "--box")?;
                    crop::in_box(
                        &c.points,
                        &Point3::new(v[0], v[1], v[2]),
                        &Point3::new(v[3], v[4], v[5]),
                    )
                }
                (None, Some(s)) => {
                    let v = parse_numbers::<4>(&s, "--sphere")?;
                    crop::in_sphere(&c.points, &Point3::new(v[0], v[1], v[2]), v[3])
                }
                _ => anyhow::bail!("give --box x0,y0,z0,x1,y1,z1 or --sphere cx,cy,cz,r"),
            };
            if keep.is_empty() {
                anyhow::bail!(
                    "the crop holds none of the {} points of {}: nothing written (is the region in the cloud's frame and unit?)",
                    c.len(),
                    input.input.display()
                );
            }
            save(&c.select(&keep), &output, "crop")?;
        }
        CloudCommand::Convert { input, output } => {
            let c = read_cloud(&input.input, input.unit)?;
            save(&c, &output, "convert")?;
        }
    }
    Ok(0)
}
