//! Internal friction test: the poured angle of repose (stage 3).
//!
//! The heap is made on one of three rigs, the spec's `[rig.repose]` ([`ReposeRig`]); without
//! that section the preset picks its own ([`preset_rig`]: a fixed-base heap sized from the
//! target angle, [`preset_heap_height`]):
//!
//! - **lifted_funnel** (the paper): particles fall through a cone (funnel) onto a flat plate.
//!   The cone starts with its opening just above the plate and rises while the pile grows, so
//!   the pile builds up from below.
//! - **fixed_base** (ISO 4324-style): exactly `pour_count` grains are poured at `pour_rate`
//!   from a round region (`pour_radius`, centred `pour_height` above the base) onto a disc of
//!   `base_radius` with a rim of `rim_height`; grains that fall off the disc are removed. With
//!   `pour_gap` the region instead rides that far above the heap's apex (a funnel raised as the
//!   heap grows, at most to `pour_height`), so every grain lands after the same short fall. The
//!   heap is complete only once it has grown out to the rim ([`heap_completeness`]).
//! - **lifted_cylinder** (EDEM's kit, many labs): a cylinder of `pour_radius` standing on the
//!   base is filled with `pour_count` grains, they settle, and the cylinder is lifted at
//!   `lift_speed`; the heap forms on the base.
//!
//! The bulk then settles until it is at rest (not longer), and the angle is fitted from the pile
//! surface ([`crate::measure::pile`]): the top height per radial and azimuthal bin, a Theil-Sen
//! line over the flank (between [`FLANK`] of the pile height) in each of [`SECTORS`] sectors.
//! The value is the mean over sectors, the scatter their standard deviation. A heap whose top
//! is flat wider than the outlet or pour region, or that is lower than [`MIN_HEIGHT_D`]
//! diameters, has no angle: the run says so in its warnings.
//!
//! Lifted funnel:
//!
//! | stage          | paper (s) | quick (s)  |
//! |----------------|-----------|------------|
//! | injection      | 0 - 7     | 0 - 1.5    |
//! | cone movement  | 5 - 15    | 0.75 - 2.25 |
//! | settling       | 7 - 18    | 1.5 - 4    |
//!
//! Fixed base and lifted cylinder ([`poured_stages`]; durations, each stage after the one
//! before; a pour ends once its count is placed, a settling stage once the bulk is at rest):
//!
//! | stage              | standard (s)          | quick (s)             |
//! |--------------------|-----------------------|-----------------------|
//! | pour (fill)        | `pour_count / pour_rate` | same               |
//! | cylinder settling  | at most 2             | at most 1             |
//! | lift               | `lift / lift_speed`   | same                  |
//! | settling           | at most 11            | at most 2.5           |
//!
//! Sizing rules: a funnel opening at least 8 diameters wide, a funnel pile at least 15 diameters
//! high at the standard preset (the quick one is lower, and says so); a fixed-base heap is
//! sized by [`preset_heap_height`].
pub use super::common::riding_height;
use super::common::{self, ride_apex, stage, Sizes, Stage};
use super::{Fidelity, FitLine, Measurement, RunOptions, TestKind, Trace};
use crate::error::Result;
use crate::fixture::{shapes, BaseShape, Curve, FixtureBuilder, Motion, ReposeRig, Surface};
use crate::material::{
    MaterialSpec, ReposeMethod, ReposeReading, ReposeRigSpec, MIN_BASE_RADIUS_D,
};
use crate::sim::engine::Design;
use crate::sim::{FixtureId, GuardSettings, Injector, Pose, Region, Stop, Vector, World};
use serde_json::json;
use std::time::Instant;

pub use crate::measure::pile::{
    fit_pile, heap_completeness, theil_sen, HeapCompleteness, PileFit, FLANK, SECTORS,
};

/// A fixed-base heap poured until full is full once this fraction of the grains placed over
/// the last [`FULL_WINDOW_S`] has left the base (a growing heap keeps most of what it gets,
/// even of bouncy grains).
pub const FULL_SPILL: f64 = 0.75;

/// The window of [`FULL_SPILL`], s.
pub const FULL_WINDOW_S: f64 = 0.5;

/// Below this height, in diameters, a heap has no angle (its flank is a few grains long).
pub const MIN_HEIGHT_D: f64 = 8.0;

/// The stage table of a preset for the lifted funnel (times in s).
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

/// The nominal stage table of the poured rigs (fixed base, lifted cylinder) for a pour of
/// `pour_s` seconds and a lift of `lift_s` seconds (0 for the fixed base: no cylinder stages).
/// Settling stages are upper limits; the run moves on once the bulk is at rest.
pub fn poured_stages(f: Fidelity, pour_s: f64, lift_s: f64) -> Vec<Stage> {
    let (in_cylinder, settle) = common::pick(f, ((1.0, 2.5), (2.0, 11.0), (2.0, 11.0)));
    let mut t = pour_s;
    let mut table = vec![stage("pour", 0.0, t)];
    if lift_s > 0.0 {
        table.push(stage("cylinder settling", t, t + in_cylinder));
        t += in_cylinder;
        table.push(stage("lift", t, t + lift_s));
        t += lift_s;
    }
    table.push(stage("settling", t, t + settle));
    table
}

/// Pile height aimed at, in diameters, for a preset.
pub fn pile_height(f: Fidelity) -> f64 {
    common::pick(f, (6.0, 15.0, 20.0))
}

/// Funnel geometry in diameters: (opening diameter, top diameter, height).
pub const FUNNEL: (f64, f64, f64) = (8.0, 20.0, 8.0);

/// The highest rate a pour region of `radius` keeps up with at `speed` (grains of diameter
/// `d`), with room to spare: 60 % of a 30 % solid slab leaving at the pour speed. Faster, the
/// region is full and the pour lags.
pub fn pour_capacity(radius: f64, speed: f64, d: f64) -> f64 {
    0.6 * std::f64::consts::PI * radius * radius * 0.3 * speed / grain_volume(d)
}

/// Volume of a grain of diameter `d`, m^3.
fn grain_volume(d: f64) -> f64 {
    std::f64::consts::PI / 6.0 * d.powi(3)
}

/// How long a preset fills a lifted cylinder when the spec gives no `pour_rate`, s.
pub fn pour_time(f: Fidelity) -> f64 {
    common::pick(f, (2.0, 7.0, 7.0))
}

