//! What every test shares: the stage table type, material-to-sim conversion, settling, dumps.
use super::{Fidelity, Measurement, RunOptions, TestKind, Trace};
use crate::error::Result;
use crate::fixture::Surface;
use crate::material::MaterialSpec;
use crate::sim::engine::Design;
use crate::sim::{mapping, Grain, Injector, Region, SimSettings, Stop, World};
use std::time::Instant;

/// One row of a test's stage table: a named interval of simulated time, s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage {
    /// Stage name as in the paper.
    pub name: &'static str,
    /// Start, s.
    pub start: f64,
    /// End, s.
    pub end: f64,
}

/// Shorthand for a stage row.
pub const fn stage(name: &'static str, start: f64, end: f64) -> Stage {
    Stage { name, start, end }
}

/// Finds a stage by name in a table.
pub fn find(table: &[Stage], name: &str) -> Stage {
    table
        .iter()
        .copied()
        .find(|s| s.name == name)
        .unwrap_or(Stage {
            name: "missing",
            start: 0.0,
            end: 0.0,
        })
}

/// Particle sizes of a spec: smallest, largest and mean radius, and the mean diameter, m.
#[derive(Clone, Copy, Debug)]
pub struct Sizes {
    /// Smallest radius.
    pub r_min: f64,
    /// Largest radius.
    pub r_max: f64,
    /// Mean radius.
    pub r_mean: f64,
    /// Mean diameter: the unit fixtures are scaled by.
    pub d: f64,
}

impl Sizes {
    /// The sizes of a spec.
    pub fn of(spec: &MaterialSpec) -> Self {
        let (r_min, r_max) = spec.particle.radius_range();
        let r_mean = 0.5 * (r_min + r_max);
        Self {
            r_min,
            r_max,
            r_mean,
            d: 2.0 * r_mean,
        }
    }

    /// Mass of a particle of mean radius, kg.
    pub fn mean_mass(&self, density: f64) -> f64 {
        density * 4.0 / 3.0 * std::f64::consts::PI * self.r_mean.powi(3)
    }
}

/// The rapier settings of a run designed for `design`: the spec's engine
/// ([`MaterialSpec::sim_settings`]), then the run's knobs.
pub fn settings(spec: &MaterialSpec, opts: &RunOptions, design: Design) -> SimSettings {
    opts.tuning.sim(
        spec.sim_settings(design),
        Sizes::of(spec).r_min,
        design.v_max,
    )
}

/// The grain of a spec.
pub fn grain(spec: &MaterialSpec) -> Grain {
    Grain::from_spec(&spec.particle)
}

/// The named surface of a spec as fixture contact properties.
pub fn surface(spec: &MaterialSpec, name: &str) -> Result<Surface> {
    let c = mapping::surface_pair(&spec.particle, spec.surface(name)?);
    Ok(Surface::new(c.friction, c.rolling_friction, c.restitution))
}

/// A wall made of the particle material itself, for fixtures whose surface is not under test.
pub fn grain_surface(spec: &MaterialSpec) -> Surface {
    let c = mapping::grain_pair(&spec.particle);
    Surface::new(c.friction, c.rolling_friction, c.restitution)
}

/// Whether the bulk is at rest: every particle slower than `v`, m/s.
pub fn settled(world: &World, v: f32) -> bool {
    world.max_speed() < v
}

/// The speed below which a bulk of diameter `d` counts as settled: 2 % of `sqrt(g d)`.
pub fn settle_speed(d: f64) -> f32 {
    (0.02 * (9.81 * d).sqrt()) as f32
}

/// Writes a snapshot at a stage boundary when the user asked for dumps.
pub fn dump(world: &World, opts: &RunOptions, test: TestKind, stage: &str) -> Result<()> {
    if let Some(dir) = &opts.dump_dir {
        let path = dir.join(format!(
            "{}_{:02}_{}.vtk",
            test.name(),
            (world.time() * 10.0).round() as u64,
            stage
        ));
        crate::sim::snapshot::write_vtk(world, &path)?;
    }
    Ok(())
}

