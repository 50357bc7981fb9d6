//! Binary collisions: a spec's restitution is the rebound ratio of one impact (the definition
//! of DEM's coefficient of restitution; LIGGGHTS 3.8's Hertz-Mindlin rebounds at e too,
//! `validation/liggghts/in.binary`), ball on plate and ball on ball, at the settings demcal's
//! tests build. The mapping DEM e -> rapier restitution is therefore the identity for binary
//! impacts (`demcal::sim::mapping`). The scene is the validation suite's
//! (`demcal::validation::rebound`).
use demcal::validation::{grains, rebound};

/// Rebound ratios (plate, ball-ball) of frictionless grains of restitution `e` at `v` m/s.
fn rebounds(e: f32, v: f32, layers: f64) -> (f32, f32) {
    let spec = grains(0.0, 0.0, e as f64).expect("valid spec");
    let (plate, ball) = rebound(&spec, v as f64, layers).expect("stable");
    (plate as f32, ball as f32)
}

#[test]
fn the_rebound_ratio_of_one_impact_is_the_restitution_set() {
    // The acceptance band of the mapping: within 0.05 of e, at 0.5-2 m/s, for a shallow scene
    // (1 layer: soft contacts) and a deep one (30 layers: the stiffest demcal designs).
    for layers in [1.0, 30.0] {
        for e in [0.1f32, 0.5, 0.9] {
            for v in [0.5f32, 1.0, 2.0] {
                let (plate, ball) = rebounds(e, v, layers);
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
    let (plate, ball) = rebounds(0.0, 1.0, 1.0);
    assert!(plate.abs() <= 0.02 && ball.abs() <= 0.02, "{plate} {ball}");
}
