//! The demcal side of the LIGGGHTS validation suite (`validation/`, issue #11): the reference
//! scenes built with demcal's mapping and procedures, next to what LIGGGHTS 3.8 measured
//! (`validation/liggghts/results.json`), with the CPU seconds of both codes.
//!
//! Every scene uses the decks' grains: 2.5 mm radius, density 2500, E = 5e6 Pa, nu 0.3,
//! restitution 0.5 unless varied, walls of the grain material (`material.inc`).
//!
//! | scene  | LIGGGHTS deck | demcal                                                    |
//! |--------|---------------|-----------------------------------------------------------|
//! | binary | `in.binary`   | one ball on a plate, two balls head on, no gravity        |
//! | heap   | `in.heap`     | `run repose` with the deck's fixed-base rig (flank fit)   |
//! | drum   | `in.drum`     | `run drum`: 40 d x 10 d drum, 40 % fill, Fr 3e-3          |
//! | packing| `in.packing`  | [`beds::packing`]: 2500 grains poured into a 15 d box      |
//! | tilt   | `in.tilt`     | [`beds::tilt`]: an 800-grain bed on a plate tipped 1 deg/s |
//!
//! The decks' rolling model is LIGGGHTS' `cdt` (a constant torque, type A) unless a run says
//! `epsd2`: demcal's rows use its clamped type A ([`RollingModel::Constant`]) and its
//! elastic-plastic spring ([`RollingModel::Epsd`], demcal's default) for them.
pub mod beds;

use crate::cpu;
use crate::error::{Error, Result};
use crate::fixture::{shapes, FixtureBuilder};
use crate::material::{MaterialSpec, RollingModel};
use crate::procedures::{self, common, tuning::Tuning, Fidelity, RunOptions, TestKind};
use crate::sim::{SimSettings, Vector, World};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::calibrate::Executor;

/// Grain radius of every scene, m.
pub const RADIUS: f64 = 0.0025;

/// Impact speeds of the binary scene, m/s (the deck's keys in `rebound_ratio`).
pub const IMPACT_SPEEDS: [(&str, f64); 3] = [("0.5", 0.5), ("1", 1.0), ("2", 2.0)];

/// Scenes demcal builds.
pub const SCENES: [&str; 5] = ["binary", "heap", "drum", "packing", "tilt"];

/// One row of the validation table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// The LIGGGHTS run name (`results.json`).
    pub run: String,
    /// Scene name.
    pub scene: String,
    /// What LIGGGHTS measured.
    pub liggghts: String,
    /// LIGGGHTS' CPU seconds (user + sys of its one process).
    pub liggghts_cpu_s: Option<f64>,
    /// What demcal measured (or why it has no number).
    pub demcal: String,
    /// CPU seconds of demcal's simulating thread.
    pub demcal_cpu_s: Option<f64>,
    /// demcal minus LIGGGHTS in the scene's main number (largest |gap| for the binary rows).
    pub gap: Option<f64>,
    /// The issue's acceptance band for the scene, in the main number's unit.
    pub allowed: Option<f64>,
}

/// The validation spec: the decks' grains, sliding friction `mu`, rolling friction `mur`,
/// restitution `e`, demcal's default rolling model.
pub fn grains(mu: f64, mur: f64, e: f64) -> Result<MaterialSpec> {
    let text = format!(
        r#"name = "validation beads (material.inc)"
[particle]
radius = {RADIUS}
density = 2500.0
youngs_modulus = 5.0e6
poisson_ratio = 0.3
restitution = {e}
friction = {mu}
rolling_friction = {mur}
"#
    );
    MaterialSpec::from_toml_str(&text, "<validation grains>", &[])
}

