//! `demcal validate` as the validation suite runs it: the binary scenes against the committed
//! LIGGGHTS results (CI runs only these; the heaps take minutes each), and a bad scene name.
use std::process::Command;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

#[test]
fn binary_rebounds_match_the_restitution_and_sit_next_to_liggghts_with_both_cpu_times() {
    let out = demcal()
        .args(["validate", "--scenes", "binary", "--json"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON value");
    let rows = rows.as_array().expect("rows");
    // LIGGGHTS ran e 0.1 / 0.5 / 0.9 and e 0.1 at a finer step.
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in rows {
        let gap = r["gap"].as_f64().expect("gap");
        assert!(gap.abs() <= 0.05, "{r}");
        assert!(r["liggghts_cpu_s"].as_f64().is_some(), "{r}");
        assert!(r["demcal_cpu_s"].as_f64().is_some(), "{r}");
        assert!(
            r["liggghts"].as_str().expect("text").contains("ball-ball"),
            "{r}"
        );
    }
}

#[test]
fn an_unknown_scene_exits_2_and_lists_the_scenes() {
    let out = demcal()
        .args(["validate", "--scenes", "avalanche"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("avalanche") && err.contains("heap"), "{err}");
}
