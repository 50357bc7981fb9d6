//! A stop request (Ctrl-C, SIGTERM) that long work honours between steps.
//!
//! A calibration runs for an hour; stopped by hand it must still write what it measured. The
//! command line turns the first signal into a request ([`request`]); every simulation step and
//! every simulation about to start checks it ([`requested`]) and ends with
//! [`Error::Interrupted`](crate::Error::Interrupted), and the calibration returns its partial
//! result, which the command writes out. A library user who never calls [`request`] pays one
//! relaxed atomic load a step.
use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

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
