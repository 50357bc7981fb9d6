//! Where a calibration's simulations run: on this machine's cores ([`Executor::Local`]) or as
//! Slurm job arrays ([`Executor::Slurm`], [`super::slurm`]).
//!
//! The unit of work is a [`Task`]: one seed of one calibration point, everything that decides
//! its result written out, so another process (a Slurm array task running `demcal worker`)
//! runs exactly what this one would. [`run_task`] is that simulation, with the guard's retries
//! and the record it leaves in the evaluation log, whichever executor runs it. The decisions
//! never depend on the executor: the session reads every result back from the log by its key.
use serde::{Deserialize, Serialize};

use super::evaluator::Evaluator;
use super::observer::Progress;
use super::store::{calibrated_parameters, now_unix, EvalKey, EvaluationRecord, HaltRecord};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::tuning::Tuning;
use crate::procedures::{Fidelity, Measurement, RunOptions, TestKind};

/// One run of a test, as the studies (`tradeoff`, `transfer`) hand their runs to an executor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunJob {
    /// Which test.
    pub test: TestKind,
    /// The material (its engine included).
    pub spec: MaterialSpec,
    /// Speed/accuracy preset.
    pub fidelity: Fidelity,
    /// Random seed.
    pub seed: u64,
    /// Surface of the slide test.
    pub surface: Option<String>,
    /// Knobs turned away from the preset.
    pub tuning: Tuning,
}

/// Why a run has no measurement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunFailure {
    /// Whether the stability guard stopped it (a result of the study, not an error).
    pub halted: bool,
    /// What happened.
    pub message: String,
}

impl std::fmt::Display for RunFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// One run: its measurement and the CPU seconds of its thread, or why it has none.
pub type RunResult = std::result::Result<(Measurement, f64), RunFailure>;

/// The name of run batches for `demcal worker`.
pub const RUN_JOBS: &str = "run";

/// Runs one job.
pub fn run_job(job: &RunJob) -> RunResult {
    let opts = RunOptions {
        fidelity: job.fidelity,
        seed: job.seed,
        surface: job.surface.clone(),
        dump_dir: None,
        tuning: job.tuning,
    };
    let (r, cpu) = crate::cpu::timed(|| crate::procedures::run(job.test, &job.spec, &opts));
    r.map(|m| (m, cpu)).map_err(|e| RunFailure {
        halted: matches!(e, Error::Unstable { .. }),
        message: e.to_string(),
    })
}

/// Runs `jobs` on `executor`, in order: locally one a core, on Slurm as one array (a job
/// whose task left no result is a failure naming its log). `done(i, result)` hears of each as
/// it ends (locally) or is read back (Slurm).
pub fn run_all(
    executor: &Executor,
    jobs: &[RunJob],
    done: &(dyn Fn(usize, &RunResult) + Sync),
) -> Result<Vec<RunResult>> {
    use rayon::prelude::*;
    match executor {
        Executor::Local => Ok(jobs
            .par_iter()
            .enumerate()
            .map(|(i, job)| {
                let r = run_job(job);
                done(i, &r);
                r
            })
            .collect()),
        Executor::Slurm(slurm) => {
            let lost = |message: String| RunFailure {
                halted: false,
                message,
            };
            let results = slurm.map_jobs::<RunJob, RunResult>(RUN_JOBS, jobs, &|i, r| {
                done(i, &r.clone().unwrap_or_else(|e| Err(lost(e))))
            })?;
            Ok(results
                .into_iter()
                .map(|r| r.unwrap_or_else(|e| Err(lost(e))))
                .collect())
        }
    }
}

/// The seed of the last retry is the original one plus this.
const RETRY_SEED_OFFSET: u64 = 1_000_003;

/// Where the simulations of a batch run.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Executor {
    /// On this machine, one simulation a core (rayon).
    #[default]
    Local,
    /// Each batch one Slurm job array, one simulation an array task.
    Slurm(super::slurm::SlurmExecutor),
}

impl Executor {
    /// The name `--executor` takes.
    pub fn name(&self) -> &'static str {
        match self {
            Executor::Local => "local",
            Executor::Slurm(_) => "slurm",
        }
    }
}

/// One simulation of a calibration point, as the log keys it and a worker runs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Which test.
    pub test: TestKind,
    /// Calibration stage (keys the record).
    pub stage: String,
    /// The material as the stage simulates it (calibrated values of this point included).
    pub spec: MaterialSpec,
    /// Surface of the slide test (and the repose test's plate); `None`: the spec's first.
    pub surface: Option<String>,
    /// Random seed.
    pub seed: u64,
    /// Speed/accuracy preset.
    pub fidelity: Fidelity,
    /// Fixture size, a factor on the preset's ([`Tuning::size`]).
    pub size: f64,
    /// Fingerprint of the material's fixed properties (keys the record).
    pub material: String,
}

