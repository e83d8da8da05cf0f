//! `camreg eval`: evaluation of what the registration was used for.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use camreg::capture::import::read_pose_file;
use camreg::geometry::pose::{Base, Ct};
use camreg::geometry::{Iso3, Pose};
use camreg::io::json::{read_transform, write_json};
use camreg::io::Unit;
use camreg::metrics::{placement_error, DistanceStats};
use camreg::position::{tool_pose, Plan};
use camreg::register::coarse::CoarseMethod;
use camreg::register::template::PatientPosition;
use camreg::sim::scene::Placement;

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Needle / trajectory placement errors e_p, e_v (seed 000) and e_t, e_r (seed 001) of
    /// measured tool poses against a plan in CT.
    Placement(PlacementArgs),
    /// Seed 002 Table 2: each patient position (and its turned variant) registered, coarse
    /// and fine TRE per method, and how far the fine stage moved each coarse pose against its
    /// basin. Writes positions.json, positions.csv and index.html.
    Positions(PositionsArgs),
    /// Seed 002's stability experiment: the mark's strip redrawn N times per position (length
    /// 25–70 mm, width 5–30 mm either side, ±10° deflection). Writes stability.json (box-plot
    /// data and every run), stability.csv and index.html.
    Stability(StabilityArgs),
    /// Seed 002 Figs. 8–9: repeatability and completeness against the number of images, from
    /// simulated RGB-D captures. Writes images.json, images.csv and index.html.
    Images(ImagesArgs),
    /// Seed 003: geometric representation error against 3D localisation error of RGB-D
    /// reconstructions, per calibration error level. Writes representation.json, .csv and
    /// index.html.
    Representation(RepresentationArgs),
    /// Is the predicted error worth trusting? Each run calibrates the hand-eye from simulated
    /// board stations, captures the head with the true mount while camreg uses the calibrated
    /// one, registers and scores the predicted error and its 95 % bound against the truth.
    /// Writes runs.csv (a row per run and target), summary.json and index.html.
    ErrorBudget(ErrorBudgetArgs),
    /// Seed 002 Fig. 9 for the stereo: one simulated RGB capture of many views (80) on the two
    /// arcs, reconstructed with all of them and with subsets of n views drawn a quarter from
    /// each side; the share of the all-view reconstruction's head within 2 mm of each subset's,
    /// and of the head surface any camera sees. Writes completeness.json, completeness.csv (a
    /// row per subset) and index.html.
    Completeness(CompletenessArgs),
    /// The tracker on simulated moving heads scored against the truth of every frame: a still
    /// head (jitter, false moved), breathing, drift, a step (its delay to moved) and a hand in
    /// front. Writes tracking.json, tracking.csv (a row per frame) and index.html.
    Tracking(TrackingArgs),
}

#[derive(Debug, Args)]
pub struct TrackingArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Frames of the still sequence, and of each moving one.
    #[arg(long, default_value_t = 3000)]
    still_frames: usize,
    #[arg(long, default_value_t = 300)]
    frames: usize,
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Camera to head centre (mm).
    #[arg(long, default_value_t = 450.0)]
    distance_mm: f64,
    /// A target displaced more than this is `moved` (mm).
    #[arg(long, default_value_t = 1.0)]
    tolerance_mm: f64,
}

#[derive(Debug, Args)]
pub struct CompletenessArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Subset sizes.
    #[arg(long, value_delimiter = ',', default_values_t = [8, 12, 16, 20, 24, 28])]
    views: Vec<usize>,
    /// Views captured, which the subsets are drawn from and the reference uses.
    #[arg(long, default_value_t = 80)]
    of: usize,
    /// Subsets drawn per size.
    #[arg(long, default_value_t = 10)]
    repeats: usize,
    /// Image size (seed 002's quarter resolution by default) and the stereo's pyramid level.
    #[arg(long, default_value_t = 482)]
    width: u32,
    #[arg(long, default_value_t = 362)]
    height: u32,
    #[arg(long, default_value_t = 0)]
    level: u32,
    /// The stereo's two-view round (`reconstruct --two-view-baseline`: auto, off or degrees).
    #[arg(long, default_value = "auto")]
    two_view_baseline: camreg::reconstruct::mvs::TwoView,
    #[arg(long, value_parser = crate::cli::choice::<PatientPosition>(), default_value = "supine")]
    position: PatientPosition,
}

