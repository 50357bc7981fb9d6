//! Surface friction test: the chute angle at which the bulk starts to slide (stage 2).
//!
//! Particles are gated at the closed end of a long narrow chute whose floor and side walls are
//! the surface under test; they settle under a gentle sine vibration (to minimise the energy
//! state, not to pack), the gate lifts, the bulk settles again, and the chute tips slowly about
//! its open end. The onset is decided by the bulk: the median displacement of the particles
//! along the chute, relative to the chute, so one particle rolling away does not trigger it.
//! Once the median has moved half a diameter the slide is certain and the test stops; the onset
//! is the angle at which the median first moved [`ONSET_DIAMETERS`].
//!
//! | stage           | paper (s) | quick (s) |
//! |-----------------|-----------|-----------|
//! | injection       | 0 - 1     | 0 - 0.6   |
//! | vibration       | 0 - 2     | 0 - 0.8   |
//! | settling        | 1 - 3     | 0.6 - 1.2 |
//! | gate movement   | 3 - 5     | 1.2 - 1.6 |
//! | second settling | 3 - 10    | 1.2 - 2.0 |
//! | surface tipping | 10 - 20   | 2.0 - end |
use super::common::{self, stage, Sizes, Stage};
use super::{Fidelity, Measurement, RunOptions, TestKind, Trace};
use crate::error::{Error, Result};
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion, Part, Surface};
use crate::material::{MaterialSpec, MAX_POUR_COUNT, MIN_CHUTE_RUNOUT_D};
use crate::sim::engine::Design;
use crate::sim::{FixtureId, GuardSettings, ParticleId, Pose, Region, Vector, World};
use std::collections::HashMap;
use std::time::Instant;

/// Median displacement along the chute, in diameters, that marks the onset.
pub const ONSET_DIAMETERS: f64 = 0.2;
/// Median displacement, in diameters, at which the slide is certain and the test stops.
pub const CONFIRM_DIAMETERS: f64 = 0.5;
/// The paper's vibration amplitude during filling and settling, m (at 10 Hz).
pub const VIBRATION_M: f64 = 0.002;
/// Steepest angle tried before giving up, deg.
pub const MAX_ANGLE_DEG: f64 = 75.0;

/// The stage table of a preset (times in s; tipping runs until the onset is found).
pub fn stages(f: Fidelity) -> [Stage; 6] {
    match f {
        Fidelity::Quick => [
            stage("injection", 0.0, 0.6),
            stage("vibration", 0.0, 0.8),
            stage("settling", 0.6, 1.2),
            stage("gate movement", 1.2, 1.6),
            stage("second settling", 1.2, 2.0),
            stage("surface tipping", 2.0, f64::INFINITY),
        ],
        Fidelity::Standard | Fidelity::Precise => [
            stage("injection", 0.0, 1.0),
            stage("vibration", 0.0, 2.0),
            stage("settling", 1.0, 3.0),
            stage("gate movement", 3.0, 5.0),
            stage("second settling", 3.0, 10.0),
            stage("surface tipping", 10.0, f64::INFINITY),
        ],
    }
}

/// Tipping rate of a preset, deg/s (the paper tips over 10 s).
pub fn tipping_rate_deg(f: Fidelity) -> f64 {
    common::pick(f, (6.0, 3.0, 1.5))
}

