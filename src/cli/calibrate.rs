//! `demcal calibrate`: the paper's three tests in order, then a report and a calibrated spec.
use std::path::PathBuf;

use demcal::calibrate::{
    self, CalibrateOptions, Evaluator, RollingCoupling, SimEvaluator, StageOrder,
};
use demcal::material::MaterialSpec;
use demcal::procedures::{Measurement, RunOptions, TestKind};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs the real simulations and writes each one's plots into `dir/runs/`, as `demcal run`
/// does (only for simulations actually run: resumed ones have no trace).
pub struct PlottingEvaluator {
    dir: PathBuf,
    count: AtomicUsize,
}

impl PlottingEvaluator {
    /// Plots into `dir`, one numbered folder a simulation.
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            count: AtomicUsize::new(0),
        }
    }
}

impl Evaluator for PlottingEvaluator {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> demcal::Result<Measurement> {
        let mut m = SimEvaluator.evaluate(kind, spec, opts)?;
        let n = self.count.fetch_add(1, Ordering::SeqCst);
        let dir = self
            .dir
            .join(format!("{:02}_{}_seed{}", n, kind.name(), opts.seed));
        let files = demcal::report::run_plots::write_run_plots(&m, &dir)?;
        // The report shows each stage's final simulation from these.
        let pngs: Vec<String> = files
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "png"))
            .map(|p| p.display().to_string())
            .collect();
        m.extra.insert("plots".into(), serde_json::json!(pngs));
        Ok(m)
    }
}

use crate::cli::bounds;
use crate::cli::run::FidelityArg;
use demcal::report::report::Existing;

/// Arguments of `demcal calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// Material spec (TOML) with a `[targets]` table.
    pub file: PathBuf,
    /// Output directory; rerunning with the same one resumes.
    #[arg(long)]
    pub out: PathBuf,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// How the calibration runs.
    #[command(flatten)]
    pub opts: CalibrationArgs,
}

/// The options of a calibration, shared by `demcal calibrate` and `demcal campaign`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrationArgs {
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Speed/accuracy preset of every simulation.
    #[arg(long, value_enum, default_value_t = FidelityArg::Quick)]
    pub fidelity: FidelityArg,
    /// First seed (0 to 2^53).
    #[arg(long, default_value_t = 1, value_parser = bounds::seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Simulations (seeds) averaged per step, run in parallel (1 to 1024).
    #[arg(long, default_value_t = 1, value_parser = bounds::seed_count, allow_negative_numbers = true)]
    pub seeds: usize,
    /// Most seeds a step near its target grows to while its seed error is above a third of
    /// the tolerance (1: no extra seeds; at most 1024).
    #[arg(long, default_value_t = demcal::calibrate::problem::MAX_SEEDS, value_parser = bounds::seed_count, allow_negative_numbers = true)]
    pub max_seeds: usize,
    /// Tolerance on slide angles, deg (0.01 to 10).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub slide_tolerance: f64,
    /// Tolerance on the angle of repose, deg (0.01 to 10).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub repose_tolerance: f64,
    /// Run the whole loop in a second against closed-form stand-ins of the tests (no
    /// simulation): checks a spec's targets, the options and the outputs, not the physics.
    #[arg(long)]
    pub dry_run: bool,
    /// How the repose stage moves the particles' rolling friction with their sliding friction:
    /// `equal` (the paper: rolling = sliding), `fixed-rolling` (sliding varies, rolling kept
    /// at the spec's value), `fixed-sliding` (rolling varies, sliding kept), or a ratio R
    /// (rolling = R x sliding).
    #[arg(long, value_name = "COUPLING", default_value = "equal", value_parser = parse_coupling, allow_negative_numbers = true)]
    pub rolling_coupling: RollingCoupling,
    /// Order of the stages: `dependency` (each stage after the stages whose parameters its
    /// test depends on: repose, slides, volume; one round) or `paper` (volume, slides, repose,
    /// then the stage loop re-checks what the repose stage moved).
    #[arg(long, value_enum, default_value_t = OrderArg::Dependency)]
    pub order: OrderArg,
    /// Size of the repose stage's search heaps, a factor on the preset's heap (the preset's
    /// heaps confirm the answer and give the reported angle); 1: every heap at the preset's size.
    #[arg(long, value_name = "FACTOR", default_value_t = calibrate::SMALL_HEAP_SIZE, allow_negative_numbers = true)]
    pub small_heap_size: f64,
    /// Most CPU minutes of simulation to spend; then the calibration stops as on Ctrl-C, with
    /// the verdicts it could certify and the outputs so far (exit 3).
    #[arg(long, value_name = "MINUTES", allow_negative_numbers = true)]
    pub budget_cpu: Option<f64>,
    /// Where the simulations run.
    #[command(flatten)]
    pub executor: crate::cli::executor::ExecutorArgs,
}

