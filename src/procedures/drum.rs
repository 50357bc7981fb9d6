//! Rotating drum: the dynamic angle of repose of a rotating bulk (an extension the paper names).
//!
//! A closed cylinder, axis horizontal (along y), is filled by injection to [`DEFAULT_FILL`] of
//! its volume (particles appear a few diameters above the rising bed), the bulk settles, and
//! the drum spins up on a linear ramp to the rate of a set Froude number `Fr = omega^2 R / g`
//! ([`DEFAULT_FROUDE`], the rolling regime). The bed first turns with the drum as a rigid body
//! until it avalanches at its static angle; the flow counts as steady once the transient stage
//! is over and the drum has turned [`STEADY_TURN_DEG`] past the steepest surface seen. Then the
//! free surface is sampled every [`SAMPLE_INTERVAL_S`]: looking along the axis, the top of the
//! highest particle in each bin [`BIN_DIAMETERS`] wide across the drum, and a Theil-Sen line
//! through the bins of the central [`CENTRAL`] of the bed's width ([`fit_surface`]). The value
//! is the time mean of the sampled angles, the scatter their standard deviation (surface
//! roughness and the avalanche cycle together). Sampling stops early once the mean is
//! determined: at least [`MIN_SAMPLES`] samples and a standard error (from [`BATCHES`] batch
//! means, so correlated samples do not count as independent) below [`target_se_deg`]. The
//! tilt implied by the bed's centre of mass ([`centroid_angle`]) is recorded as a cross-check.
//!
//! | stage       | standard (s) | quick (s)  |
//! |-------------|--------------|------------|
//! | injection   | 0 - 2        | 0 - 1      |
//! | settling    | 2 - 3        | 1 - 1.6    |
//! | spin-up     | 3 - 4        | 1.6 - 2.1  |
//! | transient   | 4 - 7        | 2.1 - 3.1  |
//! | measurement | 7 - 22       | 3.1 - 7.1  |
//!
//! The paper gives no stage table for the drum; these are demcal's. Settling ends once the bulk
//! is at rest, and the later stages move up by the time saved; the transient lasts as long as
//! the bed needs to reach its first avalanche and [`STEADY_TURN_DEG`] more, whatever the table
//! says, and the measurement stage then runs for its tabled duration at most.
//!
//! Rotation rate: the flow regime is classified from the Froude number ([`Regime::of`], after
//! Mellmann 2001). The dynamic angle of repose is defined in the rolling regime, where the
//! free surface is flat and its angle depends little on the rate; slower drums slump (the
//! angle saw-tooths between the static and the dynamic angle), faster ones cascade (an S-shaped
//! surface with no single angle). The default `Fr = 3e-3` lies in Mellmann's rolling range
//! (1e-4 .. 1e-2) and above its overlap with slumping (up to 1e-3); it is also at the slow end
//! of his cascading range (from 1e-3), where a small drum's surface is still flat. Within the
//! rolling range, faster is cheaper: the bed must first turn with the drum to its static angle
//! (about 2 s at `1e-3` in the quick drum, 1.2 s at `3e-3`). Set [`DrumConfig::froude`] to the
//! lab drum's when calibrating against one.
//!
//! Walls: the shell's staves are rough ([`SHELL_FRICTION`]) so the bed is lifted by the wall
//! and does not slip; the end walls are frictionless, so a drum only a few diameters long
//! behaves like a slice of a long one (periodic-like) and the angle is the bulk's, not the end
//! walls'. Sizing rule: drum diameter at least 8 particle diameters
//! ([`common::check_opening`]).
use super::common::{self, stage, Sizes, Stage};
use super::{Fidelity, FitLine, Measurement, RunOptions, TestKind, Trace};
use crate::error::{Error, Result};
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion, Surface};
use crate::material::MaterialSpec;
use crate::sim::engine::Design;
use crate::sim::{FixtureId, GuardSettings, Region, Vector, World};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Default fill: the bulk's share of the drum volume (40 %: the bed's free surface is then
/// nearly a full diameter long, and the drum's centre lies just above it).
pub const DEFAULT_FILL: f64 = 0.4;
/// Default Froude number `omega^2 R / g`: rolling flow (see the module doc for the choice).
pub const DEFAULT_FROUDE: f64 = 3e-3;
/// Solid fraction assumed to turn the fill into an injected mass.
pub const SOLID_FRACTION: f64 = 0.6;
/// Sliding friction of the shell against the particles: rough, so the bed does not slip.
pub const SHELL_FRICTION: f32 = 1.0;
/// The central share of the bed's width the surface line is fitted over.
pub const CENTRAL: f64 = 0.6;
/// Width of the surface bins, in particle diameters.
pub const BIN_DIAMETERS: f64 = 0.5;
/// Time between samples of the surface angle, s.
pub const SAMPLE_INTERVAL_S: f64 = 0.05;
/// Fewest samples before the measurement may stop early.
pub const MIN_SAMPLES: usize = 60;
/// Batches for the standard error of the mean (batch means).
pub const BATCHES: usize = 5;
/// Standard error of the mean angle at which the measurement of a preset stops early, deg.
pub fn target_se_deg(f: Fidelity) -> f64 {
    common::pick(f, (0.75, 0.4, 0.25))
}
/// Drum rotation past the steepest surface seen (the first avalanche) before the flow counts as
/// steady, deg.
pub const STEADY_TURN_DEG: f64 = 20.0;

