//! The sequence: volume, surface friction per surface, internal friction; then the outputs.
//!
//! Each stage starts from the material the stages before it produced. A target a stage cannot
//! meet is a verdict in its [`StageReport`], and the next stage runs. The evaluation log is
//! written as simulations finish, so nothing done is lost; an error (a log that cannot be
//! written, a simulation that fails) returns everything done so far ([`Stopped`]), from which
//! the caller writes the outputs ([`crate::report::write_outputs`]).
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::Instant;

use argmin::core::observers::ObserverMode;
use argmin::core::{Executor, State, TerminationReason};

use super::evaluator::Evaluator;
use super::observer::{ConvergenceObserver, Progress};
use super::problem::{more_seeds, seeds_near_target, Parameter, StageProblem, MIN_SEEDS_FOR_ERROR};
use super::session::Session;
use super::solver::{IllinoisSecant, StepModel, REPOSE_SLOPE_DEG, UNREACHABLE, WITHIN_BAND};
use super::store::EvaluationStore;
use super::{Achieved, CalibrateOptions, Calibration, RollingCoupling, StageReport, Step, Stopped};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::TestKind;

/// Most density scalings of the volume stage.
pub const MAX_DENSITY_SCALINGS: usize = 3;

/// The mutable state of a run, kept so a failure can still be reported.
struct Run {
    /// The round of the stage loop now running.
    round: usize,
    spec: MaterialSpec,
    stages: Vec<StageReport>,
    warnings: Vec<String>,
    achieved: Achieved,
}

/// Runs the whole calibration; see [`super::calibrate_with`].
pub fn run(
    spec: &MaterialSpec,
    options: &CalibrateOptions,
    evaluator: &dyn Evaluator,
) -> std::result::Result<Calibration, Box<Stopped>> {
    let start = Instant::now();
    let mut run = Run {
        round: 1,
        spec: spec.clone(),
        stages: Vec::new(),
        warnings: Vec::new(),
        achieved: Achieved::default(),
    };
    let seeds: Vec<u64> = (0..options.seeds_per_step as u64)
        .map(|k| options.seed.wrapping_add(k))
        .collect();
    let mut counts = (0, 0, 0.0);
    let outcome = open_store(spec, options, &mut run).and_then(|store| {
        let session = Session::new(
            evaluator,
            store,
            Progress::new(options.quiet),
            options.fidelity,
            seeds.clone(),
            spec,
        );
        let outcome = stages(&session, &mut run, options);
        session.progress().finish();
        run.warnings.extend(session.take_warnings());
        counts = (session.new_runs(), session.resumed(), session.new_cpu_s());
        outcome
    });
    let calibration = Calibration {
        spec: run.spec,
        initial: spec.clone(),
        achieved: run.achieved,
        evaluations: counts.0,
        cpu_s: counts.2,
        resumed: counts.1,
        iterations: run
            .stages
            .iter()
            .filter(|s| !s.recheck)
            .fold(BTreeMap::new(), |mut m, s| {
                *m.entry(s.stage.clone()).or_insert(0) += s.steps.len();
                m
            }),
        stages: run.stages,
        warnings: run.warnings,
        wall_s: start.elapsed().as_secs_f64(),
        fidelity: options.fidelity,
        seeds,
    };
    match outcome {
        Ok(()) => Ok(calibration),
        Err(error) => Err(Box::new(Stopped {
            calibration: Box::new(calibration),
            error,
        })),
    }
}

/// Checks the inputs and opens the evaluation log in the output directory.
fn open_store(
    spec: &MaterialSpec,
    options: &CalibrateOptions,
    run: &mut Run,
) -> Result<EvaluationStore> {
    check_options(options)?;
    spec.validate()?;
    let dir = &options.out_dir;
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.clone(),
        source,
    })?;
    let store = EvaluationStore::open(dir)?;
    if store.skipped_lines() > 0 {
        run.warnings.push(format!(
            "{}: ignored {} unreadable line(s) (e.g. a run killed while writing)",
            store.path().display(),
            store.skipped_lines()
        ));
    }
    Ok(store)
}

