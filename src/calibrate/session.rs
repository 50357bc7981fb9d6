//! One calibration run's shared machinery: the evaluator, the evaluation log, the progress
//! reporter and the seeds, and [`Session::measure`], which turns "measure this material" into
//! one simulation per seed (in parallel, looked up in the log first) and their mean.
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;

use super::evaluator::Evaluator;
use super::executor::{run_task, Executor, Task};
use super::observer::Progress;
use super::slurm::{Batch, BatchFile, SlurmExecutor};
use super::store::{material_fingerprint, EvaluationRecord, EvaluationStore};
use super::Step;
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::slide::FailureKind;
use crate::procedures::{Fidelity, TestKind};

/// Batches of a point whose every seed the guard halted (each after its retries) that the
/// next seeds replace before the point gives up. The quick volume box's scraper pinches a
/// dry-sand grain in about one fill in four (t = 2.42-2.51 s); once a re-check's only seed
/// halted on all its retries and ended a three-hour calibration.
pub const MAX_DROPPED_BATCHES: usize = 2;

/// One seed's record, `true` when taken from the log; or why there is none.
type SeedResult = Result<(EvaluationRecord, bool)>;

/// The evaluator, log, progress and seeds shared by every stage of one calibration.
pub struct Session<'a> {
    evaluator: &'a dyn Evaluator,
    store: Mutex<EvaluationStore>,
    progress: Progress,
    fidelity: Fidelity,
    seeds: Vec<u64>,
    material: String,
    new_runs: AtomicUsize,
    new_cpu_s: Mutex<f64>,
    resumed: AtomicUsize,
    warnings: Mutex<Vec<String>>,
    /// Per stage, the seed variances and counts of its points with an error
    /// ([`Session::seed_scatter`]).
    scatter: Mutex<std::collections::BTreeMap<String, Vec<(f64, usize)>>>,
    /// CPU seconds of simulation the session may start new runs within.
    budget_cpu_s: Option<f64>,
    /// Whether the budget refused a simulation a stage asked for.
    refused: std::sync::atomic::AtomicBool,
    /// Where the simulations run.
    executor: Executor,
    /// Batches submitted to Slurm so far (names each one's directory).
    batches: AtomicUsize,
    /// Every batch measured, resumed ones too: the CPU seconds of its simulations
    /// ([`super::scaling`]).
    batch_log: Mutex<Vec<Vec<f64>>>,
}

impl<'a> Session<'a> {
    /// A session for `spec` (its fixed properties key the log) writing to `store`.
    pub fn new(
        evaluator: &'a dyn Evaluator,
        store: EvaluationStore,
        progress: Progress,
        fidelity: Fidelity,
        seeds: Vec<u64>,
        spec: &MaterialSpec,
    ) -> Self {
        Self {
            evaluator,
            store: Mutex::new(store),
            progress,
            fidelity,
            seeds,
            material: material_fingerprint(spec),
            new_runs: AtomicUsize::new(0),
            new_cpu_s: Mutex::new(0.0),
            resumed: AtomicUsize::new(0),
            warnings: Mutex::new(Vec::new()),
            scatter: Mutex::new(Default::default()),
            budget_cpu_s: None,
            refused: Default::default(),
            executor: Executor::Local,
            batches: AtomicUsize::new(0),
            batch_log: Mutex::new(Vec::new()),
        }
    }

    /// The session with its simulations run by `executor`.
    pub fn with_executor(mut self, executor: Executor) -> Self {
        self.executor = executor;
        self
    }

    /// The session with a CPU budget: once its simulations have spent `budget_s` seconds, no
    /// new one starts ([`Error::BudgetSpent`]); the seeds of a batch already started finish.
    pub fn with_budget(mut self, budget_s: Option<f64>) -> Self {
        self.budget_cpu_s = budget_s;
        self
    }

    /// Whether the budget refused a simulation that a stage asked for (that stage's verdict
    /// rests on fewer runs than its rules ask for).
    pub fn budget_refused(&self) -> bool {
        self.refused.load(Ordering::SeqCst)
    }

