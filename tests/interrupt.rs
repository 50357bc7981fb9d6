//! A stop request mid-calibration (what Ctrl-C sends): the calibration ends with
//! `Error::Interrupted`, keeps what finished, and claims no verdict for the stage it cut short.
//! Its own test binary: the request is process-wide.
use std::path::Path;

use demcal::calibrate::{calibrate_with, AnalyticEvaluator, CalibrateOptions, Evaluator};
use demcal::procedures::{Measurement, RunOptions, TestKind};
use demcal::{Error, MaterialSpec, Result};

/// The stand-in, with a stop requested while the repose stage's second seed runs.
struct StopsInRepose(AnalyticEvaluator);

impl Evaluator for StopsInRepose {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        if kind == TestKind::Repose && opts.seed == 2 {
            demcal::interrupt::request();
        }
        self.0.evaluate(kind, spec, opts)
    }
}

#[test]
fn a_stop_mid_stage_keeps_what_finished_and_claims_no_verdict_for_that_stage() {
    let mut spec = MaterialSpec::from_path(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials/dry_sand.toml"),
        &[],
    )
    .expect("fixture loads");
    // The stand-in piles the shipped friction (0.5) at 30 deg: the first point is on target.
    spec.targets.angle_of_repose = Some(30.0);
    let dir = std::env::temp_dir().join(format!("demcal-interrupt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = CalibrateOptions {
        out_dir: dir.clone(),
        quiet: true,
        ..Default::default()
    };
    // The point on target asks for three seeds; the stop comes with the second, and the
    // seeds that finished already read the target, which the stage must not take for a
    // verdict.
    let stand_in = StopsInRepose(AnalyticEvaluator::default());
    let stopped = calibrate_with(&spec, &options, &stand_in).expect_err("stopped");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        matches!(stopped.error, Error::Interrupted),
        "{}",
        stopped.error
    );
    let cal = &stopped.calibration;
    let converged = cal.converged();
    assert!(converged["volume"], "{converged:?}");
    assert!(!converged["repose"], "{converged:?}");
    let repose = cal
        .stages
        .iter()
        .rev()
        .find(|s| s.stage == "repose")
        .expect("the repose stage is reported");
    assert!(!repose.steps.is_empty(), "{repose:?}");
}
