//! The fidelity knobs one run can turn away from its preset, for the speed/accuracy study
//! (`demcal tradeoff`): fixture size in particle diameters, time step, substeps, solver
//! iterations, contact stiffness, contact damping, the expected speed and the settle criterion.
use crate::error::{Error, Result};
use crate::sim::settings::PGS_ITERATIONS;
use crate::sim::SimSettings;
use serde::{Deserialize, Serialize};

/// Allowed factor of a `--knob` (all but `iterations`): two decades either way of the preset.
pub const KNOB_FACTOR_RANGE: (f64, f64) = (0.01, 100.0);

/// Most solver iterations a `--knob iterations=N` may ask for.
pub const MAX_ITERATIONS: usize = 1000;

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
    /// Expected largest grain speed (`v_max`, a fall plus 0.3 m/s of margin in every test):
    /// the step follows it and the prediction distance stays the same number of radii, so
    /// below 1 a run takes fewer, longer steps; a grain faster than expected meets its
    /// neighbour with less warning (deeper overlaps).
    #[serde(default = "one")]
    pub speed: f64,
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
            speed: 1.0,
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
        let contact_hz = base.contact_hz as f64 * self.stiffness;
        let dt = base.dt * self.dt / self.speed;
        let mut substeps = (base.substeps as f64 * self.substeps).round().max(1.0) as usize;
        if self.speed != 1.0 {
            // The expected speed changes the step, not the contact design: keep the substep
            // stable (omega dt_substep <= 2) as the preset's rule does.
            let stable = (std::f64::consts::TAU * contact_hz * dt / 2.0).ceil() as usize;
            substeps = substeps.max(stable);
        }
        // The knobs turn the base's step, counts and contacts; the rest of the base (an
        // engine's length unit, gravity, tolerances) stays.
        let fresh = SimSettings::with_dt(r_min, v_max * self.speed, dt, substeps, contact_hz);
        SimSettings {
            dt,
            substeps,
            // The default count is the preset's own: an engine's count stays.
            pgs_iterations: if self.iterations == PGS_ITERATIONS {
                base.pgs_iterations
            } else {
                self.iterations.max(1)
            },
            contact_hz: fresh.contact_hz,
            contact_damping: base.contact_damping * self.damping as f32,
            static_contact_hz: (base.static_contact_hz as f64 * self.stiffness) as f32,
            prediction_distance: fresh.prediction_distance,
            ..base
        }
    }

    /// These knobs with one more turned, from `NAME=VALUE` as `demcal run --knob` takes it:
    /// a factor on the preset's choice, or for `iterations` a count. The names are those of
    /// `demcal tradeoff --knobs`, so any row of a study reruns as one run.
    pub fn turn(mut self, knob: &str) -> Result<Self> {
        let invalid = |allowed: &str| Error::Invalid {
            field: "--knob".into(),
            value: knob.into(),
            allowed: allowed.into(),
        };
        let (name, value) = knob
            .split_once('=')
            .ok_or_else(|| invalid("NAME=VALUE, e.g. speed=2"))?;
        let (lo, hi) = KNOB_FACTOR_RANGE;
        let value: f64 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
            .ok_or_else(|| invalid("a positive number after '='"))?;
        if name.trim() == "iterations" {
            if !(1.0..=MAX_ITERATIONS as f64).contains(&value) {
                return Err(invalid(&format!(
                    "a whole number of iterations from 1 to {MAX_ITERATIONS}"
                )));
            }
        } else if !(lo..=hi).contains(&value) {
            return Err(invalid(&format!(
                "a factor on the preset's choice, from {lo} to {hi}"
            )));
        }
        match name.trim() {
            "size" => self.size = value,
            "dt" => self.dt = value,
            "substeps" => self.substeps = value,
            "stiffness" => self.stiffness = value,
            "damping" => self.damping = value,
            "settle" => self.settle = value,
            "speed" => self.speed = value,
            "iterations" if value.fract() == 0.0 => self.iterations = value as usize,
            "iterations" => return Err(invalid("a whole number of iterations, e.g. iterations=4")),
            _ => {
                return Err(invalid(
                    "size, dt, substeps, iterations, stiffness, damping, speed or settle",
                ))
            }
        }
        Ok(self)
    }

    /// The preset with every `NAME=VALUE` of `knobs` turned, in order ([`Tuning::turn`]).
    pub fn from_knobs(knobs: &[String]) -> Result<Self> {
        knobs.iter().try_fold(Self::default(), |t, k| t.turn(k))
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
        factor("speed", self.speed, d.speed);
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

    #[test]
    fn a_knob_turns_by_name_and_bad_input_names_the_flag() {
        let t = Tuning::default()
            .turn("speed=2")
            .unwrap()
            .turn("iterations=8")
            .unwrap();
        assert_eq!(t.speed, 2.0);
        assert_eq!(t.iterations, 8);
        assert_eq!(t.label(), "speed x2, iterations 8");
        for bad in [
            "speed",
            "speed=0",
            "speed=-1",
            "speed=fast",
            "iterations=1.5",
            "mass=2",
        ] {
            let e = Tuning::default().turn(bad).unwrap_err().to_string();
            assert!(e.contains("--knob") && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn a_lower_expected_speed_lengthens_the_step_and_keeps_prediction_and_stability() {
        let base = SimSettings::for_scene(0.0025, 0.0025, 1.0, 10.0);
        let t = Tuning {
            speed: 0.5,
            ..Tuning::default()
        };
        let s = t.sim(base.clone(), 0.0025, 1.0);
        assert!((s.dt - 2.0 * base.dt).abs() < 1e-12);
        assert!((s.prediction_distance - base.prediction_distance).abs() < 1e-9);
        let omega = std::f64::consts::TAU * s.contact_hz as f64;
        assert!(omega * s.dt / s.substeps as f64 <= 2.0 + 1e-9);
        assert_eq!(t.label(), "speed x0.5");
    }
}
