//! The rotating drum test as a user runs it: physics checks on the quick preset with 5 mm-radius
//! beads (larger grains allow larger steps: fast scenes).
use demcal::procedures::drum::{self, DrumConfig, Regime};
use demcal::procedures::{Fidelity, Measurement, RunOptions, TestKind};
use demcal::MaterialSpec;

mod common;
use common::beads;

fn run(spec: &MaterialSpec, seed: u64, cfg: &DrumConfig) -> Measurement {
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed,
        ..RunOptions::default()
    };
    drum::run_with(spec, &opts, cfg).expect("a stable run")
}

/// Runs two scenes on two threads (the machine has two cores).
fn run_pair(a: (MaterialSpec, u64), b: (MaterialSpec, u64)) -> (Measurement, Measurement) {
    let cfg = DrumConfig::preset(Fidelity::Quick);
    std::thread::scope(|s| {
        let ha = s.spawn(|| run(&a.0, a.1, &cfg));
        let mb = run(&b.0, b.1, &cfg);
        (ha.join().expect("thread"), mb)
    })
}

fn standard_error(m: &Measurement) -> f64 {
    m.extra
        .get("standard_error_deg")
        .and_then(|v| v.as_f64())
        .expect("the drum reports its standard error")
}

fn describe(m: &Measurement) -> String {
    format!(
        "{:.1} +- {:.1} deg (se {:.2}, {} particles, {:.1} s simulated in {:.1} s): {:?}",
        m.value,
        m.scatter,
        standard_error(m),
        m.particles,
        m.sim_s,
        m.wall_s,
        m.warnings
    )
}

#[test]
fn dynamic_angle_rises_with_particle_friction() {
    // Friction 0.1 against 0.8: since rolling is resisted inside rapier's solve, 0.2 reads
    // 33.3 deg against 38.8 at 0.8, within three standard errors (1.5 / 1.2 deg) of the quick
    // drum's avalanche cycle; 0.1 reads 28.8.
    let (low, high) = run_pair(
        (
            beads(&["particle.friction=0.1", "particle.rolling_friction=0.1"]),
            1,
        ),
        (
            beads(&["particle.friction=0.8", "particle.rolling_friction=0.1"]),
            1,
        ),
    );
    eprintln!("mu 0.1: {}\nmu 0.8: {}", describe(&low), describe(&high));
    for m in [&low, &high] {
        assert_eq!(m.test, TestKind::Drum);
        assert_eq!(m.unit, "deg");
        assert!(m.value.is_finite() && m.scatter.is_finite());
        // A free surface that stands, and a heap that flows: between the flat bed and a wall.
        assert!((10.0..70.0).contains(&m.value), "{}", describe(m));
        assert_eq!(
            m.extra.get("regime").and_then(|v| v.as_str()),
            Some("rolling")
        );
    }
    // More friction, a steeper flowing surface: by more than three combined standard errors.
    let se = standard_error(&low).hypot(standard_error(&high));
    assert!(
        high.value > low.value + 3.0 * se,
        "mu 0.8: {}\nmu 0.1: {}",
        describe(&high),
        describe(&low)
    );
}

#[test]
fn two_seeds_agree_within_their_scatter() {
    let (a, b) = run_pair((beads(&[]), 1), (beads(&[]), 2));
    eprintln!("seed 1: {}\nseed 2: {}", describe(&a), describe(&b));
    assert_ne!(
        a.trace.side_view, b.trace.side_view,
        "the seed changes the packing"
    );
    let combined = a.scatter.hypot(b.scatter);
    assert!(
        (a.value - b.value).abs() <= combined,
        "seed 1: {}\nseed 2: {}",
        describe(&a),
        describe(&b)
    );
    // The scatter is the fluctuation of a flowing surface: present, but a few degrees at most.
    for m in [&a, &b] {
        assert!(m.scatter > 0.0 && m.scatter < 8.0, "{}", describe(m));
    }
}

#[test]
fn froude_number_and_regime_follow_the_analytic_formula() {
    let g = 9.81;
    // Fr = omega^2 R / g: 1 rad/s in a 0.1 m drum is 0.1 / 9.81.
    assert!((drum::froude(1.0, 0.1, g) - 0.1 / 9.81).abs() < 1e-15);
    // The rate for a Froude number inverts it.
    for fr in [1e-4, 3e-3, 0.5, 2.0] {
        let w = drum::rate_for_froude(fr, 0.08, g);
        assert!((drum::froude(w, 0.08, g) - fr).abs() < 1e-12 * fr.max(1.0));
    }
    // Centrifuging starts where gravity no longer pulls the grains off the wall at the top:
    // omega^2 R = g.
    let w_crit = (g / 0.1f64).sqrt();
    assert_eq!(
        Regime::of(drum::froude(w_crit * 1.001, 0.1, g)),
        Regime::Centrifuging
    );
    assert_eq!(
        Regime::of(drum::froude(w_crit * 0.999, 0.1, g)),
        Regime::Cataracting
    );
    let cases = [
        (1e-5, Regime::Slumping),
        (1e-3, Regime::Rolling),
        (drum::DEFAULT_FROUDE, Regime::Rolling),
        (3e-2, Regime::Cascading),
        (0.3, Regime::Cataracting),
        (5.0, Regime::Centrifuging),
    ];
    for (fr, regime) in cases {
        assert_eq!(Regime::of(fr), regime, "Fr {fr}");
    }
    // Each regime starts at the upper bound of the one before.
    for pair in drum::REGIME_BOUNDS.windows(2) {
        assert!(pair[0].0 < pair[1].0);
        assert_eq!(Regime::of(pair[0].0), pair[1].1);
    }
}

#[test]
fn a_drum_narrower_than_eight_diameters_is_flagged() {
    let spec = beads(&[]);
    let small = run(
        &spec,
        1,
        &DrumConfig::preset(Fidelity::Quick)
            .diameter(7.0)
            .length(3.0),
    );
    let sizing: Vec<&String> = small
        .warnings
        .iter()
        .filter(|w| w.starts_with("sizing rule: drum diameter"))
        .collect();
    assert_eq!(sizing.len(), 1, "{:?}", small.warnings);
    assert!(
        sizing[0].contains("7.0 particle diameters"),
        "{}",
        sizing[0]
    );
    // The preset's drum obeys the rule (checked without running it).
    assert!(DrumConfig::preset(Fidelity::Quick).diameter >= 8.0);
    // Froude and regime are in the record and in the summary text.
    assert!(small.extra.contains_key("froude"));
    assert!(small.warnings.iter().any(|w| w.contains("regime")));
}

#[test]
fn bad_drum_settings_are_errors_not_panics() {
    let spec = beads(&[]);
    let opts = RunOptions::default();
    for cfg in [
        DrumConfig::preset(Fidelity::Quick).fill(0.0),
        DrumConfig::preset(Fidelity::Quick).fill(f64::NAN),
        DrumConfig::preset(Fidelity::Quick).froude(-1.0),
        DrumConfig::preset(Fidelity::Quick).diameter(1.0),
    ] {
        let err = drum::run_with(&spec, &opts, &cfg).expect_err("invalid drum");
        assert!(err.to_string().contains("drum."), "{err}");
    }
}
