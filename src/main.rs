//! The `demcal` command line: check material specs, report time steps, run and calibrate tests.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 invalid input (bad arguments, spec or file, an
//! output directory another calibration holds), 3 a calibration that missed a target, 130
//! interrupted (Ctrl-C, SIGTERM). A reader that closes the pipe early (`demcal check S | head`)
//! ends the command quietly with 0; any other failure to write stdout (a full disk) is one line
//! on stderr and exit 1.
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `println!` that returns the write's failure instead of panicking: `outln!(...)?`.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::write_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` that returns the write's failure instead of panicking: `out!(...)?`.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::write_stdout(format_args!($($arg)*))
    };
}

/// `eprintln!` that never panics: a closed or full stderr loses the note, not the run.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod cli;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use demcal::material::MaterialSpec;
use demcal::timestep::{self, CriticalTimesteps, TimestepInputs};

/// Calibrate granular materials (DEM parameters) for the rapier3d physics engine.
#[derive(Debug, Parser)]
#[command(name = "demcal", version, about)]
struct Cli {
    /// What to do.
    #[command(subcommand)]
    command: Command,
}

/// The subcommands, one function each.
#[derive(Debug, Subcommand)]
enum Command {
    /// Load and validate a material spec, and print a summary.
    Check(CheckArgs),
    /// Print the classic DEM critical time steps of a material and the chosen step.
    Timestep(TimestepArgs),
    /// Time demcal stepping against bare rapier stepping on box pours of glass beads.
    Bench(cli::bench::BenchArgs),
    /// Run one calibration test (volume, slide, repose) at given parameters, with its plots.
    Run(cli::run::RunArgs),
    /// Calibrate a material: volume, surface friction and internal friction tests in order.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Calibrate several materials at once, each in --out/NAME, and write one summary table.
    Campaign(cli::campaign::CampaignArgs),
    /// Measure speed against accuracy: each test over a grid of fidelity knobs and seeds.
    Tradeoff(cli::tradeoff::TradeoffArgs),
    /// Rerun a calibrated material's targets at other engines (steps, solvers) and print the shift.
    Transfer(cli::transfer::TransferArgs),
    /// Run the LIGGGHTS validation scenes in demcal and print both codes' results side by side.
    Validate(cli::validate::ValidateArgs),
    /// Run one simulation of a batch and record it: what a Slurm array task runs.
    Worker(cli::executor::WorkerArgs),
}

/// Arguments of `demcal check`.
#[derive(Debug, clap::Args)]
struct CheckArgs {
    /// Material spec (TOML).
    file: PathBuf,
    /// The preset whose tests' engine settings are shown and checked.
    #[arg(long, value_enum, default_value_t = cli::run::FidelityArg::Quick)]
    fidelity: cli::run::FidelityArg,
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// Arguments of `demcal timestep`.
#[derive(Debug, clap::Args)]
struct TimestepArgs {
    /// Material spec (TOML).
    file: PathBuf,
    /// Maximum expected impact speed for the Hertz estimate (m/s).
    #[arg(long, value_name = "M_PER_S", default_value_t = timestep::DEFAULT_V_MAX, allow_negative_numbers = true)]
    v_max: f64,
    /// LS-DYNA NORMK penalty scale for the Cundall estimate (typically 0.001-0.1).
    #[arg(long, value_name = "K", default_value_t = timestep::DEFAULT_NORMK, allow_negative_numbers = true)]
    normk: f64,
    /// Override a spec value, e.g. `--set particle.radius=0.002` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Print exactly one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

/// Writing to stdout failed: a reader that closed the pipe, a full disk.
#[derive(Debug)]
struct StdoutFailed(std::io::Error);

impl std::fmt::Display for StdoutFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "writing to stdout: {}", self.0)
    }
}

impl std::error::Error for StdoutFailed {}

/// Writes to stdout (line-buffered), returning a failure as [`StdoutFailed`].
fn write_stdout(args: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .map_err(|e| anyhow::Error::new(StdoutFailed(e)))
}

/// Whether `err` is a reader closing stdout early (`| head`): the command ends quietly.
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<StdoutFailed>()
            .is_some_and(|s| s.0.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Marks an error as caused by the user's input (exit code 2).
#[derive(Debug)]
struct InvalidInput(anyhow::Error);

impl std::fmt::Display for InvalidInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Only the top-level message: the errors wrapped here already include their causes.
        write!(f, "{}", self.0)
    }
}