/// How fast a fixed-base heap's surface rises while it is poured, diameters per second (the
/// poured volume spread over the disc). A heap poured faster stands lower: shipped dry sand's
/// 8 d heap read 37.4 / 37.5 / 38.9 / 40.1 deg at 2.2 / 1.5 / 1.0 / 0.5 d/s, its 10 d heap
/// 37.3 at 1.4 d/s and 39.2 at 0.94 d/s. Pouring every heap at the same rise speed makes a
/// small heap and a large one comparable (a rate in grains per second pours the large heap
/// slower); 1 d/s is not the slow-pour limit, which costs more.
pub const POUR_RISE_D_PER_S: f64 = 1.0;

/// The fixed-base pour rate when the spec gives none, grains/s: the heap's surface rises
/// [`POUR_RISE_D_PER_S`] over a disc of `radius` (solid fraction 0.6, grains of diameter `d`).
pub fn heap_pour_rate(radius: f64, d: f64) -> f64 {
    POUR_RISE_D_PER_S * d * 0.6 * std::f64::consts::PI * radius * radius / grain_volume(d)
}

/// Height of the fixed-base heap a preset sizes its disc for, in diameters, at the target
/// angle. The preset pours with the region riding the apex ([`PRESET_POUR_GAP_D`]), until the
/// heap is full ([`HEADROOM_DEG`]), and reads the angle from the heap's height (ISO 4324):
/// shipped dry sand read 36.7 / 37.1 / 37.8 deg (seed means) at 6.75 / 9 / 11.25 d, seed SD
/// 0.8 deg at 6.75 d, for 27-46 / 220-290 / 880-900 s CPU a heap. The flank fit of the same
/// heaps rose 35.3 / 38.2 / 39.3 deg. Both presets pour at the same rise speed
/// ([`POUR_RISE_D_PER_S`]); quick then reads the standard heap +1.1 deg (dry sand, 39.3
/// against 38.2) and +1.0 deg (pellets, 32.3 against 31.3), seed SD 0.65 / 0.49 deg (3 seeds);
/// pouring each in a fixed time, dry sand's quick heap read 2.2 deg under the standard one.
/// docs/performance.md, "Repose presets".
pub fn preset_heap_height(f: Fidelity) -> f64 {
    common::pick(f, (8.0, 10.0, 12.5))
}

/// How much steeper than the spec's target a preset's fixed-base heap may stand, deg: its grain
/// count and pour height are sized for it.
pub const HEADROOM_DEG: f64 = 15.0;

/// Gap between the heap's apex and the bottom of the preset's pour region, in diameters: the
/// region rides up with the heap (a funnel raised as the heap grows), so every grain lands
/// after the same short fall whatever the heap's size.
pub const PRESET_POUR_GAP_D: f64 = 2.0;

/// The rig a preset uses when the spec has no `[rig.repose]`, for grains of mean diameter `d`
/// (largest `d_max`) and a heap expected at `angle_deg`: a fixed-base heap (ISO 4324-style) on
/// a disc sized so the heap stands [`preset_heap_height`] diameters high (the disc at least
/// [`MIN_BASE_RADIUS_D`] largest diameters in radius), poured from a region 6 diameters wide
/// that rides the apex, until the heap overflows the rim, read from its height. The paper's
/// lifted funnel is a spec's choice (`method = "lifted_funnel"`): its heap height follows the
/// funnel, not the material, and a small one ends flat-topped.
pub fn preset_rig(fidelity: Fidelity, d: f64, d_max: f64, angle_deg: f64) -> ReposeRigSpec {
    let h = preset_heap_height(fidelity) * d;
    // A steep or coarse material's disc still keeps the spec's sizing rule.
    let base = (h / angle_deg.to_radians().tan()).max(MIN_BASE_RADIUS_D * d_max);
    ReposeRigSpec {
        method: ReposeMethod::FixedBase,
        base_radius: Some(base),
        pour_radius: Some(3.0 * d),
        pour_gap: Some(PRESET_POUR_GAP_D * d),
        reading: Some(ReposeReading::Height),
        ..ReposeRigSpec::default()
    }
}