/// Rebound ratio of one ball dropped on a plate of the grain material at `v` m/s, and of two
/// balls meeting head on at a relative `v`, without gravity, with the contacts demcal designs
/// for a scene `layers` grains deep (1: the softest, 30: the stiffest).
pub fn rebound(spec: &MaterialSpec, v: f64, layers: f64) -> Result<(f64, f64)> {
    let world = |v_max: f64| {
        let mut settings = SimSettings::for_scene(RADIUS, RADIUS, v_max, layers);
        settings.gravity = 0.0;
        let mut w = World::new(common::grain(spec), settings);
        // The guard's energy check counts in M g r: there is no g here.
        w.set_guard_enabled(false);
        w
    };
    let r = RADIUS as f32;
    let vf = v as f32;
    // Long enough for a slow impact to close its 2 r gap and part again.
    let t_end = 0.05f64.max(6.0 * RADIUS / v);
    let mut w = world(2.0 * v);
    w.add_fixture(
        FixtureBuilder::new("plate", common::grain_surface(spec))
            .parts(shapes::plate(0.05, 0.05, 0.005)),
    )?;
    let ball = w.add_particle_with_velocity(
        Vector::new(0.0, 0.0, 3.0 * r),
        r,
        Vector::new(0.0, 0.0, -vf),
    );
    w.run_until(t_end)?;
    let plate = w.particle(ball).map_or(f32::NAN, |p| p.velocity.z) / vf;

    let mut w = world(v);
    let a = w.add_particle_with_velocity(
        Vector::new(-2.0 * r, 0.0, 0.0),
        r,
        Vector::new(0.5 * vf, 0.0, 0.0),
    );
    let b = w.add_particle_with_velocity(
        Vector::new(2.0 * r, 0.0, 0.0),
        r,
        Vector::new(-0.5 * vf, 0.0, 0.0),
    );
    w.run_until(t_end)?;
    let va = w.particle(a).map_or(f32::NAN, |p| p.velocity.x);
    let vb = w.particle(b).map_or(f32::NAN, |p| p.velocity.x);
    Ok((plate as f64, ((vb - va) / vf) as f64))
}

/// `in.heap`'s disc radius and rim height, m.
pub const HEAP_DISC: (f64, f64) = (0.075, 0.005);

/// ISO 4324's reading of a heap `height` m high on `in.heap`'s disc, deg:
/// `atan((height - rim) / radius)`, the reading demcal's presets use.
pub fn heap_height_reading(height: f64) -> f64 {
    ((height - HEAP_DISC.1).max(0.0) / HEAP_DISC.0)
        .atan()
        .to_degrees()
}

/// `in.heap`'s rig: a 0.075 m disc with a 5 mm rim, 5000 grains poured at 1000 grains/s from
/// a region of radius 0.015 m centred 0.10 m up, inserted at 0.3 m/s; read by the flank fit.
pub fn heap_spec(mu: f64, mur: f64) -> Result<MaterialSpec> {
    let mut spec = grains(mu, mur, 0.5)?;
    spec.rig.repose = Some(crate::material::ReposeRigSpec {
        method: crate::material::ReposeMethod::FixedBase,
        base_radius: Some(HEAP_DISC.0),
        rim_height: Some(HEAP_DISC.1),
        pour_radius: Some(0.015),
        pour_height: Some(0.10),
        pour_rate: Some(1000.0),
        pour_count: Some(5000),
        pour_speed: Some(0.3),
        ..Default::default()
    });
    spec.validate()?;
    Ok(spec)
}