    /// [`Error::BudgetSpent`] once the budget is spent.
    pub fn check_budget(&self) -> Result<()> {
        match self.budget_cpu_s {
            Some(budget_s) if self.new_cpu_s() >= budget_s => Err(Error::BudgetSpent {
                spent_s: self.new_cpu_s(),
                budget_s,
            }),
            _ => Ok(()),
        }
    }

    /// The seed scatter (standard deviation, pooled over its points with
    /// [`super::MIN_SEEDS_FOR_ERROR`] seeds or more, every round so far) of `stage`'s
    /// measurements; `None` before it has one.
    pub fn seed_scatter(&self, stage: &str) -> Option<f64> {
        let all = self.scatter.lock().ok()?;
        let points = all.get(stage)?;
        let dof: usize = points.iter().map(|&(_, n)| n - 1).sum();
        let ss: f64 = points.iter().map(|&(var, n)| var * (n - 1) as f64).sum();
        (dof > 0).then(|| (ss / dof as f64).sqrt())
    }

    fn record_scatter(&self, stage: &str, step: &Step) {
        let n = step.seeds.len();
        if n >= super::MIN_SEEDS_FOR_ERROR && step.scatter.is_finite() {
            if let Ok(mut all) = self.scatter.lock() {
                all.entry(stage.to_string())
                    .or_default()
                    .push((step.scatter * step.scatter, n));
            }
        }
    }

    /// The progress reporter.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Simulations run by this session (not taken from the log).
    pub fn new_runs(&self) -> usize {
        self.new_runs.load(Ordering::SeqCst)
    }

    /// CPU seconds of the simulations this session ran (their threads' time), halted attempts
    /// included.
    pub fn new_cpu_s(&self) -> f64 {
        self.new_cpu_s.lock().map_or(0.0, |c| *c)
    }

    /// Every batch measured so far, in order: the CPU seconds of each of its simulations.
    pub fn batches(&self) -> Vec<Vec<f64>> {
        self.batch_log.lock().map(|b| b.clone()).unwrap_or_default()
    }

    /// Simulations taken from the log instead of being run.
    pub fn resumed(&self) -> usize {
        self.resumed.load(Ordering::SeqCst)
    }

    /// Warnings the simulations reported, each prefixed with its stage and seed (drained).
    pub fn take_warnings(&self) -> Vec<String> {
        self.warnings
            .lock()
            .map(|mut w| std::mem::take(&mut *w))
            .unwrap_or_default()
    }

    /// Measures `kind` on `spec` once per seed of the session (in parallel) and returns the
    /// mean as a [`Step`] whose `parameter` is `x`; `label` names the varied parameter in
    /// progress lines.
    pub fn measure(
        &self,
        kind: TestKind,
        stage: &str,
        spec: &MaterialSpec,
        surface: Option<&str>,
        label: &str,
        x: f64,
    ) -> Result<Step> {
        self.measure_seeds(kind, stage, spec, surface, label, x, 1.0, &self.seeds)
    }

    /// The session's seeds: every step measures at least these.
    pub fn seeds(&self) -> &[u64] {
        &self.seeds
    }

