//! `demcal calibrate` as a user runs it: bad input exits 2; a volume-only calibration prints the
//! JSON contract and leaves every output on disk.
use std::process::Command;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

#[test]
fn bad_arguments_exit_2_with_a_message() {
    let out = demcal()
        .args(["calibrate", "fixtures/materials/glass_beads.toml", "--out"])
        .arg(std::env::temp_dir().join("demcal-cli-cal-bad"))
        .args(["--seeds", "0"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seeds"));
    let out = demcal()
        .args([
            "calibrate",
            "fixtures/materials/glass_beads.toml",
            "--out",
            "/tmp/x",
            "--set",
            "particle.poisson_ratio=0.7",
        ])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("poisson_ratio"));
}

#[test]
fn a_volume_only_calibration_prints_the_json_contract_and_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-cal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Only a bulk-density target: the surface and internal friction stages are skipped.
    let calibrate = || {
        let out = demcal()
            .args([
                "calibrate",
                "fixtures/materials/glass_beads.toml",
                "--json",
                "--out",
            ])
            .arg(&dir)
            .args([
                "--set",
                "particle.radius=0.005",
                "--set",
                "particle.restitution=0.3",
            ])
            .args(["--set", "targets={ bulk_density = 1400.0 }"])
            // The contract, not the statistics: three seeds give the packing fraction an error.
            .args(["--max-seeds", "3"])
            .output()
            .expect("runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
                .expect("one JSON object");
        v
    };
    let v = calibrate();
    for key in [
        "parameters",
        "achieved",
        "converged",
        "evaluations",
        "wall_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    let bulk = v["achieved"]["bulk_density"]
        .as_f64()
        .expect("bulk density achieved");
    assert!((bulk - 1400.0).abs() <= 14.0, "{bulk}");
    assert!(v["achieved"]["angle_of_repose"].is_null());
    assert_eq!(v["converged"], serde_json::json!({ "volume": true }), "{v}");
    for f in [
        "calibrated.toml",
        "report.md",
        "report.html",
        "evaluations.jsonl",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let runs = std::fs::read_dir(dir.join("runs"))
        .expect("per-run plots")
        .count();
    assert!(runs >= 1);
    // Each simulation records the CPU time of the thread that ran it: some, and no more than
    // its wall time (seeds run on threads of their own, so a process-wide clock would exceed
    // it); the command reports at least their sum (it also counts the attempts the guard
    // halted and each run's pictures).
    let log = std::fs::read_to_string(dir.join("evaluations.jsonl")).expect("log");
    let mut cpu_sum = 0.0;
    for line in log.lines() {
        let r: serde_json::Value = serde_json::from_str(line).expect("json");
        let (cpu, wall) = (
            r["cpu_s"].as_f64().expect("cpu_s"),
            r["wall_s"].as_f64().expect("wall_s"),
        );
        assert!(
            cpu > 0.0 && cpu <= 1.01 * wall + 0.01,
            "cpu {cpu} s, wall {wall} s"
        );
        cpu_sum += cpu;
    }
    let cpu = v["cpu_s"].as_f64().expect("cpu_s");
    assert!(
        cpu >= cpu_sum * (1.0 - 1e-9) && cpu <= 1.5 * cpu_sum + 1.0,
        "{cpu} against {cpu_sum}"
    );
    // The report shows the final simulation of the stage (its filled box), embedded in the HTML.
    let md = std::fs::read_to_string(dir.join("report.md")).expect("report");
    assert!(md.contains("## Final simulation of each stage"), "{md}");
    let shown = md
        .lines()
        .find_map(|l| {
            l.strip_prefix("![volume](")
                .and_then(|l| l.strip_suffix(')'))
        })
        .expect("a picture of the volume stage");
    assert!(dir.join(shown).is_file(), "{shown}");
    let html = std::fs::read_to_string(dir.join("report.html")).expect("html");
    assert!(html.contains("<img alt=\"volume\" src=\"data:image/png;base64,"));
    // Rerunning resumes: no new simulations.
    let again = calibrate();
    assert_eq!(again["evaluations"].as_u64(), Some(0), "{again}");
    assert_eq!(again["cpu_s"].as_f64(), Some(0.0), "{again}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missed_target_exits_3_after_writing_every_output_with_the_verdict() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-cal-miss-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // atan(1.5) = 56 deg is the steepest slide the friction range reaches.
    let out = demcal()
        .args([
            "calibrate",
            "fixtures/materials/glass_beads.toml",
            "--dry-run",
            "--json",
            "--out",
        ])
        .arg(&dir)
        .args(["--set", "targets.slide_angle.steel=70.0"])
        .output()
        .expect("runs");
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("slide:steel"), "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).expect("one JSON object");
    assert_eq!(v["converged"]["slide:steel"], false, "{v}");
    assert_eq!(v["converged"]["repose"], true, "{v}");
    for f in [
        "calibrated.toml",
        "report.md",
        "report.html",
        "evaluations.jsonl",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
    assert!(
        report.contains("MISSED") && report.contains("[0.02, 1.50]"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_stops_a_calibration_which_still_writes_its_partial_outputs() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-cal-int-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let child = demcal()
        .args([
            "calibrate",
            "fixtures/materials/glass_beads.toml",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starts");
    // Into the first box fills (a quick one takes about 15 s of CPU).
    std::thread::sleep(std::time::Duration::from_secs(2));
    let signal = Command::new("sh")
        .arg("-c")
        .arg(format!("kill -INT {}", child.id()))
        .status()
        .expect("sends the signal");
    assert!(signal.success());
    let started = std::time::Instant::now();
    let out = child.wait_with_output().expect("exits");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // It stops at the simulations' next step, not after them.
    assert!(started.elapsed().as_secs() < 10, "{:?}", started.elapsed());
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let report = std::fs::read_to_string(dir.join("report.md")).expect("a partial report");
    assert!(report.contains("PARTIAL REPORT"), "{report}");
    assert!(report.contains("interrupted"), "{report}");
    assert!(dir.join("calibrated.toml").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_rolling_coupling_flag_reaches_the_repose_stage() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-cal-coupling-{}", std::process::id()));
    let particle = |coupling: &str| {
        let out = demcal()
            .args([
                "calibrate",
                "fixtures/materials/dry_sand.toml",
                "--dry-run",
                "--json",
            ])
            .args(["--rolling-coupling", coupling, "--out"])
            .arg(&dir)
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(0), "{coupling}");
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        let p = &json["parameters"]["particle"];
        (
            p["friction"].as_f64().expect("friction"),
            p["rolling_friction"].as_f64().expect("rolling friction"),
        )
    };
    // The shipped dry sand starts at friction 0.5, rolling friction 0.2.
    let (mu, mu_r) = particle("fixed-rolling");
    assert!(mu != 0.5 && mu_r == 0.2, "{mu} {mu_r}");
    let (mu, mu_r) = particle("0.5");
    assert!((mu_r - 0.5 * mu).abs() < 1e-12, "{mu} {mu_r}");
    let (mu, mu_r) = particle("equal");
    assert_eq!(mu, mu_r);
    let out = demcal()
        .args(["calibrate", "fixtures/materials/dry_sand.toml", "--dry-run"])
        .args(["--rolling-coupling", "-1", "--out"])
        .arg(&dir)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rolling-coupling"));
    let _ = std::fs::remove_dir_all(&dir);
}
