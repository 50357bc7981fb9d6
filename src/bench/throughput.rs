//! The throughput benchmark: one repose evaluation and one whole calibration at a preset,
//! with the work done (particle-steps) and where the stepping time went.
use crate::calibrate::{self, CalibrateOptions, Evaluator, SimEvaluator};
use crate::error::Result;
use crate::material::MaterialSpec;
use crate::procedures::{self, Cost, Fidelity, Measurement, RunOptions, TestKind};
use serde::Serialize;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

/// What one job cost.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Throughput {
    /// What was run.
    pub job: String,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// Simulations run.
    pub simulations: usize,
    /// Largest particle count of a simulation.
    pub particles: usize,
    /// Simulated time, summed over the simulations, s.
    pub sim_s: f64,
    /// Particles advanced per wall-clock second of stepping.
    pub particle_steps_per_s: f64,
    /// Share of the stepping time inside rapier's step (0-1); the rest is demcal's own code.
    pub rapier_share: f64,
    /// Stepping time and work, summed over the simulations.
    pub cost: Cost,
}

impl Throughput {
    fn of(job: &str, wall_s: f64, runs: &[Measurement]) -> Self {
        let cost = runs.iter().fold(Cost::default(), |a, m| a + m.cost);
        let stepping = cost.rapier_s + cost.demcal_s;
        Self {
            job: job.to_string(),
            wall_s,
            simulations: runs.len(),
            particles: runs.iter().map(|m| m.particles).max().unwrap_or(0),
            sim_s: runs.iter().map(|m| m.sim_s).sum(),
            particle_steps_per_s: cost.particle_steps as f64 / stepping.max(f64::MIN_POSITIVE),
            rapier_share: cost.rapier_s / stepping.max(f64::MIN_POSITIVE),
            cost,
        }
    }
}

/// Records every measurement a calibration makes.
struct Recorder(Mutex<Vec<Measurement>>);

impl Evaluator for Recorder {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        let m = SimEvaluator.evaluate(kind, spec, opts)?;
        if let Ok(mut v) = self.0.lock() {
            v.push(m.clone());
        }
        Ok(m)
    }
}

/// Runs one repose evaluation and one whole calibration of `spec` at `fidelity`; the
/// calibration writes into `scratch` (which must not hold an earlier calibration: it would
/// resume instead of simulating).
pub fn measure(spec: &MaterialSpec, fidelity: Fidelity, scratch: &Path) -> Result<Vec<Throughput>> {
    let opts = RunOptions {
        fidelity,
        seed: 1,
        ..RunOptions::default()
    };
    let t0 = Instant::now();
    let pile = procedures::run(TestKind::Repose, spec, &opts)?;
    let repose = Throughput::of("one repose evaluation", t0.elapsed().as_secs_f64(), &[pile]);

    let recorder = Recorder(Mutex::new(Vec::new()));
    let options = CalibrateOptions {
        fidelity,
        out_dir: scratch.to_path_buf(),
        quiet: true,
        ..CalibrateOptions::default()
    };
    let t1 = Instant::now();
    // A calibration that ends short of a target still did its work: measure it either way.
    let outcome = calibrate::calibrate_with(spec, &options, &recorder);
    let wall = t1.elapsed().as_secs_f64();
    let runs = recorder.0.into_inner().unwrap_or_default();
    let mut whole = Throughput::of("one whole calibration", wall, &runs);
    if let Err(e) = outcome {
        whole.job = format!(
            "one whole calibration (ended: {})",
            e.to_string().lines().next().unwrap_or("")
        );
    }
    Ok(vec![repose, whole])
}
