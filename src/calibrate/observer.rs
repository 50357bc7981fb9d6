//! Watching a calibration: the terminal progress reporter and the argmin observer that records
//! each iteration for the convergence plot.
use std::sync::{Arc, Mutex};

use argmin::core::{observers::Observe, Error as ArgminError, IterState, KV};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The argmin state of a scalar root-finding stage.
pub type ScalarState = IterState<f64, (), (), (), (), f64>;

/// Progress on stderr: a spinner naming the running stage and one line per finished simulation.
#[derive(Debug)]
pub struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    /// A reporter on stderr, or a silent one if `quiet`.
    pub fn new(quiet: bool) -> Self {
        if quiet {
            return Self { bar: None };
        }
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}") {
            bar.set_style(style);
        }
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        Self { bar: Some(bar) }
    }

    /// Shows what is running now.
    pub fn set_message(&self, msg: String) {
        if let Some(bar) = &self.bar {
            bar.set_message(msg);
        }
    }

    /// Prints one line above the spinner (plainly if stderr is not a terminal).
    pub fn line(&self, text: &str) {
        if let Some(bar) = &self.bar {
            if bar.is_hidden() {
                eprintln!("{text}");
            } else {
                bar.println(text);
            }
        }
    }

    /// Removes the spinner.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

/// One solver iteration as the convergence plot sees it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IterationPoint {
    /// Iteration index (0 = the starting value).
    pub iteration: u64,
    /// Parameter value evaluated.
    pub parameter: f64,
    /// Measured value (`residual + target`).
    pub measured: f64,
}

/// An argmin observer recording `(iteration, parameter, measured)` from the solver's key-values
/// (`x`, `residual`).
#[derive(Debug, Clone)]
pub struct ConvergenceObserver {
    target: f64,
    points: Arc<Mutex<Vec<IterationPoint>>>,
}

impl ConvergenceObserver {
    /// An observer for a stage aiming at `target`.
    pub fn new(target: f64) -> Self {
        Self {
            target,
            points: Arc::new(Mutex::new(Vec::new())),
        }
    }

    /// The points recorded so far.
    pub fn points(&self) -> Vec<IterationPoint> {
        self.points.lock().map(|p| p.clone()).unwrap_or_default()
    }

    fn record(&self, kv: &KV) {
        let get = |k: &str| kv.get(k).and_then(|v| v.get_float());
        if let (Some(x), Some(r)) = (get("x"), get("residual")) {
            if let Ok(mut p) = self.points.lock() {
                let iteration = p.len() as u64;
                p.push(IterationPoint {
                    iteration,
                    parameter: x,
                    measured: r + self.target,
                });
            }
        }
    }
}

impl Observe<ScalarState> for ConvergenceObserver {
    fn observe_init(
        &mut self,
        _name: &str,
        _state: &ScalarState,
        kv: &KV,
    ) -> Result<(), ArgminError> {
        self.record(kv);
        Ok(())
    }

    fn observe_iter(&mut self, _state: &ScalarState, kv: &KV) -> Result<(), ArgminError> {
        self.record(kv);
        Ok(())
    }
}