    /// [`Session::measure`], then more seeds at the same point while `more` asks for them:
    /// `more(step)` is how many to add to `step` (0 ends it). Each batch takes the seeds after
    /// every seed tried so far (a dropped one is not tried again) and runs in parallel: the
    /// extra seeds a noise-aware point asks for. A batch whose every seed the guard halted is
    /// replaced by the next seeds, at most [`MAX_DROPPED_BATCHES`] times a point. `size` is the
    /// fixture size (a factor on the preset's, [`crate::procedures::tuning::Tuning::size`]);
    /// a size other than 1 needs a `stage` of its own ([`super::multifidelity::sized_stage`]),
    /// which keys its records and its seed scatter.
    #[allow(clippy::too_many_arguments)]
    pub fn measure_until(
        &self,
        kind: TestKind,
        stage: &str,
        spec: &MaterialSpec,
        surface: Option<&str>,
        label: &str,
        x: f64,
        size: f64,
        mut more: impl FnMut(&Step) -> usize,
    ) -> Result<Step> {
        let mut last = self.seeds.iter().copied().max().unwrap_or(0);
        let mut next_seeds = |n: usize| -> Vec<u64> {
            let batch = (1..=n as u64).map(|i| last.wrapping_add(i)).collect();
            last = last.wrapping_add(n as u64);
            batch
        };
        let run =
            |seeds: &[u64]| self.measure_seeds(kind, stage, spec, surface, label, x, size, seeds);
        let mut dropped = 0;
        let mut step = loop {
            let batch = if dropped == 0 {
                self.seeds.clone()
            } else {
                next_seeds(self.seeds.len())
            };
            match run(&batch) {
                Err(Error::Unstable { .. } | Error::TaskLost { .. })
                    if dropped < MAX_DROPPED_BATCHES =>
                {
                    dropped += 1
                }
                r => break r?,
            }
        };
        loop {
            let n = more(&step);
            if n == 0 {
                self.record_scatter(stage, &step);
                return Ok(step);
            }
            match run(&next_seeds(n)) {
                // Stopped by hand or by the budget: the point keeps the seeds it has, and the
                // stage's next simulation ends the calibration.
                Err(Error::Interrupted | Error::BudgetSpent { .. }) => return Ok(step),
                Err(Error::Unstable { .. } | Error::TaskLost { .. })
                    if dropped < MAX_DROPPED_BATCHES =>
                {
                    dropped += 1
                }
                r => step = Step::merge(step, r?),
            }
        }
    }

    /// [`Session::measure`] with the given seeds and fixture size (seeds already in the log
    /// are not re-run).
    #[allow(clippy::too_many_arguments)]
    pub fn measure_seeds(
        &self,
        kind: TestKind,
        stage: &str,
        spec: &MaterialSpec,
        surface: Option<&str>,
        label: &str,
        x: f64,
        size: f64,
        seeds: &[u64],
    ) -> Result<Step> {
        let tasks: Vec<Task> = seeds
            .iter()
            .map(|&seed| Task {
                test: kind,
                stage: stage.to_string(),
                spec: spec.clone(),
                surface: surface.map(str::to_string),
                seed,
                fidelity: self.fidelity,
                size,
                material: self.material.clone(),
            })
            .collect();
        let prefix = format!("{stage:<14} {label} = {x:.4} ");
        let results: Vec<(u64, SeedResult)> = match &self.executor {
            Executor::Local => tasks
                .par_iter()
                .map(|task| (task.seed, self.one(task, &prefix)))
                .collect(),
            Executor::Slurm(slurm) => self.on_slurm(slurm, &tasks, &prefix)?,
        };
        // A seed whose every retry the guard halted is dropped when others measured (one
        // pinched grain in sixteen fills does not end a calibration); a stop request keeps the
        // seeds that finished.
        let mut records: Vec<(EvaluationRecord, bool)> = Vec::new();
        let mut halted = None;
        for (seed, r) in results {
            match r {
                Ok(rec) => records.push(rec),
                Err(e @ (Error::Interrupted | Error::BudgetSpent { .. })) => halted = Some(e),
                Err(e @ (Error::Unstable { .. } | Error::TaskLost { .. })) => {
                    let msg = format!("{stage} (seed {seed}): dropped, every retry halted: {e}");
                    self.progress.line(&msg);
                    if let Ok(mut w) = self.warnings.lock() {
                        w.push(msg);
                    }
                    halted.get_or_insert(e);
                }
                Err(e) => return Err(e),
            }
        }
        if records.is_empty() {
            return Err(halted.unwrap_or_else(|| Error::Setup(format!("{stage}: no seeds to run"))));
        }
        if matches!(halted, Some(Error::Interrupted | Error::BudgetSpent { .. })) {
            self.progress.line(&format!(
                "{stage}: stopped; {} seed(s) of the batch finished",
                records.len()
            ));
        }
        if let Ok(mut log) = self.batch_log.lock() {
            log.push(records.iter().map(|(r, _)| r.cpu_s).collect());
        }
        let values: Vec<f64> = records.iter().map(|(r, _)| r.measurement).collect();
        let (mean, sd) = super::mean_sd(&values);
        // One seed: the simulation's own spread (sector scatter, sampling step).
        let scatter = if records.len() == 1 {
            records[0].0.scatter
        } else {
            sd
        };
        Ok(Step {
            iteration: 0,
            parameter: x,
            value: mean,
            scatter,
            wall_s: records.iter().map(|(r, _)| r.wall_s).sum(),
            cpu_s: records.iter().map(|(r, _)| r.cpu_s).sum(),
            seeds: records.iter().map(|(r, _)| r.seed).collect(),
            values,
            resumed: records.iter().filter(|(_, resumed)| *resumed).count(),
            particles: records.iter().map(|(r, _)| r.particles).max().unwrap_or(0),
            failed_inside: records
                .iter()
                .filter(|(r, _)| r.failure_mode == Some(FailureKind::Internal))
                .count(),
            plots: records
                .iter()
                .find(|(r, _)| !r.plots.is_empty())
                .map(|(r, _)| r.plots.iter().map(Into::into).collect())
                .unwrap_or_default(),
            size,
        })
    }

