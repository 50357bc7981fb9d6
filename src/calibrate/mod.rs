//! Calibration: the tests of Jensen, Fraser & Laird (2014), each adjusting one parameter until
//! the simulated bulk property meets its measured target.
//!
//! - internal friction test: particle-particle friction (sliding and rolling as
//!   [`RollingCoupling`] says), searched on small heaps and confirmed on the preset's
//!   ([`multifidelity`]);
//! - surface friction test, for every surface in `targets.slide_angle`: particle-surface
//!   friction, sliding = rolling, found by a bracketed root finder;
//! - volume test: grain density scaled once by target / measured bulk density, the packing
//!   fraction pinned down by as many box fills as its tolerance needs.
//!
//! The stages run in the order their tests' dependencies give ([`StageOrder::Dependency`],
//! from [`crate::procedures::TestKind::depends_on`]: the list above), or in the paper's
//! (volume, slides, repose); the stage loop then re-checks every stage whose inputs a later
//! stage changed. A stage whose target is absent is skipped. The pieces, argmin style: a
//! [`StageProblem`] (one test, one target; cost = measured - target), the [`IllinoisSecant`]
//! solver, and the observers (the [`ConvergenceObserver`] for the convergence plot, the
//! [`EvaluationStore`] log that makes an interrupted run resumable). Simulations go through the
//! [`Evaluator`] trait, so the whole loop runs against [`AnalyticEvaluator`] in tests.
//!
//! Outputs in [`CalibrateOptions::out_dir`]: `calibrated.toml`, `evaluations.jsonl`,
//! `report.md`, `report.html`, `convergence.png` and `.svg`.
pub mod evaluator;
pub mod executor;
pub mod multifidelity;
pub mod observer;
pub mod pipeline;
pub mod problem;
pub mod scaling;
pub mod session;
pub mod slurm;
pub mod solver;
pub mod store;

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

pub use evaluator::{AnalyticEvaluator, Evaluator, SimEvaluator};
pub use executor::Executor;
pub use multifidelity::SMALL_HEAP_SIZE;
pub use observer::{ConvergenceObserver, IterationPoint, Progress};
pub use problem::{Parameter, RollingCoupling, StageProblem};
pub use solver::{IllinoisSecant, StepModel};
pub use store::{EvaluationRecord, EvaluationStore};

use crate::error::Error;
use crate::material::MaterialSpec;
use crate::procedures::{Fidelity, TestKind};

/// Options of a calibration run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrateOptions {
    /// Speed/accuracy preset of every simulation.
    pub fidelity: Fidelity,
    /// First seed; a step with `n` seeds uses `seed, seed + 1, ..., seed + n - 1`.
    pub seed: u64,
    /// Output directory (created if needed); rerunning with the same one resumes.
    pub out_dir: PathBuf,
    /// Simulations averaged per step (run in parallel, one world a thread).
    pub seeds_per_step: usize,
    /// Tolerance on the slide angle, deg.
    pub slide_tolerance_deg: f64,
    /// Tolerance on the angle of repose, deg.
    pub repose_tolerance_deg: f64,
    /// Relative tolerance of the bulk density confirmation run.
    pub density_tolerance: f64,
    /// Most steps (each `seeds_per_step` simulations) an iterative stage may take.
    pub max_evaluations_per_stage: usize,
    /// Most seeds a step near its target grows to while its standard error is above a third
    /// of the tolerance (1 = no extra seeds: a plain secant search).
    pub max_seeds: usize,
    /// How particle sliding and rolling friction move together in the repose stage.
    pub rolling_coupling: RollingCoupling,
    /// No progress output.
    pub quiet: bool,
    /// Allowed friction range `(lo, hi)` of the iterative stages.
    pub friction_bounds: (f64, f64),
    /// The order of the stages: by what each test depends on (default), or the paper's.
    pub order: StageOrder,
    /// Fixture size (a factor on the preset's heap) of the repose stage's search heaps; the
    /// preset's own heaps confirm the search's answer and give the reported value ([`multifidelity`]).
    /// `None`: every heap at the preset's size.
    pub small_heap_size: Option<f64>,
    /// CPU seconds of simulation the calibration may spend; when spent, it stops as on Ctrl-C,
    /// with the verdicts it could certify. `None`: no limit.
    pub budget_cpu_s: Option<f64>,
    /// Where the simulations run: this machine's cores (default) or Slurm job arrays.
    #[serde(skip)]
    pub executor: Executor,
}

