//! The `demcal` command line: check material specs, report time steps, run and calibrate tests.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 invalid input (bad arguments, spec or file).
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod cli_calibrate;
mod cli_run;
mod cli_tradeoff;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use demcal::material::{MaterialSpec, RollingModel};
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
    Bench(BenchArgs),
    /// Run one calibration test (volume, slide, repose) at given parameters, with its plots.
    Run(cli_run::RunArgs),
    /// Calibrate a material: volume, surface friction and internal friction tests in order.
    Calibrate(cli_calibrate::CalibrateArgs),
    /// Measure speed against accuracy: each test over a grid of fidelity knobs and seeds.
    Tradeoff(cli_tradeoff::TradeoffArgs),
}

/// Arguments of `demcal check`.
#[derive(Debug, clap::Args)]
struct CheckArgs {
    /// Material spec (TOML).
    file: PathBuf,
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

/// Arguments of `demcal bench`.
#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// Numbers of balls to pour, comma separated.
    #[arg(long, value_name = "N,N,..", value_delimiter = ',', default_values_t = [1000usize, 4000, 10000])]
    sizes: Vec<usize>,
    /// Simulated time of each run, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 0.5,
        allow_negative_numbers = true
    )]
    sim_seconds: f64,
    /// Seed of the lattice jitter.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print exactly one JSON object on stdout instead of the table (and no progress).
    #[arg(long)]
    json: bool,
    /// Instead of the pour: time one repose evaluation and one whole calibration of a
    /// material (`--material`) at a preset (`--fidelity`, default standard).
    #[arg(long)]
    throughput: bool,
    /// Material spec for `--throughput`.
    #[arg(long, requires = "throughput")]
    material: Option<PathBuf>,
    /// Preset for `--throughput`.
    #[arg(long, value_enum, default_value_t = cli_run::FidelityArg::Standard, requires = "throughput")]
    fidelity: cli_run::FidelityArg,
}

/// `demcal bench --throughput`: one repose evaluation and one whole calibration.
fn throughput_cmd(args: &BenchArgs) -> anyhow::Result<()> {
    let path = args.material.as_ref().ok_or_else(|| {
        invalid_input(anyhow::anyhow!(
            "--throughput needs --material FILE (e.g. fixtures/materials/glass_beads.toml)"
        ))
    })?;
    let spec = load_spec(path, &[])?;
    let fidelity: demcal::procedures::Fidelity = args.fidelity.into();
    let scratch = std::env::temp_dir().join(format!("demcal-throughput-{}", std::process::id()));
    if !args.json {
        eprintln!(
            "timing one repose evaluation and one whole calibration of '{}' ({} preset)...",
            spec.name,
            fidelity.name()
        );
    }
    let result = demcal::bench::throughput::measure(&spec, fidelity, &scratch);
    // The scratch calibration is only a means to time it.
    let _ = std::fs::remove_dir_all(&scratch);
    let jobs = result?;
    if args.json {
        println!("{}", serde_json::to_string(&jobs)?);
        return Ok(());
    }
    println!(
        "  {:<40} {:>8} {:>5} {:>9} {:>8} {:>12} {:>7}",
        "job", "wall s", "sims", "particles", "sim s", "part-steps/s", "rapier"
    );
    for j in &jobs {
        println!(
            "  {:<40} {:>8.1} {:>5} {:>9} {:>8.2} {:>12.3e} {:>6.1}%",
            j.job,
            j.wall_s,
            j.simulations,
            j.particles,
            j.sim_s,
            j.particle_steps_per_s,
            100.0 * j.rapier_share
        );
    }
    Ok(())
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check(args) => check(&args),
        Command::Timestep(args) => timestep_cmd(&args),
        Command::Bench(args) => bench_cmd(&args),
        Command::Run(args) => cli_run::run_cmd(&args),
        Command::Calibrate(args) => cli_calibrate::calibrate_cmd(&args),
        Command::Tradeoff(args) => cli_tradeoff::tradeoff_cmd(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(exit_code(&err))
        }
    }
}

