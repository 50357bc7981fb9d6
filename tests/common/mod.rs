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
