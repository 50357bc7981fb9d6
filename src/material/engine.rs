//! `[engine]`: the rapier settings a material is calibrated for, as the spec gives them (the
//! profile and the keys), checked key by key. [`crate::sim::engine`] resolves them into the
//! settings every test and the user's scene run at, and says whether grains hold there.
use crate::error::{Error, Result};
use rapier3d::prelude::IntegrationParameters;
use serde::{Deserialize, Serialize};

/// Allowed `engine.dt`, s: a microsecond to a tenth of a second (a 10 Hz game loop).
pub const DT_RANGE: (f64, f64) = (1e-6, 0.1);
/// Most `engine.substeps` or `engine.pgs_iterations`.
pub const MAX_COUNT: usize = 1000;
/// Allowed contact natural frequencies, Hz.
pub const CONTACT_HZ_RANGE: (f64, f64) = (0.1, 1e5);
/// Allowed contact damping ratios (rapier's default is 10).
pub const DAMPING_RANGE: (f64, f64) = (0.0, 1000.0);
/// Allowed prediction distances, m.
pub const PREDICTION_RANGE: (f64, f64) = (1e-6, 1.0);
/// Allowed `length_unit`, m.
pub const LENGTH_UNIT_RANGE: (f64, f64) = (1e-4, 100.0);
/// Allowed gravity, m/s^2 (the Moon's 1.6 to several g).
pub const GRAVITY_RANGE: (f64, f64) = (0.1, 100.0);

/// The game profile's step, s: a game's fixed update.
pub const GAME_DT: f64 = 1.0 / 60.0;
/// The robot profile's step, s: a controller loop of 1 kHz.
pub const ROBOT_DT: f64 = 1.0 / 1000.0;

/// A named starting point for `[engine]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// demcal's own rules: each test derives its step, substeps and contacts from the grain
    /// size, its depth and its fastest grain.
    #[default]
    Derived,
    /// What `IntegrationParameters::default()` gives a game: 1/60 s, 4 substeps, 1 PGS
    /// iteration, 30 Hz contacts (60 Hz on fixed bodies), `length_unit` 1 m. Millimetre
    /// grains do not hold at it: `demcal check` says what would.
    RapierDefault,
    /// A game's step with rapier's default solver counts (1/60 s, 4 substeps, 1 PGS
    /// iteration), and demcal's contact design within them: contacts as stiff as the fixed
    /// substeps keep stable ([`crate::sim::engine::FIXED_COUNT_OMEGA_DT`]), the prediction
    /// covering a step's travel, tolerances scaled to the grain. Grains smaller than about
    /// 8 mm in radius travel more than [`crate::sim::engine::MAX_TRAVEL_RADII`] a step at
    /// 1/60 s: `demcal check` names the step that holds them.
    Game,
    /// A robot simulation's step (1/1000 s) with rapier's default solver counts, and demcal's
    /// contact design within them.
    Robot,
}

impl Profile {
    /// The name used in the spec and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Derived => "derived",
            Profile::RapierDefault => "rapier-default",
            Profile::Game => "game",
            Profile::Robot => "robot",
        }
    }

    /// Every profile, in the order `--help` lists them.
    pub const ALL: [Profile; 4] = [
        Profile::Derived,
        Profile::RapierDefault,
        Profile::Game,
        Profile::Robot,
    ];

    /// The profile named `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// `[engine]`: the rapier settings the material is calibrated for. Every key is optional; a key
