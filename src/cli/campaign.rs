//! `demcal campaign`: several materials calibrated at once, each in its own directory, on any
//! executor, and one summary table of them (`campaign.md`, `campaign.json`).
use std::path::PathBuf;

use serde::Serialize;

use crate::cli::bounds;
use crate::cli::calibrate::{run_calibration, CalibrateArgs, CalibrationArgs, Outcome};

/// Arguments of `demcal campaign`.
#[derive(Debug, clap::Args)]
pub struct CampaignArgs {
    /// Material specs (TOML), each with a `[targets]` table; each is calibrated in
    /// `--out/NAME`, NAME being the file's name without `.toml`.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Output directory: a calibration directory a material (rerunning resumes each), and the
    /// summary `campaign.md` and `campaign.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Print exactly one JSON object on stdout: the summary.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// How every calibration runs.
    #[command(flatten)]
    pub opts: CalibrationArgs,
}

/// One material's line of the summary.
#[derive(Debug, Serialize)]
pub struct CampaignRow {
    /// The material's directory name.
    pub name: String,
    /// Its spec file.
    pub file: PathBuf,
    /// Its calibration's output directory.
    pub out_dir: PathBuf,
    /// `met`, `missed`, `stopped` or `failed`.
    pub status: String,
    /// Why it stopped or failed.
    pub error: Option<String>,
    /// Per target, whether it was met.
    pub converged: std::collections::BTreeMap<String, bool>,
    /// What the calibrated material reached.
    pub achieved: Option<demcal::calibrate::Achieved>,
    /// The calibrated values: particle density, friction, rolling friction, and each
    /// surface's.
    pub parameters: Option<serde_json::Value>,
    /// Simulations run (not taken from the log).
    pub evaluations: usize,
    /// Simulations taken from the log.
    pub resumed: usize,
    /// CPU seconds of the simulations run.
    pub cpu_s: f64,
}

/// The whole summary.
#[derive(Debug, Serialize)]
pub struct Campaign {
    /// Where the simulations ran.
    pub executor: String,
    /// One row a material, in the order given.
    pub materials: Vec<CampaignRow>,
    /// CPU seconds of every material's simulations.
    pub cpu_s: f64,
    /// Wall seconds of the campaign.
    pub wall_s: f64,
}

/// Calibrates every material, all at once (one driver thread each; their simulations share
/// the executor), then writes and prints the summary. Exit: 1 when a material failed, 130
/// when stopped, 3 when a target was missed.
pub fn campaign_cmd(args: &CampaignArgs) -> anyhow::Result<()> {
    let start = std::time::Instant::now();
    let mut names: Vec<String> = Vec::new();
    for file in &args.files {
        let name = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if names.contains(&name) {
            return Err(crate::invalid_input(anyhow::anyhow!(
                "{}: a second material named '{name}' (each is calibrated in --out/NAME, NAME \
                 from its file name); rename one",
                file.display()
            )));
        }
        names.push(name);
    }
    bounds::out_dir("--out", &args.out)?;
    let jobs: Vec<CalibrateArgs> = args
        .files
        .iter()
        .zip(&names)
        .map(|(file, name)| CalibrateArgs {
            file: file.clone(),
            out: args.out.join(name),
            // Silent: the campaign prints one line a material.
            json: true,
            quiet: true,
            opts: args.opts.clone(),
        })
        .collect();
    let outcomes: Vec<anyhow::Result<Outcome>> = std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|job| {
                s.spawn(move || {
                    let outcome = run_calibration(job);
                    if !args.quiet && !args.json {
                        note!("{}", one_line(job, &outcome));
                    }
                    outcome
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("the calibration panicked")))
            })
            .collect()
    });
    let mut failed = 0;
    let mut stopped = false;
    let mut missed = 0;
    let materials: Vec<CampaignRow> = jobs
        .iter()
        .zip(&names)
        .zip(outcomes)
        .map(|((job, name), outcome)| {
            let row = row(name, job, outcome);
            match row.status.as_str() {
                "failed" => failed += 1,
                "stopped" => stopped = true,
                "missed" => missed += 1,
                _ => {}
            }
            row
        })
        .collect();
    let campaign = Campaign {
        executor: args.opts.executor.executor.name().to_string(),
        cpu_s: materials.iter().map(|r| r.cpu_s).sum(),
        materials,
        wall_s: start.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&campaign)?;
    let md = markdown(&campaign);
    for (file, text) in [("campaign.json", &json), ("campaign.md", &md)] {
        let path = args.out.join(file);
        demcal::calibrate::store::write_atomic(&path, text.as_bytes())
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&campaign)?)?;
    } else if !args.quiet {
        out!("{md}")?;
        outln!(
            "summary in {} and campaign.json",
            args.out.join("campaign.md").display()
        )?;
    }
    if stopped {
        return Err(anyhow::Error::new(demcal::Error::Interrupted)
            .context("campaign stopped; every material's outputs so far are written"));
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} material(s) failed (campaign.md says why)",
            campaign.materials.len()
        );
    }
    if missed > 0 {
        return Err(anyhow::Error::new(crate::MissedTargets(format!(
            "{missed} material(s) missed a target ({})",
            args.out.join("campaign.md").display()
        ))));
    }
    Ok(())
}

