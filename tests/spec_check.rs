//! `demcal check`: a catalogue of bad specs (exit 2, stderr names field and value), the shipped
//! materials (exit 0), overrides and the TOML round trip.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use demcal::material::MaterialSpec;

const GOOD: &str = r#"name = "test beads"

[particle]
radius = 0.0025
density = 2500.0
youngs_modulus = 5.0e6
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
rolling_friction = 0.1

[surfaces.steel]
friction = 0.3
rolling_friction = 0.3

[targets]
bulk_density = 1500.0
angle_of_repose = 25.0
slide_angle = { steel = 20.0 }
"#;

/// A fresh directory under the system temp dir, unique to this process and `tag`.
fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("demcal-spec-check-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create temp dir");
    dir
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write spec");
    path
}

fn demcal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(args)
        .output()
        .expect("run demcal")
}

fn check(path: &Path, extra: &[&str]) -> Output {
    let p = path.to_str().expect("utf-8 temp path");
    let mut args = vec!["check", p];
    args.extend_from_slice(extra);
    demcal(&args)
}

/// Replaces exactly one occurrence of `from` in the good spec.
fn edit(from: &str, to: &str) -> String {
    assert_eq!(GOOD.matches(from).count(), 1, "ambiguous edit {from:?}");
    GOOD.replace(from, to)
}

