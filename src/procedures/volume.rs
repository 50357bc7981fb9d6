//! Volume test: bulk density (Jensen, Fraser & Laird 2014, stage 1).
//!
//! A box is filled by injection while it vibrates gently (to minimise the energy state, not to
//! compact), from above the rim once the floor is cushioned ([`FLOOR_CUSHION_D`]), the bulk
//! settles, a kinematic scraper levels it at the rim (riding over a grain it
//! would crush, [`SQUEEZE_PASS`]), and the bulk density is the mass inside the box over the box
//! volume. Spheres cut by the rim count with the volume of the part below it (sphere minus
//! spherical cap), exactly.
//!
//! | stage      | paper (s) | quick (s) |
//! |------------|-----------|-----------|
//! | injection  | 0 - 2     | 0 - 1     |
//! | vibration  | 0 - 2.5   | 0 - 1.2   |
//! | settling   | 2 - 3     | 1 - 1.6   |
//! | scraping   | 3 - 10    | 1.6 - 3.1 |
//!
//! Settling ends early once every particle is slower than [`common::settle_speed`].
use super::common::{self, stage, Sizes, Stage};
use super::{Fidelity, Measurement, RunOptions, TestKind, Trace};
use crate::error::Result;
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion, Surface};
use crate::material::MaterialSpec;
use crate::sim::engine::Design;
use crate::sim::{FixtureId, GuardSettings, ParticleId, Pose, Region, Vector, World};
use std::collections::BTreeMap;
use std::time::Instant;

/// The stage table of a preset (times in s).
pub fn stages(f: Fidelity) -> [Stage; 4] {
    match f {
        Fidelity::Quick => [
            stage("injection", 0.0, 1.0),
            stage("vibration", 0.0, 1.2),
            stage("settling", 1.0, 1.6),
            stage("scraping", 1.6, 3.1),
        ],
        Fidelity::Standard | Fidelity::Precise => [
            stage("injection", 0.0, 2.0),
            stage("vibration", 0.0, 2.5),
            stage("settling", 2.0, 3.0),
            stage("scraping", 3.0, 10.0),
        ],
    }
}

/// Box inner width and height in particle diameters for a preset.
pub fn box_size(f: Fidelity) -> (f64, f64) {
    common::pick(f, ((8.0, 6.0), (10.0, 8.0), (14.0, 10.0)))
}

/// Height of the scraper's lower edge above the rim, in largest radii (a size distribution's
/// big grains poke up furthest; measured from the smallest radius, the edge pinched a 1.5 mm
/// sand grain to 51 % of the 1 mm radius). A grain lying wholly above the rim has its centre a
/// radius above it, so the edge meets it below the centre and pushes it off. A grain poking up from the rim layer is met above its centre and pressed
/// down into the bulk: the lower the edge, the more such grains. At the rim itself grains were
/// crushed between the kinematic blade and the bed; at 0.8 radii a grain was left lying on
/// the rim.
pub const SCRAPER_EDGE_RADII: f64 = 0.5;

/// Overlap, in smallest radii, at which the scraper rides over a grain it squeezes into the
/// bulk: the grain stays where it is and the blade passes through it. The blade is kinematic
/// and the bed under a pinched grain cannot give, so the overlap grew until the guard's 50 %
/// halted the fill (dry sand: 8 of 12 quick fills halted at least once). Each grain ridden
/// over is counted in the run's warnings.
pub const SQUEEZE_PASS: f64 = 0.3;

/// Height of the pour region above the rim, in diameters.
pub const POUR_HEIGHT_D: f64 = 3.0;

/// The floor's first layers are poured from low: the pour region rides [`POUR_GAP_D`] above
/// the bulk until it has released this many diameters of the box at a loose packing, then
/// pours from [`POUR_HEIGHT_D`] above the rim. Poured from there from the start, the first
/// grains fell 9 diameters onto the bare floor and landed at 1.5 m/s: at a game's soft
/// contacts (rapier's defaults, 1/90 s) they sank 52-58 % of a radius into it and halted 2 of
/// 16 quick fills of the game sand. Later grains land on a bed that gives. The rest of the
/// fill pours from a fixed height above the rim, as a loose bulk density is poured into a cup.
pub const FLOOR_CUSHION_D: f64 = 2.0;

/// Gap between the cushion's pour region and the top of the bulk below it, in diameters.
pub const POUR_GAP_D: f64 = 2.0;