/// The rig a run builds: the spec's `[rig.repose]` (or the preset's), every dimension the
/// spec leaves out chosen from the particle size and the preset.
pub fn resolve_rig(spec: &MaterialSpec, opts: &RunOptions) -> ReposeRig {
    let sz = Sizes::of(spec);
    let d = sz.d;
    let f = opts.fidelity;
    let size = opts.tuning.size;
    let guess = spec.targets.angle_of_repose.unwrap_or(30.0);
    let given = spec.rig.repose.clone().unwrap_or_else(|| {
        let mut rig = preset_rig(f, d, 2.0 * sz.r_max, guess);
        rig.base_radius = rig.base_radius.map(|r| r * size);
        rig
    });
    let g = 9.81;
    let base = |r: Option<f64>| {
        if r.is_some() {
            BaseShape::Disc
        } else {
            BaseShape::SquarePlate
        }
    };
    // A grain's speed after falling two diameters: the pour region clears at about the rate.
    let pour_speed = given.pour_speed.unwrap_or((4.0 * g * d).sqrt());
    match given.method {
        ReposeMethod::LiftedFunnel => {
            let h_pile = pile_height(f) * size * d;
            let r_pile = h_pile / 30f64.to_radians().tan();
            let open_r = given.pour_radius.unwrap_or(0.5 * FUNNEL.0 * d);
            let scale = open_r / (0.5 * FUNNEL.0 * d);
            let cone = common::find(&stages(f), "cone movement");
            let lift = h_pile + 2.0 * d;
            ReposeRig {
                method: given.method,
                base: base(given.base_radius),
                base_radius: given.base_radius.unwrap_or(1.8 * r_pile + 4.0 * d),
                rim_height: given.rim_height.unwrap_or(0.0),
                pour_radius: open_r,
                pour_height: d,
                pour_rate: None,
                pour_count: None,
                until_full: false,
                pour_speed: None,
                pour_gap: None,
                reading: None,
                lift_speed: Some(lift / (cone.end - cone.start)),
                lift: Some(lift),
                wall_height: Some(FUNNEL.2 * d * scale),
                funnel_top_radius: Some(0.5 * FUNNEL.1 * d * scale),
            }
        }
        ReposeMethod::FixedBase => {
            let h = pile_height(f).max(MIN_HEIGHT_D) * size * d;
            let r = given.base_radius.unwrap_or(h / 25f64.to_radians().tan());
            let rim = given.rim_height.unwrap_or(d);
            // Enough for a heap steeper than expected, at a solid fraction of 0.6: the pour
            // ends once the heap is full, and one that runs out of grains first stands low
            // (dry sand aimed at 33 deg stands near 38; with 5 deg to spare the grains ran
            // out before the heap filled the disc).
            let steepest = (guess + HEADROOM_DEG).min(60.0).to_radians().tan();
            let count = given
                .pour_count
                .map(|n| n as usize)
                .unwrap_or_else(|| (1.15 * 2.0 * 0.6 * steepest * (r / d).powi(3)).ceil() as usize);
            let pour_height = given.pour_height.unwrap_or(r * steepest + rim + 4.0 * d);
            let pour_radius = given.pour_radius.unwrap_or(4.0 * 2.0 * sz.r_max);
            ReposeRig {
                method: given.method,
                base: BaseShape::Disc,
                base_radius: r,
                rim_height: rim,
                pour_radius,
                pour_height,
                pour_rate: Some(given.pour_rate.unwrap_or_else(|| {
                    heap_pour_rate(r, d).min(pour_capacity(pour_radius, pour_speed, d))
                })),
                pour_count: Some(count),
                until_full: given.pour_count.is_none(),
                pour_speed: Some(pour_speed),
                pour_gap: given.pour_gap,
                reading: Some(given.reading.unwrap_or_default()),
                lift_speed: None,
                lift: None,
                wall_height: None,
                funnel_top_radius: None,
            }
        }
        ReposeMethod::LiftedCylinder => {
            let h = pile_height(f).max(MIN_HEIGHT_D) * size * d;
            // A column twice as high as wide slumps to a heap about as high as its radius.
            let rc = given.pour_radius.unwrap_or(0.9 * h);
            let pour_height = given.pour_height.unwrap_or(2.0 * rc + 3.0 * d);
            let wall = given.cylinder_height.unwrap_or(pour_height + 2.0 * d);
            let fill = (pour_height - 3.0 * d).max(2.0 * d);
            let count = given
                .pour_count
                .map(|n| n as usize)
                .unwrap_or((3.6 * rc * rc * fill / d.powi(3)).ceil() as usize);
            // The heap's base at 20 deg (generous), from the poured volume.
            let volume = count as f64 * grain_volume(d) / 0.6;
            let r_heap =
                (3.0 * volume / (std::f64::consts::PI * 20f64.to_radians().tan())).powf(1.0 / 3.0);
            ReposeRig {
                method: given.method,
                base: base(given.base_radius),
                base_radius: given.base_radius.unwrap_or(1.5 * r_heap + 4.0 * d),
                rim_height: given.rim_height.unwrap_or(0.0),
                pour_radius: rc,
                pour_height,
                pour_rate: Some(given.pour_rate.unwrap_or(count as f64 / pour_time(f))),
                pour_count: Some(count),
                until_full: false,
                pour_speed: Some(pour_speed),
                pour_gap: None,
                reading: None,
                lift_speed: Some(given.lift_speed.unwrap_or(wall / 1.0)),
                lift: Some(wall + 2.0 * d),
                wall_height: Some(wall),
                funnel_top_radius: None,
            }
        }
    }
}

/// Runs the internal friction test; returns the angle of repose, deg.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let rig = resolve_rig(spec, opts);
    match rig.method {
        ReposeMethod::LiftedFunnel => run_funnel(spec, opts, &rig),
        ReposeMethod::FixedBase | ReposeMethod::LiftedCylinder => run_poured(spec, opts, &rig),
    }
}

/// The plate or base surface: the named (or first) surface, else the particle material.
fn base_surface(
    spec: &MaterialSpec,
    opts: &RunOptions,
    warnings: &mut Vec<String>,
) -> Result<Surface> {
    match super::surface_name(spec, opts) {
        Ok(name) => common::surface(spec, &name),
        Err(_) => {
            warnings
                .push("no surface in the spec: the plate is made of the particle material".into());
            Ok(common::grain_surface(spec))
        }
    }
}

/// What a heap's contacts are designed for, on `rig`. The funnel: a grain falling down the
/// funnel, under the pile's height. A pour: a grain that fell from the pour region (riding the
/// heap: the gap), under a 35 deg heap on the base or a full cylinder.
pub fn design(spec: &MaterialSpec, opts: &RunOptions, rig: &ReposeRig) -> Design {
    let d = Sizes::of(spec).d;
    if rig.method == ReposeMethod::LiftedFunnel {
        let funnel_h = rig.wall_height.unwrap_or(FUNNEL.2 * d);
        return Design {
            v_max: (2.0 * 9.81 * (funnel_h + 2.0 * d)).sqrt() + 0.3,
            // As the run sizes the pile, to the last bit.
            layers: pile_height(opts.fidelity) * opts.tuning.size * d / d,
        };
    }
    let pour_speed = rig.pour_speed.unwrap_or(0.0);
    let drop = rig
        .pour_gap
        .map_or(rig.pour_height, |g| g + 2.0 * d)
        .min(rig.pour_height);
    let column = if rig.method == ReposeMethod::LiftedCylinder {
        rig.pour_height
    } else {
        0.0
    };
    Design {
        v_max: (pour_speed * pour_speed + 2.0 * 9.81 * (drop + d)).sqrt() + 0.3,
        layers: (rig.base_radius * 35f64.to_radians().tan()).max(column) / d,
    }
}

