//! The library's error type: every variant says what went wrong and where.
use std::path::PathBuf;

/// Result alias used across demcal.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in demcal.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A spec file is not valid TOML or has unknown keys or wrong types.
    #[error("{origin}: {message}")]
    Parse {
        /// Where the text came from (a file path or `"<string>"`).
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value is outside its allowed range.
    #[error("{field} = {value}: {allowed}")]
    Invalid {
        /// Dotted key of the field, e.g. `particle.poisson_ratio`.
        field: String,
        /// The offending value, as written.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// An output directory another calibration holds (its lock file is locked).
    #[error(
        "{dir}: another calibration is using this output directory ({holder}); wait for it to \
         end or choose another --out (the lock is {lock})"
    )]
    Locked {
        /// The output directory.
        dir: PathBuf,
        /// The lock file inside it.
        lock: PathBuf,
        /// Who holds it, as the holder wrote it (process id and start time).
        holder: String,
    },
    /// The simulation became unphysical and was stopped by the stability guard.
    #[error("simulation stopped at t = {time:.4} s (step {step}): {what}. {advice}")]
    Unstable {
        /// Simulated time when the guard fired.
        time: f64,
        /// Step index when the guard fired.
        step: u64,
        /// What happened.
        what: String,
        /// What to change.
        advice: String,
    },
    /// A simulation given to another executor (a Slurm array task) left no record however
    /// often it was submitted: it failed, ran out of time or was cancelled every time.
    #[error("{task}: the array task left no record in {tries} tries (failed, out of time or cancelled); its log: {}", log.display())]
    TaskLost {
        /// Which simulation (stage and seed).
        task: String,
        /// The last try's output.
        log: PathBuf,
        /// Times it was submitted.
        tries: usize,
    },
    /// A stop was requested (Ctrl-C or SIGTERM): the simulations in progress ended early.
    #[error("interrupted (Ctrl-C or SIGTERM): the simulations in progress were stopped")]
    Interrupted,
    /// The CPU budget of a calibration is spent: it stops as on Ctrl-C, with what it has.
    #[error("CPU budget spent: {spent_s:.0} s of simulation against a budget of {budget_s:.0} s")]
    BudgetSpent {
        /// CPU seconds the calibration's simulations took.
        spent_s: f64,
        /// The budget, CPU seconds.
        budget_s: f64,
    },
    /// A setup that cannot be simulated (e.g. a fixture too small for the particles).
    #[error("impossible setup: {0}")]
    Setup(String),
    /// A slide target above the angle at which the bed fails inside the bulk: two points
    /// failing inside show that more surface friction does not lift the angle (the target may
    /// still be met, by a failure angle within its tolerance).
    #[error(
        "{stage}: the bed fails inside the bulk at {angle:.2} deg ({parameter} = {at:.4}; \
         {below_angle:.2} deg at {below_at:.4}), below the target {target:.2} deg: more surface \
         friction does not lift it, the bulk's internal friction limits the angle (a stronger \
         bulk, from the repose stage, can lift it)"
    )]
    FailsInside {
        /// The calibration stage, e.g. `slide:steel`.
        stage: String,
        /// The surface parameter at that point.
        parameter: String,
        /// Its value.
        at: f64,
        /// The measured angle, deg.
        angle: f64,
        /// The lower surface parameter where the bed also failed inside.
        below_at: f64,
        /// The angle measured there, deg.
        below_angle: f64,
        /// The target, deg.
        target: f64,
    },
    /// A calibration target that no parameter value in the allowed range reaches.
    #[error(
        "{stage}: target {target:.1} {unit} not reachable with {parameter} in [{:.2}, {:.2}]: \
         measured {}",
        .explored.0,
        .explored.1,
        measured_list(.measured, .unit)
    )]
    Unreachable {
        /// The calibration stage, e.g. `slide:steel`.
        stage: String,
        /// The parameter that was varied, e.g. `surfaces.steel.friction`.
        parameter: String,
        /// The allowed parameter range `(lo, hi)`.
        explored: (f64, f64),
        /// Every `(parameter, measured value)` evaluated, sorted by parameter.
        measured: Vec<(f64, f64)>,
        /// The target value.
        target: f64,
        /// Unit of the target and the measured values.
        unit: String,
    },
}

/// "12.1 deg at 0.02, ..., 41.0 deg at 1.50" for [`Error::Unreachable`].
fn measured_list(measured: &[(f64, f64)], unit: &str) -> String {
    if measured.is_empty() {
        return "nothing".to_string();
    }
    measured
        .iter()
        .map(|(x, v)| format!("{v:.1} {unit} at {x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}