/// Chute geometry of a preset in mean diameters: (length, width, gated length, layer depth); a
/// spec's `[rig.slide]` replaces any of them ([`resolve_chute`]).
///
/// The rule the chute is chosen by: a slide point needs a standard error of its onset (the
/// calibration asks a third of the tolerance), so what a bed costs is its CPU times the seeds
/// that standard error takes, `cpu_per_bed * (SD / SE)^2`, SD the onset's scatter between
/// seeds; the quietest bed is not the cheapest one. Measured at the quick preset
/// (docs/slide-bed.md, `validation/slide_bed.sh`; calibrated dry sand on steel and wheat on
/// plywood, 8-16 seeds a bed):
/// - the plan (length, width, gated length) is no lever in the range measured (6-16 d wide,
///   18-48 d long): 1.6x the grains in a wider or longer bed cost 1.8-2x the CPU and scattered
///   0.55-0.62 of the preset's SD; 0.6x the width or length halved the CPU and scattered
///   1.25-1.35x. Every such cost was 0.6-0.95 of the preset's, inside what 8-10 seeds resolve
///   (a 95 % interval of about x/ 3). The quick plan, 30 x 10 d gated at 12 d, is kept;
///   narrower than 8 d breaks the sizing rule.
/// - the depth is: a 1.5 d bed costs 0.37-0.44 of the 2.5 d bed's CPU (fewer grains, softer
///   contacts) and scattered no more (dry sand SD 1.25 against 1.49 deg, wheat 0.72 against
///   1.05, 16 seeds each): 0.29 and 0.18 of the preset's cost (95 %: 0.11-0.81, 0.06-0.48); a
///   4 d bed cost 1.8x. So the quick bed is 1.5 d deep (slide physics version 5): 2.3-2.7x
///   cheaper from the CPU alone, 3.4x and 5.7x as measured. It slides 1.2-2.2 deg later than the
///   2.5 d bed (more of it slides on the surface as a block), so a calibration on it finds a
///   lower surface friction; the shipped materials were recalibrated on it.
pub fn chute_size(f: Fidelity) -> (f64, f64, f64, f64) {
    common::pick(
        f,
        (
            (30.0, 10.0, 12.0, 1.5),
            (40.0, 12.0, 16.0, 3.0),
            (60.0, 16.0, 24.0, 3.0),
        ),
    )
}

/// The chute a run builds, m.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Chute {
    /// Floor length, closed end to open end.
    pub length: f64,
    /// Width between the side walls.
    pub width: f64,
    /// Closed end to gate: the length of the bed poured behind it.
    pub gated_length: f64,
    /// Depth of the bed poured behind the gate.
    pub depth: f64,
}

/// The chute a run builds: the spec's `[rig.slide]`, every key it leaves out the preset's
/// ([`chute_size`] times the mean diameter). The size knob (`--knob size=F`) scales the preset's
/// plan (length, width, gated length), not the bed's depth, nor a length the spec gives.
pub fn resolve_chute(spec: &MaterialSpec, opts: &RunOptions) -> Result<Chute> {
    let sz = Sizes::of(spec);
    let d = sz.d;
    let (ln, wn, gn, hn) = chute_size(opts.fidelity);
    let k = opts.tuning.size;
    let given = spec.rig.slide.clone().unwrap_or_default();
    let chute = Chute {
        length: given.length.unwrap_or(ln * k * d),
        width: given.width.unwrap_or(wn * k * d),
        gated_length: given.gated_length.unwrap_or(gn * k * d),
        depth: given.depth.unwrap_or(hn * d),
    };
    // The spec's own validation checks a length against a gated length it also gives; here
    // one of the two may be the preset's.
    let d_max = 2.0 * sz.r_max;
    let shortest = chute.gated_length + MIN_CHUTE_RUNOUT_D * d_max;
    if chute.length < shortest {
        let (field, value) = match given.length {
            Some(l) => ("rig.slide.length", l),
            None => ("rig.slide.gated_length", chute.gated_length),
        };
        return Err(Error::Invalid {
            field: field.into(),
            value: format!("{value}"),
            allowed: format!(
                "the chute ({} m long) must exceed the gated length ({} m) by at least \
                 {MIN_CHUTE_RUNOUT_D} particle diameters ({} m): room for the bed to spread",
                chute.length,
                chute.gated_length,
                MIN_CHUTE_RUNOUT_D * d_max
            ),
        });
    }
    let grains = 0.6 * chute.gated_length * chute.width * chute.depth
        / (std::f64::consts::PI / 6.0 * d.powi(3));
    if grains > MAX_POUR_COUNT as f64 {
        return Err(Error::Invalid {
            field: "rig.slide".into(),
            value: format!(
                "a bed of {} x {} x {} m (gated length x width x depth)",
                chute.gated_length, chute.width, chute.depth
            ),
            allowed: format!("at most {MAX_POUR_COUNT} grains (this bed holds about {grains:.0})"),
        });
    }
    Ok(chute)
}

/// What the chute's contacts are designed for: a grain dropped two diameters onto the bed,
/// under the bed's depth.
pub fn design(spec: &MaterialSpec, chute: &Chute) -> Design {
    let d = Sizes::of(spec).d;
    Design {
        v_max: (2.0 * 9.81 * (chute.depth + 2.0 * d)).sqrt() + 0.3,
        layers: chute.depth / d + 1.0,
    }
}