/// The paper's rig: a funnel rising from the plate as the pile grows.
fn run_funnel(spec: &MaterialSpec, opts: &RunOptions, rig: &ReposeRig) -> Result<Measurement> {
    let started = Instant::now();
    let table = stages(opts.fidelity);
    let sz = Sizes::of(spec);
    let d = sz.d;
    let mut warnings = Vec::new();
    let plate = base_surface(spec, opts, &mut warnings)?;
    let open_d = 2.0 * rig.pour_radius;
    let top_d = 2.0 * rig.funnel_top_radius.unwrap_or(0.5 * FUNNEL.1 * d);
    let funnel_h = rig.wall_height.unwrap_or(FUNNEL.2 * d);
    common::check_opening(&mut warnings, "cone opening", open_d, d);
    let h_pile = pile_height(opts.fidelity) * opts.tuning.size * d;
    // Pile volume for a nominal 30 deg cone, at a solid fraction of 0.6.
    let r_pile = h_pile / 30f64.to_radians().tan();
    let mass = std::f64::consts::PI / 3.0 * r_pile * r_pile * h_pile * 0.6 * spec.particle.density;
    let plate_r = rig.base_radius;

    let z_open = rig.pour_height;
    let mut world = World::new(
        common::grain(spec),
        common::settings(spec, opts, design(spec, opts, rig)),
    );
    // Grains rolling off the plate are removed every 0.05 s once below it; the bounds leave them
    // room to fall meanwhile.
    let reach = (2.0 * plate_r + h_pile) as f32;
    world.set_guard(GuardSettings {
        bounds: Some(([-reach; 3], [reach; 3])),
        ..GuardSettings::default()
    });
    world.add_fixture(FixtureBuilder::new("plate", plate).parts(rig.base_parts(d)))?;

    let cone = common::find(&table, "cone movement");
    let lift = rig.lift.unwrap_or(h_pile + 2.0 * d);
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

    let mut pour = Pour::new(rig, d);
    common::dump(&world, opts, TestKind::Repose, "start")?;
    pour.advance(&mut world, inj.end.max(cone.end), &mut |w, next| {
        w.set_injector_region(injector, region_at(next))
    })?;
    common::dump(&world, opts, TestKind::Repose, "poured")?;
    let settle = common::find(&table, "settling");
    let v_rest = common::settle_speed(d) * opts.tuning.settle as f32;
    let at_rest = pour.settle(&mut world, settle.end, v_rest, &mut |w, next| {
        w.set_injector_region(injector, region_at(next))
    })?;
    settle_warning(&mut warnings, &world, at_rest);
    common::dump(&world, opts, TestKind::Repose, "settled")?;
    if pour.lost > 0 {
        warnings.push(format!("{} particle(s) rolled off the plate", pour.lost));
    }

    let tops = tops(&world);
    let fit = fit_pile(&tops, d)?;
    let mut trace = pile_trace(&world, &fit, rig, d, pour.ke);
    let zf = z_open + lift;
    for s in [-1.0, 1.0] {
        trace.outlines.push((
            if s > 0.0 { "cone" } else { "" }.into(),
            vec![(s * 0.5 * open_d, zf), (s * 0.5 * top_d, zf + funnel_h)],
        ));
    }
    pile_warnings(&mut warnings, &fit, rig, d, opts.fidelity, "funnel outlet");
    let mut m = common::measurement(
        TestKind::Repose,
        fit.angle_deg,
        fit.scatter_deg,
        &world,
        started,
        opts,
        warnings,
        trace,
    );
    pile_extra(&mut m, &fit, rig);
    Ok(m)
}

/// The fixed base and the lifted cylinder: a counted pour at a fixed height.
fn run_poured(spec: &MaterialSpec, opts: &RunOptions, rig: &ReposeRig) -> Result<Measurement> {
    let started = Instant::now();
    let sz = Sizes::of(spec);
    let d = sz.d;
    let mut warnings = Vec::new();
    let surface = base_surface(spec, opts, &mut warnings)?;
    let plan = PourPlan::of(rig);
    let table = poured_stages(
        opts.fidelity,
        plan.pour_s,
        if plan.cylinder {
            plan.lift / plan.lift_speed
        } else {
            0.0
        },
    );
    let what = if plan.cylinder {
        "cylinder"
    } else {
        "pour region"
    };
    if plan.cylinder {
        // A pour region has no walls to jam against; a cylinder's fill does.
        common::check_opening(&mut warnings, what, 2.0 * rig.pour_radius, 2.0 * sz.r_max);
    }

    let mut heap = PouredHeap::build(spec, opts, rig, &plan, &sz, surface)?;
    let mut pour = Pour::new(rig, d);
    let v_rest = common::settle_speed(d) * opts.tuning.settle as f32;
    let mut ends = serde_json::Map::new();
    common::dump(&heap.world, opts, TestKind::Repose, "start")?;
    let placed = heap.pour(&mut pour, rig, &plan, d, &mut warnings, &mut ends)?;
    common::dump(&heap.world, opts, TestKind::Repose, "poured")?;
    heap.lift_and_settle(
        &mut pour,
        opts,
        &table,
        &plan,
        v_rest,
        &mut warnings,
        &mut ends,
    )?;
    let world = &heap.world;

    let tops = tops(world);
    let fit = fit_pile(&tops, d)?;
    let mut trace = pile_trace(world, &fit, rig, d, pour.ke);
    rig_outline(&mut trace, rig, &plan, &heap.region, d);
    pile_warnings(&mut warnings, &fit, rig, d, opts.fidelity, what);
    let (heap_shape, from_height) = heap_reading(
        &mut warnings,
        &mut trace,
        &fit,
        &tops,
        rig,
        &plan,
        d,
        pour.lost,
    );
    let (value, scatter) = match (rig.reading, from_height) {
        (Some(ReposeReading::Height), Some(reading)) => reading,
        _ => (fit.angle_deg, fit.scatter_deg),
    };
    let mut m = common::measurement(
        TestKind::Repose,
        value,
        scatter,
        world,
        started,
        opts,
        warnings,
        trace,
    );
    pile_extra(&mut m, &fit, rig);
    m.extra
        .insert("flank_angle_deg".into(), json!(fit.angle_deg));
    m.extra.insert("poured".into(), json!(placed));
    m.extra
        .insert("on_base".into(), json!(world.particle_count()));
    m.extra.insert("spilled".into(), json!(pour.lost));
    for (k, v) in ends {
        m.extra.insert(k, v);
    }
    if let (Some(c), Some((angle, _))) = (heap_shape, from_height) {
        m.extra.insert("angle_from_height_deg".into(), json!(angle));
        m.extra.insert("reached_rim".into(), json!(c.complete));
        m.extra.insert("foot_radius_m".into(), json!(c.foot_radius));
        m.extra.insert("edge_sectors".into(), json!(c.edge_sectors));
    }
    Ok(m)
}

/// The numbers a counted pour runs by, the rig's or their defaults: one place, so the stage
/// table and the stages agree on them.
struct PourPlan {
    cylinder: bool,
    count: usize,
    /// Grains per second.
    rate: f64,
    /// Speed the grains leave the pour region at, m/s.
    pour_speed: f64,
    /// How far, m, and how fast, m/s, the cylinder is lifted.
    lift: f64,
    lift_speed: f64,
    /// Nominal length of the pour, s.
    pour_s: f64,
}