impl std::error::Error for InvalidInput {}

/// Wraps an error so `main` exits with code 2.
fn invalid_input(err: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(InvalidInput(err.into()))
}

/// A calibration that ran to the end but missed a target (exit code 3): every output is
/// written and the verdicts are in them.
#[derive(Debug)]
struct MissedTargets(String);

impl std::fmt::Display for MissedTargets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl std::error::Error for MissedTargets {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The first Ctrl-C (or SIGTERM) stops the simulations at their next step, and a
    // calibration writes what it has; a second one exits at once.
    let _ = ctrlc::set_handler(|| {
        if demcal::interrupt::requested() {
            std::process::exit(INTERRUPTED.into());
        }
        note!("\nstopping: the simulations end at their next step (Ctrl-C again exits at once)");
        demcal::interrupt::request();
        // Whatever the command is doing, it ends within its grace period (a dry run's is
        // under a second), even in work that never looks at the request.
        if let Some(grace) = demcal::interrupt::grace() {
            std::thread::spawn(move || {
                std::thread::sleep(grace);
                note!("stopping: not finished {grace:?} after the request; exiting");
                std::process::exit(INTERRUPTED.into());
            });
        }
    });
    let result = match cli.command {
        Command::Check(args) => check(&args),
        Command::Timestep(args) => timestep_cmd(&args),
        Command::Bench(args) => cli::bench::bench_cmd(&args),
        Command::Run(args) => cli::run::run_cmd(&args),
        Command::Calibrate(args) => cli::calibrate::calibrate_cmd(&args),
        Command::Campaign(args) => cli::campaign::campaign_cmd(&args),
        Command::Tradeoff(args) => cli::tradeoff::tradeoff_cmd(&args),
        Command::Validate(args) => cli::validate::validate_cmd(&args),
        Command::Transfer(args) => cli::transfer::transfer_cmd(&args),
        Command::Worker(args) => cli::executor::worker_cmd(&args),
    };
    // A study that records failed runs and goes on (tradeoff, validate) ends normally after a
    // stop request, with the runs it finished: still an interrupted command.
    let result = result.and_then(|()| demcal::interrupt::check().map_err(anyhow::Error::new));
    // What is still buffered fails here, not silently at exit.
    let result = result.and_then(|()| {
        std::io::stdout()
            .flush()
            .map_err(|e| anyhow::Error::new(StdoutFailed(e)))
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) if is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            note!("error: {}", one_line(&err));
            ExitCode::from(exit_code(&err))
        }
    }
}