/// The stage table of a preset (times in s; measurement ends early once the angle is known).
pub fn stages(f: Fidelity) -> [Stage; 5] {
    match f {
        Fidelity::Quick => [
            stage("injection", 0.0, 1.0),
            stage("settling", 1.0, 1.6),
            stage("spin-up", 1.6, 2.1),
            stage("transient", 2.1, 3.1),
            stage("measurement", 3.1, 7.1),
        ],
        Fidelity::Standard | Fidelity::Precise => [
            stage("injection", 0.0, 2.0),
            stage("settling", 2.0, 3.0),
            stage("spin-up", 3.0, 4.0),
            stage("transient", 4.0, 7.0),
            stage("measurement", 7.0, 22.0),
        ],
    }
}

/// The drum's size (in particle diameters), fill and rotation rate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[must_use]
pub struct DrumConfig {
    /// Inner diameter, particle diameters.
    pub diameter: f64,
    /// Inner length between the end walls, particle diameters.
    pub length: f64,
    /// The bulk's share of the drum volume, in (0, 0.7].
    pub fill: f64,
    /// Froude number `omega^2 R / g` of the steady rotation.
    pub froude: f64,
    /// Number of staves the shell is made of.
    pub staves: u32,
}

impl DrumConfig {
    /// The drum of a preset, diameter x length in particle diameters: 16 x 4 (quick, about 370
    /// particles), 30 x 6 (standard, about 1900), 40 x 8 (precise, about 4600); filled to
    /// [`DEFAULT_FILL`], turning at [`DEFAULT_FROUDE`].
    pub fn preset(f: Fidelity) -> Self {
        let (diameter, length) = common::pick(f, ((16.0, 4.0), (30.0, 6.0), (40.0, 8.0)));
        Self {
            diameter,
            length,
            fill: DEFAULT_FILL,
            froude: DEFAULT_FROUDE,
            staves: 48,
        }
    }

    /// Sets the inner diameter, particle diameters.
    pub fn diameter(mut self, v: f64) -> Self {
        self.diameter = v;
        self
    }

    /// Sets the inner length, particle diameters.
    pub fn length(mut self, v: f64) -> Self {
        self.length = v;
        self
    }

    /// Sets the fill fraction.
    pub fn fill(mut self, v: f64) -> Self {
        self.fill = v;
        self
    }

    /// Sets the Froude number.
    pub fn froude(mut self, v: f64) -> Self {
        self.froude = v;
        self
    }

    /// Checks the values against their allowed ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, v: f64, allowed: &str| Error::Invalid {
            field: format!("drum.{field}"),
            value: format!("{v}"),
            allowed: allowed.into(),
        };
        if !(self.diameter.is_finite() && self.diameter >= 3.0) {
            return Err(bad(
                "diameter",
                self.diameter,
                "at least 3 particle diameters",
            ));
        }
        if !(self.length.is_finite() && self.length >= 1.0) {
            return Err(bad("length", self.length, "at least 1 particle diameter"));
        }
        if !(self.fill > 0.05 && self.fill <= 0.7) {
            return Err(bad("fill", self.fill, "a fraction in (0.05, 0.7]"));
        }
        if !(self.froude > 0.0 && self.froude < 10.0) {
            return Err(bad("froude", self.froude, "a Froude number in (0, 10)"));
        }
        if self.staves < 8 {
            return Err(bad("staves", self.staves as f64, "at least 8"));
        }
        Ok(())
    }
}

/// Flow regimes of the transverse motion in a rotating drum (Mellmann 2001).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    /// Intermittent avalanches: the angle saw-tooths between the static and dynamic angle.
    Slumping,
    /// A steady flat surface layer: the dynamic angle of repose is defined here.
    Rolling,
    /// A curved (S-shaped) surface.
    Cascading,
    /// Particles thrown off the surface into the free space.
    Cataracting,
    /// The bulk sticks to the wall all the way round (`Fr >= 1`).
    Centrifuging,
}

/// Upper Froude bounds of the regimes below centrifuging. Mellmann (2001, Powder Technol. 118,
/// 251-270) gives overlapping ranges (slumping 1e-5..1e-3, rolling 1e-4..1e-2, cascading
/// 1e-3..0.1, cataracting 0.1..1, centrifuging >= 1) because the transitions also depend on the
/// fill, the friction and the drum-to-particle size ratio; demcal keeps the rolling range whole
/// and gives the overlaps to it, so the nominal regime is a guide, not a diagnosis.
pub const REGIME_BOUNDS: [(f64, Regime); 4] = [
    (1e-4, Regime::Slumping),
    (1e-2, Regime::Rolling),
    (0.1, Regime::Cascading),
    (1.0, Regime::Cataracting),
];

