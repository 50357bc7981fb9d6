//! The calibration tests of Jensen, Fraser & Laird (2014), one module each: a fixture, the
//! paper's stage table and a measurement.
//!
//! Every test takes a material spec and [`RunOptions`] and returns a [`Measurement`]; a run the
//! stability guard stops is an error, never a number.
pub mod common;
pub mod drum;
pub mod repose;
pub mod shear;
pub mod slide;
pub mod tuning;
pub mod volume;

use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::sim::engine::{assess, least_change, Assessment, Design};
use crate::sim::SimSettings;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Version of demcal's physics: the newest of the tests' own versions
/// ([`TestKind::physics_version`]). Version 2: four PGS iterations instead of two. Version 3:
/// the volume test's scraper rides over a grain it would crush. Version 4: the volume test's pour
/// cushions the floor from low before it pours from above the rim. Version 5: the quick slide
/// bed is 1.5 mean diameters deep, not 2.5 (the same standard error of the onset for a third of
/// the CPU).
pub const PHYSICS_VERSION: u32 = 5;

/// The tests demcal can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TestKind {
    /// Volume test: bulk density.
    Volume,
    /// Surface friction test: angle to induce flow on a surface.
    Slide,
    /// Internal friction test: poured angle of repose.
    Repose,
    /// Rotating drum: dynamic angle of repose.
    Drum,
    /// Jenike shear cell: yield locus and internal friction angle.
    Shear,
}

impl TestKind {
    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            TestKind::Volume => "volume",
            TestKind::Slide => "slide",
            TestKind::Repose => "repose",
            TestKind::Drum => "drum",
            TestKind::Shear => "shear",
        }
    }

    /// Version of what this test measures for a given spec, seed and preset: the rapier
    /// settings, the contact and rolling rules, its rig, stage table and reading. Bump it with
    /// any change that can move its measurement: a calibration's evaluation log keys its
    /// records by it, so a resumed calibration never mixes runs of two versions (records
    /// written before the key had it are version 1), and a change to one rig leaves the other
    /// tests' records valid.
    pub fn physics_version(self) -> u32 {
        match self {
            TestKind::Volume => 4,
            TestKind::Slide => 5,
            TestKind::Repose | TestKind::Drum | TestKind::Shear => 2,
        }
    }

    /// The unit of the measured value.
    pub fn unit(self) -> &'static str {
        match self {
            TestKind::Volume => "kg/m^3",
            TestKind::Slide | TestKind::Repose | TestKind::Drum | TestKind::Shear => "deg",
        }
    }
}

/// A calibrated input that a test's measurement can depend on. The calibration orders its
/// stages by these declarations ([`TestKind::depends_on`]), so that no later stage moves what
/// an earlier one measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    /// `particle.density`.
    ParticleDensity,
    /// `particle.friction` and `particle.rolling_friction` (the bulk's strength).
    ParticleFriction,
    /// The sliding and rolling friction of the surface the test runs on (its walls, chute or
    /// plate: [`surface_name`]).
    SurfaceFriction,
}

impl Input {
    /// The spec's key(s), as reports show them.
    pub fn key(self) -> &'static str {
        match self {
            Input::ParticleDensity => "particle.density",
            Input::ParticleFriction => "particle friction",
            Input::SurfaceFriction => "surface friction",
        }
    }
}

impl TestKind {
    /// The calibrated inputs this test's measurement depends on.
    ///
    /// - Nothing depends on the particle density but the bulk density: contacts are designed
    ///   by frequency, so every impulse scales with the mass, and a packing fraction, a slide
    ///   onset and a heap are the same at any density (`tests/dependencies.rs` measures it: the
    ///   slide bit for bit, the heap within its seed error).
    /// - The volume test's box walls are the test's surface, so its packing may move with that
    ///   surface's friction; the slide moves with both the surface and the bulk.
    /// - The heap, the drum and the shear cell depend on the bulk: the heap stands on a disc of
    ///   the spec's first surface behind a rim a grain high, and the surface's friction moved dry
    ///   sand's quick heap by less than its seed scatter (docs/calibration.md, "Calibration"); the drum's
    ///   shell and the shear cell's walls hold the bulk by their shape.
    pub fn depends_on(self) -> &'static [Input] {
        match self {
            TestKind::Volume => &[
                Input::ParticleDensity,
                Input::ParticleFriction,
                Input::SurfaceFriction,
            ],
            TestKind::Slide => &[Input::ParticleFriction, Input::SurfaceFriction],
            TestKind::Repose | TestKind::Drum | TestKind::Shear => &[Input::ParticleFriction],
        }
    }
}

