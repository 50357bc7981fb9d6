//! `demcal transfer` as a user runs it, after a calibration: the calibrated slide rerun at a
//! game's step that holds and at rapier's defaults that cannot, the table in the report.
//!
//! | stage                   | what is checked                                               |
//! |-------------------------|---------------------------------------------------------------|
//! | calibrate (stand-ins)   | a slide-only spec of 5-7.5 mm grains writes its report        |
//! | transfer                | the derived and the game engine measure the slide; rapier's    |
//! |                         | defaults are refused by name and not run                       |
//! | report                  | report.md and report.html carry the table; transfer.json parses |
use std::process::Command;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

const SPEC: &str = r#"
name = "coarse sand"
[particle]
radius_min = 0.005
radius_max = 0.0075
density = 2650.0
youngs_modulus = 5e6
poisson_ratio = 0.3
restitution = 0.3
friction = 0.5
rolling_friction = 0.2
[surfaces.steel]
friction = 0.45
rolling_friction = 0.2
[targets]
slide_angle = { steel = 22.0 }
"#;

#[test]
fn transfer_reruns_the_calibrated_slide_at_other_engines_and_the_report_shows_it() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-transfer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let spec = dir.join("coarse.toml");
    std::fs::write(&spec, SPEC).expect("spec");
    let out = demcal()
        .arg("calibrate")
        .arg(&spec)
        .arg("--out")
        .arg(&dir)
        .args(["--dry-run", "--quiet"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = demcal()
        .arg("transfer")
        .arg(dir.join("calibrated.toml"))
        .args(["--engine", "game,dt=0.011111", "--engine", "rapier-default"])
        .args(["--seeds", "1", "--json", "--out"])
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(
        j["engines"],
        serde_json::json!(["derived", "game, dt 0.011111", "rapier-default"])
    );
    let row = &j["rows"][0];
    assert_eq!(row["target"]["stage"], "slide:steel");
    let cells = row["cells"].as_array().expect("cells");
    let angle = |i: usize| cells[i]["value"].as_f64();
    let (own, game) = (angle(0).expect("derived ran"), angle(1).expect("game ran"));
    assert!(
        (5.0..60.0).contains(&own) && (5.0..60.0).contains(&game),
        "{own} {game}"
    );
    assert!((cells[1]["shift"].as_f64().expect("shift") - (game - own)).abs() < 1e-9);
    assert!(cells[2]["value"].is_null());
    let note = cells[2]["note"].as_str().expect("why not run");
    assert!(
        note.starts_with("does not hold") && note.contains("engine."),
        "{note}"
    );
    assert_eq!(cells[2]["cpu_s"], 0.0);
    for report in ["report.md", "report.html"] {
        let text = std::fs::read_to_string(dir.join(report)).expect(report);
        assert!(text.contains("Engine transfer"), "{report}");
        assert!(text.contains("does not hold"), "{report}");
        // The calibration's own report is still there, ahead of the section.
        assert!(text.contains("slide:steel"), "{report}");
    }
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("transfer.json")).expect("json"))
            .expect("parses");
    assert_eq!(back, j);
    // A second study replaces the section, never stacks it.
    let again = demcal()
        .arg("transfer")
        .arg(dir.join("calibrated.toml"))
        .args(["--engine", "rapier-default", "--seeds", "1", "--out"])
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let md = std::fs::read_to_string(dir.join("report.md")).expect("md");
    assert_eq!(md.matches("## Engine transfer").count(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_engines_exit_2_naming_the_flag() {
    for bad in ["warp", "dt=0", "game,substeps=0"] {
        let out = demcal()
            .args([
                "transfer",
                "fixtures/materials/dry_sand.toml",
                "--engine",
                bad,
                "--out",
            ])
            .arg(std::env::temp_dir().join("demcal-cli-transfer-bad"))
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--engine"), "{bad}: {err}");
    }
}
