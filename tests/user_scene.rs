//! examples/user_scene.rs as a test: a plain rapier pipeline with `demcal::scene` (no demcal
//! `World`) reads the same heap angle as demcal's own fixed-base repose test on the same rig,
//! within the seed scatter of two single heaps.
#[path = "../examples/user_scene.rs"]
#[allow(dead_code)]
mod user_scene;

mod common;

use demcal::scene::Material;
use user_scene::{pour_heap, Heap, PourEnd};

#[test]
fn a_user_scene_piles_calibrated_beads_like_demcals_world() {
    let spec = common::heap_beads(0.5, 0.3);
    let material = Material::from_spec(spec.clone());
    let heap = Heap::of_calibration(&material, 1.0).expect("the spec's fixed-base rig");
    let ((fit, on_disc), world) = std::thread::scope(|s| {
        let user = s.spawn(|| pour_heap(&material, &heap, 1).expect("the user's heap"));
        let world = common::world_heap(&spec);
        (user.join().expect("thread"), world)
    });
    assert!(on_disc > 1500, "only {on_disc} grains stayed on the disc");
    // A twisting fraction of 0.15 instead of 0.1 or 0.2 moved the pair 6 deg apart.
    common::assert_same_heap("user scene", fit.angle_deg, fit.scatter_deg, &world);
}

/// The heap the example pours without GRAINS is the calibration's: the quick preset's
/// fixed-base rig for the shipped game sand, its pour region riding the apex, read from its height.
#[test]
fn the_example_pours_the_calibrations_heap_and_reads_it_the_same_way() {
    let material = Material::load("fixtures/calibrated/dry_sand_game.toml").expect("shipped");
    let heap = Heap::of_calibration(&material, 2.0).expect("a fixed-base preset rig");
    let opts = demcal::procedures::RunOptions::default();
    let rig = demcal::procedures::repose::resolve_rig(material.spec(), &opts);
    assert_eq!(heap.base_radius, rig.base_radius as f32);
    assert_eq!(Some(heap.count), rig.pour_count);
    assert!(heap.from_height);
    let (d, gap) = (
        0.0125f32,
        heap.pour_gap.expect("the preset's region rides the apex"),
    );

    // On an empty disc the region starts a gap and a diameter up; it rises with the highest
    // grain at rest below it, ignores falling grains and never comes down.
    let z0 = heap.start_z(d);
    assert!((z0 - (gap + d)).abs() < 1e-6);
    // A grain at rest below the region raises it; one inside the region does not count.
    let grains = [(0.02f32, 0.006f32, 0.0f32), (z0, 0.006, 0.0)];
    let z1 = heap.pour_z(z0, grains.into_iter(), d);
    assert!((z1 - (0.026 + gap + d)).abs() < 1e-6, "{z1}");
    let falling = [(z1 - 2.0 * d, 0.006f32, 2.0f32)];
    assert_eq!(heap.pour_z(z1, falling.into_iter(), d), z1);
    assert_eq!(heap.pour_z(z1, std::iter::empty(), d), z1);
    let high = [(heap.pour_height - 2.0 * d, 0.006f32, 0.0f32)];
    assert_eq!(
        heap.pour_z(heap.pour_height, high.into_iter(), d),
        heap.pour_height,
        "the region rides up to its pour height at most"
    );

    // ISO 4324's reading: the height above the rim over the disc's radius.
    let fit = demcal::measure::PileFit {
        angle_deg: 30.0,
        scatter_deg: 1.0,
        height: heap.rim_height as f64 + heap.base_radius as f64,
        intercept: 0.0,
        plateau_radius: 0.0,
        sector_heights: Vec::new(),
        profile: Vec::new(),
    };
    assert!((heap.angle_deg(&fit) - 45.0).abs() < 1e-9);
}

/// The pour ends as demcal's rig decides: a heap poured until full stops once three quarters of
/// what fell on it over the last half second left the base; any pour stops at its count.
#[test]
fn a_pour_ends_when_the_heap_spills_or_the_count_is_placed() {
    let material = Material::load("fixtures/calibrated/dry_sand_game.toml").expect("shipped");
    let heap = Heap::of_calibration(&material, 1.0).expect("a fixed-base preset rig");
    assert!(heap.until_full);
    let mut end = PourEnd::default();
    // 20 grains every 0.05 s, none lost for a second: the heap grows.
    let mut t = 0.0f64;
    let mut placed = 0;
    for _ in 0..20 {
        t += 0.05;
        placed += 20;
        end.update(&heap, t, placed, || 0);
    }
    assert!(!end.over());
    // Then 80 % of what arrives runs off: full within the window.
    let mut lost = 0;
    while !end.over() && t < 3.0 {
        t += 0.05;
        placed += 20;
        lost += 16;
        end.update(&heap, t, placed, || lost);
    }
    assert!(end.over() && (t - 1.5).abs() < 0.01, "ended at {t}");
    assert!(!end.settled(&heap, t + 0.9) && end.settled(&heap, t + 1.0));

    // A heap of a fixed count ends when the last grain is placed, whatever runs off.
    let fixed = Heap {
        until_full: false,
        ..heap
    };
    let mut end = PourEnd::default();
    end.update(&fixed, 0.05, 10, || 10);
    end.update(&fixed, 1.0, 100, || 100);
    assert!(!end.over());
    end.update(&fixed, 1.05, fixed.count, || 0);
    assert!(end.over());
}