/// The order of a calibration's stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageOrder {
    /// A stage runs after every stage whose parameter its test depends on
    /// ([`crate::procedures::TestKind::depends_on`]): no later stage moves an earlier stage's
    /// measurement (for the three tests: repose, slides, volume).
    #[default]
    Dependency,
    /// The paper's order: volume, slides, repose; the stage loop then re-checks what the
    /// repose stage moved.
    Paper,
}

impl StageOrder {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            StageOrder::Dependency => "dependency",
            StageOrder::Paper => "paper",
        }
    }
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            fidelity: Fidelity::default(),
            seed: 1,
            out_dir: PathBuf::from("calibration"),
            seeds_per_step: 1,
            slide_tolerance_deg: 0.5,
            repose_tolerance_deg: 1.0,
            density_tolerance: 0.01,
            max_evaluations_per_stage: 6,
            max_seeds: problem::MAX_SEEDS,
            rolling_coupling: RollingCoupling::Equal,
            quiet: false,
            friction_bounds: (0.02, 1.5),
            order: StageOrder::default(),
            small_heap_size: Some(multifidelity::SMALL_HEAP_SIZE),
            budget_cpu_s: None,
            executor: Executor::Local,
        }
    }
}

impl CalibrateOptions {
    /// Most seeds a point grows to: `max_seeds`, never fewer than a step's own seeds.
    pub fn seed_cap(&self) -> usize {
        self.max_seeds.max(self.seeds_per_step)
    }
}

/// The bulk properties the calibrated material reached (mean over seeds of the chosen step).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Achieved {
    /// Bulk density, kg/m^3.
    pub bulk_density: Option<f64>,
    /// Slide angle per surface, deg.
    pub slide_angle: BTreeMap<String, f64>,
    /// Angle of repose, deg.
    pub angle_of_repose: Option<f64>,
    /// Dynamic angle of repose in the rotating drum, deg.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dynamic_angle: Option<f64>,
    /// Internal friction angle from the shear cell's yield locus, deg.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub internal_friction_angle: Option<f64>,
}

/// Fewest seeds whose scatter is taken as the step's error.
pub const MIN_SEEDS_FOR_ERROR: usize = 3;

/// One step of a stage: a parameter value and what it measured (mean over seeds).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// Index within the stage, from 0.
    pub iteration: usize,
    /// Parameter value.
    pub parameter: f64,
    /// Mean measured value.
    pub value: f64,
    /// Std dev across seeds, or the test's own scatter for one seed.
    pub scatter: f64,
    /// Summed wall time of the step's simulations, s (as recorded, also when resumed).
    pub wall_s: f64,
    /// Summed CPU time of the step's simulations, s (as recorded; 0 for records written
    /// before it was kept).
    #[serde(default)]
    pub cpu_s: f64,
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Value per seed.
    pub values: Vec<f64>,
    /// How many of the seeds came from the evaluation log.
    pub resumed: usize,
    /// Most particles in one of the step's simulations.
    pub particles: usize,
    /// Seeds whose slide-test bed failed inside the bulk instead of sliding on the surface.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub failed_inside: usize,
    /// Pictures of the step's first simulation that has them (`demcal calibrate` draws every
    /// run it simulates), paths as written.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plots: Vec<std::path::PathBuf>,
    /// Fixture size of the step's simulations, a factor on the preset's (the repose stage's
    /// search heaps are smaller than the preset's; 1 = the preset).
    pub size: f64,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Step {
    /// One step from the seeds of two at the same parameter: the mean, and the scatter over all
    /// seeds.
    pub(crate) fn merge(a: Step, b: Step) -> Step {
        let values: Vec<f64> = a.values.iter().chain(&b.values).copied().collect();
        let (mean, sd) = mean_sd(&values);
        Step {
            iteration: a.iteration,
            parameter: a.parameter,
            value: mean,
            scatter: sd,
            wall_s: a.wall_s + b.wall_s,
            cpu_s: a.cpu_s + b.cpu_s,
            seeds: a.seeds.iter().chain(&b.seeds).copied().collect(),
            values,
            resumed: a.resumed + b.resumed,
            particles: a.particles.max(b.particles),
            failed_inside: a.failed_inside + b.failed_inside,
            plots: if a.plots.is_empty() { b.plots } else { a.plots },
            size: a.size,
        }
    }

    /// Whether most of the step's seeds failed inside the bulk (the slide test): the angle
    /// is then the bulk's internal failure, which surface friction cannot raise.
    pub fn fails_inside(&self) -> bool {
        2 * self.failed_inside > self.seeds.len()
    }

    /// The standard error of the mean over the step's seeds (`None` with one seed: its
    /// `scatter` is then the simulation's own spread, not a seed error).
    pub fn standard_error(&self) -> Option<f64> {
        let n = self.seeds.len();
        (n >= 2).then(|| self.scatter / (n as f64).sqrt())
    }
}