/// demcal's rolling model for a LIGGGHTS run (`vars.rmodel`, `cdt` when absent): type A for
/// `cdt`, `spring` (one of demcal's two springs) for `epsd2`.
fn rolling_model(run: &Value, spring: RollingModel) -> RollingModel {
    match run
        .get("vars")
        .and_then(|v| v.get("rmodel"))
        .and_then(Value::as_str)
    {
        Some("epsd2") => spring,
        _ => RollingModel::Constant,
    }
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

fn var(run: &Value, key: &str) -> Option<f64> {
    run.get("vars").and_then(|v| num(v, key))
}

/// The binary row of one LIGGGHTS run (`vars.e`).
fn binary_row(run: &Value, mut row: Row) -> Result<Row> {
    let e = var(run, "e").ok_or_else(|| bad(&row.run, "vars.e"))?;
    let spec = grains(0.5, 0.0, e)?;
    let (ratios, cpu) = cpu::timed(|| {
        IMPACT_SPEEDS
            .iter()
            .map(|&(_, v)| rebound(&spec, v, 1.0))
            .collect::<Result<Vec<_>>>()
    });
    let ratios = ratios?;
    let theirs = |pair: &str, key: &str| {
        run.get("rebound_ratio")
            .and_then(|r| r.get(pair))
            .and_then(|p| num(p, key))
    };
    let fmt = |xs: Vec<f64>| {
        xs.iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let mut gap: f64 = 0.0;
    let (mut ours_p, mut ours_b, mut them_p, mut them_b) = (vec![], vec![], vec![], vec![]);
    for (&(key, _), &(p, b)) in IMPACT_SPEEDS.iter().zip(&ratios) {
        ours_p.push(p);
        ours_b.push(b);
        // The acceptance is against e itself (LIGGGHTS' own ratio is dt-limited at e 0.1).
        gap = [p - e, b - e]
            .into_iter()
            .fold(gap, |g, x| if x.abs() > g.abs() { x } else { g });
        them_p.push(theirs("plate", key).unwrap_or(f64::NAN));
        them_b.push(theirs("ball_ball", key).unwrap_or(f64::NAN));
    }
    row.liggghts = format!("plate {}, ball-ball {}", fmt(them_p), fmt(them_b));
    row.demcal = format!("plate {}, ball-ball {}", fmt(ours_p), fmt(ours_b));
    row.demcal_cpu_s = Some(cpu);
    row.gap = Some(gap);
    row.allowed = Some(0.05);
    Ok(row)
}

/// The heap row of one LIGGGHTS run (`vars.mu`, `vars.mur`).
fn heap_row(run: &Value, mut row: Row, ours: &Ours) -> Result<Row> {
    let mu = var(run, "mu").ok_or_else(|| bad(&row.run, "vars.mu"))?;
    let mur = var(run, "mur").ok_or_else(|| bad(&row.run, "vars.mur"))?;
    let mut spec = heap_spec(mu, mur)?;
    spec.particle.rolling_model = rolling_model(run, ours.spring);
    let opts = RunOptions {
        fidelity: Fidelity::Standard,
        seed: ours.seed,
        tuning: *ours.tuning,
        ..RunOptions::default()
    };
    let m = procedures::run(TestKind::Repose, &spec, &opts)?;
    let theirs = num(run, "angle_deg").unwrap_or(f64::NAN);
    let height = m
        .extra
        .get("heap_height_m")
        .and_then(Value::as_f64)
        .unwrap_or(f64::NAN);
    // Both sides also by the height reading: the flank fit scatters 2-3 deg between sectors.
    let their_height = num(run, "height_m").unwrap_or(f64::NAN);
    row.liggghts = format!(
        "{theirs:.1} +- {:.1} deg (height reading {:.1}, H {:.1} d)",
        num(run, "angle_scatter_deg").unwrap_or(f64::NAN),
        heap_height_reading(their_height),
        their_height / (2.0 * RADIUS)
    );
    row.demcal = format!(
        "{:.1} +- {:.1} deg (height reading {:.1}, H {:.1} d), {} on the disc",
        m.value,
        m.scatter,
        heap_height_reading(height),
        height / (2.0 * RADIUS),
        m.particles
    );
    row.demcal_cpu_s = Some(m.cost.cpu_s);
    row.gap = Some(m.value - theirs);
    row.allowed = Some(3.0);
    Ok(row)
}

/// The main number of a LIGGGHTS run of a scene demcal does not build.
fn headline(run: &Value) -> String {
    let keys = [
        ("angle_deg", "deg"),
        ("onset_deg_mean_all", "deg onset (mean displacement)"),
        ("solid_fraction", "solid fraction"),
    ];
    keys.iter()
        .find_map(|(k, what)| num(run, k).map(|x| format!("{x:.3} {what}")))
        .unwrap_or_else(|| "see validation/README.md".into())
}

/// The drum row: `in.drum`'s drum (diameter 40 d, length 10 d, 40 % fill, Fr 3e-3; grains
/// mu 0.5, mu_r 0.1) at the standard preset's stages; demcal's shell is its own rough one.
fn drum_row(run: &Value, mut row: Row, ours: &Ours) -> Result<Row> {
    use crate::procedures::drum::{self, DrumConfig};
    let mut spec = grains(0.5, 0.1, 0.5)?;
    spec.particle.rolling_model = rolling_model(run, ours.spring);
    let cfg = DrumConfig::preset(Fidelity::Standard)
        .diameter(40.0)
        .length(10.0)
        .fill(0.4)
        .froude(3e-3);
    let opts = RunOptions {
        fidelity: Fidelity::Standard,
        seed: ours.seed,
        tuning: *ours.tuning,
        ..RunOptions::default()
    };
    let (m, cpu) = cpu::timed(|| drum::run_with(&spec, &opts, &cfg));
    let m = m?;
    let theirs = num(run, "angle_deg").unwrap_or(f64::NAN);
    let spread = num(run, "angle_scatter_deg").unwrap_or(f64::NAN);
    row.liggghts = format!("{theirs:.1} +- {spread:.1} deg over the snapshots");
    row.demcal = format!(
        "{:.1} +- {:.1} deg, {} grains",
        m.value, m.scatter, m.particles
    );
    row.demcal_cpu_s = Some(cpu);
    row.gap = Some(m.value - theirs);
    // The acceptance: within LIGGGHTS' own snapshot scatter.
    row.allowed = Some(spread);
    Ok(row)
}

/// The packing row (`vars.mu`: grains and walls).
fn packing_row(run: &Value, mut row: Row, ours: &Ours) -> Result<Row> {
    let mu = var(run, "mu").ok_or_else(|| bad(&row.run, "vars.mu"))?;
    let spec = grains(mu, 0.0, 0.5)?;
    let (p, cpu) = cpu::timed(|| beds::packing(&spec, ours.seed, ours.tuning));
    let p = p?;
    let theirs = num(run, "solid_fraction").unwrap_or(f64::NAN);
    let contacts = |per_grain: Option<f64>, overlap: Option<f64>| match (per_grain, overlap) {
        (Some(z), Some(o)) => format!(", {z:.2} contacts a grain overlapping {:.2} % r", 100.0 * o),
        _ => String::new(),
    };
    row.liggghts = format!(
        "solid fraction {theirs:.3}, surface {:.1} mm{}",
        1e3 * num(run, "surface_height_m").unwrap_or(f64::NAN),
        contacts(num(run, "contacts_per_grain"), num(run, "mean_overlap_r"))
    );
    row.demcal = format!(
        "solid fraction {:.3}, surface {:.1} mm, {} grains{}",
        p.solid_fraction,
        1e3 * p.surface_m,
        p.grains,
        contacts(
            Some(p.contacts.per_grain),
            Some(p.contacts.mean_over_radius)
        )
    );
    row.demcal_cpu_s = Some(cpu);
    // The acceptance: within 2 % (relative).
    row.gap = Some(p.solid_fraction / theirs - 1.0);
    row.allowed = Some(0.02);
    Ok(row)
}

/// The tilted-bed row (`vars.mu` grains, `vars.muw` plate, `vars.mur` both).
fn tilt_row(run: &Value, mut row: Row, ours: &Ours) -> Result<Row> {
    let get = |k: &str| var(run, k).ok_or_else(|| bad(&row.run, &format!("vars.{k}")));
    let (mu, muw, mur) = (get("mu")?, get("muw")?, get("mur")?);
    let mut spec = grains(mu, mur, 0.5)?;
    spec.particle.rolling_model = rolling_model(run, ours.spring);
    let (t, cpu) = cpu::timed(|| beds::tilt(&spec, muw, mur, ours.seed, ours.tuning));
    let t = t?;
    let theirs = num(run, "onset_deg_mean_all");
    let onset = |x: Option<f64>| x.map_or("not reached".into(), |x| format!("{x:.1} deg"));
    row.liggghts = format!(
        "onset {} (atan muw {:.1})",
        onset(theirs),
        muw.atan().to_degrees()
    );
    row.demcal = format!(
        "onset {} (run to {:.1} deg), {} grains",
        onset(t.onset_deg),
        t.max_tilt_deg,
        t.grains
    );
    row.demcal_cpu_s = Some(cpu);
    row.gap = t.onset_deg.zip(theirs).map(|(a, b)| a - b);
    row.allowed = Some(2.0);
    Ok(row)
}

fn bad(run: &str, key: &str) -> Error {
    Error::Setup(format!("results.json: run '{run}' has no {key}"))
}

/// The scene a LIGGGHTS scene name belongs to: variants (heap_seeds, binary_dt,
/// tilt_epsd2...) belong to their scene.
pub fn family(scene: &str) -> &str {
    scene.split('_').next().unwrap_or(scene)
}

/// Whether `wanted` (a `--scenes` entry) names the LIGGGHTS run `run`: its name, its scene or
/// its scene's family.
pub fn names(run: &Value, wanted: &str) -> bool {
    let text = |key| run.get(key).and_then(Value::as_str);
    let scene = text("scene").unwrap_or("?");
    text("run") == Some(wanted) || scene == wanted || family(scene) == wanted
}

/// demcal's seed for a LIGGGHTS run: 1, and 2, 3, ... for LIGGGHTS' further seeds of the same
/// scene family and deck variables (all but the seed) among `earlier`, the runs listed before
/// it. It depends on the reference alone, not on which runs `--scenes` picks.
fn demcal_seed(earlier: &[Value], run: &Value) -> u64 {
    let setup = |r: &Value| {
        let scene = r.get("scene").and_then(Value::as_str).unwrap_or("?");
        let mut vars = r.get("vars").cloned().unwrap_or(Value::Null);
        if let Some(v) = vars.as_object_mut() {
            v.remove("seed");
        }
        (family(scene).to_string(), vars)
    };
    let this = setup(run);
    1 + earlier.iter().filter(|r| setup(r) == this).count() as u64
}

/// Runs demcal's side of every LIGGGHTS run in `reference` (the parsed `results.json`) whose
/// name, scene or scene family is in `scenes`; `progress` hears each run's name before it
/// starts and its result when it ends; the scenes run in parallel on `executor`. Scenes demcal
/// does not build yet get a row that says so.
/// `tuning` turns demcal's settings for every scene but the binary impacts (`demcal validate
/// --knob`: does a knob close a gap?); `spring` is demcal's model for LIGGGHTS' `epsd2` rows
/// (`demcal validate --spring`).
pub fn run(
    reference: &Value,
    scenes: &[String],
    tuning: &Tuning,
    spring: RollingModel,
    executor: &Executor,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Vec<Row>> {
    let runs = reference
        .get("results")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::Setup("results.json has no 'results' list".into()))?;
    let mut wanted = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        if scenes.iter().any(|s| names(r, s)) {
            wanted.push((r, demcal_seed(&runs[..i], r)));
        }
    }
    // One scene a core (or an array task); each row's CPU time is its own thread's.
    match executor {
        Executor::Local => Ok(wanted
            .par_iter()
            .map(|&(r, seed)| {
                let ours = Ours {
                    seed,
                    tuning,
                    spring,
                };
                one_row(r, &ours, progress)
            })
            .collect()),
        Executor::Slurm(slurm) => {
            let jobs: Vec<SceneJob> = wanted
                .iter()
                .map(|&(r, seed)| SceneJob {
                    run: r.clone(),
                    seed,
                    tuning: *tuning,
                    spring,
                })
                .collect();
            let rows = slurm.map_jobs(SCENE_JOBS, &jobs, &|i,
                                                            _: &std::result::Result<
                Row,
                String,
            >| {
                progress(
                    jobs[i]
                        .run
                        .get("run")
                        .and_then(Value::as_str)
                        .unwrap_or("?"),
                )
            })?;
            Ok(rows
                .into_iter()
                .zip(&jobs)
                .map(|(r, job)| r.unwrap_or_else(|e| lost_row(&job.run, e)))
                .collect())
        }
    }
}

/// The name of the validation's batches for `demcal worker`.
pub const SCENE_JOBS: &str = "validate";

/// One scene of the validation, as an array task of [`Executor::Slurm`] reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneJob {
    /// The LIGGGHTS run (its entry of `results.json`).
    pub run: Value,
    /// demcal's seed for it.
    pub seed: u64,
    /// demcal's knobs.
    pub tuning: Tuning,
    /// demcal's model for LIGGGHTS' `epsd2` rolling spring.
    #[serde(default)]
    pub spring: RollingModel,
}

