//! Classic DEM critical time steps (Rayleigh, Hertz, Cundall) and the step they suggest.
//!
//! Jensen, Fraser & Laird (LS-DYNA Users Conference 2014) size the step of a penalty-spring DEM
//! code from three estimates, after the LIGGGHTS manual and LS-DYNA:
//!
//! - Rayleigh: `dt_R = pi r / (0.1631 nu + 0.8766) * sqrt(rho / G)`, `G = E / (2 (1 + nu))`;
//! - Hertz: `dt_H = 2.87 (m^2 / (r E^2 v_max))^0.2`, `m = rho 4/3 pi r^3`;
//! - Cundall (LS-DYNA): `dt_C = 0.2 pi sqrt(rho 4/3 pi r^2 / (K NORMK))`, `K = E / (3 (1 - 2 nu))`;
//!
//! and take `dt = 0.2 min(dt_R, dt_H, dt_C)` with `r` the smallest particle radius.
//!
//! rapier is an impulse solver with soft contact constraints, not a penalty-spring code, so these
//! limits do not bound its stability the way they bound LIGGGHTS or LS-DYNA: demcal reports them
//! for reference, and the step it actually uses comes from the simulation settings.
use serde::Serialize;

use crate::error::{Error, Result};
use crate::material::MaterialSpec;

/// Default maximum expected particle speed (m/s) for the Hertz estimate.
///
/// 2 m/s is the impact speed of a free fall of about 0.2 m (`sqrt(2 g h)` = 1.98 m/s), the
/// largest drop in the calibration fixtures (injection above a cone or a chute), so no contact in
/// the three tests should close faster than this.
pub const DEFAULT_V_MAX: f64 = 2.0;

/// Default LS-DYNA `NORMK` penalty scale for the Cundall estimate: the middle of 0.001-0.1.
pub const DEFAULT_NORMK: f64 = 0.01;

/// Allowed `v_max`, m/s: from a creeping flow to ten times the speed of sound in air.
pub const V_MAX_RANGE: (f64, f64) = (1e-3, 3e3);

/// Allowed `NORMK`: around LS-DYNA's typical 0.001-0.1, three decades either side.
pub const NORMK_RANGE: (f64, f64) = (1e-6, 100.0);

/// Fraction of the smallest critical step used as the time step (Jensen et al. 2014).
pub const SAFETY_FACTOR: f64 = 0.2;

/// What the three estimates need: the smallest grain and the material stiffness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimestepInputs {
    /// Particle radius (m); the smallest radius of the material.
    pub radius: f64,
    /// Grain density (kg/m^3).
    pub density: f64,
    /// Young's modulus (Pa).
    pub youngs_modulus: f64,
    /// Poisson ratio.
    pub poisson_ratio: f64,
    /// Maximum expected impact speed (m/s), for the Hertz estimate.
    pub v_max: f64,
    /// LS-DYNA `NORMK` penalty scale, for the Cundall estimate.
    pub normk: f64,
}

/// The three critical steps (s), the inputs they came from, and the chosen step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CriticalTimesteps {
    /// The inputs.
    pub inputs: TimestepInputs,
    /// Rayleigh-wave estimate (s).
    pub rayleigh_s: f64,
    /// Hertz contact-duration estimate (s).
    pub hertz_s: f64,
    /// Cundall (LS-DYNA) spring-mass estimate (s).
    pub cundall_s: f64,
    /// Chosen step: `SAFETY_FACTOR` times the smallest of the three (s).
    pub dt_s: f64,
}

impl TimestepInputs {
    /// Inputs from a (validated) material: its smallest radius and its stiffness.
    pub fn from_material(spec: &MaterialSpec, v_max: f64, normk: f64) -> Self {
        Self {
            radius: spec.particle.min_radius(),
            density: spec.particle.density,
            youngs_modulus: spec.particle.youngs_modulus,
            poisson_ratio: spec.particle.poisson_ratio,
            v_max,
            normk,
        }
    }

    /// Checks `v_max` and `normk` ([`V_MAX_RANGE`], [`NORMK_RANGE`]); material values are
    /// checked by the material spec.
    pub fn validate(&self) -> Result<()> {
        for (field, v, (lo, hi), unit) in [
            ("v_max", self.v_max, V_MAX_RANGE, " m/s"),
            ("normk", self.normk, NORMK_RANGE, ""),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(Error::Invalid {
                    field: field.to_string(),
                    value: format!("{v}"),
                    allowed: format!("must be a finite number from {lo:e} to {hi:e}{unit}"),
                });
            }
        }
        Ok(())
    }
}

impl CriticalTimesteps {
    /// Name of the estimate that limits the step: "Rayleigh", "Hertz" or "Cundall".
    pub fn limiting(&self) -> &'static str {
        if self.rayleigh_s <= self.hertz_s && self.rayleigh_s <= self.cundall_s {
            "Rayleigh"
        } else if self.hertz_s <= self.cundall_s {
            "Hertz"
        } else {
            "Cundall"
        }
    }
}