impl Regime {
    /// The nominal regime at Froude number `fr`.
    pub fn of(fr: f64) -> Self {
        REGIME_BOUNDS
            .iter()
            .find(|(hi, _)| fr < *hi)
            .map_or(Regime::Centrifuging, |&(_, r)| r)
    }

    /// The regime's name, as in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Regime::Slumping => "slumping",
            Regime::Rolling => "rolling",
            Regime::Cascading => "cascading",
            Regime::Cataracting => "cataracting",
            Regime::Centrifuging => "centrifuging",
        }
    }
}

/// The Froude number `omega^2 R / g` of a drum of radius `radius` (m) turning at `omega` rad/s.
pub fn froude(omega: f64, radius: f64, g: f64) -> f64 {
    omega * omega * radius / g
}

/// The rate, rad/s, at which a drum of radius `radius` (m) turns at Froude number `fr`.
pub fn rate_for_froude(fr: f64, radius: f64, g: f64) -> f64 {
    (fr * g / radius).sqrt()
}

/// Runs the drum test at the preset's drum; returns the dynamic angle of repose, deg.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let cfg = DrumConfig::preset(opts.fidelity);
    // The size knob scales the drum (more grains) at the same fill and Froude number.
    let k = opts.tuning.size;
    run_with(
        spec,
        opts,
        &cfg.diameter(cfg.diameter * k).length(cfg.length * k),
    )
}

/// What a drum's contacts are designed for: grains released a few diameters above the rising
/// bed (see `fill_region`), under a bed 0.6 drum diameters deep.
pub fn design(spec: &MaterialSpec, cfg: &DrumConfig) -> Design {
    let d = Sizes::of(spec).d;
    Design {
        v_max: (2.0 * 9.81 * FILL_DROP_DIAMETERS * d).sqrt() + 0.3,
        layers: (0.6 * cfg.diameter).max(4.0),
    }
}

/// Runs the drum test with a given drum; returns the dynamic angle of repose, deg.
pub fn run_with(spec: &MaterialSpec, opts: &RunOptions, cfg: &DrumConfig) -> Result<Measurement> {
    cfg.validate()?;
    let started = Instant::now();
    let table = stages(opts.fidelity);
    let mut warnings = Vec::new();
    let mut drum = Drum::build(spec, opts, cfg, &table, &mut warnings)?;
    let spin = drum.fill_and_settle(opts, &table, &mut warnings)?;
    let mut steady = drum.reach_steady(opts, &table, &spin)?;
    // Measurement: sample until the mean is determined or the stage is over.
    let measure = common::find(&table, "measurement");
    let t_end = steady.t_steady + (measure.end - measure.start);
    let target_se = target_se_deg(opts.fidelity);
    let sampled = drum.sample(opts, t_end, target_se, &mut steady)?;
    let reading = sampled.read(&steady, &drum, cfg)?;
    drum.report_warnings(&mut warnings, &spin, &steady, &sampled, &reading, target_se);
    Ok(drum.into_measurement(cfg, opts, started, warnings, steady, &reading))
}

/// The drum's rotation: the shell and the end walls share it, so it is built in one place.
fn drum_motion(omega: f64, spin_len: f64, t0: f64) -> Motion {
    Motion::fixed().then(
        Curve::rotate(Vector::Y, Vector::ZERO, omega as f32, t0, f64::INFINITY)
            .with_spin_up(spin_len),
    )
}

/// A built drum and the bookkeeping every chunk of stepping updates (grains lost, kinetic
/// energy), so the stages can be separate steps over one state.
struct Drum {
    world: World,
    shell: FixtureId,
    end_walls: FixtureId,
    injector: usize,
    /// Mean and largest particle diameter and radius, m.
    d: f64,
    r_max: f64,
    /// Inner radius and length, m.
    radius: f64,
    length: f64,
    /// Bulk density the fill is injected at, kg/m^3.
    bulk: f64,
    /// Steady rate, rad/s, its Froude number and the spin-up's length, s.
    omega: f64,
    fr: f64,
    spin_len: f64,
    lost: usize,
    ke: Vec<(f64, f64)>,
}

/// When the drum spun up: the turn it has made by a time follows from it.
struct Spin {
    omega: f64,
    spin_len: f64,
    /// Start of the spin-up, s.
    t_spin: f64,
    /// How far the spin-up moved from the table's (negative: settled early), s.
    shift: f64,
}

impl Spin {
    /// The drum's rotation since the spin-up began, deg.
    fn turned(&self, t: f64) -> f64 {
        let tau = (t - self.t_spin).max(0.0);
        let rad = if tau < self.spin_len {
            0.5 * self.omega * tau * tau / self.spin_len
        } else {
            self.omega * (tau - 0.5 * self.spin_len)
        };
        rad.to_degrees()
    }
}

