//! The engine a material is calibrated for: the user's rapier step, solver counts and contact
//! softness (`[engine]` in the spec), resolved into the [`SimSettings`] every test, the guard and
//! the user's scene run at.
//!
//! A spec without `[engine]` runs each test at demcal's derived settings, as before: each test
//! designs its contacts for its own depth and fastest grain ([`SimSettings::for_scene`]). A
//! profile other than `derived` is one engine for the whole scene, the user's: every test runs
//! at the settings a user's scene gets from [`EngineSpec::scene_settings`], so what was
//! calibrated is what the scene steps. Keys the spec gives replace the profile's; keys it leaves
//! out follow demcal's rules given the ones fixed (a fixed substep count caps the contact
//! frequency at a stable one; a fixed step leaves the substeps to cover the contacts).
//!
//! [`assess`] says whether the grains can hold at the settings, for `demcal check`: the travel
//! per step against the prediction distance, the expected overlap under a test's depth and the
//! contacts' resolution per substep, each with what would hold.
pub use crate::material::engine::*;

use crate::error::Error;
use crate::material::MaterialSpec;
use crate::sim::settings::{self, SimSettings, DESIGN_LAYERS, PGS_ITERATIONS};
use rapier3d::prelude::IntegrationParameters;
use std::f64::consts::TAU;

/// Expected overlap, as a fraction of the smallest radius, above which the grains are not
/// expected to hold: half the guard's limit, because impacts press deeper than the static load.
pub const HOLD_OVERLAP_FRACTION: f64 = 0.25;

/// Contact angular frequency x substep the profiles with a fixed substep count design to: the
/// stable envelope's pour ran clean up to 5.7 (docs/physics.md, "Stable envelope") and the
/// guard refuses more than 8; the derived rule's 2 would leave 5 mm grains 30 layers deep
/// sinking 77 % of a radius at a game's 1/240 s substep, 4 leaves 19 %.
pub const FIXED_COUNT_OMEGA_DT: f64 = 4.0;

/// Longest travel per step, in smallest radii, at which a test's pour holds. Measured on dry
/// sand coarse-grained to 5-7.5 mm at a 1/60 s step (`docs/engine.md`): the quick box fill
/// at 5.95 radii a step halted on the overlap guard with 1 PGS iteration, and held at 3.97
/// (1/90 s) and 2.98 (1/120 s); the quick heap's pour at 5.37 radii halted at its fourth
/// step whatever the substeps (4-16), PGS iterations (1-4) or contacts (153-600 Hz), and
/// held at 4.0 (1/80 s). demcal's derived step is 1 radius.
pub const MAX_TRAVEL_RADII: f64 = 4.0;

/// What a test's contacts are designed for: its fastest grain and the depth of its bulk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    /// Largest expected grain speed, m/s.
    pub v_max: f64,
    /// Depth of the bulk, in layers of grains.
    pub layers: f64,
}

impl Design {
    /// A user's scene, as [`SimSettings::for_particles`] designs it: a bulk
    /// [`DESIGN_LAYERS`] deep, grains up to [`settings::DEFAULT_V_MAX`].
    pub const SCENE: Design = Design {
        v_max: settings::DEFAULT_V_MAX,
        layers: DESIGN_LAYERS,
    };
}