    /// `task` from the log: its record, the guard's halt, or `None` when it has not run.
    fn logged(&self, task: &Task, prefix: &str) -> Result<Option<Result<EvaluationRecord>>> {
        let key = task.key();
        let store = self.lock_store()?;
        if let Some(rec) = store.get(&key) {
            return Ok(Some(Ok(rec.clone())));
        }
        Ok(store.halted(&key).map(|h| {
            self.progress.line(&format!(
                "{prefix} seed {}: every retry halted (resumed)",
                task.seed
            ));
            Err(h.error())
        }))
    }

    /// One seed: from the log if recorded, else simulated here and appended. `true` = resumed.
    fn one(&self, task: &Task, prefix: &str) -> Result<(EvaluationRecord, bool)> {
        if let Some(logged) = self.logged(task, prefix)? {
            return logged.map(|rec| (self.resumed_line(rec, prefix), true));
        }
        if let Err(e) = self.check_budget() {
            self.refused.store(true, Ordering::SeqCst);
            return Err(e);
        }
        // The cost includes the attempts the guard halted, also when every retry halts (then the
        // halt is logged under the key, so a resumed run drops the seed without simulating it).
        let outcome = run_task(self.evaluator, task, &self.progress);
        self.add_cpu(outcome.cpu_s);
        if let Some(halt) = outcome.halt {
            self.lock_store()?.append_halt(halt)?;
        }
        let rec = outcome.record?;
        self.lock_store()?.append(rec.clone())?;
        Ok((self.new_line(rec, prefix), false))
    }