impl PourPlan {
    /// The rig's pour: an unset count is none, an unset rate 1 grain/s.
    fn of(rig: &ReposeRig) -> Self {
        let count = rig.pour_count.unwrap_or(0);
        let rate = rig.pour_rate.unwrap_or(1.0).max(f64::MIN_POSITIVE);
        Self {
            cylinder: rig.method == ReposeMethod::LiftedCylinder,
            count,
            rate,
            pour_speed: rig.pour_speed.unwrap_or(0.0),
            lift: rig.lift.unwrap_or(0.0),
            lift_speed: rig.lift_speed.unwrap_or(1.0),
            pour_s: count as f64 / rate,
        }
    }
}

/// A poured rig's world: the base, the cylinder if any, and the counted injector with its
/// region (which rides up with the heap when the rig has a pour gap).
struct PouredHeap {
    world: World,
    tube: Option<FixtureId>,
    region: Region,
    injector: usize,
}

impl PouredHeap {
    /// Builds the world: the base, the cylinder standing on it (lifted cylinder), and the
    /// injector that places the counted grains.
    fn build(
        spec: &MaterialSpec,
        opts: &RunOptions,
        rig: &ReposeRig,
        plan: &PourPlan,
        sz: &Sizes,
        surface: Surface,
    ) -> Result<Self> {
        let d = sz.d;
        let cylinder = plan.cylinder;
        let mut world = World::new(
            common::grain(spec),
            common::settings(spec, opts, design(spec, opts, rig)),
        );
        let reach =
            (2.0 * rig.base_radius + rig.pour_height + plan.lift + rig.wall_height.unwrap_or(0.0))
                as f32;
        world.set_guard(GuardSettings {
            bounds: Some(([-reach; 3], [reach; 3])),
            ..GuardSettings::default()
        });
        world.add_fixture(FixtureBuilder::new("base", surface).parts(rig.base_parts(d)))?;
        let tube = if cylinder {
            Some(
                world.add_fixture(
                    FixtureBuilder::new("cylinder", common::grain_surface(spec))
                        .parts(rig.cylinder_parts(d)),
                )?,
            )
        } else {
            None
        };
        // Inside the cylinder the grains keep a quarter diameter off its wall.
        let half = if cylinder {
            rig.pour_radius - 0.25 * d
        } else {
            rig.pour_radius
        } as f32;
        let mut region = Region {
            center: Vector::new(0.0, 0.0, rig.pour_height as f32),
            half: Vector::new(half, half, d as f32),
        };
        if let Some(gap) = rig.pour_gap {
            region.center.z = region.center.z.min((gap + d) as f32);
        }
        let injector = Injector::new(
            region,
            plan.rate * sz.mean_mass(spec.particle.density),
            (sz.r_min as f32, sz.r_max as f32),
            spec.particle.density as f32,
            Stop::Count(plan.count),
            opts.seed,
        )
        .round()
        .velocity(Vector::new(0.0, 0.0, -plan.pour_speed as f32));
        let injector = world.add_injector(injector);
        Ok(Self {
            world,
            tube,
            region,
            injector,
        })
    }

    /// The pour: steps until the count is placed, the heap is full (an `until_full` rig: most
    /// of what fell on it over [`FULL_WINDOW_S`] ran off), or three times the nominal time has
    /// passed. Records the pour's progress in `ends`; returns the grains placed.
    fn pour(
        &mut self,
        pour: &mut Pour,
        rig: &ReposeRig,
        plan: &PourPlan,
        d: f64,
        warnings: &mut Vec<String>,
        ends: &mut serde_json::Map<String, serde_json::Value>,
    ) -> Result<usize> {
        let (count, pour_s) = (plan.count, plan.pour_s);
        let (world, region, injector) = (&mut self.world, &mut self.region, self.injector);
        // The pour ends once the count is placed; a region that cannot clear fast enough makes
        // it lag, up to three times the nominal time.
        let cap = 3.0 * pour_s + 1.0;
        let released = |w: &World| w.injectors().get(injector).map_or(0, |i| i.released());
        // (time, placed, lost) after each chunk: a full heap spills what falls on it.
        let mut history: Vec<(f64, usize, usize)> = Vec::new();
        let mut full = false;
        while world.injecting() && world.time() < cap {
            let t = world.time() + 0.05;
            if let Some(gap) = rig.pour_gap {
                let z = ride_apex(world, region, gap, d).min(rig.pour_height as f32);
                common::raise_region(world, injector, region, z);
            }
            pour.advance(world, t, &mut |_, _| {})?;
            let now = (world.time(), released(world), pour.lost);
            if rig.until_full && heap_spills(&history, now) {
                full = true;
                break;
            }
            history.push(now);
        }
        let placed = released(world);
        if full {
            world.clear_injectors();
        } else if placed < count {
            warnings.push(format!(
                "pour: only {placed} of {count} grains placed in {:.1} s (the pour region was \
                 full): lower pour_rate or raise pour_speed",
                world.time()
            ));
        } else if world.time() > 1.2 * pour_s + 0.1 {
            warnings.push(format!(
                "pour: took {:.2} s instead of {pour_s:.2} s (the pour region was often full)",
                world.time()
            ));
        }
        // The pour's progress every 0.25 s, [time s, grains placed, grains lost]: when the heap
        // filled up, and how much of what fell on it ran off.
        let progress: Vec<[f64; 3]> = history
            .iter()
            .step_by(5)
            .map(|&(t, placed, lost)| [t, placed as f64, lost as f64])
            .collect();
        ends.insert("pour_progress".into(), json!(progress));
        ends.insert("pour_end_s".into(), json!(world.time()));
        ends.insert("pour_ended_full".into(), json!(full));
        Ok(placed)
    }