impl EngineSpec {
    /// The settings a test designed for `test` runs at, grains of smallest radius `r_min`: the
    /// test's own design in the derived profile, the scene's ([`Design::SCENE`]) in any other.
    pub fn settings(&self, r_min: f64, test: Design) -> SimSettings {
        let design = if self.profile == Profile::Derived {
            test
        } else {
            Design::SCENE
        };
        let derived = SimSettings::for_scene(r_min, r_min, design.v_max, design.layers);
        let f = self.fixed();
        if f == EngineSpec::default() {
            return derived;
        }
        let dt = f.dt.unwrap_or(derived.dt);
        let design_omega = TAU * derived.contact_hz as f64;
        let (substeps, omega) = match (f.substeps, f.contact_hz) {
            (Some(n), Some(hz)) => (n, TAU * hz),
            (Some(n), None) => (n, design_omega.min(FIXED_COUNT_OMEGA_DT * n as f64 / dt)),
            // demcal's rule: enough substeps that omega dt_sub <= 2.
            (None, hz) => {
                let omega = hz.map_or(design_omega, |hz| TAU * hz);
                (((omega * dt / 2.0).ceil() as usize).max(4), omega)
            }
        };
        let mut s = SimSettings::with_dt(r_min, design.v_max.max(0.1), dt, substeps, omega / TAU);
        s.pgs_iterations = f.pgs_iterations.unwrap_or(PGS_ITERATIONS);
        if let Some(z) = f.contact_damping {
            s.contact_damping = z as f32;
        }
        s.static_contact_hz = f.static_contact_hz.map_or(s.contact_hz, |hz| hz as f32);
        if let Some(l) = f.length_unit {
            s.length_unit = l as f32;
        }
        if self.profile == Profile::RapierDefault {
            // Every length rapier scales by `length_unit`, as its defaults scale it.
            let p = IntegrationParameters::default();
            let l = s.length_unit;
            s.allowed_linear_error = p.normalized_allowed_linear_error * l;
            s.max_corrective_velocity = p.normalized_max_corrective_velocity * l;
            s.max_velocity = p.normalized_max_linear_velocity * l;
            s.contact_recycle_distance = p.normalized_contact_recycle_distance * l;
            s.prediction_distance = p.normalized_prediction_distance * l;
            s.sleep_speed =
                rapier3d::dynamics::RigidBodyActivation::default_normalized_linear_threshold() * l;
        }
        if let Some(p) = f.prediction_distance {
            s.prediction_distance = p as f32;
        }
        if let Some(g) = f.gravity {
            s.gravity = g as f32;
        }
        s
    }

    /// The settings of a user's scene of grains of smallest radius `r_min`: in every profile
    /// but `derived`, exactly the settings the calibration ran every test at.
    pub fn scene_settings(&self, r_min: f64) -> SimSettings {
        self.settings(r_min, Design::SCENE)
    }
}

/// The engine of a spec, resolved.
impl MaterialSpec {
    /// The engine the material is calibrated for (the derived profile when the spec has none).
    pub fn engine(&self) -> EngineSpec {
        self.engine.clone().unwrap_or_default()
    }

    /// The rapier settings a test designed for `test` runs at ([`EngineSpec::settings`]).
    pub fn sim_settings(&self, test: Design) -> SimSettings {
        self.engine().settings(self.particle.radius_range().0, test)
    }

    /// The rapier settings for a user's scene of this material: in every `[engine]` profile but
    /// `derived`, exactly those every calibration test ran at ([`EngineSpec::scene_settings`]).
    pub fn scene_settings(&self) -> SimSettings {
        self.sim_settings(Design::SCENE)
    }

    /// rapier's integration parameters for a user's scene of this material: the settings of
    /// [`MaterialSpec::scene_settings`], applied to rapier's defaults. Grains also need
    /// [`SimSettings::grain_body`] (their sleep threshold) and the gravity,
    /// `scene_settings().gravity` along -z.
    pub fn integration_parameters(&self) -> IntegrationParameters {
        self.scene_settings().integration_parameters()
    }
}

