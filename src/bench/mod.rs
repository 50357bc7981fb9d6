//! The stepping benchmark: a box pour of glass beads, run three ways in one process, step by
//! step in turn: with demcal's additions (rolling resistance and the stability guard), as bare
//! rapier stepping at demcal's settings (what rolling resistance and the guard cost), and as
//! bare rapier at rapier-like settings (1/240 s, 4 substeps, 300 Hz contacts, 1 PGS iteration:
//! what demcal's settings cost against what a rapier user would pick). Then the demcal world
//! rests until its grains sleep, and a resting step is timed against a moving one. Costs are
//! CPU seconds of the stepping thread.
//!
//! Timing goals live here and in `demcal bench`, never in tests. [`throughput`] measures
//! whole jobs instead: a repose evaluation and a calibration.
pub mod throughput;

use crate::error::{Error, Result};
use crate::fixture::{shapes, FixtureBuilder, Surface};
use crate::material::RollingModel;
use crate::sim::{Grain, SimSettings, StepTimings, Vector, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

/// Ball radius, m (5 mm glass beads).
pub const RADIUS: f32 = 0.0025;

/// Largest expected speed in the pour, m/s (sets the time step; the same for every size).
pub const V_MAX: f64 = 1.0;

/// Lattice pitch as a multiple of the radius: a gap of 10 % of a radius between balls.
pub const PITCH_RADII: f32 = 2.2;

/// Depth of the settled bed the box is sized for, in ball diameters.
pub const BED_LAYERS: f32 = 16.0;

/// Solid fraction assumed for the settled bed when sizing the box (random packing of beads).
pub const BED_SOLID_FRACTION: f32 = 0.6;

/// The overhead of demcal stepping over bare rapier stepping demcal aims for, %.
pub const TARGET_OVERHEAD_PCT: u32 = 50;

/// CPU seconds per simulated second demcal aims for at 4000 balls with rolling resistance on.
pub const TARGET_CPU_PER_SIM_S_4000: f64 = 8.0;

/// Largest cost of a resting step demcal aims for, as a fraction of a moving one.
pub const TARGET_RESTING_FRACTION: f64 = 0.1;

/// Longest the demcal world may take to come to rest (nine grains in ten asleep) after the
/// pour, simulated s.
pub const MAX_REST_S: f64 = 4.0;

/// Steps timed once the bed rests.
pub const RESTING_STEPS: u64 = 50;

/// The glass beads of the benchmark: density 2500, friction 0.5, restitution 0.5, rolling 0.1.
pub fn glass_beads() -> Grain {
    Grain {
        density: 2500.0,
        friction: 0.5,
        restitution: 0.5,
        rolling_friction: 0.1,
        rolling_model: RollingModel::Epsd,
    }
}

/// Balls per lattice row (and column) for a pour of `n` balls: a square box whose settled bed
/// is about [`BED_LAYERS`] diameters deep.
pub fn balls_per_side(n: usize) -> usize {
    let r = RADIUS;
    let v_ball = 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
    let area = n as f32 * v_ball / (BED_SOLID_FRACTION * BED_LAYERS * 2.0 * r);
    let side = (area.sqrt() / (PITCH_RADII * r)).round() as usize;
    side.max(2)
}

/// Depth of the settled bed of `n` balls in a box of `per_side` lattice pitches, in diameters
/// (an estimate, at [`BED_SOLID_FRACTION`]).
pub fn bed_layers(n: usize, per_side: usize) -> f32 {
    let r = RADIUS;
    let width = per_side as f32 * PITCH_RADII * r;
    let v_ball = 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
    n as f32 * v_ball / (BED_SOLID_FRACTION * width * width * 2.0 * r)
}

/// The benchmark scene: `n` glass beads on a loose lattice (gap 10 % of a radius, a tiny
/// jitter drawn from `seed`) in an open box sized for a bed about [`BED_LAYERS`] deep, at rest,
/// about to fall. Rolling resistance and the guard are on.
pub fn box_pour(n: usize, seed: u64) -> World {
    box_pour_with(
        n,
        seed,
        SimSettings::for_particles(RADIUS as f64, RADIUS as f64, V_MAX),
    )
}

/// [`box_pour`] stepped with the given settings.
pub fn box_pour_with(n: usize, seed: u64, settings: SimSettings) -> World {
    box_pour_of(glass_beads(), n, seed, settings)
}

/// [`box_pour_with`] of another grain.
pub fn box_pour_of(grain: Grain, n: usize, seed: u64, settings: SimSettings) -> World {
    let r = RADIUS;
    let mut world = World::new(grain, settings);
    let per_side = balls_per_side(n);
    let pitch = PITCH_RADII * r;
    let width = per_side as f32 * pitch;
    let per_layer = per_side * per_side;
    let lattice_layers = n.div_ceil(per_layer);
    let wall_height = (lattice_layers as f32 * pitch + 4.0 * r).max(0.02);
    // A fixture of cuboids in a fresh world cannot fail.
    world
        .add_fixture(
            FixtureBuilder::new("box", Surface::new(0.5, 0.1, 0.5)).parts(shapes::open_box(
                width,
                width,
                wall_height,
                0.005,
            )),
        )
        .expect("an open box of cuboids is always a valid fixture");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let jitter = 0.025 * r;
    for k in 0..n {
        let layer = k / per_layer;
        let (i, j) = ((k % per_layer) / per_side, k % per_side);
        let x = -width / 2.0 + (i as f32 + 0.5) * pitch + rng.gen_range(-jitter..=jitter);
        let y = -width / 2.0 + (j as f32 + 0.5) * pitch + rng.gen_range(-jitter..=jitter);
        let z = 1.05 * r + layer as f32 * pitch;
        world.add_particle(Vector::new(x, y, z), r);
    }
    world
}

/// One measured size: the same scene stepped by demcal and by bare rapier.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRun {
    /// Number of balls.
    pub particles: usize,
    /// Steps taken by each run.
    pub steps: u64,
    /// Simulated time of each run, s.
    pub sim_s: f64,
    /// Wall-clock time of the demcal run, s.
    pub wall_s_demcal: f64,
    /// Wall-clock time of the bare run, s.
    pub wall_s_bare: f64,
    /// Wall-clock seconds per simulated second, demcal.
    pub wall_per_sim_s_demcal: f64,
    /// Wall-clock seconds per simulated second, bare.
    pub wall_per_sim_s_bare: f64,
    /// `100 (wall_demcal / wall_bare - 1)`, %.
    pub overhead_pct: f64,
    /// Share of the demcal run's stepping time spent inside rapier's step (0-1).
    pub rapier_share: f64,
    /// Particle-steps per wall-clock second of the demcal run.
    pub particle_steps_per_s: f64,
    /// The demcal run's time split between rapier and demcal's own code.
    #[serde(skip)]
    pub timings_demcal: StepTimings,
    /// The bare run's time split (its `demcal` part is what is left with both features off).
    #[serde(skip)]
    pub timings_bare: StepTimings,
    /// CPU seconds per simulated second, demcal (rolling resistance and guard on).
    pub cpu_per_sim_s_demcal: f64,
    /// CPU seconds per simulated second, bare rapier at demcal's settings.
    pub cpu_per_sim_s_bare: f64,
    /// CPU seconds per simulated second, bare rapier at rapier-like settings.
    pub cpu_per_sim_s_rapier_like: f64,
    /// `100 (cpu_demcal / cpu_bare - 1)`, %: what rolling resistance and the guard cost.
    pub rolling_overhead_pct: f64,
    /// `cpu_demcal / cpu_rapier_like`.
    pub ratio_to_rapier_like: f64,
    /// CPU ms per step of the demcal run while the grains pour and move.
    pub moving_ms_per_step: f64,
    /// CPU ms per step of the demcal run once it rests (`None` if it did not come to rest).
    pub resting_ms_per_step: Option<f64>,
    /// Share of the grains asleep when the resting steps were timed.
    pub resting_asleep: f64,
    /// Simulated time at which the bed came to rest, s.
    pub rest_at_s: Option<f64>,
}