fn check_options(o: &CalibrateOptions) -> Result<()> {
    let bad = |field: &str, value: String, allowed: &str| Error::Invalid {
        field: field.into(),
        value,
        allowed: allowed.into(),
    };
    if o.seeds_per_step == 0 {
        return Err(bad("seeds_per_step", "0".into(), "at least 1"));
    }
    if o.max_seeds == 0 {
        return Err(bad("max_seeds", "0".into(), "at least 1"));
    }
    if o.max_evaluations_per_stage < 2 {
        return Err(bad(
            "max_evaluations_per_stage",
            o.max_evaluations_per_stage.to_string(),
            "at least 2",
        ));
    }
    for (field, v) in [
        ("slide_tolerance_deg", o.slide_tolerance_deg),
        ("repose_tolerance_deg", o.repose_tolerance_deg),
        ("density_tolerance", o.density_tolerance),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(field, v.to_string(), "a positive number"));
        }
    }
    let (lo, hi) = o.friction_bounds;
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi) {
        return Err(bad(
            "friction_bounds",
            format!("({lo}, {hi})"),
            "0 <= lo < hi, both finite",
        ));
    }
    if let RollingCoupling::Ratio(r) = o.rolling_coupling {
        if !(r.is_finite() && r >= 0.0) {
            return Err(bad(
                "rolling_coupling",
                r.to_string(),
                "a finite ratio >= 0",
            ));
        }
    }
    Ok(())
}

/// Most rounds of the stage loop: the paper's sequence, then rounds that re-check every target
/// and re-run the drifted stages; the last round only re-checks (the final verdict).
pub const MAX_ROUNDS: usize = 4;

/// One of the paper's stages, with its target.
#[derive(Clone, Debug, PartialEq)]
enum Planned {
    Volume(f64),
    Slide(String, f64),
    Repose(f64),
}

/// What a planned stage measures and varies, and how closely.
struct Setup {
    kind: TestKind,
    parameter: Parameter,
    surface: Option<String>,
    target: f64,
    tolerance: f64,
}

impl Planned {
    fn name(&self) -> String {
        match self {
            Planned::Volume(_) => "volume".into(),
            Planned::Slide(surface, _) => format!("slide:{surface}"),
            Planned::Repose(_) => "repose".into(),
        }
    }

    fn setup(&self, o: &CalibrateOptions) -> Setup {
        match self {
            Planned::Volume(t) => Setup {
                kind: TestKind::Volume,
                parameter: Parameter::Density,
                surface: None,
                target: *t,
                tolerance: o.density_tolerance * t,
            },
            Planned::Slide(s, t) => Setup {
                kind: TestKind::Slide,
                parameter: Parameter::SurfaceFriction(s.clone()),
                surface: Some(s.clone()),
                target: *t,
                tolerance: o.slide_tolerance_deg,
            },
            Planned::Repose(t) => Setup {
                kind: TestKind::Repose,
                parameter: Parameter::ParticleFriction(o.rolling_coupling),
                surface: None,
                target: *t,
                tolerance: o.repose_tolerance_deg,
            },
        }
    }

    /// Records `value` as what the calibration achieved for this stage's target.
    fn record(&self, run: &mut Run, value: f64) {
        match self {
            Planned::Volume(_) => run.achieved.bulk_density = Some(value),
            Planned::Slide(s, _) => {
                run.achieved.slide_angle.insert(s.clone(), value);
            }
            Planned::Repose(_) => run.achieved.angle_of_repose = Some(value),
        }
    }
}

/// The paper's order: volume, every surface, internal friction (the stages with a target).
fn plan(spec: &MaterialSpec) -> Vec<Planned> {
    let t = &spec.targets;
    let mut plan: Vec<Planned> = t.bulk_density.map(Planned::Volume).into_iter().collect();
    plan.extend(
        t.slide_angle
            .iter()
            .map(|(k, v)| Planned::Slide(k.clone(), *v)),
    );
    plan.extend(t.angle_of_repose.map(Planned::Repose));
    plan
}

