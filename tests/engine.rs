//! `[engine]`: the user's rapier step and solver in the spec.
//!
//! | stage                  | what is checked                                                  |
//! |------------------------|------------------------------------------------------------------|
//! | spec                   | every profile parses; every key is range-checked by name          |
//! | refusal                | an engine the grains cannot hold at is refused, naming the key;  |
//! |                        | the least change it names holds, and the guard agrees            |
//! | the scene              | a user's scene gets the rapier parameters every test ran at      |
//! | the calibrated file    | `calibrated.toml` round-trips its engine                         |
//! | a game's box fill      | the game sand's fills hold at its 1/90 s, where grains poured    |
//! |                        | from above the rim sank half a radius into the bare floor        |
use demcal::calibrate::{calibrate_with, AnalyticEvaluator, CalibrateOptions};
use demcal::procedures::{self, engine_plan, Fidelity, RunOptions, TestKind};
use demcal::sim::engine::{EngineSpec, Profile};
use demcal::sim::World;
use demcal::{Error, MaterialSpec};
use rapier3d::prelude::IntegrationParameters;

/// Dry sand coarse-grained to grains a game would use (5-7.5 mm).
fn coarse_sand(overrides: &[&str]) -> MaterialSpec {
    let mut set = vec![
        "particle.radius_min=0.005".to_string(),
        "particle.radius_max=0.0075".to_string(),
    ];
    set.extend(overrides.iter().map(|s| s.to_string()));
    let text = std::fs::read_to_string("fixtures/materials/dry_sand.toml").expect("shipped spec");
    MaterialSpec::from_toml_str(&text, "dry_sand.toml", &set).expect("valid spec")
}

fn field(e: &Error) -> String {
    match e {
        Error::Invalid { field, .. } => field.clone(),
        other => panic!("not a field error: {other}"),
    }
}

#[test]
fn every_profile_parses_and_every_key_is_range_checked_by_name() {
    for p in Profile::ALL {
        let s = coarse_sand(&[&format!("engine.profile=\"{}\"", p.name())]);
        assert_eq!(s.engine().profile, p);
    }
    let bad = [
        ("engine.dt=0.5", "engine.dt"),
        ("engine.dt=0", "engine.dt"),
        ("engine.substeps=0", "engine.substeps"),
        ("engine.substeps=5000", "engine.substeps"),
        ("engine.pgs_iterations=0", "engine.pgs_iterations"),
        ("engine.contact_hz=0", "engine.contact_hz"),
        ("engine.contact_hz=1e9", "engine.contact_hz"),
        ("engine.contact_damping=-1", "engine.contact_damping"),
        ("engine.static_contact_hz=-5", "engine.static_contact_hz"),
        ("engine.prediction_distance=0", "engine.prediction_distance"),
        ("engine.prediction_distance=3", "engine.prediction_distance"),
        ("engine.length_unit=0", "engine.length_unit"),
        ("engine.length_unit=1000", "engine.length_unit"),
        ("engine.gravity=0", "engine.gravity"),
        ("engine.gravity=1e4", "engine.gravity"),
    ];
    let text = std::fs::read_to_string("fixtures/materials/dry_sand.toml").expect("spec");
    for (set, name) in bad {
        let e = MaterialSpec::from_toml_str(&text, "t", &[set.to_string()]).expect_err(set);
        assert_eq!(field(&e), name, "{set}: {e}");
    }
    // Unknown keys and profiles are parse errors that name them.
    for (set, word) in [
        ("engine.fps=60", "fps"),
        ("engine.profile=\"warp\"", "warp"),
    ] {
        let e = MaterialSpec::from_toml_str(&text, "t", &[set.to_string()]).expect_err(set);
        assert!(e.to_string().contains(word), "{set}: {e}");
    }
}

