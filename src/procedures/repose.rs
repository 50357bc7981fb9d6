//! Internal friction test: the poured angle of repose (stage 3).
//!
//! Particles fall through a cone (funnel) onto a flat plate. The cone starts with its opening
//! just above the plate and rises while the pile grows, so the pile builds up from below as in
//! the paper; the bulk then settles until it is at rest (not longer), and the angle is fitted
//! from the pile surface: the top height per radial and azimuthal bin, a Theil-Sen line over
//! the flank (between [`FLANK`] of the pile height) in each of [`SECTORS`] sectors. The value
//! is the mean over sectors, the scatter their standard deviation.
//!
//! | stage          | paper (s) | quick (s)  |
//! |----------------|-----------|------------|
//! | injection      | 0 - 7     | 0 - 1.5    |
//! | cone movement  | 5 - 15    | 0.75 - 2.25 |
//! | settling       | 7 - 18    | 1.5 - 4    |
//!
//! Sizing rules: opening at least 8 diameters wide, pile at least 15 diameters high at the
//! standard preset (the quick preset's pile is lower, and says so).
use super::common::{self, stage, Sizes, Stage};
use super::{Fidelity, Measurement, RunOptions, TestKind, Trace};
use crate::error::Result;
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion};
use crate::material::MaterialSpec;
use crate::sim::{GuardSettings, Pose, Region, SimSettings, Vector, World};
use std::time::Instant;

pub use crate::measure::pile::{fit_pile, theil_sen, PileFit, FLANK, SECTORS};

/// The stage table of a preset (times in s).
pub fn stages(f: Fidelity) -> [Stage; 3] {
    match f {
        Fidelity::Quick => [
            stage("injection", 0.0, 1.5),
            stage("cone movement", 0.75, 2.25),
            stage("settling", 1.5, 4.0),
        ],
        Fidelity::Standard | Fidelity::Precise => [
            stage("injection", 0.0, 7.0),
            stage("cone movement", 5.0, 15.0),
            stage("settling", 7.0, 18.0),
        ],
    }
}

/// Pile height aimed at, in diameters, for a preset.
pub fn pile_height(f: Fidelity) -> f64 {
    common::pick(f, (6.0, 15.0, 20.0))
}

/// Funnel geometry in diameters: (opening diameter, top diameter, height).
pub const FUNNEL: (f64, f64, f64) = (8.0, 20.0, 8.0);

