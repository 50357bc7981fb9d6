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
        /// Where the text came from (a file path or "<string>").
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
    /// A setup that cannot be simulated (e.g. a fixture too small for the particles).
    #[error("impossible setup: {0}")]
    Setup(String),
}