/// Warns when a fixture dimension breaks the sizing rule (at least 8 diameters).
pub fn check_opening(warnings: &mut Vec<String>, what: &str, size: f64, d: f64) {
    if size < 8.0 * d - 1e-12 {
        warnings.push(format!(
            "sizing rule: {what} is {:.1} particle diameters (at least 8 recommended)",
            size / d
        ));
    }
}

/// Assembles the measurement record.
#[allow(clippy::too_many_arguments)]
pub fn measurement(
    test: TestKind,
    value: f64,
    scatter: f64,
    world: &World,
    started: Instant,
    opts: &RunOptions,
    warnings: Vec<String>,
    trace: Trace,
) -> Measurement {
    Measurement {
        test,
        value,
        unit: test.unit().to_string(),
        scatter,
        wall_s: started.elapsed().as_secs_f64(),
        sim_s: world.time(),
        particles: world.particle_count(),
        seed: opts.seed,
        fidelity: opts.fidelity,
        warnings,
        extra: Default::default(),
        rig: None,
        cost: super::Cost::of(world),
        trace,
    }
}

/// Picks the value of a `(quick, standard, precise)` triple.
pub fn pick<T: Copy>(f: Fidelity, values: (T, T, T)) -> T {
    match f {
        Fidelity::Quick => values.0,
        Fidelity::Standard => values.1,
        Fidelity::Precise => values.2,
    }
}

/// An injector releasing `mass` of the spec's particles into `region` evenly over `stage`.
pub fn injector(
    spec: &MaterialSpec,
    sz: &Sizes,
    region: Region,
    stage: Stage,
    mass: f64,
    seed: u64,
) -> Injector {
    let rate = mass / (stage.end - stage.start);
    Injector::new(
        region,
        rate,
        (sz.r_min as f32, sz.r_max as f32),
        spec.particle.density as f32,
        Stop::Mass(mass),
        seed,
    )
    .start_at(stage.start)
}

/// The particles in a slab one diameter either side of the plane `y = 0`, as side-view circles
/// `(x, z, r)`.
pub fn side_slab(world: &World, d: f64) -> Vec<(f64, f64, f64)> {
    world
        .particles()
        .filter(|p| p.position.y.abs() < p.radius + d as f32)
        .map(|p| (p.position.x as f64, p.position.z as f64, p.radius as f64))
        .collect()
}

/// Where a pour region riding `gap` above a heap's (or a bed's) apex has its centre, m: the
/// apex is the top of the highest grain centred below the region (a grain just placed is
/// centred inside it) that is not falling (slower than a fall of a quarter diameter).
pub fn ride_apex(world: &World, region: &Region, gap: f64, d: f64) -> f32 {
    let grains = world
        .particles()
        .map(|p| (p.position.z, p.radius, p.velocity.length()));
    riding_height(region.center.z - region.half.z, gap, d, grains)
}

/// Where a pour region riding `gap` above a heap's apex has its centre, m, for grains of mean
/// diameter `d` given as (height of the centre, radius, speed): the apex is the top of the
/// highest grain centred below `bottom` (the region's bottom) that is not falling (slower than
/// a fall of a quarter diameter).
pub fn riding_height(
    bottom: f32,
    gap: f64,
    d: f64,
    grains: impl Iterator<Item = (f32, f32, f32)>,
) -> f32 {
    let slow = (0.5 * 9.81 * d).sqrt() as f32;
    let apex = grains
        .filter(|&(z, _, v)| z < bottom && v < slow)
        .map(|(z, r, _)| z + r)
        .fold(0.0f32, f32::max);
    apex + (gap + d) as f32
}

/// Moves injector `injector`'s `region` up to centre height `z`, never down: a pour riding a
/// growing bed.
pub fn raise_region(world: &mut World, injector: usize, region: &mut Region, z: f32) {
    if z > region.center.z {
        region.center.z = z;
        world.set_injector_region(injector, *region);
    }
}
