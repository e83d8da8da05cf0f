//! Command-line definitions: each option once, with its help; validated before work starts.

mod align;
mod bag;
mod calibrate;
mod capture;
mod case;
mod cloud;
mod ct;
mod demo;
mod eval;
mod guide;
mod igtl;
mod position;
mod register;
mod sim;
mod track;
mod view;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};

use camreg::io::Unit;

/// Camera-based, markerless patient-to-image registration for surgical robotics.
#[derive(Debug, Parser)]
#[command(name = "camreg", version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    pub global: Global,
    #[command(subcommand)]
    pub command: Command,
}

/// Options every subcommand takes.
#[derive(Debug, Args)]
pub struct Global {
    /// No progress bars, warnings and errors only.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// More log output (-v info is the default; -vv debug).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Register a source cloud to a target cloud or mesh by ICP.
    #[command(after_help = align::EXAMPLE)]
    Align(align::AlignArgs),
    /// Write a synthetic head surface-registration case (truth known) in the peer-benchmark layout.
    #[command(after_help = case::EXAMPLE)]
    BenchCase(case::CaseArgs),
    /// Run the whole job on a simulated head and score it against the truth.
    #[command(after_help = demo::EXAMPLE)]
    Demo(demo::DemoArgs),
    /// Register the CT skin to the intra-operative head surface (T_base_ct with a quality report).
    #[command(after_help = register::EXAMPLE)]
    Register(register::RegisterArgs),
    /// Make a capture folder: import images with robot poses, or drive the simulator through presets.
    #[command(after_help = capture::CAPTURE_EXAMPLE)]
    Capture(Box<capture::CaptureArgs>),
    /// Plan capture poses on two arcs around the head (a presets file the robot side can play).
    Presets(capture::PresetsArgs),
    /// Simulate a capture of a head whose truth is known (RGB or RGB-D).
    #[command(after_help = sim::SIMULATE_EXAMPLE)]
    Simulate(sim::SimulateArgs),
    /// Reconstruct a capture folder into a cloud in the base frame: depth fusion (leaves or
    /// TSDF) for RGB-D captures, multi-view stereo for RGB ones.
    Reconstruct(sim::ReconstructArgs),
    /// Camera intrinsics, hand-eye, calibration poses, pivot and bracket calibration.
    #[command(subcommand, after_help = calibrate::EXAMPLE)]
    Calibrate(calibrate::CalibrateCommand),
    /// Evaluation: seed 002's experiments on simulated heads (positions, stability, images), and
    /// placement errors of measured tool poses against a plan.
    #[command(subcommand)]
    Eval(eval::EvalCommand),
    /// OpenIGTLink: send a TRANSFORM or STRING, or listen and log messages.
    #[command(subcommand, after_help = igtl::EXAMPLE)]
    Igtl(igtl::IgtlCommand),
    /// The flange goal pose for a plan in CT (entry, target, stand-off), from a registration.
    #[command(after_help = position::EXAMPLE)]
    Position(position::PositionArgs),
    /// Live guidance at the robot: a page following the streamed flange pose against the plan.
    #[command(after_help = guide::EXAMPLE)]
    Guide(guide::GuideArgs),
    /// CT volumes: info, skin surface.
    #[command(subcommand)]
    Ct(ct::CtCommand),
    /// ROS bag v2.0 recordings (the RealSense .bag container): connections, topics, counts.
    #[command(subcommand)]
    Bag(bag::BagCommand),
    /// Point-cloud operations: info, downsample, outliers, normals, plane, sphere, cluster, crop, convert.
    #[command(subcommand)]
    Cloud(cloud::CloudCommand),
    /// Look at clouds, meshes, CT skins, captures and registrations in an interactive 3D page.
    #[command(after_help = view::EXAMPLE)]
    View(view::ViewArgs),
    /// Follow the registered head in every new RGB-D frame: tracking, moved or lost, per frame.
    #[command(after_help = track::EXAMPLE)]
    Track(track::TrackArgs),
}

/// An input file with its declared unit.
#[derive(Debug, Args, Clone)]
pub struct Input {
    /// Input cloud or mesh (.ply, .pcd, .stl, .obj).
    pub input: PathBuf,
    /// Unit of the input's coordinates; camreg converts to mm.
    #[arg(long, value_parser = crate::cli::choice::<Unit>(), default_value = "mm")]
    pub unit: Unit,
}

