//! `demcal timestep`: JSON output shape and values, human table, argument validation.
use std::path::PathBuf;
use std::process::{Command, Output};

fn glass() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials/glass_beads.toml")
}

fn timestep(extra: &[&str]) -> Output {
    let path = glass();
    let mut args = vec!["timestep", path.to_str().expect("utf-8 path")];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(&args)
        .output()
        .expect("run demcal")
}

fn keys(v: &serde_json::Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().expect("object").keys().cloned().collect();
    k.sort();
    k
}

#[test]
fn json_is_one_object_with_the_contract_fields() {
    let out = timestep(&["--json", "--set", "particle.poisson_ratio=0.3"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    // Exactly one JSON value on stdout, nothing else.
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("stdout is one JSON object");
    assert_eq!(stdout.trim().lines().count(), 1);
    assert_eq!(
        keys(&v),
        ["cundall_s", "dt_s", "hertz_s", "inputs", "rayleigh_s"]
    );
    assert_eq!(
        keys(&v["inputs"]),
        [
            "density",
            "normk",
            "poisson_ratio",
            "radius",
            "v_max",
            "youngs_modulus"
        ]
    );
    let f = |k: &str| v[k].as_f64().expect(k);
    let min = f("rayleigh_s").min(f("hertz_s")).min(f("cundall_s"));
    assert!(
        (f("dt_s") - 0.2 * min).abs() <= 1e-15 * min,
        "dt {} min {min}",
        f("dt_s")
    );
    // Defaults and the hand-worked glass-bead values (see src/timestep.rs tests).
    assert_eq!(v["inputs"]["v_max"].as_f64(), Some(2.0));
    assert_eq!(v["inputs"]["normk"].as_f64(), Some(0.01));
    assert_eq!(v["inputs"]["radius"].as_f64(), Some(0.0025));
    assert!((f("rayleigh_s") / 3.059645e-4 - 1.0).abs() < 1e-6);
    assert!((f("hertz_s") / 5.297114e-4 - 1.0).abs() < 1e-6);
    assert!((f("cundall_s") / 7.874805e-4 - 1.0).abs() < 1e-6);
}

#[test]
fn flags_reach_the_computation() {
    let out = timestep(&["--json", "--v-max", "5", "--normk", "0.1"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["inputs"]["v_max"].as_f64(), Some(5.0));
    assert_eq!(v["inputs"]["normk"].as_f64(), Some(0.1));
}

#[test]
fn human_table_names_the_limit() {
    let out = timestep(&[]);
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for needle in ["Rayleigh", "Hertz", "Cundall", "limiting", "dt", "rapier"] {
        assert!(stdout.contains(needle), "{needle}: {stdout}");
    }
}

#[test]
fn bad_flags_exit_2() {
    for (args, needle) in [
        (&["--v-max", "0"][..], "--v-max"),
        (&["--v-max", "-1"][..], "--v-max"),
        (&["--normk", "0"][..], "--normk"),
        (&["--normk", "nan"][..], "--normk"),
        (&["--v-max", "fast"][..], "--v-max"),
        (
            &["--set", "particle.poisson_ratio=0.5"][..],
            "particle.poisson_ratio",
        ),
    ] {
        let out = timestep(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing on stdout");
    }
}