/// The paper's sequence, then the stage loop: every target is measured again with the final
/// parameters (the repose stage changes particle friction, which moves the slide angle and the
/// packing), and the stages out of tolerance run again, followed by the stages after them,
/// for at most [`MAX_ROUNDS`] rounds.
fn stages(session: &Session<'_>, run: &mut Run, o: &CalibrateOptions) -> Result<()> {
    let plan = plan(&run.spec);
    for stage in &plan {
        run_stage(session, run, o, stage)?;
        stop_if_requested(run)?;
    }
    extensions(session, run, o)?;
    if plan.len() < 2 {
        return Ok(());
    }
    for round in 2..=MAX_ROUNDS {
        run.round = round;
        let mut first_drifted = None;
        for (i, stage) in plan.iter().enumerate() {
            let before = last_verdict(run, &stage.name());
            let (met, value, tolerance) = recheck(session, run, o, stage)?;
            stop_if_requested(run)?;
            // A miss that reads as before (nothing it depends on changed) is not re-run.
            let drifted = !met
                && before
                    .is_none_or(|(was_met, was)| was_met || (value - was).abs() > 0.5 * tolerance);
            if drifted && first_drifted.is_none() {
                first_drifted = Some(i);
            }
        }
        let Some(first) = first_drifted else {
            break;
        };
        if round == MAX_ROUNDS {
            run.warnings.push(format!(
                "stage loop: {} still out of tolerance after {MAX_ROUNDS} rounds",
                plan[first].name()
            ));
            break;
        }
        run.warnings.push(format!(
            "stage loop, round {round}: {} is out of tolerance with the final parameters; \
             running it and the stages after it again",
            plan[first].name()
        ));
        for stage in &plan[first..] {
            run_stage(session, run, o, stage)?;
            stop_if_requested(run)?;
        }
    }
    Ok(())
}

/// Runs one planned stage from the current material.
fn run_stage(
    session: &Session<'_>,
    run: &mut Run,
    o: &CalibrateOptions,
    stage: &Planned,
) -> Result<()> {
    let model = match stage {
        Planned::Volume(target) => return volume(session, run, o, *target),
        Planned::Slide(..) => StepModel::Atan,
        Planned::Repose(_) => StepModel::Linear {
            slope: REPOSE_SLOPE_DEG,
        },
    };
    let Setup {
        kind,
        parameter,
        surface,
        target,
        tolerance,
    } = stage.setup(o);
    let achieved = iterate(
        session,
        run,
        o,
        kind,
        &stage.name(),
        parameter,
        target,
        tolerance,
        model,
        surface,
    )?;
    stage.record(run, achieved);
    Ok(())
}

/// The last verdict of a stage and the value it achieved.
fn last_verdict(run: &Run, stage: &str) -> Option<(bool, f64)> {
    run.stages
        .iter()
        .rev()
        .find(|s| s.stage == stage)
        .map(|s| (s.converged, s.achieved))
}

/// Measures a planned stage's target once with the current material (free when the log has
/// it) and records the verdict as a re-check of this round; returns whether it is met, the
/// value and the tolerance.
fn recheck(
    session: &Session<'_>,
    run: &mut Run,
    o: &CalibrateOptions,
    stage: &Planned,
) -> Result<(bool, f64, f64)> {
    let Setup {
        kind,
        parameter,
        surface,
        target,
        tolerance,
    } = stage.setup(o);
    let name = stage.name();
    session
        .progress()
        .set_message(format!("round {}: re-check {name}", run.round));
    let x = parameter.get(&run.spec);
    // One run is not a verdict at the quick preset's scatter (a slide onset about 1 deg, a box
    // fill 1-2 %, against tolerances of 0.5 deg and 1 %): near the target the re-check takes
    // seeds as a stage's point does, so noise alone neither starts a round nor ends the loop.
    let cap = o.seed_cap();
    let step = session.measure_until(
        kind,
        &name,
        &run.spec,
        surface.as_deref(),
        parameter.short(),
        x,
        |step| seeds_near_target(step, target, tolerance, session.seed_scatter(&name), cap),
    )?;
    let met = (step.value - target).abs() <= tolerance;
    let value = step.value;
    stage.record(run, value);
    let note = format!(
        "round {} re-check with the final parameters: {}",
        run.round,
        if met {
            "within tolerance"
        } else {
            "out of tolerance"
        }
    );
    let mut report = one_measurement(
        &name, kind, &parameter, target, tolerance, step, note, run.round,
    );
    report.recheck = true;
    run.stages.push(report);
    Ok((met, value, tolerance))
}

