//! What the physics test files share.
use demcal::MaterialSpec;
use std::path::Path;

/// The `--set` overrides that make the shipped glass beads [`beads`]: 5 mm radius, restitution
/// 0.3 (larger grains allow larger steps: fast scenes).
pub const BEADS: [&str; 2] = ["particle.radius=0.005", "particle.restitution=0.3"];

/// The shipped glass beads with the [`BEADS`] overrides, then `overrides` as `--set` takes them.
#[allow(dead_code)] // determinism.rs takes only the flags
pub fn beads(overrides: &[&str]) -> MaterialSpec {
    let mut set: Vec<String> = BEADS.iter().map(|s| s.to_string()).collect();
    set.extend(overrides.iter().map(|s| s.to_string()));
    MaterialSpec::from_path(Path::new("fixtures/materials/glass_beads.toml"), &set)
        .expect("shipped spec")
}

/// A fixed-base heap rig for [`beads`] (1 cm grains): 2000 grains poured from a 6 d wide
/// region 16 d up onto a 12 d radius disc with a 1 d rim, enough to overflow it.
pub const FIXED_BASE_HEAP: [&str; 8] = [
    "rig.repose.method=fixed_base",
    "rig.repose.base_radius=0.12",
    "rig.repose.rim_height=0.01",
    "rig.repose.pour_radius=0.03",
    "rig.repose.pour_height=0.16",
    "rig.repose.pour_rate=1000",
    "rig.repose.pour_count=2000",
    "rig.repose.pour_speed=0.3",
];

/// [`beads`] on the [`FIXED_BASE_HEAP`] rig at restitution 0.5 (the LIGGGHTS scenes' value),
/// particle and plate friction `mu` and rolling friction `mu_r` on both.
#[allow(dead_code)] // not every test file pours a heap
pub fn heap_beads(mu: f64, mu_r: f64) -> MaterialSpec {
    let mut set: Vec<String> = FIXED_BASE_HEAP.iter().map(|s| s.to_string()).collect();
    set.extend([
        "particle.restitution=0.5".to_string(),
        format!("particle.friction={mu}"),
        format!("particle.rolling_friction={mu_r}"),
        format!("surfaces.steel.friction={mu}"),
        format!("surfaces.steel.rolling_friction={mu_r}"),
    ]);
    let set: Vec<&str> = set.iter().map(String::as_str).collect();
    beads(&set)
}

/// A small fixed-base heap for [`beads`] (1 cm grains) where a test needs a pile fast, not a
/// converged angle: 1000 grains poured onto a 10 d radius disc (the smallest the spec allows)
/// with a 1 d rim.
#[allow(dead_code)] // not every test file pours a heap
pub const SMALL_HEAP: [&str; 8] = [
    "rig.repose.method=fixed_base",
    "rig.repose.base_radius=0.1",
    "rig.repose.rim_height=0.01",
    "rig.repose.pour_radius=0.03",
    "rig.repose.pour_height=0.12",
    "rig.repose.pour_rate=1000",
    "rig.repose.pour_count=1000",
    "rig.repose.pour_speed=0.3",
];

/// Seed-to-seed standard deviation of the [`heap_beads`] rig's heap angle: demcal's world,
/// seeds 1-4, read 30.5, 32.2, 32.5 and 34.1 deg.
#[allow(dead_code)] // only the scene tests compare heaps
pub const HEAP_SEED_SD_DEG: f64 = 1.5;

/// Asserts that a heap poured in a user's scene (`angle` +- its sector `scatter`, deg) and
/// demcal's own heap of the same rig and seed (`world`) agree within three standard deviations
/// of a difference of two single heaps. Each scatters from seed to seed by more than its sectors
/// say (sd / sqrt(SECTORS), about 0.8 deg here), so the seed scatter sets the band.
#[allow(dead_code)] // only the scene tests compare heaps
pub fn assert_same_heap(
    scene: &str,
    angle: f64,
    scatter: f64,
    world: &demcal::procedures::Measurement,
) {
    let sectors = (scatter.powi(2) + world.scatter.powi(2)).sqrt()
        / (demcal::procedures::repose::SECTORS as f64).sqrt();
    let sigma = sectors.max(std::f64::consts::SQRT_2 * HEAP_SEED_SD_DEG);
    eprintln!(
        "{scene}: {angle:.2} +- {scatter:.2} deg, demcal's world {:.2} +- {:.2} deg, band {:.2}",
        world.value,
        world.scatter,
        3.0 * sigma
    );
    assert!(
        (angle - world.value).abs() <= 3.0 * sigma,
        "{scene} {angle:.1} +- {scatter:.1} deg, demcal's world {:.1} +- {:.1} deg",
        world.value,
        world.scatter
    );
}

/// demcal's own quick heap of `spec`, seed 1 (what the scene tests pour beside it).
#[allow(dead_code)] // only the scene tests compare heaps
pub fn world_heap(spec: &MaterialSpec) -> demcal::procedures::Measurement {
    use demcal::procedures::{self, Fidelity, RunOptions, TestKind};
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    procedures::run(TestKind::Repose, spec, &opts).expect("demcal's heap")
}
