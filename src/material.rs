//! The material spec: what a user knows about a granular material, read from TOML.
//!
//! A spec has three parts: the particle (size, density, stiffness, restitution, friction), the
//! surfaces the material touches in the user's scene (particle-surface friction), and the measured
//! bulk properties that calibration aims at (`[targets]`). See `fixtures/materials/` for examples.
//!
//! Loading is strict: unknown keys and wrong types are parse errors that name the key and the
//! line, and every value is range-checked by [`MaterialSpec::validate`]. Command-line overrides
//! (`--set particle.friction=0.4`) are applied to the TOML tree before deserialising, so they are
//! checked exactly like the file.
//!
//! All quantities are SI (m, kg, s, Pa); angles in `[targets]` are in degrees, as measured.
use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub mod engine;

pub use engine::EngineSpec;

/// Radii the calibration tests are verified for, m (`demcal run volume` on the shipped beads,
/// quick preset: solid fraction 0.547-0.560 from 0.5 to 25 mm). Below, at 0.25 mm, the pour
/// ends on the overlap guard and at 0.1 mm and less grains tunnel out of the box while it
/// fills; above, at 50 mm, the scraper pushes grains 150 % of a radius into each other (the
/// simulation core itself is stable from 0.5 to 50 mm: docs/physics.md, "Stable envelope").
pub const RADIUS_RANGE: (f64, f64) = (5e-4, 0.025);

/// Largest allowed ratio `radius_max / radius_min` of a size distribution.
pub const MAX_RADIUS_RATIO: f64 = 10.0;

/// Grain (solid) densities a spec may give, kg/m^3: from expanded polystyrene beads (about
/// 20) to past osmium (22 590). Outside it a grain's mass or inertia leaves what rapier's f32
/// holds with the radii of [`RADIUS_RANGE`], and the volume stage could not scale it back.
pub const DENSITY_RANGE: (f64, f64) = (10.0, 30_000.0);

/// Target bulk densities, kg/m^3: below the grain densities' upper end ([`DENSITY_RANGE`]).
pub const BULK_DENSITY_RANGE: (f64, f64) = (1.0, 25_000.0);

/// Young's moduli a spec may give, Pa: from a soft gel (1 kPa) to past diamond (1.2e12 Pa).
/// Outside it the critical time steps underflow or overflow.
pub const YOUNGS_MODULUS_RANGE: (f64, f64) = (1e3, 2e12);

/// Largest sliding or rolling friction coefficient (particle or surface): measured values
/// are below about 1.5 (the calibration searches 0.02-1.5); 10 is a guard against a typo.
pub const MAX_FRICTION: f64 = 10.0;

/// Longest `[rig.repose]` length (radii, heights, gaps), m: a lab rig, not a silo.
pub const MAX_RIG_LENGTH: f64 = 5.0;

/// Fastest `[rig.repose]` pour or lift speed, m/s (a grain dropped 100 m lands at 44 m/s).
pub const MAX_RIG_SPEED: f64 = 50.0;

/// Most grains a `[rig.repose]` pour may insert per second.
pub const MAX_POUR_RATE: f64 = 1e6;

/// Narrowest `[rig.slide]` chute, in largest-particle diameters: a bed 4 grains wide arches
/// between the walls (a run warns below 8 mean diameters, the sizing rule).
pub const MIN_CHUTE_WIDTH_D: f64 = 4.0;
/// Shortest `[rig.slide]` gated length (the bed's length behind the gate), in largest-particle
/// diameters.
pub const MIN_GATED_LENGTH_D: f64 = 4.0;
/// Shallowest `[rig.slide]` bed, in largest-particle diameters: one grain deep.
pub const MIN_BED_DEPTH_D: f64 = 1.0;
/// How much longer than the gated length a `[rig.slide]` chute must be, in largest-particle
/// diameters: room for the bed to spread once the gate lifts.
pub const MIN_CHUTE_RUNOUT_D: f64 = 2.0;

/// Longest material name, characters.
pub const MAX_NAME_CHARS: usize = 200;

/// Most `[surfaces]` a spec may define (each target is a calibration stage).
pub const MAX_SURFACES: usize = 64;

/// A granular material: particle properties, contact surfaces and measured bulk targets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Human-readable name, e.g. "glass beads 5 mm".
    pub name: String,
    /// Properties of a single grain and of grain-grain contacts.
    pub particle: ParticleSpec,
    /// Every surface the material touches in the user's scene, by name (`[a-z0-9_-]+`).
    #[serde(default)]
    pub surfaces: BTreeMap<String, SurfaceSpec>,
    /// Measured bulk properties used by calibration; every field optional.
    #[serde(default)]
    pub targets: Targets,
    /// The user's lab rigs (`[rig.repose]`, `[rig.slide]`); absent: each preset picks its own
    /// geometry.
    #[serde(default, skip_serializing_if = "RigSpec::is_empty")]
    pub rig: RigSpec,
    /// The rapier settings the material is calibrated for (`[engine]`); absent: demcal's
    /// derived settings, each test its own ([`crate::sim::engine`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<EngineSpec>,
}

/// The lab rigs a spec may describe, one table per test (`[rig.repose]`, `[rig.slide]`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSpec {
    /// The internal friction test's rig: how the heap is poured and on what.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repose: Option<ReposeRigSpec>,
    /// The surface friction test's chute. Absent (or a table with no key), the preset's
    /// chute, and the spec serialises exactly as one without the table: stores keyed by the
    /// spec (`calibrate::store::material_fingerprint`) stay valid.
    #[serde(default, skip_serializing_if = "SlideRigSpec::is_unset")]
    pub slide: Option<SlideRigSpec>,
}

/// The user's surface friction chute, SI units; a key left out is the preset's
/// (`procedures::slide::chute_size`, in diameters of the mean grain).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlideRigSpec {
    /// Length of the chute's floor, from its closed end to the open end it tips about, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Width between the side walls, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Distance from the closed end to the gate, m: the length of the bed poured behind it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gated_length: Option<f64>,
    /// Depth of the bed poured behind the gate (its grains' mass at a solid fraction of 0.6), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<f64>,
}

/// Which reading of a fixed-base heap is the measured angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReposeReading {
    /// A line fitted over the flank (20-80 % of the height) in each of 8 sectors, averaged.
    #[default]
    Flank,
    /// ISO 4324's reading: `atan((height - rim_height) / base_radius)`, from the top of the
    /// heap standing on the full disc.
    Height,
}

impl ReposeReading {
    /// The name used in the spec and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ReposeReading::Flank => "flank",
            ReposeReading::Height => "height",
        }
    }
}

/// How the angle-of-repose heap is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReposeMethod {
    /// The paper's: a funnel whose outlet starts at the plate and rises as the heap grows.
    #[default]
    LiftedFunnel,
    /// ISO 4324-style: grains poured from a fixed region onto a rimmed disc until the heap
    /// overflows the rim.
    FixedBase,
    /// EDEM's kit and many labs: a cylinder standing on the base is filled, then lifted.
    LiftedCylinder,
}

