//! A stop request (Ctrl-C, SIGTERM) that long work honours between steps.
//!
//! A calibration runs for an hour; stopped by hand it must still write what it measured. The
//! command line turns the first signal into a request ([`request`]); every simulation step and
//! every simulation about to start checks it ([`requested`]) and ends with
//! [`Error::Interrupted`](crate::Error::Interrupted), and the calibration returns its partial
//! result, which the command writes out. A library user who never calls [`request`] pays one
//! relaxed atomic load a step.
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Milliseconds a command may take after a stop request, plus one (0: no limit).
static GRACE_MS: AtomicU64 = AtomicU64::new(0);

/// Sets how long the command may go on after a stop request before the process exits anyway
/// (`None`: as long as it takes). The command line sets it; a dry run's is under a second.
pub fn set_grace(grace: Option<Duration>) {
    let ms = grace.map_or(0, |g| (g.as_millis() as u64).saturating_add(1));
    GRACE_MS.store(ms, Ordering::Relaxed);
}

/// How long the command may go on after a stop request ([`set_grace`]).
pub fn grace() -> Option<Duration> {
    match GRACE_MS.load(Ordering::Relaxed) {
        0 => None,
        ms => Some(Duration::from_millis(ms - 1)),
    }
}

/// Asks every simulation in progress to stop at its next step.
pub fn request() {
    REQUESTED.store(true, Ordering::Relaxed);
}

/// Whether a stop was requested.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Fails with [`Error::Interrupted`](crate::Error::Interrupted) once a stop was requested.
pub fn check() -> crate::Result<()> {
    if requested() {
        Err(crate::Error::Interrupted)
    } else {
        Ok(())
    }
}
