//! A stop request mid-calibration (what Ctrl-C sends): the calibration ends with
//! `Error::Interrupted`, keeps what finished, and claims no verdict for the stage it cut short.
//! Its own test binary: the request is process-wide.
use std::path::Path;

use demcal::calibrate::{calibrate_with, AnalyticEvaluator, CalibrateOptions, Evaluator};
use demcal::procedures::{Measurement, RunOptions, TestKind};
use demcal::{Error, MaterialSpec, Result};

/// The stand-in, with a stop requested while the slide stage's second seed runs.
struct StopsInSlide(AnalyticEvaluator);

impl Evaluator for StopsInSlide {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        if kind == TestKind::Slide && opts.seed == 2 {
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
    // The stand-in piles the shipped friction (0.5) at 30 deg: the repose stage (first in
    // dependency order) is met at once; the slide stage follows.
    spec.targets.angle_of_repose = Some(30.0);
    let dir = std::env::temp_dir().join(format!("demcal-interrupt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = CalibrateOptions {
        out_dir: dir.clone(),
        quiet: true,
        ..Default::default()
    };
    // A slide point near the target asks for three seeds; the stop comes with the second, and
    // the seeds that finished may already read the target, which the stage must not take for
    // a verdict.
    let stand_in = StopsInSlide(AnalyticEvaluator::independent());
    let stopped = calibrate_with(&spec, &options, &stand_in).expect_err("stopped");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        matches!(stopped.error, Error::Interrupted),
        "{}",
        stopped.error
    );
    let cal = &stopped.calibration;
    let converged = cal.converged();
    assert!(converged["repose"], "{converged:?}");
    assert!(!converged["slide:steel"], "{converged:?}");
    // The volume stage, after the slide in dependency order, never ran: not met.
    assert!(!converged["volume"], "{converged:?}");
    let slide = cal
        .stages
        .iter()
        .rev()
        .find(|s| s.stage == "slide:steel")
        .expect("the slide stage is reported");
    assert!(!slide.steps.is_empty(), "{slide:?}");
}
