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
    /// Longest substep allowed, as contact angular frequency x substep (`SimSettings` keeps it
    /// at 2 or less). A contact must resolve within a few substeps: the stability matrix's pour
    /// (docs/physics.md, "Stable envelope") ran clean up to 5.7 and broke from 10 on, but not always
    /// visibly: at 23 the bed fell through itself in one step and came to rest 46 % of a
    /// radius deep without tripping the overlap check, so steps this long are refused outright.
    pub max_omega_dt_substep: f64,
}

impl Default for GuardSettings {
    fn default() -> Self {
        Self {
            max_overlap_fraction: 0.5,
            energy_rise_radii: 0.5,
            bounds: None,
            max_omega_dt_substep: 8.0,
        }
    }
}

/// Running state of the energy check.
///
/// Two rules, both with `tolerance` = lifting the whole bulk by half a mean radius:
/// energy must not exceed its value when the input stopped by more than `tolerance` (contacts
/// can only give back what was stored in them), and must not climb more than `4 tolerance`
/// above the lowest value since (a slow instability after the bulk has come to rest).
#[derive(Clone, Debug, Default)]
pub struct EnergyWatch {
    start: Option<f64>,
    min_energy: Option<f64>,
}

impl EnergyWatch {
    /// Forgets the reference (call whenever energy is fed in).
    pub fn reset(&mut self) {
        self.start = None;
        self.min_energy = None;
    }

    /// Checks the energy `e` against the start of the quiet period and the lowest value since.
    pub fn check(&mut self, e: f64, tolerance: f64, time: f64, step: u64) -> Result<(), Error> {
        let start = *self.start.get_or_insert(e);
        let min = self.min_energy.map_or(e, |m| m.min(e));
        self.min_energy = Some(min);
        let (rise, allowed) = if e - start > tolerance {
            (e - start, tolerance)
        } else if e - min > 4.0 * tolerance {
            (e - min, 4.0 * tolerance)
        } else {
            return Ok(());
        };
        Err(Error::Unstable {
            time,
            step,
            what: format!(
                "mechanical energy grew by {:.3e} J with no energy input (allowed {:.1e} J)",
                rise, allowed
            ),
            advice:
                "contacts are injecting energy: reduce the time step or the contact stiffness, \
                         or raise the substeps"
                    .into(),
        })
    }
}

/// The error for a non-finite particle state.
pub fn non_finite(particle: usize, time: f64, step: u64) -> Error {
    Error::Unstable {
        time,
        step,
        what: format!("particle {particle} has a non-finite position or velocity"),
        advice: "the step is beyond the stable range: reduce the time step or raise the substeps"
            .into(),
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

/// The error for a substep too long for the contacts to resolve.
pub fn substep_too_long(omega_dt: f64, limit: f64, time: f64, step: u64) -> Error {
    Error::Unstable {
        time,
        step,
        what: format!(
            "substep too long for the contacts: omega dt_substep {omega_dt:.1} (limit {limit:.0})"
        ),
        advice: "reduce the time step, raise the substeps or lower the contact frequency".into(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energy_that_only_decays_passes() {
        let mut w = EnergyWatch::default();
        for k in 0..100 {
            w.check(10.0 * (-0.05 * k as f64).exp(), 0.1, 0.0, k)
                .expect("decaying energy");
        }
    }

    #[test]
    fn energy_above_the_quiet_start_fails() {
        let mut w = EnergyWatch::default();
        w.check(1.0, 0.1, 0.0, 0).expect("start");
        w.check(1.05, 0.1, 0.0, 1).expect("within tolerance");
        assert!(w.check(1.2, 0.1, 0.0, 2).is_err());
    }

    #[test]
    fn a_slow_climb_after_settling_fails() {
        let mut w = EnergyWatch::default();
        w.check(1.0, 0.1, 0.0, 0).expect("start");
        w.check(0.0, 0.1, 0.0, 1).expect("dissipated");
        w.check(0.35, 0.1, 0.0, 2)
            .expect("rebound from stored contact energy");
        assert!(w.check(0.45, 0.1, 0.0, 3).is_err());
        w.reset();
        w.check(0.45, 0.1, 0.0, 4).expect("after new input");
    }
}
