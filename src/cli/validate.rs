//! `demcal validate`: demcal's side of the LIGGGHTS validation suite, next to the reference.
use std::path::PathBuf;

use anyhow::Context as _;
use demcal::validation;

/// Arguments of `demcal validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// LIGGGHTS results (written by `validation/liggghts/run_all.sh`).
    #[arg(long, default_value = "validation/liggghts/results.json")]
    pub reference: PathBuf,
    /// Scenes, comma-separated: binary (seconds), packing, tilt, heap, drum (minutes a run).
    #[arg(long, value_delimiter = ',', default_value = "binary")]
    pub scenes: Vec<String>,
    /// Print exactly one JSON object (the rows) on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the scenes and prints the table (or JSON).
pub fn validate_cmd(args: &ValidateArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.reference)
        .with_context(|| format!("reading {}", args.reference.display()))
        .map_err(crate::invalid_input)?;
    let reference: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", args.reference.display()))
        .map_err(crate::invalid_input)?;
    let mut known: Vec<&str> = reference
        .get("results")
        .and_then(|r| r.as_array())
        .map(|runs| {
            runs.iter()
                .filter_map(|r| r.get("scene").and_then(|s| s.as_str()))
                .map(validation::family)
                .collect()
        })
        .unwrap_or_default();
    known.sort_unstable();
    known.dedup();
    for s in &args.scenes {
        if !validation::SCENES.contains(&s.as_str()) && !known.contains(&s.as_str()) {
            return Err(crate::invalid_input(anyhow::anyhow!(
                "--scenes: '{s}' is not a scene: demcal builds {}; the reference also has {}",
                validation::SCENES.join(", "),
                known.join(", ")
            )));
        }
    }
    let progress = |run: &str| eprintln!("validate: {run}");
    let rows = validation::run(&reference, &args.scenes, &progress)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", validation::table(&rows));
    }
    Ok(())
}