/// The summary row of one material's outcome.
fn row(name: &str, job: &CalibrateArgs, outcome: anyhow::Result<Outcome>) -> CampaignRow {
    let mut row = CampaignRow {
        name: name.to_string(),
        file: job.file.clone(),
        out_dir: job.out.clone(),
        status: "failed".into(),
        error: None,
        converged: Default::default(),
        achieved: None,
        parameters: None,
        evaluations: 0,
        resumed: 0,
        cpu_s: 0.0,
    };
    let o = match outcome {
        Ok(o) => o,
        Err(e) => {
            row.error = Some(format!("{e:#}"));
            return row;
        }
    };
    let cal = &o.cal;
    row.converged = cal.converged();
    row.status = match &o.stopped {
        Some(demcal::Error::Interrupted) => "stopped",
        Some(_) => "failed",
        None if cal.all_converged() => "met",
        None => "missed",
    }
    .into();
    row.error = o.stopped.as_ref().map(|e| e.to_string());
    row.achieved = Some(cal.achieved.clone());
    row.parameters = Some(serde_json::json!({
        "particle": {
            "density": cal.spec.particle.density,
            "friction": cal.spec.particle.friction,
            "rolling_friction": cal.spec.particle.rolling_friction,
        },
        "surfaces": cal.spec.surfaces,
    }));
    row.evaluations = cal.evaluations;
    row.resumed = cal.resumed;
    row.cpu_s = cal.cpu_s;
    row
}

/// One progress line of a finished material.
fn one_line(job: &CalibrateArgs, outcome: &anyhow::Result<Outcome>) -> String {
    let name = job.out.file_name().unwrap_or_default().to_string_lossy();
    match outcome {
        Err(e) => format!("{name}: failed: {e:#}"),
        Ok(o) => {
            let c = o.cal.converged();
            format!(
                "{name}: {} of {} target(s) met, {} simulation(s), {:.1} min CPU{}",
                c.values().filter(|&&ok| ok).count(),
                c.len(),
                o.cal.evaluations,
                o.cal.cpu_s / 60.0,
                o.stopped
                    .as_ref()
                    .map(|e| format!("; stopped: {e}"))
                    .unwrap_or_default()
            )
        }
    }
}

/// The summary as a Markdown table.
fn markdown(c: &Campaign) -> String {
    let mut md = format!(
        "# Campaign: {} material(s), {} executor\n\n\
         | material | status | targets | particle density (kg/m^3) | friction | rolling friction | surfaces (friction) | simulations | CPU min |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        c.materials.len(),
        c.executor
    );
    for r in &c.materials {
        let targets: Vec<String> = r
            .converged
            .iter()
            .map(|(k, ok)| format!("{k} {}", if *ok { "met" } else { "MISSED" }))
            .collect();
        let p = r.parameters.as_ref();
        let num = |path: &[&str]| {
            let mut v = p;
            for k in path {
                v = v.and_then(|v| v.get(*k));
            }
            v.and_then(serde_json::Value::as_f64)
        };
        let fmt = |x: Option<f64>, digits: usize| x.map_or("-".into(), |x| format!("{x:.digits$}"));
        let surfaces: Vec<String> = p
            .and_then(|p| p.get("surfaces"))
            .and_then(|s| s.as_object())
            .map(|s| {
                s.iter()
                    .map(|(name, v)| {
                        format!(
                            "{name} {}",
                            fmt(v.get("friction").and_then(|f| f.as_f64()), 3)
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        let status = match &r.error {
            Some(e) => format!("{}: {}", r.status, e.replace('|', "/")),
            None => r.status.clone(),
        };
        md.push_str(&format!(
            "| {} | {status} | {} | {} | {} | {} | {} | {} ({} resumed) | {:.1} |\n",
            r.name,
            targets.join("; "),
            fmt(num(&["particle", "density"]), 1),
            fmt(num(&["particle", "friction"]), 4),
            fmt(num(&["particle", "rolling_friction"]), 4),
            surfaces.join("; "),
            r.evaluations,
            r.resumed,
            r.cpu_s / 60.0
        ));
    }
    md.push_str(&format!(
        "\nTotal: {:.1} min of simulation CPU, {:.1} min wall.\n",
        c.cpu_s / 60.0,
        c.wall_s / 60.0
    ));
    md
}