/// Runs the surface friction test on the spec's chosen surface; returns the onset angle, deg.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let started = Instant::now();
    let table = stages(opts.fidelity);
    let sz = Sizes::of(spec);
    let chute_dims = resolve_chute(spec, opts)?;
    let surface_name = super::surface_name(spec, opts)?;
    let surface = common::surface(spec, &surface_name)?;
    let mut warnings = Vec::new();
    common::check_opening(&mut warnings, "chute width", chute_dims.width, sz.d);

    let mut rig = Rig::build(spec, opts, &table, &sz, &chute_dims, surface)?;
    let tilt = rig.fill_and_settle(opts, &table, &mut warnings)?;
    let tipped = rig.tip(&tilt, &surface_name)?;
    common::dump(&rig.world, opts, TestKind::Slide, "onset")?;
    let mode = failure_mode(
        &tipped.x0,
        &along(&rig.world, rig.chute),
        &tipped.base,
        rig.d,
        tipped.fell_off,
    );
    onset_warnings(&mut warnings, &rig.world, &tilt, &mode, tipped.fell_off);
    let (t_on, angle) = tipped
        .onset
        .unwrap_or((rig.world.time(), tilt.angle_at(rig.world.time())));
    let trace = rig.trace(tipped, t_on);
    // Scatter: the angle resolution of one sampling interval.
    let scatter = (tilt.rate * 0.02).to_degrees();
    let mut m = common::measurement(
        TestKind::Slide,
        angle,
        scatter,
        &rig.world,
        started,
        opts,
        warnings,
        trace,
    );
    m.extra
        .insert("chute".into(), serde_json::json!(chute_dims));
    m.extra
        .insert("failure_mode".into(), serde_json::json!(mode.kind));
    m.extra
        .insert("base_displacement_d".into(), serde_json::json!(mode.base_d));
    m.extra
        .insert("bulk_displacement_d".into(), serde_json::json!(mode.bulk_d));
    Ok(m)
}

/// A built chute and what the later stages need of it: the stages step one world, and the
/// trace draws the chute from its size.
struct Rig {
    world: World,
    chute: FixtureId,
    /// The open end the chute tips about.
    pivot: Vector,
    /// Tipping rate, rad/s.
    rate: f64,
    /// Mean diameter, m.
    d: f64,
    /// Floor length in diameters: how far a grain that slid off the end has moved.
    ln: f64,
    /// Floor length, m, and side wall height, m (f32 as the fixture's parts are).
    l: f32,
    wall_h: f32,
    /// The gate's stage: the bed is released at its start, the second settling after its end.
    gate_stage: Stage,
}

/// The chute's tilt against time: tipping starts once the bulk is at rest.
struct Tilt {
    /// Tipping rate, rad/s.
    rate: f64,
    /// Start of the tipping, s.
    t_tip: f64,
}

impl Tilt {
    /// The chute's angle at `t`, deg.
    fn angle_at(&self, t: f64) -> f64 {
        (self.rate * (t - self.t_tip)).to_degrees()
    }
}

/// What the tipping stage saw: the grains' start along the chute, the base layer, the onset
/// and the displacement series.
struct Tipped {
    x0: HashMap<ParticleId, f64>,
    base: Vec<ParticleId>,
    /// (time s, angle deg) at which the median first moved [`ONSET_DIAMETERS`].
    onset: Option<(f64, f64)>,
    fell_off: usize,
    angle_s: Vec<(f64, f64)>,
    median_s: Vec<(f64, f64)>,
    p95_s: Vec<(f64, f64)>,
}

/// The chute's parts: floor from x = 0 (closed end) to x = `l`, side walls, a back wall; open
/// at x = `l`. `t` is the wall thickness, `hw` the half width, m.
fn chute_parts(l: f32, hw: f32, t: f32, wall_h: f32) -> Vec<Part> {
    vec![
        shapes::cuboid(
            Vector::new(0.5 * l, 0.0, -0.5 * t),
            Vector::new(0.5 * l, hw + t, 0.5 * t),
        ),
        shapes::cuboid(
            Vector::new(0.5 * l, -hw - 0.5 * t, 0.5 * wall_h),
            Vector::new(0.5 * l, 0.5 * t, 0.5 * wall_h),
        ),
        shapes::cuboid(
            Vector::new(0.5 * l, hw + 0.5 * t, 0.5 * wall_h),
            Vector::new(0.5 * l, 0.5 * t, 0.5 * wall_h),
        ),
        shapes::cuboid(
            Vector::new(-0.5 * t, 0.0, 0.5 * wall_h),
            Vector::new(0.5 * t, hw + t, 0.5 * wall_h),
        ),
    ]
}