/// An output file.
#[derive(Debug, Args, Clone)]
pub struct Output {
    /// Output file (.ply or .pcd), written in mm.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Replace the output if it exists.
    #[arg(long)]
    pub force: bool,
    /// Write ASCII instead of binary.
    #[arg(long)]
    pub ascii: bool,
}

impl Output {
    pub fn options(&self) -> camreg::io::WriteOptions {
        camreg::io::WriteOptions {
            ascii: self.ascii,
            force: self.force,
        }
    }
}

pub fn init_logging(g: &Global) {
    let level = if g.quiet {
        "warn"
    } else {
        match g.verbose {
            0 | 1 => "info",
            2 => "debug",
            _ => "trace",
        }
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .without_time()
        .init();
}

pub fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        Command::Align(a) => align::run(a, &cli.global),
        Command::Cloud(c) => cloud::run(c, &cli.global),
        Command::Calibrate(c) => calibrate::run(c, &cli.global),
        Command::Ct(c) => ct::run(c),
        Command::Bag(c) => bag::run(c),
        Command::Igtl(c) => igtl::run(c),
        Command::Eval(c) => eval::run(c, &cli.global),
        Command::Position(a) => position::run(a),
        Command::Guide(a) => guide::run(a),
        Command::BenchCase(a) => case::run(a),
        Command::Demo(a) => demo::run(a, &cli.global),
        Command::Register(a) => register::run(a, &cli.global),
        Command::Capture(a) => capture::capture(*a, &cli.global),
        Command::Presets(a) => capture::presets(a),
        Command::Simulate(a) => sim::simulate(a, &cli.global),
        Command::Reconstruct(a) => sim::reconstruct(a, &cli.global),
        Command::View(a) => view::run(a),
        Command::Track(a) => track::run(a, &cli.global),
    }
}

/// `e`, with the input file named when its message does not already say which file it was
/// (library errors speak of "the cloud"; a user needs to know which).
/// Exit code 1, "ran but the result is not good enough", with why in one line on stderr (a
/// non-zero exit never goes unexplained).
pub fn not_ok(command: &str, why: impl std::fmt::Display) -> i32 {
    eprintln!("camreg {command}: {why}");
    1
}

pub fn naming(e: anyhow::Error, input: &std::path::Path) -> anyhow::Error {
    let name = input.display().to_string();
    if format!("{e:#}").contains(&name) {
        e
    } else {
        e.context(format!("processing {name}"))
    }
}

/// Reads a cloud and says which unit it assumed.
pub fn read_cloud(path: &std::path::Path, unit: Unit) -> Result<camreg::cloud::PointCloud> {
    use anyhow::Context;
    let c = camreg::io::read_cloud(path, unit)
        .with_context(|| format!("reading {}", path.display()))?;
    tracing::info!(
        "read {} ({} points), coordinates taken as {} (--unit)",
        path.display(),
        c.len(),
        unit.name()
    );
    Ok(c)
}

/// `HOST:PORT` of a flag, `what` naming it in the error.
pub fn parse_host_port<'a>(s: &'a str, what: &str) -> Result<(&'a str, u16)> {
    s.rsplit_once(':')
        .and_then(|(h, p)| Some((h, p.parse::<u16>().ok()?)))
        .ok_or_else(|| anyhow::anyhow!("{what} {s}: expected HOST:PORT"))
}

/// Parses `a,b,c,...` into exactly `N` numbers.
pub fn parse_numbers<const N: usize>(s: &str, what: &str) -> Result<[f64; N]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("{what}: `{s}` is not a comma-separated list of numbers"))?;
    if v.len() != N || v.iter().any(|x| !x.is_finite()) {
        anyhow::bail!("{what}: expected {N} finite numbers, got `{s}`");
    }
    v.try_into()
        .map_err(|_| anyhow::anyhow!("{what}: expected {N} numbers, got `{s}`"))
}

/// The value parser of a library [`camreg::choice::Choice`]: its names as clap's possible values,
/// with their help lines.
pub(crate) fn choice<T: camreg::choice::Choice>() -> impl clap::builder::TypedValueParser<Value = T>
{
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(
        T::CHOICES
            .iter()
            .map(|&(_, name, help)| clap::builder::PossibleValue::new(name).help(help)),
    )
    .map(|s| camreg::choice::parse::<T>(&s, "value").unwrap_or(T::CHOICES[0].0))
}
