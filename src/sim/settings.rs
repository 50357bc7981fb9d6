//! rapier settings derived from the particle size and the expected speed, in one place.
//!
//! rapier is tuned for metre-sized bodies; millimetre grains need its length-dependent tolerances
//! rescaled and its contacts stiffened. The rules below come from measurements with rapier 0.36
//! (see `shared/RAPIER-NOTES.md`) and are checked by `tests/sim_core.rs` (a settled column of
//! 4000 balls overlaps by less than 5 % of the radius).
use rapier3d::prelude::{IntegrationParameters, SpringCoefficients};

/// Expected largest particle speed when nothing else is known, m/s (a fall of about 0.2 m).
pub const DEFAULT_V_MAX: f64 = 2.0;

/// Overlap demcal designs the contacts for, as a fraction of the smallest radius.
pub const OVERLAP_TARGET: f64 = 0.025;

/// Depth of the bulk, in layers, the contact stiffness is designed for (the paper's piles are
/// at least 15 diameters high; a volume-test box is filled a little deeper).
pub const DESIGN_LAYERS: f64 = 30.0;

/// Every rapier knob demcal sets, with the reason in the field docs.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Time step, s. Travel per step at `v_max` stays below one smallest radius, and the
    /// prediction distance covers it, so a contact exists before two balls meet (ball-ball CCD
    /// is off); capped at 1/240 s, above which piles of 5 mm balls were seen to jitter.
    pub dt: f64,
    /// Solver substeps per step (rapier divides `dt` by it): enough that
    /// `omega * dt_substep <= 2` for the contact frequency below.
    pub substeps: usize,
    /// Internal PGS iterations per substep.
    pub pgs_iterations: usize,
    /// Contact natural frequency, Hz. rapier's soft contacts overlap in proportion to the load:
    /// under `n` layers about `3 n g / omega^2` (measured on a settled column: 0.30 mm under 20
    /// layers of 5 mm balls at 305 Hz). The frequency keeps that below [`OVERLAP_TARGET`] of
    /// the smallest radius under [`DESIGN_LAYERS`] layers; the substeps keep it stable
    /// (`omega dt_substep <= 2`; 1000 Hz at 1/960 s substeps jittered).
    pub contact_hz: f32,
    /// Contact damping ratio (rapier's default 10: heavily damped, piles settle).
    pub contact_damping: f32,
    /// rapier's `length_unit`, m: 40 smallest radii (0.1 for 2.5 mm balls). At 1 the 2 cm
    /// prediction distance makes 50 contact pairs a ball; at 0.01 (4 radii) balls tunnel.
    pub length_unit: f32,
    /// Speculative-contact prediction distance, m: at least 0.8 radii and half the travel per
    /// step at `v_max`.
    pub prediction_distance: f32,
    /// Speed cap, m/s (rapier scales its cap with `length_unit`; we set it well above `v_max`
    /// so falling grains are not clamped).
    pub max_velocity: f32,
    /// Gravity, m/s^2, acting along -z.
    pub gravity: f32,
    /// Whether resting particles may sleep (saves time in settled piles).
    pub sleeping: bool,
    /// Relative drift below which rapier reuses a pair's contact points instead of recomputing
    /// them, m: 2 % of the smallest radius. rapier's default scales with `length_unit` to
    /// 0.05 L = 2 radii here, which would keep contact points stale by a whole grain size.
    pub contact_recycle_distance: f32,
}

impl SimSettings {
    /// Settings for particles with radii in `[r_min, r_max]` moving at up to `v_max` m/s.
    pub fn for_particles(r_min: f64, r_max: f64, v_max: f64) -> Self {
        Self::for_scene(r_min, r_max, v_max, DESIGN_LAYERS)
    }

    /// Settings for a bulk `layers` deep: a shallow scene needs softer contacts for the same
    /// overlap, hence fewer substeps (a test models only what it requires).
    pub fn for_scene(r_min: f64, _r_max: f64, v_max: f64, layers: f64) -> Self {
        let v_max = v_max.max(0.1);
        let dt = (r_min / v_max).min(1.0 / 240.0);
        let gravity = 9.81;
        let omega = (3.0 * layers.max(1.0) * gravity / (OVERLAP_TARGET * r_min)).sqrt();
        let substeps = ((omega * dt / 2.0).ceil() as usize).max(4);
        Self::with_dt(r_min, v_max, dt, substeps, omega / std::f64::consts::TAU)
    }

    /// Settings for a given step, substep count and contact frequency (the trade-off study
    /// varies them).
    pub fn with_dt(r_min: f64, v_max: f64, dt: f64, substeps: usize, contact_hz: f64) -> Self {
        let substeps = substeps.max(1);
        let length_unit = (40.0 * r_min) as f32;
        Self {
            dt,
            substeps,
            pgs_iterations: 1,
            contact_hz: contact_hz as f32,
            contact_damping: 10.0,
            length_unit,
            prediction_distance: (0.8 * r_min).max(1.1 * v_max * dt) as f32,
            max_velocity: (10.0 * v_max).max(20.0) as f32,
            gravity: 9.81,
            sleeping: true,
            contact_recycle_distance: (0.02 * r_min) as f32,
        }
    }

    /// Writes these settings into rapier's integration parameters.
    pub fn apply(&self, p: &mut IntegrationParameters) {
        p.dt = self.dt as f32;
        p.num_solver_iterations = self.substeps;
        p.num_internal_pgs_iterations = self.pgs_iterations;
        p.length_unit = self.length_unit;
        let soft = SpringCoefficients::new(self.contact_hz, self.contact_damping);
        p.contact_softness = soft;
        // Fixtures are kinematic, but keep the static rule identical so walls and grains agree.
        p.static_contact_softness = soft;
        p.normalized_prediction_distance = self.prediction_distance / self.length_unit;
        p.normalized_max_linear_velocity = self.max_velocity / self.length_unit;
        p.normalized_contact_recycle_distance = self.contact_recycle_distance / self.length_unit;
        // One Coulomb cone per contact point, with the friction impulse reported per point: the
        // rolling model shares that cone (the default "simplified" model adds an unreported
        // twist constraint and reports no friction impulse).
        p.friction_model = rapier3d::prelude::FrictionModel::Coulomb;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_mm_balls_get_the_measured_length_unit_and_a_stable_substep() {
        let s = SimSettings::for_particles(0.0025, 0.0025, 0.5);
        assert!((s.length_unit - 0.1).abs() < 1e-6);
        assert!((s.dt - 1.0 / 240.0).abs() < 1e-12);
        // omega = sqrt(3 * 30 * 9.81 / (0.025 * 0.0025)) = 3758 rad/s = 598 Hz;
        // omega dt / 2 = 7.8, so 8 substeps.
        assert!((s.contact_hz - 598.2).abs() < 1.0, "{}", s.contact_hz);
        assert_eq!(s.substeps, 8);
        let omega_dt_sub = std::f64::consts::TAU * s.contact_hz as f64 * s.dt / s.substeps as f64;
        assert!(omega_dt_sub <= 2.0);
    }

    #[test]
    fn fast_impacts_shorten_the_step_and_the_prediction_covers_a_step() {
        let slow = SimSettings::for_particles(0.0025, 0.0025, 1.0);
        let fast = SimSettings::for_particles(0.0025, 0.0025, 10.0);
        assert!(fast.dt < slow.dt);
        assert!(fast.dt * 10.0 <= 0.0025 + 1e-12);
        assert!(fast.prediction_distance as f64 >= 10.0 * fast.dt);
    }
}
