//! `demcal campaign` as a user runs it: several materials at once, each exactly as its own
//! `demcal calibrate` would calibrate it, and one summary table of them.
use std::process::Command;

fn demcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_demcal"))
}

const MATERIALS: [&str; 2] = ["glass_beads", "wheat"];

#[test]
fn a_campaign_calibrates_each_material_as_calibrate_does_and_sums_them_up() {
    let dir = std::env::temp_dir().join(format!("demcal-campaign-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let files: Vec<String> = MATERIALS
        .iter()
        .map(|m| format!("fixtures/materials/{m}.toml"))
        .collect();
    let out = demcal()
        .arg("campaign")
        .args(&files)
        .args(["--dry-run", "--json", "--out"])
        .arg(dir.join("campaign"))
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(summary["executor"], "local");
    let rows = summary["materials"].as_array().expect("rows");
    assert_eq!(rows.len(), MATERIALS.len());
    let md = std::fs::read_to_string(dir.join("campaign/campaign.md")).expect("campaign.md");
    for (row, (name, file)) in rows.iter().zip(MATERIALS.iter().zip(&files)) {
        assert_eq!(row["name"], *name);
        assert_eq!(row["status"], "met");
        let alone = dir.join(format!("alone-{name}"));
        let status = demcal()
            .args(["calibrate", file, "--dry-run", "--quiet", "--out"])
            .arg(&alone)
            .status()
            .expect("runs");
        assert!(status.success());
        let calibrated =
            |d: &std::path::Path| std::fs::read_to_string(d.join("calibrated.toml")).unwrap();
        assert_eq!(
            calibrated(&dir.join("campaign").join(name)),
            calibrated(&alone)
        );
        let density = row["parameters"]["particle"]["density"].as_f64().unwrap();
        assert!(md.contains(&format!("| {name} | met |")), "{md}");
        assert!(md.contains(&format!("{density:.1}")), "{md}");
    }
    let twice = demcal()
        .args(["campaign", &files[0], &files[0], "--dry-run", "--out"])
        .arg(dir.join("twice"))
        .output()
        .expect("runs");
    assert_eq!(twice.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&twice.stderr).contains("a second material named 'glass_beads'")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