#[derive(Debug, Args)]
pub struct ErrorBudgetArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Runs on each capture path.
    #[arg(long, default_value_t = 200)]
    runs: usize,
    /// The capture paths to judge: RGB-D (depth fusion), RGB (multi-view stereo) or both.
    #[arg(long, value_parser = crate::cli::choice::<camreg::eval::error_budget::Paths>(), default_value = "both")]
    capture: camreg::eval::error_budget::Paths,
    /// Size of the rendered RGB-D images.
    #[arg(long, default_value_t = 320)]
    width: u32,
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Size of the rendered RGB images (the stereo's).
    #[arg(long, default_value_t = 640)]
    rgb_width: u32,
    #[arg(long, default_value_t = 480)]
    rgb_height: u32,
}

#[derive(Debug, Args)]
pub struct RepresentationArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Multiples of the simulator's default hand-eye error and robot noise to try.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 1.0, 2.0, 5.0])]
    levels: Vec<f64>,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
}

#[derive(Debug, Args)]
pub struct ExperimentOut {
    /// Output folder.
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace earlier results in the folder.
    #[arg(long)]
    force: bool,
}

#[derive(Debug, Args)]
pub struct PositionsArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Coarse methods to compare.
    #[arg(long, value_parser = crate::cli::choice::<CoarseMethod>(), value_delimiter = ',', default_values = ["mark", "global"])]
    methods: Vec<CoarseMethod>,
    /// Only the four positions, not their turned variants (002 Table 1 has eight).
    #[arg(long)]
    untilted: bool,
}

#[derive(Debug, Args)]
pub struct StabilityArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Mark variations per position.
    #[arg(long, default_value_t = 100)]
    runs: usize,
    #[arg(long, value_parser = crate::cli::choice::<PatientPosition>(), value_delimiter = ',', default_values = ["supine", "prone", "left-lateral", "right-lateral"])]
    positions: Vec<PatientPosition>,
}

#[derive(Debug, Args)]
pub struct ImagesArgs {
    #[command(flatten)]
    out: ExperimentOut,
    /// Numbers of views to capture with.
    #[arg(long, value_delimiter = ',', default_values_t = [8, 12, 16, 20, 24, 28])]
    views: Vec<usize>,
    /// Captures per number of views.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    #[arg(long, value_parser = crate::cli::choice::<PatientPosition>(), default_value = "supine")]
    position: PatientPosition,
}

#[derive(Debug, Args)]
pub struct PlacementArgs {
    /// Registration result with "T_base_ct".
    #[arg(long)]
    registration: PathBuf,
    /// The plan (entry_ct, target_ct, standoff_mm), as for `camreg position`.
    #[arg(long)]
    plan: PathBuf,
    /// Measured tool poses: one row-major 4x4 T_base_tool per line.
    #[arg(long)]
    measured: PathBuf,
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    pose_unit: Unit,
    #[arg(long, short)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn run(c: EvalCommand, g: &super::Global) -> Result<i32> {
    match c {
        EvalCommand::Placement(a) => placement(a),
        EvalCommand::Positions(a) => positions(a, g),
        EvalCommand::Stability(a) => stability(a, g),
        EvalCommand::Images(a) => images(a, g),
        EvalCommand::Representation(a) => representation(a, g),
        EvalCommand::ErrorBudget(a) => error_budget(a, g),
        EvalCommand::Completeness(a) => completeness(a, g),
        EvalCommand::Tracking(a) => tracking(a, g),
    }
}

fn tracking(a: TrackingArgs, g: &super::Global) -> Result<i32> {
    use camreg::eval::tracking::{run, write, TrackingEvalParams};
    prepare(&a.out, &["tracking.json", "tracking.csv", "index.html"])?;
    let p = TrackingEvalParams {
        capture: camreg::sim::rgbd::RgbdParams {
            width: a.width,
            height: a.height,
            distance_mm: a.distance_mm,
            seed: a.out.seed,
            ..Default::default()
        },
        track: camreg::track::TrackParams {
            tolerance_mm: a.tolerance_mm,
            ..Default::default()
        },
        still_frames: a.still_frames,
        frames: a.frames,
        fps: a.fps,
    };
    let total = a.still_frames.saturating_add(a.frames.saturating_mul(4));
    let pb = camreg::progress::bar(total as u64, "frames", g.quiet);
    let e = run(&p, || pb.inc(1))?;
    pb.finish_and_clear();
    write(&a.out.out, &e, a.out.force)?;
    for s in &e.sequences {
        println!("{}", s.line());
    }
    println!("-> {} (index.html: the report)", a.out.out.display());
    Ok(0)
}

