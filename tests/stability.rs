//! Stability at the extremes (issue 5): a matrix of extreme materials, sizes, steps and impacts.
//!
//! Every cell pours a small lattice of balls into a closed box (no moving fixture, no injection:
//! nothing feeds energy in) and, where the cell says so, fires a few balls into the bed. A cell
//! inside the stable range must run cleanly: no non-finite state, no ball outside the box, total
//! mechanical energy (kinetic + rotational + gravitational) never above its value when the last
//! energy went in, and the bed at rest by the end. A cell outside it (a step far beyond the
//! usable one, an impact too fast for the prediction distance) must stop with the stability
//! guard's [`Error::Unstable`], naming the time and step and saying what to change.
//!
//! `envelope_table` (ignored) prints the stable envelope in radius and time step that docs/physics.md
//! quotes: `cargo test --test stability envelope_table -- --ignored --nocapture`.
use demcal::fixture::{shapes, FixtureBuilder, Surface};
use demcal::material::RollingModel;
use demcal::sim::{Grain, GuardSettings, SimSettings, Vector, World};
use demcal::timestep::{critical_timesteps, TimestepInputs};
use demcal::Error;

const G: f64 = 9.81;
/// Balls per lattice row and column.
const SIDE: usize = 6;
/// Lattice layers (144 balls).
const LAYERS: usize = 4;
/// Young's modulus and Poisson ratio for the classic critical steps (the glass-bead fixture).
const YOUNGS: f64 = 5.0e6;
const POISSON: f64 = 0.22;

/// How a cell picks its time step.
#[derive(Clone, Copy, Debug)]
enum Step {
    /// `SimSettings::for_scene`'s choice.
    Chosen,
    /// That many times the chosen step, keeping its substeps and contact frequency.
    Times(f64),
    /// An absolute step, s, keeping the chosen substeps and contact frequency.
    Seconds(f64),
}

/// Balls fired into the settled bed.
#[derive(Clone, Copy, Debug)]
struct Impact {
    /// Impact speed, m/s.
    speed: f32,
    /// Speed the settings are made for (the caller's `v_max`), m/s.
    design_speed: f64,
}

/// What a cell must end in.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Expect {
    /// Runs to the end with every check passing.
    Clean,
    /// Runs to the end, checks passing, but the bed is still allowed to move (elastic grains).
    CleanUnsettled,
    /// Stopped by the stability guard.
    Guard,
}

/// One cell of the matrix.
#[derive(Clone, Copy, Debug)]
struct Cell {
    name: &'static str,
    r_min: f32,
    r_max: f32,
    density: f32,
    friction: f32,
    restitution: f32,
    rolling: f32,
    model: RollingModel,
    step: Step,
    impact: Option<Impact>,
    duration: f64,
    expect: Expect,
}

/// The baseline the cells vary: 5 mm glass-like beads, moderate friction and rolling resistance.
const BASE: Cell = Cell {
    name: "baseline",
    r_min: 0.0025,
    r_max: 0.0025,
    density: 2500.0,
    friction: 0.5,
    restitution: 0.3,
    rolling: 0.1,
    model: RollingModel::Epsd,
    step: Step::Chosen,
    impact: None,
    duration: 1.0,
    expect: Expect::Clean,
};

/// Inner size of the closed box, m: `(width, height)`.
fn box_size(c: &Cell) -> (f32, f32) {
    (14.0 * c.r_max, 30.0 * c.r_max)
}

/// Fastest speed a scene reaches: the fall from the lid, or the impact.
fn fall_speed(c: &Cell) -> f64 {
    (2.0 * G * box_size(c).1 as f64).sqrt()
}

fn design_speed(c: &Cell) -> f64 {
    c.impact.map_or(fall_speed(c), |i| i.design_speed)
}

