//! `demcal transfer`: a calibrated material's targets rerun at other engines, with the shift.
use std::path::PathBuf;

use demcal::sim::engine::{self, EngineSpec};

/// Arguments of `demcal transfer`.
#[derive(Debug, clap::Args)]
pub struct TransferArgs {
    /// A calibrated spec (`calibrated.toml`, or any spec with targets).
    pub file: PathBuf,
    /// An engine to rerun the targets at (repeatable): a profile (derived, rapier-default,
    /// game, robot), `KEY=VALUE` pairs over the derived profile, or both, comma-separated:
    /// `game`, `robot,substeps=8`, `dt=0.002`.
    #[arg(
        long = "engine",
        value_name = "PROFILE[,KEY=VALUE...]",
        required = true
    )]
    pub engine: Vec<String>,
    /// Seeds a target at each engine.
    #[arg(long, default_value_t = 3, value_parser = crate::cli::bounds::seed_count)]
    pub seeds: usize,
    /// First seed (0 to 2^53).
    #[arg(long, default_value_t = 1, value_parser = crate::cli::bounds::seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Speed/accuracy preset (the calibration's).
    #[arg(long, value_enum, default_value_t = crate::cli::run::FidelityArg::Quick)]
    pub fidelity: crate::cli::run::FidelityArg,
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Directory for transfer.md, transfer.json and transfer.png.
    #[arg(long, default_value = "out/transfer")]
    pub out: PathBuf,
    /// Print exactly one JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Where the runs go.
    #[command(flatten)]
    pub executor: crate::cli::executor::ExecutorArgs,
}

/// Runs the study and prints the table (or JSON).
pub fn transfer_cmd(args: &TransferArgs) -> anyhow::Result<()> {
    let spec = crate::load_spec(&args.file, &args.set)?;
    crate::cli::bounds::out_dir("--out", &args.out)?;
    let engines = args
        .engine
        .iter()
        .map(|e| EngineSpec::parse(e))
        .collect::<demcal::Result<Vec<_>>>()
        .map_err(crate::invalid_input)?;
    if demcal::transfer::targets(&spec).is_empty() {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "{}: no targets to rerun ([targets] bulk_density, slide_angle, angle_of_repose or \
             dynamic_angle)",
            args.file.display()
        )));
    }
    let last = args.seed.saturating_add(args.seeds as u64 - 1);
    if last > demcal::calibrate::pipeline::MAX_SEED {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "--seed {} with --seeds {}: the last seed would pass 2^53",
            args.seed,
            args.seeds
        )));
    }
    let seeds: Vec<u64> = (args.seed..=last).collect();
    let quiet = args.json;
    let progress = |what: &str| {
        if !quiet {
            note!("transfer: {what}");
        }
    };
    let executor = args.executor.executor(false, args.out.join("slurm"))?;
    let t = demcal::transfer::run(
        &spec,
        &engines,
        args.fidelity.into(),
        &seeds,
        &executor,
        &progress,
    )?;
    let written = t.write(&args.out)?;
    if args.json {
        outln!("{}", serde_json::to_string(&t)?)?;
        return Ok(());
    }
    outln!(
        "{}: the targets at {} engines ({} preset, {} seeds each; engine profiles: {})",
        t.material,
        t.engines.len(),
        t.fidelity.name(),
        seeds.len(),
        engine::profile_names()
    )?;
    out!("{}", t.markdown())?;
    for p in written {
        outln!("  wrote {}", p.display())?;
    }
    Ok(())
}