impl ReposeMethod {
    /// The name used in the spec and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ReposeMethod::LiftedFunnel => "lifted_funnel",
            ReposeMethod::FixedBase => "fixed_base",
            ReposeMethod::LiftedCylinder => "lifted_cylinder",
        }
    }

    /// The `[rig.repose]` keys this method reads (besides `method`).
    pub fn keys(self) -> &'static [&'static str] {
        match self {
            ReposeMethod::LiftedFunnel => &["base_radius", "rim_height", "pour_radius"],
            ReposeMethod::FixedBase => &[
                "base_radius",
                "rim_height",
                "pour_radius",
                "pour_height",
                "pour_rate",
                "pour_count",
                "pour_speed",
                "pour_gap",
                "reading",
            ],
            ReposeMethod::LiftedCylinder => &[
                "base_radius",
                "rim_height",
                "pour_radius",
                "pour_height",
                "pour_rate",
                "pour_count",
                "pour_speed",
                "lift_speed",
                "cylinder_height",
            ],
        }
    }
}

/// The user's angle-of-repose rig, SI units; a key left out is chosen by the preset from the
/// particle size (the sizing rules). Which keys a method reads: [`ReposeMethod::keys`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReposeRigSpec {
    /// How the heap is made; default [`ReposeMethod::LiftedFunnel`].
    #[serde(default)]
    pub method: ReposeMethod,
    /// Radius of the disc the heap stands on, m (fixed_base: the heap's base).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_radius: Option<f64>,
    /// Height of the lip around the disc that holds the bottom layer, m (0 = none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rim_height: Option<f64>,
    /// Radius of the pour region (fixed_base), the funnel outlet or the cylinder, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_radius: Option<f64>,
    /// Height of the pour region's centre above the base, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_height: Option<f64>,
    /// Grains poured per second (fixed_base default: the heap's surface rises one diameter a
    /// second over the disc, `procedures::repose::heap_pour_rate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_rate: Option<f64>,
    /// Grains poured in all (fixed_base; the cylinder's fill).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_count: Option<u64>,
    /// Downward speed of a grain when it is inserted, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_speed: Option<f64>,
    /// fixed_base: the pour region's bottom rides this far above the heap's apex (a funnel
    /// raised with the heap), never above `pour_height`, m. Unset: fixed at `pour_height`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pour_gap: Option<f64>,
    /// fixed_base: which reading is the angle, `"flank"` (default) or `"height"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reading: Option<ReposeReading>,
    /// Speed the cylinder is lifted at, m/s (lifted_cylinder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_speed: Option<f64>,
    /// Height of the cylinder's wall, m (lifted_cylinder; above `pour_height`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_height: Option<f64>,
}

/// Fewest grains a `[rig.repose]` pour may ask for: below it no heap has a flank to fit.
pub const MIN_POUR_COUNT: u64 = 100;
/// Most grains a `[rig.repose]` pour may ask for (a guard against a typo, not a physics limit).
pub const MAX_POUR_COUNT: u64 = 2_000_000;
/// Smallest pour, outlet or cylinder radius, in largest-particle diameters: an opening 4
/// diameters wide jams. The sizing rule asks for 8 (a radius of 4); a run warns below that.
pub const MIN_POUR_RADIUS_D: f64 = 2.0;
/// Smallest base radius, in largest-particle diameters (a heap 8 diameters high at 40 deg needs
/// about 10; fewer gives no angle).
pub const MIN_BASE_RADIUS_D: f64 = 10.0;

/// Properties of one grain and of grain-grain contacts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleSpec {
    /// Radius of a monodisperse material (m); exclusive with `radius_min`/`radius_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Smallest radius of a size distribution, uniform in radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_min: Option<f64>,
    /// Largest radius of a size distribution, uniform in radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_max: Option<f64>,
    /// Grain (solid) density (kg/m^3), not the bulk density.
    pub density: f64,
    /// Young's modulus (Pa); DEM practice softens it to 5e6-5e7 Pa.
    pub youngs_modulus: f64,
    /// Poisson ratio, in [0, 0.5).
    pub poisson_ratio: f64,
    /// Coefficient of restitution of grain-grain impacts, in [0, 1].
    pub restitution: f64,
    /// Grain-grain sliding friction coefficient.
    pub friction: f64,
    /// Grain-grain rolling friction, dimensionless (lever arm `mu_r * R`).
    pub rolling_friction: f64,
    /// Rolling resistance model; defaults to [`RollingModel::Epsd`].
    #[serde(default)]
    pub rolling_model: RollingModel,
}

/// Rolling resistance model (Ai, Chen, Rotter & Ooi 2011 classification).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RollingModel {
    /// Elastic-plastic spring-dashpot (type C): a rotational spring capped at the rolling limit.
    #[default]
    Epsd,
    /// Constant directional torque (type A), clamped so it never reverses the rotation.
    Constant,
    /// The same elastic-plastic spring (type C), solved by rapier inside every substep (an
    /// implicit spring) instead of set once a step, at the same cost a step (`docs/physics.md`,
    /// "A spring solved inside the substeps").
    #[serde(rename = "epsd_substep")]
    EpsdSubstep,
}

impl RollingModel {
    /// The spec's name of the model (`particle.rolling_model`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Epsd => "epsd",
            Self::Constant => "constant",
            Self::EpsdSubstep => "epsd_substep",
        }
    }
}

/// Contact properties between the grains and one named surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceSpec {
    /// Grain-surface sliding friction coefficient.
    pub friction: f64,
    /// Grain-surface rolling friction, dimensionless.
    pub rolling_friction: f64,
    /// Grain-surface restitution; `None` uses the particle restitution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restitution: Option<f64>,
}

/// Measured bulk properties (calibration targets); angles in degrees.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Targets {
    /// Poured (loose) bulk density (kg/m^3), from the volume test.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk_density: Option<f64>,
    /// Poured angle of repose (deg), from the internal friction (cone) test.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_of_repose: Option<f64>,
    /// Angle to induce flow on each surface (deg), from the surface friction (tipping) test.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub slide_angle: BTreeMap<String, f64>,
    /// Dynamic angle of repose in a rotating drum (deg); optional extension.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamic_angle: Option<f64>,
    /// Internal friction angle from a Jenike shear cell (deg); optional extension.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub internal_friction_angle: Option<f64>,
}

impl ParticleSpec {
    /// `(min, max)` radius in m; a single radius gives `(r, r)` (NaN if no radius is given).
    pub fn radius_range(&self) -> (f64, f64) {
        match (self.radius, self.radius_min, self.radius_max) {
            (Some(r), _, _) => (r, r),
            (None, Some(a), Some(b)) => (a, b),
            (None, Some(a), None) => (a, a),
            (None, None, Some(b)) => (b, b),
            (None, None, None) => (f64::NAN, f64::NAN),
        }
    }