/// The surface and centroid angle series from the spin-up on, and when the flow became steady.
struct Steady {
    series: Vec<(f64, f64)>,
    centroid: Vec<(f64, f64)>,
    /// The steepest surface seen before the flow was steady (the first avalanche), deg.
    steepest: f64,
    t_steady: f64,
}

/// What the measurement stage sampled: where its samples start in the series, and how it ended.
struct Sampled {
    first: usize,
    first_centroid: usize,
    misses: usize,
    last_fit: Option<SurfaceFit>,
    /// The standard error the measurement stopped at, if it stopped early, deg.
    stopped_early: Option<f64>,
}

/// The measurement stage's samples reduced to the value, its scatter and its error.
struct Reading {
    angles: Vec<f64>,
    fit: SurfaceFit,
    mean: f64,
    std: f64,
    centroid_mean: f64,
    se: f64,
}

impl Drum {
    /// Builds the world: the shell and end walls (still until the spin-up), the injector that
    /// fills the drum, and the guard's bounds.
    fn build(
        spec: &MaterialSpec,
        opts: &RunOptions,
        cfg: &DrumConfig,
        table: &[Stage],
        warnings: &mut Vec<String>,
    ) -> Result<Self> {
        let sz = Sizes::of(spec);
        let d = sz.d;
        let (radius, length) = (0.5 * cfg.diameter * d, cfg.length * d);
        common::check_opening(warnings, "drum diameter", 2.0 * radius, d);

        let settings = common::settings(spec, opts, design(spec, cfg));
        let mut world = World::new(common::grain(spec), settings);
        let g = world.settings().gravity as f64;
        let omega = rate_for_froude(cfg.froude, radius, g);
        let fr = froude(omega, radius, g);
        let reach = (radius + 10.0 * d).max(0.5 * length + 10.0 * d) as f32;
        world.set_guard(GuardSettings {
            bounds: Some(([-reach; 3], [reach; 3])),
            ..GuardSettings::default()
        });

        let grain_wall = common::grain_surface(spec);
        let shell_wall = Surface::new(
            SHELL_FRICTION,
            grain_wall.rolling_friction,
            grain_wall.restitution,
        );
        let mut parts = shapes::drum(radius as f32, length as f32, d as f32, cfg.staves);
        let ends = parts.split_off(cfg.staves as usize);
        let spin = common::find(table, "spin-up");
        let spin_len = spin.end - spin.start;
        let shell = world.add_fixture(
            FixtureBuilder::new("drum shell", shell_wall)
                .parts(parts)
                .motion(drum_motion(omega, spin_len, spin.start)),
        )?;
        let end_walls = world.add_fixture(
            FixtureBuilder::new(
                "drum end walls",
                Surface::new(0.0, 0.0, grain_wall.restitution),
            )
            .parts(ends)
            .motion(drum_motion(omega, spin_len, spin.start)),
        )?;

        let inj = common::find(table, "injection");
        let bulk = SOLID_FRACTION * spec.particle.density;
        let mass = cfg.fill * std::f64::consts::PI * radius * radius * length * bulk;
        // As `region_for(0.0)`: nothing released yet.
        let region = fill_region(radius, length, 0.0 / (bulk * length), d, sz.r_max);
        let injector =
            world.add_injector(common::injector(spec, &sz, region, inj, mass, opts.seed));
        Ok(Self {
            world,
            shell,
            end_walls,
            injector,
            d,
            r_max: sz.r_max,
            radius,
            length,
            bulk,
            omega,
            fr,
            spin_len,
            lost: 0,
            ke: Vec::new(),
        })
    }

    /// The injection region once `released` kg are in: it rises with the bed.
    fn region_for(&self, released: f64) -> Region {
        fill_region(
            self.radius,
            self.length,
            released / (self.bulk * self.length),
            self.d,
            self.r_max,
        )
    }

    /// Steps to `t` in sample-interval chunks: moves the injection region up with the bed,
    /// removes grains that escaped the drum, records the kinetic energy.
    fn advance(&mut self, t: f64) -> Result<()> {
        let (radius, length, d) = (self.radius, self.length, self.d);
        let outside = move |p: &crate::sim::ParticleState| {
            let (x, y, z) = (
                p.position.x as f64,
                p.position.y as f64,
                p.position.z as f64,
            );
            x.hypot(z) > radius + 2.0 * d || y.abs() > 0.5 * length + 2.0 * d
        };
        while self.world.time() + 0.5 * self.world.dt() < t {
            if self.world.injecting() {
                let released = self
                    .world
                    .injectors()
                    .get(self.injector)
                    .map_or(0.0, |i| i.released_mass());
                let region = self.region_for(released);
                self.world.set_injector_region(self.injector, region);
            }
            self.world
                .run_until((self.world.time() + SAMPLE_INTERVAL_S).min(t))?;
            self.lost += self.world.remove_particles_where(outside);
            self.ke
                .push((self.world.time(), self.world.kinetic_energy()));
        }
        Ok(())
    }

