//! `demcal run repose` on a user's fixed-base rig, as a user runs it: the shipped glass beads
//! with a `[rig.repose]` section given by `--set`. The pour is counted exactly, and the JSON
//! carries the angle, the heap height, the rim flag and the rig.
use std::process::Command;

/// Runs `demcal run repose --json` on the shipped glass beads (10 mm, restitution 0.3: large
/// grains, large steps, a fast run) on a 0.1 m disc (10 diameters) with a 1 cm rim, pouring
/// `count` grains; returns the JSON and stderr.
fn fixed_base(count: u64, tag: &str) -> (serde_json::Value, String) {
    fixed_base_with(count, tag, &[])
}

/// [`fixed_base`] with more arguments for `demcal run`.
fn fixed_base_with(count: u64, tag: &str, extra: &[&str]) -> (serde_json::Value, String) {
    let out_dir = std::env::temp_dir().join(format!("demcal-rig-{}-{tag}", std::process::id()));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_demcal"));
    cmd.args([
        "run",
        "repose",
        "--material",
        "fixtures/materials/glass_beads.toml",
    ])
    .args(["--seed", "3", "--json", "--out"])
    .arg(&out_dir)
    .args(extra);
    for set in [
        "particle.radius=0.005".to_string(),
        "particle.restitution=0.3".to_string(),
        "rig.repose.method=fixed_base".to_string(),
        "rig.repose.base_radius=0.1".to_string(),
        "rig.repose.rim_height=0.01".to_string(),
        "rig.repose.pour_radius=0.04".to_string(),
        "rig.repose.pour_height=0.12".to_string(),
        "rig.repose.pour_rate=2000".to_string(),
        format!("rig.repose.pour_count={count}"),
        "rig.repose.pour_speed=0.5".to_string(),
    ] {
        cmd.args(["--set", &set]);
    }
    let out = cmd.output().expect("run demcal");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    let side = out_dir.join("repose_side.png");
    assert!(side.exists(), "{} missing", side.display());
    let _ = std::fs::remove_dir_all(&out_dir);
    (v, stderr)
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn a_fixed_base_pour_is_counted_exactly_and_reports_angle_height_and_rim() {
    let (m, _) = fixed_base(800, "full");
    let extra = &m["extra"];
    // Exactly pour_count grains poured: on the base or fallen off it.
    assert_eq!(extra["poured"].as_u64(), Some(800), "{extra}");
    let on_base = extra["on_base"].as_u64().expect("on_base");
    let spilled = extra["spilled"].as_u64().expect("spilled");
    assert_eq!(on_base + spilled, 800, "{extra}");
    assert_eq!(m["particles"].as_u64(), Some(on_base));
    // The angle, the heap height and the second reading from it.
    let angle = num(&m, "value");
    assert!((5.0..45.0).contains(&angle), "angle {angle}");
    let height = num(extra, "heap_height_m");
    assert!(height > 0.02 && height < 0.12, "height {height}");
    let from_height = num(extra, "angle_from_height_deg");
    let want = ((height - 0.01) / 0.1).atan().to_degrees();
    assert!((from_height - want).abs() < 1e-9, "{from_height} vs {want}");
    // 800 grains overflow a 10 d disc: the heap reached the rim, and no warning says otherwise.
    assert_eq!(extra["reached_rim"].as_bool(), Some(true), "{m}");
    let warnings: Vec<&str> = m["warnings"]
        .as_array()
        .expect("warnings")
        .iter()
        .filter_map(|w| w.as_str())
        .collect();
    assert!(
        !warnings.iter().any(|w| w.contains("incomplete")),
        "{warnings:?}"
    );
    // The rig actually built, in SI.
    let rig = &m["rig"];
    assert_eq!(rig["method"], "fixed_base");
    assert_eq!(rig["base"], "disc");
    assert_eq!(rig["pour_count"].as_u64(), Some(800));
    for (k, want) in [
        ("base_radius", 0.1),
        ("rim_height", 0.01),
        ("pour_radius", 0.04),
        ("pour_height", 0.12),
        ("pour_rate", 2000.0),
        ("pour_speed", 0.5),
    ] {
        assert_eq!(rig[k].as_f64(), Some(want), "rig.{k}");
    }
}

#[test]
fn a_pour_too_small_to_reach_the_rim_is_flagged_incomplete() {
    let (m, _) = fixed_base(150, "short");
    let extra = &m["extra"];
    assert_eq!(extra["poured"].as_u64(), Some(150), "{extra}");
    assert_eq!(extra["reached_rim"].as_bool(), Some(false), "{m}");
    let warned = m["warnings"]
        .as_array()
        .expect("warnings")
        .iter()
        .filter_map(|w| w.as_str())
        .any(|w| w.starts_with("heap incomplete"));
    assert!(warned, "{}", m["warnings"]);
}

#[test]
fn a_knob_turns_the_run_away_from_its_preset_and_a_bad_one_is_refused() {
    // Half the step: twice the steps per simulated second (the step rule is the preset's).
    let steps_per_s = |m: &serde_json::Value| num(&m["cost"], "steps") / num(m, "sim_s");
    let (preset, _) = fixed_base(150, "knob-preset");
    let (halved, _) = fixed_base_with(150, "knob-dt", &["--knob", "dt=0.5"]);
    let ratio = steps_per_s(&halved) / steps_per_s(&preset);
    assert!((ratio - 2.0).abs() < 0.02, "steps per s ratio {ratio}");
    // A knob that does not exist, or a factor that is not positive, fails before simulating,
    // naming the flag, what was given and what is allowed.
    for (bad, allowed) in [("mass=2", "speed"), ("speed=0", "positive")] {
        let out = Command::new(env!("CARGO_BIN_EXE_demcal"))
            .args([
                "run",
                "repose",
                "--material",
                "fixtures/materials/glass_beads.toml",
            ])
            .args(["--knob", bad])
            .output()
            .expect("run demcal");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(
            stderr.contains("--knob") && stderr.contains(bad) && stderr.contains(allowed),
            "{bad}: {stderr}"
        );
    }
}