/// The extension tests, only when the spec names their targets. Particle friction is set by
/// the first of repose, drum and shear cell that has a target; the others then check the
/// calibrated material with one measurement each, as the paper uses them.
fn extensions(session: &Session<'_>, run: &mut Run, o: &CalibrateOptions) -> Result<()> {
    let t = &run.spec.targets;
    let wanted = [
        ("drum", TestKind::Drum, t.dynamic_angle),
        ("shear", TestKind::Shear, t.internal_friction_angle),
    ];
    let mut friction_set = t.angle_of_repose.is_some();
    for (stage, kind, target) in wanted {
        let Some(target) = target else { continue };
        let value = if friction_set {
            check(session, run, o, kind, stage, target)?
        } else {
            friction_set = true;
            iterate(
                session,
                run,
                o,
                kind,
                stage,
                Parameter::ParticleFriction(o.rolling_coupling),
                target,
                o.repose_tolerance_deg,
                StepModel::Linear {
                    slope: REPOSE_SLOPE_DEG,
                },
                None,
            )?
        };
        stop_if_requested(run)?;
        match kind {
            TestKind::Drum => run.achieved.dynamic_angle = Some(value),
            _ => run.achieved.internal_friction_angle = Some(value),
        }
    }
    Ok(())
}

/// A stage that a stop request cut short may have judged its last point on the seeds that
/// finished, fewer than its rules ask for: that is no verdict. Marks the stage just recorded
/// as not met and ends the calibration.
fn stop_if_requested(run: &mut Run) -> Result<()> {
    if !crate::interrupt::requested() {
        return Ok(());
    }
    if let Some(last) = run.stages.last_mut() {
        last.converged = false;
        last.note = format!("{}; stopped by hand before its search ended", last.note);
    }
    Err(Error::Interrupted)
}

/// A check stage: one measurement of the calibrated material against a target; a miss is a
/// warning (the parameters stay as the earlier stages set them).
fn check(
    session: &Session<'_>,
    run: &mut Run,
    o: &CalibrateOptions,
    kind: TestKind,
    stage: &str,
    target: f64,
) -> Result<f64> {
    session.progress().set_message(format!(
        "{stage}: check against {target:.1} {}",
        kind.unit()
    ));
    let parameter = Parameter::ParticleFriction(o.rolling_coupling);
    let x = parameter.get(&run.spec);
    let step = session.measure(kind, stage, &run.spec, None, parameter.short(), x)?;
    let tolerance = o.repose_tolerance_deg;
    let converged = (step.value - target).abs() <= tolerance;
    if !converged {
        run.warnings.push(format!(
            "{stage}: the calibrated material measures {:.2} {u} against the target {target:.2} \
             {u} (check only: particle friction was set by an earlier stage)",
            step.value,
            u = kind.unit()
        ));
    }
    let value = step.value;
    let note = "check of the calibrated material (one measurement)".to_string();
    run.stages.push(one_measurement(
        stage, kind, &parameter, target, tolerance, step, note, run.round,
    ));
    Ok(value)
}

/// The report of a stage that measured once at the current parameter (a check, a re-check).
#[allow(clippy::too_many_arguments)]
fn one_measurement(
    stage: &str,
    kind: TestKind,
    parameter: &Parameter,
    target: f64,
    tolerance: f64,
    step: Step,
    note: String,
    round: usize,
) -> StageReport {
    let x = step.parameter;
    StageReport {
        stage: stage.into(),
        test: kind,
        parameter: parameter.name(),
        unit: kind.unit().into(),
        target,
        tolerance,
        bounds: (x, x),
        trace: Vec::new(),
        converged: (step.value - target).abs() <= tolerance,
        result: x,
        achieved: step.value,
        scatter: step.scatter,
        note,
        steps: vec![step],
        round,
        recheck: false,
    }
}