/// Solid fraction of a loose packing, for the injected mass.
const LOOSE_PACKING: f64 = 0.62;

/// Scatter of the bulk density between quick fills, relative: the largest SD of 16 quick fills
/// of each shipped material (0.55-0.8 %, the game sand's the largest). A calibration takes at
/// least the fills this scatter needs: the first three's own scatter can be luckily small (dry
/// sand's read 0.1 %).
pub const FILL_SCATTER: f64 = 0.008;

/// The contacts of a poured bed are designed for this many times its depth: the fill stands
/// above the box's rim before the scrape, and a poured bed is loaded deeper while it lands.
pub const CONTACT_DESIGN_DEPTH: f64 = 1.3;

/// Vibration during filling: amplitude in diameters and frequency, Hz (peak acceleration
/// `A omega^2 = 0.3 g` for 5 mm grains: gentle, below lift-off).
const VIBRATION: (f64, f64) = (0.05, 25.0);

/// What the box's contacts are designed for: a grain dropped from above the filled box, under
/// the box's depth (times [`CONTACT_DESIGN_DEPTH`]).
pub fn design(spec: &MaterialSpec, opts: &RunOptions) -> Design {
    let d = Sizes::of(spec).d;
    let hn = box_size(opts.fidelity).1 * opts.tuning.size;
    Design {
        v_max: (2.0 * 9.81 * (hn * d + 3.0 * d)).sqrt() + 0.3,
        layers: hn * CONTACT_DESIGN_DEPTH,
    }
}

