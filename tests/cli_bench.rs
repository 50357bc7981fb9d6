//! `demcal bench`: JSON output shape and argument validation (no timing goals: those belong in
//! the benchmark itself).
use std::process::{Command, Output};

fn bench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
        .arg("bench")
        .args(args)
        .output()
        .expect("run demcal")
}

#[test]
fn json_is_one_object_with_a_run_per_size() {
    let out = bench(&["--sizes", "200", "--sim-seconds", "0.05", "--json"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    assert_eq!(stdout.trim().lines().count(), 1, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("stdout is one JSON object");
    assert_eq!(v["target_overhead_pct"].as_f64(), Some(50.0));
    assert_eq!(v["target_cpu_per_sim_s_4000"].as_f64(), Some(8.0));
    assert_eq!(v["target_resting_fraction"].as_f64(), Some(0.1));
    let runs = v["runs"].as_array().expect("runs array");
    assert_eq!(runs.len(), 1);
    let run = runs[0].as_object().expect("run object");
    let mut keys: Vec<&str> = run.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "cpu_per_sim_s_bare",
            "cpu_per_sim_s_demcal",
            "cpu_per_sim_s_rapier_like",
            "moving_ms_per_step",
            "overhead_pct",
            "particle_steps_per_s",
            "particles",
            "rapier_share",
            "ratio_to_rapier_like",
            "rest_at_s",
            "resting_asleep",
            "resting_ms_per_step",
            "rolling_overhead_pct",
            "sim_s",
            "steps",
            "wall_per_sim_s_bare",
            "wall_per_sim_s_demcal",
            "wall_s_bare",
            "wall_s_demcal"
        ]
    );
    let f = |k: &str| run[k].as_f64().unwrap_or_else(|| panic!("{k} is a number"));
    assert_eq!(run["particles"].as_u64(), Some(200));
    assert!(run["steps"].as_u64().expect("steps") > 0);
    assert!((f("sim_s") - 0.05).abs() < 0.01, "sim_s {}", f("sim_s"));
    for k in [
        "sim_s",
        "wall_s_demcal",
        "wall_s_bare",
        "wall_per_sim_s_demcal",
        "wall_per_sim_s_bare",
        "particle_steps_per_s",
        "cpu_per_sim_s_demcal",
        "cpu_per_sim_s_bare",
        "cpu_per_sim_s_rapier_like",
        "moving_ms_per_step",
    ] {
        assert!(f(k).is_finite() && f(k) > 0.0, "{k} = {}", f(k));
    }
    assert!((0.0..=1.0).contains(&f("resting_asleep")));
    // The overhead's value is a benchmark result, not a test: only that it is a number.
    assert!(f("overhead_pct").is_finite());
    assert!((0.0..=1.0).contains(&f("rapier_share")));
}

#[test]
fn invalid_sizes_and_times_exit_2_with_a_message() {
    for args in [
        &["--sizes", "0"][..],
        &["--sizes", "100,0"],
        &["--sizes", "100", "--sim-seconds", "0"],
        &["--sizes", "100", "--sim-seconds", "-1"],
        &["--sizes", "100", "--sim-seconds", "nan"],
    ] {
        let out = bench(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--sizes") || err.contains("--sim-seconds"),
            "{args:?}: {err}"
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}