/// The grains in the chute's frame: x along the chute, z up from its floor.
fn local(world: &World, chute: FixtureId) -> HashMap<ParticleId, Vector> {
    let pose = world.fixture_pose(chute).unwrap_or(Pose::IDENTITY);
    let inv = pose.inverse();
    world
        .particles()
        .map(|p| (p.id, inv * p.position))
        .collect()
}

/// The grains' positions along the chute, m.
fn along(world: &World, chute: FixtureId) -> HashMap<ParticleId, f64> {
    local(world, chute)
        .into_iter()
        .map(|(id, v)| (id, v.x as f64))
        .collect()
}

/// The warnings once the bulk slid: a failure inside the bulk, grains lost off the open end,
/// and where the tipping stopped.
fn onset_warnings(
    warnings: &mut Vec<String>,
    world: &World,
    tilt: &Tilt,
    mode: &FailureMode,
    fell_off: usize,
) {
    if mode.kind == FailureKind::Internal {
        warnings.push(format!(
            "the bed failed inside the bulk, not on the surface: its base layer moved {:.2} \
             diameters while the bulk moved {:.2}; if more surface friction does not raise \
             this angle, it measures the bulk's internal friction (a creeping base still \
             follows the surface)",
            mode.base_d, mode.bulk_d
        ));
    }
    if fell_off > 0 {
        warnings.push(format!(
            "{fell_off} particle(s) slid off the open end before the bulk moved"
        ));
    }
    warnings.push(format!(
        "stopped at t = {:.2} s, {:.1} deg, once the bulk slid",
        world.time(),
        tilt.angle_at(world.time())
    ));
}

impl Rig {
    /// Builds the world: the chute (vibrating, then tipping at the table's time), the gate
    /// (vibrating, then lifted) and the injector that pours the bed behind the gate.
    fn build(
        spec: &MaterialSpec,
        opts: &RunOptions,
        table: &[Stage],
        sz: &Sizes,
        chute_dims: &Chute,
        surface: Surface,
    ) -> Result<Self> {
        let d = sz.d;
        let Chute {
            length: len,
            width,
            gated_length: gate_x,
            depth: layer,
        } = *chute_dims;
        let drop = layer + 2.0 * d;
        let mut world = World::new(
            common::grain(spec),
            common::settings(spec, opts, design(spec, chute_dims)),
        );
        let reach = (2.0 * len) as f32;
        world.set_guard(GuardSettings {
            bounds: Some(([-reach; 3], [reach; 3])),
            ..GuardSettings::default()
        });

        let (t, wall_h) = (d as f32, (layer + 3.0 * d) as f32);
        let (l, hw) = (len as f32, 0.5 * width as f32);
        let vib = common::find(table, "vibration");
        let tip = common::find(table, "surface tipping");
        let rate = tipping_rate_deg(opts.fidelity).to_radians();
        let pivot = Vector::new(l, 0.0, 0.0);
        // The paper's vibration: 0.002 m at 10 Hz, a peak of 0.8 g that settles without lifting
        // the bed; at most 0.4 diameters for fine grains. (Scaled with the grain instead, 1 cm
        // grains were shaken at 1.6 g and some hopped over the side walls.)
        let amplitude = VIBRATION_M.min(0.4 * d) as f32;
        let chute_motion = Motion::fixed()
            .then(Curve::sine(Vector::Z, amplitude, 10.0, vib.start, vib.end))
            .then(Curve::rotate(
                Vector::Y,
                pivot,
                rate as f32,
                tip.start,
                f64::INFINITY,
            ));
        let chute = world.add_fixture(
            FixtureBuilder::new("chute", surface)
                .parts(chute_parts(l, hw, t, wall_h))
                .motion(chute_motion),
        )?;

        let gate_stage = common::find(table, "gate movement");
        let gate = FixtureBuilder::new("gate", surface)
            .parts([shapes::cuboid(
                Vector::new(0.0, 0.0, 0.5 * wall_h),
                Vector::new(0.5 * t, hw, 0.5 * wall_h),
            )])
            .pose(Pose::translation(gate_x as f32 + 0.5 * t, 0.0, 0.0))
            .motion(
                Motion::fixed()
                    .then(Curve::sine(Vector::Z, amplitude, 10.0, vib.start, vib.end))
                    .then(Curve::ramp(
                        Vector::new(0.0, 0.0, (40.0 * d) as f32),
                        gate_stage.start,
                        gate_stage.end,
                    )),
            );
        world.add_fixture(gate)?;

        let inj = common::find(table, "injection");
        let mass = 0.6 * gate_x * width * layer * spec.particle.density;
        let region = Region {
            center: Vector::new((0.5 * gate_x) as f32, 0.0, drop as f32),
            half: Vector::new((0.5 * gate_x - sz.r_max) as f32, hw - sz.r_max as f32, 0.0),
        };
        world.add_injector(common::injector(spec, sz, region, inj, mass, opts.seed));
        Ok(Self {
            world,
            chute,
            pivot,
            rate,
            d,
            ln: len / d,
            l,
            wall_h,
            gate_stage,
        })
    }

