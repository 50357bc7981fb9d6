//! The simulation core: exact pair properties, fixtures on their curves, injection, settled
//! overlaps, and the stability guard.
use demcal::fixture::{shapes, Curve, FixtureBuilder, Motion, Surface};
use demcal::material::RollingModel;
use demcal::sim::inject::{Injector, Region, Stop};
use demcal::sim::{Grain, GuardSettings, Pose, SimSettings, Vector, World};
use demcal::Error;

fn grain(friction: f32, restitution: f32) -> Grain {
    Grain {
        density: 2500.0,
        friction,
        restitution,
        rolling_friction: 0.1,
        rolling_model: RollingModel::Epsd,
    }
}

fn world(g: Grain, r: f64) -> World {
    World::new(g, SimSettings::for_particles(r, r, 1.0))
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1e-6)
}

#[test]
fn every_pair_gets_exactly_the_values_set_not_a_combine_rule_average() {
    for (gf, gr) in [(0.5, 0.4), (0.0, 0.0), (1.7, 0.9)] {
        let r = 0.004;
        let mut w = world(grain(gf, gr), r as f64);
        let a = Surface::new(0.3, 0.1, 0.2);
        let b = Surface::new(0.9, 0.2, 0.8);
        let fa = w
            .add_fixture(
                FixtureBuilder::new("a", a)
                    .parts(shapes::plate(0.1, 0.1, 0.01))
                    .pose(Pose::translation(-0.06, 0.0, 0.0)),
            )
            .expect("a");
        let fb = w
            .add_fixture(
                FixtureBuilder::new("b", b)
                    .parts(shapes::plate(0.1, 0.1, 0.01))
                    .pose(Pose::translation(0.06, 0.0, 0.0)),
            )
            .expect("b");
        for x in [-0.06f32, 0.06] {
            // A ball on the plate and one resting on top of it.
            w.add_particle(Vector::new(x, 0.0, r), r);
            w.add_particle(Vector::new(x, 0.0, 3.0 * r), r);
        }
        w.run_until(0.05).expect("stable");
        let props = w.contact_properties();
        let mut seen = [0; 3];
        for (other, f, e) in props {
            let (want_f, want_e, k) = match other {
                None => (gf, gr, 0),
                Some(id) if id == fa => (a.friction, a.restitution, 1),
                Some(id) if id == fb => (b.friction, b.restitution, 2),
                Some(_) => unreachable!("only two fixtures"),
            };
            assert!(
                close(f, want_f),
                "grain {gf}: friction {f} != {want_f} (pair kind {k})"
            );
            assert!(
                close(e, want_e),
                "grain {gr}: restitution {e} != {want_e} (pair kind {k})"
            );
            seen[k] += 1;
        }
        assert!(
            seen.iter().all(|&n| n > 0),
            "every pair kind touched: {seen:?}"
        );
    }
}

#[test]
fn a_kinematic_fixture_follows_its_curve() {
    let mut w = world(grain(0.5, 0.5), 0.002);
    let motion = Motion::fixed()
        .then(Curve::sine(Vector::Z, 0.002, 25.0, 0.0, 0.5))
        .then(Curve::ramp(Vector::new(0.0, 0.0, 0.05), 0.2, 0.4))
        .then(Curve::rotate(
            Vector::X,
            Vector::ZERO,
            0.3,
            0.3,
            f64::INFINITY,
        ));
    let base = Pose::translation(0.01, 0.0, 0.0);
    let id = w
        .add_fixture(
            FixtureBuilder::new("box", Surface::frictionless())
                .parts(shapes::open_box(0.02, 0.02, 0.02, 0.002))
                .pose(base)
                .motion(motion.clone()),
        )
        .expect("fixture");
    for _ in 0..150 {
        w.step().expect("stable");
        let want = motion.displacement_at(w.time()) * base;
        let got = w.fixture_pose(id).expect("pose");
        assert!(
            (got.translation - want.translation).length() < 1e-6,
            "t={}: {:?} vs {:?}",
            w.time(),
            got,
            want
        );
        // Compare quaternion components (acos-based angles lose precision near zero in f32).
        let dq = (got.rotation - want.rotation)
            .length()
            .min((got.rotation + want.rotation).length());
        assert!(dq < 1e-5, "t={}: rotation off by {dq}", w.time());
    }
}

#[test]
fn injection_keeps_its_mass_rate_and_radius_range() {
    let r = (0.002f32, 0.003f32);
    // Released at 0.5 m/s, 0.15 m above the floor: they land at about 1.8 m/s.
    let mut w = World::new(
        grain(0.5, 0.3),
        SimSettings::for_particles(r.0 as f64, r.1 as f64, 2.0),
    );
    w.add_fixture(
        FixtureBuilder::new("bin", Surface::new(0.5, 0.1, 0.3))
            .parts(shapes::open_box(0.12, 0.12, 0.2, 0.005)),
    )
    .expect("bin");
    let rate = 0.2; // kg/s
    let region = Region {
        center: Vector::new(0.0, 0.0, 0.15),
        half: Vector::new(0.05, 0.05, 0.0),
    };
    w.add_injector(
        Injector::new(region, rate, r, 2500.0, Stop::Mass(10.0), 7)
            .velocity(Vector::new(0.0, 0.0, -0.5)),
    );
    w.run_until(1.0).expect("stable");
    let expected = rate * w.time();
    let got = w.total_mass();
    assert!(
        (got - expected).abs() < 0.02 * expected,
        "injected {got} kg, expected {expected} kg"
    );
    for p in w.particles() {
        assert!(
            p.radius >= r.0 && p.radius <= r.1,
            "radius {} outside {:?}",
            p.radius,
            r
        );
    }
}

