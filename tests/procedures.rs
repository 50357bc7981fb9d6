//! The three calibration tests as a user runs them: physics checks on the quick preset with
//! 5 mm-radius beads (larger grains allow larger steps: fast scenes).
use demcal::procedures::{self, Fidelity, Measurement, RunOptions, TestKind};
use demcal::MaterialSpec;

mod common;
use common::{beads, heap_beads, SMALL_HEAP};

fn run(kind: TestKind, spec: &MaterialSpec) -> Measurement {
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    procedures::run(kind, spec, &opts).expect("a stable run")
}

/// Runs two specs on two threads (the machine has two cores).
fn run_pair(kind: TestKind, a: MaterialSpec, b: MaterialSpec) -> (Measurement, Measurement) {
    std::thread::scope(|s| {
        let ha = s.spawn(|| run(kind, &a));
        let mb = run(kind, &b);
        (ha.join().expect("thread"), mb)
    })
}

#[test]
fn volume_test_packs_in_the_poured_range_and_denser_when_frictionless() {
    let (rough, smooth) = run_pair(
        TestKind::Volume,
        beads(&["particle.friction=0.4"]),
        beads(&[
            "particle.friction=0",
            "particle.rolling_friction=0",
            "surfaces.steel.friction=0",
            "surfaces.steel.rolling_friction=0",
        ]),
    );
    let phi = |m: &Measurement| m.value / 2500.0;
    // Poured frictional spheres: 0.57-0.62 (Silbert 2010); the 8-diameter box of the quick preset
    // loses ~2 % to the looser layer along its walls (0.578 in the 10-diameter standard box).
    assert!(
        (0.54..=0.62).contains(&phi(&rough)),
        "mu 0.4: solid fraction {}",
        phi(&rough)
    );
    assert!(
        phi(&smooth) > phi(&rough) + 0.02,
        "frictionless {} vs mu 0.4 {}",
        phi(&smooth),
        phi(&rough)
    );
    for m in [&rough, &smooth] {
        assert!(
            !m.warnings.iter().any(|w| w.contains("above the rim")),
            "{:?}",
            m.warnings
        );
        assert!(
            !m.warnings.iter().any(|w| w.starts_with("sizing rule")),
            "{:?}",
            m.warnings
        );
        assert_eq!(m.unit, "kg/m^3");
    }
}

#[test]
fn slide_onset_rises_with_surface_friction_and_low_surface_rolling_measures_rolling() {
    let low = |mu: f64| {
        beads(&[
            "particle.friction=0.5",
            "particle.rolling_friction=0.1",
            &format!("surfaces.steel.friction={mu}"),
            &format!("surfaces.steel.rolling_friction={mu}"),
        ])
    };
    let (a, b) = run_pair(TestKind::Slide, low(0.25), low(0.6));
    assert!(
        b.value > a.value + 1.5,
        "onset {} deg at mu 0.25, {} deg at mu 0.6",
        a.value,
        b.value
    );
    // The rolling regime: surface rolling 0.05 under sliding 0.3. The bottom layer rolls out
    // from under the bed long before the bulk could slide at atan(0.3) = 16.7 deg: the onset
    // comes earlier than on a surface that is less slippery (0.25) but resists rolling as much
    // as it resists sliding. (The layer above resists its rolling too, with the grains' own
    // 0.1: measured 8.6 deg with the rolling joints, 5.1 deg when rolling was resisted after
    // rapier's solve.)
    let rolling = run(
        TestKind::Slide,
        &beads(&[
            "surfaces.steel.friction=0.3",
            "surfaces.steel.rolling_friction=0.05",
        ]),
    );
    assert!(
        rolling.value < 0.6 * 0.3f64.atan().to_degrees() && rolling.value + 2.0 < a.value,
        "rolling regime onset {:.1} deg; sliding regime on mu 0.25: {:.1} deg",
        rolling.value,
        a.value
    );
    assert!(
        rolling
            .warnings
            .iter()
            .any(|w| w.contains("once the bulk slid")),
        "stopped early: {:?}",
        rolling.warnings
    );
}

#[test]
fn when_grains_cannot_roll_the_bed_slides_at_atan_mu_like_a_block() {
    // The analytic limit: a bed whose grains resist rolling more than the slope can drive
    // (rolling friction 0.5 > tan 21.8 deg, no rotation locked) is a rigid block on the chute
    // floor, which slides once tan(theta) = mu_surface (side walls and tipping add a little).
    // With rolling resisted after rapier's solve instead of inside it, this bed slid at 2-3 deg.
    let unrollable = |mu: f64| {
        beads(&[
            "particle.friction=0.8",
            "particle.rolling_friction=0.5",
            &format!("surfaces.steel.friction={mu}"),
            "surfaces.steel.rolling_friction=0.5",
        ])
    };
    let (a, b) = run_pair(TestKind::Slide, unrollable(0.25), unrollable(0.4));
    for (m, mu) in [(a, 0.25f64), (b, 0.4)] {
        let block = mu.atan().to_degrees();
        assert!(
            (m.value - block).abs() <= 2.0,
            "mu {mu}: onset {:.1} deg, atan(mu) = {block:.1} deg",
            m.value
        );
        // A block: its base layer moved with it.
        assert_eq!(m.extra["failure_mode"], "sliding", "{:?}", m.extra);
    }
}

