//! The fidelity knobs one run can turn away from its preset, for the speed/accuracy study
//! (`demcal tradeoff`): fixture size in particle diameters, time step, substeps, solver
//! iterations, contact stiffness, contact damping and the settle criterion.
use crate::sim::settings::PGS_ITERATIONS;
use crate::sim::SimSettings;
use serde::{Deserialize, Serialize};

/// Multipliers on a preset's own choices; the default (all 1) is the preset itself.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// Fixture size in particle diameters (box, chute plan, pile height): more particles.
    pub size: f64,
    /// Time step.
    pub dt: f64,
    /// Solver substeps per step.
    pub substeps: f64,
    /// rapier's internal PGS iterations per substep (an absolute count, not a factor).
    pub iterations: usize,
    /// Contact natural frequency: stiffer contacts overlap less.
    pub stiffness: f64,
    /// Contact damping ratio (rapier's spring-like contact rows; demcal's default is 10).
    #[serde(default = "one")]
    pub damping: f64,
    /// Settle speed: below 1 a stage waits for a quieter bulk before it ends early.
    pub settle: f64,
}

impl Default for Tuning {
    fn default() -> Self {
        Self {
            size: 1.0,
            dt: 1.0,
            substeps: 1.0,
            iterations: PGS_ITERATIONS,
            stiffness: 1.0,
            damping: 1.0,
            settle: 1.0,
        }
    }
}

fn one() -> f64 {
    1.0
}

impl Tuning {
    /// The preset's settings with these knobs turned; the prediction distance follows the
    /// new step so contacts still exist before grains meet.
    pub fn sim(&self, base: SimSettings, r_min: f64, v_max: f64) -> SimSettings {
        if *self == Self::default() {
            return base;
        }
        let substeps = (base.substeps as f64 * self.substeps).round().max(1.0) as usize;
        let mut s = SimSettings::with_dt(
            r_min,
            v_max,
            base.dt * self.dt,
            substeps,
            base.contact_hz as f64 * self.stiffness,
        );
        s.pgs_iterations = self.iterations.max(1);
        s.contact_damping = base.contact_damping * self.damping as f32;
        s
    }

    /// A short label of the knobs that differ from the preset, e.g. "dt x0.5, substeps x2".
    pub fn label(&self) -> String {
        let d = Self::default();
        let mut parts = Vec::new();
        let mut factor = |name: &str, v: f64, base: f64| {
            if v != base {
                parts.push(format!("{name} x{v}"));
            }
        };
        factor("size", self.size, d.size);
        factor("dt", self.dt, d.dt);
        factor("substeps", self.substeps, d.substeps);
        factor("stiffness", self.stiffness, d.stiffness);
        factor("damping", self.damping, d.damping);
        factor("settle", self.settle, d.settle);
        if self.iterations != d.iterations {
            parts.push(format!("iterations {}", self.iterations));
        }
        if parts.is_empty() {
            "preset".into()
        } else {
            parts.join(", ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_the_preset_and_knobs_turn_the_settings() {
        let base = SimSettings::for_scene(0.0025, 0.0025, 1.0, 10.0);
        assert_eq!(Tuning::default().sim(base.clone(), 0.0025, 1.0), base);
        assert_eq!(Tuning::default().label(), "preset");
        let t = Tuning {
            dt: 0.5,
            substeps: 2.0,
            iterations: 3,
            stiffness: 0.5,
            ..Tuning::default()
        };
        let s = t.sim(base.clone(), 0.0025, 1.0);
        assert!((s.dt - 0.5 * base.dt).abs() < 1e-12);
        assert_eq!(s.substeps, 2 * base.substeps);
        assert_eq!(s.pgs_iterations, 3);
        assert!((s.contact_hz - 0.5 * base.contact_hz).abs() < 1e-3);
        assert_eq!(
            t.label(),
            "dt x0.5, substeps x2, stiffness x0.5, iterations 3"
        );
    }
}