/// Speed against accuracy: how many particles and how long each stage runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Fidelity {
    /// Few particles, shortened stages: seconds to a minute a run.
    #[default]
    Quick,
    /// The paper's stage times, fixtures at the sizing rules' minimum.
    Standard,
    /// Larger fixtures and stricter settle criteria.
    Precise,
}

impl Fidelity {
    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Fidelity::Quick => "quick",
            Fidelity::Standard => "standard",
            Fidelity::Precise => "precise",
        }
    }
}

/// Options of one test run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Speed/accuracy preset.
    pub fidelity: Fidelity,
    /// Random seed (injection positions and radii).
    pub seed: u64,
    /// Surface name for the slide test (and the plate of the repose test); `None` takes the
    /// first surface of the spec.
    pub surface: Option<String>,
    /// Where to write particle snapshots (legacy VTK) at stage boundaries, if anywhere.
    pub dump_dir: Option<PathBuf>,
    /// Knobs turned away from the preset (the speed/accuracy study); default: none.
    pub tuning: tuning::Tuning,
}

/// The result of one test run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Which test.
    pub test: TestKind,
    /// The measured value (kg/m^3 or deg).
    pub value: f64,
    /// Unit of `value`.
    pub unit: String,
    /// The measurement's own spread (e.g. over azimuthal sectors), same unit.
    pub scatter: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// Simulated time, s.
    pub sim_s: f64,
    /// Number of particles.
    pub particles: usize,
    /// Seed used.
    pub seed: u64,
    /// Preset used.
    pub fidelity: Fidelity,
    /// Warnings (broken sizing rules, early stops, lost particles).
    pub warnings: Vec<String>,
    /// Test-specific results by name (e.g. the drum's `froude` and `regime`); empty for most
    /// tests, and then left out of the JSON.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, serde_json::Value>,
    /// The rig the test built, with the dimensions it used (SI): the repose test's
    /// [`ReposeRig`](crate::fixture::ReposeRig); absent for the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<serde_json::Value>,
    /// Where the run's time went.
    #[serde(default)]
    pub cost: Cost,
    /// Time series and pictures the test's plots are drawn from.
    #[serde(skip)]
    pub trace: Trace,
}

/// Where a run's time went: stepping work and its split between rapier and demcal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Cost {
    /// Steps taken.
    pub steps: u64,
    /// Particles advanced, summed over the steps.
    pub particle_steps: u64,
    /// Wall time inside rapier's step, s.
    pub rapier_s: f64,
    /// Wall time in demcal's own per-step work (fixtures, injection, rolling resistance,
    /// guard), s.
    pub demcal_s: f64,
    /// CPU time of the thread that ran the test, s (set by [`run`]; wall time where the
    /// thread's CPU time cannot be read): the cost measure on a shared machine. A test that
    /// spreads its worlds over threads (the shear cell's loads) sums each world's own.
    #[serde(default)]
    pub cpu_s: f64,
}

impl Cost {
    /// The cost of a world's stepping so far.
    pub fn of(world: &crate::sim::World) -> Self {
        let t = world.timings();
        Self {
            steps: world.steps(),
            particle_steps: t.particle_steps,
            rapier_s: t.rapier.as_secs_f64(),
            demcal_s: t.demcal.as_secs_f64(),
            cpu_s: 0.0,
        }
    }
}

/// The sum of two costs (a test made of several worlds, a calibration of many runs).
impl std::ops::Add for Cost {
    type Output = Self;

    fn add(self, o: Self) -> Self {
        Self {
            steps: self.steps + o.steps,
            particle_steps: self.particle_steps + o.particle_steps,
            rapier_s: self.rapier_s + o.rapier_s,
            demcal_s: self.demcal_s + o.demcal_s,
            cpu_s: self.cpu_s + o.cpu_s,
        }
    }
}

/// A labelled straight line between two points `(x, z)`, m.
#[derive(Clone, Debug, PartialEq)]
pub struct FitLine {
    /// First end.
    pub a: (f64, f64),
    /// Second end.
    pub b: (f64, f64),
    /// Label, e.g. "31.2 deg".
    pub label: String,
}