/// The settings a cell steps with.
fn settings(c: &Cell) -> SimSettings {
    let v = design_speed(c);
    let chosen = SimSettings::for_scene(c.r_min as f64, c.r_max as f64, v, LAYERS as f64);
    let dt = match c.step {
        Step::Chosen => return chosen,
        Step::Times(k) => k * chosen.dt,
        Step::Seconds(dt) => dt,
    };
    SimSettings::with_dt(
        c.r_min as f64,
        v,
        dt,
        chosen.substeps,
        chosen.contact_hz as f64,
    )
}

/// Deterministic numbers in [0, 1) (a small LCG, so the suite needs no seeded RNG).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Mechanical energy of the particles (floor at z = 0), J.
fn energy(w: &World) -> f64 {
    w.particles()
        .map(|p| {
            let (m, r) = (p.mass as f64, p.radius as f64);
            0.5 * m * p.velocity.length_squared() as f64
                + 0.2 * m * r * r * p.angvel.length_squared() as f64
                + m * G * p.position.z as f64
        })
        .sum()
}

/// What a run ended in.
struct Outcome {
    error: Option<Error>,
    settings: SimSettings,
    /// Kinetic energy when the last energy input ended, J.
    ke_start: f64,
    /// Energy when the last energy input ended, J.
    e_start: f64,
    /// Highest energy after that, J.
    e_max: f64,
    /// Energy at the end, J.
    e_end: f64,
    /// Energy scale: total mass * g * mean radius, J.
    e_scale: f64,
    /// Fastest ball at the end, m/s.
    max_speed: f32,
    /// Balls with a non-finite state at the end.
    non_finite: usize,
    /// Balls whose centre is outside the box at the end.
    outside: usize,
    /// Deepest overlap over the run, as a fraction of the smallest radius.
    max_overlap: f32,
    /// Deepest overlap at the end, as a fraction of the smallest radius.
    end_overlap: f32,
    balls: usize,
}

/// Builds the scene of a cell and runs it to its end or to the guard's error.
fn run(c: &Cell) -> Outcome {
    let settings = settings(c);
    let grain = Grain {
        density: c.density,
        friction: c.friction,
        restitution: c.restitution,
        rolling_friction: c.rolling,
        rolling_model: c.model,
    };
    let mut w = World::new(grain, settings.clone());
    let (width, height) = box_size(c);
    let wall = 4.0 * c.r_max;
    let surface = Surface::new(c.friction, c.rolling, c.restitution);
    w.add_fixture(
        FixtureBuilder::new("closed box", surface)
            .parts(shapes::closed_box(width, width, height, wall)),
    )
    .expect("box");
    let half = width / 2.0;
    let (lo, hi) = ([-half, -half, 0.0], [half, half, height]);
    w.set_guard(GuardSettings {
        bounds: Some((lo, hi)),
        ..GuardSettings::default()
    });
    // A loose lattice with a deterministic jitter and, for a size range, radii drawn in it.
    let pitch = width / SIDE as f32;
    let mut rng = Lcg(0x5eed);
    for k in 0..LAYERS {
        for i in 0..SIDE {
            for j in 0..SIDE {
                let r = c.r_min + (c.r_max - c.r_min) * rng.next();
                let room = 0.5 * pitch - c.r_max;
                let jx = room * (2.0 * rng.next() - 1.0);
                let jy = room * (2.0 * rng.next() - 1.0);
                let x = -half + (i as f32 + 0.5) * pitch + jx;
                let y = -half + (j as f32 + 0.5) * pitch + jy;
                let z = 1.1 * c.r_max + k as f32 * pitch;
                w.add_particle(Vector::new(x, y, z), r);
            }
        }
    }
    let impact_at = 0.4 * c.duration;
    let mut impact = c.impact;
    let mut e_start = energy(&w);
    let mut ke_start = w.kinetic_energy();
    let mut e_max = e_start;
    let mut max_overlap = 0.0f32;
    let mut error = None;
    while w.time() + 0.5 * w.dt() < c.duration {
        if let (Some(imp), true) = (impact, w.time() >= impact_at) {
            // Four balls just under the lid, fired down and outwards into the bed and walls.
            for (sx, sy) in [(-1.0f32, -1.0f32), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let p = Vector::new(sx * half / 2.0, sy * half / 2.0, height - 1.5 * c.r_max);
                let dir = Vector::new(0.3 * sx, 0.3 * sy, -1.0).normalize();
                w.add_particle_with_velocity(p, c.r_max, dir * imp.speed);
            }
            impact = None;
            e_start = energy(&w);
            ke_start = w.kinetic_energy();
            e_max = e_start;
        }
        let stepped = w.step();
        max_overlap = max_overlap.max(w.max_overlap() / c.r_min);
        if let Err(e) = stepped {
            error = Some(e);
            break;
        }
        e_max = e_max.max(energy(&w));
    }
    let mut outside = 0;
    let mut non_finite = 0;
    let mut mass = 0.0;
    let mut rsum = 0.0;
    for p in w.particles() {
        let x = p.position;
        if !(x.is_finite() && p.velocity.is_finite() && p.angvel.is_finite()) {
            non_finite += 1;
        }
        // A NaN coordinate counts as outside.
        if (0..3).any(|k| !(lo[k]..=hi[k]).contains(&x[k])) {
            outside += 1;
        }
        mass += p.mass as f64;
        rsum += p.radius as f64;
    }
    let balls = w.particle_count();
    Outcome {
        error,
        settings,
        ke_start,
        e_start,
        e_max,
        e_end: energy(&w),
        e_scale: mass * G * rsum / balls as f64,
        max_speed: w.max_speed(),
        non_finite,
        outside,
        max_overlap,
        end_overlap: w.max_overlap() / c.r_min,
        balls,
    }
}