/// Refuses (before any work) to replace results unless --force; creates the folder.
fn prepare(o: &ExperimentOut, names: &[&str]) -> Result<()> {
    for n in names {
        camreg::io::check_output(&o.out.join(n), o.force)?;
    }
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    Ok(())
}

fn write_csv(path: &std::path::Path, header: &str, lines: &[String], force: bool) -> Result<()> {
    camreg::io::atomic_write(path, force, |w| {
        let io = |e| camreg::Error::io("<output>", e);
        writeln!(w, "{header}").map_err(io)?;
        for l in lines {
            writeln!(w, "{l}").map_err(io)?;
        }
        Ok(())
    })?;
    Ok(())
}

fn f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        String::new()
    }
}

fn positions(a: PositionsArgs, g: &super::Global) -> Result<i32> {
    prepare(&a.out, &["positions.json", "positions.csv", "index.html"])?;
    let placements: Vec<Placement> = if a.untilted {
        PatientPosition::ALL
            .into_iter()
            .map(Placement::new)
            .collect()
    } else {
        Placement::table1()
    };
    let pb = camreg::progress::bar(
        (placements.len() * a.methods.len()) as u64,
        "registering",
        g.quiet,
    );
    let (rows, worst) =
        camreg::eval::positions(&placements, &a.methods, a.out.seed, |_| pb.inc(1))?;
    pb.finish_and_clear();
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_json(
            &a.out.out.join("positions.json"),
            &json!({ "rows": rows, "seed": a.out.seed }),
            a.out.force,
        )?;
        let lines: Vec<String> = rows
            .iter()
            .map(|r| {
                let m = r.margin;
                format!(
                    "{},{},{},{},{},{},{},{},{},{},{},{:.3},{},{},{}",
                    r.placement.position.name(),
                    r.placement.roll_deg,
                    r.placement.yaw_deg,
                    r.method.name(),
                    r.verdict,
                    r.template.map(|t| t.to_string()).unwrap_or_default(),
                    f(r.coarse_tre_mm),
                    f(r.fine_tre_mm),
                    f(r.fine_tre_max_mm),
                    r.predicted_tre_mm.map(f).unwrap_or_default(),
                    f(r.sre_mm),
                    r.time_s,
                    m.map(|m| f(m.rotation_deg)).unwrap_or_default(),
                    m.map(|m| f(m.translation_mm)).unwrap_or_default(),
                    m.map(|m| f(m.fraction)).unwrap_or_default(),
                )
            })
            .collect();
        write_csv(
        &a.out.out.join("positions.csv"),
        "position,roll_deg,yaw_deg,method,verdict,template,coarse_tre_mm,fine_tre_mm,fine_tre_max_mm,predicted_tre_mm,sre_mm,time_s,fine_moved_deg,fine_moved_mm,basin_fraction",
        &lines,
        a.out.force,
    )?;
        println!(
            "{:<14} {:>5} {:>5} {:<10} {:>9} {:>9} {:>9} {:>7}  verdict",
            "position", "roll", "yaw", "method", "coarse mm", "fine mm", "pred mm", "basin"
        );
        for r in &rows {
            let basin = r.margin.map(|m| m.fraction).unwrap_or(f64::NAN);
            println!(
                "{:<14} {:>5} {:>5} {:<10} {:>9.3} {:>9.3} {:>9.3} {:>6.0}%  {}{}",
                r.placement.position.name(),
                r.placement.roll_deg,
                r.placement.yaw_deg,
                r.method.name(),
                r.coarse_tre_mm,
                r.fine_tre_mm,
                r.predicted_tre_mm.unwrap_or(f64::NAN),
                100.0 * basin,
                r.error.as_deref().unwrap_or(&r.verdict),
                if r.margin.is_some_and(|m| m.only_just_landed()) {
                    " (coarse pose only just landed)"
                } else {
                    ""
                }
            );
        }
        camreg::eval::pages::positions_page(&rows, worst.as_ref())?
            .write(&a.out.out, a.out.force)?;
        println!("-> {} (index.html: the report)", a.out.out.display());
        let bad = rows.iter().filter(|r| r.verdict != "ok").count();
        Ok(if bad == 0 {
            0
        } else {
            super::not_ok(
                "eval positions",
                format!(
                    "{bad} of {} registrations not ok (see the table)",
                    rows.len()
                ),
            )
        })
    })
}