/// Runs the volume test and returns the bulk density, kg/m^3.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let started = Instant::now();
    let table = stages(opts.fidelity);
    let sz = Sizes::of(spec);
    let (wn, hn) = box_size(opts.fidelity);
    let (wn, hn) = (wn * opts.tuning.size, hn * opts.tuning.size);
    let (w, h, d) = (wn * sz.d, hn * sz.d, sz.d);
    let mut warnings = Vec::new();
    common::check_opening(&mut warnings, "box width", w, d);

    let drop = h + POUR_HEIGHT_D * d;
    let settings = common::settings(spec, opts, design(spec, opts));
    let mut world = World::new(common::grain(spec), settings);
    world.set_guard(GuardSettings {
        bounds: Some((
            [-(5.0 * w) as f32; 3],
            [(5.0 * w) as f32, (5.0 * w) as f32, (drop + 10.0 * d) as f32],
        )),
        ..GuardSettings::default()
    });
    // Particles scraped over the rim are removed (below) long before they reach the bounds.
    let walls = match super::surface_name(spec, opts) {
        Ok(name) => common::surface(spec, &name)?,
        Err(_) => common::grain_surface(spec),
    };
    let vib = common::find(&table, "vibration");
    let motion = Motion::fixed().then(Curve::sine(
        Vector::Z,
        (VIBRATION.0 * d) as f32,
        VIBRATION.1 as f32,
        vib.start,
        vib.end,
    ));
    world.add_fixture(
        FixtureBuilder::new("box", walls)
            .parts(shapes::open_box(w as f32, w as f32, h as f32, d as f32))
            .motion(motion),
    )?;

    // Inject 25 % more than a loose packing fills.
    let inj = common::find(&table, "injection");
    let layer_mass = LOOSE_PACKING * w * w * d * spec.particle.density;
    let fill_mass = 1.25 * hn * layer_mass;
    let mut region = Region {
        center: Vector::new(0.0, 0.0, drop as f32),
        half: Vector::new(
            (0.5 * w - sz.r_max) as f32,
            (0.5 * w - sz.r_max) as f32,
            0.0,
        ),
    };
    region.center.z = common::ride_apex(&world, &region, POUR_GAP_D * d, d).min(drop as f32);
    let injector = world.add_injector(
        common::injector(spec, &sz, region, inj, fill_mass, opts.seed)
            .velocity(Vector::new(0.0, 0.0, -0.3)),
    );

    let mut fill = Fill {
        half: 0.5 * w,
        d,
        h,
        volume: w * w * h,
        pour: Some(Pour {
            injector,
            region,
            top: drop as f32,
            cushion: FLOOR_CUSHION_D * layer_mass,
        }),
        blade: None,
        pass_depth: (SQUEEZE_PASS * sz.r_min) as f32,
        limit: world.guard().max_overlap_fraction * sz.r_min as f32,
        pressed: BTreeMap::new(),
        lost: 0,
        passed: 0,
        trace: Trace::default(),
    };
    let half = fill.half;
    fill.trace.series.push(("bulk density".into(), Vec::new()));

    common::dump(&world, opts, TestKind::Volume, "start")?;
    let settle = common::find(&table, "settling");
    fill.step_to(&mut world, settle.start.max(vib.end))?;
    common::dump(&world, opts, TestKind::Volume, "filled")?;
    // Settling: until at rest, at most to the table's end.
    let v_rest = common::settle_speed(d) * opts.tuning.settle as f32;
    while world.time() < settle.end && !common::settled(&world, v_rest) {
        let t = world.time() + 0.05;
        fill.step_to(&mut world, t)?;
    }
    if world.time() < settle.end {
        warnings.push(format!("settled early at t = {:.2} s", world.time()));
    }
    common::dump(&world, opts, TestKind::Volume, "settled")?;

    // Scraping: a blade whose lower edge runs [`SCRAPER_EDGE_RADII`] above the rim sweeps across
    // the box and stops one diameter short of the far wall (running into it pinched grains
    // between the blade and the wall top). It stays there: lifted, it let the heap piled
    // against its face roll back onto the levelled surface. The heap in the strip ahead of it
    // counts like any grain, by its volume below the rim.
    let scrape = common::find(&table, "scraping");
    let t0 = world.time();
    let duration = scrape.end - scrape.start;
    let blade_half = Vector::new((0.5 * d) as f32, (half + 2.0 * d) as f32, (4.0 * d) as f32);
    let (x_start, x_stop) = (-half - 2.5 * d, half - 1.5 * d);
    let edge = h + SCRAPER_EDGE_RADII * sz.r_max;
    // The blade resists no rolling: grains it meets must roll away over the bed, and with the
    // wall's rolling friction (0.45) a grain pinched under its edge was crushed to 51 % of a
    // radius instead (quick preset, 1 cm beads).
    let blade_surface = Surface {
        rolling_friction: 0.0,
        ..walls
    };
    let blade = FixtureBuilder::new("scraper", blade_surface)
        .parts([shapes::cuboid(
            Vector::new(0.0, 0.0, blade_half.z),
            blade_half,
        )])
        .pose(Pose::translation(x_start as f32, 0.0, edge as f32))
        .motion(Motion::fixed().then(Curve::ramp(
            Vector::new((x_stop - x_start) as f32, 0.0, 0.0),
            t0,
            t0 + 0.85 * duration,
        )));
    fill.blade = Some(world.add_fixture(blade)?);
    fill.step_to(&mut world, t0 + duration)?;
    common::dump(&world, opts, TestKind::Volume, "scraped")?;

    let Fill {
        lost,
        passed,
        volume,
        mut trace,
        ..
    } = fill;
    if lost > 0 {
        warnings.push(format!(
            "{lost} particle(s) left the box (bounced out while filling, or scraped off)"
        ));
    }
    if passed > 0 {
        warnings.push(format!(
            "the scraper rode over {passed} grain(s) it squeezed into the bulk"
        ));
    }
    // Grains wholly above the rim over the levelled part of the opening (behind the blade).
    let swept = (x_stop - 0.5 * d) as f32;
    let above = world
        .particles()
        .filter(|p| {
            let over = p.position.x < swept && (p.position.y as f64).abs() < half;
            over && (p.position.z - p.radius) as f64 > h + 1e-4
        })
        .count();
    if above > 0 {
        warnings.push(format!(
            "{above} particle(s) lie entirely above the rim after scraping"
        ));
    }
    let density = mass_inside(&world, h) / volume;
    trace.side_view = common::side_slab(&world, d);
    trace.outlines.push((
        "box".into(),
        vec![(-half, h), (-half, 0.0), (half, 0.0), (half, h)],
    ));
    Ok(common::measurement(
        TestKind::Volume,
        density,
        0.0,
        &world,
        started,
        opts,
        warnings,
        trace,
    ))
}

/// A fill's bookkeeping while it steps: the grains lost over the walls, the grains the
/// scraper rode over, and the density trace.
struct Fill {
    half: f64,
    d: f64,
    h: f64,
    volume: f64,
    /// The pour, while it rides the bulk.
    pour: Option<Pour>,
    /// The scraper, once it sweeps.
    blade: Option<FixtureId>,
    /// Overlap at which the blade rides over a grain it squeezes, m.
    pass_depth: f32,
    /// The guard's deepest allowed overlap, m.
    limit: f32,
    /// How deep each grain the blade touched at the last step was pressed, m.
    pressed: BTreeMap<ParticleId, f32>,
    lost: usize,
    passed: usize,
    trace: Trace,
}