    /// Injection, vibration, settling, the gate's lift and the second settling; tipping then
    /// starts as soon as the bulk is at rest, so the chute's rotation is restarted from there.
    fn fill_and_settle(
        &mut self,
        opts: &RunOptions,
        table: &[Stage],
        warnings: &mut Vec<String>,
    ) -> Result<Tilt> {
        let world = &mut self.world;
        let tip = common::find(table, "surface tipping");
        common::dump(world, opts, TestKind::Slide, "start")?;
        world.run_until(common::find(table, "settling").end)?;
        common::dump(world, opts, TestKind::Slide, "settled")?;
        // Second settling: after the gate has gone, until at rest.
        let second = common::find(table, "second settling");
        world.run_until(self.gate_stage.end)?;
        let v_rest = common::settle_speed(self.d) * opts.tuning.settle as f32;
        while world.time() < second.end && !common::settled(world, v_rest) {
            world.run_until(world.time() + 0.05)?;
        }
        // Tipping starts now (early if the bulk is at rest): shift the rotation to start here.
        let t_tip = world.time();
        if t_tip < tip.start - 1e-9 {
            warnings.push(format!(
                "settled early: tipping started at t = {t_tip:.2} s"
            ));
        }
        let motion = Motion::fixed().then(Curve::rotate(
            Vector::Y,
            self.pivot,
            self.rate as f32,
            t_tip,
            f64::INFINITY,
        ));
        world.set_fixture_motion(self.chute, motion);
        common::dump(world, opts, TestKind::Slide, "tipping")?;
        Ok(Tilt {
            rate: self.rate,
            t_tip,
        })
    }

    /// Tipping: steps in 0.02 s chunks until the median grain has moved [`CONFIRM_DIAMETERS`]
    /// along the chute; the onset is where it last passed [`ONSET_DIAMETERS`]. An error past
    /// [`MAX_ANGLE_DEG`].
    fn tip(&mut self, tilt: &Tilt, surface_name: &str) -> Result<Tipped> {
        let (world, d) = (&mut self.world, self.d);
        let ln = self.ln;
        let start = local(world, self.chute);
        // The base layer: grains whose centre is within a diameter of the floor.
        let base: Vec<ParticleId> = start
            .iter()
            .filter(|(_, v)| (v.z as f64) < d)
            .map(|(&id, _)| id)
            .collect();
        let x0: HashMap<ParticleId, f64> = start.iter().map(|(&id, v)| (id, v.x as f64)).collect();
        let (mut angle_s, mut median_s, mut p95_s) = (Vec::new(), Vec::new(), Vec::new());
        let mut onset: Option<(f64, f64)> = None;
        let mut fell_off = 0;
        loop {
            world.run_until(world.time() + 0.02)?;
            // Grains that slid off the open end fall below the pivot (the chute floor is above
            // it everywhere): remove them before they leave the guard's bounds, and count them
            // as having moved all the way.
            fell_off += world.remove_particles_where(|p| (p.position.z as f64) < -3.0 * d);
            let x = along(world, self.chute);
            let mut disp: Vec<f64> = x0
                .iter()
                .filter_map(|(id, x0)| x.get(id).map(|x| (x - x0) / d))
                .collect();
            disp.extend(std::iter::repeat_n(ln, fell_off));
            disp.sort_by(|a, b| a.total_cmp(b));
            let q = |f: f64| {
                disp.get(((disp.len() as f64 - 1.0) * f).round() as usize)
                    .copied()
                    .unwrap_or(0.0)
            };
            let (median, p95) = (q(0.5), q(0.95));
            let t = world.time();
            angle_s.push((t, tilt.angle_at(t)));
            median_s.push((t, median));
            p95_s.push((t, p95));
            if onset.is_none() && median >= ONSET_DIAMETERS {
                onset = Some((t, tilt.angle_at(t)));
            }
            if median < ONSET_DIAMETERS {
                onset = None; // a transient creep that came back is not the onset
            }
            if median >= CONFIRM_DIAMETERS {
                break;
            }
            if tilt.angle_at(t) > MAX_ANGLE_DEG {
                return Err(Error::Setup(format!(
                    "the bulk did not slide on '{surface_name}' up to {MAX_ANGLE_DEG} deg (median displacement {median:.2} diameters): \
                     surface friction too high for this test"
                )));
            }
        }
        Ok(Tipped {
            x0,
            base,
            onset,
            fell_off,
            angle_s,
            median_s,
            p95_s,
        })
    }