fn stability(a: StabilityArgs, g: &super::Global) -> Result<i32> {
    prepare(&a.out, &["stability.json", "stability.csv", "index.html"])?;
    // an experiment of more runs than a week holds is a typo
    camreg::limits::check_count("runs", a.runs, 1, 100_000)?;
    let pb = camreg::progress::bar(
        a.runs.saturating_mul(a.positions.len()) as u64,
        "mark variations",
        g.quiet,
    );
    let (rows, worst) = camreg::eval::stability(&a.positions, a.runs, a.out.seed, || pb.inc(1))?;
    pb.finish_and_clear();
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_json(
            &a.out.out.join("stability.json"),
            &json!({ "rows": rows, "seed": a.out.seed }),
            a.out.force,
        )?;
        let mut lines = Vec::new();
        for r in &rows {
            for s in &r.samples {
                lines.push(format!(
                    "{},{:.2},{:.2},{:.2},{:.2},{:.3},{},{},{}",
                    r.position.name(),
                    s.strip.along_mm[0],
                    s.strip.along_mm[1],
                    s.strip.across_mm[0],
                    s.strip.across_mm[1],
                    s.strip.deflection_rad.to_degrees(),
                    f(s.coarse_tre_mm),
                    f(s.fine_tre_mm),
                    s.verdict_ok
                ));
            }
        }
        write_csv(
        &a.out.out.join("stability.csv"),
        "position,along_minus_mm,along_plus_mm,across_minus_mm,across_plus_mm,deflection_deg,coarse_tre_mm,fine_tre_mm,verdict_ok",
        &lines,
        a.out.force,
    )?;
        println!(
            "{:<14} {:>4} {:>4} {:>6}  fine TRE min / q1 / median / q3 / max (mm)",
            "position", "runs", "ok", "failed"
        );
        for r in &rows {
            let q = r.fine_tre_mm;
            println!(
                "{:<14} {:>4} {:>4} {:>6}  {}",
                r.position.name(),
                r.runs,
                r.ok,
                r.failed,
                q.map(|q| format!(
                    "{:.3} / {:.3} / {:.3} / {:.3} / {:.3}",
                    q.min, q.q1, q.median, q.q3, q.max
                ))
                .unwrap_or_else(|| "-".into())
            );
        }
        camreg::eval::pages::stability_page(&rows, worst.as_ref())?
            .write(&a.out.out, a.out.force)?;
        println!("-> {} (index.html: the report)", a.out.out.display());
        let (ok, runs) = rows.iter().fold((0, 0), |(o, n), r| (o + r.ok, n + r.runs));
        Ok(if ok == runs {
            0
        } else {
            super::not_ok(
                "eval stability",
                format!("{} of {runs} runs not ok (see the table)", runs - ok),
            )
        })
    })
}