    /// Smallest particle radius (m); this one sets the critical time step.
    pub fn min_radius(&self) -> f64 {
        self.radius_range().0
    }

    /// Largest particle radius (m); this one sets fixture sizing rules.
    pub fn max_radius(&self) -> f64 {
        self.radius_range().1
    }

    /// Mean radius (m) of the distribution, uniform in radius: the midpoint of the range.
    pub fn mean_radius(&self) -> f64 {
        let (a, b) = self.radius_range();
        0.5 * (a + b)
    }
}

impl SurfaceSpec {
    /// This surface's restitution, or `particle` (the particle restitution) if not given.
    pub fn restitution_or(&self, particle: f64) -> f64 {
        self.restitution.unwrap_or(particle)
    }
}

impl MaterialSpec {
    /// Reads a spec file, applies `--set key=value` overrides, parses and validates it.
    pub fn from_path(path: &Path, overrides: &[String]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string(), overrides)
    }

    /// Parses spec text (`origin` names it in errors), applies overrides, and validates.
    pub fn from_toml_str(text: &str, origin: &str, overrides: &[String]) -> Result<Self> {
        let parse_err = |origin: &str, e: toml::de::Error| Error::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        };
        let mut spec: MaterialSpec = if overrides.is_empty() {
            toml::from_str(text).map_err(|e| parse_err(origin, e))?
        } else {
            let base: toml::Table = toml::from_str(text).map_err(|e| parse_err(origin, e))?;
            // Each prefix of the overrides, deserialised strictly: the error names the
            // override that broke the spec, not a line of a merged text the user never saw.
            let deserialise = |table: &toml::Table| -> std::result::Result<Self, String> {
                let merged = toml::to_string(table).map_err(|e| e.to_string())?;
                toml::from_str(&merged).map_err(|e| e.to_string())
            };
            let mut table = base.clone();
            let mut prefixes = vec![deserialise(&base).is_ok()];
            for ov in overrides {
                apply_override(&mut table, ov)?;
                prefixes.push(deserialise(&table).is_ok());
            }
            match deserialise(&table) {
                Ok(spec) => spec,
                Err(message) => {
                    // The last override after which the spec no longer deserialises.
                    let blamed = (1..prefixes.len())
                        .rev()
                        .find(|&i| prefixes[i - 1] && !prefixes[i])
                        .map(|i| &overrides[i - 1]);
                    let reason = message
                        .lines()
                        .rev()
                        .find(|l| !l.trim().is_empty())
                        .unwrap_or("does not fit the spec")
                        .trim()
                        .to_string();
                    return Err(Error::Parse {
                        origin: format!("{origin} (with --set overrides)"),
                        message: match blamed {
                            Some(ov) => format!("--set {ov}: {reason}"),
                            None => message.trim_end().to_string(),
                        },
                    });
                }
            }
        };
        // A `[rig.slide]` table with no key is the preset's chute: the same spec as none.
        if SlideRigSpec::is_unset(&spec.rig.slide) {
            spec.rig.slide = None;
        }
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every value against its allowed range; the first failure is returned.
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            return Err(invalid("name", "\"\"", "the name must not be empty"));
        }
        let chars = self.name.chars().count();
        if chars > MAX_NAME_CHARS || self.name.chars().any(char::is_control) {
            let shown: String = self.name.chars().take(40).collect();
            return Err(invalid(
                "name",
                &format!("{shown:?}{}", if chars > 40 { "..." } else { "" }),
                &format!(
                    "at most {MAX_NAME_CHARS} characters, no control characters (this one has \
                     {chars})"
                ),
            ));
        }
        self.particle.validate()?;
        if self.surfaces.len() > MAX_SURFACES {
            return Err(invalid(
                "surfaces",
                &format!("{} surfaces", self.surfaces.len()),
                &format!("at most {MAX_SURFACES} surfaces"),
            ));
        }
        for (name, s) in &self.surfaces {
            s.validate(name)?;
        }
        self.targets.validate(&self.surfaces)?;
        if let Some(r) = &self.rig.repose {
            r.validate(2.0 * self.particle.max_radius())?;
        }
        if let Some(e) = &self.engine {
            e.validate()?;
        }
        if let Some(r) = &self.rig.slide {
            r.validate(2.0 * self.particle.max_radius())?;
        }
        Ok(())
    }

    /// Serialises the spec as TOML; parsing the result gives an equal spec.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| Error::Parse {
            origin: format!("material `{}` (serialising)", self.name),
            message: e.to_string(),
        })
    }

    /// Writes the spec as TOML to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = self.to_toml_string()?;
        std::fs::write(path, text).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The named surface, or an [`Error::Invalid`] listing the surfaces this spec defines.
    pub fn surface(&self, name: &str) -> Result<&SurfaceSpec> {
        self.surfaces.get(name).ok_or_else(|| {
            invalid(
                "surfaces",
                name,
                &format!(
                    "unknown surface; this material defines {}",
                    list_names(&self.surfaces)
                ),
            )
        })
    }
}

impl ParticleSpec {
    fn validate(&self) -> Result<()> {
        let present = |o: Option<f64>| o.map_or("absent".to_string(), fmt);
        match (self.radius, self.radius_min, self.radius_max) {
            (Some(r), None, None) => radius("particle.radius", r)?,
            (None, Some(a), Some(b)) => {
                radius("particle.radius_min", a)?;
                radius("particle.radius_max", b)?;
                if a > b {
                    return Err(invalid(
                        "particle.radius_min",
                        &fmt(a),
                        &format!("radius_min must not exceed radius_max ({})", fmt(b)),
                    ));
                }
                if b / a > MAX_RADIUS_RATIO {
                    return Err(invalid(
                        "particle.radius_max",
                        &fmt(b),
                        &format!(
                            "radius_max / radius_min must be at most {MAX_RADIUS_RATIO} \
                             (radius_min = {}, ratio {:.3})",
                            fmt(a),
                            b / a
                        ),
                    ));
                }
            }
            (Some(r), _, _) => {
                return Err(invalid(
                    "particle.radius",
                    &fmt(r),
                    &format!(
                        "give either `radius` or both `radius_min` and `radius_max`, not both \
                         (radius_min = {}, radius_max = {})",
                        present(self.radius_min),
                        present(self.radius_max)
                    ),
                ))
            }
            (None, None, None) => {
                return Err(invalid(
                    "particle.radius",
                    "absent",
                    "give either `radius` (m) or both `radius_min` and `radius_max` (m)",
                ))
            }
            (None, a, b) => {
                return Err(invalid(
                    if a.is_some() {
                        "particle.radius_max"
                    } else {
                        "particle.radius_min"
                    },
                    "absent",
                    &format!(
                        "a size distribution needs both `radius_min` and `radius_max` \
                         (radius_min = {}, radius_max = {})",
                        present(a),
                        present(b)
                    ),
                ))
            }
        }
        within("particle.density", self.density, DENSITY_RANGE, "kg/m^3")?;
        within(
            "particle.youngs_modulus",
            self.youngs_modulus,
            YOUNGS_MODULUS_RANGE,
            "Pa",
        )?;
        let nu = self.poisson_ratio;
        if !(0.0..0.5).contains(&nu) {
            return Err(invalid(
                "particle.poisson_ratio",
                &fmt(nu),
                "Poisson ratio must be in [0, 0.5)",
            ));
        }
        unit_interval("particle.restitution", self.restitution)?;
        friction("particle.friction", self.friction)?;
        friction("particle.rolling_friction", self.rolling_friction)
    }
}

