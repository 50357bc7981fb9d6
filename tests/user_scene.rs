//! examples/user_scene.rs as a test: a plain rapier pipeline with `demcal::scene` (no demcal
//! `World`) reads the same heap angle as demcal's own fixed-base repose test on the same rig,
//! within the seed scatter of two single heaps.
#[path = "../examples/user_scene.rs"]
#[allow(dead_code)]
mod user_scene;

mod common;

use demcal::scene::Material;
use user_scene::{pour_heap, Heap};

#[test]
fn a_user_scene_piles_calibrated_beads_like_demcals_world() {
    let spec = common::heap_beads(0.5, 0.3);
    let rig = spec.rig.repose.clone().expect("the fixed-base rig");
    let heap = Heap::of_rig(&rig, 1.0).expect("a whole rig");
    let material = Material::from_spec(spec.clone());
    let ((fit, on_disc), world) = std::thread::scope(|s| {
        let user = s.spawn(|| pour_heap(&material, &heap, 1).expect("the user's heap"));
        let world = common::world_heap(&spec);
        (user.join().expect("thread"), world)
    });
    assert!(on_disc > 1500, "only {on_disc} grains stayed on the disc");
    // A twisting fraction of 0.15 instead of 0.1 or 0.2 moved the pair 6 deg apart.
    common::assert_same_heap("user scene", fit.angle_deg, fit.scatter_deg, &world);
}