    /// Injection and settling; the spin-up then starts as soon as the bulk is at rest, so the
    /// later stages move up (or down) with it.
    fn fill_and_settle(
        &mut self,
        opts: &RunOptions,
        table: &[Stage],
        warnings: &mut Vec<String>,
    ) -> Result<Spin> {
        common::dump(&self.world, opts, TestKind::Drum, "start")?;
        let settle = common::find(table, "settling");
        self.advance(settle.start)?;
        common::dump(&self.world, opts, TestKind::Drum, "filled")?;
        let v_rest = common::settle_speed(self.d) * opts.tuning.settle as f32;
        while self.world.time() < settle.end && !common::settled(&self.world, v_rest) {
            let t = self.world.time() + SAMPLE_INTERVAL_S;
            self.advance(t)?;
        }
        // Spin-up starts now: the later stages move up (or down) with it.
        let spin = common::find(table, "spin-up");
        let shift = self.world.time() - spin.start;
        if shift < -1e-9 {
            warnings.push(format!(
                "settled early: spin-up started at t = {:.2} s",
                self.world.time()
            ));
        } else if !common::settled(&self.world, v_rest) {
            warnings.push(format!(
                "bulk still moving at the end of settling (max speed {:.3} m/s)",
                self.world.max_speed()
            ));
        }
        let t_spin = spin.start + shift;
        let motion = drum_motion(self.omega, self.spin_len, t_spin);
        self.world.set_fixture_motion(self.shell, motion.clone());
        self.world.set_fixture_motion(self.end_walls, motion);
        common::dump(&self.world, opts, TestKind::Drum, "settled")?;
        Ok(Spin {
            omega: self.omega,
            spin_len: self.spin_len,
            t_spin,
            shift,
        })
    }

    /// Spin-up and transient: the bed turns with the drum until it avalanches at its static
    /// angle; the flow counts as steady once the table's transient is over and the drum has
    /// turned STEADY_TURN_DEG past the steepest surface seen (the first avalanche).
    fn reach_steady(&mut self, opts: &RunOptions, table: &[Stage], spin: &Spin) -> Result<Steady> {
        let transient = common::find(table, "transient");
        let t_transient = transient.end + spin.shift;
        // The longest the transient may last: the bed must avalanche by a half turn.
        let t_give_up = spin.t_spin + spin.spin_len + std::f64::consts::PI / spin.omega;
        let mut series: Vec<(f64, f64)> = Vec::new();
        let mut centroid: Vec<(f64, f64)> = Vec::new();
        let mut steepest = f64::NEG_INFINITY;
        let t_steady = loop {
            let t = self.world.time() + SAMPLE_INTERVAL_S;
            self.advance(t)?;
            let now = self.world.time();
            let pts = section(&self.world);
            if let Some(fit) = fit_surface(&pts, self.d) {
                series.push((now, fit.angle_deg));
                steepest = steepest.max(fit.angle_deg);
            }
            if let Some(a) = centroid_angle(&pts) {
                centroid.push((now, a));
            }
            if now >= t_transient - 1e-9
                && now >= spin.t_spin + spin.spin_len
                && spin.turned(now) >= steepest + STEADY_TURN_DEG
            {
                break now;
            } else if now > t_give_up {
                return Err(Error::Setup(format!(
                    "the bed in the drum did not reach a steady flow in half a turn (steepest \
                     surface {steepest:.1} deg): friction too high for this drum, or the bulk \
                     slips on the wall"
                )));
            }
        };
        common::dump(&self.world, opts, TestKind::Drum, "steady")?;
        Ok(Steady {
            series,
            centroid,
            steepest,
            t_steady,
        })
    }

    /// The measurement stage: samples the surface until `t_end`, or stops early once the
    /// batch-means standard error of the mean is below `target_se`.
    fn sample(
        &mut self,
        opts: &RunOptions,
        t_end: f64,
        target_se: f64,
        steady: &mut Steady,
    ) -> Result<Sampled> {
        let first = steady.series.len();
        let first_centroid = steady.centroid.len();
        let mut misses = 0usize;
        let mut last_fit = None;
        let mut stopped_early = None;
        while self.world.time() + 0.5 * self.world.dt() < t_end {
            let t = self.world.time() + SAMPLE_INTERVAL_S;
            self.advance(t)?;
            let pts = section(&self.world);
            if let Some(a) = centroid_angle(&pts) {
                steady.centroid.push((self.world.time(), a));
            }
            match fit_surface(&pts, self.d) {
                Some(fit) => {
                    steady.series.push((self.world.time(), fit.angle_deg));
                    last_fit = Some(fit);
                }
                None => misses += 1,
            }
            let angles: Vec<f64> = steady.series[first..].iter().map(|s| s.1).collect();
            if angles.len() >= MIN_SAMPLES {
                if let Some(se) = batch_standard_error(&angles, BATCHES) {
                    if se < target_se {
                        stopped_early = Some(se);
                        break;
                    }
                }
            }
        }
        common::dump(&self.world, opts, TestKind::Drum, "measured")?;
        Ok(Sampled {
            first,
            first_centroid,
            misses,
            last_fit,
            stopped_early,
        })
    }

