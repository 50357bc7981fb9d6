//! The stability guard: a run that goes unphysical stops with an error, never with a number.
//!
//! Checked while stepping: non-finite state; particles leaving the allowed region; overlaps
//! deeper than a fraction of the smallest radius; and, while nothing feeds energy in (no moving
//! fixture, no injection), total mechanical energy (kinetic + gravitational) that grows instead
//! of decaying. Each failure names what happened and what to change.
use crate::error::Error;

/// Thresholds of the stability guard.
#[derive(Clone, Debug, PartialEq)]
pub struct GuardSettings {
    /// Deepest allowed overlap as a fraction of the smallest radius.
    pub max_overlap_fraction: f32,
    /// Allowed energy rise without input, in units of `total mass * g * mean radius`
    /// (lifting the whole bulk by this many radii).
    pub energy_rise_radii: f64,
    /// Axis-aligned region particles must stay in, `[min, max]` corners, m.
    pub bounds: Option<([f32; 3], [f32; 3])>,
}

impl Default for GuardSettings {
    fn default() -> Self {
        Self { max_overlap_fraction: 0.5, energy_rise_radii: 0.5, bounds: None }
    }
}

/// Running state of the energy check.
#[derive(Clone, Debug, Default)]
pub struct EnergyWatch {
    min_energy: Option<f64>,
}

impl EnergyWatch {
    /// Forgets the reference (call whenever energy is fed in).
    pub fn reset(&mut self) {
        self.min_energy = None;
    }

    /// Checks the energy `e` against the lowest seen since the last reset.
    pub fn check(&mut self, e: f64, tolerance: f64, time: f64, step: u64) -> Result<(), Error> {
        let min = *self.min_energy.get_or_insert(e);
        if e < min {
            self.min_energy = Some(e);
        } else if e - min > tolerance {
            return Err(Error::Unstable {
                time,
                step,
                what: format!(
                    "mechanical energy grew by {:.3e} J with no energy input (allowed {:.1e} J)",
                    e - min,
                    tolerance
                ),
                advice: "contacts are injecting energy: reduce the time step or the contact stiffness, \
                         or raise the substeps"
                    .into(),
            });
        }
        Ok(())
    }
}

/// The error for a non-finite particle state.
pub fn non_finite(particle: usize, time: f64, step: u64) -> Error {
    Error::Unstable {
        time,
        step,
        what: format!("particle {particle} has a non-finite position or velocity"),
        advice: "the step is beyond the stable range: reduce the time step or raise the substeps".into(),
    }
}

/// The error for a particle outside the allowed region.
pub fn escaped(particle: usize, pos: [f32; 3], time: f64, step: u64) -> Error {
    Error::Unstable {
        time,
        step,
        what: format!(
            "particle {particle} left the fixture at ({:.4}, {:.4}, {:.4}) m",
            pos[0], pos[1], pos[2]
        ),
        advice: "particles are tunnelling through walls: reduce the time step, slow the impacts, \
                 or thicken the walls"
            .into(),
    }
}

/// The error for an overlap deeper than allowed.
pub fn overlap(depth: f32, radius: f32, fraction: f32, time: f64, step: u64) -> Error {
    Error::Unstable {
        time,
        step,
        what: format!(
            "overlap of {:.3} mm ({:.0} % of the smallest radius {:.3} mm; limit {:.0} %)",
            depth * 1e3,
            100.0 * depth / radius,
            radius * 1e3,
            100.0 * fraction
        ),
        advice: "contacts are too soft or impacts too fast for the step: reduce the time step or \
                 raise the contact frequency"
            .into(),
    }
}