/// `--order`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum OrderArg {
    /// By what each test depends on.
    Dependency,
    /// The paper's: volume, slides, repose.
    Paper,
}

impl From<OrderArg> for StageOrder {
    fn from(o: OrderArg) -> Self {
        match o {
            OrderArg::Dependency => StageOrder::Dependency,
            OrderArg::Paper => StageOrder::Paper,
        }
    }
}

/// Allowed `--slide-tolerance` and `--repose-tolerance`, deg.
pub const TOLERANCE_RANGE_DEG: (f64, f64) = (0.01, 10.0);

/// Largest `--rolling-coupling` ratio (rolling friction is at most [`MAX_FRICTION`] too).
///
/// [`MAX_FRICTION`]: demcal::material::MAX_FRICTION
pub const MAX_COUPLING_RATIO: f64 = 10.0;

/// `--rolling-coupling`: a name or a ratio from 0 to [`MAX_COUPLING_RATIO`].
fn parse_coupling(s: &str) -> Result<RollingCoupling, String> {
    match s {
        "equal" => Ok(RollingCoupling::Equal),
        "fixed-rolling" => Ok(RollingCoupling::FixedRolling),
        "fixed-sliding" => Ok(RollingCoupling::FixedSliding),
        _ => match s.parse::<f64>() {
            Ok(r) if r.is_finite() && (0.0..=MAX_COUPLING_RATIO).contains(&r) => {
                Ok(RollingCoupling::Ratio(r))
            }
            _ => Err(format!(
                "'{s}' is not equal, fixed-rolling, fixed-sliding or a ratio from 0 to \
                 {MAX_COUPLING_RATIO} (e.g. 0.5)"
            )),
        },
    }
}

/// `--small-heap-size`: a factor on the preset's heap; below a quarter a heap is a handful of
/// grains with no angle (1: every heap at the preset's size).
const SMALL_HEAP_RANGE: (f64, f64) = (0.25, 1.0);

/// `--budget-cpu`, minutes: from a minute to a year of one core.
const BUDGET_RANGE_MIN: (f64, f64) = (0.01, 525_600.0);

/// Whether a calibration writes its outputs over `existing` ones: one that ran to the end
/// always; a stopped one (its outputs are partial) where there are none, over partial ones
/// only when it simulated something (`evaluations`, else it knows no more than they show),
/// never over complete ones.
fn writes_outputs(stopped: bool, existing: Existing, evaluations: usize) -> bool {
    match (stopped, existing) {
        (false, _) | (true, Existing::None) => true,
        (true, Existing::Partial) => evaluations > 0,
        (true, Existing::Complete) => false,
    }
}

/// Runs the calibration and prints the outcome.
///
/// Every input is checked before anything is written; the output directory is then locked
/// for the run (a second calibration on it is refused, exit 2) and its evaluation log read
/// and repaired. A stopped calibration writes its partial outputs only where they are not
/// worse than what is there: never over complete outputs, and over partial ones only when it
/// ran a simulation.
pub fn calibrate_cmd(args: &CalibrateArgs) -> anyhow::Result<()> {
    let outcome = run_calibration(args)?;
    print_outcome(args, &outcome)?;
    outcome.verdict(&args.out)
}

/// What one calibration left: the result, why it stopped (if it did), its warnings (the log's
/// first), and whether its outputs were written (`kept`: why not).
pub struct Outcome {
    /// The calibration, partial when it stopped.
    pub cal: demcal::calibrate::Calibration,
    /// Why it stopped before its end.
    pub stopped: Option<demcal::Error>,
    /// Every warning: the log's damage, then the run's.
    pub warnings: Vec<String>,
    /// Whether the outputs were written.
    pub write: bool,
    /// Why the outputs are not the run's (kept or unwritable).
    pub kept: Option<String>,
}

impl Outcome {
    /// The error the command ends with: the stop, else the missed targets (exit 3).
    pub fn verdict(self, out: &std::path::Path) -> anyhow::Result<()> {
        if let Some(error) = self.stopped {
            let where_ = match &self.kept {
                None => format!("the outputs so far are in {}", out.display()),
                Some(why) => why.clone(),
            };
            return Err(anyhow::Error::new(error).context(format!("calibration stopped; {where_}")));
        }
        let missed: Vec<String> = self
            .cal
            .converged()
            .into_iter()
            .filter(|(_, ok)| !ok)
            .map(|(k, _)| k)
            .collect();
        if !missed.is_empty() {
            return Err(anyhow::Error::new(crate::MissedTargets(format!(
                "target(s) missed: {} (report: {})",
                missed.join(", "),
                out.join("report.md").display()
            ))));
        }
        Ok(())
    }
}