impl SurfaceSpec {
    fn validate(&self, name: &str) -> Result<()> {
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-')
        {
            return Err(invalid(
                "surfaces",
                &format!("{name:?}"),
                "surface names must be non-empty and use only a-z, 0-9, '_' and '-'",
            ));
        }
        friction(&format!("surfaces.{name}.friction"), self.friction)?;
        friction(
            &format!("surfaces.{name}.rolling_friction"),
            self.rolling_friction,
        )?;
        if let Some(e) = self.restitution {
            unit_interval(&format!("surfaces.{name}.restitution"), e)?;
        }
        Ok(())
    }
}

impl Targets {
    fn validate(&self, surfaces: &BTreeMap<String, SurfaceSpec>) -> Result<()> {
        if let Some(b) = self.bulk_density {
            // Calibration changes the particle density, so a bulk density above the current
            // grain density is not an error here.
            within("targets.bulk_density", b, BULK_DENSITY_RANGE, "kg/m^3")?;
        }
        if let Some(a) = self.angle_of_repose {
            angle("targets.angle_of_repose", a)?;
        }
        for (name, &a) in &self.slide_angle {
            if !surfaces.contains_key(name) {
                return Err(invalid(
                    &format!("targets.slide_angle.{name}"),
                    &fmt(a),
                    &format!(
                        "`{name}` is not a defined surface; add [surfaces.{name}] or use one of {}",
                        list_names(surfaces)
                    ),
                ));
            }
            angle(&format!("targets.slide_angle.{name}"), a)?;
        }
        if let Some(a) = self.dynamic_angle {
            angle("targets.dynamic_angle", a)?;
        }
        if let Some(a) = self.internal_friction_angle {
            angle("targets.internal_friction_angle", a)?;
        }
        Ok(())
    }
}

impl RigSpec {
    /// Whether no rig is described (then it is left out of the TOML).
    pub fn is_empty(&self) -> bool {
        self.repose.is_none() && SlideRigSpec::is_unset(&self.slide)
    }
}