#[test]
fn injection_stops_at_its_count_and_never_places_overlapping_particles() {
    let region = Region {
        center: Vector::ZERO,
        half: Vector::new(0.02, 0.02, 0.02),
    };
    let mut inj = Injector::new(region, 1e3, (0.001, 0.004), 2500.0, Stop::Count(300), 3);
    let mut placed: Vec<(Vector, f32)> = Vec::new();
    for k in 1..50 {
        let fresh = inj.release(k as f64 * 0.01, &placed);
        placed.extend(fresh.iter().map(|n| (n.position, n.radius)));
    }
    assert!(
        inj.is_done() || placed.len() > 100,
        "a dense box still fills: {}",
        placed.len()
    );
    assert!(placed.len() <= 300);
    for (i, &(p, rp)) in placed.iter().enumerate() {
        for &(q, rq) in &placed[i + 1..] {
            assert!((p - q).length() >= rp + rq - 1e-7, "overlap at insertion");
        }
    }
}

#[test]
fn injection_is_deterministic_for_a_seed() {
    let run = |seed| {
        let region = Region {
            center: Vector::ZERO,
            half: Vector::new(0.05, 0.05, 0.0),
        };
        let mut inj = Injector::new(region, 0.1, (0.002, 0.003), 2500.0, Stop::Count(50), seed);
        inj.release(1.0, &[])
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn a_round_injector_places_every_ball_inside_its_circle_and_out_to_its_edge() {
    // A 2 cm square plane region: round, the balls stay within the 2 cm circle (less their
    // radius) and reach out towards it, where a square's corners would put some at 2.8 cm.
    let region = Region {
        center: Vector::new(0.0, 0.0, 0.1),
        half: Vector::new(0.02, 0.02, 0.0),
    };
    let mut inj = Injector::new(region, 1.0, (0.001, 0.001), 2500.0, Stop::Count(400), 5).round();
    let mut placed: Vec<(Vector, f32)> = Vec::new();
    for k in 1..200 {
        let fresh = inj.release(k as f64 * 0.01, &[]);
        placed.extend(fresh.iter().map(|n| (n.position, n.radius)));
    }
    assert_eq!(placed.len(), 400);
    let r = |p: &Vector| p.x.hypot(p.y);
    assert!(placed.iter().all(|(p, rad)| r(p) <= 0.02 - rad + 1e-6));
    let outer = placed.iter().filter(|(p, _)| r(p) > 0.015).count();
    // Uniform over the disc of centres (radius 0.019 m): beyond 0.015 m lies 38 % of it.
    assert!(
        (100..260).contains(&outer),
        "{outer} of 400 in the outer ring"
    );
}

#[test]
fn a_settled_column_of_4000_balls_overlaps_less_than_5_percent_of_the_radius() {
    let r = 0.0025f32;
    // The lattice falls by a tenth of a radius a layer: slow contacts. This checks the contact
    // stiffness design, so the grains roll freely: with rolling joints (0.1 to 1) a few grains
    // of the 4000 keep rattling at 1-20 cm/s for seconds (docs/limits.md).
    let mut w = World::new(
        Grain {
            rolling_friction: 0.0,
            ..grain(0.5, 0.3)
        },
        SimSettings::for_particles(r as f64, r as f64, 0.5),
    );
    let n_side = 16;
    let width = n_side as f32 * 2.0 * r;
    w.add_fixture(
        FixtureBuilder::new("column", Surface::new(0.5, 0.1, 0.3))
            .parts(shapes::open_box(width, width, 0.3, 0.005)),
    )
    .expect("box");
    // A loose lattice (gap 10 % of a radius) with a small deterministic jitter.
    let pitch = 2.2 * r;
    let per_side = (width / pitch) as i32;
    let mut n = 0;
    'fill: for k in 0.. {
        for i in 0..per_side {
            for j in 0..per_side {
                if n == 4000 {
                    break 'fill;
                }
                let jitter = 0.05 * r * (((i * 7 + j * 13 + k * 5) % 10) as f32 / 10.0 - 0.5);
                let x = -width / 2.0 + (i as f32 + 0.5) * pitch + jitter;
                let y = -width / 2.0 + (j as f32 + 0.5) * pitch - jitter;
                w.add_particle(Vector::new(x, y, r * 1.05 + k as f32 * pitch), r);
                n += 1;
            }
        }
    }
    w.run_until(1.5).expect("stable");
    assert!(w.max_speed() < 0.02, "settled: max speed {}", w.max_speed());
    let overlap = w.max_overlap();
    assert!(
        overlap < 0.05 * r,
        "deepest overlap {} mm = {:.1} % of the radius",
        overlap * 1e3,
        100.0 * overlap / r
    );
}

fn unstable_message(e: Error) -> String {
    match e {
        Error::Unstable {
            what, advice, time, ..
        } => {
            assert!(!advice.is_empty() && time >= 0.0);
            what
        }
        other => panic!("expected a stability error, got {other}"),
    }
}

#[test]
fn guard_stops_a_run_with_non_finite_state() {
    let mut w = world(grain(0.5, 0.3), 0.002);
    let id = w.add_particle(Vector::new(0.0, 0.0, 0.1), 0.002);
    w.step().expect("fine so far");
    w.set_particle_velocity(id, Vector::new(f32::NAN, 0.0, 0.0), Vector::ZERO);
    let err = w.run_until(0.1).expect_err("NaN must stop the run");
    assert!(unstable_message(err).contains("non-finite"));
}

#[test]
fn guard_stops_a_run_when_a_particle_leaves_the_fixture() {
    let mut w = world(grain(0.5, 0.3), 0.002);
    w.set_guard(GuardSettings {
        bounds: Some(([-0.1, -0.1, -0.05], [0.1, 0.1, 0.2])),
        ..GuardSettings::default()
    });
    w.add_particle(Vector::new(0.0, 0.0, 0.1), 0.002); // no floor: it falls out
    let err = w.run_until(1.0).expect_err("escape must stop the run");
    let msg = unstable_message(err);
    assert!(msg.contains("left the fixture"), "{msg}");
}

#[test]
fn guard_stops_a_run_with_a_deep_overlap() {
    let r = 0.002;
    let mut w = world(grain(0.5, 0.3), r as f64);
    w.add_particle(Vector::new(0.0, 0.0, 0.1), r);
    w.add_particle(Vector::new(0.0, 0.0, 0.1 + 0.8 * r), r); // 60 % of a radius... 1.2 r deep
    let err = w.step().expect_err("overlap must stop the run");
    assert!(unstable_message(err).contains("overlap"));
}

/// A press coming down on a ball that lies on a floor: the ball cannot give.
fn press_on_a_ball(r: f32) -> (World, demcal::sim::FixtureId, [demcal::sim::ParticleId; 2]) {
    let mut w = world(grain(0.5, 0.3), r as f64);
    let surface = Surface::new(0.5, 0.0, 0.3);
    w.add_fixture(FixtureBuilder::new("floor", surface).parts(shapes::plate(0.1, 0.1, 0.004)))
        .expect("floor");
    let half = Vector::new(0.01, 0.01, 0.002);
    let press = w
        .add_fixture(
            FixtureBuilder::new("press", surface)
                .parts([shapes::cuboid(Vector::new(0.0, 0.0, half.z), half)])
                .pose(Pose::translation(0.0, 0.0, 2.1 * r))
                .motion(Motion::fixed().then(Curve::ramp(
                    Vector::new(0.0, 0.0, -1.5 * r),
                    0.0,
                    0.1,
                ))),
        )
        .expect("press");
    // One ball under the press, one beside it on the floor.
    let under = w.add_particle(Vector::new(0.0, 0.0, r), r);
    let aside = w.add_particle(Vector::new(0.03, 0.0, r), r);
    (w, press, [under, aside])
}

#[test]
fn a_grain_a_moving_fixture_squeezes_is_named_before_the_guard_halts_and_can_be_let_through() {
    let r = 0.002;
    let (mut halted, ..) = press_on_a_ball(r);
    let err = halted
        .run_until(0.2)
        .expect_err("the press must crush the ball");
    assert!(unstable_message(err).contains("overlap"));
    let t_halt = halted.time();

    let (mut w, press, [under, aside]) = press_on_a_ball(r);
    let mut named = None;
    while named.is_none() {
        w.step().expect("named before the halt");
        assert!(w.time() < t_halt);
        let pressed = w.pressed_by(press);
        assert!(pressed.iter().all(|&(id, _)| id != aside), "{pressed:?}");
        let squeezed: Vec<_> = pressed
            .into_iter()
            .filter(|&(_, depth)| depth > 0.3 * r)
            .map(|(id, _)| id)
            .collect();
        if !squeezed.is_empty() {
            named = Some((squeezed, w.time()));
        }
    }
    let (squeezed, t) = named.expect("named");
    assert_eq!(squeezed, vec![under]);
    assert!(w.max_overlap() > 0.3 * r && w.max_overlap() < 0.5 * r);
    // Let through, it stays on the floor and the press passes over it; the ball beside the
    // press still lies on the floor it shares with it.
    w.let_pass_through(press, under);
    w.run_until(0.2).expect("nothing left to crush");
    assert_eq!(w.particle_count(), 2);
    for id in [under, aside] {
        let z = w.particle(id).expect("kept").position.z;
        assert!((z - r).abs() < 0.1 * r, "{z}");
    }
    println!("squeezed 30 % deep at t = {t:.4} s; the guard halted at {t_halt:.4} s");
}