/// Checks the inputs, runs the calibration and writes its outputs (never over better ones).
pub fn run_calibration(args: &CalibrateArgs) -> anyhow::Result<Outcome> {
    for (flag, v) in [
        ("--slide-tolerance", args.opts.slide_tolerance),
        ("--repose-tolerance", args.opts.repose_tolerance),
    ] {
        bounds::decimal(flag, v, TOLERANCE_RANGE_DEG, " deg")?;
    }
    bounds::decimal(
        "--small-heap-size",
        args.opts.small_heap_size,
        SMALL_HEAP_RANGE,
        "",
    )?;
    if let Some(m) = args.opts.budget_cpu {
        bounds::decimal("--budget-cpu", m, BUDGET_RANGE_MIN, " CPU minutes")?;
    }
    let spec = crate::load_spec(&args.file, &args.opts.set)?;
    let executor = args
        .opts
        .executor
        .executor(args.opts.dry_run, args.out.join("slurm"))?;
    demcal::procedures::check_engine(&spec, args.opts.fidelity.into())
        .map_err(crate::invalid_input)?;
    if !spec.targets.slide_angle.is_empty() {
        // A `[rig.slide]` length that does not fit the preset's others, before any output.
        let probe = RunOptions {
            fidelity: args.opts.fidelity.into(),
            ..Default::default()
        };
        demcal::procedures::slide::resolve_chute(&spec, &probe).map_err(crate::invalid_input)?;
    }
    bounds::out_dir("--out", &args.out)?;
    // Held to the end: the outputs are written under it too.
    let _lock = calibrate::store::OutLock::acquire(&args.out).map_err(|e| match e {
        e @ demcal::Error::Locked { .. } => anyhow::Error::new(e),
        other => crate::invalid_input(anyhow::anyhow!(
            "--out {}: cannot hold its lock file ({other}); it must be a directory demcal can \
             write into",
            args.out.display()
        )),
    })?;
    let untouched = || {
        format!(
            "nothing was written: the outputs in {} are as they were",
            args.out.display()
        )
    };
    // The log is read (and a damaged one repaired) here, so its damage is reported by line
    // in every output mode, and a log that cannot be opened is the error, before any output.
    let store_warnings = calibrate::EvaluationStore::open(&args.out)
        .map(|store| store.damage().to_vec())
        .map_err(|e| anyhow::Error::new(e).context(untouched()))?;
    if args.quiet && !args.json {
        for w in &store_warnings {
            note!("warning: {w}");
        }
    }
    if args.opts.dry_run && executor == calibrate::Executor::Local {
        // The stand-ins take a second: a stop request ends the process soon after.
        demcal::interrupt::set_grace(Some(std::time::Duration::from_millis(800)));
    }
    let options = CalibrateOptions {
        fidelity: args.opts.fidelity.into(),
        seed: args.opts.seed,
        out_dir: args.out.clone(),
        seeds_per_step: args.opts.seeds,
        max_seeds: args.opts.max_seeds,
        slide_tolerance_deg: args.opts.slide_tolerance,
        repose_tolerance_deg: args.opts.repose_tolerance,
        quiet: args.quiet || args.json,
        rolling_coupling: args.opts.rolling_coupling,
        order: args.opts.order.into(),
        small_heap_size: (args.opts.small_heap_size < 1.0).then_some(args.opts.small_heap_size),
        budget_cpu_s: args.opts.budget_cpu.map(|m| 60.0 * m),
        executor,
        ..CalibrateOptions::default()
    };
    let plotting = PlottingEvaluator::new(args.out.join("runs"));
    let stand_in = calibrate::AnalyticEvaluator::default();
    let evaluator: &dyn Evaluator = if args.opts.dry_run {
        &stand_in
    } else {
        &plotting
    };
    let (cal, stopped) = match calibrate::calibrate_with(&spec, &options, evaluator) {
        Ok(cal) => (cal, None),
        Err(stopped) => (*stopped.calibration, Some(stopped.error)),
    };
    let failure = stopped.as_ref().map(|e| e.to_string());
    let store_count = store_warnings.len();
    let mut warnings = store_warnings;
    warnings.extend(cal.warnings.iter().cloned());
    // Outputs never replaced by worse ones: a stopped run's are partial.
    let existing = demcal::report::report::existing_outputs(&args.out);
    let write = writes_outputs(stopped.is_some(), existing, cal.evaluations);
    let kept = if write {
        match demcal::report::write_outputs(&args.out, &cal, failure.as_deref()) {
            Ok(_) => None,
            // The stop is the first cause; an output that cannot be written is the error
            // only of a run that did not stop.
            Err(e) if stopped.is_some() => {
                warnings.push(format!("the partial outputs could not be written: {e}"));
                Some(format!("the partial outputs could not be written ({e})"))
            }
            Err(e) => return Err(e.into()),
        }
    } else {
        let why = format!(
            "{} are kept: this stopped run {} than them",
            args.out.join(demcal::report::CALIBRATED_FILE).display(),
            if cal.evaluations == 0 {
                "simulated nothing new, so it knows no more"
            } else {
                "is partial, and so worse"
            }
        );
        warnings.push(why.clone());
        Some(why)
    };
    if args.quiet && !args.json {
        for w in warnings.iter().skip(store_count) {
            note!("warning: {w}");
        }
    }
    Ok(Outcome {
        cal,
        stopped,
        warnings,
        write,
        kept,
    })
}