/// The error and its causes, `: `-joined, each cause left out when the text already says it
/// (a library error that prints its source, as `Error::Io` does, would repeat it).
fn one_line(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// Exit code of an interrupted command (128 + SIGINT, as shells report it).
const INTERRUPTED: u8 = 130;

/// 2 for invalid input (a marked error, or a spec that does not parse or validate), 3 for a
/// calibration that missed a target, 130 when interrupted, else 1.
fn exit_code(err: &anyhow::Error) -> u8 {
    if err.chain().any(|e| e.is::<MissedTargets>()) {
        return 3;
    }
    // After a stop request every failure is the stop's: the simulations end with it.
    if demcal::interrupt::requested() {
        return INTERRUPTED;
    }
    let input = err.chain().any(|e| {
        e.is::<InvalidInput>()
            || matches!(
                e.downcast_ref::<demcal::Error>(),
                Some(
                    demcal::Error::Parse { .. }
                        | demcal::Error::Invalid { .. }
                        | demcal::Error::Locked { .. }
                )
            )
    });
    if input {
        2
    } else {
        1
    }
}

/// Loads a spec; every failure (unreadable file, parse, validation) is invalid input.
fn load_spec(path: &Path, overrides: &[String]) -> anyhow::Result<MaterialSpec> {
    MaterialSpec::from_path(path, overrides).map_err(|e| match e {
        // Parse and Io errors already name the file; Invalid names only the field.
        demcal::Error::Invalid { .. } => invalid_input(anyhow::anyhow!("{}: {e}", path.display())),
        other => invalid_input(other),
    })
}

/// `demcal check FILE`: validate and summarise.
fn check(args: &CheckArgs) -> anyhow::Result<()> {
    let spec = load_spec(&args.file, &args.set)?;
    let p = &spec.particle;
    outln!("ok: {}", args.file.display())?;
    outln!("  name              {}", spec.name)?;
    let (lo, hi) = p.radius_range();
    if p.radius.is_some() {
        outln!("  radius            {} m (monodisperse)", lo)?;
    } else {
        outln!("  radius            {} - {} m (uniform in radius)", lo, hi)?;
    }
    outln!("  density           {} kg/m^3", p.density)?;
    outln!("  youngs_modulus    {:e} Pa", p.youngs_modulus)?;
    outln!("  poisson_ratio     {}", p.poisson_ratio)?;
    outln!("  restitution       {}", p.restitution)?;
    outln!("  friction          {}", p.friction)?;
    outln!(
        "  rolling_friction  {} ({} model)",
        p.rolling_friction,
        p.rolling_model.name()
    )?;
    if spec.surfaces.is_empty() {
        outln!("  surfaces          (none)")?;
    }
    for (name, s) in &spec.surfaces {
        outln!(
            "  surface {name:<9} friction {}, rolling_friction {}, restitution {}",
            s.friction,
            s.rolling_friction,
            s.restitution_or(p.restitution)
        )?;
    }
    print_mapping(&spec)?;
    let t = &spec.targets;
    let mut targets = Vec::new();
    if let Some(b) = t.bulk_density {
        targets.push(format!("bulk_density {b} kg/m^3"));
    }
    if let Some(a) = t.angle_of_repose {
        targets.push(format!("angle_of_repose {a} deg"));
    }
    for (name, a) in &t.slide_angle {
        targets.push(format!("slide_angle.{name} {a} deg"));
    }
    if let Some(a) = t.dynamic_angle {
        targets.push(format!("dynamic_angle {a} deg"));
    }
    if let Some(a) = t.internal_friction_angle {
        targets.push(format!("internal_friction_angle {a} deg"));
    }
    if targets.is_empty() {
        outln!("  targets           (none)")?;
    }
    for line in targets {
        outln!("  target            {line}")?;
    }
    match &spec.rig.repose {
        None => outln!(
            "  rig.repose        (none: the preset's fixed-base heap, sized from the target angle)"
        )?,
        Some(r) => {
            let mut given: Vec<String> = r
                .given()
                .into_iter()
                .map(|(k, v)| format!("{k} {v} {}", rig_unit(k)))
                .collect();
            if let Some(reading) = r.reading {
                given.push(format!("reading {}", reading.name()));
            }
            let rest = if given.is_empty() {
                "every dimension from the preset".to_string()
            } else {
                given.join(", ")
            };
            outln!("  rig.repose        {}: {rest}", r.method.name())?;
        }
    }
    match &spec.rig.slide {
        None => outln!("  rig.slide         (none: the preset's chute)")?,
        Some(r) => {
            let given: Vec<String> = r
                .given()
                .iter()
                .map(|(k, v)| format!("{k} {v} m"))
                .collect();
            outln!(
                "  rig.slide         {}; the rest from the preset",
                given.join(", ")
            )?;
        }
    }
    print_engine(&spec, args.fidelity.into())
}

/// `demcal check`: the engine each test runs at, and whether its grains hold; refuses an
/// engine they cannot hold at (exit 2), naming each key and what would hold.
fn print_engine(spec: &MaterialSpec, fidelity: demcal::procedures::Fidelity) -> anyhow::Result<()> {
    let engine = spec.engine();
    let what = match &spec.engine {
        None => "(none: derived, demcal's rules, each test its own)".to_string(),
        Some(e) => e.label(),
    };
    outln!("  engine            {what}")?;
    outln!(
        "  {:<17} {:<7} {:>9} {:>8} {:>4} {:>9} {:>12} {:>11} {:>8} {:>9}  holds",
        format!("at {}", fidelity.name()),
        "test",
        "dt (s)",
        "substeps",
        "PGS",
        "contact",
        "travel/step",
        "prediction",
        "overlap",
        "w dt_sub"
    )?;
    let plans = demcal::procedures::engine_plan(spec, fidelity);
    let mut problems = Vec::new();
    for p in &plans {
        let (s, a) = (&p.settings, &p.assessment);
        outln!(
            "  {:<17} {:<7} {:>9.3e} {:>8} {:>4} {:>6.0} Hz {:>6.2} radii {:>5.2} radii {:>6.1} % {:>9.2}  {}",
            "",
            p.test.name(),
            s.dt,
            s.substeps,
            s.pgs_iterations,
            s.contact_hz,
            a.travel_radii,
            a.prediction_radii,
            100.0 * a.overlap_fraction,
            a.omega_dt_substep,
            if a.holds() { "yes" } else { "NO" },
        )?;
        for e in &a.problems {
            problems.push(format!("{} test: {e}", p.test.name()));
        }
    }
    if spec.engine.is_some() {
        let r_min = spec.particle.radius_range().0;
        let scene = engine.scene_settings(r_min);
        outln!(
            "  a user's scene    dt {:.3e} s, {} substeps, {} PGS iterations, contacts {:.0} Hz \
             (damping {}), prediction {:.4} m, length_unit {} m: `MaterialSpec::scene_settings`",
            scene.dt,
            scene.substeps,
            scene.pgs_iterations,
            scene.contact_hz,
            scene.contact_damping,
            scene.prediction_distance,
            scene.length_unit
        )?;
    }
    if problems.is_empty() {
        return Ok(());
    }
    let least = demcal::sim::engine::least_change(plans.iter().map(|p| &p.assessment));
    Err(invalid_input(anyhow::anyhow!(
        "the grains cannot hold at this engine:\n  {}\nevery test holds with [engine] {least}",
        problems.join("\n  ")
    )))
}

/// `demcal check`: the rapier values the DEM parameters map to.
fn print_mapping(spec: &MaterialSpec) -> anyhow::Result<()> {
    outln!("  rapier (mapped from the DEM values above, demcal::sim::mapping):")?;
    for line in demcal::sim::mapping::describe(spec) {
        outln!("    {line}")?;
    }
    Ok(())
}

/// The unit of a `[rig.repose]` key, for `demcal check`.
fn rig_unit(key: &str) -> &'static str {
    match key {
        "pour_rate" => "grains/s",
        "pour_count" => "grains",
        "pour_speed" | "lift_speed" => "m/s",
        _ => "m",
    }
}