/// Mean and sample standard deviation of `values` (the deviation is 0 for fewer than two).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// What one stage did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageReport {
    /// Stage name: `volume`, `slide:<surface>`, `repose`, `drum` or `shear`.
    pub stage: String,
    /// Test run.
    pub test: TestKind,
    /// Varied parameter (dotted key).
    pub parameter: String,
    /// Unit of the measured value.
    pub unit: String,
    /// Target value.
    pub target: f64,
    /// Allowed |measured - target| (absolute, in `unit`).
    pub tolerance: f64,
    /// Allowed parameter range.
    pub bounds: (f64, f64),
    /// Every step, in order.
    pub steps: Vec<Step>,
    /// Solver iterations as its observer saw them (iterative stages).
    pub trace: Vec<IterationPoint>,
    /// Whether the chosen step is within tolerance.
    pub converged: bool,
    /// Chosen parameter value (NaN if the stage failed).
    pub result: f64,
    /// Measured value at the chosen parameter.
    pub achieved: f64,
    /// Scatter at the chosen parameter.
    pub scatter: f64,
    /// Why the stage stopped.
    pub note: String,
    /// The round of the stage loop this ran in (1 = the paper's sequence; later rounds re-check
    /// every target with the final parameters and re-run the stages that drifted).
    pub round: usize,
    /// A re-check of the stage loop (one measurement with the final parameters), not a search.
    pub recheck: bool,
}

impl StageReport {
    /// What the stage run cost.
    pub fn cost(&self) -> StageCost {
        let preset = self.steps.iter().filter(|s| s.size == 1.0);
        StageCost {
            stage: self.stage.clone(),
            round: self.round,
            recheck: self.recheck,
            points: self.steps.len(),
            simulations: self.steps.iter().map(|s| s.seeds.len()).sum(),
            preset_simulations: preset.map(|s| s.seeds.len()).sum(),
            cpu_s: self.steps.iter().map(|s| s.cpu_s).sum(),
        }
    }
}

/// What one stage run cost: points, simulations and CPU (the figures a budget is planned by).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageCost {
    /// Stage name.
    pub stage: String,
    /// Round of the stage loop.
    pub round: usize,
    /// A re-check, not a search.
    pub recheck: bool,
    /// Parameter values measured.
    pub points: usize,
    /// Simulations (seeds over every point, every size).
    pub simulations: usize,
    /// Simulations at the preset's fixture size (the repose stage's preset heaps; the others
    /// are its small search heaps).
    pub preset_simulations: usize,
    /// CPU seconds of those simulations, as recorded (resumed ones included).
    pub cpu_s: f64,
}

impl StageCost {
    /// One line for the terminal and the report, e.g. "repose: 5 points, 11 simulations
    /// (4 at the preset's size), 812 s CPU".
    pub fn line(&self) -> String {
        let what = if self.recheck { " re-check" } else { "" };
        let sized = if self.preset_simulations != self.simulations {
            format!(" ({} at the preset's size)", self.preset_simulations)
        } else {
            String::new()
        };
        format!(
            "{} (round {}{what}): {} point(s), {} simulation(s){sized}, {:.0} s CPU",
            self.stage, self.round, self.points, self.simulations, self.cpu_s
        )
    }
}

/// The outcome of [`calibrate`]: the calibrated material and how it was found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// The calibrated material (also written as `calibrated.toml`).
    pub spec: MaterialSpec,
    /// The material calibration started from.
    pub initial: MaterialSpec,
    /// Bulk properties reached.
    pub achieved: Achieved,
    /// Simulations actually run (not taken from the log).
    pub evaluations: usize,
    /// CPU seconds of the simulations this run ran, the attempts the guard halted included
    /// (their threads' time; the cost measure on a shared machine, where `wall_s` also counts
    /// waiting for a core).
    pub cpu_s: f64,
    /// Simulations taken from the evaluation log.
    pub resumed: usize,
    /// Steps taken per stage.
    pub iterations: BTreeMap<String, usize>,
    /// Per-stage detail, in order.
    pub stages: Vec<StageReport>,
    /// Everything the user should know (unconfirmed density, tolerance not met, test warnings).
    pub warnings: Vec<String>,
    /// Wall-clock time of this run, s.
    pub wall_s: f64,
    /// Fidelity used.
    pub fidelity: Fidelity,
    /// Seeds of every step.
    pub seeds: Vec<u64>,
    /// The order the stages ran in.
    pub order: StageOrder,
    /// Why the stages ran in that order, one line a constraint.
    pub order_reasons: Vec<String>,
    /// Rounds of the stage loop that ran (1: every stage once, nothing to re-check).
    pub rounds: usize,
    /// Every batch of simulations in the order run (resumed ones too), each the CPU seconds of
    /// its simulations: what [`scaling`] replays on more task slots.
    pub batches: Vec<Vec<f64>>,
}

