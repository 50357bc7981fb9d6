//! examples/bevy_sand.rs as a test: a headless Bevy app on bevy_rapier3d pours the heap of
//! tests/user_scene.rs, and reads the same angle as demcal's own fixed-base repose test on the
//! same rig, within the seed scatter of two single heaps.
//!
//! | stage | what | check |
//! |---|---|---|
//! | pour | 2000 glass-bead grains (1 cm) onto a 12 d disc in a Bevy app, one rapier step an update, at the material's engine | the context steps at the material's `dt`, grains carry rolling joints that bevy_rapier reads as their own entity (the one a debug render hides) |
//! | settle | 1 s after the last grain | heap angle within 3 sigma of demcal's world heap of the same rig and seed |
#[path = "../examples/bevy_sand.rs"]
#[allow(dead_code)]
mod bevy_sand;

mod common;

use bevy_rapier3d::prelude::{RapierContextJoints, RapierContextSimulation, RapierRigidBodyHandle};
use bevy_sand::{heap_of, sand_app, Heap, RollingJoints, Sand};
use demcal::scene::Material;

#[test]
fn a_bevy_app_piles_calibrated_beads_like_demcals_world() {
    let spec = common::heap_beads(0.5, 0.3);
    let material = Material::from_spec(spec.clone());
    let heap = Heap::of_calibration(&material, 1.0).expect("the spec's fixed-base rig");
    let ((fit, on_disc), world) = std::thread::scope(|s| {
        let bevy = s.spawn(|| {
            let mut app = sand_app(&material, heap, 1);
            let mut joints_checked = false;
            let mut sims = app.world_mut().query::<&RapierContextSimulation>();
            let mut joint_sets = app.world_mut().query::<&RapierContextJoints>();
            while !app.world().resource::<Sand>().done() {
                app.update();
                let world = app.world();
                let sim = sims.single(world).expect("one context");
                let dt = sim.integration_parameters.dt;
                assert_eq!(
                    dt,
                    world.resource::<Sand>().dt(),
                    "the step bevy_rapier took"
                );
                // Halfway through the pour, the heap's contacts carry rolling joints, bevy_rapier
                // reads none of them as one of the app's entities, and every grain pair solves
                // with its calibrated values (the grain-disc ones through the contact hook).
                let sand = world.resource::<Sand>();
                if !joints_checked && sand.poured() * 2 >= heap.count {
                    let joints = joint_sets.single(world).expect("one context");
                    let n = joints.impulse_joints.len();
                    assert!(n > 100, "{n} joints");
                    // bevy_rapier's debug render looks a joint's visibility up on this
                    // entity: one of its own, none of the grains or the disc.
                    let owner = sand.joints_entity().expect("spawned at startup");
                    assert!(world.get::<RollingJoints>(owner).is_some());
                    assert!(world.get::<RapierRigidBodyHandle>(owner).is_none());
                    for (_, j) in joints.impulse_joints.iter() {
                        assert_eq!(RapierContextJoints::entity_from_impulse_joint(j), owner);
                    }
                    let mut calibrated = 0;
                    for pair in sim.narrow_phase.contact_pairs() {
                        let Some(want) = sand.grains().pair_contact(pair.collider1, pair.collider2)
                        else {
                            continue;
                        };
                        for m in pair.manifolds().iter().filter(|m| !m.points.is_empty()) {
                            assert_eq!(
                                (m.data.friction, m.data.restitution),
                                (want.friction, want.restitution)
                            );
                            calibrated += 1;
                        }
                    }
                    assert!(calibrated > 100, "{calibrated} calibrated manifolds");
                    joints_checked = true;
                }
            }
            assert!(joints_checked, "the pour never reached half its grains");
            heap_of(&mut app).expect("the Bevy heap")
        });
        let world = common::world_heap(&spec);
        (bevy.join().expect("thread"), world)
    });
    assert!(on_disc > 1500, "only {on_disc} grains stayed on the disc");
    common::assert_same_heap("Bevy app", fit.angle_deg, fit.scatter_deg, &world);
}
