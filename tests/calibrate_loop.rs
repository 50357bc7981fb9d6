//! The calibration loop against an analytic stand-in (no simulation): recovery of known
//! parameters, evaluation budget, resume, torn logs, unreachable targets, outputs.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use demcal::calibrate::{
    calibrate_with, AnalyticEvaluator, CalibrateOptions, Evaluator, RollingCoupling, StageOrder,
    StageReport,
};
use demcal::procedures::{Measurement, RunOptions, TestKind};
use demcal::{Error, MaterialSpec, Result};

/// The analytic stand-in, counting its calls per stage (`volume`, `slide:<surface>`, `repose`).
struct Counting {
    inner: AnalyticEvaluator,
    calls: Mutex<BTreeMap<String, usize>>,
}

impl Counting {
    fn new() -> Self {
        Self {
            inner: AnalyticEvaluator::independent(),
            calls: Mutex::new(BTreeMap::new()),
        }
    }

    fn calls(&self) -> BTreeMap<String, usize> {
        self.calls.lock().expect("lock").clone()
    }

    fn total(&self) -> usize {
        self.calls().values().sum()
    }
}

impl Evaluator for Counting {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        let stage = match kind {
            TestKind::Slide => format!("slide:{}", opts.surface.clone().unwrap_or_default()),
            k => k.name().to_string(),
        };
        *self.calls.lock().expect("lock").entry(stage).or_default() += 1;
        self.inner.evaluate(kind, spec, opts)
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "demcal-calibrate-loop-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn options(dir: &Path) -> CalibrateOptions {
    CalibrateOptions {
        out_dir: dir.to_path_buf(),
        quiet: true,
        ..Default::default()
    }
}

fn fixture(name: &str) -> MaterialSpec {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/materials")
        .join(format!("{name}.toml"));
    MaterialSpec::from_path(&path, &[]).expect("fixture loads")
}

fn fixtures() -> Vec<(String, MaterialSpec)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/materials");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("fixtures dir") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            let name = path
                .file_stem()
                .expect("stem")
                .to_string_lossy()
                .to_string();
            out.push((name, MaterialSpec::from_path(&path, &[]).expect("loads")));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 4, "expected the shipped materials");
    out
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .expect("read jsonl")
        .lines()
        .filter(|l| !l.trim().is_empty())
        .count()
}

/// The analytic stand-in, its answer changed by `tweak` (a failure, a halt, a weak bed, noise).
struct Tweaked<F> {
    inner: AnalyticEvaluator,
    tweak: F,
}

impl<F> Tweaked<F>
where
    F: Fn(TestKind, &MaterialSpec, &RunOptions, Measurement) -> Result<Measurement> + Sync,
{
    fn new(tweak: F) -> Self {
        Self {
            inner: AnalyticEvaluator::independent(),
            tweak,
        }
    }
}

impl<F> Evaluator for Tweaked<F>
where
    F: Fn(TestKind, &MaterialSpec, &RunOptions, Measurement) -> Result<Measurement> + Sync,
{
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        let m = self.inner.evaluate(kind, spec, opts)?;
        (self.tweak)(kind, spec, opts, m)
    }
}