    /// The run's warnings past the fill: when the flow was steady, how the measurement ended,
    /// the flow regime, and grains lost or samples without a surface.
    fn report_warnings(
        &self,
        warnings: &mut Vec<String>,
        spin: &Spin,
        steady: &Steady,
        sampled: &Sampled,
        reading: &Reading,
        target_se: f64,
    ) {
        let (fr, omega, t_steady) = (self.fr, self.omega, steady.t_steady);
        let regime = Regime::of(fr);
        warnings.push(format!(
            "steady flow from t = {t_steady:.2} s (drum turned {:.0} deg, steepest surface {:.1} deg)",
            spin.turned(t_steady),
            steady.steepest
        ));
        match sampled.stopped_early {
            Some(se) => warnings.push(format!(
                "angle determined at t = {:.2} s ({} samples, standard error {:.2} deg): \
                 measurement stopped early",
                self.world.time(),
                reading.angles.len(),
                se
            )),
            None => warnings.push(format!(
                "measurement ran its full stage ({} samples): standard error {:.2} deg, above the \
                 {target_se} deg aimed at",
                reading.angles.len(),
                reading.se
            )),
        }
        warnings.push(format!(
            "Froude number {fr:.2e} (omega {omega:.3} rad/s = {:.2} rpm, R {:.1} mm): {} regime",
            omega * 60.0 / std::f64::consts::TAU,
            self.radius * 1e3,
            regime.name()
        ));
        if regime != Regime::Rolling {
            warnings.push(format!(
                "the {} regime has no single flat surface: the dynamic angle of repose is defined \
                 for rolling flow ({:.1e} <= Fr < {:.1e})",
                regime.name(),
                REGIME_BOUNDS[0].0,
                REGIME_BOUNDS[1].0
            ));
        }
        if sampled.misses > 0 {
            warnings.push(format!(
                "{} sample(s) had no surface to fit",
                sampled.misses
            ));
        }
        if self.lost > 0 {
            warnings.push(format!(
                "{} particle(s) left the drum and were removed",
                self.lost
            ));
        }
    }

    /// The measurement record: the value and scatter, the trace (series, drum outline, last
    /// surface fit) and the drum's own JSON fields.
    fn into_measurement(
        self,
        cfg: &DrumConfig,
        opts: &RunOptions,
        started: Instant,
        warnings: Vec<String>,
        steady: Steady,
        reading: &Reading,
    ) -> Measurement {
        let (radius, fr, omega, t_steady) = (self.radius, self.fr, self.omega, steady.t_steady);
        let regime = Regime::of(fr);
        let n = 96;
        let circle: Vec<(f64, f64)> = (0..=n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                (radius * a.cos(), radius * a.sin())
            })
            .collect();
        let fit = &reading.fit;
        let trace = Trace {
            series: vec![
                ("dynamic angle".into(), steady.series),
                ("centroid angle".into(), steady.centroid),
                ("kinetic energy".into(), self.ke),
            ],
            event_time: Some(t_steady),
            side_view: section(&self.world),
            outlines: vec![("drum".into(), circle)],
            fit: Some(FitLine {
                a: fit.a,
                b: fit.b,
                label: format!("{:.1} deg (last sample)", fit.angle_deg),
            }),
            ..Trace::default()
        };
        let mut m = common::measurement(
            TestKind::Drum,
            reading.mean,
            reading.std,
            &self.world,
            started,
            opts,
            warnings,
            trace,
        );
        let extra = [
            ("froude", serde_json::json!(fr)),
            ("regime", serde_json::json!(regime.name())),
            ("rate_rad_s", serde_json::json!(omega)),
            ("drum_diameter_m", serde_json::json!(2.0 * radius)),
            ("drum_length_m", serde_json::json!(self.length)),
            ("fill", serde_json::json!(cfg.fill)),
            ("samples", serde_json::json!(reading.angles.len())),
            ("standard_error_deg", serde_json::json!(reading.se)),
            ("steady_from_s", serde_json::json!(t_steady)),
            (
                "centroid_angle_deg",
                serde_json::json!(reading.centroid_mean),
            ),
        ];
        m.extra
            .extend(extra.into_iter().map(|(k, v)| (k.to_string(), v)));
        m
    }
}

impl Sampled {
    /// The mean angle, its scatter and standard error; an error if too few samples had a
    /// surface to fit.
    fn read(&self, steady: &Steady, drum: &Drum, cfg: &DrumConfig) -> Result<Reading> {
        let angles: Vec<f64> = steady.series[self.first..].iter().map(|s| s.1).collect();
        let Some(fit) = self.last_fit.clone().filter(|_| angles.len() >= 3) else {
            return Err(Error::Setup(format!(
                "no free surface to fit in the drum: {} of {} samples had fewer than 4 surface \
                 bins (drum {:.1} diameters wide, {} particles)",
                self.misses,
                self.misses + angles.len(),
                cfg.diameter,
                drum.world.particle_count()
            )));
        };
        let (mean, std) = mean_std(&angles);
        let centroid_angles: Vec<f64> = steady.centroid[self.first_centroid..]
            .iter()
            .map(|s| s.1)
            .collect();
        let (centroid_mean, _) = mean_std(&centroid_angles);
        let se =
            batch_standard_error(&angles, BATCHES).unwrap_or(std / (angles.len() as f64).sqrt());
        Ok(Reading {
            angles,
            fit,
            mean,
            std,
            centroid_mean,
            se,
        })
    }
}