impl SlideRigSpec {
    /// The values given, as `(key, value)` in metres, for messages and `demcal check`.
    pub fn given(&self) -> Vec<(&'static str, f64)> {
        [
            ("length", self.length),
            ("width", self.width),
            ("gated_length", self.gated_length),
            ("depth", self.depth),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
        .collect()
    }

    /// Whether `rig` describes nothing (absent, or a table with no key): the preset's chute.
    pub fn is_unset(rig: &Option<SlideRigSpec>) -> bool {
        rig.as_ref().is_none_or(|r| r.given().is_empty())
    }

    /// Range and sizing checks; `d` is the largest particle diameter, m. A length checked
    /// against another key the spec leaves out is checked when the run resolves the preset's
    /// (`procedures::slide::resolve_chute`).
    fn validate(&self, d: f64) -> Result<()> {
        let f = |k: &str| format!("rig.slide.{k}");
        let at_least_d = |key: &str, v: f64, n: f64, why: &str| -> Result<()> {
            positive(&f(key), v)?;
            within(&f(key), v, (0.0, MAX_RIG_LENGTH), "m")?;
            if v < n * d {
                return Err(invalid(
                    &f(key),
                    &fmt(v),
                    &format!(
                        "at least {n} particle diameters ({} m for d = {} m): {why}",
                        fmt(n * d),
                        fmt(d)
                    ),
                ));
            }
            Ok(())
        };
        if let Some(w) = self.width {
            at_least_d("width", w, MIN_CHUTE_WIDTH_D, "a narrower bed arches")?;
        }
        if let Some(g) = self.gated_length {
            at_least_d("gated_length", g, MIN_GATED_LENGTH_D, "a bed, not a row")?;
        }
        if let Some(h) = self.depth {
            at_least_d("depth", h, MIN_BED_DEPTH_D, "one grain deep")?;
        }
        if let Some(l) = self.length {
            let g = self.gated_length.unwrap_or(0.0);
            let n = if self.gated_length.is_some() {
                g / d + MIN_CHUTE_RUNOUT_D
            } else {
                MIN_GATED_LENGTH_D + MIN_CHUTE_RUNOUT_D
            };
            at_least_d(
                "length",
                l,
                n,
                &format!(
                    "the gated length ({} m) and {MIN_CHUTE_RUNOUT_D} diameters for the bed to \
                     spread into",
                    fmt(self.gated_length.unwrap_or(MIN_GATED_LENGTH_D * d))
                ),
            )?;
        }
        Ok(())
    }
}

impl ReposeRigSpec {
    /// The values given, as `(key, value)`, for messages and `demcal check`.
    pub fn given(&self) -> Vec<(&'static str, f64)> {
        [
            ("base_radius", self.base_radius),
            ("rim_height", self.rim_height),
            ("pour_radius", self.pour_radius),
            ("pour_height", self.pour_height),
            ("pour_rate", self.pour_rate),
            ("pour_count", self.pour_count.map(|n| n as f64)),
            ("pour_speed", self.pour_speed),
            ("pour_gap", self.pour_gap),
            ("lift_speed", self.lift_speed),
            ("cylinder_height", self.cylinder_height),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
        .collect()
    }

    /// Range and sizing checks; `d` is the largest particle diameter, m.
    fn validate(&self, d: f64) -> Result<()> {
        let f = |k: &str| format!("rig.repose.{k}");
        let method = self.method;
        let unused = |key: &str, value: &str| {
            let why = format!(
                "not used by method `{}`, which reads {}",
                method.name(),
                method.keys().join(", ")
            );
            invalid(&f(key), value, &why)
        };
        if let (Some(r), false) = (self.reading, method.keys().contains(&"reading")) {
            return Err(unused("reading", r.name()));
        }
        for (key, v) in self.given() {
            if !method.keys().contains(&key) {
                return Err(unused(key, &fmt(v)));
            }
        }
        let length = |key: &str, v: f64| within(&f(key), v, (0.0, MAX_RIG_LENGTH), "m");
        let at_least_d = |key: &str, v: f64, n: f64| -> Result<()> {
            positive(&f(key), v)?;
            length(key, v)?;
            if v < n * d {
                return Err(invalid(
                    &f(key),
                    &fmt(v),
                    &format!(
                        "at least {n} particle diameters ({} m for d = {} m): the sizing rule",
                        fmt(n * d),
                        fmt(d)
                    ),
                ));
            }
            Ok(())
        };
        if let Some(r) = self.base_radius {
            at_least_d("base_radius", r, MIN_BASE_RADIUS_D)?;
        }
        if let Some(r) = self.pour_radius {
            at_least_d("pour_radius", r, MIN_POUR_RADIUS_D)?;
            if let Some(b) = self.base_radius {
                if r >= b {
                    return Err(invalid(
                        &f("pour_radius"),
                        &fmt(r),
                        &format!("must be smaller than base_radius ({} m)", fmt(b)),
                    ));
                }
            }
        }
        if let Some(h) = self.rim_height {
            length("rim_height", h)?;
            if let Some(b) = self.base_radius {
                if h > 0.5 * b {
                    return Err(invalid(
                        &f("rim_height"),
                        &fmt(h),
                        &format!(
                            "at most half of base_radius ({} m): a lip, not a container",
                            fmt(0.5 * b)
                        ),
                    ));
                }
            }
        }
        if let Some(h) = self.pour_height {
            at_least_d("pour_height", h, 2.0)?;
            let rim = self.rim_height.unwrap_or(0.0);
            if h <= rim + d {
                return Err(invalid(
                    &f("pour_height"),
                    &fmt(h),
                    &format!(
                        "must be above the rim by at least a diameter (rim_height {} m)",
                        fmt(rim)
                    ),
                ));
            }
        }
        if let Some(q) = self.pour_rate {
            positive(&f("pour_rate"), q)?;
            within(&f("pour_rate"), q, (0.0, MAX_POUR_RATE), "grains/s")?;
        }
        if let Some(n) = self.pour_count {
            if !(MIN_POUR_COUNT..=MAX_POUR_COUNT).contains(&n) {
                return Err(invalid(
                    &f("pour_count"),
                    &n.to_string(),
                    &format!("grains, from {MIN_POUR_COUNT} to {MAX_POUR_COUNT}"),
                ));
            }
        }
        if let Some(v) = self.pour_speed {
            within(&f("pour_speed"), v, (0.0, MAX_RIG_SPEED), "m/s")?;
        }
        if let Some(g) = self.pour_gap {
            length("pour_gap", g)?;
        }
        if let Some(v) = self.lift_speed {
            positive(&f("lift_speed"), v)?;
            within(&f("lift_speed"), v, (0.0, MAX_RIG_SPEED), "m/s")?;
        }
        if let Some(c) = self.cylinder_height {
            at_least_d("cylinder_height", c, 4.0)?;
            if let Some(h) = self.pour_height {
                if c < h + d {
                    return Err(invalid(
                        &f("cylinder_height"),
                        &fmt(c),
                        &format!(
                            "the pour region (pour_height {} m) must lie inside the cylinder: \
                             at least pour_height + one diameter ({} m)",
                            fmt(h),
                            fmt(h + d)
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Applies one `key=value` override (dotted key) to a parsed TOML table.
fn apply_override(table: &mut toml::Table, ov: &str) -> Result<()> {
    let bad = |why: &str| {
        invalid(
            "--set",
            &format!("{ov:?}"),
            &format!("{why}; expected key=value with a dotted key, e.g. particle.friction=0.4"),
        )
    };
    let (key, raw) = ov.split_once('=').ok_or_else(|| bad("missing `=`"))?;
    let path: Vec<&str> = key.trim().split('.').map(str::trim).collect();
    if path.iter().any(|p| p.is_empty()) {
        return Err(bad("empty key or key segment"));
    }
    let value = parse_value(raw.trim()).map_err(|why| invalid(key.trim(), raw.trim(), &why))?;
    let (last, parents) = path.split_last().ok_or_else(|| bad("empty key"))?;
    let mut cur = table;
    for (i, seg) in parents.iter().enumerate() {
        let entry = cur
            .entry(seg.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(bad(&format!("`{}` is not a table", path[..=i].join(".")))),
        };
    }
    // radius and radius_min/radius_max are exclusive: setting one form removes the other.
    if parents == ["particle"] {
        match *last {
            "radius" => {
                cur.remove("radius_min");
                cur.remove("radius_max");
            }
            "radius_min" | "radius_max" => {
                cur.remove("radius");
            }
            _ => {}
        }
    }
    cur.insert(last.to_string(), value);
    Ok(())
}

/// Parses an override value as a TOML value (number, bool, string, array, inline table),
/// falling back to the raw text as a string; a number TOML cannot hold (`1e999`, beyond the
/// 64-bit float range) is an error, not a string the deserialiser later calls a wrong type.
fn parse_value(raw: &str) -> std::result::Result<toml::Value, String> {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) if t.len() == 1 => Ok(t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_string()))),
        _ => match raw.replace('_', "").parse::<f64>() {
            Ok(_) => Err(
                "a finite number: this one is beyond what a 64-bit float holds \
                 (about 1.8e308), or not a TOML number"
                    .into(),
            ),
            Err(_) => Ok(toml::Value::String(raw.to_string())),
        },
    }
}

fn invalid(field: &str, value: &str, allowed: &str) -> Error {
    Error::Invalid {
        field: field.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// Formats a number as the user would have written it (shortest round-trip form), in
/// scientific notation when it is very large or very small (`1e308`, not 309 digits).
fn fmt(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn list_names(surfaces: &BTreeMap<String, SurfaceSpec>) -> String {
    if surfaces.is_empty() {
        "no surfaces (none defined)".to_string()
    } else {
        surfaces
            .keys()
            .map(|k| format!("`{k}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, &fmt(v), "must be a finite number > 0"))
    }
}

/// A radius within [`RADIUS_RANGE`].
fn radius(field: &str, v: f64) -> Result<()> {
    positive(field, v)?;
    let (lo, hi) = RADIUS_RANGE;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            &fmt(v),
            &format!(
                "a radius from {} m to {} m (0.5 to 25 mm): the range demcal's test rigs are \
                 verified for",
                fmt(lo),
                fmt(hi)
            ),
        ))
    }
}

/// A finite `v` in `[lo, hi]` (`unit` for the message).
fn within(field: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            &fmt(v),
            &format!(
                "must be a finite number from {} to {} {unit}",
                fmt(lo),
                fmt(hi)
            ),
        ))
    }
}

/// A sliding or rolling friction coefficient in `[0, MAX_FRICTION]`.
fn friction(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=MAX_FRICTION).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            &fmt(v),
            &format!(
                "a friction coefficient from 0 to {} (measured ones are below about 1.5)",
                fmt(MAX_FRICTION)
            ),
        ))
    }
}

fn unit_interval(field: &str, v: f64) -> Result<()> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, &fmt(v), "restitution must be in [0, 1]"))
    }
}

