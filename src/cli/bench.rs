//! `demcal bench`: the stepping benchmark (demcal against bare rapier) and `--throughput`.
use crate::cli::run::FidelityArg;
use crate::{invalid_input, load_spec};
use anyhow::Context as _;
use std::path::PathBuf;

/// Arguments of `demcal bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Numbers of balls to pour, comma separated.
    #[arg(long, value_name = "N,N,..", value_delimiter = ',', default_values_t = [1000usize, 4000, 10000], value_parser = crate::cli::bounds::balls, allow_negative_numbers = true)]
    sizes: Vec<usize>,
    /// Simulated time of each run, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 0.5,
        allow_negative_numbers = true
    )]
    sim_seconds: f64,
    /// Seed of the lattice jitter (0 to 2^53).
    #[arg(long, default_value_t = 1, value_parser = crate::cli::bounds::seed, allow_negative_numbers = true)]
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
    #[arg(long, value_enum, default_value_t = FidelityArg::Standard, requires = "throughput")]
    fidelity: FidelityArg,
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
        note!(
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
        outln!("{}", serde_json::to_string(&jobs)?)?;
        return Ok(());
    }
    outln!(
        "  {:<40} {:>8} {:>5} {:>9} {:>8} {:>12} {:>7}",
        "job",
        "wall s",
        "sims",
        "particles",
        "sim s",
        "part-steps/s",
        "rapier"
    )?;
    for j in &jobs {
        outln!(
            "  {:<40} {:>8.1} {:>5} {:>9} {:>8.2} {:>12.3e} {:>6.1}%",
            j.job,
            j.wall_s,
            j.simulations,
            j.particles,
            j.sim_s,
            j.particle_steps_per_s,
            100.0 * j.rapier_share
        )?;
    }
    Ok(())
}

/// `demcal bench`: demcal vs bare rapier stepping of the same box pour, one row a size.
pub fn bench_cmd(args: &BenchArgs) -> anyhow::Result<()> {
    use demcal::bench::{
        self, BenchReport, TARGET_CPU_PER_SIM_S_4000, TARGET_OVERHEAD_PCT, TARGET_RESTING_FRACTION,
    };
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
    crate::cli::bounds::decimal("--sim-seconds", s, (1e-3, 600.0), " s")?;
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
            target_resting_fraction: TARGET_RESTING_FRACTION,
        };
        let text = serde_json::to_string(&report).context("serialising the benchmark as JSON")?;
        outln!("{text}")?;
        return Ok(());
    }
    outln!(
        "box pour of 5 mm glass beads, {s} simulated s each, stepped in turn in one process; \
         CPU s of the stepping thread per simulated s"
    )?;
    outln!(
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
    )?;
    for r in &runs {
        let resting = r
            .resting_ms_per_step
            .map_or("-".to_string(), |ms| format!("{ms:.2}"));
        outln!(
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
        )?;
    }
    let worst = runs
        .iter()
        .map(|r| r.rolling_overhead_pct)
        .fold(f64::MIN, f64::max);
    outln!(
        "target: rolling resistance + guard <= {TARGET_OVERHEAD_PCT} % over bare rapier: {}",
        if worst <= TARGET_OVERHEAD_PCT as f64 {
            "met".to_string()
        } else {
            format!("NOT met (worst {worst:.1} %)")
        }
    )?;
    if let Some(r) = runs.iter().find(|r| r.particles == 4000) {
        // The floor beside it: bare rapier at rapier-like settings, in the same run.
        outln!(
            "target: 4000 balls <= {TARGET_CPU_PER_SIM_S_4000} CPU s per simulated s: {} ({:.2}; \
             bare rapier at rapier-like settings {:.2})",
            if r.cpu_per_sim_s_demcal <= TARGET_CPU_PER_SIM_S_4000 {
                "met"
            } else {
                "NOT met"
            },
            r.cpu_per_sim_s_demcal,
            r.cpu_per_sim_s_rapier_like
        )?;
    }
    // The worst resting step against its moving one; a bed that never rested fails it.
    let resting = runs
        .iter()
        .map(|r| {
            r.resting_ms_per_step
                .map_or(f64::INFINITY, |ms| ms / r.moving_ms_per_step)
        })
        .fold(0.0, f64::max);
    outln!(
        "target: a resting step < {TARGET_RESTING_FRACTION} of a moving one: {}",
        if resting < TARGET_RESTING_FRACTION {
            format!("met (worst 1/{:.0})", 1.0 / resting)
        } else if resting.is_finite() {
            format!("NOT met (worst 1/{:.1})", 1.0 / resting)
        } else {
            "NOT met (a bed did not come to rest)".to_string()
        }
    )?;
    outln!(
        "note: demcal = rolling resistance + guard at demcal's settings; bare = the same scene \
         and settings without them; rapier-like = bare at 1/240 s, 4 substeps, 300 Hz, 1 PGS \
         iteration; ratio = demcal / rapier-like. moving = CPU ms per demcal step during the \
         pour, resting = once nine grains in ten sleep (asleep: the share then; '-': the bed \
         did not come to rest within 4 simulated s). The worlds step in turn so all see the same machine load."
    )?;
    Ok(())
}