fn images(a: ImagesArgs, g: &super::Global) -> Result<i32> {
    prepare(&a.out, &["images.json", "images.csv", "index.html"])?;
    let p = camreg::eval::ImagesParams {
        capture: camreg::sim::rgbd::RgbdParams {
            width: a.width,
            height: a.height,
            scene: camreg::sim::scene::SceneParams {
                placement: Placement::new(a.position),
                ..Default::default()
            },
            ..Default::default()
        },
        repeats: a.repeats,
        seed: a.out.seed,
    };
    camreg::limits::check_count("repeats", a.repeats, 1, 1000)?;
    camreg::limits::check_count("views", a.views.len(), 1, 1000)?;
    for &v in &a.views {
        camreg::limits::check_count("views", v, 1, camreg::limits::MAX_FRAMES)?;
    }
    let pb = camreg::progress::bar(
        a.views.len().saturating_mul(a.repeats) as u64,
        "captures",
        g.quiet,
    );
    let (rows, worst) = camreg::eval::images(&a.views, &p, || pb.inc(1))?;
    pb.finish_and_clear();
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_json(
            &a.out.out.join("images.json"),
            &json!({ "rows": rows, "seed": a.out.seed }),
            a.out.force,
        )?;
        let lines: Vec<String> = rows
            .iter()
            .map(|r| {
                let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
                format!(
                    "{},{},{},{},{},{}",
                    r.views,
                    r.repeats,
                    r.tre.map(|q| f(q.mean)).unwrap_or_default(),
                    r.tre.map(|q| f(q.max)).unwrap_or_default(),
                    f(r.repeatability_mm),
                    f(mean(&r.completeness))
                )
            })
            .collect();
        write_csv(
            &a.out.out.join("images.csv"),
            "views,repeats,tre_mean_mm,tre_max_mm,repeatability_mm,completeness",
            &lines,
            a.out.force,
        )?;
        println!(
            "{:>5} {:>12} {:>12} {:>16} {:>12}",
            "views", "TRE mean mm", "TRE max mm", "repeatability mm", "completeness"
        );
        for l in &lines {
            let c: Vec<&str> = l.split(',').collect();
            println!(
                "{:>5} {:>12} {:>12} {:>16} {:>12}",
                c[0], c[2], c[3], c[4], c[5]
            );
        }
        camreg::eval::pages::images_page(&rows, worst.as_ref())?.write(&a.out.out, a.out.force)?;
        println!("-> {} (index.html: the report)", a.out.out.display());
        Ok(0)
    })
}

fn completeness(a: CompletenessArgs, g: &super::Global) -> Result<i32> {
    use camreg::eval::completeness::{completeness_experiment, CompletenessParams};
    prepare(
        &a.out,
        &["completeness.json", "completeness.csv", "index.html"],
    )?;
    let p = CompletenessParams {
        capture: camreg::sim::rgbd::RgbdParams {
            views: a.of,
            width: a.width,
            height: a.height,
            seed: a.out.seed,
            // exact poses: the figures are the stereo's own
            robot_noise_mm: 0.0,
            robot_noise_deg: 0.0,
            hand_eye_error_mm: 0.0,
            hand_eye_error_deg: 0.0,
            scene: camreg::sim::scene::SceneParams {
                placement: Placement::new(a.position),
                ..Default::default()
            },
            ..Default::default()
        },
        mvs: camreg::reconstruct::mvs::MvsParams {
            level: a.level,
            two_view: a.two_view_baseline,
            ..Default::default()
        },
        counts: a.views.clone(),
        repeats: a.repeats,
        seed: a.out.seed,
    };
    let total: usize = a
        .views
        .iter()
        .map(|&n| if n == a.of { 1 } else { a.repeats })
        .sum();
    let work = tempfile::tempdir().context("creating a working folder")?;
    let pb = camreg::progress::bar(1 + total as u64, "reconstructions", g.quiet);
    let (c, worst) = completeness_experiment(&p, work.path(), || pb.inc(1))?;
    pb.finish_and_clear();
    camreg::io::all_or_nothing(|| {
        write_json(
            &a.out.out.join("completeness.json"),
            &json!({ "experiment": c, "seed": a.out.seed, "views_captured": a.of,
                     "width": a.width, "height": a.height, "level": a.level }),
            a.out.force,
        )?;
        let run_line = |n: usize, k: usize, r: &camreg::eval::completeness::CompletenessRun| {
            format!(
                "{n},{k},{},{},{},{},{}",
                f(r.of_reference),
                f(r.of_visible),
                f(r.accuracy_mm),
                r.points_head,
                f(r.seconds)
            )
        };
        let mut lines = vec![run_line(a.of, 0, &c.all)];
        for row in &c.rows {
            for (k, r) in row.runs.iter().enumerate() {
                lines.push(run_line(row.views, k + 1, r));
            }
        }
        write_csv(
            &a.out.out.join("completeness.csv"),
            "views,draw,of_reference,of_visible,accuracy_mm,points_head,seconds",
            &lines,
            a.out.force,
        )?;
        println!(
            "{:>5} {:>8} {:>16} {:>16} {:>12}",
            "views", "subsets", "of all-view %", "of visible %", "accuracy mm"
        );
        for row in &c.rows {
            let mean = |v: fn(&camreg::eval::completeness::CompletenessRun) -> f64| {
                row.runs.iter().map(v).sum::<f64>() / row.runs.len().max(1) as f64
            };
            println!(
                "{:>5} {:>8} {:>16.1} {:>16.1} {:>12.3}",
                row.views,
                row.runs.len(),
                100.0 * mean(|r| r.of_reference),
                100.0 * mean(|r| r.of_visible),
                mean(|r| r.accuracy_mm)
            );
        }
        camreg::eval::pages::completeness_page(&c, &p, worst.as_ref())?
            .write(&a.out.out, a.out.force)?;
        println!("-> {} (index.html: the report)", a.out.out.display());
        Ok(0)
    })
}