fn angle(field: &str, v: f64) -> Result<()> {
    if v > 0.0 && v < 90.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            &fmt(v),
            "an angle in degrees, strictly between 0 and 90",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const GLASS: &str = r#"
name = "glass beads 5 mm"
[particle]
radius = 0.0025
density = 2500.0
youngs_modulus = 5.0e6
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
rolling_friction = 0.1
[surfaces.steel]
friction = 0.3
rolling_friction = 0.3
[targets]
bulk_density = 1500.0
angle_of_repose = 25.0
slide_angle = { steel = 20.0 }
"#;

    fn parse(ovs: &[&str]) -> Result<MaterialSpec> {
        let ovs: Vec<String> = ovs.iter().map(|s| s.to_string()).collect();
        MaterialSpec::from_toml_str(GLASS, "<test>", &ovs)
    }

    fn field_of(e: Error) -> String {
        match e {
            Error::Invalid { field, .. } => field,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn parses_and_defaults() {
        let s = parse(&[]).expect("valid");
        assert_eq!(s.particle.rolling_model, RollingModel::Epsd);
        assert_eq!(s.particle.radius_range(), (0.0025, 0.0025));
        assert_eq!(s.surface("steel").expect("steel").restitution_or(0.5), 0.5);
        assert_eq!(s.targets.slide_angle["steel"], 20.0);
    }

    #[test]
    fn overrides_apply_and_switch_radius_form() {
        let s = parse(&[
            "particle.friction=0.4",
            "surfaces.steel.friction = 0.25",
            "targets.slide_angle.steel=21",
            "name=\"x\"",
            "particle.rolling_model=constant",
        ])
        .expect("valid");
        assert_eq!(s.particle.friction, 0.4);
        assert_eq!(s.surfaces["steel"].friction, 0.25);
        assert_eq!(s.targets.slide_angle["steel"], 21.0);
        assert_eq!(s.name, "x");
        assert_eq!(s.particle.rolling_model, RollingModel::Constant);
        let substep = parse(&["particle.rolling_model=epsd_substep"]).expect("valid");
        assert_eq!(substep.particle.rolling_model, RollingModel::EpsdSubstep);
        assert_eq!(substep.particle.rolling_model.name(), "epsd_substep");
        let err = parse(&["particle.rolling_model=spring"]).expect_err("no such model");
        assert!(err.to_string().contains("rolling_model"), "{err}");

        let poly =
            parse(&["particle.radius_min=0.001", "particle.radius_max=0.002"]).expect("poly");
        assert_eq!(poly.particle.radius, None);
        assert_eq!(poly.particle.radius_range(), (0.001, 0.002));
        assert!((poly.particle.mean_radius() - 0.0015).abs() < 1e-15);
        let text = poly.to_toml_string().expect("ser");
        let mono =
            MaterialSpec::from_toml_str(&text, "<t>", &["particle.radius=0.003".to_string()])
                .expect("mono");
        assert_eq!(mono.particle.radius_range(), (0.003, 0.003));
        assert_eq!(mono.particle.radius_min, None);
    }

    #[test]
    fn bad_overrides_are_invalid() {
        for ov in [
            "particle.friction",
            "=1",
            "particle..friction=1",
            "name.x=1",
        ] {
            assert_eq!(field_of(parse(&[ov]).expect_err(ov)), "--set", "{ov}");
        }
        // unknown key via override is still rejected by deny_unknown_fields
        assert!(matches!(
            parse(&["particle.frction=0.3"]),
            Err(Error::Parse { .. })
        ));
        // wrong type via override
        assert!(matches!(
            parse(&["particle.density=heavy"]),
            Err(Error::Parse { .. })
        ));
    }

    #[test]
    fn validation_names_the_field() {
        let cases: &[(&str, &str)] = &[
            ("particle.poisson_ratio=0.5", "particle.poisson_ratio"),
            ("particle.poisson_ratio=-0.1", "particle.poisson_ratio"),
            ("particle.density=-1.0", "particle.density"),
            ("particle.youngs_modulus=0", "particle.youngs_modulus"),
            ("particle.radius=0", "particle.radius"),
            ("particle.radius=nan", "particle.radius"),
            ("particle.restitution=1.5", "particle.restitution"),
            ("particle.friction=-0.1", "particle.friction"),
            ("particle.rolling_friction=inf", "particle.rolling_friction"),
            ("surfaces.steel.friction=-0.1", "surfaces.steel.friction"),
            ("surfaces.steel.restitution=2", "surfaces.steel.restitution"),
            ("targets.angle_of_repose=0", "targets.angle_of_repose"),
            ("targets.angle_of_repose=90", "targets.angle_of_repose"),
            ("targets.slide_angle.pvc=10", "targets.slide_angle.pvc"),
            ("targets.bulk_density=0", "targets.bulk_density"),
            ("targets.dynamic_angle=95", "targets.dynamic_angle"),
            ("name=\" \"", "name"),
            ("surfaces.Steel.friction=0.1", "surfaces"),
        ];
        for (ov, field) in cases {
            let mut ovs = vec![*ov];
            if ov.starts_with("surfaces.Steel") {
                ovs.push("surfaces.Steel.rolling_friction=0.1");
            }
            assert_eq!(field_of(parse(&ovs).expect_err(ov)), *field, "{ov}");
        }
    }

    #[test]
    fn rig_section_parses_and_validates() {
        let fixed = [
            "rig.repose.method=\"fixed_base\"",
            "rig.repose.base_radius=0.075",
            "rig.repose.rim_height=0.005",
            "rig.repose.pour_radius=0.015",
            "rig.repose.pour_height=0.10",
            "rig.repose.pour_rate=1000.0",
            "rig.repose.pour_count=5000",
            "rig.repose.pour_speed=0.3",
        ];
        let s = parse(&fixed).expect("the issue's example is valid");
        let r = s.rig.repose.as_ref().expect("rig");
        assert_eq!(r.method, ReposeMethod::FixedBase);
        assert_eq!((r.base_radius, r.pour_count), (Some(0.075), Some(5000)));
        let back = MaterialSpec::from_toml_str(&s.to_toml_string().expect("ser"), "<rt>", &[])
            .expect("round trip");
        assert_eq!(s, back);
        assert!(parse(&[]).expect("valid").rig.repose.is_none());
        // (override, field): d = 5 mm, so base_radius >= 0.05 and pour_radius >= 0.01.
        let cases: &[(&str, &str)] = &[
            ("rig.repose.base_radius=0.03", "rig.repose.base_radius"),
            ("rig.repose.base_radius=-1", "rig.repose.base_radius"),
            ("rig.repose.pour_radius=0.008", "rig.repose.pour_radius"),
            ("rig.repose.pour_radius=0.08", "rig.repose.pour_radius"),
            ("rig.repose.rim_height=-0.001", "rig.repose.rim_height"),
            ("rig.repose.rim_height=0.05", "rig.repose.rim_height"),
            ("rig.repose.pour_height=0.008", "rig.repose.pour_height"),
            ("rig.repose.pour_rate=0", "rig.repose.pour_rate"),
            ("rig.repose.pour_count=10", "rig.repose.pour_count"),
            ("rig.repose.pour_speed=-1", "rig.repose.pour_speed"),
            ("rig.repose.lift_speed=0.1", "rig.repose.lift_speed"),
        ];
        for (ov, field) in cases {
            let mut ovs = fixed.to_vec();
            ovs.push(ov);
            assert_eq!(field_of(parse(&ovs).expect_err(ov)), *field, "{ov}");
        }
        // The funnel reads no pour count; the cylinder's wall must hold the pour region.
        let funnel = parse(&["rig.repose.pour_count=500"]).expect_err("funnel count");
        assert_eq!(field_of(funnel), "rig.repose.pour_count");
        let cyl = parse(&[
            "rig.repose.method=\"lifted_cylinder\"",
            "rig.repose.pour_height=0.1",
            "rig.repose.cylinder_height=0.1",
        ])
        .expect_err("cylinder");
        assert_eq!(field_of(cyl), "rig.repose.cylinder_height");
        assert!(matches!(
            parse(&["rig.repose.method=\"heap\""]),
            Err(Error::Parse { .. })
        ));
        assert!(matches!(
            parse(&["rig.repose.radius=0.1"]),
            Err(Error::Parse { .. })
        ));
    }

    #[test]
    fn slide_rig_parses_and_validates() {
        let chute = [
            "rig.slide.length=0.2",
            "rig.slide.width=0.06",
            "rig.slide.gated_length=0.08",
            "rig.slide.depth=0.01",
        ];
        let s = parse(&chute).expect("valid chute");
        let r = s.rig.slide.as_ref().expect("rig");
        assert_eq!((r.length, r.depth), (Some(0.2), Some(0.01)));
        assert_eq!(r.given().len(), 4);
        let back = MaterialSpec::from_toml_str(&s.to_toml_string().expect("ser"), "<rt>", &[])
            .expect("round trip");
        assert_eq!(s, back);
        // A key alone is fine; the rest is the preset's.
        let one = parse(&["rig.slide.width=0.04"]).expect("width alone");
        assert_eq!(one.rig.slide.expect("rig").given(), vec![("width", 0.04)]);
        // Absent or empty, the spec is the one without the table, and serialises as before.
        let plain = parse(&[]).expect("valid");
        assert!(plain.rig.slide.is_none() && plain.rig.is_empty());
        let text = plain.to_toml_string().expect("ser");
        assert!(!text.contains("rig"), "{text}");
        let empty = MaterialSpec::from_toml_str(&format!("{GLASS}\n[rig.slide]\n"), "<e>", &[])
            .expect("empty table");
        assert_eq!(empty, plain);
        assert_eq!(empty.to_toml_string().expect("ser"), text);
        // (overrides, field): d = 5 mm, so width >= 0.02, gated_length >= 0.02, depth >= 0.005.
        let cases: &[(&[&str], &str)] = &[
            (&["rig.slide.width=0.01"], "rig.slide.width"),
            (&["rig.slide.width=-1"], "rig.slide.width"),
            (&["rig.slide.width=1e308"], "rig.slide.width"),
            (&["rig.slide.width=nan"], "rig.slide.width"),
            (&["rig.slide.gated_length=0.01"], "rig.slide.gated_length"),
            (&["rig.slide.gated_length=6"], "rig.slide.gated_length"),
            (&["rig.slide.depth=0.004"], "rig.slide.depth"),
            (&["rig.slide.depth=0"], "rig.slide.depth"),
            (&["rig.slide.length=0.02"], "rig.slide.length"),
            (
                &["rig.slide.length=0.1", "rig.slide.gated_length=0.1"],
                "rig.slide.length",
            ),
        ];
        for (ovs, field) in cases {
            assert_eq!(field_of(parse(ovs).expect_err(field)), *field, "{ovs:?}");
        }
        let e = parse(&["rig.slide.depth=0.004"]).expect_err("shallow");
        let text = e.to_string();
        assert!(text.contains("0.004") && text.contains("0.005"), "{text}");
        assert!(matches!(
            parse(&["rig.slide.height=0.1"]),
            Err(Error::Parse { .. })
        ));
        assert!(matches!(
            parse(&["rig.slide.width=\"wide\""]),
            Err(Error::Parse { .. })
        ));
    }

    #[test]
    fn radius_forms() {
        let both = parse(&["particle.radius=0.001"])
            .and_then(|s| {
                let mut s = s;
                s.particle.radius_min = Some(0.001);
                s.particle.radius_max = Some(0.002);
                s.validate().map(|_| s)
            })
            .expect_err("both");
        assert_eq!(field_of(both), "particle.radius");
        let mut s = parse(&[]).expect("valid");
        s.particle.radius = None;
        assert_eq!(
            field_of(s.validate().expect_err("neither")),
            "particle.radius"
        );
        assert!(s.particle.min_radius().is_nan());
        s.particle.radius_min = Some(0.002);
        s.particle.radius_max = Some(0.001);
        assert_eq!(
            field_of(s.validate().expect_err("min>max")),
            "particle.radius_min"
        );
        s.particle.radius_max = Some(0.0201);
        assert_eq!(
            field_of(s.validate().expect_err("ratio")),
            "particle.radius_max"
        );
        s.particle.radius_max = Some(0.02);
        s.validate().expect("ratio exactly 10 is allowed");
    }

    #[test]
    fn round_trip() {
        let s = parse(&[
            "surfaces.pvc.friction=0.2",
            "surfaces.pvc.rolling_friction=0.1",
            "surfaces.pvc.restitution=0.4",
            "targets.internal_friction_angle=30",
        ])
        .expect("valid");
        let text = s.to_toml_string().expect("ser");
        let back = MaterialSpec::from_toml_str(&text, "<rt>", &[]).expect("parse back");
        assert_eq!(s, back);
    }

    #[test]
    fn missing_surface_lists_known() {
        let s = parse(&[]).expect("valid");
        match s.surface("wood") {
            Err(Error::Invalid { allowed, .. }) => assert!(allowed.contains("`steel`")),
            other => panic!("{other:?}"),
        }
    }

    /// Every key a spec may hold (with the GLASS surface `steel`), for the property tests.
    const KEYS: &[&str] = &[
        "name",
        "particle",
        "particle.radius",
        "particle.radius_min",
        "particle.radius_max",
        "particle.density",
        "particle.youngs_modulus",
        "particle.poisson_ratio",
        "particle.restitution",
        "particle.friction",
        "particle.rolling_friction",
        "particle.rolling_model",
        "surfaces",
        "surfaces.steel",
        "surfaces.steel.friction",
        "surfaces.steel.rolling_friction",
        "surfaces.steel.restitution",
        "surfaces.pvc.friction",
        "targets",
        "targets.bulk_density",
        "targets.angle_of_repose",
        "targets.slide_angle",
        "targets.slide_angle.steel",
        "targets.dynamic_angle",
        "targets.internal_friction_angle",
        "rig.repose",
        "rig.repose.method",
        "rig.repose.base_radius",
        "rig.repose.rim_height",
        "rig.repose.pour_radius",
        "rig.repose.pour_height",
        "rig.repose.pour_rate",
        "rig.repose.pour_count",
        "rig.repose.pour_speed",
        "rig.repose.pour_gap",
        "rig.repose.reading",
        "rig.repose.lift_speed",
        "rig.repose.cylinder_height",
    ];

    /// What a field named in an `Invalid` error may start with.
    const ROOTS: &[&str] = &[
        "name",
        "particle",
        "surfaces",
        "targets",
        "rig.repose",
        "--set",
    ];

    /// Values as a user may type them after `=`: any float (NaN, infinities, subnormals and
    /// 1e308 included), any integer, numbers TOML cannot hold, other types, free text.
    fn toml_value() -> impl Strategy<Value = String> {
        prop_oneof![
            any::<f64>().prop_map(|v| format!("{v:e}")),
            any::<f64>().prop_map(|v| format!("{v}")),
            any::<i64>().prop_map(|v| v.to_string()),
            (0.0f64..2.0).prop_map(|v| format!("{v}")),
            "[-+]?[0-9]{1,30}(\\.[0-9]{0,5})?([eE][-+]?[0-9]{1,4})?",
            Just("nan".to_string()),
            Just("-inf".to_string()),
            Just("1e999".to_string()),
            Just("true".to_string()),
            Just("\"fixed_base\"".to_string()),
            Just("[1, 2]".to_string()),
            Just("{}".to_string()),
            Just("{ friction = 0.1 }".to_string()),
            "\\PC{0,20}",
        ]
    }

    /// Every number of an accepted spec is finite and within its documented range.
    fn assert_bounded(s: &MaterialSpec) {
        let p = &s.particle;
        let (lo, hi) = p.radius_range();
        assert!(RADIUS_RANGE.0 <= lo && hi <= RADIUS_RANGE.1, "{lo} {hi}");
        assert!((DENSITY_RANGE.0..=DENSITY_RANGE.1).contains(&p.density));
        let e = p.youngs_modulus;
        assert!((YOUNGS_MODULUS_RANGE.0..=YOUNGS_MODULUS_RANGE.1).contains(&e));
        for mu in [p.friction, p.rolling_friction].into_iter().chain(
            s.surfaces
                .values()
                .flat_map(|f| [f.friction, f.rolling_friction]),
        ) {
            assert!((0.0..=MAX_FRICTION).contains(&mu), "{mu}");
        }
        if let Some(b) = s.targets.bulk_density {
            assert!((BULK_DENSITY_RANGE.0..=BULK_DENSITY_RANGE.1).contains(&b));
        }
        if let Some(r) = &s.rig.repose {
            for (k, v) in r.given() {
                assert!(v.is_finite() && v >= 0.0, "{k} {v}");
                if !matches!(k, "pour_rate" | "pour_count" | "pour_speed" | "lift_speed") {
                    assert!(v <= MAX_RIG_LENGTH, "{k} {v}");
                }
            }
        }
    }

    proptest! {
        #[test]
        fn every_set_rejection_names_a_field_and_every_acceptance_is_bounded(
            k1 in proptest::sample::select(KEYS), v1 in toml_value(),
            k2 in proptest::sample::select(KEYS), v2 in toml_value(),
        ) {
            let (a, b) = (format!("{k1}={v1}"), format!("{k2}={v2}"));
            match parse(&[&a, &b]) {
                Ok(s) => assert_bounded(&s),
                Err(Error::Invalid { field, .. }) => prop_assert!(
                    ROOTS.iter().any(|r| field.starts_with(r)),
                    "{a} {b}: field {field:?}"
                ),
                Err(Error::Parse { message, .. }) => prop_assert!(
                    message.contains(&a) || message.contains(&b),
                    "{a} {b}: {message}"
                ),
                Err(other) => prop_assert!(false, "{a} {b}: {other:?}"),
            }
        }

        #[test]
        fn every_file_rejection_names_the_key_and_every_acceptance_is_bounded(
            line in proptest::sample::select(
                GLASS.lines().filter(|l| l.contains(" = ")).collect::<Vec<_>>()
            ),
            v in toml_value(),
        ) {
            // The file with one value replaced, as a user's typo would.
            let key = line.split(" = ").next().unwrap_or_default();
            let text = GLASS.replacen(line, &format!("{key} = {v}"), 1);
            match MaterialSpec::from_toml_str(&text, "<prop>", &[]) {
                Ok(s) => assert_bounded(&s),
                Err(Error::Invalid { field, .. }) => prop_assert!(
                    ROOTS.iter().any(|r| field.starts_with(r)),
                    "{key} = {v}: field {field:?}"
                ),
                Err(Error::Parse { message, .. }) => prop_assert!(
                    message.contains(key),
                    "{key} = {v}: {message}"
                ),
                Err(other) => prop_assert!(false, "{key} = {v}: {other:?}"),
            }
        }

        #[test]
        fn never_panics_on_random_text(text in "\\PC{0,200}", ov in "\\PC{0,40}") {
            let _ = MaterialSpec::from_toml_str(&text, "<prop>", &[ov]);
            let _ = MaterialSpec::from_toml_str(&text, "<prop>", &[]);
        }

        #[test]
        fn never_panics_on_mutated_spec(
            at in 0..GLASS.len(), cut in 0usize..20, insert in "\\PC{0,12}", ov in "\\PC{0,30}",
        ) {
            // GLASS is ASCII, so every byte index is a char boundary.
            let end = (at + cut).min(GLASS.len());
            let text = format!("{}{}{}", &GLASS[..at], insert, &GLASS[end..]);
            let _ = MaterialSpec::from_toml_str(&text, "<prop>", &[]);
            let _ = MaterialSpec::from_toml_str(&text, "<prop>", &[ov]);
        }

        #[test]
        fn never_panics_on_random_overrides(
            key in "(name|particle|surfaces|targets)(\\.[a-z_]{0,12}){0,3}",
            value in "\\PC{0,20}",
            raw in "\\PC{0,30}",
        ) {
            let _ = parse(&[&format!("{key}={value}")]);
            let _ = parse(&[&raw]);
        }

        #[test]
        fn radius_ranges_are_finite_after_validation(
            a in 1e-5f64..1.0, b in 1e-5f64..1.0, mu in -1.0f64..2.0,
        ) {
            let ovs = [format!("particle.radius_min={a:e}"), format!("particle.radius_max={b:e}"),
                format!("particle.friction={mu:e}")];
            let refs: Vec<&str> = ovs.iter().map(String::as_str).collect();
            if let Ok(s) = parse(&refs) {
                let (lo, hi) = s.particle.radius_range();
                prop_assert!(lo.is_finite() && hi.is_finite() && lo <= hi && hi / lo <= 10.0);
                prop_assert!(s.particle.friction >= 0.0);
            }
        }
    }
}