/// Volume stage: scale the grain density by target / measured packing fraction until a run
/// confirms it.
///
/// The packing fraction `phi` (bulk / grain density) does not depend on the grain density:
/// rapier's contacts are designed by frequency, so every impulse scales with the mass. Every
/// run of the stage, at any density, samples the same `phi`, and between runs it scatters more
/// than the tolerance (quick dry sand: 0.527-0.549 over four runs, 1.8 % SD, against 1 %). So
/// a point takes seeds until the error of `phi` pooled over every run so far is a third of the
/// tolerance (or the stage has `max_seeds` runs), the density is scaled by the pooled `phi`,
/// and a point is judged by the pooled `phi` at its density, not by its own runs alone. (Three
/// runs that happen to agree can stop the first point early; the confirmation's runs join the
/// pool and ask for more seeds if the error grew.)
fn volume(session: &Session<'_>, run: &mut Run, o: &CalibrateOptions, target: f64) -> Result<()> {
    let stage = "volume";
    let parameter = Parameter::Density;
    session
        .progress()
        .set_message(format!("{stage}: bulk density, target {target:.1} kg/m^3"));
    let mut steps: Vec<Step> = Vec::new();
    let within = |v: f64| ((v - target) / target).abs() <= o.density_tolerance;
    let mut report = StageReport {
        stage: stage.into(),
        test: TestKind::Volume,
        parameter: parameter.name(),
        unit: TestKind::Volume.unit().into(),
        target,
        tolerance: target * o.density_tolerance,
        bounds: (0.0, f64::INFINITY),
        steps: Vec::new(),
        trace: Vec::new(),
        converged: false,
        result: f64::NAN,
        achieved: f64::NAN,
        scatter: f64::NAN,
        note: String::new(),
        round: run.round,
        recheck: false,
    };
    let mut density = run.spec.particle.density;
    let mut outcome = Ok(());
    // The packing fraction of every run of the stage, and its pooled mean and standard error.
    let mut phis: Vec<f64> = Vec::new();
    let pooled = |phis: &[f64]| {
        let (phi, sd) = super::mean_sd(phis);
        let n = phis.len();
        (
            phi,
            (n >= MIN_SEEDS_FOR_ERROR).then(|| sd / (n as f64).sqrt()),
        )
    };
    let goal = o.density_tolerance / 3.0;
    let cap = o.seed_cap();
    for scaling in 0..=MAX_DENSITY_SCALINGS {
        let mut spec = run.spec.clone();
        parameter.apply(&mut spec, density);
        // Seeds until the pooled phi's relative error is known and small.
        let measured = session.measure_until(
            TestKind::Volume,
            stage,
            &spec,
            None,
            "density",
            density,
            |step| {
                let mut all = phis.clone();
                all.extend(step.values.iter().map(|v| v / density));
                let (phi, se) = pooled(&all);
                more_seeds(all.len(), se.map(|se| se / phi), goal, cap)
            },
        );
        let mut step = match measured {
            Ok(s) => s,
            Err(e) => {
                outcome = Err(e);
                break;
            }
        };
        step.iteration = steps.len();
        phis.extend(step.values.iter().map(|v| v / density));
        let (phi, _) = pooled(&phis);
        // This point's bulk density, judged with every run's packing fraction.
        let value = density * phi;
        steps.push(step);
        if within(value) {
            report.converged = true;
            report.note = if scaling == 0 {
                "initial density already within tolerance".into()
            } else {
                format!("confirmed after {scaling} scaling(s)")
            };
            break;
        }
        if scaling > 0 {
            run.warnings.push(format!(
                "volume: confirmation run {scaling} measured {value:.1} kg/m^3 (with the packing \
                 fraction of all {} runs), {:+.2} % off the target {target:.1} (tolerance {:.1} %){}",
                phis.len(),
                100.0 * (value - target) / target,
                100.0 * o.density_tolerance,
                if scaling < MAX_DENSITY_SCALINGS {
                    "; scaling again"
                } else {
                    ""
                }
            ));
        }
        if scaling == MAX_DENSITY_SCALINGS {
            report.note = format!("not confirmed within tolerance after {scaling} scalings");
            break;
        }
        if !(value.is_finite() && value > 0.0) {
            outcome = Err(Error::Setup(format!(
                "volume: measured bulk density {value} cannot be scaled"
            )));
            break;
        }
        density *= target / value;
    }
    // Every point judged with the packing fraction of all the runs: the closest density wins
    // (the last one, unless the scalings ran out).
    let (phi, se) = pooled(&phis);
    if let Some(chosen) = steps.iter().map(|s| s.parameter).min_by(|a, b| {
        (a * phi - target)
            .abs()
            .total_cmp(&(b * phi - target).abs())
    }) {
        report.result = chosen;
        report.achieved = chosen * phi;
        report.scatter = se.map_or(f64::NAN, |se| chosen * se);
        parameter.apply(&mut run.spec, chosen);
        run.achieved.bulk_density = Some(report.achieved);
    }
    report.steps = steps;
    run.stages.push(report);
    outcome
}

