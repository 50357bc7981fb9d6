//! `--executor slurm` on a real cluster (`ci/slurm/start.sh` starts a one-node one; `.ci/run`
//! does, and sets `DEMCAL_REQUIRE_SLURM=1` so that a missing cluster fails instead of skipping):
//!
//! | run | executor | what must hold |
//! |---|---|---|
//! | campaign of the four shipped materials, dry run (every stage, stand-ins) | local, slurm | same records, same calibrated specs, same summary |
//! | wheat on steel, slide stage, 2 seeds a point (real simulations) | local, slurm | same records bit for bit, same calibrated spec |
//! | the same, one array task cancelled (`scancel JOB_1`) | slurm | the task is submitted again; same records |
//! | `demcal validate`, the binary impacts (one array task a LIGGGHTS run) | local, slurm | same rows |
//!
//! and every store parses line by line.
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use demcal::calibrate::EvaluationRecord;
use demcal::MaterialSpec;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

/// Whether a cluster answers; without one the test is skipped, unless CI asks for it.
fn cluster() -> bool {
    let up = Command::new("sinfo")
        .args(["--noheader", "--format=%t"])
        .output()
        .is_ok_and(|o| o.status.success() && !o.stdout.is_empty());
    if !up {
        assert!(
            std::env::var_os("DEMCAL_REQUIRE_SLURM").is_none(),
            "DEMCAL_REQUIRE_SLURM is set but no Slurm cluster answers (start one with \
             ci/slurm/start.sh and export SLURM_CONF)"
        );
        eprintln!("skipped: no Slurm cluster (ci/slurm/start.sh starts one)");
    }
    up
}

fn fresh(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("demcal-slurm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Each record of a store as what decides the calibration (stage, seed and every float's bit
/// pattern), parsed line by line.
fn records(out: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(out.join("evaluations.jsonl")).expect("a store");
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            let r: EvaluationRecord = serde_json::from_str(line)
                .unwrap_or_else(|e| panic!("{}: line {}: {e}", out.display(), i + 1));
            format!("{} {} {:?}", r.stage, r.seed, r.bits)
        })
        .collect()
}

fn calibrated(out: &Path) -> MaterialSpec {
    MaterialSpec::from_path(&out.join("calibrated.toml"), &[]).expect("a calibrated spec")
}

/// `demcal calibrate` of the slide-only wheat spec.
fn calibrate(executor: &str, out: &Path) -> Command {
    let mut cmd = demcal();
    cmd.args(["calibrate", "fixtures/materials/wheat.toml"])
        .args(["--set", "targets={ slide_angle = { steel = 20.0 } }"])
        .args(["--seeds", "2", "--max-seeds", "2", "--slide-tolerance", "1"])
        .args(["--quiet", "--executor", executor, "--out"])
        .arg(out);
    cmd
}

const SHIPPED: [&str; 4] = ["dry_sand", "glass_beads", "plastic_pellets", "wheat"];

/// `demcal campaign --dry-run` of the shipped materials.
fn campaign(executor: &str, out: &Path) -> Command {
    let mut cmd = demcal();
    cmd.arg("campaign")
        .args(SHIPPED.map(|m| format!("fixtures/materials/{m}.toml")))
        .args(["--dry-run", "--quiet", "--executor", executor, "--out"])
        .arg(out);
    cmd
}

/// The summary's rows without what differs between any two runs (CPU, wall time).
fn summary(out: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(out.join("campaign.json")).expect("campaign.json");
    let json: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    json["materials"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| {
            serde_json::json!([
                r["name"],
                r["status"],
                r["converged"],
                r["achieved"],
                r["parameters"],
                r["evaluations"]
            ])
        })
        .collect()
}

fn succeeds(mut cmd: Command) -> String {
    let out = cmd.output().expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    // Exit 3 is a missed target: the outputs are written all the same.
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "{:?}: {stderr}",
        out.status
    );
    stderr
}

#[test]
fn slurm_and_local_calibrations_agree_record_for_record() {
    if !cluster() {
        return;
    }
    let (local, slurm) = (fresh("campaign-local"), fresh("campaign-slurm"));
    succeeds(campaign("local", &local));
    succeeds(campaign("slurm", &slurm));
    assert_eq!(summary(&local), summary(&slurm));
    for m in SHIPPED {
        let ours = records(&local.join(m));
        assert!(ours.len() >= 10, "{m}: {} records", ours.len());
        assert_eq!(ours, records(&slurm.join(m)), "{m}");
    }
    let (local, slurm) = (fresh("local"), fresh("slurm"));
    succeeds(calibrate("local", &local));
    succeeds(calibrate("slurm", &slurm));
    let ours = records(&local);
    assert!(ours.len() >= 4, "{} records", ours.len());
    assert_eq!(ours, records(&slurm), "real simulations");
    let (a, b) = (calibrated(&local), calibrated(&slurm));
    assert_eq!(a.particle, b.particle);
    assert_eq!(a.surfaces, b.surfaces);
    cancelled_task_is_submitted_again(&ours);
    let validate = |executor: &str| {
        let out = demcal()
            .args(["validate", "--json", "--executor", executor, "--out"])
            .arg(fresh("validate"))
            .output()
            .expect("runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).expect("rows");
        // What a scene measured, not what it cost.
        rows.into_iter()
            .map(|r| serde_json::json!([r["run"], r["demcal"], r["gap"]]))
            .collect::<Vec<_>>()
    };
    let rows = validate("local");
    assert!(rows.len() >= 3, "{rows:?}");
    assert_eq!(rows, validate("slurm"));
    for dir in [
        "campaign-local",
        "campaign-slurm",
        "local",
        "slurm",
        "validate",
    ] {
        let _ = std::fs::remove_dir_all(fresh(dir));
    }
}

/// One task of the first array is cancelled while it runs; the driver submits it again, and
/// the store ends as the local one.
fn cancelled_task_is_submitted_again(local: &BTreeSet<String>) {
    let out = fresh("cancel");
    let mut cmd = calibrate("slurm", &out);
    cmd.arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let child = cmd.spawn().expect("starts");
    let started = Instant::now();
    let task = loop {
        let q = Command::new("squeue")
            .args(["--noheader", "--format=%i %t", "--name=demcal"])
            .output()
            .expect("squeue");
        let text = String::from_utf8_lossy(&q.stdout).into_owned();
        if let Some(id) = text
            .lines()
            .filter_map(|l| l.split_once(' '))
            .find(|(id, state)| id.ends_with("_1") && *state == "R")
            .map(|(id, _)| id.to_string())
        {
            break id;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no running task 1: {text}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let status = Command::new("scancel")
        .arg(&task)
        .status()
        .expect("scancel");
    assert!(status.success());
    let done = child.wait_with_output().expect("ends");
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert!(
        matches!(done.status.code(), Some(0 | 3)),
        "{:?}: {stderr}",
        done.status
    );
    assert_eq!(&records(&out), local, "after the cancelled task");
    let json: serde_json::Value = serde_json::from_slice(&done.stdout).expect("one JSON object");
    let warnings = json["warnings"].to_string();
    assert!(
        warnings.contains("1 task(s) left no record: submitted again (1 of 2)"),
        "{warnings}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
