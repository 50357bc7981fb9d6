//! Binary collisions: a spec's restitution is the rebound ratio of one impact (the definition
//! of DEM's coefficient of restitution; LIGGGHTS 3.8's Hertz-Mindlin rebounds at e too,
//! `validation/liggghts/in.binary`), ball on plate and ball on ball, at the settings demcal's
//! tests build. The mapping DEM e -> rapier restitution is therefore the identity for binary
//! impacts (`demcal::calibrate::apply`).
use demcal::fixture::{shapes, FixtureBuilder, Surface};
use demcal::material::RollingModel;
use demcal::sim::{Grain, SimSettings, Vector, World};

const R: f64 = 0.0025;

/// A frictionless grain of restitution `e` (no spin: the rebound is purely normal).
fn world(e: f32, v_max: f64, layers: f64) -> World {
    let grain = Grain {
        density: 2500.0,
        friction: 0.0,
        restitution: e,
        rolling_friction: 0.0,
        rolling_model: RollingModel::Epsd,
    };
    let mut settings = SimSettings::for_scene(R, R, v_max, layers);
    settings.gravity = 0.0; // the impact alone
    let mut w = World::new(grain, settings);
    // The guard's energy check allows a rise in units of M g r: none without gravity, and a
    // rebound at e = 1e-12 J above the approach is round-off.
    w.set_guard_enabled(false);
    w
}

/// Rebound ratio of a ball hitting a plate of restitution `e` at `v` m/s.
fn ball_on_plate(e: f32, v: f32, layers: f64) -> f32 {
    let mut w = world(e, 2.0 * v as f64, layers);
    w.add_fixture(
        FixtureBuilder::new("plate", Surface::new(0.0, 0.0, e))
            .parts(shapes::plate(0.05, 0.05, 0.005)),
    )
    .expect("plate");
    let r = R as f32;
    let ball =
        w.add_particle_with_velocity(Vector::new(0.0, 0.0, 3.0 * r), r, Vector::new(0.0, 0.0, -v));
    w.run_until(0.05).expect("stable");
    let after = w.particle(ball).expect("ball").velocity.z;
    after / v
}

/// Rebound ratio of two balls meeting head on at a relative speed of `v` m/s.
fn ball_on_ball(e: f32, v: f32, layers: f64) -> f32 {
    let mut w = world(e, v as f64, layers);
    let r = R as f32;
    let a = w.add_particle_with_velocity(
        Vector::new(-2.0 * r, 0.0, 0.0),
        r,
        Vector::new(0.5 * v, 0.0, 0.0),
    );
    let b = w.add_particle_with_velocity(
        Vector::new(2.0 * r, 0.0, 0.0),
        r,
        Vector::new(-0.5 * v, 0.0, 0.0),
    );
    w.run_until(0.05).expect("stable");
    let (va, vb) = (
        w.particle(a).expect("a").velocity.x,
        w.particle(b).expect("b").velocity.x,
    );
    (vb - va) / v
}

#[test]
fn the_rebound_ratio_of_one_impact_is_the_restitution_set() {
    // The acceptance band of the mapping: within 0.05 of e, at 0.5-2 m/s, for a shallow scene
    // (1 layer: soft contacts) and a deep one (30 layers: the stiffest demcal designs).
    for layers in [1.0, 30.0] {
        for e in [0.1f32, 0.5, 0.9] {
            for v in [0.5f32, 1.0, 2.0] {
                let plate = ball_on_plate(e, v, layers);
                let ball = ball_on_ball(e, v, layers);
                assert!(
                    (plate - e).abs() <= 0.05,
                    "plate: e {e}, {v} m/s, {layers} layers: rebound {plate:.3}"
                );
                assert!(
                    (ball - e).abs() <= 0.05,
                    "ball: e {e}, {v} m/s, {layers} layers: rebound {ball:.3}"
                );
            }
        }
    }
}

#[test]
fn without_restitution_an_impact_does_not_bounce() {
    assert!(ball_on_plate(0.0, 1.0, 1.0).abs() <= 0.02);
    assert!(ball_on_ball(0.0, 1.0, 1.0).abs() <= 0.02);
}