#[test]
fn a_weak_bed_on_a_rough_surface_fails_inside_the_bulk_and_says_so() {
    // Grains that barely resist each other (friction 0.1, free rolling) on a surface that
    // holds them (friction 0.9, rolling 0.9): the bulk shears over its base layer, which stays
    // on the floor, long before atan(0.9) = 42 deg. The base layer is the grains within a
    // diameter of the floor, so the bed is 2.5 d deep (0.025 m), not the quick preset's 1.5 d:
    // a bulk to shear needs layers above the base (at 1.5 d the base moved 0.2 of the bulk).
    let m = run(
        TestKind::Slide,
        &beads(&[
            "particle.friction=0.1",
            "particle.rolling_friction=0.0",
            "surfaces.steel.friction=0.9",
            "surfaces.steel.rolling_friction=0.9",
            "rig.slide.depth=0.025",
        ]),
    );
    assert_eq!(m.extra["failure_mode"], "internal", "{:?}", m.extra);
    let base = m.extra["base_displacement_d"].as_f64().expect("base");
    let bulk = m.extra["bulk_displacement_d"].as_f64().expect("bulk");
    assert!(base < 0.1 * bulk, "base {base} d, bulk {bulk} d");
    assert!(m.value < 30.0, "onset {} deg", m.value);
    assert!(
        m.warnings
            .iter()
            .any(|w| w.contains("failed inside the bulk")),
        "{:?}",
        m.warnings
    );
}

#[test]
fn a_seed_reproduces_a_run_exactly() {
    let spec = beads(&[
        "surfaces.steel.friction=0.3",
        "surfaces.steel.rolling_friction=0.3",
    ]);
    let (a, b) = run_pair(TestKind::Slide, spec.clone(), spec);
    assert_eq!(a.value, b.value);
    assert_eq!(a.particles, b.particles);
    assert_eq!(a.sim_s, b.sim_s);
}

#[test]
fn repose_angle_rises_with_particle_friction() {
    let pile = |mu: f64| {
        let mut set: Vec<String> = SMALL_HEAP.iter().map(|s| s.to_string()).collect();
        set.extend([
            format!("particle.friction={mu}"),
            format!("particle.rolling_friction={mu}"),
            "surfaces.steel.friction=0.5".into(),
            "surfaces.steel.rolling_friction=0.5".into(),
        ]);
        beads(&set.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let (low, high) = run_pair(TestKind::Repose, pile(0.1), pile(0.6));
    assert!(
        high.value > low.value,
        "repose {} deg at mu 0.1, {} deg at mu 0.6",
        low.value,
        high.value
    );
    assert!(low.value > 3.0 && high.value < 45.0);
    assert!(high.scatter >= 0.0 && high.trace.profile.len() > 20);
}

#[test]
fn a_fixed_base_heap_rises_with_rolling_friction() {
    // Zhou et al. (2001, 2002): the angle of repose rises with rolling friction. LIGGGHTS 3.8
    // on the same kind of rig (validation/) piles these grains at 23.7 deg without rolling
    // resistance and 30-34 deg at 0.1-0.3. With rolling resisted after rapier's solve instead of
    // inside it, quick heaps read 1.1 deg at rolling 0.02 and 8.2 deg at 0.3.
    let (free, resisted) = run_pair(TestKind::Repose, heap_beads(0.5, 0.0), heap_beads(0.5, 0.3));
    for m in [&free, &resisted] {
        assert_eq!(
            m.extra.get("reached_rim"),
            Some(&serde_json::json!(true)),
            "{:?}",
            m.extra
        );
    }
    assert!(
        free.value >= 12.0,
        "no rolling resistance: {:.1} deg",
        free.value
    );
    assert!(
        resisted.value >= free.value + 6.0,
        "rolling 0.3: {:.1} deg, rolling 0: {:.1} deg",
        resisted.value,
        free.value
    );
}

#[test]
fn without_rolling_resistance_on_a_smooth_plate_the_heap_spreads() {
    // rapier alone has no rolling resistance: frictional balls on a smooth plate roll apart.
    // No rim: a lip would hold the bottom layer, and that is what builds a fixed-base heap.
    let mut set: Vec<&str> = SMALL_HEAP.to_vec();
    set.extend([
        "rig.repose.rim_height=0",
        "particle.friction=0.5",
        "particle.rolling_friction=0",
        "surfaces.steel.friction=0.1",
        "surfaces.steel.rolling_friction=0",
    ]);
    let spec = beads(&set);
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    match procedures::run(TestKind::Repose, &spec, &opts) {
        Ok(m) => assert!(
            m.value < 12.0,
            "a free-rolling heap stood at {} deg",
            m.value
        ),
        Err(e) => assert!(e.to_string().contains("no pile"), "{e}"),
    }
}