/// given replaces the profile's.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineSpec {
    /// Where the keys left out come from.
    #[serde(default)]
    pub profile: Profile,
    /// Time step, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// Solver substeps per step (rapier's `num_solver_iterations`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<usize>,
    /// rapier's internal PGS iterations per substep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pgs_iterations: Option<usize>,
    /// Contact natural frequency, Hz (rapier's `contact_softness.natural_frequency`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_hz: Option<f64>,
    /// Contact damping ratio (rapier's `contact_softness.damping_ratio`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_damping: Option<f64>,
    /// Natural frequency of contacts with fixed bodies, Hz (rapier's
    /// `static_contact_softness`); left out: `contact_hz`, or rapier's 60 Hz in `rapier-default`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_contact_hz: Option<f64>,
    /// Speculative-contact prediction distance, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction_distance: Option<f64>,
    /// rapier's `length_unit`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_unit: Option<f64>,
    /// Gravity, m/s^2, acting along -z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<f64>,
}

impl EngineSpec {
    /// The profile with no key of its own.
    pub fn of(profile: Profile) -> Self {
        Self {
            profile,
            ..Self::default()
        }
    }

    /// The profile `name` or `dt=...,substeps=...` keys over the derived profile, as
    /// `demcal transfer --engine` takes them: `game`, `robot,dt=0.002`, `dt=0.004`.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = |allowed: &str| Error::Invalid {
            field: "--engine".into(),
            value: text.into(),
            allowed: allowed.into(),
        };
        let mut e = Self::default();
        for (i, part) in text.split(',').map(str::trim).enumerate() {
            match part.split_once('=') {
                None if i == 0 => {
                    e.profile = Profile::from_name(part).ok_or_else(|| {
                        bad(&format!(
                            "a profile ({}) or KEY=VALUE pairs",
                            profile_names()
                        ))
                    })?
                }
                None => return Err(bad("KEY=VALUE after the profile, comma-separated")),
                Some((k, v)) => {
                    let n = |v: &str| -> Result<f64> {
                        v.trim()
                            .parse()
                            .map_err(|_| bad(&format!("a number for {k}")))
                    };
                    let c = |v: &str| -> Result<usize> {
                        v.trim()
                            .parse()
                            .map_err(|_| bad(&format!("a whole number for {k}")))
                    };
                    match k.trim() {
                        "dt" => e.dt = Some(n(v)?),
                        "substeps" => e.substeps = Some(c(v)?),
                        "pgs_iterations" => e.pgs_iterations = Some(c(v)?),
                        "contact_hz" => e.contact_hz = Some(n(v)?),
                        "contact_damping" => e.contact_damping = Some(n(v)?),
                        "static_contact_hz" => e.static_contact_hz = Some(n(v)?),
                        "prediction_distance" => e.prediction_distance = Some(n(v)?),
                        "length_unit" => e.length_unit = Some(n(v)?),
                        "gravity" => e.gravity = Some(n(v)?),
                        _ => return Err(bad(&format!("keys of [engine]: {}", KEYS.join(", ")))),
                    }
                }
            }
        }
        e.validate().map_err(|err| match err {
            Error::Invalid {
                field,
                value,
                allowed,
            } => Error::Invalid {
                field: format!("--engine {text}: {field}"),
                value,
                allowed,
            },
            other => other,
        })?;
        Ok(e)
    }

    /// A short label: the profile and the keys given, e.g. `game, substeps 8`.
    pub fn label(&self) -> String {
        let mut parts = vec![self.profile.name().to_string()];
        parts.extend(self.given().into_iter().map(|(k, v)| format!("{k} {v}")));
        parts.join(", ")
    }

    /// The keys the spec gives, with their values as written.
    pub fn given(&self) -> Vec<(&'static str, String)> {
        let mut g = Vec::new();
        let mut f = |k, v: Option<f64>| {
            if let Some(v) = v {
                g.push((k, format!("{v}")));
            }
        };
        f("dt", self.dt);
        f("substeps", self.substeps.map(|n| n as f64));
        f("pgs_iterations", self.pgs_iterations.map(|n| n as f64));
        f("contact_hz", self.contact_hz);
        f("contact_damping", self.contact_damping);
        f("static_contact_hz", self.static_contact_hz);
        f("prediction_distance", self.prediction_distance);
        f("length_unit", self.length_unit);
        f("gravity", self.gravity);
        g
    }

    /// Checks every key against its range; errors name `engine.KEY`.
    pub fn validate(&self) -> Result<()> {
        let real = |k: &str, v: Option<f64>, (lo, hi): (f64, f64), unit: &str| match v {
            Some(v) if !(v.is_finite() && (lo..=hi).contains(&v)) => Err(Error::Invalid {
                field: format!("engine.{k}"),
                value: format!("{v}"),
                allowed: format!("from {lo} to {hi}{unit}"),
            }),
            _ => Ok(()),
        };
        let count = |k: &str, v: Option<usize>| match v {
            Some(n) if !(1..=MAX_COUNT).contains(&n) => Err(Error::Invalid {
                field: format!("engine.{k}"),
                value: n.to_string(),
                allowed: format!("a whole number from 1 to {MAX_COUNT}"),
            }),
            _ => Ok(()),
        };
        real("dt", self.dt, DT_RANGE, " s")?;
        count("substeps", self.substeps)?;
        count("pgs_iterations", self.pgs_iterations)?;
        real("contact_hz", self.contact_hz, CONTACT_HZ_RANGE, " Hz")?;
        real("contact_damping", self.contact_damping, DAMPING_RANGE, "")?;
        real(
            "static_contact_hz",
            self.static_contact_hz,
            CONTACT_HZ_RANGE,
            " Hz",
        )?;
        real(
            "prediction_distance",
            self.prediction_distance,
            PREDICTION_RANGE,
            " m",
        )?;
        real("length_unit", self.length_unit, LENGTH_UNIT_RANGE, " m")?;
        real("gravity", self.gravity, GRAVITY_RANGE, " m/s^2")
    }

    /// The keys the profile fixes, overlaid by the spec's own (the rest follow demcal's rules:
    /// [`crate::sim::engine`]).
    pub fn fixed(&self) -> EngineSpec {
        let counts = |dt| EngineSpec {
            dt: Some(dt),
            substeps: Some(4),
            pgs_iterations: Some(1),
            ..EngineSpec::default()
        };
        let base = match self.profile {
            Profile::Derived => EngineSpec::default(),
            Profile::Game => counts(GAME_DT),
            Profile::Robot => counts(ROBOT_DT),
            Profile::RapierDefault => {
                let p = IntegrationParameters::default();
                EngineSpec {
                    dt: Some(p.dt as f64),
                    substeps: Some(p.num_solver_iterations),
                    pgs_iterations: Some(p.num_internal_pgs_iterations),
                    contact_hz: Some(p.contact_softness.natural_frequency as f64),
                    contact_damping: Some(p.contact_softness.damping_ratio as f64),
                    static_contact_hz: Some(p.static_contact_softness.natural_frequency as f64),
                    length_unit: Some(p.length_unit as f64),
                    ..EngineSpec::default()
                }
            }
        };
        EngineSpec {
            profile: self.profile,
            dt: self.dt.or(base.dt),
            substeps: self.substeps.or(base.substeps),
            pgs_iterations: self.pgs_iterations.or(base.pgs_iterations),
            contact_hz: self.contact_hz.or(base.contact_hz),
            contact_damping: self.contact_damping.or(base.contact_damping),
            static_contact_hz: self.static_contact_hz.or(base.static_contact_hz),
            prediction_distance: self.prediction_distance.or(base.prediction_distance),
            length_unit: self.length_unit.or(base.length_unit),
            gravity: self.gravity.or(base.gravity),
        }
    }
}

/// The keys of `[engine]` besides `profile`.
pub const KEYS: [&str; 9] = [
    "dt",
    "substeps",
    "pgs_iterations",
    "contact_hz",
    "contact_damping",
    "static_contact_hz",
    "prediction_distance",
    "length_unit",
    "gravity",
];

/// The profiles' names, comma-separated.
pub fn profile_names() -> String {
    Profile::ALL.map(Profile::name).join(", ")
}