impl Task {
    /// The key of this simulation in the evaluation log.
    pub fn key(&self) -> EvalKey {
        EvalKey::new(
            self.test,
            &self.stage,
            &calibrated_parameters(&self.spec),
            self.seed,
            self.fidelity,
            &self.material,
            self.test.physics_version(),
        )
    }

    /// How progress lines name it.
    pub fn describe(&self) -> String {
        format!("{} seed {}", self.stage, self.seed)
    }
}

/// What one task left: its record (or the error of its last attempt), the guard's record when
/// every retry halted, and the CPU seconds of all its attempts.
#[derive(Debug)]
pub struct TaskOutcome {
    /// The record to log, or why there is none.
    pub record: Result<EvaluationRecord>,
    /// When the guard halted every attempt: what the halted log keeps.
    pub halt: Option<HaltRecord>,
    /// CPU seconds of every attempt (the halted ones too).
    pub cpu_s: f64,
}

/// Runs `task` with `evaluator`: when the guard halts it, retries as its advice says (half the
/// step, 1.5x stiffer contacts), then with another seed. The halts and the retry that measured
/// are the measurement's first warnings (so the log and the report keep them).
pub fn run_task(evaluator: &dyn Evaluator, task: &Task, progress: &Progress) -> TaskOutcome {
    let (m, cpu_s) = crate::cpu::timed(|| evaluate_with_retries(evaluator, task, progress));
    let halt = m
        .as_ref()
        .err()
        .and_then(|e| HaltRecord::of(&task.key(), e, cpu_s));
    TaskOutcome {
        record: m.map(|m| record_of(task, &m)),
        halt,
        cpu_s,
    }
}

fn evaluate_with_retries(
    evaluator: &dyn Evaluator,
    task: &Task,
    progress: &Progress,
) -> Result<Measurement> {
    let opts = RunOptions {
        fidelity: task.fidelity,
        seed: task.seed,
        surface: task.surface.clone(),
        dump_dir: None,
        tuning: Tuning {
            size: task.size,
            ..Default::default()
        },
    };
    let mut halts = Vec::new();
    let mut attempts = vec![("as set".to_string(), opts.clone())];
    let mut careful = opts.clone();
    careful.tuning.dt *= 0.5;
    careful.tuning.stiffness *= 1.5;
    attempts.push((
        "with half the step and 1.5x stiffer contacts".into(),
        careful,
    ));
    let mut other = opts.clone();
    other.seed = opts.seed.wrapping_add(RETRY_SEED_OFFSET);
    attempts.push((format!("with seed {}", other.seed), other));
    let mut last = None;
    for (how, attempt) in attempts {
        crate::interrupt::check()?;
        match evaluator.evaluate(task.test, &task.spec, &attempt) {
            Ok(mut m) => {
                if !halts.is_empty() {
                    halts.push(format!("retried {how}: measured {:.2} {}", m.value, m.unit));
                    progress.line(&format!(
                        "{:<14} seed {}: {}",
                        task.stage,
                        task.seed,
                        halts.join("; ")
                    ));
                    halts.append(&mut m.warnings);
                    m.warnings = halts;
                }
                return Ok(m);
            }
            Err(e @ Error::Unstable { .. }) => {
                halts.push(format!("halted ({how}): {e}"));
                last = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| Error::Setup(format!("{}: no attempt ran", task.stage))))
}

/// The log record of `task`'s measurement `m`.
fn record_of(task: &Task, m: &Measurement) -> EvaluationRecord {
    EvaluationRecord {
        test: task.test,
        stage: task.stage.clone(),
        parameters: calibrated_parameters(&task.spec),
        seed: task.seed,
        fidelity: task.fidelity,
        material: task.material.clone(),
        physics: task.test.physics_version(),
        measurement: m.value,
        unit: m.unit.clone(),
        scatter: m.scatter,
        wall_s: m.wall_s,
        cpu_s: m.cost.cpu_s,
        sim_s: m.sim_s,
        particles: m.particles,
        warnings: m.warnings.clone(),
        timestamp: now_unix(),
        bits: Default::default(),
        failure_mode: m
            .extra
            .get("failure_mode")
            .and_then(|v| serde_json::from_value(v.clone()).ok()),
        plots: m
            .extra
            .get("plots")
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|p| p.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default(),
    }
}