/// Runs the internal friction test; returns the angle of repose, deg.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let started = Instant::now();
    let table = stages(opts.fidelity);
    let sz = Sizes::of(spec);
    let d = sz.d;
    let mut warnings = Vec::new();
    let plate = match super::surface_name(spec, opts) {
        Ok(name) => common::surface(spec, &name)?,
        Err(_) => {
            warnings
                .push("no surface in the spec: the plate is made of the particle material".into());
            common::grain_surface(spec)
        }
    };
    let (open_d, top_d, funnel_h) = (FUNNEL.0 * d, FUNNEL.1 * d, FUNNEL.2 * d);
    common::check_opening(&mut warnings, "cone opening", open_d, d);
    let h_pile = pile_height(opts.fidelity) * opts.tuning.size * d;
    // Pile volume for a nominal 30 deg cone, at a solid fraction of 0.6.
    let r_pile = h_pile / 30f64.to_radians().tan();
    let mass = std::f64::consts::PI / 3.0 * r_pile * r_pile * h_pile * 0.6 * spec.particle.density;
    let plate_r = 1.8 * r_pile + 4.0 * d;

    let z_open = 1.0 * d;
    let v_max = (2.0 * 9.81 * (funnel_h + 2.0 * d)).sqrt() + 0.3;
    let mut world = World::new(
        common::grain(spec),
        opts.tuning.sim(
            SimSettings::for_scene(sz.r_min, sz.r_max, v_max, h_pile / d),
            sz.r_min,
            v_max,
        ),
    );
    // Grains rolling off the plate are removed every 0.05 s once below it; the bounds leave them
    // room to fall meanwhile.
    let reach = (2.0 * plate_r + h_pile) as f32;
    world.set_guard(GuardSettings {
        bounds: Some(([-reach; 3], [reach; 3])),
        ..GuardSettings::default()
    });
    world.add_fixture(FixtureBuilder::new("plate", plate).parts(shapes::plate(
        (2.0 * plate_r) as f32,
        (2.0 * plate_r) as f32,
        d as f32,
    )))?;

    let cone = common::find(&table, "cone movement");
    let lift = h_pile + 2.0 * d;
    let funnel_motion = Motion::fixed().then(Curve::ramp(
        Vector::new(0.0, 0.0, lift as f32),
        cone.start,
        cone.end,
    ));
    let funnel = FixtureBuilder::new("cone", common::grain_surface(spec))
        .part(shapes::frustum_shell(
            (0.5 * open_d) as f32,
            (0.5 * top_d) as f32,
            funnel_h as f32,
            48,
        ))
        .pose(Pose::translation(0.0, 0.0, z_open as f32))
        .motion(funnel_motion.clone());
    world.add_fixture(funnel)?;

    let inj = common::find(&table, "injection");
    // A square inscribed in the funnel, a diameter below its rim; it rides up with the cone.
    let region_at = |t: f64| {
        let lifted = funnel_motion.displacement_at(t).translation.z as f64;
        let z = z_open + lifted + funnel_h - d;
        let r_here = 0.5 * open_d + (0.5 * top_d - 0.5 * open_d) * (funnel_h - d) / funnel_h;
        let half = (r_here / std::f64::consts::SQRT_2 - sz.r_max).max(sz.r_max) as f32;
        Region {
            center: Vector::new(0.0, 0.0, z as f32),
            half: Vector::new(half, half, 0.0),
        }
    };
    let injector = world.add_injector(common::injector(
        spec,
        &sz,
        region_at(0.0),
        inj,
        mass,
        opts.seed,
    ));

    let mut lost = 0;
    let mut ke = Vec::new();
    let mut advance = |world: &mut World, t: f64, lost: &mut usize| -> Result<()> {
        while world.time() + 0.5 * world.dt() < t {
            let next = (world.time() + 0.05).min(t);
            world.set_injector_region(injector, region_at(next));
            world.run_until(next)?;
            *lost += world.remove_particles_where(|p| (p.position.z as f64) < -2.0 * d);
            ke.push((world.time(), world.kinetic_energy()));
        }
        Ok(())
    };
    common::dump(&world, opts, TestKind::Repose, "start")?;
    advance(&mut world, inj.end.max(cone.end), &mut lost)?;
    common::dump(&world, opts, TestKind::Repose, "poured")?;
    let settle = common::find(&table, "settling");
    let v_rest = common::settle_speed(d) * opts.tuning.settle as f32;
    while world.time() < settle.end && !common::settled(&world, v_rest) {
        let t = world.time() + 0.1;
        advance(&mut world, t, &mut lost)?;
    }
    if world.time() < settle.end {
        warnings.push(format!(
            "pile at rest at t = {:.2} s: settling stopped early",
            world.time()
        ));
    } else {
        warnings.push(format!(
            "pile still moving at the end of settling (max speed {:.3} m/s)",
            world.max_speed()
        ));
    }
    common::dump(&world, opts, TestKind::Repose, "settled")?;
    if lost > 0 {
        warnings.push(format!("{lost} particle(s) rolled off the plate"));
    }

    let tops: Vec<(f64, f64, f64)> = world
        .particles()
        .map(|p| {
            (
                p.position.x as f64,
                p.position.y as f64,
                (p.position.z + p.radius) as f64,
            )
        })
        .collect();
    let fit = fit_pile(&tops, d)?;
    if fit.height < 15.0 * d && opts.fidelity != Fidelity::Quick {
        warnings.push(format!(
            "sizing rule: pile is {:.1} diameters high (at least 15 recommended)",
            fit.height / d
        ));
    }
    let mut trace = Trace {
        profile: fit.profile.clone(),
        ..Trace::default()
    };
    let slope = fit.angle_deg.to_radians().tan();
    let (x_top, x_foot) = (
        (fit.intercept - 0.9 * fit.height) / slope,
        fit.intercept / slope,
    );
    trace.fit = Some(super::FitLine {
        a: (x_top, 0.9 * fit.height),
        b: (x_foot, 0.0),
        label: format!("{:.1} deg", fit.angle_deg),
    });
    trace.series.push(("kinetic energy".into(), ke));
    trace.side_view = common::side_slab(&world, d);
    trace
        .outlines
        .push(("plate".into(), vec![(-plate_r, 0.0), (plate_r, 0.0)]));
    let zf = z_open + lift;
    for s in [-1.0, 1.0] {
        trace.outlines.push((
            if s > 0.0 { "cone" } else { "" }.into(),
            vec![(s * 0.5 * open_d, zf), (s * 0.5 * top_d, zf + funnel_h)],
        ));
    }
    Ok(common::measurement(
        TestKind::Repose,
        fit.angle_deg,
        fit.scatter_deg,
        &world,
        started,
        opts,
        warnings,
        trace,
    ))
}