    /// The lifted cylinder's fill settles and the cylinder is lifted; then the heap settles
    /// until it is at rest (each settling stage its table length at most).
    #[allow(clippy::too_many_arguments)]
    fn lift_and_settle(
        &mut self,
        pour: &mut Pour,
        opts: &RunOptions,
        table: &[Stage],
        plan: &PourPlan,
        v_rest: f32,
        warnings: &mut Vec<String>,
        ends: &mut serde_json::Map<String, serde_json::Value>,
    ) -> Result<()> {
        let world = &mut self.world;
        let mut t_stage = world.time();
        if let Some(tube) = self.tube {
            let limit = duration(table, "cylinder settling");
            if !pour.settle(world, t_stage + limit, v_rest, &mut |_, _| {})? {
                warnings.push(format!(
                    "the fill was still moving when the cylinder was lifted (max speed {:.3} m/s)",
                    world.max_speed()
                ));
            }
            let t0 = world.time();
            let t1 = t0 + plan.lift / plan.lift_speed;
            world.set_fixture_motion(
                tube,
                Motion::fixed().then(Curve::ramp(Vector::new(0.0, 0.0, plan.lift as f32), t0, t1)),
            );
            ends.insert("lift_start_s".into(), json!(t0));
            pour.advance(world, t1, &mut |_, _| {})?;
            common::dump(world, opts, TestKind::Repose, "lifted")?;
            t_stage = world.time();
        }
        let at_rest = pour.settle(
            world,
            t_stage + duration(table, "settling"),
            v_rest,
            &mut |_, _| {},
        )?;
        settle_warning(warnings, world, at_rest);
        common::dump(world, opts, TestKind::Repose, "settled")?;
        Ok(())
    }
}

/// Draws what the grains came from: the lifted cylinder where it ended, or the pour region
/// where it ended (riding the apex, it rose with the heap).
fn rig_outline(trace: &mut Trace, rig: &ReposeRig, plan: &PourPlan, region: &Region, d: f64) {
    if plan.cylinder {
        let (r, z0) = (rig.pour_radius, plan.lift);
        let h = rig.wall_height.unwrap_or(0.0);
        for s in [-1.0, 1.0] {
            trace.outlines.push((
                if s > 0.0 { "cylinder (lifted)" } else { "" }.into(),
                vec![(s * r, z0), (s * r, z0 + h)],
            ));
        }
    } else {
        let (r, z) = (rig.pour_radius, region.center.z as f64);
        trace.outlines.push((
            "pour region".into(),
            vec![
                (-r, z - d),
                (r, z - d),
                (r, z + d),
                (-r, z + d),
                (-r, z - d),
            ],
        ));
    }
}

/// A fixed-base heap's own reading: whether it grew out to the rim (warned if not: it is then
/// not the fixed-base angle) and ISO 4324's angle from its height, drawn in the trace. `None`
/// for the lifted cylinder, whose heap has no rim to reach.
#[allow(clippy::too_many_arguments)]
fn heap_reading(
    warnings: &mut Vec<String>,
    trace: &mut Trace,
    fit: &PileFit,
    tops: &[(f64, f64, f64)],
    rig: &ReposeRig,
    plan: &PourPlan,
    d: f64,
    lost: usize,
) -> (Option<HeapCompleteness>, Option<(f64, f64)>) {
    let cylinder = plan.cylinder;
    if !cylinder && fit.height > rig.pour_height - 2.0 * d {
        warnings.push(format!(
            "the heap ({:.3} m) reached the pour region ({:.3} m): pour from higher up",
            fit.height, rig.pour_height
        ));
    }
    let heap =
        (!cylinder).then(|| heap_completeness(fit, tops, rig.base_radius, rig.rim_height, d, lost));
    match &heap {
        Some(c) if !c.complete => warnings.push(format!(
            "heap incomplete: it did not grow out to the rim (flank foot at {:.3} m of {:.3} m, \
             grains at the edge in {} of {SECTORS} sectors, {} spilled): the angle is not the \
             fixed-base angle of repose; pour more grains",
            c.foot_radius, rig.base_radius, c.edge_sectors, c.spilled
        )),
        _ => {
            if lost > 0 {
                warnings.push(format!("{lost} particle(s) fell off the base"));
            }
        }
    }
    let from_height = heap.as_ref().map(|_| height_angle(fit, rig));
    if let Some((angle, _)) = from_height {
        // ISO 4324's cone: from the top of the heap to the rim.
        trace.outlines.push((
            format!("height reading {angle:.1} deg"),
            vec![(0.0, fit.height), (rig.base_radius, rig.rim_height)],
        ));
    }
    (heap, from_height)
}