/// Energy rise allowed without input, in units of `total mass * g * mean radius`: a hundredth of
/// lifting the bed by one radius (the guard allows half a radius).
const ENERGY_TOLERANCE: f64 = 0.01;

/// Transient energy rise allowed on top of that while fast balls hit the bed, as a fraction of
/// their kinetic energy. rapier's restitution is a velocity target per contact point, and a ball
/// hitting several balls at once at 12 m/s with restitution 1 comes back with up to 0.4 % more
/// energy than it brought (measured), before the contacts dissipate it.
const IMPACT_ENERGY_TOLERANCE: f64 = 0.01;

/// Settled: the fastest ball below this fraction of `sqrt(g r_min)` (0.016 m/s for 5 mm balls).
const SETTLED: f64 = 0.1;

fn settle_speed(c: &Cell) -> f32 {
    (SETTLED * (G * c.r_min as f64).sqrt()) as f32
}

/// The checks a clean run must pass, as a list of failures (empty when clean).
fn problems(c: &Cell, o: &Outcome, settle: bool) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(e) = &o.error {
        out.push(format!("stopped: {e}"));
        return out;
    }
    if o.non_finite > 0 {
        out.push(format!("{} balls with a non-finite state", o.non_finite));
    }
    if o.outside > 0 {
        out.push(format!("{} balls outside the closed box", o.outside));
    }
    let tol = ENERGY_TOLERANCE * o.e_scale;
    let peak_tol = tol + IMPACT_ENERGY_TOLERANCE * o.ke_start;
    let within = |e: f64, allowed: f64| e - o.e_start <= allowed;
    if !(within(o.e_max, peak_tol) && within(o.e_end, tol)) {
        out.push(format!(
            "energy grew without input: start {:.4e} J, max {:.4e} J (allowed +{:.1e} J), end \
             {:.4e} J (allowed +{:.1e} J)",
            o.e_start, o.e_max, peak_tol, o.e_end, tol
        ));
    }
    let settled = o.max_speed < settle_speed(c);
    if settle && !settled {
        out.push(format!(
            "not settled: fastest ball {:.4} m/s at the end (limit {:.4} m/s)",
            o.max_speed,
            settle_speed(c)
        ));
    }
    out
}

