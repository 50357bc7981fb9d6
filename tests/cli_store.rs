//! The evaluation log and the outputs of `demcal calibrate --dry-run` against what happens to
//! files: a damaged line, a log that cannot be opened, a torn last line, a second calibration
//! on the same directory. Dry runs only (the closed-form stand-ins: a second each).
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SPEC: &str = "fixtures/materials/glass_beads.toml";

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("demcal-cli-store-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn dry_run(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(["calibrate", SPEC, "--dry-run", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("runs")
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "one JSON object ({e}): {} / {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

fn warnings(v: &serde_json::Value) -> Vec<String> {
    v["warnings"]
        .as_array()
        .expect("a warnings array")
        .iter()
        .map(|w| w.as_str().expect("text").to_string())
        .collect()
}

/// A calibration that ran to the end in `dir`, and its `calibrated.toml`.
fn good_outputs(dir: &Path) -> Vec<u8> {
    let out = dry_run(dir, &["--quiet"]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(dir.join("calibrated.toml")).expect("calibrated.toml")
}

/// The key of every record of the log (test, stage, parameters, seed): no two alike.
fn assert_no_duplicates(log: &Path) -> usize {
    let text = std::fs::read_to_string(log).expect("the log");
    let mut seen = HashSet::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let r: serde_json::Value = serde_json::from_str(line).expect("a record");
        let key = format!(
            "{} {} {} {}",
            r["test"], r["stage"], r["parameters"], r["seed"]
        );
        assert!(seen.insert(key.clone()), "duplicate record {key}");
    }
    seen.len()
}

#[test]
fn a_non_utf8_line_is_skipped_by_number_and_the_good_calibration_stays_byte_identical() {
    let dir = temp_dir("utf8");
    let good = good_outputs(&dir);
    let log = dir.join("evaluations.jsonl");
    let records = assert_no_duplicates(&log);
    let mut bytes = std::fs::read(&log).expect("log");
    bytes.extend_from_slice(b"\xff\xfe\x00 not text\n");
    std::fs::write(&log, &bytes).expect("damage the log");
    let out = dry_run(&dir, &["--json"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let w = warnings(&json(&out));
    let line = format!("line {} skipped: not UTF-8", records + 1);
    assert!(w.iter().any(|w| w.contains(&line)), "{w:?}");
    assert_eq!(json(&out)["evaluations"], 0, "every point resumed");
    assert_eq!(
        std::fs::read(dir.join("calibrated.toml")).expect("toml"),
        good,
        "calibrated.toml byte-identical"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_log_that_cannot_be_opened_is_the_error_and_leaves_every_output_untouched() {
    let dir = temp_dir("unwritable");
    let good = good_outputs(&dir);
    let report = std::fs::read(dir.join("report.html")).expect("report");
    // Root can write a read-only file; nobody can open a directory for appending.
    let log = dir.join("evaluations.jsonl");
    std::fs::remove_file(&log).expect("remove the log");
    std::fs::create_dir(&log).expect("a directory in its place");
    for mode in [&["--json"][..], &["--quiet"], &[]] {
        let out = dry_run(&dir, mode);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{mode:?}: {stderr}");
        assert!(
            stderr.contains("evaluations.jsonl"),
            "the first cause: {stderr}"
        );
        assert!(stderr.contains("as they were"), "{stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert_eq!(
            std::fs::read(dir.join("calibrated.toml")).expect("toml"),
            good
        );
        assert_eq!(
            std::fs::read(dir.join("report.html")).expect("html"),
            report
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_torn_line_is_warned_about_and_repaired_once() {
    let dir = temp_dir("torn");
    good_outputs(&dir);
    let log = dir.join("evaluations.jsonl");
    let records = assert_no_duplicates(&log);
    // Killed while writing a record: no end of line.
    let mut bytes = std::fs::read(&log).expect("log");
    bytes.extend_from_slice(br#"{"test":"volume","stage":"vol"#);
    std::fs::write(&log, &bytes).expect("tear");
    let first = dry_run(&dir, &["--json"]);
    assert_eq!(first.status.code(), Some(0), "{first:?}");
    let w = warnings(&json(&first));
    let line = format!("line {} skipped: torn", records + 1);
    assert!(w.iter().any(|w| w.contains(&line)), "{w:?}");
    assert!(
        w.iter().any(|w| w.contains(".bak-")),
        "the copy is named: {w:?}"
    );
    // The original is kept beside the repaired log.
    let backups: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.to_string_lossy().contains("evaluations.jsonl.bak-"))
        .collect();
    assert_eq!(backups.len(), 1, "{backups:?}");
    assert_eq!(std::fs::read(&backups[0]).expect("backup"), bytes);
    assert_eq!(
        assert_no_duplicates(&log),
        records,
        "only the torn line is gone"
    );
    // The next run reads a whole log: nothing to warn about, in any mode.
    let second = dry_run(&dir, &["--json"]);
    assert_eq!(second.status.code(), Some(0), "{second:?}");
    assert!(warnings(&json(&second)).is_empty(), "{second:?}");
    let quiet = dry_run(&dir, &["--quiet"]);
    assert!(quiet.stderr.is_empty(), "{quiet:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_damaged_line_is_reported_under_quiet_too() {
    let dir = temp_dir("quiet");
    good_outputs(&dir);
    let log = dir.join("evaluations.jsonl");
    let mut bytes = std::fs::read(&log).expect("log");
    bytes.extend_from_slice(b"garbage\n");
    std::fs::write(&log, &bytes).expect("damage");
    let out = dry_run(&dir, &["--quiet"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("skipped: not a record"), "{stderr}");
    assert!(out.stdout.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_calibration_on_a_held_directory_refuses_and_concurrent_ones_never_duplicate() {
    let dir = temp_dir("lock");
    good_outputs(&dir);
    let log = dir.join("evaluations.jsonl");
    let records = assert_no_duplicates(&log);
    let before = std::fs::read(&log).expect("log");
    // Held by another process (this test): refused, exit 2, nothing touched.
    {
        let _held = demcal::calibrate::store::OutLock::acquire(&dir).expect("lock");
        let out = dry_run(&dir, &["--set", "targets.angle_of_repose=30"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains("another calibration"), "{stderr}");
        assert_eq!(std::fs::read(&log).expect("log"), before);
    }
    // Three at once on a fresh directory: each either runs alone or refuses.
    let fresh = dir.join("fresh");
    let children: Vec<_> = (0..3)
        .map(|_| {
            Command::new(env!("CARGO_BIN_EXE_demcal"))
                .args(["calibrate", SPEC, "--dry-run", "--quiet", "--out"])
                .arg(&fresh)
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("starts")
        })
        .collect();
    let mut ran = 0;
    for child in children {
        let out = child.wait_with_output().expect("ends");
        let stderr = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => ran += 1,
            Some(2) => assert!(stderr.contains("another calibration"), "{stderr}"),
            other => panic!("{other:?}: {stderr}"),
        }
    }
    assert!(ran >= 1);
    assert_eq!(
        assert_no_duplicates(&fresh.join("evaluations.jsonl")),
        records
    );
    let _ = std::fs::remove_dir_all(&dir);
}
