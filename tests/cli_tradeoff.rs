//! `demcal tradeoff` as a user runs it: bad knobs exit 2; a small study on the slide test
//! prints its rows, marks an undominated Pareto front and writes the plot and tables.
use std::process::Command;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

#[test]
fn an_unknown_knob_or_zero_seeds_exits_2_naming_it() {
    for (flag, value, named) in [
        ("--knobs", "velocity", "velocity"),
        ("--seeds", "0", "--seeds"),
    ] {
        let out = demcal()
            .args([
                "tradeoff",
                "--material",
                "fixtures/materials/glass_beads.toml",
                "--test",
                "slide",
                flag,
                value,
                "--out",
            ])
            .arg(std::env::temp_dir().join("demcal-cli-tradeoff-bad"))
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(2), "{flag} {value}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(named),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn a_settle_study_of_the_slide_test_reports_a_pareto_front_against_its_reference() {
    let dir = std::env::temp_dir().join(format!("demcal-cli-tradeoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = demcal()
        .args([
            "tradeoff",
            "--material",
            "fixtures/materials/glass_beads.toml",
            "--set",
            "particle.radius=0.005",
            "--set",
            "particle.restitution=0.3",
            "--test",
            "slide",
            "--knobs",
            "settle",
            "--seeds",
            "1",
            "--json",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let rows = v["rows"].as_array().expect("rows");
    // quick, settle x3, and the reference (settle x0.3).
    assert_eq!(rows.len(), 3, "{rows:?}");
    let reference: Vec<_> = rows
        .iter()
        .filter(|r| r["setting"]["reference"] == true)
        .collect();
    assert_eq!(reference.len(), 1);
    assert_eq!(reference[0]["error"].as_f64(), Some(0.0));
    let point = |r: &serde_json::Value| (r["cpu_s"].as_f64(), r["error"].as_f64());
    for r in rows {
        let (Some(t), Some(e)) = point(r) else {
            panic!("every run finished: {r}");
        };
        assert!(t > 0.0 && e >= 0.0 && r["particles"].as_f64() > Some(100.0));
        // The slide angle of the same bed hardly depends on how long it settles.
        assert!(e < 3.0, "settle changed the onset by {e} deg: {r}");
        let dominated = rows.iter().any(|o| {
            let (Some(to), Some(eo)) = point(o) else {
                return false;
            };
            to <= t && eo <= e && (to < t || eo < e)
        });
        assert_eq!(r["pareto"].as_bool(), Some(!dominated), "{r}");
    }
    for f in [
        "tradeoff.png",
        "tradeoff.svg",
        "tradeoff.md",
        "tradeoff.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let table = std::fs::read_to_string(dir.join("tradeoff.md")).expect("table");
    assert!(table.contains("| slide | **quick** |"), "{table}");
}