/// Runs one scene job: its row of the table.
pub fn run_job(job: &SceneJob) -> Row {
    let ours = Ours {
        seed: job.seed,
        tuning: &job.tuning,
        spring: job.spring,
    };
    one_row(&job.run, &ours, &|_| {})
}

/// The row of a scene whose array task left no result.
fn lost_row(r: &Value, why: String) -> Row {
    Row {
        run: r
            .get("run")
            .and_then(Value::as_str)
            .unwrap_or("?")
            .to_string(),
        scene: r
            .get("scene")
            .and_then(Value::as_str)
            .unwrap_or("?")
            .to_string(),
        liggghts: headline(r),
        liggghts_cpu_s: num(r, "cpu_s"),
        demcal: format!("failed: {why}"),
        demcal_cpu_s: None,
        gap: None,
        allowed: None,
    }
}

/// How demcal runs its side of a LIGGGHTS run: its seed, its knobs and its model for the
/// `epsd2` spring.
struct Ours<'a> {
    seed: u64,
    tuning: &'a Tuning,
    spring: RollingModel,
}

/// demcal's side of one LIGGGHTS run; a scene that fails is a row that says why.
fn one_row(r: &Value, ours: &Ours, progress: &(dyn Fn(&str) + Sync)) -> Row {
    let name = r.get("run").and_then(Value::as_str).unwrap_or("?");
    let scene = r.get("scene").and_then(Value::as_str).unwrap_or("?");
    let row = Row {
        run: name.to_string(),
        scene: scene.to_string(),
        liggghts: String::new(),
        liggghts_cpu_s: num(r, "cpu_s"),
        demcal: String::new(),
        demcal_cpu_s: None,
        gap: None,
        allowed: None,
    };
    progress(name);
    let failed = |e: Error, row: Row| Row {
        liggghts: headline(r),
        demcal: format!("failed: {e}"),
        ..row
    };
    let result = match scene {
        // LIGGGHTS' dt variant: demcal's side is the same impact.
        "binary" | "binary_dt" => binary_row(r, row.clone()),
        "heap" | "heap_seeds" | "heap_epsd2" => heap_row(r, row.clone(), ours),
        "drum" | "drum_seeds" | "drum_epsd2" | "drum_epsd2_seeds" => drum_row(r, row.clone(), ours),
        "packing" | "packing_seeds" => packing_row(r, row.clone(), ours),
        "tilt" | "tilt_epsd2" | "tilt_epsd2_seeds" => tilt_row(r, row.clone(), ours),
        // Young's modulus does not enter demcal's contacts: its side is the heap at E 5 MPa.
        "heap_stiff" => Ok(Row {
            liggghts: format!(
                "{:.1} +- {:.1} deg at E {:.0e} Pa",
                num(r, "angle_deg").unwrap_or(f64::NAN),
                num(r, "angle_scatter_deg").unwrap_or(f64::NAN),
                var(r, "E").unwrap_or(f64::NAN)
            ),
            demcal: "as the E 5 MPa heap: E does not enter demcal's contacts".into(),
            ..row.clone()
        }),
        "packing_stiff" => Ok(Row {
            liggghts: format!(
                "solid fraction {:.3} at E {:.0e} Pa",
                num(r, "solid_fraction").unwrap_or(f64::NAN),
                var(r, "E").unwrap_or(f64::NAN)
            ),
            demcal: "as the E 5 MPa packing: E does not enter demcal's contacts".into(),
            ..row.clone()
        }),
        "heap_long" => Ok(Row {
            liggghts: format!("{:.1} deg at 10 s", num(r, "angle_deg").unwrap_or(f64::NAN)),
            demcal: "as the 7 s run: demcal settles until at rest".into(),
            ..row.clone()
        }),
        _ => Ok(Row {
            liggghts: headline(r),
            demcal: "no demcal scene yet".into(),
            ..row.clone()
        }),
    };
    let done = result.unwrap_or_else(|e| failed(e, row));
    let cpu = done
        .demcal_cpu_s
        .map_or(String::new(), |c| format!(" ({c:.1} s CPU)"));
    progress(&format!("{name}: {}{cpu}", done.demcal));
    done
}

