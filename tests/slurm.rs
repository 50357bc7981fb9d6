//! `--executor slurm` on a real cluster (`ci/slurm/start.sh` starts a one-node one; `.ci/run`
//! does, and sets `DEMCAL_REQUIRE_SLURM=1` so that a missing cluster fails instead of skipping):
//!
//! | run | executor | what must hold |
//! |---|---|---|
//! | campaign of the four shipped materials, dry run (every stage, stand-ins) | local, slurm | same records, same calibrated specs, same summary |
//! | wheat on steel, slide stage, 2 seeds a point (real simulations); on Slurm one array task cancelled (`scancel JOB_1`) | local, slurm | the task submitted again; same records bit for bit, same calibrated spec |
//! | the same, Ctrl-C on the driver while its array runs | slurm | exit 130, the array cancelled, partial outputs written |
//! | `demcal validate`, the binary impacts (one array task a LIGGGHTS run) | local, slurm | same rows |
//! | `demcal tradeoff`, the slide test's settle knob on coarse beads (one array task a run) | local, slurm | same values |
//! | `demcal transfer` of calibrated wheat's steel slide (2 seeds) | local, slurm | same cells |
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

/// The one JSON object a successful command prints.
fn json_of(mut cmd: Command) -> serde_json::Value {
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn succeeds(mut cmd: Command) {
    let out = cmd.output().expect("runs");
    // Exit 3 is a missed target: the outputs are written all the same.
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "{:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Bad executor options exit 2 before anything is written, cluster or not.
#[test]
fn bad_executor_options_exit_2_and_write_nothing() {
    let out = std::env::temp_dir().join(format!("demcal-slurm-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let cases: [(&[&str], &str); 3] = [
        (
            &["--executor", "slurm", "--slurm-time", "1h"],
            "--slurm-time 1h: not a time limit",
        ),
        (
            &["--slurm-partition", "short"],
            "the --slurm-* options need --executor slurm",
        ),
        (
            &[
                "--executor",
                "slurm",
                "--slurm-template",
                "/nonexistent.sbatch",
            ],
            "--slurm-template /nonexistent.sbatch: cannot read it",
        ),
    ];
    for (args, message) in cases {
        let run = demcal()
            .args([
                "calibrate",
                "fixtures/materials/wheat.toml",
                "--dry-run",
                "--out",
            ])
            .arg(&out)
            .args(args)
            .output()
            .expect("runs");
        assert_eq!(run.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn slurm_and_local_calibrations_agree_record_for_record() {
    if !cluster() {
        return;
    }
    let nowhere = demcal()
        .args(["calibrate", "fixtures/materials/wheat.toml", "--dry-run"])
        .args([
            "--executor",
            "slurm",
            "--slurm-partition",
            "no-such-partition",
            "--out",
        ])
        .arg(fresh("partition"))
        .output()
        .expect("runs");
    assert_eq!(nowhere.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&nowhere.stderr).contains("a partition of this cluster"));
    let (local, slurm) = (fresh("campaign-local"), fresh("campaign-slurm"));
    succeeds(campaign("local", &local));
    succeeds(campaign("slurm", &slurm));
    assert_eq!(summary(&local), summary(&slurm));
    for m in SHIPPED {
        let ours = records(&local.join(m));
        assert!(ours.len() >= 10, "{m}: {} records", ours.len());
        assert_eq!(ours, records(&slurm.join(m)), "{m}");
    }
    // Real simulations: the Slurm run has one task of its first array cancelled on the way.
    let local = fresh("local");
    succeeds(calibrate("local", &local));
    let ours = records(&local);
    assert!(ours.len() >= 4, "{} records", ours.len());
    let slurm = slurm_run_with_a_cancelled_task();
    assert_eq!(ours, records(&slurm), "real simulations");
    let (a, b) = (calibrated(&local), calibrated(&slurm));
    assert_eq!(a.particle, b.particle);
    assert_eq!(a.surfaces, b.surfaces);
    ctrl_c_cancels_the_array();
    for dir in [
        "campaign-local",
        "campaign-slurm",
        "local",
        "slurm",
        "partition",
    ] {
        let _ = std::fs::remove_dir_all(fresh(dir));
    }
}

/// The studies on Slurm and locally: what each run measured, not what it cost. A test of its
/// own, so that it runs beside the calibrations' (their tasks are told apart by directory).
#[test]
fn slurm_and_local_studies_agree_row_for_row() {
    if !cluster() {
        return;
    }
    let validate = |executor: &str| {
        let mut cmd = demcal();
        cmd.args(["validate", "--json", "--executor", executor, "--out"])
            .arg(fresh("validate"));
        let rows = json_of(cmd);
        let rows = rows.as_array().expect("rows").iter();
        rows.map(|r| serde_json::json!([r["run"], r["demcal"], r["gap"]]))
            .collect::<Vec<_>>()
    };
    let rows = validate("local");
    assert!(rows.len() >= 3, "{rows:?}");
    assert_eq!(rows, validate("slurm"));
    let tradeoff = |executor: &str| {
        let mut cmd = demcal();
        cmd.args([
            "tradeoff",
            "--material",
            "fixtures/materials/glass_beads.toml",
        ])
        .args([
            "--set",
            "particle.radius=0.005",
            "--set",
            "particle.restitution=0.3",
        ])
        .args([
            "--test", "slide", "--knobs", "settle", "--seeds", "1", "--json",
        ])
        .args(["--executor", executor, "--out"])
        .arg(fresh("tradeoff"));
        let study = json_of(cmd);
        let rows = study["rows"].as_array().expect("rows").iter();
        rows.map(|r| serde_json::json!([r["setting"]["label"], r["values"]]))
            .collect::<Vec<_>>()
    };
    let rows = tradeoff("local");
    assert_eq!(rows.len(), 3, "{rows:?}");
    assert_eq!(rows, tradeoff("slurm"));
    let transfer = |executor: &str| {
        let mut cmd = demcal();
        cmd.args(["transfer", "fixtures/calibrated/wheat.toml"])
            .args(["--set", "targets={ slide_angle = { steel = 20.0 } }"])
            .args(["--engine", "rapier-default", "--seeds", "2", "--json"])
            .args(["--executor", executor, "--out"])
            .arg(fresh("transfer"));
        let t = json_of(cmd);
        let cells = t["rows"][0]["cells"].as_array().expect("cells").iter();
        cells
            .map(|c| serde_json::json!([c["value"], c["se"], c["seeds"], c["note"]]))
            .collect::<Vec<_>>()
    };
    let cells = transfer("local");
    assert!(cells[0][0].is_number(), "{cells:?}");
    assert_eq!(cells, transfer("slurm"));
    for dir in ["validate", "tradeoff", "transfer"] {
        let _ = std::fs::remove_dir_all(fresh(dir));
    }
}

/// The slide-only wheat calibration on Slurm, with index 1 of its first array cancelled while
/// it runs: the driver submits it again, and says so.
fn slurm_run_with_a_cancelled_task() -> PathBuf {
    let out = fresh("slurm");
    let mut cmd = calibrate("slurm", &out);
    cmd.arg("--json")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let child = cmd.spawn().expect("starts");
    // Two seeds a point: indices 0 and 1.
    let task = running_task(&out, "_1");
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
    let json: serde_json::Value = serde_json::from_slice(&done.stdout).expect("one JSON object");
    let warnings = json["warnings"].to_string();
    assert!(
        warnings.contains("1 task(s) left no record: submitted again (1 of 2)"),
        "{warnings}"
    );
    out
}

/// A running array task of a demcal job submitted from `out` (its batch script lies there)
/// whose id (`JOB_INDEX`) ends with `suffix`, waiting up to two minutes.
fn running_task(out: &Path, suffix: &str) -> String {
    let started = Instant::now();
    let out = out.display().to_string();
    loop {
        let q = Command::new("squeue")
            .args(["--noheader", "--format=%i %t %o", "--name=demcal"])
            .output()
            .expect("squeue");
        let text = String::from_utf8_lossy(&q.stdout).into_owned();
        let task = text.lines().find_map(|l| {
            let mut fields = l.split_whitespace();
            let (id, state, command) = (fields.next()?, fields.next()?, fields.next()?);
            let ours = id.ends_with(suffix) && state == "R" && command.starts_with(&out);
            ours.then(|| id.to_string())
        });
        if let Some(id) = task {
            return id;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no running task: {text}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Ctrl-C on the driver while its first array runs: the array is cancelled, the calibration
/// ends as interrupted (exit 130) with its partial outputs, and no demcal task is left.
fn ctrl_c_cancels_the_array() {
    let out = fresh("interrupt");
    let mut cmd = calibrate("slurm", &out);
    cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    let child = cmd.spawn().expect("starts");
    let task = running_task(&out, "");
    let job = task.split('_').next().unwrap_or(&task).to_string();
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let done = child.wait_with_output().expect("ends");
    assert_eq!(
        done.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let q = Command::new("squeue")
        .args(["--noheader", "--jobs", &job])
        .output()
        .expect("squeue");
    assert!(
        String::from_utf8_lossy(&q.stdout).trim().is_empty(),
        "job {job} still queued"
    );
    let partial = std::fs::read_to_string(out.join("calibrated.toml")).expect("partial outputs");
    assert!(partial.contains("PARTIAL"), "{partial}");
    let _ = std::fs::remove_dir_all(&out);
}