    /// The seeds of `tasks` not in the log, as one Slurm job array (its tasks append to the
    /// log), read back from the log when the array has left the queue. A task that left no
    /// record is submitted again, [`SlurmExecutor::retries`] times, then dropped as
    /// [`Error::TaskLost`]; a stop request cancels the array and keeps what finished.
    fn on_slurm(
        &self,
        slurm: &SlurmExecutor,
        tasks: &[Task],
        prefix: &str,
    ) -> Result<Vec<(u64, SeedResult)>> {
        let mut results: Vec<Option<SeedResult>> = Vec::new();
        let mut todo = Vec::new();
        for task in tasks {
            results.push(match self.logged(task, prefix)? {
                Some(logged) => Some(logged.map(|rec| (self.resumed_line(rec, prefix), true))),
                None => {
                    todo.push(task.clone());
                    None
                }
            });
        }
        if !todo.is_empty() {
            if let Err(e) = self.check_budget() {
                self.refused.store(true, Ordering::SeqCst);
                return Err(e);
            }
            let store_dir = self.lock_store()?.dir();
            let out = std::path::absolute(&store_dir).map_err(|source| Error::Io {
                path: store_dir,
                source,
            })?;
            let n = self.batches.fetch_add(1, Ordering::SeqCst);
            let dir = slurm.batches.join(format!("{n:04}"));
            let batch = Batch {
                store: out,
                evaluator: slurm.evaluator,
                tasks: todo,
            };
            slurm.prepare(&dir, &BatchFile::Calibration(batch.clone()))?;
            self.progress.set_message(format!(
                "{prefix} Slurm batch {}: {} task(s)",
                dir.display(),
                batch.tasks.len()
            ));
            let (missing, stopped) = slurm.run_batch(
                &dir,
                batch.tasks.len(),
                &mut |missing| {
                    let mut store = self.lock_store()?;
                    store.refresh()?;
                    if let Ok(mut w) = self.warnings.lock() {
                        w.extend(store.damage().iter().cloned());
                    }
                    Ok(missing
                        .into_iter()
                        .filter(|&i| {
                            let key = batch.tasks[i].key();
                            store.get(&key).is_none() && store.halted(&key).is_none()
                        })
                        .collect())
                },
                &|attempt, n| {
                    let msg = format!(
                        "{} (batch {}): {n} task(s) left no record: submitted again ({attempt} of {})",
                        batch.tasks[0].stage,
                        dir.display(),
                        slurm.retries
                    );
                    self.progress.line(&msg);
                    if let Ok(mut w) = self.warnings.lock() {
                        w.push(msg);
                    }
                },
            )?;
            let mut todo = batch.tasks.iter().enumerate();
            for slot in results.iter_mut().filter(|r| r.is_none()) {
                let Some((i, task)) = todo.next() else { break };
                *slot = Some(if missing.contains(&i) {
                    Err(if stopped {
                        Error::Interrupted
                    } else {
                        Error::TaskLost {
                            task: task.describe(),
                            log: dir.join(format!("task-{i}.log")),
                            tries: slurm.retries + 1,
                        }
                    })
                } else {
                    self.array_result(task, prefix)
                });
            }
        }
        Ok(tasks
            .iter()
            .zip(results)
            .map(|(t, r)| (t.seed, r.unwrap_or(Err(Error::Interrupted))))
            .collect())
    }

    /// What an array task left in the log, counted as a simulation of this session.
    fn array_result(&self, task: &Task, prefix: &str) -> Result<(EvaluationRecord, bool)> {
        let key = task.key();
        let store = self.lock_store()?;
        if let Some(halt) = store.halted(&key) {
            self.add_cpu(halt.cpu_s);
            return Err(halt.error());
        }
        let rec = store
            .get(&key)
            .cloned()
            .ok_or_else(|| Error::Setup(format!("{}: no record", task.describe())))?;
        drop(store);
        self.add_cpu(rec.cpu_s);
        Ok((self.new_line(rec, prefix), false))
    }

    fn add_cpu(&self, cpu_s: f64) {
        if let Ok(mut cpu) = self.new_cpu_s.lock() {
            *cpu += cpu_s;
        }
    }

    /// Counts a record taken from the log, with its progress line.
    fn resumed_line(&self, rec: EvaluationRecord, prefix: &str) -> EvaluationRecord {
        self.resumed.fetch_add(1, Ordering::SeqCst);
        self.progress.line(&format!(
            "{prefix} seed {}: {:.2} {} (resumed)",
            rec.seed, rec.measurement, rec.unit
        ));
        rec
    }

    /// Counts a record simulated for this session, with its warnings and progress line.
    fn new_line(&self, rec: EvaluationRecord, prefix: &str) -> EvaluationRecord {
        self.new_runs.fetch_add(1, Ordering::SeqCst);
        if let Ok(mut w) = self.warnings.lock() {
            w.extend(
                rec.warnings
                    .iter()
                    .map(|msg| format!("{} (seed {}): {msg}", rec.stage, rec.seed)),
            );
        }
        self.progress.line(&format!(
            "{prefix} seed {}: {:.2} {}  ({:.1} s)",
            rec.seed, rec.measurement, rec.unit, rec.wall_s
        ));
        rec
    }

    fn lock_store(&self) -> Result<std::sync::MutexGuard<'_, EvaluationStore>> {
        self.store
            .lock()
            .map_err(|_| Error::Setup("the evaluation log was poisoned by a panic".into()))
    }
}