/// Runs a cell and checks what it expects; the message names the cell.
fn verdict(c: &Cell) -> Result<(), String> {
    let o = run(c);
    let s = &o.settings;
    let ctx = format!(
        "cell '{}' (dt {:.3e} s, {} substeps, {:.0} Hz, {} balls)",
        c.name, s.dt, s.substeps, s.contact_hz, o.balls
    );
    match (c.expect, &o.error) {
        (Expect::Clean | Expect::CleanUnsettled, _) => {
            let p = problems(c, &o, c.expect == Expect::Clean);
            if p.is_empty() {
                Ok(())
            } else {
                Err(format!("{ctx}: {}", p.join("; ")))
            }
        }
        (
            Expect::Guard,
            Some(
                e @ Error::Unstable {
                    time,
                    step,
                    what,
                    advice,
                },
            ),
        ) => {
            let msg = e.to_string();
            let (time, step) = (*time, *step);
            let in_run = time > 0.0 && time <= c.duration + s.dt && step > 0;
            if !in_run {
                return Err(format!("{ctx}: guard fired at t = {time}, step {step}"));
            }
            if !(msg.contains(&format!("t = {time:.4} s")) && msg.contains(&format!("step {step}")))
            {
                return Err(format!("{ctx}: message names no time and step: {msg}"));
            }
            let says_what_to_change = ["reduce", "raise", "slow", "thicken"]
                .iter()
                .any(|v| advice.contains(v));
            if what.is_empty() || !msg.contains(advice.as_str()) || !says_what_to_change {
                return Err(format!("{ctx}: message gives no advice: {msg}"));
            }
            Ok(())
        }
        (Expect::Guard, Some(other)) => {
            Err(format!("{ctx}: expected Error::Unstable, got {other}"))
        }
        (Expect::Guard, None) => Err(format!(
            "{ctx}: expected the stability guard to stop the run, but it returned numbers \
             (energy {:.3e} -> {:.3e} J, max overlap {:.0} % r, fastest {:.3} m/s, {} outside)",
            o.e_start,
            o.e_end,
            100.0 * o.max_overlap,
            o.max_speed,
            o.outside
        )),
    }
}

/// Runs cells and reports every failing one (all cells run, so one failure hides no other).
fn check_all(cells: &[Cell]) {
    let failures: Vec<String> = cells.iter().filter_map(|c| verdict(c).err()).collect();
    assert!(
        failures.is_empty(),
        "{} of {} cells failed:\n{}",
        failures.len(),
        cells.len(),
        failures.join("\n")
    );
}

/// Shorthand for a cell that varies the baseline.
macro_rules! cell {
    ($name:expr, $expect:ident $(, $field:ident: $value:expr)* $(,)?) => {
        Cell {
            name: $name,
            expect: Expect::$expect,
            $($field: $value,)*
            ..BASE
        }
    };
}

/// The classic critical steps for a cell's smallest grain (glass-bead stiffness).
fn critical(c: &Cell) -> demcal::timestep::CriticalTimesteps {
    critical_timesteps(&TimestepInputs {
        radius: c.r_min as f64,
        density: c.density as f64,
        youngs_modulus: YOUNGS,
        poisson_ratio: POISSON,
        v_max: design_speed(c),
        normk: demcal::timestep::DEFAULT_NORMK,
    })
}

