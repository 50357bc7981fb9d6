//! One calibration run's shared machinery: the evaluator, the evaluation log, the progress
//! reporter and the seeds, and [`Session::measure`], which turns "measure this material" into
//! one simulation per seed (in parallel, looked up in the log first) and their mean.
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rayon::prelude::*;

use super::evaluator::Evaluator;
use super::observer::Progress;
use super::store::{
    calibrated_parameters, material_fingerprint, now_unix, EvalKey, EvaluationRecord,
    EvaluationStore, HaltRecord,
};
use super::Step;
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::slide::FailureKind;
use crate::procedures::{Fidelity, RunOptions, TestKind, PHYSICS_VERSION};

/// Batches of a point whose every seed the guard halted (each after its retries) that the
/// next seeds replace before the point gives up. The quick volume box's scraper pinches a
/// dry-sand grain in about one fill in four (t = 2.42-2.51 s); once a re-check's only seed
/// halted on all its retries and ended a three-hour calibration.
pub const MAX_DROPPED_BATCHES: usize = 2;

/// The seed of the last retry is the original one plus this.
const RETRY_SEED_OFFSET: u64 = 1_000_003;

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
        }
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
                Err(Error::Unstable { .. }) if dropped < MAX_DROPPED_BATCHES => dropped += 1,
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
                Err(Error::Unstable { .. }) if dropped < MAX_DROPPED_BATCHES => dropped += 1,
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
        let parameters = calibrated_parameters(spec);
        let results: Vec<(u64, Result<(EvaluationRecord, bool)>)> = seeds
            .par_iter()
            .map(|&seed| {
                let r = self.one(
                    kind,
                    stage,
                    spec,
                    surface,
                    &parameters,
                    seed,
                    label,
                    x,
                    size,
                );
                (seed, r)
            })
            .collect();
        // A seed whose every retry the guard halted is dropped when others measured (one
        // pinched grain in sixteen fills does not end a calibration); a stop request keeps the
        // seeds that finished.
        let mut records: Vec<(EvaluationRecord, bool)> = Vec::new();
        let mut halted = None;
        for (seed, r) in results {
            match r {
                Ok(rec) => records.push(rec),
                Err(e @ (Error::Interrupted | Error::BudgetSpent { .. })) => halted = Some(e),
                Err(e @ Error::Unstable { .. }) => {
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

    /// One seed: from the log if recorded, else simulated and appended. `true` = resumed.
    #[allow(clippy::too_many_arguments)]
    fn one(
        &self,
        kind: TestKind,
        stage: &str,
        spec: &MaterialSpec,
        surface: Option<&str>,
        parameters: &std::collections::BTreeMap<String, f64>,
        seed: u64,
        label: &str,
        x: f64,
        size: f64,
    ) -> Result<(EvaluationRecord, bool)> {
        let key = EvalKey::new(
            kind,
            stage,
            parameters,
            seed,
            self.fidelity,
            &self.material,
            PHYSICS_VERSION,
        );
        let known = self.lock_store()?.get(&key).cloned();
        if let Some(rec) = known {
            self.resumed.fetch_add(1, Ordering::SeqCst);
            self.progress.line(&format!(
                "{stage:<14} {label} = {x:.4}  seed {seed}: {:.2} {} (resumed)",
                rec.measurement, rec.unit
            ));
            return Ok((rec, true));
        }
        let halted = self.lock_store()?.halted(&key).map(|h| h.error());
        if let Some(e) = halted {
            self.progress.line(&format!(
                "{stage:<14} {label} = {x:.4}  seed {seed}: every retry halted (resumed)"
            ));
            return Err(e);
        }
        if let Err(e) = self.check_budget() {
            self.refused.store(true, Ordering::SeqCst);
            return Err(e);
        }
        let opts = RunOptions {
            fidelity: self.fidelity,
            seed,
            surface: surface.map(str::to_string),
            dump_dir: None,
            tuning: crate::procedures::tuning::Tuning {
                size,
                ..Default::default()
            },
        };
        // The cost includes the attempts the guard halted, also when every retry halts (then the
        // halt is logged under the key, so a resumed run drops the seed without simulating it).
        let (m, cpu_s) = crate::cpu::timed(|| self.evaluate_with_retries(kind, stage, spec, opts));
        if let Ok(mut cpu) = self.new_cpu_s.lock() {
            *cpu += cpu_s;
        }
        if let Some(halt) = m
            .as_ref()
            .err()
            .and_then(|e| HaltRecord::of(&key, e, cpu_s))
        {
            self.lock_store()?.append_halt(halt)?;
        }
        let m = m?;
        self.new_runs.fetch_add(1, Ordering::SeqCst);
        if let Ok(mut w) = self.warnings.lock() {
            w.extend(
                m.warnings
                    .iter()
                    .map(|msg| format!("{stage} (seed {seed}): {msg}")),
            );
        }
        let rec = EvaluationRecord {
            test: kind,
            stage: stage.to_string(),
            parameters: parameters.clone(),
            seed,
            fidelity: self.fidelity,
            material: self.material.clone(),
            physics: PHYSICS_VERSION,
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
        };
        self.lock_store()?.append(rec.clone())?;
        self.progress.line(&format!(
            "{stage:<14} {label} = {x:.4}  seed {seed}: {:.2} {}  ({:.1} s)",
            m.value, m.unit, m.wall_s
        ));
        Ok((rec, false))
    }

    /// Runs one simulation; when the guard halts it, retries as its advice says (half the step,
    /// 1.5x stiffer contacts), then with another seed. The halts and the retry that measured are
    /// the measurement's first warnings (so the log and the report keep them); the error of the
    /// last attempt is returned when every retry halts too.
    fn evaluate_with_retries(
        &self,
        kind: TestKind,
        stage: &str,
        spec: &MaterialSpec,
        opts: RunOptions,
    ) -> Result<crate::procedures::Measurement> {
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
            match self.evaluator.evaluate(kind, spec, &attempt) {
                Ok(mut m) => {
                    if !halts.is_empty() {
                        halts.push(format!("retried {how}: measured {:.2} {}", m.value, m.unit));
                        self.progress.line(&format!(
                            "{stage:<14} seed {}: {}",
                            opts.seed,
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
        Err(last.unwrap_or_else(|| Error::Setup(format!("{stage}: no attempt ran"))))
    }

    fn lock_store(&self) -> Result<std::sync::MutexGuard<'_, EvaluationStore>> {
        self.store
            .lock()
            .map_err(|_| Error::Setup("the evaluation log was poisoned by a panic".into()))
    }
}