/// Prints a calibration's outcome as `demcal calibrate` does: one JSON object, or the verdicts
/// and values.
fn print_outcome(args: &CalibrateArgs, outcome: &Outcome) -> anyhow::Result<()> {
    let Outcome {
        cal,
        stopped,
        warnings,
        write,
        kept,
        ..
    } = outcome;
    let failure = stopped.as_ref().map(|e| e.to_string());
    let converged = cal.converged();
    if args.json {
        let parameters = serde_json::json!({
            "particle": {
                "density": cal.spec.particle.density,
                "friction": cal.spec.particle.friction,
                "rolling_friction": cal.spec.particle.rolling_friction,
            },
            "surfaces": cal.spec.surfaces,
        });
        let out = serde_json::json!({
            "parameters": parameters,
            "achieved": cal.achieved,
            "converged": converged,
            "evaluations": cal.evaluations,
            "wall_s": cal.wall_s,
            "cpu_s": cal.cpu_s,
            "order": cal.order.name(),
            "order_reasons": cal.order_reasons,
            "rounds": cal.rounds,
            "stages": cal.stage_costs(),
            "scaling": calibrate::scaling::table(&cal.batches),
            "out_dir": args.out,
            "error": failure,
            "warnings": warnings,
            "outputs_written": *write && kept.is_none(),
        });
        outln!("{}", serde_json::to_string(&out)?)?;
    } else if !args.quiet {
        outln!(
            "calibrated '{}' in {:.0} s ({} simulations, {:.0} s of CPU)",
            cal.spec.name,
            cal.wall_s,
            cal.evaluations,
            cal.cpu_s
        )?;
        for [target, verdict, why] in demcal::report::report::verdict_rows(cal) {
            outln!("  {target}: {verdict} ({why})")?;
        }
        outln!(
            "  {} order, {} round(s) of the stage loop",
            cal.order.name(),
            cal.rounds
        )?;
        for c in cal.stage_costs() {
            outln!("  {}", c.line())?;
        }
        let scaling: Vec<String> = calibrate::scaling::table(&cal.batches)
            .iter()
            .map(|r| {
                format!(
                    "{}: {}",
                    r.slots,
                    demcal::report::report::duration(r.wall_slurm_s)
                )
            })
            .collect();
        outln!(
            "  wall time on N task slots (Slurm): {}; more change nothing",
            scaling.join(", ")
        )?;
        outln!(
            "  particle density {:.1} kg/m^3, friction {:.3}, rolling friction {:.3}",
            cal.spec.particle.density,
            cal.spec.particle.friction,
            cal.spec.particle.rolling_friction
        )?;
        for (name, s) in &cal.spec.surfaces {
            outln!(
                "  surface {name}: friction {:.3}, rolling friction {:.3}",
                s.friction,
                s.rolling_friction
            )?;
        }
        for w in warnings {
            outln!("  warning: {w}")?;
        }
        if kept.is_none() {
            outln!("  outputs in {}: calibrated.toml, report.md, report.html, convergence.png, evaluations.jsonl, runs/ (plots of each simulation)", args.out.display())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stopped_run_never_replaces_better_outputs() {
        assert!(writes_outputs(false, Existing::Complete, 0));
        assert!(writes_outputs(true, Existing::None, 0));
        assert!(!writes_outputs(true, Existing::Partial, 0));
        assert!(writes_outputs(true, Existing::Partial, 1));
        assert!(!writes_outputs(true, Existing::Complete, 5));
    }
}