#[test]
fn extreme_contact_properties_run_cleanly() {
    check_all(&[
        cell!("friction 0", Clean, friction: 0.0, duration: 1.5),
        cell!("friction 2", Clean, friction: 2.0),
        cell!("friction 5", Clean, friction: 5.0),
        cell!("restitution 0", Clean, restitution: 0.0, duration: 1.5),
        // Elastic grains keep bouncing for a while: no settling asked, energy still checked.
        cell!("restitution 1", CleanUnsettled, restitution: 1.0),
        cell!("rolling resistance 0", Clean, rolling: 0.0),
        // Rolling joints with clamps from a tenth of a radius to five radii of lever arm.
        cell!("rolling resistance 0.9 (EPSD)", Clean, rolling: 0.9),
        cell!("rolling resistance 0.9 (constant)", Clean, rolling: 0.9,
            model: RollingModel::Constant),
        cell!("rolling resistance 5 (EPSD)", Clean, rolling: 5.0),
        cell!("rolling resistance 5 (constant)", Clean, rolling: 5.0,
            model: RollingModel::Constant),
        // The strictest energy check: nothing but the soft contacts can dissipate. With two
        // PGS iterations rapier's restitution at e = 1 gained about the guard's tolerance here
        // (1.18e-3 J by t = 0.82 s) and the guard stopped it; with four it loses energy
        // (2.66e-3 -> 1.63e-3 J) and keeps bouncing, but the 12 m/s elastic impact of
        // `fast_impacts_...` gains it instead: e = 1 sits at the guard's edge either way.
        cell!("elastic frictionless (mu 0, e 1, mu_r 0)", CleanUnsettled, friction: 0.0,
            restitution: 1.0, rolling: 0.0),
        cell!("all dissipation (mu 2, e 0, mu_r 5)", Clean, friction: 2.0, restitution: 0.0,
            rolling: 5.0),
    ]);
}

#[test]
fn extreme_sizes_and_densities_run_cleanly() {
    check_all(&[
        cell!("radius 0.5 mm", Clean, r_min: 0.0005, r_max: 0.0005),
        // Large grains take longer to come to rest (time scales as sqrt(r / g)).
        cell!("radius 50 mm", Clean, r_min: 0.05, r_max: 0.05, duration: 2.0),
        cell!("density 100", Clean, density: 100.0),
        // Density enters only through mass ratios (rapier's contact softness is per unit mass):
        // 20000 = 8 x 2500 replays the baseline to every printed digit (a power-of-two scale
        // is exact in floating point); 100 = 2500 / 25 takes another path.
        cell!("density 20000", Clean, density: 20000.0),
        cell!("polydisperse 1:4, density 100", Clean, r_min: 0.001, r_max: 0.004,
            density: 100.0),
        cell!("radius 50 mm, density 100", Clean, r_min: 0.05, r_max: 0.05, density: 100.0,
            duration: 2.0),
        cell!("polydisperse 1:4 (1-4 mm)", Clean, r_min: 0.001, r_max: 0.004),
        cell!("polydisperse 1:4, friction 0, rolling 0", Clean, r_min: 0.001, r_max: 0.004,
            friction: 0.0, rolling: 0.0, duration: 1.5),
    ]);
}

#[test]
fn time_steps_inside_the_envelope_run_cleanly() {
    // The paper's step (0.2 of the smallest classic critical step) costs 34 times the chosen
    // step's work: only the first quarter second (the fall and first impacts) is checked.
    let paper = critical(&BASE).dt_s;
    check_all(&[
        cell!("dt = paper's 0.2 min(dt_R, dt_H, dt_C)", CleanUnsettled,
            step: Step::Seconds(paper), duration: 0.25),
        cell!("dt = chosen / 8", Clean, step: Step::Times(0.125)),
        cell!("dt = 2 x chosen", Clean, step: Step::Times(2.0)),
        cell!("dt = 4 x chosen", Clean, step: Step::Times(4.0)),
        cell!("radius 50 mm, dt = 2 x chosen", Clean, r_min: 0.05, r_max: 0.05,
            step: Step::Times(2.0), duration: 2.0),
    ]);
}

#[test]
fn time_steps_beyond_the_envelope_stop_with_the_guard() {
    check_all(&[
        cell!("dt = 16 x chosen", Guard, step: Step::Times(16.0)),
        cell!("dt = 1/30 s", Guard, step: Step::Seconds(1.0 / 30.0)),
        cell!("dt = 0.1 s", Guard, step: Step::Seconds(0.1)),
        cell!("radius 0.5 mm, dt = 32 x chosen", Guard, r_min: 0.0005, r_max: 0.0005,
            step: Step::Times(32.0)),
        cell!("radius 50 mm, dt = 64 x chosen", Guard, r_min: 0.05, r_max: 0.05,
            step: Step::Times(64.0)),
        cell!("dt = 1000 x the Rayleigh step", Guard,
            step: Step::Seconds(1000.0 * critical(&BASE).rayleigh_s)),
    ]);
}

