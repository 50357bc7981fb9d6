//! rapier settings derived from the particle size and the expected speed, in one place.
//!
//! rapier is tuned for metre-sized bodies; millimetre grains need its length-dependent tolerances
//! rescaled and its contacts stiffened. The rules below come from measurements with rapier 0.36
//! (see `docs/rapier-notes.md`) and are checked by `tests/sim_core.rs` (a settled column of
//! 4000 balls overlaps by less than 5 % of the radius).
use rapier3d::math::Vector;
use rapier3d::prelude::{IntegrationParameters, RigidBody, RigidBodyBuilder, SpringCoefficients};

/// Expected largest particle speed when nothing else is known, m/s (a fall of about 0.2 m).
pub const DEFAULT_V_MAX: f64 = 2.0;

/// rapier's speed cap in demcal's settings, m/s: above anything a scene moves (a rifle bullet
/// is about 1000 m/s), so that it caps nothing. A grain never comes near it: every test's
/// grains move at a few m/s, and a run that blows up is stopped by the guard.
pub const MAX_SPEED: f32 = 1.0e4;

/// Overlap demcal designs the contacts for, as a fraction of the smallest radius.
pub const OVERLAP_TARGET: f64 = 0.025;

/// Depth of the bulk, in layers, the contact stiffness is designed for (the paper's piles are
/// at least 15 diameters high; a volume-test box is filled a little deeper).
pub const DESIGN_LAYERS: f64 = 30.0;

/// rapier's internal PGS iterations per substep. The rolling joints need more than one: a
/// bed that cannot roll (quick chute, rolling friction 0.5, floor friction 0.4, seed 1) slid at
/// 19.8 deg with 1 iteration (atan 0.4 = 21.8), 21.2 with 2, 21.8 with 4, for 5.2, 5.2 and
/// 5.8 s CPU (measured before twisting was resisted). Two did not converge the joints of a
/// held bed: LIGGGHTS' locked spring bed started sliding 2.3 deg early (three seeds), 1.4 with
/// four; the 4000-ball benchmark bed never slept (a few grains restarted every 0.25-1 s),
/// with four it sleeps at 1.5 s. Four cost 1.12x the CPU of two on a moving pour and leave
/// the heaps and the drum within their seed scatter (docs/physics.md, "rapier settings").
pub const PGS_ITERATIONS: usize = 4;