fn placement(a: PlacementArgs) -> Result<i32> {
    camreg::io::check_output(&a.out, a.force)?;
    let base_from_ct: Pose<Base, Ct> =
        Pose::from_iso(read_transform(&a.registration, "T_base_ct")?);
    let plan = super::position::read_plan(&a.plan)?;
    let Plan::Trajectory {
        entry,
        target,
        standoff_mm,
    } = plan
    else {
        anyhow::bail!(
            "{}: placement errors need entry_ct, target_ct and standoff_mm",
            a.plan.display()
        );
    };
    let measured: Vec<Iso3> = read_pose_file(&a.measured, a.pose_unit)
        .with_context(|| format!("reading {}", a.measured.display()))?
        .iter()
        .map(|p| *p.iso())
        .collect();
    let (entry_b, target_b) = (
        base_from_ct.transform_point(&entry),
        base_from_ct.transform_point(&target),
    );
    let mut rows = Vec::new();
    for m in &measured {
        // The planned frame takes the measured tool's spin, so only its axis counts.
        let hint = base_from_ct
            .inverse()
            .transform_vector(&(m.rotation * nalgebra::Vector3::x()));
        let planned = base_from_ct * tool_pose(&plan, Some(hint))?;
        rows.push(placement_error(
            planned.iso(),
            &entry_b,
            &target_b,
            standoff_mm,
            m,
        ));
    }
    // Mean, sd and max of each error, in the unit its name carries.
    let col = |f: fn(&camreg::metrics::PlacementError) -> f64| -> Result<serde_json::Value> {
        let s = DistanceStats::of(&rows.iter().map(f).collect::<Vec<_>>())?;
        Ok(json!({"mean": s.mean_mm, "sd": s.sd_mm, "max": s.max_mm, "count": s.count}))
    };
    let out = json!({
        "placements": rows,
        "e_p_mm": col(|r| r.e_p_mm)?,
        "e_v_deg": col(|r| r.e_v_deg)?,
        "e_t_mm": col(|r| r.e_t_mm)?,
        "e_r_deg": col(|r| r.e_r_deg)?,
        "entry_base": entry_b.coords.as_slice(),
        "target_base": target_b.coords.as_slice(),
        "standoff_mm": standoff_mm,
    });
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_json(&a.out, &out, a.force)?;
        let mean = |f: fn(&camreg::metrics::PlacementError) -> f64| {
            rows.iter().map(f).sum::<f64>() / rows.len() as f64
        };
        println!(
            "{} placements: e_p {:.2} mm, e_v {:.2}°, e_t {:.2} mm, e_r {:.2}° (means) -> {}",
            rows.len(),
            mean(|r| r.e_p_mm),
            mean(|r| r.e_v_deg),
            mean(|r| r.e_t_mm),
            mean(|r| r.e_r_deg),
            a.out.display()
        );
        Ok(0)
    })
}