/// Whether grains hold at a test's settings, with the figures `demcal check` prints.
#[derive(Debug)]
pub struct Assessment {
    /// A grain's travel per step at the test's fastest speed, in smallest radii.
    pub travel_radii: f64,
    /// The prediction distance, in smallest radii.
    pub prediction_radii: f64,
    /// Expected overlap under the test's depth, as a fraction of the smallest radius
    /// (`3 n g / omega^2`, the rule the derived contacts are designed by).
    pub overlap_fraction: f64,
    /// Contact angular frequency times the substep (the guard refuses more than 8).
    pub omega_dt_substep: f64,
    /// What cannot hold, each naming the key, its value and what would hold.
    pub problems: Vec<Error>,
    /// The least value of each key in `problems` that would hold, keeping the others.
    pub needs: Vec<(&'static str, f64)>,
}

impl Assessment {
    /// Whether the guard is expected to hold.
    pub fn holds(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Whether grains of smallest radius `r_min` hold at `s` in a test designed for `test`.
pub fn assess(s: &SimSettings, r_min: f64, test: Design) -> Assessment {
    let g = s.gravity as f64;
    let omega = TAU * s.contact_hz as f64;
    let travel = test.v_max * s.dt;
    let overlap = 3.0 * test.layers.max(1.0) * g / (omega * omega);
    let omega_dt_substep = s.omega_dt_substep();
    let max_omega_dt = crate::sim::GuardSettings::default().max_omega_dt_substep;
    let problem = |field: &str, value: String, allowed: String| Error::Invalid {
        field: format!("engine.{field}"),
        value,
        allowed,
    };
    let mut problems = Vec::new();
    let mut needs = Vec::new();
    let prediction = s.prediction_distance as f64;
    if travel > prediction {
        needs.push(("prediction_distance", 1.1 * travel));
        problems.push(problem(
            "prediction_distance",
            format!("{prediction:.4} m"),
            format!(
                "a grain travels {travel:.4} m a step at {:.2} m/s, {:.1} radii, and meets its \
                 neighbour with no contact ahead: at least {:.4} m, or dt at most {:.2e} s",
                test.v_max,
                travel / r_min,
                1.1 * travel,
                prediction / (1.1 * test.v_max)
            ),
        ));
    }
    if travel > MAX_TRAVEL_RADII * r_min * (1.0 + 1e-9) {
        let dt = MAX_TRAVEL_RADII * r_min / test.v_max;
        needs.push(("dt", dt));
        problems.push(problem(
            "dt",
            format!("{:.3e} s", s.dt),
            format!(
                "a grain travels {:.1} smallest radii a step at {:.2} m/s, and pours halted \
                 beyond {MAX_TRAVEL_RADII}: at most {dt:.3e} s (1/{:.0} s)",
                travel / r_min,
                test.v_max,
                (1.0 / dt).ceil()
            ),
        ));
    }
    if overlap > HOLD_OVERLAP_FRACTION * r_min {
        let omega_needed =
            (3.0 * test.layers.max(1.0) * g / (HOLD_OVERLAP_FRACTION * r_min)).sqrt();
        let substeps = (omega_needed * s.dt / FIXED_COUNT_OMEGA_DT).ceil().max(1.0);
        let r_needed = 3.0 * test.layers.max(1.0) * g / (omega * omega * HOLD_OVERLAP_FRACTION);
        needs.push(("contact_hz", omega_needed / TAU));
        if substeps > s.substeps as f64 {
            needs.push(("substeps", substeps));
        }
        problems.push(problem(
            "contact_hz",
            format!("{:.1} Hz", s.contact_hz),
            format!(
                "grains sink about {:.0} % of the smallest radius under {:.0} layers (the guard \
                 stops at 50 %): at least {:.0} Hz with substeps at least {substeps} to keep it \
                 stable, or a smallest radius of at least {r_needed:.4} m",
                100.0 * overlap / r_min,
                test.layers,
                omega_needed / TAU
            ),
        ));
    }
    if omega_dt_substep > max_omega_dt {
        needs.push(("substeps", (omega * s.dt / max_omega_dt).ceil()));
        problems.push(problem(
            "substeps",
            s.substeps.to_string(),
            format!(
                "the contacts resolve over {omega_dt_substep:.1} rad a substep and the guard \
                 refuses more than {max_omega_dt}: at least {} substeps, or a softer contact",
                (omega * s.dt / max_omega_dt).ceil()
            ),
        ));
    }
    Assessment {
        travel_radii: travel / r_min,
        prediction_radii: prediction / r_min,
        overlap_fraction: overlap / r_min,
        omega_dt_substep,
        problems,
        needs,
    }
}

/// The least change of `[engine]` that holds every assessment: each key any of them needs, at
/// the largest value needed (e.g. `contact_hz = 76, prediction_distance = 0.0327`).
pub fn least_change<'a>(assessments: impl IntoIterator<Item = &'a Assessment>) -> String {
    let mut keys: Vec<(&str, f64)> = Vec::new();
    for (k, v) in assessments
        .into_iter()
        .flat_map(|a| a.needs.iter().copied())
    {
        match keys.iter_mut().find(|(key, _)| *key == k) {
            // The shortest step any test needs; the largest of every other key.
            Some(entry) if k == "dt" => entry.1 = entry.1.min(v),
            Some(entry) => entry.1 = entry.1.max(v),
            None => keys.push((k, v)),
        }
    }
    keys.iter()
        .map(|(k, v)| match *k {
            "prediction_distance" => format!("{k} = {:.4}", (v * 1e4).ceil() / 1e4),
            // A whole number of steps a second, rounded down to the microsecond.
            "dt" => format!("{k} = {}", (1e6 / (1.0 / v).ceil()).floor() / 1e6),
            _ => format!("{k} = {}", v.ceil()),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: f64 = 0.0025;

    #[test]
    fn the_derived_profile_without_keys_is_each_tests_own_design() {
        let test = Design {
            v_max: 1.3,
            layers: 12.0,
        };
        let own = SimSettings::for_scene(R, R, test.v_max, test.layers);
        assert_eq!(EngineSpec::default().settings(R, test), own);
    }

    #[test]
    fn rapier_default_is_integration_parameters_default() {
        let s = EngineSpec::of(Profile::RapierDefault).scene_settings(R);
        let p = s.integration_parameters();
        let d = IntegrationParameters::default();
        assert_eq!(p.dt, d.dt);
        assert_eq!(p.num_solver_iterations, d.num_solver_iterations);
        assert_eq!(p.num_internal_pgs_iterations, d.num_internal_pgs_iterations);
        assert_eq!(p.contact_softness, d.contact_softness);
        assert_eq!(p.static_contact_softness, d.static_contact_softness);
        assert_eq!(p.length_unit, d.length_unit);
        for (a, b) in [
            (
                p.normalized_prediction_distance,
                d.normalized_prediction_distance,
            ),
            (
                p.normalized_allowed_linear_error,
                d.normalized_allowed_linear_error,
            ),
            (
                p.normalized_max_corrective_velocity,
                d.normalized_max_corrective_velocity,
            ),
            (
                p.normalized_max_linear_velocity,
                d.normalized_max_linear_velocity,
            ),
            (
                p.normalized_contact_recycle_distance,
                d.normalized_contact_recycle_distance,
            ),
        ] {
            assert!((a - b).abs() <= 1e-6 * b.abs(), "{a} against {b}");
        }
    }

    #[test]
    fn the_game_profile_keeps_the_games_counts_and_stable_contacts() {
        let s = EngineSpec::of(Profile::Game).scene_settings(R);
        assert_eq!((s.dt, s.substeps, s.pgs_iterations), (GAME_DT, 4, 1));
        assert!(
            (s.omega_dt_substep() - FIXED_COUNT_OMEGA_DT).abs() < 1e-3,
            "{}",
            s.omega_dt_substep()
        );
        // The prediction covers a step's travel at the scene's expected speed.
        assert!(s.prediction_distance as f64 >= settings::DEFAULT_V_MAX * GAME_DT);
        // A substep count of its own stiffens the contacts, up to the design's.
        let eight = EngineSpec {
            substeps: Some(8),
            ..EngineSpec::of(Profile::Game)
        }
        .scene_settings(R);
        assert!((eight.contact_hz / s.contact_hz - 2.0).abs() < 1e-3);
        // The robot's step leaves room for the full design.
        let robot = EngineSpec::of(Profile::Robot).scene_settings(R);
        let design = SimSettings::for_particles(R, R, settings::DEFAULT_V_MAX);
        assert_eq!(robot.contact_hz, design.contact_hz);
        assert_eq!(robot.dt, ROBOT_DT);
    }

    #[test]
    fn every_key_replaces_the_profiles() {
        let e = EngineSpec::parse(
            "game,dt=0.01,substeps=6,pgs_iterations=2,contact_hz=80,contact_damping=5,\
             static_contact_hz=90,prediction_distance=0.03,length_unit=0.5,gravity=3.7",
        )
        .expect("parses");
        let s = e.scene_settings(R);
        assert_eq!((s.dt, s.substeps, s.pgs_iterations), (0.01, 6, 2));
        assert_eq!(
            (s.contact_hz, s.contact_damping, s.static_contact_hz),
            (80.0, 5.0, 90.0)
        );
        assert_eq!(
            (s.prediction_distance, s.length_unit, s.gravity),
            (0.03, 0.5, 3.7)
        );
    }

    #[test]
    fn a_derived_step_of_its_own_gets_the_substeps_its_contacts_need() {
        let test = Design {
            v_max: 1.5,
            layers: 30.0,
        };
        let e = EngineSpec {
            dt: Some(1.0 / 120.0),
            ..EngineSpec::default()
        };
        let s = e.settings(R, test);
        assert_eq!(s.dt, 1.0 / 120.0);
        assert!(s.omega_dt_substep() <= 2.0);
        assert!(s.prediction_distance as f64 >= test.v_max * s.dt);
    }

    #[test]
    fn out_of_range_keys_name_the_field() {
        for (text, field) in [
            ("dt=0", "engine.dt"),
            ("dt=1", "engine.dt"),
            ("substeps=0", "engine.substeps"),
            ("pgs_iterations=1001", "engine.pgs_iterations"),
            ("contact_hz=-3", "engine.contact_hz"),
            ("contact_damping=1e9", "engine.contact_damping"),
            ("static_contact_hz=0", "engine.static_contact_hz"),
            ("prediction_distance=2", "engine.prediction_distance"),
            ("length_unit=1e-9", "engine.length_unit"),
            ("gravity=0", "engine.gravity"),
        ] {
            let e = EngineSpec::parse(text).expect_err(text).to_string();
            assert!(e.contains(field), "{text}: {e}");
        }
        for bad in ["warp", "game,fast", "dt=fast", "fps=60"] {
            let e = EngineSpec::parse(bad).expect_err(bad).to_string();
            assert!(e.contains("--engine"), "{bad}: {e}");
        }
    }

    #[test]
    fn rapier_defaults_cannot_hold_millimetre_grains_and_check_says_what_would() {
        let s = EngineSpec::of(Profile::RapierDefault).scene_settings(R);
        let a = assess(&s, R, Design::SCENE);
        let fields: Vec<String> = a
            .problems
            .iter()
            .map(|e| match e {
                Error::Invalid { field, .. } => field.clone(),
                _ => String::new(),
            })
            .collect();
        assert!(
            fields.contains(&"engine.prediction_distance".to_string()),
            "{fields:?}"
        );
        assert!(
            fields.contains(&"engine.contact_hz".to_string()),
            "{fields:?}"
        );
        // The derived design holds by construction.
        let own = SimSettings::for_particles(R, R, settings::DEFAULT_V_MAX);
        assert!(assess(&own, R, Design::SCENE).holds());
        // The game profile's 1/60 s carries 5 mm grains 6.7 radii a step at 2 m/s: too far;
        // two steps a frame hold.
        let game = EngineSpec::of(Profile::Game);
        let a = assess(&game.scene_settings(0.005), 0.005, Design::SCENE);
        assert_eq!(least_change(&[a]), "dt = 0.01");
        let twice = EngineSpec {
            dt: Some(1.0 / 120.0),
            ..game
        };
        let a = assess(&twice.scene_settings(0.005), 0.005, Design::SCENE);
        assert!(a.holds(), "{:?}", a.problems);
    }
}
