//! examples/user_scene.rs as a test: a plain rapier pipeline with `demcal::scene`
//! (no demcal `World`) reads the same heap angle as demcal's own fixed-base repose test on the
//! same rig, within the seed scatter of two single heaps.
#[path = "../examples/user_scene.rs"]
#[allow(dead_code)]
mod user_scene;

mod common;

use demcal::procedures::{self, repose::SECTORS, Fidelity, RunOptions, TestKind};
use demcal::scene::Material;
use user_scene::{pour_heap, Heap};

/// Seed-to-seed standard deviation of this rig's heap angle (four seeds of demcal's world).
const SEED_SD_DEG: f64 = 1.5;

#[test]
fn a_user_scene_piles_calibrated_beads_like_demcals_world() {
    let spec = common::heap_beads(0.5, 0.3);
    let rig = spec.rig.repose.clone().expect("the fixed-base rig");
    let heap = Heap {
        base_radius: rig.base_radius.expect("base radius") as f32,
        rim_height: rig.rim_height.expect("rim") as f32,
        pour_radius: rig.pour_radius.expect("pour radius") as f32,
        pour_height: rig.pour_height.expect("pour height") as f32,
        rate: rig.pour_rate.expect("rate") as f32,
        count: rig.pour_count.expect("count") as usize,
        speed: rig.pour_speed.expect("speed") as f32,
        settle: 1.0,
    };
    let (user, world) = std::thread::scope(|s| {
        let material = Material::from_spec(spec.clone());
        let user = s.spawn(move || pour_heap(&material, &heap, 1).expect("the user's heap"));
        let opts = RunOptions {
            fidelity: Fidelity::Quick,
            seed: 1,
            ..RunOptions::default()
        };
        let world = procedures::run(TestKind::Repose, &spec, &opts).expect("demcal's heap");
        (user.join().expect("thread"), world)
    });
    let (fit, on_disc) = user;
    assert!(on_disc > 1500, "only {on_disc} grains stayed on the disc");
    // One heap against one heap: each scatters from seed to seed by more than its sectors say
    // (sd / sqrt(SECTORS), about 0.8 deg here). demcal's world on this rig, seeds 1-4: 30.5,
    // 32.2, 32.5, 34.1 deg, SD 1.5; a twisting fraction of 0.15 instead of 0.1 or 0.2 moved the
    // pair 6 deg apart. So the band is three SDs of a difference of two heaps.
    let sectors =
        (fit.scatter_deg.powi(2) + world.scatter.powi(2)).sqrt() / (SECTORS as f64).sqrt();
    let sigma = sectors.max(std::f64::consts::SQRT_2 * SEED_SD_DEG);
    assert!(
        (fit.angle_deg - world.value).abs() <= 3.0 * sigma,
        "user scene {:.1} +- {:.1} deg, demcal's world {:.1} +- {:.1} deg",
        fit.angle_deg,
        fit.scatter_deg,
        world.value,
        world.scatter
    );
}