/// Every rapier knob demcal sets, with the reason in the field docs.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Time step, s. Travel per step at `v_max` stays below one smallest radius, and the
    /// prediction distance covers it, so a contact exists before two balls meet (ball-ball CCD
    /// is off); capped at 1/240 s, above which piles of 5 mm balls were seen to jitter. A longer
    /// step does not make a run cheaper: the prediction distance grows with it, and the cost of
    /// a step follows the speculative contacts it brings (quick dry-sand heap, step x2: 16.7 ->
    /// 34.3 us a particle-step, 146 -> 175 s CPU, the angle within the seed scatter). At a given
    /// `v_max` the cost per simulated second is set by `v_max`, not by the step.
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
    /// Natural frequency of contacts with fixed bodies, Hz: demcal's rule is `contact_hz`, so
    /// walls and grains agree (rapier's own default is twice its 30 Hz).
    pub static_contact_hz: f32,
    /// rapier's `length_unit`, m: 4 smallest radii (0.01 for 2.5 mm balls). rapier fattens
    /// every broad-phase leaf by a hard-coded `0.04 length_unit`; at 40 radii that skin was
    /// 1.6 radii and the narrow phase walked ~66 candidate pairs a ball for ~3 real contacts
    /// (half of every step). Every other length-scaled parameter is set in absolute terms
    /// below, so this choice changes the cost, not the physics (a heap was bit-identical at
    /// 40 and 4 radii, 3.5x cheaper: docs/rapier-notes.md).
    pub length_unit: f32,
    /// rapier's allowed linear error (slop), m: 0.2 smallest radii, the value rapier's default
    /// `0.005 length_unit` gave at 40 radii, kept absolute.
    pub allowed_linear_error: f32,
    /// Largest speed at which the solver pushes overlapping grains apart, m/s: 120 smallest
    /// radii a second (rapier's default `3 length_unit` at 40 radii), kept absolute.
    pub max_corrective_velocity: f32,
    /// Speed below which a grain may fall asleep, m/s: 2 smallest radii a second (rapier's
    /// default `0.05 length_unit` at 40 radii), kept absolute.
    pub sleep_speed: f32,
    /// Speculative-contact prediction distance, m: 0.4 radii, or the travel per step at
    /// `v_max` (+10 %) if that is longer, so a contact exists before two balls meet (ball-ball
    /// CCD is off). With 0.6 of the travel, a grain falling onto one that bounced back met it
    /// at `(1 + e) v_max`: 56 % overlaps in the quick volume test at restitution 0.3. 0.4
    /// radii (the floor) cost 25 % less than 0.8 with a heap's angle unchanged (20.17 against
    /// 20.22 deg); 0.2 radii lowered it by 1.7 deg. The step keeps the travel below a radius,
    /// so this is at most 1.1 radii. (rapier's per-body soft CCD, which widens the prediction
    /// for fast pairs only, let the bench's lattice pour sink into itself, 57 % overlaps at
    /// 0.05 s, even with this prediction kept: its pair filter (`narrow_phase::pair_update`)
    /// drops every pair whose tight boxes are apart unless the two approach each other, so
    /// grains falling together carry no contact and meet at full speed when the lower one
    /// stops. On the quick dry-sand heap it cut the cost 1.3x, 2.7x with twice the step, but
    /// the deepest overlap rose from under 10 % to 39 %, and to a halt at 67 % with three times
    /// the step.)
    pub prediction_distance: f32,
    /// rapier's speed cap, m/s, for every body of the world: [`MAX_SPEED`], so that it caps
    /// nothing a scene moves (rapier's default, `400 length_unit`, would be 1.6 m/s at a
    /// 4 mm length unit; the 20 m/s demcal set before braked a user's car or projectile).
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
        let length_unit = (4.0 * r_min) as f32;
        Self {
            dt,
            substeps,
            pgs_iterations: PGS_ITERATIONS,
            contact_hz: contact_hz as f32,
            contact_damping: 10.0,
            static_contact_hz: contact_hz as f32,
            length_unit,
            allowed_linear_error: (0.2 * r_min) as f32,
            max_corrective_velocity: (120.0 * r_min) as f32,
            sleep_speed: (2.0 * r_min) as f32,
            prediction_distance: (0.4 * r_min).max(1.1 * v_max * dt) as f32,
            max_velocity: MAX_SPEED,
            gravity: 9.81,
            sleeping: true,
            contact_recycle_distance: (0.02 * r_min) as f32,
        }
    }

    /// Contact angular frequency times the substep: the contacts' resolution per substep
    /// (at most 2 by [`Self::for_scene`]'s rule).
    pub fn omega_dt_substep(&self) -> f64 {
        std::f64::consts::TAU * self.contact_hz as f64 * self.dt / self.substeps as f64
    }

    /// A dynamic body for a grain at `position` moving at `velocity`, with the sleep threshold
    /// and spin rules these settings need (the same in demcal's world and a user's scene).
    pub fn grain_body(&self, position: Vector, velocity: Vector) -> RigidBody {
        let mut body = RigidBodyBuilder::dynamic()
            .translation(position)
            .linvel(velocity)
            .build();
        self.configure_grain_body(&mut body);
        body
    }

    /// Gives a grain's dynamic body, made elsewhere (by bevy_rapier, say), the sleep threshold
    /// and spin rules of [`Self::grain_body`].
    pub fn configure_grain_body(&self, body: &mut RigidBody) {
        // rapier caps a body's spin at a quarter turn a step (for CCD of rotating shapes); a
        // ball is round, and the cap braked balls rolling faster than 0.79 v_max.
        body.set_allow_fast_rotation(true);
        let activation = body.activation_mut();
        if self.sleeping {
            // rapier's sleep threshold scales with length_unit: keep it absolute.
            activation.normalized_linear_threshold = self.sleep_speed / self.length_unit;
        } else {
            activation.normalized_linear_threshold = -1.0;
            activation.angular_threshold = -1.0;
        }
    }

    /// rapier's integration parameters at these settings: [`Self::apply`] on rapier's defaults.
    pub fn integration_parameters(&self) -> IntegrationParameters {
        let mut p = IntegrationParameters::default();
        self.apply(&mut p);
        p
    }

    /// Writes these settings into rapier's integration parameters.
    pub fn apply(&self, p: &mut IntegrationParameters) {
        p.dt = self.dt as f32;
        p.num_solver_iterations = self.substeps;
        p.num_internal_pgs_iterations = self.pgs_iterations;
        p.length_unit = self.length_unit;
        p.contact_softness = SpringCoefficients::new(self.contact_hz, self.contact_damping);
        // Fixtures are kinematic; a user's scene may have fixed walls.
        p.static_contact_softness =
            SpringCoefficients::new(self.static_contact_hz, self.contact_damping);
        p.normalized_allowed_linear_error = self.allowed_linear_error / self.length_unit;
        p.normalized_max_corrective_velocity = self.max_corrective_velocity / self.length_unit;
        p.normalized_prediction_distance = self.prediction_distance / self.length_unit;
        p.normalized_max_linear_velocity = self.max_velocity / self.length_unit;
        p.normalized_contact_recycle_distance = self.contact_recycle_distance / self.length_unit;
        // One Coulomb cone per contact point: the friction impulse is reported per point (the
        // default "simplified" model adds a twist row and reports none), and the rolling joints
        // were measured against it (tests/rolling.rs).
        p.friction_model = rapier3d::prelude::FrictionModel::Coulomb;
        // Rolling resistance is a joint motor per contact (sim::rolling): warm-started like the
        // contacts, a resting joint carries its torque from step to step.
        p.warmstart_joints = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_mm_balls_get_the_measured_length_unit_and_a_stable_substep() {
        let s = SimSettings::for_particles(0.0025, 0.0025, 0.5);
        assert!((s.length_unit - 0.01).abs() < 1e-6);
        // rapier's defaults at 40 radii, kept in absolute terms.
        let p = s.integration_parameters();
        assert!((p.allowed_linear_error() - 0.0005).abs() < 1e-7);
        assert!((p.max_corrective_velocity() - 0.3).abs() < 1e-5);
        assert!((s.dt - 1.0 / 240.0).abs() < 1e-12);
        // omega = sqrt(3 * 30 * 9.81 / (0.025 * 0.0025)) = 3758 rad/s = 598 Hz;
        // omega dt / 2 = 7.8, so 8 substeps.
        assert!((s.contact_hz - 598.2).abs() < 1.0, "{}", s.contact_hz);
        assert_eq!(s.substeps, 8);
        assert!(s.omega_dt_substep() <= 2.0);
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