/// ISO 4324's reading of a heap on a full disc, deg: `atan((height - rim) / base_radius)` from
/// its highest grain, with the spread of the same reading from each sector's highest grain.
fn height_angle(fit: &PileFit, rig: &ReposeRig) -> (f64, f64) {
    let angle = |h: f64| {
        ((h - rig.rim_height).max(0.0) / rig.base_radius)
            .atan()
            .to_degrees()
    };
    let sectors: Vec<f64> = fit.sector_heights.iter().map(|&h| angle(h)).collect();
    let n = sectors.len() as f64;
    let mean = sectors.iter().sum::<f64>() / n.max(1.0);
    let sd = (sectors.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    (angle(fit.height), sd)
}

/// The length of a stage of a table, s.
fn duration(table: &[Stage], name: &str) -> f64 {
    let s = common::find(table, name);
    s.end - s.start
}

/// Whether a heap poured until full is full at `now` (time s, grains placed, grains lost), from
/// the pour's `history` of the same: [`FULL_SPILL`] of the grains placed over the last
/// [`FULL_WINDOW_S`] have left the base.
pub fn heap_spills(history: &[(f64, usize, usize)], now: (f64, usize, usize)) -> bool {
    let Some(&(_, placed0, lost0)) = history
        .iter()
        .rev()
        .find(|h| h.0 <= now.0 - FULL_WINDOW_S + 1e-9)
    else {
        return false;
    };
    let (placed, lost) = (now.1 - placed0, now.2.saturating_sub(lost0));
    placed > 0 && lost as f64 >= FULL_SPILL * placed as f64
}

/// Stepping in 0.05 s chunks, removing the grains that left the base (fell below it, or were
/// thrown sideways past its edge: neither comes back), recording the kinetic energy.
struct Pour {
    floor: f32,
    /// Horizontal distance from the axis beyond which a grain has left the base.
    outside: f32,
    lost: usize,
    ke: Vec<(f64, f64)>,
}

impl Pour {
    fn new(rig: &ReposeRig, d: f64) -> Self {
        // The far corner of a square plate, or the disc's edge, plus two diameters.
        let corner = match rig.base {
            BaseShape::Disc => rig.base_radius,
            BaseShape::SquarePlate => std::f64::consts::SQRT_2 * rig.base_radius,
        };
        Self {
            floor: (-2.0 * d) as f32,
            outside: (corner + 2.0 * d) as f32,
            lost: 0,
            ke: Vec::new(),
        }
    }

    /// Steps to `t`; `each` runs before every chunk with the chunk's end time.
    fn advance(
        &mut self,
        world: &mut World,
        t: f64,
        each: &mut dyn FnMut(&mut World, f64),
    ) -> Result<()> {
        while world.time() + 0.5 * world.dt() < t {
            let next = (world.time() + 0.05).min(t);
            each(world, next);
            world.run_until(next)?;
            let (floor, outside) = (self.floor, self.outside);
            self.lost += world.remove_particles_where(|p| {
                p.position.z < floor || p.position.x.hypot(p.position.y) > outside
            });
            self.ke.push((world.time(), world.kinetic_energy()));
        }
        Ok(())
    }

    /// Steps in 0.1 s chunks until the bulk is slower than `v_rest` or `until`; returns
    /// whether it came to rest.
    fn settle(
        &mut self,
        world: &mut World,
        until: f64,
        v_rest: f32,
        each: &mut dyn FnMut(&mut World, f64),
    ) -> Result<bool> {
        while world.time() < until && !common::settled(world, v_rest) {
            let t = world.time() + 0.1;
            self.advance(world, t, each)?;
        }
        Ok(world.time() < until)
    }
}

/// The settling stage's warning: stopped early at rest, or still moving at its end.
fn settle_warning(warnings: &mut Vec<String>, world: &World, at_rest: bool) {
    if at_rest {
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
}

/// The tops `(x, y, z_top)` of every particle.
fn tops(world: &World) -> Vec<(f64, f64, f64)> {
    world
        .particles()
        .map(|p| {
            (
                p.position.x as f64,
                p.position.y as f64,
                (p.position.z + p.radius) as f64,
            )
        })
        .collect()
}

/// The profile, fitted line, side view and base outline of a fitted pile.
fn pile_trace(world: &World, fit: &PileFit, rig: &ReposeRig, d: f64, ke: Vec<(f64, f64)>) -> Trace {
    let mut trace = Trace {
        profile: fit.profile.clone(),
        ..Trace::default()
    };
    let slope = fit.angle_deg.to_radians().tan();
    let (x_top, x_foot) = (
        (fit.intercept - 0.9 * fit.height) / slope,
        fit.intercept / slope,
    );
    trace.fit = Some(FitLine {
        a: (x_top, 0.9 * fit.height),
        b: (x_foot, 0.0),
        label: format!("{:.1} deg", fit.angle_deg),
    });
    trace.series.push(("kinetic energy".into(), ke));
    trace.side_view = common::side_slab(world, d);
    let name = match rig.base {
        BaseShape::Disc if rig.rim_height > 0.0 => "base (disc and rim)",
        BaseShape::Disc => "base (disc)",
        BaseShape::SquarePlate => "plate",
    };
    trace.outlines.push((name.into(), rig.base_outline()));
    trace
}

/// The warnings every rig's pile gets: a flat top wider than the `opening` (the funnel outlet
/// or pour region), a heap too low to have an angle, the paper's 15 d sizing rule.
fn pile_warnings(
    warnings: &mut Vec<String>,
    fit: &PileFit,
    rig: &ReposeRig,
    d: f64,
    f: Fidelity,
    opening: &str,
) {
    // A heap poured on a disc is rounded where the grains land, a diameter or two beyond the
    // pour region; it may span a third of the base before the flank is too short to fit.
    let (allowed, what) = match rig.base {
        BaseShape::Disc => {
            let allowed = (rig.pour_radius + 2.0 * d).max(rig.base_radius / 3.0);
            (allowed, format!("the {opening} and its landing zone"))
        }
        BaseShape::SquarePlate => (rig.pour_radius, format!("the {opening}")),
    };
    if fit.plateau_radius > allowed {
        warnings.push(format!(
            "flat top: the heap's top is flat over {:.1} diameters, wider than {what} \
             ({:.1} diameters): its flank is short, the angle unreliable",
            2.0 * fit.plateau_radius / d,
            2.0 * allowed / d
        ));
    }
    if fit.height < MIN_HEIGHT_D * d {
        warnings.push(format!(
            "no angle: the heap is {:.1} diameters high (below {MIN_HEIGHT_D}): its flank is a \
             few grains long",
            fit.height / d
        ));
    } else if fit.height < 15.0 * d
        && f != Fidelity::Quick
        && rig.method == ReposeMethod::LiftedFunnel
    {
        warnings.push(format!(
            "sizing rule: pile is {:.1} diameters high (at least 15 recommended)",
            fit.height / d
        ));
    }
}

/// The rig and the heap's shape in the measurement's JSON.
fn pile_extra(m: &mut Measurement, fit: &PileFit, rig: &ReposeRig) {
    m.rig = Some(rig.to_json());
    m.extra.insert("heap_height_m".into(), json!(fit.height));
    m.extra
        .insert("plateau_width_m".into(), json!(2.0 * fit.plateau_radius));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::RigSpec;

    const BEADS: &str = r#"
name = "beads"
[particle]
radius = 0.0025
density = 2500.0
youngs_modulus = 5.0e6
poisson_ratio = 0.22
restitution = 0.5
friction = 0.5
rolling_friction = 0.1
"#;

    fn spec_with(rig: Option<ReposeRigSpec>) -> MaterialSpec {
        let mut s = MaterialSpec::from_toml_str(BEADS, "<beads>", &[]).expect("valid");
        s.rig = RigSpec {
            repose: rig,
            ..RigSpec::default()
        };
        s
    }

    /// The resolved rig written back as a spec section, for the spec's own validation.
    fn as_spec(r: &ReposeRig) -> ReposeRigSpec {
        let cyl = r.method == ReposeMethod::LiftedCylinder;
        ReposeRigSpec {
            method: r.method,
            base_radius: (r.base == BaseShape::Disc).then_some(r.base_radius),
            rim_height: Some(r.rim_height),
            pour_radius: Some(r.pour_radius),
            pour_height: Some(r.pour_height),
            pour_rate: r.pour_rate,
            pour_count: r.pour_count.map(|n| n as u64),
            pour_speed: r.pour_speed,
            pour_gap: r.pour_gap,
            reading: r.reading,
            lift_speed: r.lift_speed.filter(|_| cyl),
            cylinder_height: r.wall_height.filter(|_| cyl),
        }
    }

    #[test]
    fn without_a_rig_section_a_preset_pours_a_heap_of_its_height_at_the_target_angle() {
        let d = 0.005;
        for (fidelity, height_d) in [(Fidelity::Quick, 8.0), (Fidelity::Standard, 10.0)] {
            for target in [22.0f64, 33.0] {
                let mut spec = spec_with(None);
                spec.targets.angle_of_repose = Some(target);
                let opts = RunOptions {
                    fidelity,
                    ..RunOptions::default()
                };
                let rig = resolve_rig(&spec, &opts);
                assert_eq!(rig.method, ReposeMethod::FixedBase);
                assert_eq!(rig.base, BaseShape::Disc);
                // A heap at the target angle on this disc stands `height_d` diameters high.
                let h = rig.base_radius * target.to_radians().tan() / d;
                assert!((h - height_d).abs() < 1e-9, "{fidelity:?} {target}: {h} d");
                assert!((rig.pour_radius - 3.0 * d).abs() < 1e-12);
                assert!((rig.rim_height - d).abs() < 1e-12);
                assert!(rig.until_full, "a preset pours until the heap is full");
                // ISO 4324's reading, from the heap's height.
                assert_eq!(rig.reading, Some(ReposeReading::Height));
                // The pour region rides the heap's apex.
                assert!((rig.pour_gap.expect("gap") - PRESET_POUR_GAP_D * d).abs() < 1e-12);
                // Enough grains for a heap steeper by the headroom (solid fraction 0.6).
                let tan = (target + HEADROOM_DEG).min(60.0).to_radians().tan();
                let cone = 1.2 * tan * (rig.base_radius / d).powi(3);
                assert!(rig.pour_count.expect("count") as f64 >= cone, "{rig:?}");
                // Poured no faster than the region clears, and otherwise so that the heap's
                // surface rises at the same speed on every disc (here the 22 deg discs are
                // wide enough for the region to cap the rate).
                let capacity = pour_capacity(rig.pour_radius, rig.pour_speed.expect("v"), d);
                let rate = rig.pour_rate.expect("rate");
                assert!(rate <= capacity + 1e-9);
                let disc = 0.6 * std::f64::consts::PI * rig.base_radius.powi(2);
                let rise = rate * grain_volume(d) / disc / d;
                let capped = (rate - capacity).abs() < 1e-9;
                assert_eq!(
                    capped,
                    target < 30.0,
                    "{fidelity:?} {target}: {rate} grains/s"
                );
                if !capped {
                    assert!((rise - POUR_RISE_D_PER_S).abs() < 1e-9, "{rise} d/s");
                }
                spec_with(Some(as_spec(&rig)))
                    .validate()
                    .expect("valid rig");
            }
        }
        // A steep material's disc keeps the sizing rule instead of the heap height.
        let mut spec = spec_with(None);
        spec.targets.angle_of_repose = Some(50.0);
        let rig = resolve_rig(&spec, &RunOptions::default());
        assert!(
            (rig.base_radius - MIN_BASE_RADIUS_D * d).abs() < 1e-12,
            "{rig:?}"
        );
        spec_with(Some(as_spec(&rig)))
            .validate()
            .expect("valid rig");
        // A spec's own count is poured exactly.
        let given = ReposeRigSpec {
            method: ReposeMethod::FixedBase,
            pour_count: Some(500),
            ..Default::default()
        };
        let rig = resolve_rig(&spec_with(Some(given)), &RunOptions::default());
        assert_eq!(rig.pour_count, Some(500));
        assert!(!rig.until_full);
    }

    #[test]
    fn a_riding_pour_region_stays_the_gap_above_the_highest_grain_that_is_not_falling() {
        let d = 0.0025;
        let spec = spec_with(None);
        let mut world = World::new(
            common::grain(&spec),
            crate::sim::SimSettings::for_scene(0.5 * d, 0.5 * d, 1.0, 4.0),
        );
        let region = Region {
            center: Vector::new(0.0, 0.0, 0.1),
            half: Vector::new(0.01, 0.01, d as f32),
        };
        let r = (0.5 * d) as f32;
        // A resting column three grains high, and a grain falling below the region.
        for k in 0..3 {
            world.add_particle(Vector::new(0.0, 0.0, r + k as f32 * 2.0 * r), r);
        }
        world.add_particle_with_velocity(
            Vector::new(0.005, 0.0, 0.05),
            r,
            Vector::new(0.0, 0.0, -0.5),
        );
        let apex = 6.0 * r;
        let z = ride_apex(&world, &region, 2.0 * d, d);
        assert!((z - (apex + 3.0 * d as f32)).abs() < 1e-6, "{z}");
        // Nothing on the base yet: the region sits the gap above the base.
        let empty = World::new(
            common::grain(&spec),
            crate::sim::SimSettings::for_scene(r as f64, r as f64, 1.0, 4.0),
        );
        assert!((ride_apex(&empty, &region, 2.0 * d, d) - 3.0 * d as f32).abs() < 1e-6);
    }

    #[test]
    fn the_dimensions_a_preset_chooses_pass_the_specs_own_checks() {
        for method in [ReposeMethod::FixedBase, ReposeMethod::LiftedCylinder] {
            for fidelity in [Fidelity::Quick, Fidelity::Standard] {
                let given = ReposeRigSpec {
                    method,
                    ..Default::default()
                };
                let opts = RunOptions {
                    fidelity,
                    ..RunOptions::default()
                };
                let rig = resolve_rig(&spec_with(Some(given)), &opts);
                let back = spec_with(Some(as_spec(&rig)));
                back.validate()
                    .unwrap_or_else(|e| panic!("{method:?} {fidelity:?}: {e} ({rig:?})"));
                assert!(rig.pour_count.expect("count") >= 100, "{rig:?}");
            }
        }
        // What the spec gives is what the run builds.
        let given = ReposeRigSpec {
            method: ReposeMethod::FixedBase,
            base_radius: Some(0.075),
            pour_count: Some(5000),
            ..Default::default()
        };
        let rig = resolve_rig(&spec_with(Some(given)), &RunOptions::default());
        assert_eq!((rig.base_radius, rig.pour_count), (0.075, Some(5000)));
    }
}