#[test]
fn an_engine_the_grains_cannot_hold_at_is_refused_and_the_least_change_holds() {
    let spec = coarse_sand(&["engine.profile=\"rapier-default\""]);
    let e = procedures::check_engine(&spec, Fidelity::Quick).expect_err("30 Hz contacts");
    assert!(
        ["engine.contact_hz", "engine.prediction_distance"].contains(&field(&e).as_str()),
        "{e}"
    );
    let text = e.to_string();
    let least = text
        .split("every test holds with [engine] ")
        .nth(1)
        .and_then(|t| t.split(';').next())
        .expect("the least change");
    // The change it names, applied as the user would, holds every test.
    let keys: Vec<String> = least
        .split(", ")
        .map(|kv| format!("engine.{}", kv.replace(" = ", "=")))
        .collect();
    assert!(
        keys.iter().any(|k| k.starts_with("engine.contact_hz=")),
        "{least}"
    );
    let mut set: Vec<&str> = vec!["engine.profile=\"rapier-default\""];
    set.extend(keys.iter().map(String::as_str));
    let fixed = coarse_sand(&set);
    procedures::check_engine(&fixed, Fidelity::Quick).expect("the named change holds");
    // demcal's own settings hold every shipped material.
    for m in ["dry_sand", "glass_beads", "plastic_pellets", "wheat"] {
        let text = std::fs::read_to_string(format!("fixtures/materials/{m}.toml")).expect("spec");
        let s = MaterialSpec::from_toml_str(&text, m, &[]).expect("valid");
        procedures::check_engine(&s, Fidelity::Quick).expect(m);
    }
}

#[test]
fn the_guard_agrees_with_the_refusal() {
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    let halts = |spec: &MaterialSpec, test: TestKind| {
        let plan = engine_plan(spec, Fidelity::Quick);
        let p = plan.iter().find(|p| p.test == test).expect("planned");
        assert!(!p.assessment.holds(), "{} expected to hold", test.name());
        match procedures::run(test, spec, &opts) {
            Err(Error::Unstable { what, .. }) => {
                eprintln!("{}: the guard stopped: {what}", test.name())
            }
            other => panic!("{} held: {other:?}", test.name()),
        }
    };
    // A game's 1/60 s: the heap's pour travels 5.4 radii a step and halts (at its 4th step).
    let game = coarse_sand(&["engine.profile=\"game\""]);
    halts(&game, TestKind::Repose);
    // rapier's defaults: 30 Hz contacts cannot carry the slide's bed (1.5 layers).
    halts(
        &coarse_sand(&["engine.profile=\"rapier-default\""]),
        TestKind::Slide,
    );
    // The step check names holds the bed, and the test runs at it.
    let e = procedures::check_engine(&game, Fidelity::Quick).expect_err("refused");
    let dt: f64 = e
        .to_string()
        .split("[engine] dt = ")
        .nth(1)
        .and_then(|t| t.split([';', ',']).next())
        .and_then(|t| t.trim().parse().ok())
        .expect("the step that holds");
    let held = coarse_sand(&["engine.profile=\"game\"", &format!("engine.dt={dt}")]);
    procedures::check_engine(&held, Fidelity::Quick).expect("the named step holds");
    let m = procedures::run(TestKind::Slide, &held, &opts).expect("holds");
    let step = m.sim_s / m.cost.steps as f64;
    assert!(
        (step - dt).abs() < 1e-3 * dt,
        "stepped at {step} s, not {dt}"
    );
    assert!(m.value > 5.0 && m.value < 60.0, "onset {} deg", m.value);
}

/// The integration parameters' fields, named, as a user's scene and demcal's world set them.
fn fields(p: &IntegrationParameters) -> Vec<(&'static str, f64)> {
    vec![
        ("dt", p.dt as f64),
        ("num_solver_iterations", p.num_solver_iterations as f64),
        (
            "num_internal_pgs_iterations",
            p.num_internal_pgs_iterations as f64,
        ),
        (
            "contact_softness.natural_frequency",
            p.contact_softness.natural_frequency as f64,
        ),
        (
            "contact_softness.damping_ratio",
            p.contact_softness.damping_ratio as f64,
        ),
        (
            "static_contact_softness.natural_frequency",
            p.static_contact_softness.natural_frequency as f64,
        ),
        ("length_unit", p.length_unit as f64),
        (
            "normalized_allowed_linear_error",
            p.normalized_allowed_linear_error as f64,
        ),
        (
            "normalized_max_corrective_velocity",
            p.normalized_max_corrective_velocity as f64,
        ),
        (
            "normalized_prediction_distance",
            p.normalized_prediction_distance as f64,
        ),
        (
            "normalized_max_linear_velocity",
            p.normalized_max_linear_velocity as f64,
        ),
        (
            "normalized_contact_recycle_distance",
            p.normalized_contact_recycle_distance as f64,
        ),
        ("warmstart_joints", p.warmstart_joints as u8 as f64),
    ]
}