#[test]
fn fast_impacts_run_cleanly_when_the_settings_expect_them() {
    let fast = |v: f32| {
        Some(Impact {
            speed: v,
            design_speed: v as f64,
        })
    };
    check_all(&[
        cell!("impact 12 m/s", Clean, impact: fast(12.0), duration: 0.8),
        // Perfectly elastic and frictionless, nothing but the soft contacts dissipates: with
        // four PGS iterations the energy grows by 4.9e-4 J (tolerance 3.0e-4) at t = 0.18 s
        // and the guard stops it with its advice (with two it ran clean; see the elastic
        // frictionless pour in `extreme_contact_properties_run_cleanly`).
        cell!("impact 12 m/s, restitution 1, friction 0", Guard, impact: fast(12.0),
            restitution: 1.0, friction: 0.0, duration: 0.45),
        cell!("impact 15 m/s, radius 50 mm", Clean, impact: fast(15.0), r_min: 0.05,
            r_max: 0.05, duration: 2.5),
    ]);
}

#[test]
fn impacts_too_fast_for_the_prediction_distance_stop_with_the_guard() {
    // Settings made for the pour (v_max 2 m/s), balls fired at 12 and 30 m/s.
    let slow = |v: f32| {
        Some(Impact {
            speed: v,
            design_speed: 2.0,
        })
    };
    check_all(&[
        cell!("impact 12 m/s into settings for 2 m/s", Guard, impact: slow(12.0)),
        cell!("impact 30 m/s into settings for 2 m/s", Guard, impact: slow(30.0)),
    ]);
}

/// A short form of a guard error for the table: what happened and when.
fn short(e: &Error) -> String {
    match e {
        Error::Unstable { what, step, .. } => {
            let kind = if what.contains("overlap") {
                let pct = what
                    .split('(')
                    .nth(1)
                    .and_then(|t| t.split(" %").next())
                    .unwrap_or("?");
                format!("overlap {pct} % r")
            } else if what.contains("left the fixture") {
                "ball left the box".to_string()
            } else if what.contains("energy") {
                "energy grew".to_string()
            } else if what.contains("non-finite") {
                "non-finite state".to_string()
            } else {
                what.clone()
            };
            format!("guard: {kind} at step {step}")
        }
        other => format!("error: {other}"),
    }
}

/// The pour-and-settle scene of the matrix at one radius and step, summarised as a table row.
fn envelope_row(r: f32, step: Step, label: &str) -> String {
    let duration = match r {
        r if r < 0.001 => 1.0,
        r if r < 0.01 => 1.5,
        _ => 3.0,
    };
    let base = Cell {
        r_min: r,
        r_max: r,
        duration,
        ..BASE
    };
    let chosen = settings(&base);
    let dt = settings(&Cell { step, ..base }).dt;
    // At most 20000 steps a run: the smallest steps only show the first part of the pour.
    let duration = duration.min(20000.0 * dt);
    let c = Cell {
        step,
        duration,
        ..base
    };
    let crit = critical(&c);
    let o = run(&c);
    let s = &o.settings;
    let omega_dt = s.omega_dt_substep();
    let full = duration >= base.duration;
    let (result, after) = match &o.error {
        Some(e) => (short(e), "- | - | -".to_string()),
        None => {
            let p = problems(&c, &o, full);
            let result = if p.is_empty() {
                "clean".to_string()
            } else {
                format!("**runs, but** {}", p.join("; "))
            };
            let after = format!(
                "{:.0} | {:+.2} | {:.3}",
                100.0 * o.end_overlap,
                (o.e_end - o.e_start) / o.e_scale,
                o.max_speed
            );
            (result, after)
        }
    };
    format!(
        "| {:.1} | {} | {:.2e} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {:.0} | {} |",
        r * 1e3,
        label,
        dt,
        dt / chosen.dt,
        dt / crit.rayleigh_s,
        dt / crit.hertz_s,
        omega_dt,
        duration,
        result,
        100.0 * o.max_overlap,
        after,
    )
}