#[test]
fn bad_specs_exit_2_and_name_field_and_value() {
    let dir = temp_dir("bad");
    // (case name, spec text, extra args, strings stderr must contain)
    let cases: Vec<(&str, String, Vec<&str>, Vec<&str>)> = vec![
        (
            "poisson_half",
            edit("poisson_ratio = 0.3", "poisson_ratio = 0.5"),
            vec![],
            vec!["particle.poisson_ratio", "0.5", "[0, 0.5)"],
        ),
        (
            "poisson_negative",
            edit("poisson_ratio = 0.3", "poisson_ratio = -0.1"),
            vec![],
            vec!["particle.poisson_ratio", "-0.1"],
        ),
        (
            "density_negative",
            edit("density = 2500.0", "density = -2500.0"),
            vec![],
            vec!["particle.density", "-2500"],
        ),
        (
            "radius_zero",
            edit("radius = 0.0025", "radius = 0.0"),
            vec![],
            vec!["particle.radius", "= 0"],
        ),
        (
            "radius_one_nanometre",
            edit("radius = 0.0025", "radius = 1e-9"),
            vec![],
            vec!["particle.radius", "1e-9", "0.0005 m", "0.025 m"],
        ),
        (
            "radius_ten_metres",
            edit("radius = 0.0025", "radius = 10.0"),
            vec![],
            vec!["particle.radius", "= 10", "0.025 m"],
        ),
        (
            "radius_max_too_large",
            edit("radius = 0.0025", "radius_min = 0.01\nradius_max = 0.05"),
            vec![],
            vec!["particle.radius_max", "= 0.05", "0.025 m"],
        ),
        (
            "radius_min_gt_max",
            edit("radius = 0.0025", "radius_min = 0.003\nradius_max = 0.002"),
            vec![],
            vec!["particle.radius_min", "0.003", "0.002"],
        ),
        (
            "radius_and_radius_min",
            edit(
                "radius = 0.0025",
                "radius = 0.0025\nradius_min = 0.002\nradius_max = 0.003",
            ),
            vec![],
            vec!["particle.radius", "0.0025", "radius_min"],
        ),
        (
            "no_radius",
            edit("radius = 0.0025\n", ""),
            vec![],
            vec!["particle.radius", "absent"],
        ),
        (
            "angle_zero",
            edit("angle_of_repose = 25.0", "angle_of_repose = 0.0"),
            vec![],
            vec!["targets.angle_of_repose", "= 0"],
        ),
        (
            "angle_95",
            edit("angle_of_repose = 25.0", "angle_of_repose = 95.0"),
            vec![],
            vec!["targets.angle_of_repose", "95"],
        ),
        (
            "slide_angle_90",
            edit("{ steel = 20.0 }", "{ steel = 90.0 }"),
            vec![],
            vec!["targets.slide_angle.steel", "90"],
        ),
        (
            "unknown_top_level_key",
            format!("colour = \"red\"\n{GOOD}"),
            vec![],
            vec!["colour", "\"red\"", "unknown field"],
        ),
        (
            "particle_key_typo",
            edit("friction = 0.5", "frction = 0.5"),
            vec![],
            vec!["frction", "0.5", "unknown field"],
        ),
        (
            "slide_angle_unknown_surface",
            edit("{ steel = 20.0 }", "{ steel = 20.0, wood = 22.0 }"),
            vec![],
            vec!["targets.slide_angle.wood", "22", "`steel`"],
        ),
        (
            "surface_negative_friction",
            edit("\nfriction = 0.3", "\nfriction = -0.3"),
            vec![],
            vec!["surfaces.steel.friction", "-0.3"],
        ),
        (
            "restitution_above_one",
            edit("restitution = 0.5", "restitution = 1.5"),
            vec![],
            vec!["particle.restitution", "1.5", "[0, 1]"],
        ),
        (
            "density_not_a_number",
            edit("density = 2500.0", "density = \"heavy\""),
            vec![],
            vec!["density", "heavy"],
        ),
        (
            "malformed_toml",
            edit("[particle]", "[particle"),
            vec![],
            vec!["malformed_toml.toml", "line 3"],
        ),
        (
            "override_without_equals",
            GOOD.to_string(),
            vec!["--set", "particle.friction"],
            vec!["--set", "particle.friction"],
        ),
        (
            "override_out_of_range",
            GOOD.to_string(),
            vec!["--set", "particle.poisson_ratio=0.7"],
            vec!["particle.poisson_ratio", "0.7"],
        ),
        (
            "override_unknown_key",
            GOOD.to_string(),
            vec!["--set", "particle.frction=0.4"],
            vec!["frction", "0.4"],
        ),
        (
            "surface_bad_name",
            edit("[surfaces.steel]", "[surfaces.Steel]").replace("steel = 20.0", "Steel = 20.0"),
            vec![],
            vec!["surfaces", "Steel"],
        ),
        (
            "rig_base_radius_too_small",
            format!("{GOOD}\n[rig.repose]\nmethod = \"fixed_base\"\nbase_radius = 0.02\n"),
            vec![],
            vec![
                "rig.repose.base_radius",
                "0.02",
                "at least 10 particle diameters",
            ],
        ),
        (
            "rig_pour_radius_wider_than_base",
            format!(
                "{GOOD}\n[rig.repose]\nmethod = \"fixed_base\"\nbase_radius = 0.06\n\
                 pour_radius = 0.07\n"
            ),
            vec![],
            vec!["rig.repose.pour_radius", "0.07", "smaller than base_radius"],
        ),
        (
            "rig_pour_count_zero",
            format!("{GOOD}\n[rig.repose]\nmethod = \"fixed_base\"\npour_count = 0\n"),
            vec![],
            vec!["rig.repose.pour_count", "= 0", "from 100"],
        ),
        (
            "rig_key_unused_by_method",
            format!("{GOOD}\n[rig.repose]\nlift_speed = 0.01\n"),
            vec![],
            vec!["rig.repose.lift_speed", "0.01", "lifted_funnel"],
        ),
        (
            "rig_unknown_method",
            format!("{GOOD}\n[rig.repose]\nmethod = \"pile\"\n"),
            vec![],
            vec!["method", "pile", "fixed_base"],
        ),
        (
            "rig_override_out_of_range",
            format!("{GOOD}\n[rig.repose]\nmethod = \"fixed_base\"\n"),
            vec!["--set", "rig.repose.pour_rate=-5"],
            vec!["rig.repose.pour_rate", "-5", "> 0"],
        ),
        (
            "rig_negative_pour_gap",
            format!("{GOOD}\n[rig.repose]\nmethod = \"fixed_base\"\npour_gap = -0.01\n"),
            vec![],
            vec!["rig.repose.pour_gap", "-0.01", "from 0 to 5 m"],
        ),
        (
            "rig_reading_unused_by_method",
            format!("{GOOD}\n[rig.repose]\nmethod = \"lifted_cylinder\"\nreading = \"height\"\n"),
            vec![],
            vec!["rig.repose.reading", "height", "lifted_cylinder"],
        ),
    ];
    assert!(cases.len() >= 15);
    let mut failures = Vec::new();
    for (name, text, extra, needles) in &cases {
        let path = write(&dir, &format!("{name}.toml"), text);
        let out = check(&path, extra);
        let stderr = String::from_utf8_lossy(&out.stderr);
        if out.status.code() != Some(2) {
            failures.push(format!(
                "{name}: exit {:?}, stderr {stderr}",
                out.status.code()
            ));
            continue;
        }
        if !stderr.starts_with("error: ") || stderr.contains("panicked") {
            failures.push(format!("{name}: stderr not an `error:` line: {stderr}"));
        }
        for needle in needles {
            if !stderr.contains(needle) {
                failures.push(format!("{name}: stderr lacks {needle:?}: {stderr}"));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn invalid_error_line_format() {
    let dir = temp_dir("format");
    let path = write(
        &dir,
        "p.toml",
        &edit("poisson_ratio = 0.3", "poisson_ratio = 0.7"),
    );
    let out = check(&path, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let expected = format!(
        "error: {}: particle.poisson_ratio = 0.7: Poisson ratio must be in [0, 0.5)",
        path.display()
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(stderr.trim_end(), expected);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn missing_file_exits_2() {
    let out = demcal(&["check", "/definitely/not/here/material.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("material.toml"));
}

#[test]
fn shipped_materials_pass_check() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("fixtures/materials") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let out = check(&path, &[]);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        let spec = MaterialSpec::from_path(&path, &[]).expect("library accepts it too");
        assert!(String::from_utf8_lossy(&out.stdout).contains(&spec.name));
        n += 1;
    }
    assert!(n >= 4, "expected the four shipped materials, found {n}");
}

#[test]
fn set_override_changes_the_value() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials/glass_beads.toml");
    let out = check(
        &path,
        &[
            "--set",
            "particle.friction=0.4321",
            "--set",
            "surfaces.steel.friction=0.1234",
        ],
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("0.4321"), "{stdout}");
    assert!(stdout.contains("0.1234"), "{stdout}");

    let spec = MaterialSpec::from_path(
        &path,
        &[
            "particle.radius_min=0.002".to_string(),
            "particle.radius_max=0.003".to_string(),
            "targets.slide_angle.steel=21".to_string(),
        ],
    )
    .expect("valid with overrides");
    assert_eq!(spec.particle.radius, None);
    assert_eq!(spec.particle.radius_range(), (0.002, 0.003));
    assert_eq!(spec.targets.slide_angle["steel"], 21.0);
}

#[test]
fn round_trip_through_toml() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials");
    for name in ["glass_beads", "dry_sand", "wheat", "plastic_pellets"] {
        let spec = MaterialSpec::from_path(&dir.join(format!("{name}.toml")), &[]).expect(name);
        let text = spec.to_toml_string().expect("serialise");
        let back = MaterialSpec::from_toml_str(&text, name, &[]).expect("parse back");
        assert_eq!(spec, back, "{name}:\n{text}");
    }
    // write() then from_path() too.
    let tmp = temp_dir("roundtrip");
    let spec = MaterialSpec::from_toml_str(GOOD, "<good>", &[]).expect("good");
    let path = tmp.join("written.toml");
    spec.write(&path).expect("write");
    let back = MaterialSpec::from_path(&path, &[]).expect("read back");
    let _ = std::fs::remove_dir_all(&tmp);
    assert_eq!(spec, back);
}

/// The commented `[rig.repose]` example in the shipped glass beads, uncommented as a user would.
fn uncommented_rig_example() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials/glass_beads.toml");
    let text = std::fs::read_to_string(path).expect("glass_beads.toml");
    let is_key_line = |rest: &str| {
        rest.split_once(" = ").is_some_and(|(k, _)| {
            !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c == '_')
        })
    };
    text.lines()
        .map(|line| match line.strip_prefix("# ") {
            Some(rest) if rest == "[rig.repose]" || is_key_line(rest) => rest,
            _ => line,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_shipped_rig_example_is_a_valid_fixed_base_rig() {
    let text = uncommented_rig_example();
    let spec = MaterialSpec::from_toml_str(&text, "glass_beads.toml (rig uncommented)", &[])
        .expect("the commented example is valid once uncommented");
    let rig = spec
        .rig
        .repose
        .expect("the example has a [rig.repose] section");
    assert_eq!(rig.method, demcal::material::ReposeMethod::FixedBase);
    assert_eq!(rig.given().len(), 7, "{rig:?}");
    // Shipped commented out: the file itself keeps the preset's funnel.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials/glass_beads.toml");
    let plain = MaterialSpec::from_path(&shipped, &[]).expect("shipped");
    assert!(plain.rig.repose.is_none());
}