impl BenchRun {
    /// demcal's own time in the demcal run relative to that run's rapier time, %.
    pub fn own_code_pct(&self) -> f64 {
        let t = &self.timings_demcal;
        100.0 * t.demcal.as_secs_f64() / t.rapier.as_secs_f64().max(f64::MIN_POSITIVE)
    }
}

/// Measures a pour of `n` balls over `sim_seconds`: demcal stepping and bare stepping.
pub fn measure(n: usize, sim_seconds: f64, seed: u64) -> Result<BenchRun> {
    measure_with_progress(n, sim_seconds, seed, |_, _| {})
}

/// [`measure`], calling `progress(steps done, steps total)` after every step of both runs.
///
/// The two worlds are stepped alternately, one step each (in alternating order), and each
/// step is timed on its own: both runs see the same machine load and cache pressure, so the
/// ratio holds on a shared machine where back-to-back runs differ by tens of percent.
pub fn measure_with_progress(
    n: usize,
    sim_seconds: f64,
    seed: u64,
    mut progress: impl FnMut(u64, u64),
) -> Result<BenchRun> {
    if n == 0 {
        return Err(Error::Invalid {
            field: "particles".into(),
            value: n.to_string(),
            allowed: "must be at least 1".into(),
        });
    }
    if !(sim_seconds.is_finite() && sim_seconds > 0.0) {
        return Err(Error::Invalid {
            field: "sim_seconds".into(),
            value: sim_seconds.to_string(),
            allowed: "must be a finite number > 0".into(),
        });
    }
    let mut demcal = box_pour(n, seed);
    demcal.set_rolling_resistance(true);
    demcal.set_guard_enabled(true);
    let mut bare = box_pour(n, seed);
    bare.set_rolling_resistance(false);
    bare.set_guard_enabled(false);
    let mut rapier_like = box_pour_with(n, seed, rapier_like_settings());
    rapier_like.set_rolling_resistance(false);
    rapier_like.set_guard_enabled(false);

    let dt = demcal.dt();
    let total = (sim_seconds / dt).round().max(1.0) as u64;
    // (wall, cpu) of one step.
    let timed_step = |w: &mut World| -> Result<(f64, f64)> {
        let t = Instant::now();
        let (r, cpu) = crate::cpu::timed(|| w.step());
        r?;
        Ok((t.elapsed().as_secs_f64(), cpu))
    };
    let (mut wall_demcal, mut wall_bare) = (0.0, 0.0);
    let (mut cpu_demcal, mut cpu_bare, mut cpu_rapier_like) = (0.0, 0.0, 0.0);
    while demcal.time() + 0.5 * dt < sim_seconds {
        // Alternate the order so neither run always follows the other.
        let first_demcal = demcal.steps().is_multiple_of(2);
        for is_demcal in [first_demcal, !first_demcal] {
            if is_demcal {
                let (w, c) = timed_step(&mut demcal)?;
                wall_demcal += w;
                cpu_demcal += c;
            } else {
                let (w, c) = timed_step(&mut bare)?;
                wall_bare += w;
                cpu_bare += c;
            }
        }
        // The rapier-like world steps in its own time step: keep it level with the others.
        while rapier_like.time() + 0.5 * rapier_like.dt() < demcal.time() {
            cpu_rapier_like += timed_step(&mut rapier_like)?.1;
        }
        progress(demcal.steps(), total);
    }

    let steps = demcal.steps();
    let sim_s = demcal.time();
    let timings = demcal.timings();
    let stepping = (timings.rapier + timings.demcal).as_secs_f64();
    let moving_ms_per_step = 1e3 * cpu_demcal / steps.max(1) as f64;

    // Rest: step on until nine grains in ten sleep, then time a few resting steps.
    let mut rest_at_s = None;
    while demcal.time() < sim_seconds + MAX_REST_S {
        demcal.step()?;
        if demcal.steps().is_multiple_of(10)
            && demcal.sleeping_count() * 10 >= 9 * demcal.particle_count()
        {
            rest_at_s = Some(demcal.time());
            break;
        }
    }
    let mut resting_cpu = 0.0;
    for _ in 0..RESTING_STEPS {
        resting_cpu += timed_step(&mut demcal)?.1;
    }
    let resting_asleep = demcal.sleeping_count() as f64 / demcal.particle_count().max(1) as f64;
    Ok(BenchRun {
        particles: demcal.particle_count(),
        steps,
        sim_s,
        wall_s_demcal: wall_demcal,
        wall_s_bare: wall_bare,
        wall_per_sim_s_demcal: wall_demcal / sim_s,
        wall_per_sim_s_bare: wall_bare / sim_s,
        overhead_pct: 100.0 * (wall_demcal / wall_bare - 1.0),
        rapier_share: if stepping > 0.0 {
            timings.rapier.as_secs_f64() / stepping
        } else {
            0.0
        },
        particle_steps_per_s: demcal.particle_count() as f64 * steps as f64 / wall_demcal,
        timings_demcal: timings,
        timings_bare: bare.timings(),
        cpu_per_sim_s_demcal: cpu_demcal / sim_s,
        cpu_per_sim_s_bare: cpu_bare / sim_s,
        cpu_per_sim_s_rapier_like: cpu_rapier_like / sim_s,
        rolling_overhead_pct: 100.0 * (cpu_demcal / cpu_bare - 1.0),
        ratio_to_rapier_like: cpu_demcal / cpu_rapier_like,
        moving_ms_per_step,
        resting_ms_per_step: rest_at_s.map(|_| 1e3 * resting_cpu / RESTING_STEPS as f64),
        resting_asleep,
        rest_at_s,
    })
}