/// The stable envelope in radius and time step (docs/physics.md, "Stable envelope"):
/// `cargo test --test stability envelope_table -- --ignored --nocapture`.
#[test]
#[ignore = "prints the envelope table of docs/physics.md; takes a few minutes"]
fn envelope_table() {
    println!(
        "| radius (mm) | step | dt (s) | dt / chosen | dt / dt_R | dt / dt_H | omega dt_sub | \
         simulated (s) | result | deepest overlap (% r) | \
         overlap at end (% r) | energy change (M g r) | fastest at end (m/s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in [0.0005f32, 0.0025, 0.05] {
        let base = Cell {
            r_min: r,
            r_max: r,
            ..BASE
        };
        let crit = critical(&base);
        let mut steps: Vec<(Step, String)> = vec![
            (Step::Seconds(crit.dt_s), "paper 0.2 min".to_string()),
            (Step::Seconds(crit.rayleigh_s), "dt_R".to_string()),
            (Step::Seconds(crit.hertz_s), "dt_H".to_string()),
        ];
        for k in [0.25, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0] {
            steps.push((Step::Times(k), format!("{k} x chosen")));
        }
        let dt_of = |s: &Step| settings(&Cell { step: *s, ..base }).dt;
        steps.sort_by(|a, b| dt_of(&a.0).total_cmp(&dt_of(&b.0)));
        for (step, label) in steps {
            println!("{}", envelope_row(r, step, &label));
        }
    }
}

/// rapier 0.36 clamps a body's spin to pi/4 per step (`MAX_ROTATION` in its staged island
/// solver) unless the body allows fast rotation: a ball rolling faster than `pi r / (4 dt)`
/// (`0.785 v_max` under the `dt = r / v_max` rule) had its spin clipped, slipped, and friction
/// braked it (1.5 -> 0.91 m/s and 3 -> 1.64 m/s within 0.3 s). The guard cannot see that
/// (energy only falls); particles now allow fast rotation, and a ball rolling at twice the cap
/// keeps its speed.
#[test]
fn a_ball_rolling_faster_than_the_spin_cap_keeps_its_speed() {
    let r = 0.0025f32;
    let grain = Grain {
        density: 2500.0,
        friction: 0.5,
        restitution: 0.0,
        rolling_friction: 0.0,
        rolling_model: RollingModel::Constant,
    };
    let settings = SimSettings {
        sleeping: false,
        ..SimSettings::for_scene(r as f64, r as f64, 2.0, LAYERS as f64)
    };
    let cap = std::f32::consts::FRAC_PI_4 * r / settings.dt as f32;
    let mut w = World::new(grain, settings);
    w.add_fixture(
        FixtureBuilder::new("floor", Surface::new(0.5, 0.0, 0.0))
            .parts(shapes::plate(20.0, 1.0, 0.01)),
    )
    .expect("floor");
    let id = w.add_particle(Vector::new(-9.0, 0.0, r), r);
    w.run_until(0.02).expect("stable");
    let v0 = 2.0 * cap;
    w.set_particle_velocity(id, Vector::new(v0, 0.0, 0.0), Vector::new(0.0, v0 / r, 0.0));
    w.run_until(0.3).expect("stable");
    let v = w.particle(id).expect("ball").velocity.x;
    assert!(
        v > 0.98 * v0,
        "a ball rolling at {v0:.2} m/s (spin cap {cap:.2} m/s) slowed to {v:.2} m/s"
    );
}