/// An iterative stage: root finding on measured(x) - target; returns the achieved value.
#[allow(clippy::too_many_arguments)]
fn iterate(
    session: &Session<'_>,
    run: &mut Run,
    o: &CalibrateOptions,
    kind: TestKind,
    stage: &str,
    parameter: Parameter,
    target: f64,
    tolerance: f64,
    model: StepModel,
    surface: Option<String>,
) -> Result<f64> {
    let (lo, hi) = o.friction_bounds;
    session.progress().set_message(format!(
        "{stage}: {}, target {target:.1} +- {tolerance} {}",
        parameter.short(),
        kind.unit()
    ));
    let steps = Mutex::new(Vec::new());
    let observer = ConvergenceObserver::new(target);
    let x0 = parameter.get(&run.spec);
    let problem = StageProblem::new(
        session,
        kind,
        stage,
        run.spec.clone(),
        parameter.clone(),
        target,
        surface,
        &steps,
    )
    .with_tolerance(tolerance, o.seed_cap());
    let max_iters = o.max_evaluations_per_stage.saturating_sub(1) as u64;
    let solver = IllinoisSecant::new(lo, hi, model).tolerance(tolerance);
    let result = Executor::new(problem, solver)
        .configure(|s| s.param(x0).max_iters(max_iters).target_cost(tolerance))
        .add_observer(observer.clone(), ObserverMode::Always)
        .run()
        .map(|res| res.state().get_termination_reason().cloned());
    let steps = steps.into_inner().unwrap_or_default();
    let mut report = StageReport {
        stage: stage.into(),
        test: kind,
        parameter: parameter.name(),
        unit: kind.unit().into(),
        target,
        tolerance,
        bounds: (lo, hi),
        steps: Vec::new(),
        trace: observer.points(),
        converged: false,
        result: f64::NAN,
        achieved: f64::NAN,
        scatter: f64::NAN,
        note: String::new(),
        round: run.round,
        recheck: false,
    };
    let best = best_step(&steps, target).cloned();
    let mut unreachable = false;
    let mut within_band = false;
    let outcome = match result {
        Err(e) => match e.downcast::<Error>() {
            // A verdict, not a failure: the closest point is kept and the stages go on.
            Ok(e @ Error::FailsInside { .. }) => {
                report.note = e.to_string();
                unreachable = true;
                Ok(())
            }
            Ok(e) => Err(e),
            Err(e) => Err(Error::Setup(format!("{stage}: solver failed: {e}"))),
        },
        Ok(reason) => match reason {
            Some(TerminationReason::SolverExit(why)) if why == UNREACHABLE => {
                let mut measured: Vec<(f64, f64)> =
                    steps.iter().map(|s| (s.parameter, s.value)).collect();
                measured.sort_by(|a, b| a.0.total_cmp(&b.0));
                let why = Error::Unreachable {
                    stage: stage.into(),
                    parameter: parameter.name(),
                    explored: (lo, hi),
                    measured,
                    target,
                    unit: kind.unit().into(),
                };
                report.note = why.to_string();
                unreachable = true;
                Ok(())
            }
            reason => {
                within_band = matches!(&reason, Some(TerminationReason::SolverExit(why)) if why == WITHIN_BAND);
                report.note = reason.map_or("stopped".into(), |r| r.text().to_string());
                Ok(())
            }
        },
    };
    if let (Ok(()), Some(best)) = (&outcome, &best) {
        report.result = best.parameter;
        report.achieved = best.value;
        report.scatter = best.scatter;
        report.converged = within_band || (best.value - target).abs() <= tolerance;
        parameter.apply(&mut run.spec, best.parameter);
        if unreachable {
            run.warnings.push(format!(
                "{}; using the closest, {:.2} {} at {} = {:.4}",
                report.note,
                best.value,
                kind.unit(),
                parameter.short(),
                best.parameter
            ));
        } else if !report.converged {
            run.warnings.push(format!(
                "{stage}: not within +-{tolerance} {} of the target {target:.2} after {} steps; \
                 using the closest, {:.2} {} at {} = {:.4}",
                kind.unit(),
                steps.len(),
                best.value,
                kind.unit(),
                parameter.short(),
                best.parameter
            ));
        }
    } else if let Err(e) = &outcome {
        report.note = e.to_string();
    }
    report.steps = steps;
    run.stages.push(report);
    outcome.and_then(|()| {
        best.map(|b| b.value)
            .ok_or_else(|| Error::Setup(format!("{stage}: no simulation finished")))
    })
}

/// The step closest to the target.
fn best_step(steps: &[Step], target: f64) -> Option<&Step> {
    steps.iter().filter(|s| s.value.is_finite()).min_by(|a, b| {
        (a.value - target)
            .abs()
            .total_cmp(&(b.value - target).abs())
    })
}
