//! Calibration against real simulations (quick preset, 5 mm-radius beads): targets produced by
//! the forward tests at known parameters are reproduced by the calibrated parameters.
use demcal::calibrate::{calibrate, CalibrateOptions, Calibration};
use demcal::procedures::{self, Fidelity, RunOptions, TestKind};
use demcal::MaterialSpec;
use std::path::PathBuf;

mod common;

fn beads(set: &[String]) -> MaterialSpec {
    let set: Vec<&str> = set.iter().map(String::as_str).collect();
    common::beads(&set)
}

/// Calibrates `spec` on the quick preset, seed 1, quietly, in a fresh temporary directory.
fn calibrate_quick(spec: &MaterialSpec, name: &str) -> (Calibration, PathBuf) {
    let dir = std::env::temp_dir().join(format!("demcal-calsim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = CalibrateOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        out_dir: dir.clone(),
        quiet: true,
        // The targets are measured with seed 1 and recovered with seed 1: no seed noise to
        // average, so no extra seeds (tests/calibrate_loop.rs covers the noisy case).
        max_seeds: 1,
        ..CalibrateOptions::default()
    };
    (calibrate(spec, &options).expect("calibration"), dir)
}

#[test]
fn forward_targets_are_recovered_by_the_volume_and_slide_stages() {
    // [`common::beads`]: 5 mm radius, restitution 0.3.
    let base: Vec<String> = Vec::new();
    // Forward runs at the "true" parameters: particle density 2500, steel friction 0.45.
    let truth = {
        let mut s = base.clone();
        s.extend([
            "surfaces.steel.friction=0.45".to_string(),
            "surfaces.steel.rolling_friction=0.45".to_string(),
        ]);
        beads(&s)
    };
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    let (bulk, slide) = std::thread::scope(|s| {
        let v = s.spawn(|| procedures::run(TestKind::Volume, &truth, &opts).expect("volume"));
        let sl = procedures::run(TestKind::Slide, &truth, &opts).expect("slide");
        (v.join().expect("thread"), sl)
    });

    // Start elsewhere and calibrate against those measurements (no repose target: skipped).
    let mut start = base;
    start.extend([
        "particle.density=2000".to_string(),
        "surfaces.steel.friction=0.3".to_string(),
        "surfaces.steel.rolling_friction=0.3".to_string(),
        format!("targets.bulk_density={}", bulk.value),
        format!("targets.slide_angle.steel={}", slide.value),
    ]);
    let mut spec = beads(&start);
    spec.targets.angle_of_repose = None;
    let (cal, dir) = calibrate_quick(&spec, "volume-slide");

    let achieved = cal.achieved.bulk_density.expect("volume stage ran");
    assert!(
        (achieved - bulk.value).abs() <= 0.01 * bulk.value,
        "bulk density {achieved} vs target {}",
        bulk.value
    );
    // Particle density scales bulk density one to one: the calibrated value is near the truth.
    assert!(
        (cal.spec.particle.density - 2500.0).abs() < 0.03 * 2500.0,
        "density {}",
        cal.spec.particle.density
    );
    let angle = cal.achieved.slide_angle["steel"];
    assert!(
        (angle - slide.value).abs() <= 0.5 + 1e-9,
        "slide {angle} deg vs target {} deg",
        slide.value
    );
    assert!(
        cal.iterations.values().all(|&n| n <= 6),
        "{:?}",
        cal.iterations
    );
    // No repose target: no repose stage (model only what the scene requires).
    assert!(
        !cal.iterations.keys().any(|k| k.contains("repose")),
        "{:?}",
        cal.iterations
    );
    assert!(cal.all_converged(), "{:?}", cal.converged());
    assert!(dir.join("evaluations.jsonl").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_forward_angle_of_repose_is_recovered_by_the_internal_friction_stage() {
    // A small fixed-base heap (1000 grains of 1 cm on a 10 d disc): a pile fast.
    let base: Vec<String> = ["particle.friction=0.5", "particle.rolling_friction=0.5"]
        .iter()
        .chain(common::SMALL_HEAP.iter())
        .map(|s| s.to_string())
        .collect();
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    };
    let pile = procedures::run(TestKind::Repose, &beads(&base), &opts).expect("repose");

    // Start at friction = rolling friction 0.3 and calibrate back to the measured angle.
    let mut start = base;
    start.extend([
        "particle.friction=0.3".to_string(),
        "particle.rolling_friction=0.3".to_string(),
        format!("targets.angle_of_repose={}", pile.value),
    ]);
    let mut spec = beads(&start);
    spec.targets.bulk_density = None;
    spec.targets.slide_angle.clear();
    let (cal, dir) = calibrate_quick(&spec, "repose");
    let angle = cal.achieved.angle_of_repose.expect("repose stage ran");
    let stage = cal
        .stages
        .iter()
        .find(|s| s.stage == "repose")
        .expect("repose stage");
    let points: Vec<(f64, f64)> = stage.steps.iter().map(|p| (p.parameter, p.value)).collect();
    // This 6 d heap reads its angle to about +-3 deg between neighbouring frictions (one seed:
    // a new friction is a new trajectory), three times the tolerance, so landing within 1 deg
    // is luck (it did at twisting 0.1, not at 0.15: 0.30 -> 26.1, 0.43 -> 34.7, 0.36 -> 26.8,
    // 0.38 -> 29.4, 0.39 -> 27.3, 0.40 -> 26.8 against 30.5). What the stage must do: bracket
    // the target, keep its closest point, and say truthfully whether it met the tolerance.
    let below = points.iter().any(|p| p.1 < pile.value);
    let above = points.iter().any(|p| p.1 > pile.value);
    assert!(
        below && above,
        "target {} not bracketed: {points:?}",
        pile.value
    );
    let closest = points
        .iter()
        .map(|p| (p.1 - pile.value).abs())
        .fold(f64::INFINITY, f64::min);
    assert!(
        ((angle - pile.value).abs() - closest).abs() < 1e-9,
        "{angle}: {points:?}"
    );
    if (angle - pile.value).abs() <= 1.0 + 1e-9 {
        assert!(stage.converged, "{}", stage.note);
    }
    if !stage.converged {
        assert!(
            cal.warnings
                .iter()
                .any(|w| w.starts_with("repose: not within")),
            "a miss without a verdict: {:?}",
            cal.warnings
        );
    }
    assert_eq!(cal.all_converged(), stage.converged);
    // Sliding = rolling, as the paper calibrates.
    assert_eq!(
        cal.spec.particle.friction,
        cal.spec.particle.rolling_friction
    );
    let _ = std::fs::remove_dir_all(&dir);
}