/// 2 for invalid input (a marked error, or a spec that does not parse or validate), else 1.
fn exit_code(err: &anyhow::Error) -> u8 {
    let input = err.chain().any(|e| {
        e.is::<InvalidInput>()
            || matches!(
                e.downcast_ref::<demcal::Error>(),
                Some(demcal::Error::Parse { .. } | demcal::Error::Invalid { .. })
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
    println!("ok: {}", args.file.display());
    println!("  name              {}", spec.name);
    let (lo, hi) = p.radius_range();
    if p.radius.is_some() {
        println!("  radius            {} m (monodisperse)", lo);
    } else {
        println!("  radius            {} - {} m (uniform in radius)", lo, hi);
    }
    println!("  density           {} kg/m^3", p.density);
    println!("  youngs_modulus    {:e} Pa", p.youngs_modulus);
    println!("  poisson_ratio     {}", p.poisson_ratio);
    println!("  restitution       {}", p.restitution);
    println!("  friction          {}", p.friction);
    println!(
        "  rolling_friction  {} ({} model)",
        p.rolling_friction,
        match p.rolling_model {
            RollingModel::Epsd => "epsd",
            RollingModel::Constant => "constant",
        }
    );
    if spec.surfaces.is_empty() {
        println!("  surfaces          (none)");
    }
    for (name, s) in &spec.surfaces {
        println!(
            "  surface {name:<9} friction {}, rolling_friction {}, restitution {}",
            s.friction,
            s.rolling_friction,
            s.restitution_or(p.restitution)
        );
    }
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
        println!("  targets           (none)");
    }
    for line in targets {
        println!("  target            {line}");
    }
    match &spec.rig.repose {
        None => println!("  rig.repose        (none: the preset's lifted funnel)"),
        Some(r) => {
            let given: Vec<String> = r
                .given()
                .into_iter()
                .map(|(k, v)| format!("{k} {v} {}", rig_unit(k)))
                .collect();
            let rest = if given.is_empty() {
                "every dimension from the preset".to_string()
            } else {
                given.join(", ")
            };
            println!("  rig.repose        {}: {rest}", r.method.name());
        }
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
    for (flag, v) in [("--v-max", args.v_max), ("--normk", args.normk)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(invalid_input(anyhow::anyhow!(
                "{flag} = {v}: must be a finite number > 0"
            )));
        }
    }
    let spec = load_spec(&args.file, &args.set)?;
    let inputs = TimestepInputs::from_material(&spec, args.v_max, args.normk);
    inputs.validate().map_err(invalid_input)?;
    let t = timestep::critical_timesteps(&inputs);
    if args.json {
        let text = serde_json::to_string(&t).context("serialising the time steps as JSON")?;
        println!("{text}");
    } else {
        print_table(&spec, &t);
    }
    Ok(())
}

fn print_table(spec: &MaterialSpec, t: &CriticalTimesteps) {
    let i = &t.inputs;
    println!("{}: critical time steps", spec.name);
    println!(
        "  r = {} m (smallest), rho = {} kg/m^3, E = {:e} Pa, nu = {}, v_max = {} m/s, NORMK = {}",
        i.radius, i.density, i.youngs_modulus, i.poisson_ratio, i.v_max, i.normk
    );
    let limiting = t.limiting();
    println!("  {:<10} {:>12} {:>12}", "estimate", "s", "us");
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
        println!("  {name:<10} {v:>12.4e} {:>12.3}{mark}", v * 1e6);
    }
    println!(
        "  {:<10} {:>12.4e} {:>12.3}  = {} x {limiting}",
        "dt",
        t.dt_s,
        t.dt_s * 1e6,
        timestep::SAFETY_FACTOR
    );
    println!(
        "note: rapier is an impulse solver with soft contacts; these are the classic DEM \
         (penalty-spring) limits, reported for reference. The step demcal uses comes from the \
         sim settings."
    );
}

/// `demcal bench`: demcal vs bare rapier stepping of the same box pour, one row a size.
fn bench_cmd(args: &BenchArgs) -> anyhow::Result<()> {
    use demcal::bench::{self, BenchReport, TARGET_CPU_PER_SIM_S_4000, TARGET_OVERHEAD_PCT};
    if args.throughput {
        return throughput_cmd(args);
    }
    if args.sizes.is_empty() || args.sizes.contains(&0) {
        return Err(invalid_input(anyhow::anyhow!(
            "--sizes {:?}: every size must be a number of balls >= 1",
            args.sizes
        )));
    }
    let s = args.sim_seconds;
    if !(s.is_finite() && s > 0.0) {
        return Err(invalid_input(anyhow::anyhow!(
            "--sim-seconds = {s}: must be a finite number > 0"
        )));
    }
    let mut runs = Vec::with_capacity(args.sizes.len());
    for &n in &args.sizes {
        let bar = if args.json {
            indicatif::ProgressBar::hidden()
        } else {
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix:>12} {msg} [{bar:30}] {pos}/{len} steps, {elapsed}",
                )
                .context("progress bar template")?
                .progress_chars("=> "),
            );
            bar.set_prefix(format!("{n} balls"));
            bar
        };
        let run = bench::measure_with_progress(n, s, args.seed, |done, total| {
            if bar.length() != Some(total) {
                bar.set_length(total);
                bar.set_message("demcal + bare, alternating");
            }
            bar.set_position(done);
        })
        .with_context(|| format!("benchmark of {n} balls"))?;
        bar.finish_and_clear();
        runs.push(run);
    }
    if args.json {
        let report = BenchReport {
            runs,
            target_overhead_pct: TARGET_OVERHEAD_PCT,
            target_cpu_per_sim_s_4000: TARGET_CPU_PER_SIM_S_4000,
        };
        let text = serde_json::to_string(&report).context("serialising the benchmark as JSON")?;
        println!("{text}");
        return Ok(());
    }
    println!(
        "box pour of 5 mm glass beads, {s} simulated s each, stepped in turn in one process; \
         CPU s of the stepping thread per simulated s"
    );
    println!(
        "  {:>6} {:>6} {:>8} {:>8} {:>9} {:>11} {:>8} {:>9} {:>9} {:>7}",
        "balls",
        "steps",
        "demcal",
        "bare",
        "rolling+",
        "rapier-like",
        "ratio",
        "moving ms",
        "resting",
        "asleep"
    );
    for r in &runs {
        let resting = r
            .resting_ms_per_step
            .map_or("-".to_string(), |ms| format!("{ms:.2}"));
        println!(
            "  {:>6} {:>6} {:>8.2} {:>8.2} {:>8.1}% {:>11.2} {:>8.2} {:>9.2} {:>9} {:>6.0}%",
            r.particles,
            r.steps,
            r.cpu_per_sim_s_demcal,
            r.cpu_per_sim_s_bare,
            r.rolling_overhead_pct,
            r.cpu_per_sim_s_rapier_like,
            r.ratio_to_rapier_like,
            r.moving_ms_per_step,
            resting,
            100.0 * r.resting_asleep
        );
    }
    let worst = runs
        .iter()
        .map(|r| r.rolling_overhead_pct)
        .fold(f64::MIN, f64::max);
    println!(
        "target: rolling resistance + guard <= {TARGET_OVERHEAD_PCT} % over bare rapier: {}",
        if worst <= TARGET_OVERHEAD_PCT as f64 {
            "met".to_string()
        } else {
            format!("NOT met (worst {worst:.1} %)")
        }
    );
    if let Some(r) = runs.iter().find(|r| r.particles == 4000) {
        println!(
            "target: 4000 balls <= {TARGET_CPU_PER_SIM_S_4000} CPU s per simulated s: {} ({:.2})",
            if r.cpu_per_sim_s_demcal <= TARGET_CPU_PER_SIM_S_4000 {
                "met"
            } else {
                "NOT met"
            },
            r.cpu_per_sim_s_demcal
        );
    }
    println!(
        "note: demcal = rolling resistance + guard at demcal's settings; bare = the same scene \
         and settings without them; rapier-like = bare at 1/240 s, 4 substeps, 300 Hz, 1 PGS \
         iteration; ratio = demcal / rapier-like. moving = CPU ms per demcal step during the \
         pour, resting = once nine grains in ten sleep (asleep: the share then; '-': the bed \
         did not come to rest within 4 simulated s). The worlds step in turn so all see the same machine load."
    );
    Ok(())
}