/// Height of the bed drop during filling: particles appear this many diameters above the bed.
pub const FILL_DROP_DIAMETERS: f64 = 3.5;

/// The injection region while filling a drum of `radius` and `length` whose bed covers `area`
/// of the cross-section (m^2): a slab two diameters thick, [`FILL_DROP_DIAMETERS`] above the
/// bed's level, as wide as the drum allows there (the balls of radius up to `r_max` stay inside).
pub fn fill_region(radius: f64, length: f64, area: f64, d: f64, r_max: f64) -> Region {
    let z_bed = bed_level(radius, area);
    let zc = (z_bed + FILL_DROP_DIAMETERS * d - d).min(radius - 2.0 * d - r_max);
    let z_far = (zc - d).abs().max((zc + d).abs());
    let inner = radius - r_max - 0.25 * d;
    let hx = (inner * inner - z_far * z_far).max(0.0).sqrt();
    Region {
        center: Vector::new(0.0, 0.0, zc as f32),
        half: Vector::new(hx as f32, (0.5 * length - r_max).max(0.0) as f32, d as f32),
    }
}

/// Height (from the drum axis) of a flat bed covering `area` of a circle of `radius`: solves
/// `R^2 acos(-z/R) + z sqrt(R^2 - z^2) = area` by bisection.
pub fn bed_level(radius: f64, area: f64) -> f64 {
    let r = radius;
    let below =
        |z: f64| r * r * (-z / r).clamp(-1.0, 1.0).acos() + z * (r * r - z * z).max(0.0).sqrt();
    let target = area.clamp(0.0, std::f64::consts::PI * r * r);
    let (mut lo, mut hi) = (-r, r);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if below(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The particles looking along the drum axis: circles `(x, z, r)`, m.
fn section(world: &World) -> Vec<(f64, f64, f64)> {
    world
        .particles()
        .map(|p| (p.position.x as f64, p.position.z as f64, p.radius as f64))
        .collect()
}

/// The fitted free surface of one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceFit {
    /// Angle against the horizontal, deg; positive when the surface falls towards +x (the bed
    /// rides up the -x wall of a drum turning positively about +y).
    pub angle_deg: f64,
    /// Left end of the fitted segment `(x, z)`, m.
    pub a: (f64, f64),
    /// Right end of the fitted segment `(x, z)`, m.
    pub b: (f64, f64),
    /// Number of bins fitted.
    pub bins: usize,
}

/// Fits the free surface of a bed seen along the drum axis, from circles `(x, z, r)` of
/// particles of mean diameter `d`: the top of the highest particle in each bin
/// [`BIN_DIAMETERS`] wide, and a Theil-Sen line through the bins in the central [`CENTRAL`] of
/// the bed's width. `None` if fewer than 4 bins are left.
pub fn fit_surface(circles: &[(f64, f64, f64)], d: f64) -> Option<SurfaceFit> {
    let w = BIN_DIAMETERS * d;
    if circles.is_empty() || w.is_nan() || w <= 0.0 {
        return None;
    }
    let x_min = circles.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    let x_max = circles
        .iter()
        .map(|c| c.0)
        .fold(f64::NEG_INFINITY, f64::max);
    if !(x_min.is_finite() && x_max.is_finite()) {
        return None;
    }
    let bins = ((x_max - x_min) / w).floor() as usize + 1;
    let mut top = vec![f64::NAN; bins];
    for &(x, z, r) in circles {
        let i = (((x - x_min) / w) as usize).min(bins - 1);
        if top[i].is_nan() || z + r > top[i] {
            top[i] = z + r;
        }
    }
    let margin = 0.5 * (1.0 - CENTRAL) * (x_max - x_min);
    let (lo, hi) = (x_min + margin, x_max - margin);
    let pts: Vec<(f64, f64)> = top
        .iter()
        .enumerate()
        .map(|(i, &z)| (x_min + (i as f64 + 0.5) * w, z))
        .filter(|&(x, z)| z.is_finite() && x >= lo && x <= hi)
        .collect();
    if pts.len() < 4 {
        return None;
    }
    let slope = super::repose::theil_sen(&pts);
    let mut icpt: Vec<f64> = pts.iter().map(|&(x, z)| z - slope * x).collect();
    icpt.sort_by(|a, b| a.total_cmp(b));
    let c = icpt[icpt.len() / 2];
    let (xa, xb) = (pts[0].0, pts[pts.len() - 1].0);
    Some(SurfaceFit {
        angle_deg: -slope.atan().to_degrees(),
        a: (xa, c + slope * xa),
        b: (xb, c + slope * xb),
        bins: pts.len(),
    })
}

/// The surface angle implied by the bed's centre of mass, deg, from circles `(x, z, r)` around
/// the drum axis: a flat chord cuts off a segment whose centroid lies on the chord's
/// perpendicular through the axis, so the surface is tilted by the angle between the downward
/// vertical and the line from the axis to the centroid (same sign as [`SurfaceFit::angle_deg`]).
/// A cross-check of the surface fit, insensitive to the roughness of the surface; it reads a
/// curved (cascading) surface as its mean tilt. `None` for an empty or centred bed.
pub fn centroid_angle(circles: &[(f64, f64, f64)]) -> Option<f64> {
    let (mut m, mut mx, mut mz) = (0.0, 0.0, 0.0);
    for &(x, z, r) in circles {
        let w = r * r * r;
        m += w;
        mx += w * x;
        mz += w * z;
    }
    if m.is_nan() || m <= 0.0 || mz >= 0.0 {
        return None;
    }
    Some((-mx).atan2(-mz).to_degrees())
}

/// Mean and sample standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// Standard error of the mean of a correlated series by batch means: the standard deviation of
/// the means of `batches` consecutive equal batches over `sqrt(batches)`. `None` if a batch
/// would hold fewer than 2 values.
pub fn batch_standard_error(v: &[f64], batches: usize) -> Option<f64> {
    let k = batches.max(2);
    let per = v.len() / k;
    if per < 2 {
        return None;
    }
    let means: Vec<f64> = v
        .chunks_exact(per)
        .take(k)
        .map(|c| c.iter().sum::<f64>() / per as f64)
        .collect();
    let (_, s) = mean_std(&means);
    Some(s / (k as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_tilted_bed_at_its_angle() {
        // A bed of unit-diameter balls in a drum of radius 10 below a 30 deg surface through the
        // centre, falling towards +x.
        let (r, t) = (10.0f64, 30f64.to_radians().tan());
        let mut c = Vec::new();
        for i in -20..=20 {
            for j in -20..=20 {
                let (x, z) = (i as f64 * 0.5, j as f64 * 0.5);
                if x.hypot(z) < r - 0.5 && z + 0.5 <= -t * x {
                    c.push((x, z, 0.5));
                }
            }
        }
        let fit = fit_surface(&c, 1.0).expect("fit");
        assert!((fit.angle_deg - 30.0).abs() < 1.5, "{}", fit.angle_deg);
        assert!(fit.a.1 > fit.b.1);
    }

    #[test]
    fn bed_level_inverts_the_segment_area() {
        let r = 2.0;
        let circle = std::f64::consts::PI * r * r;
        assert!(bed_level(r, 0.5 * circle).abs() < 1e-9);
        assert!((bed_level(r, 0.0) + r).abs() < 1e-9);
        assert!((bed_level(r, circle) - r).abs() < 1e-9);
        // 40 % fill, checked by integrating the chord width 2 sqrt(R^2 - s^2) up to the level.
        let z = bed_level(r, 0.4 * circle);
        let steps = 200_000;
        let h = (z + r) / steps as f64;
        let area: f64 = (0..steps)
            .map(|i| {
                let s = -r + (i as f64 + 0.5) * h;
                2.0 * (r * r - s * s).sqrt() * h
            })
            .sum();
        assert!((area / circle - 0.4).abs() < 1e-6, "{}", area / circle);
        assert!((z / r + 0.158).abs() < 1e-3, "{z}");
    }

    #[test]
    fn the_centroid_of_a_tilted_segment_gives_its_tilt() {
        // Grid points of a circular segment below a chord tilted 35 deg (falling towards +x).
        let (r, tilt) = (10.0f64, 35f64.to_radians());
        let n = (tilt.sin(), tilt.cos()); // upward normal of the surface
        let mut c = Vec::new();
        for i in -100..=100 {
            for j in -100..=100 {
                let (x, z) = (i as f64 * 0.1, j as f64 * 0.1);
                if x.hypot(z) < r && x * n.0 + z * n.1 < -0.2 * r {
                    c.push((x, z, 0.05));
                }
            }
        }
        let a = centroid_angle(&c).expect("a bed below the axis");
        assert!((a - 35.0).abs() < 0.5, "{a}");
        let fit = fit_surface(
            &c.iter().map(|&(x, z, _)| (x, z, 0.0)).collect::<Vec<_>>(),
            0.4,
        )
        .expect("fit");
        assert!((fit.angle_deg - 35.0).abs() < 1.0, "{}", fit.angle_deg);
    }

    #[test]
    fn batch_means_see_correlation() {
        // A slow drift: consecutive values are alike, so batch means vary more than i.i.d.
        let v: Vec<f64> = (0..100).map(|i| (i as f64 * 0.05).sin()).collect();
        let naive = mean_std(&v).1 / 10.0;
        let se = batch_standard_error(&v, 5).expect("enough");
        assert!(se > 2.0 * naive, "{se} vs {naive}");
    }
}