    /// The trace: the angle and displacement series, the side view and the tipped chute's
    /// outline.
    fn trace(&self, tipped: Tipped, t_on: f64) -> Trace {
        let mut trace = Trace {
            event_time: Some(t_on),
            series: vec![
                ("chute angle".into(), tipped.angle_s),
                ("median displacement".into(), tipped.median_s),
                ("p95 displacement".into(), tipped.p95_s),
            ],
            side_view: common::side_slab(&self.world, self.d),
            ..Trace::default()
        };
        let pose = self
            .world
            .fixture_pose(self.chute)
            .unwrap_or(Pose::IDENTITY);
        let floor: Vec<(f64, f64)> = [
            Vector::new(0.0, 0.0, self.wall_h),
            Vector::ZERO,
            Vector::new(self.l, 0.0, 0.0),
        ]
        .iter()
        .map(|&v| {
            let w = pose * v;
            (w.x as f64, w.z as f64)
        })
        .collect();
        trace.outlines.push(("chute".into(), floor));
        trace
    }
}

/// How the bed on the chute gave way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// The bed slid on the surface as a block: its base layer moved with the bulk.
    Sliding,
    /// The bed sheared inside: the bulk moved over a base layer that stayed behind.
    Internal,
}

/// The failure mode at the end of the tipping, from the median displacements (diameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FailureMode {
    /// Sliding or internal.
    pub kind: FailureKind,
    /// Median displacement of the base layer along the chute, diameters.
    pub base_d: f64,
    /// Median displacement of every grain along the chute, diameters.
    pub bulk_d: f64,
}

/// A base layer that moved less than this fraction of the bulk's displacement stayed behind.
/// Measured when the bulk has moved half a diameter: an unrollable bed sliding as a block at
/// atan(mu) has its base at a third of the bulk's displacement (the layers above shear a little
/// as the block starts); a weak bed on a rough floor has its base at 0.
pub const BASE_FOLLOWS: f64 = 0.2;

/// Classifies the failure: `x0`/`x` are the grains' positions along the chute at the start of
/// the tipping and now, `base` the grains that then lay on the floor; the `fell_off` grains
/// left the chute (they moved all the way, and are not in `x`).
pub fn failure_mode(
    x0: &HashMap<ParticleId, f64>,
    x: &HashMap<ParticleId, f64>,
    base: &[ParticleId],
    d: f64,
    fell_off: usize,
) -> FailureMode {
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let moved = |id: &ParticleId| x.get(id).zip(x0.get(id)).map(|(x, x0)| (x - x0) / d);
    let far = f64::INFINITY;
    let mut bulk: Vec<f64> = x0.keys().filter_map(moved).collect();
    bulk.extend(std::iter::repeat_n(far, fell_off));
    // A base grain missing from `x` slid off the end.
    let base_moves: Vec<f64> = base.iter().map(|id| moved(id).unwrap_or(far)).collect();
    let (base_d, bulk_d) = (median(base_moves), median(bulk));
    let kind = if base_d >= BASE_FOLLOWS * bulk_d {
        FailureKind::Sliding
    } else {
        FailureKind::Internal
    };
    FailureMode {
        kind,
        base_d,
        bulk_d,
    }
}