/// Computes the three critical steps and `dt = 0.2 min(...)`.
///
/// Inputs are not checked here (see [`MaterialSpec::validate`] and
/// [`TimestepInputs::validate`]); out-of-range inputs give NaN or infinite steps, never a panic.
///
/// - Hertz uses `E` as the paper writes it, not the effective modulus `E / (2 (1 - nu^2))` or
///   the effective radius `r / 2` of the LIGGGHTS manual.
/// - Cundall uses the bulk modulus `K = E / (3 (1 - 2 nu))`. Jensen et al. (2014) print
///   `E / (3 (1 + 2 nu))`, which is not an elastic modulus (it stays finite as `nu -> 0.5`,
///   where an incompressible solid's bulk modulus diverges). The bulk modulus of isotropic
///   elasticity, `E / (3 (1 - 2 nu))`, is the physically meaningful form and is what LS-DYNA's
///   `NORMK` scales (`*CONTROL_DISCRETE_ELEMENT`); see DESIGN.md section 1.
pub fn critical_timesteps(inputs: &TimestepInputs) -> CriticalTimesteps {
    use std::f64::consts::PI;
    let TimestepInputs {
        radius: r,
        density: rho,
        youngs_modulus: e,
        poisson_ratio: nu,
        v_max,
        normk,
    } = *inputs;
    let shear = e / (2.0 * (1.0 + nu));
    let rayleigh_s = PI * r / (0.1631 * nu + 0.8766) * (rho / shear).sqrt();
    let mass = rho * 4.0 / 3.0 * PI * r.powi(3);
    let hertz_s = 2.87 * (mass * mass / (r * e * e * v_max)).powf(0.2);
    let bulk = e / (3.0 * (1.0 - 2.0 * nu));
    let cundall_s = 0.2 * PI * (rho * 4.0 / 3.0 * PI * r * r / (bulk * normk)).sqrt();
    let dt_s = SAFETY_FACTOR * rayleigh_s.min(hertz_s).min(cundall_s);
    CriticalTimesteps {
        inputs: *inputs,
        rayleigh_s,
        hertz_s,
        cundall_s,
        dt_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn glass() -> TimestepInputs {
        TimestepInputs {
            radius: 0.0025,
            density: 2500.0,
            youngs_modulus: 5.0e6,
            poisson_ratio: 0.3,
            v_max: 2.0,
            normk: 0.01,
        }
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        ((a - b) / b).abs() < rel
    }

    #[test]
    fn glass_beads_by_hand() {
        let t = critical_timesteps(&glass());
        // Rayleigh:
        //   G = E / (2 (1 + nu)) = 5e6 / 2.6 = 1.923077e6 Pa
        //   rho / G = 2500 / 1.923077e6 = 1.3e-3 s^2/m^2, sqrt = 3.605551e-2 s/m
        //   0.1631 * 0.3 + 0.8766 = 0.04893 + 0.8766 = 0.92553
        //   pi r = pi * 0.0025 = 7.853982e-3 m;  / 0.92553 = 8.485929e-3 m
        //   dt_R = 8.485929e-3 * 3.605551e-2 = 3.059645e-4 s
        assert!(close(t.rayleigh_s, 3.059645e-4, 1e-6), "{}", t.rayleigh_s);
        // Hertz:
        //   m = 2500 * 4/3 * pi * 0.0025^3 = 2500 * 4.18879 * 1.5625e-8 = 1.636246e-4 kg
        //   m^2 = 2.677302e-8 kg^2
        //   r E^2 v_max = 0.0025 * 2.5e13 * 2 = 1.25e11
        //   m^2 / (r E^2 v) = 2.141841e-19;  ^0.2 = 1.845684e-4
        //   dt_H = 2.87 * 1.845684e-4 = 5.297114e-4 s
        assert!(close(t.hertz_s, 5.297114e-4, 1e-6), "{}", t.hertz_s);
        // Cundall:
        //   K = E / (3 (1 - 2 nu)) = 5e6 / 1.2 = 4.166667e6 Pa;  K * NORMK = 4.166667e4 Pa
        //   rho 4/3 pi r^2 = 2500 * 4.18879 * 6.25e-6 = 6.544985e-2 kg/m
        //   6.544985e-2 / 4.166667e4 = 1.570796e-6 s^2;  sqrt = 1.253314e-3 s
        //   dt_C = 0.2 pi * 1.253314e-3 = 0.6283185 * 1.253314e-3 = 7.874805e-4 s
        assert!(close(t.cundall_s, 7.874805e-4, 1e-6), "{}", t.cundall_s);
        // dt = 0.2 * min(3.059645e-4, 5.297114e-4, 7.874805e-4) = 0.2 * 3.059645e-4 = 6.11929e-5 s
        assert!(close(t.dt_s, 6.119290e-5, 1e-6), "{}", t.dt_s);
        assert_eq!(t.limiting(), "Rayleigh");
    }

    #[test]
    fn scaling_with_radius() {
        // All three estimates are linear in r: Rayleigh ~ r, Cundall ~ sqrt(r^2) = r, and
        // Hertz ~ (m^2 / r)^0.2 ~ (r^6 / r)^0.2 = (r^5)^0.2 = r.
        let a = critical_timesteps(&glass());
        let b = critical_timesteps(&TimestepInputs {
            radius: 2.0 * glass().radius,
            ..glass()
        });
        assert!(close(b.rayleigh_s / a.rayleigh_s, 2.0, 1e-12));
        assert!(close(b.hertz_s / a.hertz_s, 2.0, 1e-12));
        assert!(close(b.cundall_s / a.cundall_s, 2.0, 1e-12));
        assert!(close(b.dt_s / a.dt_s, 2.0, 1e-12));
        // Stiffer is faster: Rayleigh, Cundall ~ E^-1/2, Hertz ~ E^-0.4; Hertz ~ v_max^-0.2.
        let s = critical_timesteps(&TimestepInputs {
            youngs_modulus: 4.0 * glass().youngs_modulus,
            v_max: 32.0 * glass().v_max,
            ..glass()
        });
        assert!(close(s.rayleigh_s / a.rayleigh_s, 0.5, 1e-12));
        assert!(close(s.cundall_s / a.cundall_s, 0.5, 1e-12));
        assert!(close(s.hertz_s / a.hertz_s, 4f64.powf(-0.4) * 0.5, 1e-12));
        // Cundall ~ NORMK^-1/2.
        let k = critical_timesteps(&TimestepInputs {
            normk: 0.04,
            ..glass()
        });
        assert!(close(k.cundall_s / a.cundall_s, 0.5, 1e-12));
    }

    #[test]
    fn limiting_picks_the_smallest() {
        // A tiny NORMK makes the Cundall spring soft (long step); a huge one makes it limiting.
        let c = critical_timesteps(&TimestepInputs {
            normk: 10.0,
            ..glass()
        });
        assert_eq!(c.limiting(), "Cundall");
        assert!(close(c.dt_s, 0.2 * c.cundall_s, 1e-12));
    }

    #[test]
    fn from_material_uses_smallest_radius() {
        let text = r#"
name = "sand"
[particle]
radius_min = 0.001
radius_max = 0.0015
density = 2650.0
youngs_modulus = 1e7
poisson_ratio = 0.25
restitution = 0.4
friction = 0.5
rolling_friction = 0.1
"#;
        let spec = MaterialSpec::from_toml_str(text, "<t>", &[]).expect("valid");
        let i = TimestepInputs::from_material(&spec, DEFAULT_V_MAX, DEFAULT_NORMK);
        assert_eq!(i.radius, 0.001);
        assert_eq!(i.density, 2650.0);
        assert_eq!(i.poisson_ratio, 0.25);
        let t = critical_timesteps(&i);
        assert!(t.dt_s.is_finite() && t.dt_s > 0.0);
    }

    #[test]
    fn invalid_inputs_are_rejected_before() {
        // nu = 0.5 would make K infinite (dt_C = 0); the material spec refuses it first.
        let text = r#"
name = "bad"
[particle]
radius = 0.001
density = 2650.0
youngs_modulus = 1e7
poisson_ratio = 0.5
restitution = 0.4
friction = 0.5
rolling_friction = 0.1
"#;
        assert!(matches!(
            MaterialSpec::from_toml_str(text, "<t>", &[]),
            Err(Error::Invalid { field, .. }) if field == "particle.poisson_ratio"
        ));
        for (v, k) in [
            (0.0, 0.01),
            (-1.0, 0.01),
            (2.0, 0.0),
            (f64::NAN, 0.01),
            (2.0, f64::INFINITY),
        ] {
            let i = TimestepInputs {
                v_max: v,
                normk: k,
                ..glass()
            };
            assert!(i.validate().is_err(), "v_max {v} normk {k}");
            // Unchecked, the computation still does not panic.
            let _ = critical_timesteps(&i);
        }
        glass().validate().expect("glass inputs are valid");
    }

    #[test]
    fn json_field_names() {
        let v = serde_json::to_value(critical_timesteps(&glass())).expect("json");
        let keys: Vec<&String> = v.as_object().expect("object").keys().collect();
        assert_eq!(keys.len(), 5);
        for k in ["inputs", "rayleigh_s", "hertz_s", "cundall_s", "dt_s"] {
            assert!(v.get(k).is_some(), "{k}");
        }
        let inputs = v["inputs"].as_object().expect("inputs");
        assert_eq!(inputs.len(), 6);
        for k in [
            "radius",
            "density",
            "youngs_modulus",
            "poisson_ratio",
            "v_max",
            "normk",
        ] {
            assert!(inputs.contains_key(k), "{k}");
        }
    }
}
