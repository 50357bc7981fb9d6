//! The same input and seed give the same result on the same build: `demcal run slide` and
//! `demcal run repose` twice with one seed print identical JSON values (only the timings may
//! differ). Rolling resistance adds and removes a joint per contact every step; neither
//! rapier's narrow-phase order nor a hash map may leak into the result.
use std::process::Command;

mod common;

/// `--set` flags for [`common::SMALL_HEAP`] with [`common::BEADS`] (the repose preset's heap
/// takes minutes).
fn small_heap_flags() -> Vec<String> {
    common::BEADS
        .iter()
        .chain(common::SMALL_HEAP.iter())
        .flat_map(|kv| ["--set".to_string(), kv.to_string()])
        .collect()
}

fn run_json(test: &str, set: &[&str], dir: &std::path::Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args([
            "run",
            test,
            "--material",
            "fixtures/materials/glass_beads.toml",
            "--fidelity",
            "quick",
            "--seed",
            "2",
            "--json",
            "--out",
        ])
        .arg(dir)
        .args(if test == "repose" {
            small_heap_flags()
        } else {
            Vec::new()
        })
        .args(set.iter().flat_map(|kv| ["--set", kv]))
        .output()
        .expect("run demcal");
    assert!(
        out.status.success(),
        "{test}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let obj = v.as_object_mut().expect("an object");
    // Timings are the only values allowed to differ between two runs.
    obj.remove("wall_s");
    let cost = obj
        .get_mut("cost")
        .and_then(|c| c.as_object_mut())
        .expect("cost");
    cost.remove("rapier_s");
    cost.remove("demcal_s");
    cost.remove("cpu_s");
    v
}

fn same_twice(test: &str, set: &[&str]) {
    let tmp = std::env::temp_dir().join(format!(
        "demcal-determinism-{test}{}-{}",
        set.join("-"),
        std::process::id()
    ));
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| run_json(test, set, &tmp.join("a")));
        let b = run_json(test, set, &tmp.join("b"));
        (a.join().expect("thread"), b)
    });
    let _ = std::fs::remove_dir_all(&tmp);
    // The plot paths name the two output folders; everything else must match exactly.
    let strip = |mut v: serde_json::Value| {
        v.as_object_mut().map(|o| o.remove("plots"));
        v
    };
    assert!(a["value"].as_f64().is_some_and(f64::is_finite), "{a}");
    assert_eq!(strip(a), strip(b), "{test}: two runs with one seed differ");
}

#[test]
fn slide_with_one_seed_is_identical_twice() {
    same_twice("slide", &[]);
}

/// The substep spring keeps its rotation in the joints' frames and re-anchors them in the
/// pairs' order: the same seed still gives the same bed.
#[test]
fn slide_with_the_substep_spring_is_identical_twice() {
    same_twice("slide", &["particle.rolling_model=epsd_substep"]);
}

#[test]
fn repose_with_one_seed_is_identical_twice() {
    same_twice("repose", &[]);
}