#[test]
fn a_user_scene_gets_the_rapier_parameters_every_test_ran_at() {
    for profile in ["game", "robot"] {
        let spec = coarse_sand(&[&format!("engine.profile=\"{profile}\"")]);
        let user = spec.integration_parameters();
        let gravity = spec.scene_settings().gravity;
        for plan in engine_plan(&spec, Fidelity::Quick) {
            let world = World::new(demcal::procedures::common::grain(&spec), plan.settings);
            let ours = world.integration_parameters();
            for ((name, a), (_, b)) in fields(ours).into_iter().zip(fields(&user)) {
                assert_eq!(a, b, "{profile}, {} test: {name}", plan.test.name());
            }
            assert_eq!(*ours, user, "{profile}, {} test", plan.test.name());
            assert_eq!(world.gravity().z, -gravity);
        }
    }
    // Without an engine a scene gets demcal's scene design, as before.
    let plain = coarse_sand(&[]);
    let mut p = IntegrationParameters::default();
    demcal::sim::SimSettings::for_particles(0.005, 0.0075, 2.0).apply(&mut p);
    assert_eq!(plain.integration_parameters(), p);
}

#[test]
fn calibrated_toml_round_trips_its_engine() {
    let spec = coarse_sand(&[
        "engine.profile=\"game\"",
        "engine.dt=0.008",
        "engine.substeps=6",
    ]);
    let out = std::env::temp_dir().join(format!("demcal-engine-{}", std::process::id()));
    let options = CalibrateOptions {
        out_dir: out.clone(),
        quiet: true,
        ..Default::default()
    };
    let cal = calibrate_with(&spec, &options, &AnalyticEvaluator::default())
        .map_err(|s| s.error)
        .expect("calibrates");
    demcal::report::write_outputs(&out, &cal, None).expect("outputs");
    let text = std::fs::read_to_string(out.join("calibrated.toml")).expect("calibrated.toml");
    let back = MaterialSpec::from_toml_str(&text, "calibrated.toml", &[]).expect("loads");
    assert_eq!(back.engine, spec.engine);
    assert_eq!(
        back.engine,
        Some(EngineSpec {
            dt: Some(0.008),
            substeps: Some(6),
            ..EngineSpec::of(Profile::Game)
        })
    );
    assert_eq!(back.integration_parameters(), spec.integration_parameters());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn the_game_sands_box_fill_holds_at_its_game_step() {
    // At rapier's soft default contacts and 1/90 s, grains poured from above the rim landed on
    // the bare floor at 1.5 m/s and sank 52 % of a radius in one step: seeds 3 and 13 halted
    // at t = 0.18 s. The pour now rides the bulk and they land at about half that speed.
    let text = std::fs::read_to_string("fixtures/materials/dry_sand_game.toml").expect("spec");
    let spec = MaterialSpec::from_toml_str(&text, "dry_sand_game.toml", &[]).expect("valid");
    let fill = |seed: u64| {
        let opts = RunOptions {
            fidelity: Fidelity::Quick,
            seed,
            ..RunOptions::default()
        };
        procedures::run(TestKind::Volume, &spec, &opts)
    };
    let (three, thirteen) = std::thread::scope(|s| {
        let other = s.spawn(|| fill(13));
        (fill(3), other.join().expect("thread"))
    });
    for (seed, m) in [(3, three), (13, thirteen)] {
        let m = m.unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        // A poured bulk of frictional spheres: solid fraction 0.54-0.62 (see tests/procedures.rs).
        let phi = m.value / spec.particle.density;
        assert!(
            (0.54..=0.62).contains(&phi),
            "seed {seed}: solid fraction {phi}"
        );
    }
}