/// The rows as a markdown table.
pub fn table(rows: &[Row]) -> String {
    let opt = |x: Option<f64>, p: usize| x.map_or("-".into(), |x| format!("{x:.p$}"));
    let mut s = String::from(
        "| run | LIGGGHTS | CPU s | demcal | CPU s | gap (allowed) |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let gap = match (r.gap, r.allowed) {
            (Some(g), Some(a)) => {
                let verdict = if g.abs() <= a { "ok" } else { "out" };
                // The band to three decimals (a snapshot scatter is 0.7814779...).
                let a = (a * 1e3).round() / 1e3;
                format!("{g:+.3} ({a}) {verdict}")
            }
            _ => "-".into(),
        };
        s += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.run,
            r.liggghts,
            opt(r.liggghts_cpu_s, 2),
            r.demcal,
            opt(r.demcal_cpu_s, 2),
            gap
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_heap_scene_is_the_decks_rig_and_a_valid_spec() {
        let spec = heap_spec(0.5, 0.1).expect("valid");
        let rig = procedures::repose::resolve_rig(&spec, &RunOptions::default());
        assert_eq!(rig.pour_count, Some(5000));
        assert_eq!(rig.pour_rate, Some(1000.0));
        assert!((rig.base_radius - 0.075).abs() < 1e-12);
        assert!((rig.rim_height - 0.005).abs() < 1e-12);
        assert!((spec.particle.rolling_friction - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_height_reading_is_iso_4324s_above_the_rim() {
        // A heap 8 d (0.04 m) high on the 0.075 m disc with its 5 mm rim: atan(0.035 / 0.075).
        assert!((heap_height_reading(0.04) - 25.02).abs() < 0.01);
        assert_eq!(heap_height_reading(0.004), 0.0);
    }

    #[test]
    fn rows_without_a_demcal_scene_say_so_and_unasked_scenes_are_skipped() {
        let reference = serde_json::json!({"results": [
            {"run": "shear_a", "scene": "shear", "cpu_s": 22.7, "angle_deg": 31.0},
            {"run": "binary_e0.5", "scene": "binary", "vars": {"e": 0.5}},
        ]});
        let rows_for = |reference: &Value, wanted: &str| {
            run(
                reference,
                &[wanted.to_string()],
                &Tuning::default(),
                RollingModel::Epsd,
                &Executor::Local,
                &|_| {},
            )
            .expect("rows")
        };
        let rows = rows_for(&reference, "shear");
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].demcal, "no demcal scene yet");
        assert_eq!(rows[0].liggghts_cpu_s, Some(22.7));
        assert!(table(&rows).contains("| shear_a | 31.000 deg |"));
        // One run of a scene, by its name.
        let reference = serde_json::json!({"results": [
            {"run": "shear_a", "scene": "shear_x", "cpu_s": 1.0, "angle_deg": 31.0},
            {"run": "shear_b", "scene": "shear_x", "cpu_s": 2.0, "angle_deg": 32.0},
        ]});
        let rows = rows_for(&reference, "shear_b");
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].run, "shear_b");
    }

    #[test]
    fn further_liggghts_seeds_of_a_setup_get_demcal_seeds_2_3_whatever_is_selected() {
        let heap = |run: &str, scene: &str, mur: f64, seed: u64| {
            let vars = serde_json::json!({"mu": 0.5, "mur": mur, "seed": seed});
            serde_json::json!({"run": run, "scene": scene, "vars": vars})
        };
        let runs = [
            heap("a", "heap", 0.0, 11),
            heap("b", "heap", 0.1, 11),
            heap("b2", "heap_seeds", 0.1, 22),
            heap("a2", "heap_seeds", 0.0, 22),
            heap("a3", "heap_seeds", 0.0, 33),
            serde_json::json!({"run": "p", "scene": "packing", "vars": {"mu": 0.5, "seed": 22}}),
            serde_json::json!({"run": "p2", "scene": "packing_seeds", "vars": {"mu": 0.5, "seed": 3}}),
            // Same variables, another family: a first seed.
            serde_json::json!({"run": "t", "scene": "tilt", "vars": {"mu": 0.5, "seed": 33}}),
        ];
        let seeds: Vec<u64> = (0..runs.len())
            .map(|i| demcal_seed(&runs[..i], &runs[i]))
            .collect();
        assert_eq!(seeds, [1, 1, 2, 2, 3, 1, 2, 1]);
    }
}
