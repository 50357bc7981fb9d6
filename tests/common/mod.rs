//! What the physics test files share.
use demcal::MaterialSpec;
use std::path::Path;

/// The shipped glass beads at 5 mm radius and restitution 0.3 (larger grains allow larger
/// steps: fast scenes), with `overrides` as `--set` takes them.
pub fn beads(overrides: &[&str]) -> MaterialSpec {
    let mut set: Vec<String> = ["particle.radius=0.005", "particle.restitution=0.3"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    set.extend(overrides.iter().map(|s| s.to_string()));
    MaterialSpec::from_path(Path::new("fixtures/materials/glass_beads.toml"), &set)
        .expect("shipped spec")
}