impl Calibration {
    /// Per target stage (`volume`, `slide:<surface>`, `repose`, ...): whether the final
    /// material meets it within tolerance.
    pub fn converged(&self) -> BTreeMap<String, bool> {
        // A target whose stage never ran (a stop before it) is not met.
        let t = &self.spec.targets;
        let mut out: BTreeMap<String, bool> = t
            .slide_angle
            .keys()
            .map(|s| format!("slide:{s}"))
            .chain(t.bulk_density.map(|_| "volume".to_string()))
            .chain(t.angle_of_repose.map(|_| "repose".to_string()))
            .chain(t.dynamic_angle.map(|_| "drum".to_string()))
            .chain(t.internal_friction_angle.map(|_| "shear".to_string()))
            .map(|name| (name, false))
            .collect();
        for s in &self.stages {
            // A stage run again in a later round overrides the earlier verdict.
            out.insert(s.stage.clone(), s.converged);
        }
        out
    }

    /// What every stage run cost, in order.
    pub fn stage_costs(&self) -> Vec<StageCost> {
        self.stages.iter().map(StageReport::cost).collect()
    }

    /// Whether every target is met.
    pub fn all_converged(&self) -> bool {
        self.converged().values().all(|&c| c)
    }
}

/// A calibration that stopped on an error (a simulation that failed even when retried, a
/// log that cannot be written): what it had done, and why it stopped. The outputs can still
/// be written from `calibration`.
#[derive(Debug)]
pub struct Stopped {
    /// Everything done before the error; its spec holds the stages that finished.
    pub calibration: Box<Calibration>,
    /// Why it stopped.
    pub error: Error,
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

impl std::error::Error for Stopped {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.error)
    }
}

/// Calibrates `spec` with real simulations ([`SimEvaluator`]); see [`calibrate_with`].
pub fn calibrate(
    spec: &MaterialSpec,
    options: &CalibrateOptions,
) -> std::result::Result<Calibration, Box<Stopped>> {
    calibrate_with(spec, options, &SimEvaluator)
}

/// Calibrates `spec` against its targets with `evaluator`. Every simulation is logged to
/// `options.out_dir/evaluations.jsonl` as it finishes (a rerun resumes from it); a target
/// that is missed is a verdict in the result ([`Calibration::converged`]), not an error.
/// The other outputs (`calibrated.toml`, the report) are the caller's:
/// [`crate::report::write_outputs`].
///
/// ```
/// use demcal::calibrate::{calibrate_with, AnalyticEvaluator, CalibrateOptions};
/// use demcal::MaterialSpec;
/// let spec = MaterialSpec::from_toml_str(r#"
///     name = "doc beads"
///     [particle]
///     radius = 0.0025
///     density = 2500.0
///     youngs_modulus = 5e6
///     poisson_ratio = 0.22
///     restitution = 0.9
///     friction = 0.3
///     rolling_friction = 0.05
///     [surfaces.steel]
///     friction = 0.3
///     rolling_friction = 0.05
///     [targets]
///     bulk_density = 1500.0
///     angle_of_repose = 27.0
///     slide_angle = { steel = 20.0 }
/// "#, "<doc>", &[])?;
/// let out_dir = std::env::temp_dir().join(format!("demcal-doc-{}", std::process::id()));
/// let options = CalibrateOptions { out_dir: out_dir.clone(), quiet: true, ..Default::default() };
/// let cal = calibrate_with(&spec, &options, &AnalyticEvaluator::default())
///     .map_err(|stopped| stopped.error)?;
/// assert!(cal.all_converged());
/// let mu = cal.spec.surfaces["steel"].friction;
/// assert!((mu.atan().to_degrees() - 20.0).abs() < 0.6);
/// assert!((cal.spec.particle.friction - 0.4).abs() < 0.05);
/// demcal::report::write_outputs(&out_dir, &cal, None)?;
/// assert!(out_dir.join("calibrated.toml").exists());
/// # std::fs::remove_dir_all(&out_dir).ok();
/// # Ok::<(), demcal::Error>(())
/// ```
pub fn calibrate_with(
    spec: &MaterialSpec,
    options: &CalibrateOptions,
    evaluator: &dyn Evaluator,
) -> std::result::Result<Calibration, Box<Stopped>> {
    pipeline::run(spec, options, evaluator)
}