#[test]
fn recovers_parameters_that_produced_the_targets() {
    let stand_in = AnalyticEvaluator {
        noise_deg: 0.0,
        noise_rel: 0.0,
        ..AnalyticEvaluator::independent()
    };
    let mut truth = fixture("wheat");
    truth.particle.density = 1450.0;
    truth.particle.friction = 0.55;
    truth.particle.rolling_friction = 0.55;
    for (mu, s) in [0.42, 0.61].into_iter().zip(truth.surfaces.values_mut()) {
        s.friction = mu;
        s.rolling_friction = mu;
    }
    let mut spec = fixture("wheat");
    spec.targets.bulk_density = Some(stand_in.exact(TestKind::Volume, &truth, None));
    spec.targets.angle_of_repose = Some(stand_in.exact(TestKind::Repose, &truth, None));
    for name in truth.surfaces.keys() {
        spec.targets.slide_angle.insert(
            name.clone(),
            stand_in.exact(TestKind::Slide, &truth, Some(name)),
        );
    }
    let dir = temp_dir("recover");
    let cal = calibrate_with(&spec, &options(&dir), &Counting::new()).expect("calibrates");
    let s = &cal.spec;
    assert!(
        (s.particle.density / 1450.0 - 1.0).abs() < 0.01,
        "{}",
        s.particle.density
    );
    for (name, surf) in &s.surfaces {
        let want = truth.surfaces[name].friction;
        // 0.5 deg of atan(mu) near mu = 0.5 is about 0.011 in mu.
        assert!(
            (surf.friction - want).abs() < 0.015,
            "{name}: {} vs {want}",
            surf.friction
        );
        assert_eq!(surf.friction, surf.rolling_friction, "sliding = rolling");
        let got = cal.achieved.slide_angle[name];
        assert!((got - spec.targets.slide_angle[name]).abs() <= 0.5);
    }
    // 1 deg of repose is 1/30 in mu.
    assert!((s.particle.friction - 0.55).abs() < 1.0 / 30.0 + 1e-9);
    assert_eq!(s.particle.friction, s.particle.rolling_friction);
    assert!(cal.warnings.is_empty(), "{:?}", cal.warnings);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shipped_materials_need_at_most_four_points_per_slide_and_two_preset_points_per_heap() {
    for (name, spec) in fixtures() {
        let dir = temp_dir(&format!("budget-{name}"));
        let ev = Counting::new();
        let cal = calibrate_with(&spec, &options(&dir), &ev).expect("calibrates");
        let calls = ev.calls();
        for (stage, n) in &calls {
            // Measurement points: extra seeds at a point count once.
            let points = cal.iterations[stage];
            if stage.starts_with("slide") {
                assert!(points <= 4, "{name} {stage}: {points} points ({calls:?})");
            }
            if stage == "repose" {
                // Small heaps steer, at most two preset points confirm.
                let preset = cal
                    .stages
                    .iter()
                    .filter(|s| s.stage == "repose")
                    .flat_map(|s| &s.steps)
                    .filter(|p| p.size == 1.0)
                    .count();
                assert!(
                    points <= 6 && preset <= 2,
                    "{name}: {points} points, {preset} preset"
                );
            }
            // Every simulation belongs to a point: its seeds, or a stage-loop re-check.
            let seeds: usize = cal
                .stages
                .iter()
                .filter(|s| &s.stage == stage)
                .flat_map(|s| &s.steps)
                .map(|p| p.seeds.len())
                .sum();
            assert!(
                points <= *n && *n <= seeds,
                "{name} {stage}: {n} simulations, {points} points, {seeds} seeds in all"
            );
        }
        assert_eq!(cal.evaluations, ev.total());
        let bulk = cal.achieved.bulk_density.expect("bulk density");
        let target = spec.targets.bulk_density.expect("target");
        assert!(
            (bulk / target - 1.0).abs() <= 0.01,
            "{name}: {bulk} vs {target}"
        );
        for (surface, target) in &spec.targets.slide_angle {
            let got = cal.achieved.slide_angle[surface];
            assert!(
                (got - target).abs() <= 0.5,
                "{name} {surface}: {got} vs {target}"
            );
        }
        let repose = cal.achieved.angle_of_repose.expect("repose");
        let target = spec.targets.angle_of_repose.expect("target");
        assert!(
            (repose - target).abs() <= 1.0,
            "{name}: {repose} vs {target}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn rerun_with_same_out_dir_resumes_without_new_simulations() {
    let spec = fixture("plastic_pellets");
    let dir = temp_dir("resume");
    let first_ev = Counting::new();
    let first = calibrate_with(&spec, &options(&dir), &first_ev).expect("first run");
    assert!(first.evaluations > 0);
    let log = dir.join("evaluations.jsonl");
    assert_eq!(lines(&log), first.evaluations);

    let second_ev = Counting::new();
    let second = calibrate_with(&spec, &options(&dir), &second_ev).expect("second run");
    assert_eq!(second_ev.total(), 0, "{:?}", second_ev.calls());
    assert_eq!(second.evaluations, 0);
    assert_eq!(second.resumed, first.evaluations + first.resumed);
    assert_eq!(second.spec, first.spec);
    assert_eq!(second.achieved, first.achieved);
    assert_eq!(lines(&log), first.evaluations, "nothing appended");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_builds_physics_version_is_the_newest_of_its_tests() {
    let tests = [
        TestKind::Volume,
        TestKind::Slide,
        TestKind::Repose,
        TestKind::Drum,
        TestKind::Shear,
    ];
    let newest = tests.map(TestKind::physics_version).into_iter().max();
    assert_eq!(newest, Some(demcal::procedures::PHYSICS_VERSION));
}

#[test]
fn records_of_another_physics_version_are_not_resumed() {
    let spec = fixture("plastic_pellets");
    let dir = temp_dir("physics");
    let first = calibrate_with(&spec, &options(&dir), &Counting::new()).expect("first run");
    let log = dir.join("evaluations.jsonl");
    let text = std::fs::read_to_string(&log).expect("read");
    // Each record carries its own test's version.
    let versions: std::collections::BTreeSet<String> =
        [TestKind::Volume, TestKind::Slide, TestKind::Repose]
            .into_iter()
            .map(|t| format!("\"physics\":{}", t.physics_version()))
            .collect();
    let count: usize = versions
        .iter()
        .map(|v| text.matches(v.as_str()).count())
        .sum();
    assert_eq!(count, first.evaluations, "{text}");
    // The same log as an older build would have written it: every simulation runs again.
    let older = versions
        .iter()
        .fold(text.clone(), |t, v| t.replace(v.as_str(), "\"physics\":0"));
    std::fs::write(&log, older).expect("write");
    let ev = Counting::new();
    let again = calibrate_with(&spec, &options(&dir), &ev).expect("second run");
    // (A run resumes from its own records too: a re-check at the final point of a stage.)
    assert_eq!(again.resumed, first.resumed);
    assert_eq!(ev.total(), first.evaluations, "{:?}", ev.calls());
    // A record written before the version was kept is version 1, which no test has now.
    let unversioned = versions
        .iter()
        .fold(text.clone(), |t, v| t.replace(&format!("{v},"), ""));
    std::fs::write(&log, unversioned).expect("write");
    let third = calibrate_with(&spec, &options(&dir), &Counting::new()).expect("third run");
    assert_eq!(third.resumed, first.resumed, "{} resumed", third.resumed);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn torn_last_line_is_ignored_and_only_the_lost_simulation_reruns() {
    let spec = fixture("glass_beads");
    let dir = temp_dir("torn");
    let first = calibrate_with(&spec, &options(&dir), &Counting::new()).expect("first run");
    let log = dir.join("evaluations.jsonl");
    let text = std::fs::read_to_string(&log).expect("read");

    // A kill -9 while appending a record past the last complete one: ignored, nothing reruns.
    std::fs::write(&log, format!("{text}{{\"test\":\"slide\",\"stage\":\"sl")).expect("write");
    let ev = Counting::new();
    let again = calibrate_with(&spec, &options(&dir), &ev).expect("torn tail is not an error");
    assert_eq!(ev.total(), 0);
    assert_eq!(again.spec, first.spec);
    assert!(
        again.warnings.iter().any(|w| w.contains("damaged")),
        "{:?}",
        again.warnings
    );

    // A kill -9 while writing the last record itself: that one simulation runs again.
    let text = std::fs::read_to_string(&log).expect("read");
    let complete: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with('{') && l.ends_with('}'))
        .collect();
    let last = complete.last().expect("records");
    let mut torn = complete[..complete.len() - 1].join("\n");
    torn.push('\n');
    torn.push_str(&last[..last.len() / 2]);
    std::fs::write(&log, torn).expect("write");
    let ev = Counting::new();
    let third = calibrate_with(&spec, &options(&dir), &ev).expect("resumes");
    assert_eq!(ev.total(), 1, "{:?}", ev.calls());
    assert_eq!(third.evaluations, 1);
    assert_eq!(third.spec, first.spec);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unreachable_target_is_a_verdict_with_its_range_and_the_next_stages_still_run() {
    let mut spec = fixture("glass_beads");
    // atan(1.5) = 56.3 deg: 60 deg is out of reach.
    spec.targets.slide_angle.insert("steel".into(), 60.0);
    let dir = temp_dir("unreachable");
    let ev = Counting::new();
    let cal = calibrate_with(&spec, &options(&dir), &ev).expect("a miss is not an error");
    let converged = cal.converged();
    assert!(!converged["slide:steel"], "{converged:?}");
    assert!(!cal.all_converged());
    let slide = cal
        .stages
        .iter()
        .find(|s| s.stage == "slide:steel")
        .expect("slide stage");
    let note = &slide.note;
    assert!(note.contains("not reachable"), "{note}");
    assert!(note.contains("[0.02, 1.50]"), "{note}");
    assert!(
        note.contains("at 1.500"),
        "the upper bound was tried: {note}"
    );
    assert!(slide.steps.iter().all(|s| s.value < 60.0));
    // The closest is kept: the upper bound.
    assert_eq!(cal.spec.surfaces["steel"].friction, 1.5);
    assert!(ev.calls()["slide:steel"] <= 4, "{:?}", ev.calls());
    assert!(ev.calls().contains_key("repose"), "later stages still run");
    assert!(converged["repose"], "{converged:?}");
    let log = dir.join("evaluations.jsonl");
    assert_eq!(lines(&log), ev.total(), "every simulation is on disk");
    // The outputs carry the verdict, the calibrated file too.
    demcal::report::write_outputs(&dir, &cal, None).expect("outputs");
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
    assert!(report.contains("## Verdict"), "{report}");
    assert!(report.contains("MISSED") && report.contains("not reachable"));
    let toml = std::fs::read_to_string(dir.join("calibrated.toml")).expect("toml");
    assert!(toml.contains("#   slide:steel: MISSED"), "{toml}");
    assert!(toml.contains("#   repose: met"), "{toml}");
    assert!(dir.join("report.html").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stopped_calibration_returns_what_it_did_and_writes_a_partial_report() {
    // Every volume simulation (the last stage in dependency order) fails.
    let failing_volume = Tweaked::new(|kind, _: &MaterialSpec, _: &RunOptions, m| match kind {
        TestKind::Volume => Err(Error::Setup("volume: the simulation blew up".into())),
        _ => Ok(m),
    });
    let spec = fixture("glass_beads");
    let dir = temp_dir("stopped");
    let stopped =
        calibrate_with(&spec, &options(&dir), &failing_volume).expect_err("volume cannot run");
    assert!(stopped.to_string().contains("blew up"), "{stopped}");
    let cal = &stopped.calibration;
    assert!(cal.achieved.angle_of_repose.is_some());
    assert!(cal.achieved.slide_angle.contains_key("steel"));
    assert!(cal.achieved.bulk_density.is_none());
    assert!(cal.converged()["slide:steel"] && !cal.converged()["volume"]);
    demcal::report::write_outputs(&dir, cal, Some(&stopped.to_string())).expect("outputs");
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report");
    assert!(report.contains("PARTIAL"), "{report}");
    let toml = std::fs::read_to_string(dir.join("calibrated.toml")).expect("toml");
    assert!(toml.contains("PARTIAL"), "{toml}");
    let loaded = MaterialSpec::from_path(&dir.join("calibrated.toml"), &[]).expect("loads");
    assert_eq!(loaded, cal.spec);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_halted_simulation_is_retried_and_the_calibration_goes_on() {
    // The guard halts every repose run at the preset's step; half the step runs.
    let halts_at_full_step = Tweaked::new(|kind, _: &MaterialSpec, opts: &RunOptions, m| {
        if kind == TestKind::Repose && opts.tuning.dt == 1.0 {
            return Err(Error::Unstable {
                time: 2.49,
                step: 2402,
                what: "overlap of 0.506 mm (51 % of the smallest radius)".into(),
                advice: "reduce the time step or stiffen the contacts".into(),
            });
        }
        Ok(m)
    });
    let spec = fixture("dry_sand");
    let dir = temp_dir("halted");
    let cal = calibrate_with(&spec, &options(&dir), &halts_at_full_step)
        .expect("retries save the calibration");
    assert!(cal.converged()["repose"], "{:?}", cal.converged());
    let said = cal.warnings.join("\n");
    assert!(
        said.contains("halted (as set)") && said.contains("overlap of 0.506 mm"),
        "{said}"
    );
    assert!(said.contains("retried with half the step"), "{said}");
    // The log keeps the halt with the measurement: a resumed run neither re-runs nor forgets it.
    let log = std::fs::read_to_string(dir.join("evaluations.jsonl")).expect("log");
    let repose: Vec<&str> = log.lines().filter(|l| l.contains("\"repose\"")).collect();
    assert!(!repose.is_empty(), "{log}");
    assert!(
        repose.iter().all(|l| l.contains("halted (as set)")),
        "{log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn only_listed_surfaces_and_present_targets_are_evaluated() {
    let mut spec = fixture("plastic_pellets");
    assert!(spec.surfaces.contains_key("pvc"));
    spec.targets.slide_angle.remove("pvc");
    spec.targets.angle_of_repose = None;
    let dir = temp_dir("only-listed");
    let ev = Counting::new();
    let cal = calibrate_with(&spec, &options(&dir), &ev).expect("calibrates");
    let calls = ev.calls();
    assert!(
        calls.get("slide:steel").copied().unwrap_or(0) >= 1,
        "{calls:?}"
    );
    assert!(!calls.contains_key("slide:pvc"), "{calls:?}");
    assert!(!calls.contains_key("repose"), "{calls:?}");
    assert!(cal.achieved.angle_of_repose.is_none());
    assert_eq!(
        cal.spec.surfaces["pvc"], spec.surfaces["pvc"],
        "pvc untouched"
    );
    assert_eq!(cal.spec.particle.friction, spec.particle.friction);

    let mut none = fixture("plastic_pellets");
    none.targets = Default::default();
    let dir2 = temp_dir("no-targets");
    let ev = Counting::new();
    let cal = calibrate_with(&none, &options(&dir2), &ev).expect("nothing to do");
    assert_eq!(ev.total(), 0);
    assert_eq!(cal.spec, none);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}

#[test]
fn outputs_exist_and_calibrated_toml_loads_with_the_calibrated_values() {
    let spec = fixture("dry_sand");
    let dir = temp_dir("outputs");
    let cal = calibrate_with(&spec, &options(&dir), &Counting::new()).expect("calibrates");
    demcal::report::write_outputs(&dir, &cal, None).expect("outputs");
    for f in [
        "calibrated.toml",
        "evaluations.jsonl",
        "report.md",
        "report.html",
        "convergence.png",
        "convergence.svg",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let loaded = MaterialSpec::from_path(&dir.join("calibrated.toml"), &[]).expect("loads");
    assert_eq!(loaded, cal.spec);
    assert_ne!(loaded.particle.density, spec.particle.density);
    assert_ne!(
        loaded.surfaces["steel"].friction,
        spec.surfaces["steel"].friction
    );
    let md = std::fs::read_to_string(dir.join("report.md")).expect("md");
    assert!(md.contains(&spec.name));
    assert!(md.contains("slide:steel") && md.contains("repose") && md.contains("volume"));
    let html = std::fs::read_to_string(dir.join("report.html")).expect("html");
    assert!(
        html.contains("data:image/png;base64,iVBORw0KGgo"),
        "PNG embedded"
    );
    assert!(!html.contains("src=\"convergence.png\""), "self-contained");
    // Every log line is a JSON record with the contract's fields.
    let log = std::fs::read_to_string(dir.join("evaluations.jsonl")).expect("log");
    for line in log.lines() {
        let v: serde_json::Value = serde_json::from_str(line).expect("json");
        for key in [
            "test",
            "stage",
            "parameters",
            "seed",
            "fidelity",
            "measurement",
            "scatter",
            "wall_s",
            "sim_s",
            "particles",
            "timestamp",
        ] {
            assert!(v.get(key).is_some(), "{key} missing in {line}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn several_seeds_per_step_run_in_parallel_and_report_their_scatter() {
    let spec = fixture("glass_beads");
    let dir = temp_dir("seeds");
    let ev = Counting::new();
    let opts = CalibrateOptions {
        seeds_per_step: 3,
        rolling_coupling: RollingCoupling::Ratio(0.5),
        ..options(&dir)
    };
    let cal = calibrate_with(&spec, &opts, &ev).expect("calibrates");
    for st in &cal.stages {
        // The volume stage takes the fills its test's known scatter needs: six.
        let n = if st.stage == "volume" { 6 } else { 3 };
        for step in &st.steps {
            assert_eq!(step.seeds, (1..=n).collect::<Vec<u64>>(), "{}", st.stage);
            let mean = step.values.iter().sum::<f64>() / n as f64;
            let var = step.values.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
            let sd = (var / (n - 1) as f64).sqrt();
            assert!((step.value - mean).abs() < 1e-12);
            assert!((step.scatter - sd).abs() < 1e-12 && sd > 0.0);
        }
    }
    assert_eq!((cal.evaluations - 6) % 3, 0);
    let p = &cal.spec.particle;
    assert!((p.rolling_friction - 0.5 * p.friction).abs() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn extension_targets_run_only_when_asked_and_calibrate_friction_without_a_repose_target() {
    // The stand-in's drum angle is 20 + 30 mu: a dynamic angle of 35 deg means mu = 0.5.
    let mut spec = fixture("glass_beads");
    spec.targets.angle_of_repose = None;
    spec.targets.dynamic_angle = Some(35.0);
    let dir = temp_dir("drum-target");
    let eval = Counting::new();
    let cal = calibrate_with(&spec, &options(&dir), &eval).expect("calibrates");
    let calls = eval.calls();
    assert!(
        !calls.contains_key("repose") && !calls.contains_key("shear"),
        "{calls:?}"
    );
    let drum = cal
        .stages
        .iter()
        .find(|s| s.stage == "drum")
        .expect("a drum stage");
    assert!(drum.converged, "{drum:?}");
    assert!(
        (cal.spec.particle.friction - 0.5).abs() < 0.05,
        "mu {}",
        cal.spec.particle.friction
    );
    assert!((cal.achieved.dynamic_angle.expect("achieved") - 35.0).abs() <= 1.0);

    // With a repose target too, the repose stage sets the friction and the shear cell only
    // checks it: one evaluation, and a warning when the check misses.
    let mut spec = fixture("glass_beads");
    spec.targets.internal_friction_angle = Some(60.0);
    let dir = temp_dir("shear-check");
    let eval = Counting::new();
    let cal = calibrate_with(&spec, &options(&dir), &eval).expect("calibrates");
    assert_eq!(eval.calls().get("shear"), Some(&1), "{:?}", eval.calls());
    let shear = cal
        .stages
        .iter()
        .find(|s| s.stage == "shear")
        .expect("a shear stage");
    assert!(!shear.converged);
    assert!(
        cal.warnings.iter().any(|w| w.starts_with("shear:")),
        "{:?}",
        cal.warnings
    );
}

/// A number in [-1, 1] from a seed and a parameter (splitmix64): noise that differs at every
/// parameter and seed, unlike the stand-in's own (an offset per seed).
fn noise(seed: u64, x: f64) -> f64 {
    let mut z = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ x.to_bits();
    z = (z ^ (z >> 33)).wrapping_mul(0xff51_afd7_ed55_8ccd);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

#[test]
fn a_noisy_response_converges_with_extra_seeds_and_a_local_fit() {
    let mut spec = fixture("glass_beads");
    spec.targets.bulk_density = None;
    spec.targets.angle_of_repose = None;
    let target = 20.0;
    spec.targets.slide_angle.insert("steel".into(), target);
    let tolerance = 0.5;
    // The stand-in's curves with uniform noise up to `amplitude` deg: a noisy monotone response.
    let amplitude = 2.0 * tolerance;
    let mut noisy = Tweaked::new(
        |kind, spec: &MaterialSpec, opts: &RunOptions, mut m: Measurement| {
            if kind != TestKind::Volume {
                let x = match kind {
                    TestKind::Slide => spec.surfaces.values().map(|s| s.friction).sum::<f64>(),
                    _ => spec.particle.friction,
                };
                m.value += amplitude * noise(opts.seed, x);
                m.scatter = 0.0; // one run's own spread says nothing about the seed noise
            }
            Ok(m)
        },
    );
    noisy.inner = AnalyticEvaluator {
        noise_deg: 0.0,
        noise_rel: 0.0,
        ..AnalyticEvaluator::independent()
    };
    let dir = temp_dir("noisy");
    let cal = calibrate_with(&spec, &options(&dir), &noisy).expect("calibrates");
    let stage = cal
        .stages
        .iter()
        .find(|s| s.stage == "slide:steel" && !s.recheck)
        .expect("stage");
    assert!(stage.converged, "{}: {:?}", stage.note, stage.steps);
    // The truth at the chosen friction: atan(mu) within the tolerance of the target.
    let truth = stage.result.atan().to_degrees();
    assert!(
        (truth - target).abs() <= tolerance,
        "chose mu {} = {truth:.2} deg",
        stage.result
    );
    // Points near the target got extra seeds; the budget counts points.
    assert!(stage.steps.len() <= 6, "{} points", stage.steps.len());
    assert!(
        stage.steps.iter().any(|p| p.seeds.len() > 1),
        "{:?}",
        stage.steps
    );
    // Uniform noise of +-1 deg has an SD of 0.58 deg: a standard error of a third of the
    // tolerance takes about 12 seeds, which the scatter asks for (in one batch), within the cap.
    let most = stage.steps.iter().map(|p| p.seeds.len()).max().unwrap_or(0);
    assert!(
        (10..=demcal::calibrate::problem::MAX_SEEDS).contains(&most),
        "{most} seeds at the busiest point"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stand-in whose chute bed fails inside the bulk at `inside(spec)` deg, and says so as the
/// slide test does: no surface friction lifts the slide angle above that.
fn weak_bed(
    inside: impl Fn(&MaterialSpec, u64) -> f64 + Sync,
) -> Tweaked<impl Fn(TestKind, &MaterialSpec, &RunOptions, Measurement) -> Result<Measurement> + Sync>
{
    Tweaked::new(
        move |kind, spec: &MaterialSpec, opts: &RunOptions, mut m: Measurement| {
            let angle = inside(spec, opts.seed);
            if kind == TestKind::Slide && m.value > angle {
                m.value = angle;
                m.extra
                    .insert("failure_mode".into(), serde_json::json!("internal"));
            }
            Ok(m)
        },
    )
}

/// The slide stage of dry sand with only a slide target, 20 +- 0.5 deg on steel, on a bed that
/// fails inside at `inside(seed)` deg; it must end with the internal-failure verdict.
fn slide_stage_on_weak_bed(tag: &str, inside: impl Fn(u64) -> f64 + Sync) -> StageReport {
    let mut spec = fixture("dry_sand");
    spec.targets.bulk_density = None;
    spec.targets.angle_of_repose = None;
    spec.targets.slide_angle.insert("steel".into(), 20.0);
    let dir = temp_dir(tag);
    let bed = weak_bed(|_, seed| inside(seed));
    let cal = calibrate_with(&spec, &options(&dir), &bed).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    let stage = cal.stages[0].clone();
    assert!(
        stage.note.contains("fails inside the bulk"),
        "{}",
        stage.note
    );
    stage
}

#[test]
fn in_dependency_order_the_repose_stage_strengthens_the_bulk_before_the_slide_runs() {
    // The bed fails inside the bulk at 5 + 30 x particle friction deg: at the spec's 0.3 it
    // cannot reach 20 deg on any surface. The repose stage, first, sets particle friction 0.6
    // (fails at 23 deg), so the slide stage meets its target in the one round.
    let weak_bed = weak_bed(|spec, _| 5.0 + 30.0 * spec.particle.friction);
    let mut spec = fixture("dry_sand");
    spec.particle.friction = 0.3;
    spec.targets.slide_angle.insert("steel".into(), 20.0);
    spec.targets.angle_of_repose = Some(33.0);
    let dir = temp_dir("dependency-weak-bed");
    let cal = calibrate_with(&spec, &options(&dir), &weak_bed).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        cal.all_converged(),
        "{:?} {:?}",
        cal.converged(),
        cal.warnings
    );
    assert_eq!(cal.rounds, 1);
    let slides: Vec<_> = cal
        .stages
        .iter()
        .filter(|s| s.stage == "slide:steel")
        .collect();
    assert_eq!(slides.len(), 1);
}

#[test]
fn in_paper_order_a_slide_target_above_the_internal_failure_angle_is_met_through_the_stage_loop() {
    // The same weak bed in the paper's order: the slide runs first, on the weak bulk, and no
    // surface friction lifts the slide angle until the repose stage strengthens the bulk.
    let weak_bed = weak_bed(|spec, _| 5.0 + 30.0 * spec.particle.friction);
    let mut spec = fixture("dry_sand");
    spec.particle.friction = 0.3; // fails at 14 deg
    spec.targets.slide_angle.insert("steel".into(), 20.0);
    spec.targets.angle_of_repose = Some(33.0); // particle friction 0.6: fails at 23 deg
    let dir = temp_dir("stage-loop");
    let options = CalibrateOptions {
        order: StageOrder::Paper,
        ..options(&dir)
    };
    let cal = calibrate_with(&spec, &options, &weak_bed).expect("calibrates");
    let first = cal
        .stages
        .iter()
        .find(|s| s.stage == "slide:steel")
        .expect("first slide stage");
    assert!(!first.converged && first.round == 1, "{}", first.note);
    // Two points failing inside below the target, the second no higher at more surface
    // friction (on three seeds: one bed scatters as much as the step's expected gain), decide:
    // no search along the flat response.
    assert!(
        first.note.contains("fails inside the bulk"),
        "{}",
        first.note
    );
    assert_eq!(first.steps.len(), 2, "{:?}", first.steps);
    assert!(first.steps[1].parameter > first.steps[0].parameter);
    assert_eq!(first.steps[0].seeds.len(), options.seeds_per_step);
    assert_eq!(first.steps[1].seeds.len(), 3);
    assert!(first.steps.iter().all(|s| s.fails_inside()));
    assert!(
        cal.all_converged(),
        "{:?}\n{:?}",
        cal.converged(),
        cal.warnings
    );
    let mu = cal.spec.surfaces["steel"].friction;
    assert!((mu.atan().to_degrees() - 20.0).abs() <= 0.6, "mu {mu}");
    assert!(cal
        .stages
        .iter()
        .any(|s| s.stage == "slide:steel" && s.round == 2 && !s.recheck));
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("stage loop, round 2") && w.contains("slide:steel")),
        "{:?}",
        cal.warnings
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_noisy_packing_fraction_is_pooled_over_the_runs_before_the_density_is_scaled() {
    // Each run's bulk density is off by up to 2 % (twice the tolerance), as the quick volume
    // box's packing scatters; one run judged alone could land anywhere in that band.
    let stand_in = AnalyticEvaluator {
        noise_rel: 0.02,
        ..AnalyticEvaluator::independent()
    };
    let mut spec = fixture("dry_sand");
    spec.targets.slide_angle.clear();
    spec.targets.angle_of_repose = None;
    let target = 1550.0;
    spec.targets.bulk_density = Some(target);
    let dir = temp_dir("pooled-volume");
    let cal = calibrate_with(&spec, &options(&dir), &stand_in).expect("calibrates");
    let stage = &cal.stages[0];
    assert!(stage.converged, "{}", stage.note);
    // One point: the paper's one-shot scaling, no confirmation runs.
    assert_eq!(stage.steps.len(), 1, "{:?}", stage.steps);
    assert!((stage.achieved - target).abs() < 1e-9 * target);
    // The first point took seeds beyond the three that estimate the error, until the pooled
    // error was a third of the tolerance (1 % of the target).
    assert!(stage.steps[0].seeds.len() > 3, "{:?}", stage.steps[0].seeds);
    assert!(stage.scatter <= target * 0.01 / 3.0, "{}", stage.scatter);
    // The calibrated density packs to the target with the true (noise-free) packing fraction.
    let truth = stand_in.packing * cal.spec.particle.density;
    assert!((truth / target - 1.0).abs() <= 0.005, "{truth}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn three_fills_that_happen_to_agree_do_not_end_the_volume_stage() {
    // The first three fills read the same bulk density; the later ones scatter 0.8 %, as quick
    // fills do. Judged by their own scatter, three would have ended the stage with an error
    // of 0; the test's known scatter asks for six (0.8 % / sqrt(6) under a third of 1 %).
    let lucky = Tweaked::new(
        |kind, _: &MaterialSpec, opts: &RunOptions, mut m: Measurement| {
            if kind == TestKind::Volume && opts.seed > 3 {
                let sign = if opts.seed.is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                };
                m.value *= 1.0 + sign * demcal::procedures::volume::FILL_SCATTER;
            }
            Ok(m)
        },
    );
    let dir = temp_dir("lucky-fills");
    let cal = calibrate_with(&volume_only(), &options(&dir), &lucky).expect("calibrates");
    let step = &cal.stages[0].steps[0];
    assert_eq!(step.seeds.len(), 6, "{:?}", step.seeds);
    assert!(cal.stages[0].scatter > 0.0, "{}", cal.stages[0].note);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Shipped dry sand with only its bulk-density target.
fn volume_only() -> MaterialSpec {
    let mut spec = fixture("dry_sand");
    spec.targets.slide_angle.clear();
    spec.targets.angle_of_repose = None;
    spec
}

/// A stand-in whose box fills with `seed` pinch a grain whatever the retry (the last retry runs
/// the seed + 1_000_003), as the quick volume box's scraper did with dry sand.
fn box_fill_halts(
    seed: u64,
) -> Tweaked<impl Fn(TestKind, &MaterialSpec, &RunOptions, Measurement) -> Result<Measurement> + Sync>
{
    Tweaked::new(move |kind, _: &MaterialSpec, opts: &RunOptions, m| {
        if kind == TestKind::Volume && (opts.seed == seed || opts.seed == seed + 1_000_003) {
            return Err(Error::Unstable {
                time: 2.45,
                step: 2365,
                what: "overlap of 0.501 mm (50 % of the smallest radius)".into(),
                advice: "reduce the time step or raise the contact frequency".into(),
            });
        }
        Ok(m)
    })
}

#[test]
fn a_seed_whose_every_retry_halts_is_dropped_when_the_others_measure() {
    // Seed 2 of the volume stage's fills pinches a grain whatever the retry: its point still
    // measures with the other seeds, and the calibration says which seed it dropped.
    let dir = temp_dir("dropped-seed");
    let cal =
        calibrate_with(&volume_only(), &options(&dir), &box_fill_halts(2)).expect("calibrates");
    assert!(cal.converged()["volume"], "{:?}", cal.converged());
    let first = &cal.stages[0].steps[0];
    assert!(
        !first.seeds.contains(&2) && first.seeds.len() >= 3,
        "{:?}",
        first.seeds
    );
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("seed 2") && w.contains("dropped")),
        "{:?}",
        cal.warnings
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_resumed_calibration_drops_a_halted_seed_again_without_simulating_it() {
    // Every retry of seed 2 halts; the halt is logged, so the same command run again simulates
    // nothing (before, it re-ran all three attempts of seed 2 on every resume) and drops it again.
    let dir = temp_dir("halted-resume");
    let first =
        calibrate_with(&volume_only(), &options(&dir), &box_fill_halts(2)).expect("calibrates");
    assert!(dir.join("halted.jsonl").exists());
    let attempts = std::sync::atomic::AtomicUsize::new(0);
    let counting = Tweaked::new(|kind, spec: &MaterialSpec, opts: &RunOptions, m| {
        attempts.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        (box_fill_halts(2).tweak)(kind, spec, opts, m)
    });
    let again = calibrate_with(&volume_only(), &options(&dir), &counting).expect("calibrates");
    assert_eq!(attempts.into_inner(), 0);
    assert_eq!(again.evaluations, 0);
    assert_eq!(again.spec.particle.density, first.spec.particle.density);
    assert_eq!(
        again.stages[0].steps[0].seeds,
        first.stages[0].steps[0].seeds
    );
    assert!(
        again
            .warnings
            .iter()
            .any(|w| w.contains("seed 2") && w.contains("dropped")),
        "{:?}",
        again.warnings
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_point_whose_only_seed_halts_on_every_retry_takes_the_next_seed() {
    // Seed 1 of every box fill pinches a grain whatever the retry, and the calibration runs
    // one seed a step: the point takes seed 2 instead of ending the calibration.
    let dir = temp_dir("only-seed-halts");
    let opts = options(&dir);
    assert_eq!(opts.seeds_per_step, 1);
    let cal = calibrate_with(&volume_only(), &opts, &box_fill_halts(1)).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(cal.converged()["volume"], "{:?}", cal.converged());
    let first = &cal.stages[0].steps[0];
    assert!(
        !first.seeds.contains(&1) && first.seeds.contains(&2),
        "{:?}",
        first.seeds
    );
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("seed 1") && w.contains("dropped")),
        "{:?}",
        cal.warnings
    );
}

#[test]
fn near_the_target_an_internal_failure_is_a_verdict_only_after_three_seeds() {
    // The bed fails inside at 19 deg against a 20 +- 0.5 deg slide target: near, so one bed's
    // failure mode does not decide; three seeds at each of two frictions do.
    let stage = slide_stage_on_weak_bed("inside-near", |_| 19.0);
    let last = stage.steps.last().expect("a point");
    assert!(
        last.seeds.len() >= 3 && last.fails_inside(),
        "{:?}",
        stage.steps
    );
}

#[test]
fn a_flat_internal_failure_inside_the_tolerance_is_met_by_its_mean() {
    // The bed fails inside at 19.7 deg (+-1 between seeds) against 20 +- 0.5 whatever the
    // surface friction: within the tolerance, below the target. A point cannot tell a flat
    // response from a slow one, so each takes seeds as any point near the target, and the
    // search widens its step until two points a sliding block's 1.5 deg (3 tolerances) apart
    // read the same; that point decides on three seeds and the stage is met by its mean.
    let stage = slide_stage_on_weak_bed("inside-within", |seed| {
        19.7 + ((seed % 5) as f64 - 2.0) * 0.5
    });
    assert!(stage.converged, "{}: {:?}", stage.note, stage.steps);
    let (first, last) = (&stage.steps[0], stage.steps.last().expect("points"));
    let span = (last.parameter.atan() - first.parameter.atan()).to_degrees();
    assert!(span >= 1.5, "{span} deg: {:?}", stage.steps);
    assert_eq!(last.seeds.len(), 3, "{:?}", stage.steps);
    assert!(stage.steps.len() <= 6, "{:?}", stage.steps);
}

/// The slide stage (20 +- 0.5 deg on steel, starting at friction 0.3) on a bed whose every run
/// is classed as failing inside while its onset is `onset(block)`, `block` the angle of a
/// block sliding on the surface (atan mu, deg). Asserts the stage met its target without the
/// internal-failure verdict; returns the block angle of the calibrated friction.
fn stage_on_creeping_bed(tag: &str, onset: fn(f64) -> f64) -> f64 {
    let creeping = Tweaked::new(
        move |kind, _: &MaterialSpec, _: &RunOptions, mut m: Measurement| {
            if kind == TestKind::Slide {
                m.value = onset(m.value);
                m.extra
                    .insert("failure_mode".into(), serde_json::json!("internal"));
            }
            Ok(m)
        },
    );
    let mut spec = fixture("dry_sand");
    spec.targets.bulk_density = None;
    spec.targets.angle_of_repose = None;
    spec.targets.slide_angle.insert("steel".into(), 20.0);
    if let Some(steel) = spec.surfaces.get_mut("steel") {
        steel.friction = 0.3; // far below the target, failing inside
    }
    let dir = temp_dir(tag);
    let cal = calibrate_with(&spec, &options(&dir), &creeping).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    let stage = &cal.stages[0];
    assert!(stage.converged, "{}: {:?}", stage.note, stage.steps);
    assert!(!stage.note.contains("fails inside"), "{}", stage.note);
    cal.spec.surfaces["steel"].friction.atan().to_degrees()
}

#[test]
fn a_bed_failing_inside_whose_onset_follows_the_surface_is_no_verdict() {
    // The bed's base creeps while its upper layers shear: every run is classed as failing
    // inside, yet the onset follows the surface, 3 deg under a sliding block, as shipped dry
    // sand's did on steel. The stage raises the friction and meets the target.
    let block = stage_on_creeping_bed("inside-follows", |block| block - 3.0);
    assert!((block - 23.0).abs() <= 0.6, "{block} deg");
}

#[test]
fn a_bed_whose_onset_rises_at_half_a_blocks_rate_is_no_verdict() {
    // Dry sand's bed on steel rose about half as fast as a sliding block with the friction:
    // slower than the surface, but not flat. The stage follows it to the target.
    let block = stage_on_creeping_bed("inside-half", |block| 5.0 + 0.45 * block);
    // 5 + 0.45 atan(mu) = 20 at atan(mu) = 33.3 deg.
    assert!((block - 33.3).abs() <= 1.2, "{block} deg");
}

#[test]
fn noise_alone_does_not_start_a_round_of_the_stage_loop() {
    // Uniform noise of twice each tolerance on every run (1 deg on angles, 2 % on the bulk
    // density), on a stand-in whose targets do not move each other: every re-check is truly
    // met, so a round that re-runs a stage is noise taken for drift. A re-check near its target
    // takes seeds as a stage's point does, and the loop ends after its first re-check.
    let stand_in = AnalyticEvaluator {
        noise_deg: 1.0,
        noise_rel: 0.02,
        ..AnalyticEvaluator::independent()
    };
    let spec = fixture("dry_sand");
    let dir = temp_dir("noisy-recheck");
    // The paper's order: its loop re-checks every stage once the repose stage has run.
    let options = CalibrateOptions {
        order: StageOrder::Paper,
        ..options(&dir)
    };
    let cal = calibrate_with(&spec, &options, &stand_in).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        cal.converged().values().all(|&met| met),
        "{:?}",
        cal.converged()
    );
    assert!(
        !cal.warnings.iter().any(|w| w.contains("stage loop, round")),
        "{:?}",
        cal.warnings
    );
    // The stages whose inputs the repose stage changed (volume, slide); the repose stage's own
    // inputs did not change after it ran, so its verdict stands without a simulation.
    let rechecks: Vec<_> = cal.stages.iter().filter(|s| s.recheck).collect();
    assert_eq!(rechecks.len(), 2, "{rechecks:?}");
    assert!(
        rechecks.iter().all(|s| s.steps[0].seeds.len() >= 3),
        "{rechecks:?}"
    );
}

/// The truth of every target at `spec`: whether the noise-free stand-in meets it.
fn meets_every_target(stand_in: &AnalyticEvaluator, spec: &MaterialSpec, o: &CalibrateOptions) {
    let t = &spec.targets;
    if let Some(bulk) = t.bulk_density {
        let got = stand_in.exact(TestKind::Volume, spec, None);
        assert!(
            (got / bulk - 1.0).abs() <= o.density_tolerance + 0.003,
            "bulk {got}"
        );
    }
    for (surface, target) in &t.slide_angle {
        let got = stand_in.exact(TestKind::Slide, spec, Some(surface));
        assert!(
            (got - target).abs() <= o.slide_tolerance_deg + 0.2,
            "{surface}: {got}"
        );
    }
    if let Some(target) = t.angle_of_repose {
        let got = stand_in.exact(TestKind::Repose, spec, None);
        assert!(
            (got - target).abs() <= o.repose_tolerance_deg + 0.2,
            "repose {got}"
        );
    }
}

#[test]
fn tests_that_move_each_other_converge_in_one_round_in_dependency_order_and_need_more_in_the_papers(
) {
    // The dry-run stand-in: particle friction loosens the packing and lifts the slide, as the
    // real tests do (the repose stage lowered shipped materials' friction by 0.3 and moved
    // their packing 2-4 % and their slides by degrees).
    let stand_in = AnalyticEvaluator::default();
    let spec = fixture("dry_sand");
    let run = |order: StageOrder, tag: &str| {
        let dir = temp_dir(tag);
        let o = CalibrateOptions {
            order,
            ..options(&dir)
        };
        let cal = calibrate_with(&spec, &o, &stand_in).expect("calibrates");
        let _ = std::fs::remove_dir_all(&dir);
        assert!(cal.all_converged(), "{order:?}: {:?}", cal.converged());
        meets_every_target(&stand_in, &cal.spec, &o);
        cal
    };
    let dependency = run(StageOrder::Dependency, "order-dependency");
    assert_eq!(dependency.rounds, 1);
    assert!(dependency.stages.iter().all(|s| !s.recheck && s.round == 1));
    let names: Vec<&str> = dependency.stages.iter().map(|s| s.stage.as_str()).collect();
    assert_eq!(names, ["repose", "slide:steel", "volume"]);
    for why in [
        "repose before slide:steel: the slide test depends on particle friction",
        "repose before volume: the volume test depends on particle friction",
        "slide:steel before volume: the volume test depends on surfaces.steel friction",
    ] {
        assert!(
            dependency.order_reasons.iter().any(|r| r.starts_with(why)),
            "{why}: {:?}",
            dependency.order_reasons
        );
    }
    let paper = run(StageOrder::Paper, "order-paper");
    assert!(paper.rounds >= 2, "{} rounds", paper.rounds);
    assert!(paper.evaluations > dependency.evaluations);
}

#[test]
fn the_repose_stage_searches_on_small_heaps_and_reports_the_presets_heap() {
    // Small heaps stand a degree lower than the preset's (4 deg per unit of size, at 0.75 of
    // it), as quick's 6 d heap stands under its 8 d one: the search aims them at the target
    // less the offset the paired preset heaps show, and the reported value is a preset heap's.
    let stand_in = AnalyticEvaluator {
        noise_deg: 0.3,
        ..AnalyticEvaluator::default()
    };
    let mut spec = fixture("dry_sand");
    spec.targets.bulk_density = None;
    spec.targets.slide_angle.clear();
    let dir = temp_dir("multifidelity");
    let o = options(&dir);
    let cal = calibrate_with(&spec, &o, &stand_in).expect("calibrates");
    let _ = std::fs::remove_dir_all(&dir);
    let stage = &cal.stages[0];
    assert!(stage.converged, "{}", stage.note);
    let chosen = stage
        .steps
        .iter()
        .find(|s| s.parameter == stage.result && s.size == 1.0)
        .expect("the chosen point is a preset heap");
    assert_eq!(chosen.value, stage.achieved);
    meets_every_target(&stand_in, &cal.spec, &o);
    let cost = stage.cost();
    assert!(cost.simulations > cost.preset_simulations, "{cost:?}");
    assert!(cost.preset_simulations <= 10, "{cost:?}");
    assert!(stage.note.contains("under the preset's"), "{}", stage.note);
}

#[test]
fn a_spent_cpu_budget_stops_the_calibration_with_the_verdicts_it_could_certify() {
    // Every simulation burns about 20 ms of CPU; a budget of 0.1 s lets about five run.
    let burning = Tweaked::new(|_, _: &MaterialSpec, _: &RunOptions, m| {
        let (_, spent) = demcal::cpu::timed(|| {
            let start = demcal::cpu::thread_cpu_s().unwrap_or(0.0);
            let mut x = 0u64;
            while demcal::cpu::thread_cpu_s().unwrap_or(1.0) - start < 0.02 {
                for _ in 0..10_000 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
            }
            std::hint::black_box(x);
        });
        assert!(spent >= 0.02, "{spent}");
        Ok(m)
    });
    let spec = fixture("dry_sand");
    let dir = temp_dir("budget");
    let o = CalibrateOptions {
        budget_cpu_s: Some(0.1),
        ..options(&dir)
    };
    let stopped = calibrate_with(&spec, &o, &burning).expect_err("the budget runs out");
    assert!(
        matches!(stopped.error, Error::BudgetSpent { .. }),
        "{}",
        stopped.error
    );
    let cal = &stopped.calibration;
    assert!(cal.cpu_s >= 0.1 && cal.cpu_s < 1.0, "{} s", cal.cpu_s);
    // What did not finish is no verdict.
    assert!(!cal.all_converged(), "{:?}", cal.converged());
    demcal::report::write_outputs(&dir, cal, Some(&stopped.to_string())).expect("outputs");
    let toml = std::fs::read_to_string(dir.join("calibrated.toml")).expect("toml");
    assert!(
        toml.contains("PARTIAL") && toml.contains("budget"),
        "{toml}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