/// What a test records for its plots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Named time series `(t, value)`.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// Time of a detected event (slide onset), s.
    pub event_time: Option<f64>,
    /// Final side view: circles `(x, z, r)` in metres.
    pub side_view: Vec<(f64, f64, f64)>,
    /// Fixture outlines for the side view.
    pub outlines: Vec<(String, Vec<(f64, f64)>)>,
    /// A fitted line for the side view and profile plots: endpoints and label.
    pub fit: Option<FitLine>,
    /// Pile profile points `(radius, height)` (repose test).
    pub profile: Vec<(f64, f64)>,
}

/// Runs one test.
pub fn run(kind: TestKind, spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let (m, cpu_s) = crate::cpu::timed(|| match kind {
        TestKind::Volume => volume::run(spec, opts),
        TestKind::Slide => slide::run(spec, opts),
        TestKind::Repose => repose::run(spec, opts),
        TestKind::Drum => drum::run(spec, opts),
        TestKind::Shear => shear::run(spec, opts),
    });
    m.map(|mut m| {
        m.cost.cpu_s = crate::cpu::with_workers(cpu_s, m.cost.cpu_s);
        m
    })
}

/// The surface a test uses: the named one, or the spec's first.
pub fn surface_name(spec: &MaterialSpec, opts: &RunOptions) -> Result<String> {
    match &opts.surface {
        Some(name) => spec.surface(name).map(|_| name.clone()),
        None => spec
            .surfaces
            .keys()
            .next()
            .cloned()
            .ok_or_else(|| Error::Invalid {
                field: "surfaces".into(),
                value: "(none)".into(),
                allowed: "this test needs a surface: add a [surfaces.<name>] table".into(),
            }),
    }
}

/// The rapier settings a test runs at for a spec, and whether its grains are expected to hold.
#[derive(Debug)]
pub struct EnginePlan {
    /// Which test.
    pub test: TestKind,
    /// What its contacts are designed for.
    pub design: Design,
    /// The settings it runs at (the spec's engine; no knobs).
    pub settings: SimSettings,
    /// Whether the grains hold, with the figures.
    pub assessment: Assessment,
}

/// The settings every calibration test (and the drum) runs at for `spec` at `fidelity`, each
/// with its assessment: what `demcal check` prints and a calibration refuses to start without.
pub fn engine_plan(spec: &MaterialSpec, fidelity: Fidelity) -> Vec<EnginePlan> {
    let opts = RunOptions {
        fidelity,
        ..RunOptions::default()
    };
    let rig = repose::resolve_rig(spec, &opts);
    let r_min = spec.particle.radius_range().0;
    // A chute that does not fit is the slide's own error, reported when it runs.
    let chute = slide::resolve_chute(spec, &opts).ok();
    let slide = chute.map(|c| (TestKind::Slide, slide::design(spec, &c)));
    [
        Some((TestKind::Volume, volume::design(spec, &opts))),
        slide,
        Some((TestKind::Repose, repose::design(spec, &opts, &rig))),
        Some((
            TestKind::Drum,
            drum::design(spec, &drum::DrumConfig::preset(fidelity)),
        )),
    ]
    .into_iter()
    .flatten()
    .map(|(test, design)| {
        let settings = common::settings(spec, &opts, design);
        let assessment = assess(&settings, r_min, design);
        EnginePlan {
            test,
            design,
            settings,
            assessment,
        }
    })
    .collect()
}

/// Refuses an `[engine]` the grains cannot hold at in any test at `fidelity`, naming the first
/// test, key and value, and the least change that holds every test.
pub fn check_engine(spec: &MaterialSpec, fidelity: Fidelity) -> Result<()> {
    let plans = engine_plan(spec, fidelity);
    let least = least_change(plans.iter().map(|p| &p.assessment));
    for plan in plans {
        if let Some(Error::Invalid {
            field,
            value,
            allowed,
        }) = plan.assessment.problems.into_iter().next()
        {
            return Err(Error::Invalid {
                field,
                value,
                allowed: format!(
                    "{allowed} (the {} test; every test holds with [engine] {least}; \
                     `demcal check` shows each)",
                    plan.test.name()
                ),
            });
        }
    }
    Ok(())
}
