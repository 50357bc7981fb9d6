//! `demcal validate`: demcal's side of the LIGGGHTS validation suite, next to the reference.
use std::path::PathBuf;

use anyhow::Context as _;
use demcal::material::RollingModel;
use demcal::procedures::tuning::Tuning;
use demcal::validation;

/// `--spring`: one of demcal's two spring models.
fn parse_spring(s: &str) -> Result<RollingModel, String> {
    match s {
        "epsd" => Ok(RollingModel::Epsd),
        "epsd_substep" => Ok(RollingModel::EpsdSubstep),
        _ => Err(format!("'{s}' is not a spring model: epsd or epsd_substep")),
    }
}

/// Arguments of `demcal validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// LIGGGHTS results (written by `validation/liggghts/run_all.sh`).
    #[arg(long, default_value = "validation/liggghts/results.json")]
    pub reference: PathBuf,
    /// Scenes, comma-separated: binary (seconds), packing, tilt, heap, drum (minutes a run),
    /// a variant of the reference's (heap_seeds, heap_epsd2, tilt_epsd2, ...) or one run of it
    /// (heap_mu0.5_mur0.3_epsd2).
    #[arg(long, value_delimiter = ',', default_value = "binary")]
    pub scenes: Vec<String>,
    /// Turn one of `demcal tradeoff`'s knobs in demcal's scenes (not the binary impacts), e.g.
    /// `--knob damping=0.1` (repeatable; as `demcal run --knob`).
    #[arg(long = "knob", value_name = "NAME=VALUE")]
    pub knob: Vec<String>,
    /// demcal's rolling model for the reference's spring rows (LIGGGHTS' `epsd2`): `epsd`, the
    /// default, or `epsd_substep`, the spring solved inside rapier's substeps.
    #[arg(long, default_value = "epsd", value_parser = parse_spring)]
    pub spring: RollingModel,
    /// Print exactly one JSON object (the rows) on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Where `--executor slurm` writes its batches and task logs (on a filesystem every node
    /// sees).
    #[arg(long, default_value = "out/validate")]
    pub out: PathBuf,
    /// Where the scenes run.
    #[command(flatten)]
    pub executor: crate::cli::executor::ExecutorArgs,
}

/// Runs the scenes and prints the table (or JSON).
pub fn validate_cmd(args: &ValidateArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.reference)
        .with_context(|| format!("reading {}", args.reference.display()))
        .map_err(crate::invalid_input)?;
    let reference: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", args.reference.display()))
        .map_err(crate::invalid_input)?;
    let runs: Vec<&serde_json::Value> = reference
        .get("results")
        .and_then(|r| r.as_array())
        .map(|runs| runs.iter().collect())
        .unwrap_or_default();
    let mut scenes: Vec<&str> = runs
        .iter()
        .filter_map(|r| r.get("scene").and_then(|s| s.as_str()))
        .flat_map(|s| [s, validation::family(s)])
        .collect();
    scenes.sort_unstable();
    scenes.dedup();
    for s in &args.scenes {
        let s = s.as_str();
        if !validation::SCENES.contains(&s) && !runs.iter().any(|r| validation::names(r, s)) {
            return Err(crate::invalid_input(anyhow::anyhow!(
                "--scenes: '{s}' is not a scene or a run of the reference: demcal builds {}; \
                 the reference also has {} (and their runs, e.g. heap_mu0.5_mur0)",
                validation::SCENES.join(", "),
                scenes.join(", ")
            )));
        }
    }
    let tuning = Tuning::from_knobs(&args.knob).map_err(crate::invalid_input)?;
    let progress = |run: &str| note!("validate: {run}");
    let executor = args.executor.executor(false, args.out.join("slurm"))?;
    let rows = validation::run(
        &reference,
        &args.scenes,
        &tuning,
        args.spring,
        &executor,
        &progress,
    )?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?)?;
    } else {
        out!("{}", validation::table(&rows))?;
    }
    Ok(())
}
