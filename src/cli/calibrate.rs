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
struct PlottingEvaluator {
    dir: PathBuf,
    count: AtomicUsize,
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

use crate::cli::run::FidelityArg;

/// Arguments of `demcal calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Material spec (TOML) with a `[targets]` table.
    pub file: PathBuf,
    /// Output directory; rerunning with the same one resumes.
    #[arg(long)]
    pub out: PathBuf,
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Speed/accuracy preset of every simulation.
    #[arg(long, value_enum, default_value_t = FidelityArg::Quick)]
    pub fidelity: FidelityArg,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulations (seeds) averaged per step, run in parallel.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Most seeds a step near its target grows to while its seed error is above a third of
    /// the tolerance (1: no extra seeds).
    #[arg(long, default_value_t = demcal::calibrate::problem::MAX_SEEDS)]
    pub max_seeds: usize,
    /// Tolerance on slide angles, deg.
    #[arg(long, default_value_t = 0.5)]
    pub slide_tolerance: f64,
    /// Tolerance on the angle of repose, deg.
    #[arg(long, default_value_t = 1.0)]
    pub repose_tolerance: f64,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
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

/// `--rolling-coupling`: a name or a ratio >= 0.
fn parse_coupling(s: &str) -> Result<RollingCoupling, String> {
    match s {
        "equal" => Ok(RollingCoupling::Equal),
        "fixed-rolling" => Ok(RollingCoupling::FixedRolling),
        "fixed-sliding" => Ok(RollingCoupling::FixedSliding),
        _ => match s.parse::<f64>() {
            Ok(r) if r.is_finite() && r >= 0.0 => Ok(RollingCoupling::Ratio(r)),
            _ => Err(format!(
                "'{s}' is not equal, fixed-rolling, fixed-sliding or a ratio >= 0 (e.g. 0.5)"
            )),
        },
    }
}

/// Runs the calibration and prints the outcome.
pub fn calibrate_cmd(args: &CalibrateArgs) -> anyhow::Result<()> {
    let spec = crate::load_spec(&args.file, &args.set)?;
    if args.seeds == 0 {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "--seeds 0: at least one simulation per step"
        )));
    }
    for (flag, v) in [
        ("--slide-tolerance", args.slide_tolerance),
        ("--repose-tolerance", args.repose_tolerance),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(crate::invalid_input(anyhow::anyhow!(
                "{flag} {v}: must be a positive number of degrees"
            )));
        }
    }
    if !(args.small_heap_size.is_finite()
        && args.small_heap_size > 0.2
        && args.small_heap_size <= 1.0)
    {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "--small-heap-size {}: a factor on the preset's heap in (0.2, 1] (1: no small heaps)",
            args.small_heap_size
        )));
    }
    if let Some(m) = args.budget_cpu {
        if !(m.is_finite() && m > 0.0 && m <= 1e6) {
            return Err(crate::invalid_input(anyhow::anyhow!(
                "--budget-cpu {m}: CPU minutes in (0, 1e6]"
            )));
        }
    }
    let options = CalibrateOptions {
        fidelity: args.fidelity.into(),
        seed: args.seed,
        out_dir: args.out.clone(),
        seeds_per_step: args.seeds,
        max_seeds: args.max_seeds,
        slide_tolerance_deg: args.slide_tolerance,
        repose_tolerance_deg: args.repose_tolerance,
        quiet: args.quiet || args.json,
        rolling_coupling: args.rolling_coupling,
        order: args.order.into(),
        small_heap_size: (args.small_heap_size < 1.0).then_some(args.small_heap_size),
        budget_cpu_s: args.budget_cpu.map(|m| 60.0 * m),
        ..CalibrateOptions::default()
    };
    let plotting = PlottingEvaluator {
        dir: args.out.join("runs"),
        count: AtomicUsize::new(0),
    };
    let stand_in = calibrate::AnalyticEvaluator::default();
    let evaluator: &dyn Evaluator = if args.dry_run { &stand_in } else { &plotting };
    let (cal, stopped) = match calibrate::calibrate_with(&spec, &options, evaluator) {
        Ok(cal) => (cal, None),
        Err(stopped) => (*stopped.calibration, Some(stopped.error)),
    };
    let failure = stopped.as_ref().map(|e| e.to_string());
    demcal::report::write_outputs(&args.out, &cal, failure.as_deref())?;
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
            "out_dir": args.out,
            "error": failure,
        });
        println!("{}", serde_json::to_string(&out)?);
    } else if !args.quiet {
        println!(
            "calibrated '{}' in {:.0} s ({} simulations, {:.0} s of CPU)",
            cal.spec.name, cal.wall_s, cal.evaluations, cal.cpu_s
        );
        for [target, verdict, why] in demcal::report::report::verdict_rows(&cal) {
            println!("  {target}: {verdict} ({why})");
        }
        println!(
            "  {} order, {} round(s) of the stage loop",
            cal.order.name(),
            cal.rounds
        );
        for c in cal.stage_costs() {
            println!("  {}", c.line());
        }
        println!(
            "  particle density {:.1} kg/m^3, friction {:.3}, rolling friction {:.3}",
            cal.spec.particle.density,
            cal.spec.particle.friction,
            cal.spec.particle.rolling_friction
        );
        for (name, s) in &cal.spec.surfaces {
            println!(
                "  surface {name}: friction {:.3}, rolling friction {:.3}",
                s.friction, s.rolling_friction
            );
        }
        for w in &cal.warnings {
            println!("  warning: {w}");
        }
        println!("  outputs in {}: calibrated.toml, report.md, report.html, convergence.png, evaluations.jsonl, runs/ (plots of each simulation)", args.out.display());
    }
    if let Some(error) = stopped {
        return Err(anyhow::Error::new(error).context(format!(
            "calibration stopped; the outputs so far are in {}",
            args.out.display()
        )));
    }
    let missed: Vec<&str> = converged
        .iter()
        .filter(|(_, &ok)| !ok)
        .map(|(k, _)| k.as_str())
        .collect();
    if !missed.is_empty() {
        return Err(anyhow::Error::new(crate::MissedTargets(format!(
            "target(s) missed: {} (report: {})",
            missed.join(", "),
            args.out.join("report.md").display()
        ))));
    }
    Ok(())
}