/// The fill's pour region while it cushions the floor: riding [`POUR_GAP_D`] above the bulk
/// until `cushion` kg are released, then at `top`.
#[derive(Clone, Copy)]
struct Pour {
    injector: usize,
    region: Region,
    top: f32,
    cushion: f64,
}

impl Fill {
    /// Steps to `t`, tracing the density every 0.02 s.
    fn step_to(&mut self, world: &mut World, t: f64) -> Result<()> {
        let (half, d, h) = (self.half, self.d, self.h);
        while world.time() + 0.5 * world.dt() < t {
            let next = (world.time() + 0.02).min(t);
            self.raise_pour(world);
            match self.blade {
                None => world.run_until(next)?,
                // Checked every step: at a game's step a squeeze deepens a fifth of a radius in one.
                Some(blade) => {
                    while world.time() + 0.5 * world.dt() < next {
                        world.step()?;
                        self.ride_over_squeezed(world, blade);
                    }
                }
            }
            // A particle outside the footprint below the rim has left the box for good.
            self.lost += world.remove_particles_where(|p| {
                (p.position.x.abs() as f64 > half + d || p.position.y.abs() as f64 > half + d)
                    && (p.position.z as f64) < h
            });
            self.trace.series[0]
                .1
                .push((world.time(), mass_inside(world, h) / self.volume));
        }
        Ok(())
    }

    /// Raises the pour region with the bulk (never lowers it) until the floor is cushioned,
    /// then moves it to its height above the rim for the rest of the fill.
    fn raise_pour(&mut self, world: &mut World) {
        let Some(mut pour) = self.pour else {
            return;
        };
        let released = world
            .injectors()
            .get(pour.injector)
            .map_or(f64::INFINITY, |i| i.released_mass());
        let cushioned = released >= pour.cushion;
        let z = if cushioned {
            pour.top
        } else {
            common::ride_apex(world, &pour.region, POUR_GAP_D * self.d, self.d).min(pour.top)
        };
        common::raise_region(world, pour.injector, &mut pour.region, z);
        self.pour = (!cushioned).then_some(pour);
    }

    /// Rides over the grains the blade squeezes: pressed deeper than [`SQUEEZE_PASS`], or
    /// deepening fast enough to pass the guard's limit by the next check (at a game's 1/90 s
    /// the blade moves a fifth of a radius a step, and a squeeze jumped from under 30 % to
    /// 53 % in one).
    fn ride_over_squeezed(&mut self, world: &mut World, blade: FixtureId) {
        let pressed = world.pressed_by(blade);
        for &(id, depth) in &pressed {
            // A grain the blade did not touch at the last step was pressed from nothing.
            let before = self.pressed.get(&id).copied().unwrap_or(0.0);
            let next = depth + 2.0 * (depth - before).max(0.0);
            if depth > self.pass_depth || next > self.limit {
                world.let_pass_through(blade, id);
                self.passed += 1;
            }
        }
        self.pressed = pressed.into_iter().collect();
    }
}

/// Mass of the particles below height `h`, counting a sphere cut by the plane `z = h` with the
/// volume of its part below it.
pub fn mass_inside(world: &World, h: f64) -> f64 {
    let rho = world.grain().density as f64;
    world
        .particles()
        .map(|p| rho * volume_below(p.position.z as f64, p.radius as f64, h))
        .sum()
}

/// Volume of a sphere of radius `r` centred at height `z` that lies below the plane `z = h`.
pub fn volume_below(z: f64, r: f64, h: f64) -> f64 {
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    // Height of the cap above the plane, clipped to [0, 2r].
    let cap = ((z + r) - h).clamp(0.0, 2.0 * r);
    sphere - std::f64::consts::PI * cap * cap * (3.0 * r - cap) / 3.0
}

#[cfg(test)]
mod tests {
    use super::volume_below;

    #[test]
    fn cut_spheres_count_by_the_volume_below_the_rim() {
        let r = 1.0;
        let full = 4.0 / 3.0 * std::f64::consts::PI;
        assert!((volume_below(0.0, r, 5.0) - full).abs() < 1e-12);
        assert!((volume_below(0.0, r, 0.0) - full / 2.0).abs() < 1e-12);
        assert!(volume_below(0.0, r, -2.0).abs() < 1e-12);
    }
}