/// The settings a rapier user would pick for these grains without demcal: 1/240 s steps,
/// 4 substeps, 300 Hz contacts, one PGS iteration, a prediction distance of 0.4 radii
/// (demcal's length-unit handling kept, so the comparison is of step, substeps, stiffness,
/// iterations and prediction).
pub fn rapier_like_settings() -> SimSettings {
    let mut s = SimSettings::with_dt(RADIUS as f64, V_MAX, 1.0 / 240.0, 4, 300.0);
    s.pgs_iterations = 1;
    s.prediction_distance = 0.4 * RADIUS;
    s
}

/// The report `demcal bench --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// One entry per size, in the order measured.
    pub runs: Vec<BenchRun>,
    /// [`TARGET_OVERHEAD_PCT`].
    pub target_overhead_pct: u32,
    /// [`TARGET_CPU_PER_SIM_S_4000`].
    pub target_cpu_per_sim_s_4000: f64,
    /// [`TARGET_RESTING_FRACTION`].
    pub target_resting_fraction: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_gives_a_bed_12_to_20_layers_deep_at_every_size() {
        for n in [200, 1000, 4000, 10000] {
            let layers = bed_layers(n, balls_per_side(n));
            assert!((12.0..=20.0).contains(&layers), "{n}: {layers}");
        }
    }

    #[test]
    fn the_scene_holds_n_balls_and_is_deterministic() {
        let a = box_pour(50, 3);
        let b = box_pour(50, 3);
        assert_eq!(a.particle_count(), 50);
        let pa: Vec<_> = a.particles().map(|p| p.position).collect();
        let pb: Vec<_> = b.particles().map(|p| p.position).collect();
        assert_eq!(pa, pb);
    }

    #[test]
    fn zero_balls_or_time_is_invalid() {
        assert!(matches!(measure(0, 0.1, 0), Err(Error::Invalid { .. })));
        assert!(matches!(measure(10, 0.0, 0), Err(Error::Invalid { .. })));
    }
}