fn representation(a: RepresentationArgs, g: &super::Global) -> Result<i32> {
    prepare(
        &a.out,
        &["representation.json", "representation.csv", "index.html"],
    )?;
    if a.levels.iter().any(|k| !(k.is_finite() && *k >= 0.0)) {
        anyhow::bail!(
            "--levels are non-negative multiples, e.g. 0,1,2,5; got {:?}",
            a.levels
        );
    }
    let d = camreg::sim::rgbd::RgbdParams::default();
    let levels: Vec<camreg::eval::ErrorLevel> = a
        .levels
        .iter()
        .map(|&k| camreg::eval::ErrorLevel::scaled(k))
        .collect();
    let capture = camreg::sim::rgbd::RgbdParams {
        width: a.width,
        height: a.height,
        ..d
    };
    let pb = camreg::progress::bar(levels.len() as u64, "captures", g.quiet);
    let (rows, worst) = camreg::eval::representation(&levels, &capture, a.out.seed, || pb.inc(1))?;
    pb.finish_and_clear();
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_json(
            &a.out.out.join("representation.json"),
            &json!({ "rows": rows, "seed": a.out.seed }),
            a.out.force,
        )?;
        let lines: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{},{},{},{},{},{},{},{},{},{},{}",
                    r.hand_eye_error_mm,
                    r.hand_eye_error_deg,
                    r.robot_noise_mm,
                    r.robot_noise_deg,
                    r.points,
                    f(r.representation.rms_mm),
                    f(r.representation.mean_mm),
                    f(r.representation.sd_mm),
                    f(r.localisation.rms_mm),
                    f(r.localisation.mean_mm),
                    f(r.localisation.sd_mm)
                )
            })
            .collect();
        write_csv(
        &a.out.out.join("representation.csv"),
        "hand_eye_error_mm,hand_eye_error_deg,robot_noise_mm,robot_noise_deg,points,representation_rmse_mm,representation_mean_mm,representation_sd_mm,localisation_rmse_mm,localisation_mean_mm,localisation_sd_mm",
        &lines,
        a.out.force,
    )?;
        camreg::eval::pages::representation_page(&rows, worst.as_ref())?
            .write(&a.out.out, a.out.force)?;
        println!(
            "{:>16} {:>16} {:>18} {:>18}",
            "hand-eye mm/°", "points", "representation mm", "localisation mm"
        );
        for r in &rows {
            println!(
                "{:>16} {:>16} {:>18.3} {:>18.3}",
                format!("{:.2}/{:.3}", r.hand_eye_error_mm, r.hand_eye_error_deg),
                r.points,
                r.representation.rms_mm,
                r.localisation.rms_mm
            );
        }
        println!("-> {} (index.html: the report)", a.out.out.display());
        Ok(0)
    })
}

fn error_budget(a: ErrorBudgetArgs, g: &super::Global) -> Result<i32> {
    use camreg::eval::error_budget as eb;
    prepare(&a.out, &["runs.csv", "summary.json", "index.html"])?;
    let p = eb::BudgetParams {
        runs: a.runs,
        seed: a.out.seed,
        capture: a.capture,
        width: a.width,
        height: a.height,
        rgb_width: a.rgb_width,
        rgb_height: a.rgb_height,
    };
    // the count is checked by the experiment; the bar only must not overflow first
    let pb = camreg::progress::bar(
        a.runs.saturating_mul(a.capture.paths().len()) as u64,
        "runs",
        g.quiet,
    );
    let (runs, worst) = eb::error_budget(&p, || pb.inc(1))?;
    pb.finish_and_clear();
    let summaries = eb::summarise(&runs)?;
    let lines: Vec<String> = runs
        .iter()
        .flat_map(|r| {
            r.targets.iter().map(move |t| {
                format!(
                    "{},{},{},{},{},{},{}",
                    r.run,
                    r.path.name(),
                    t.target,
                    f(t.predicted_mm),
                    f(t.bound95_mm),
                    f(t.true_mm),
                    f(t.median_mm)
                )
            })
        })
        .collect();
    let by_path: serde_json::Map<String, serde_json::Value> = summaries
        .iter()
        .map(|s| Ok((s.path.name().to_string(), serde_json::to_value(s)?)))
        .collect::<Result<_>>()?;
    // every output of the experiment, or none of them
    camreg::io::all_or_nothing(|| {
        write_csv(
            &a.out.out.join("runs.csv"),
            "run,path,target,predicted_mm,bound95_mm,true_mm,median_mm",
            &lines,
            a.out.force,
        )?;
        write_json(
            &a.out.out.join("summary.json"),
            &json!({ "summary": by_path, "params": p, "runs": runs }),
            a.out.force,
        )?;
        camreg::eval::pages::error_budget_page(&runs, &summaries, &worst)?
            .write(&a.out.out, a.out.force)?;
        for s in &summaries {
            println!("{}: {}", s.path.name(), s.line());
        }
        println!("-> {} (index.html: the report)", a.out.out.display());
        Ok(0)
    })
}