/// `demcal timestep FILE`: the three critical steps and the chosen one.
fn timestep_cmd(args: &TimestepArgs) -> anyhow::Result<()> {
    cli::bounds::decimal("--v-max", args.v_max, timestep::V_MAX_RANGE, " m/s")?;
    cli::bounds::decimal("--normk", args.normk, timestep::NORMK_RANGE, "")?;
    let spec = load_spec(&args.file, &args.set)?;
    let inputs = TimestepInputs::from_material(&spec, args.v_max, args.normk);
    inputs.validate().map_err(invalid_input)?;
    let t = timestep::critical_timesteps(&inputs);
    if args.json {
        let text = serde_json::to_string(&t).context("serialising the time steps as JSON")?;
        outln!("{text}")?;
    } else {
        print_table(&spec, &t)?;
    }
    Ok(())
}

fn print_table(spec: &MaterialSpec, t: &CriticalTimesteps) -> anyhow::Result<()> {
    let i = &t.inputs;
    outln!("{}: critical time steps", spec.name)?;
    outln!(
        "  r = {} m (smallest), rho = {} kg/m^3, E = {:e} Pa, nu = {}, v_max = {} m/s, NORMK = {}",
        i.radius,
        i.density,
        i.youngs_modulus,
        i.poisson_ratio,
        i.v_max,
        i.normk
    )?;
    let limiting = t.limiting();
    outln!("  {:<10} {:>12} {:>12}", "estimate", "s", "us")?;
    for (name, v) in [
        ("Rayleigh", t.rayleigh_s),
        ("Hertz", t.hertz_s),
        ("Cundall", t.cundall_s),
    ] {
        let mark = if name == limiting {
            "  <- limiting"
        } else {
            ""
        };
        outln!("  {name:<10} {v:>12.4e} {:>12.3}{mark}", v * 1e6)?;
    }
    outln!(
        "  {:<10} {:>12.4e} {:>12.3}  = {} x {limiting}",
        "dt",
        t.dt_s,
        t.dt_s * 1e6,
        timestep::SAFETY_FACTOR
    )?;
    outln!(
        "note: rapier is an impulse solver with soft contacts; these are the classic DEM \
         (penalty-spring) limits, reported for reference. The step demcal uses comes from the \
         sim settings."
    )?;
    Ok(())
}
