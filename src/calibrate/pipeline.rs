//! The sequence of stages, in the order their tests' dependencies give (`order`), then the
//! stage loop that re-checks every stage whose inputs a later stage changed.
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
use super::{
    Achieved, CalibrateOptions, Calibration, RollingCoupling, StageOrder, StageReport, Step,
    Stopped,
};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::{volume, Input, TestKind};

/// The mutable state of a run, kept so a failure can still be reported.
struct Run {
    /// The round of the stage loop now running.
    round: usize,
    spec: MaterialSpec,
    stages: Vec<StageReport>,
    warnings: Vec<String>,
    achieved: Achieved,
    order_reasons: Vec<String>,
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
        order_reasons: Vec::new(),
    };
    let seeds: Vec<u64> = (0..options.seeds_per_step as u64)
        .map(|k| options.seed.wrapping_add(k))
        .collect();
    let mut counts = (0, 0, 0.0);
    let mut batches = Vec::new();
    let outcome = open_store(spec, options, &mut run).and_then(|store| {
        let session = Session::new(
            evaluator,
            store,
            Progress::new(options.quiet),
            options.fidelity,
            seeds.clone(),
            spec,
        )
        .with_budget(options.budget_cpu_s)
        .with_executor(options.executor.clone());
        let outcome = stages(&session, &mut run, options);
        session.progress().finish();
        run.warnings.extend(session.take_warnings());
        counts = (session.new_runs(), session.resumed(), session.new_cpu_s());
        batches = session.batches();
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
        order: options.order,
        order_reasons: run.order_reasons,
        rounds: run.round,
        batches,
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
    // Hours of simulation at an engine the grains cannot hold at would end on the guard.
    crate::procedures::check_engine(spec, options.fidelity)?;
    let dir = &options.out_dir;
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.clone(),
        source,
    })?;
    let store = EvaluationStore::open(dir)?;
    run.warnings.extend(store.damage().iter().cloned());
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
    // Seeds are `seed + k`: far from wrapping, and counts a machine can run.
    if o.seed > MAX_SEED {
        return Err(bad("seed", o.seed.to_string(), "at most 2^53"));
    }
    for (field, n) in [
        ("seeds_per_step", o.seeds_per_step),
        ("max_seeds", o.max_seeds),
    ] {
        if n > MAX_SEED_COUNT {
            return Err(bad(field, n.to_string(), "at most 1024"));
        }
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

/// The largest first seed a calibration takes (seeds are `seed + k`).
pub const MAX_SEED: u64 = 1 << 53;

/// Most seeds a step, or a point, may take.
pub const MAX_SEED_COUNT: usize = 1024;

/// Most rounds of the stage loop: every stage once, then rounds that re-check the stages whose
/// inputs a later stage changed and re-run the drifted ones; the last round only re-checks (the
/// final verdict). In dependency order the first round is the last.
pub const MAX_ROUNDS: usize = 4;

/// One of the calibration's stages, with its target.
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

    fn kind(&self) -> TestKind {
        match self {
            Planned::Volume(_) => TestKind::Volume,
            Planned::Slide(..) => TestKind::Slide,
            Planned::Repose(_) => TestKind::Repose,
        }
    }

    /// The surface the stage's test runs on: the slide's own, else the spec's first
    /// ([`crate::procedures::surface_name`]).
    fn test_surface(&self, spec: &MaterialSpec) -> Option<String> {
        match self {
            Planned::Slide(s, _) => Some(s.clone()),
            _ => spec.surfaces.keys().next().cloned(),
        }
    }

    /// The input the stage sets, with its surface.
    fn sets(&self) -> (Input, Option<String>) {
        match self {
            Planned::Volume(_) => (Input::ParticleDensity, None),
            Planned::Slide(s, _) => (Input::SurfaceFriction, Some(s.clone())),
            Planned::Repose(_) => (Input::ParticleFriction, None),
        }
    }

    /// The input of `other`'s that this stage's test depends on, if any.
    fn depends_on(&self, other: &Planned, spec: &MaterialSpec) -> Option<Input> {
        let (input, surface) = other.sets();
        let uses = self.kind().depends_on().contains(&input)
            && (input != Input::SurfaceFriction || surface == self.test_surface(spec));
        (uses && self != other).then_some(input)
    }

    /// The current values of every input the stage's test depends on, by dotted key: what its
    /// measurement holds for.
    fn inputs(&self, spec: &MaterialSpec) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        for input in self.kind().depends_on() {
            match input {
                Input::ParticleDensity => {
                    out.push(("particle.density".into(), spec.particle.density));
                }
                Input::ParticleFriction => {
                    out.push(("particle.friction".into(), spec.particle.friction));
                    out.push((
                        "particle.rolling_friction".into(),
                        spec.particle.rolling_friction,
                    ));
                }
                Input::SurfaceFriction => {
                    if let Some((name, s)) = self
                        .test_surface(spec)
                        .and_then(|n| spec.surfaces.get(&n).map(|s| (n, s)))
                    {
                        out.push((format!("surfaces.{name}.friction"), s.friction));
                        out.push((
                            format!("surfaces.{name}.rolling_friction"),
                            s.rolling_friction,
                        ));
                    }
                }
            }
        }
        out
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

/// The stages of `paper` (the paper's order) in the order `how` asks for, and why: in
/// dependency order a stage runs after every stage that sets an input its test depends on
/// (ties keep the paper's order; a cycle, which today's tests do not have, keeps the paper's
/// order for the stages in it and says so).
fn order(paper: Vec<Planned>, how: StageOrder, spec: &MaterialSpec) -> (Vec<Planned>, Vec<String>) {
    if how == StageOrder::Paper {
        let names: Vec<String> = paper.iter().map(Planned::name).collect();
        let why = format!(
            "paper order (--order paper): {}; the stage loop re-checks what a later stage moved",
            names.join(", ")
        );
        return (paper, vec![why]);
    }
    let mut left = paper;
    let mut ordered: Vec<Planned> = Vec::new();
    let mut reasons = Vec::new();
    while !left.is_empty() {
        let ready = left
            .iter()
            .position(|s| left.iter().all(|o| s.depends_on(o, spec).is_none()));
        let i = ready.unwrap_or_else(|| {
            reasons.push(format!(
                "{}: its test and a later stage's depend on each other; the paper's order decides",
                left[0].name()
            ));
            0
        });
        let next = left.remove(i);
        for later in &left {
            if let Some(input) = later.depends_on(&next, spec) {
                reasons.push(format!(
                    "{} before {}: the {} test depends on {}, which {} sets",
                    next.name(),
                    later.name(),
                    later.kind().name(),
                    next.sets().1.map_or(input.key().to_string(), |s| format!(
                        "surfaces.{s} friction"
                    )),
                    next.name()
                ));
            }
        }
        ordered.push(next);
    }
    let names: Vec<String> = ordered.iter().map(Planned::name).collect();
    reasons.insert(
        0,
        format!(
            "dependency order: {} (no stage moves what an earlier stage measured)",
            names.join(", ")
        ),
    );
    (ordered, reasons)
}

/// Every stage once in the chosen order, then the stage loop: a stage whose inputs a later
/// stage changed is measured again with the final parameters, and the first one out of
/// tolerance runs again, followed by the stages after it, for at most [`MAX_ROUNDS`] rounds.
/// A stage whose inputs did not change keeps its verdict without a simulation.
fn stages(session: &Session<'_>, run: &mut Run, o: &CalibrateOptions) -> Result<()> {
    let (plan, reasons) = order(plan(&run.spec), o.order, &run.spec);
    run.order_reasons = reasons;
    // The inputs each stage's last measurement held for.
    let mut measured_with: BTreeMap<String, Vec<(String, f64)>> = BTreeMap::new();
    for stage in &plan {
        run_stage(session, run, o, stage)?;
        measured_with.insert(stage.name(), stage.inputs(&run.spec));
        stop_if_requested(session, run)?;
    }
    extensions(session, run, o)?;
    for round in 2..=MAX_ROUNDS {
        let changed: Vec<usize> = (0..plan.len())
            .filter(|&i| measured_with.get(&plan[i].name()) != Some(&plan[i].inputs(&run.spec)))
            .collect();
        if changed.is_empty() {
            break;
        }
        run.round = round;
        let mut first_drifted = None;
        for &i in &changed {
            let stage = &plan[i];
            let before = last_verdict(run, &stage.name());
            let (met, value, tolerance) = recheck(session, run, o, stage)?;
            measured_with.insert(stage.name(), stage.inputs(&run.spec));
            stop_if_requested(session, run)?;
            // A miss that reads as before is not re-run.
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
            measured_with.insert(stage.name(), stage.inputs(&run.spec));
            stop_if_requested(session, run)?;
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
        Planned::Repose(target) => {
            // A spec's own rig has its dimensions: only the preset's heap has a size to shrink.
            let sized = run.spec.rig.repose.is_none();
            if let Some(size) = o.small_heap_size.filter(|&s| s != 1.0 && sized) {
                return repose(session, run, o, *target, size);
            }
            StepModel::Linear {
                slope: REPOSE_SLOPE_DEG,
            }
        }
        Planned::Slide(..) => StepModel::Atan,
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

/// The repose stage as a multi-fidelity search ([`super::multifidelity`]): small heaps find the
/// particle friction, the preset's heaps confirm it and give the reported value.
fn repose(
    session: &Session<'_>,
    run: &mut Run,
    o: &CalibrateOptions,
    target: f64,
    size: f64,
) -> Result<()> {
    let stage = "repose";
    let kind = TestKind::Repose;
    let parameter = Parameter::ParticleFriction(o.rolling_coupling);
    let tolerance = o.repose_tolerance_deg;
    let aim = super::multifidelity::Aim {
        kind,
        stage,
        parameter: parameter.clone(),
        target,
        tolerance,
        size,
    };
    let (search, outcome) = super::multifidelity::search(session, o, &run.spec, &aim);
    let mut report = StageReport {
        steps: search.steps,
        trace: search.trace,
        note: search.note,
        ..empty_report(
            stage,
            kind,
            &parameter,
            (target, tolerance),
            o.friction_bounds,
            run.round,
        )
    };
    if let Some(best) = &search.chosen {
        report.result = best.parameter;
        report.achieved = best.value;
        report.scatter = best.scatter;
        report.converged = (best.value - target).abs() <= tolerance;
        parameter.apply(&mut run.spec, best.parameter);
        run.achieved.angle_of_repose = Some(best.value);
        if !report.converged {
            run.warnings.push(format!(
                "{stage}: not within +-{tolerance} deg of the target {target:.2}{}; using the \
                 closest preset heap, {:.2} deg at {} = {:.4}",
                if search.unreachable {
                    " (the small heaps reached the end of the friction range)"
                } else {
                    ""
                },
                best.value,
                parameter.short(),
                best.parameter
            ));
        }
    } else if let Err(e) = &outcome {
        report.note = e.to_string();
    }
    run.stages.push(report);
    outcome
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
    // The stage's pooled scatter: recorded once a point ends, so fixed while this one grows.
    let sd = session.seed_scatter(&name);
    let step = session.measure_until(
        kind,
        &name,
        &run.spec,
        surface.as_deref(),
        parameter.short(),
        x,
        1.0,
        |step| seeds_near_target(kind, step, target, tolerance, sd, cap),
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
        stop_if_requested(session, run)?;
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
fn stop_if_requested(session: &Session<'_>, run: &mut Run) -> Result<()> {
    let why = if crate::interrupt::requested() {
        Error::Interrupted
    } else {
        match session.check_budget() {
            Ok(()) => return Ok(()),
            Err(e) => e,
        }
    };
    if let Some(last) = run.stages.last_mut() {
        if matches!(why, Error::Interrupted) || session.budget_refused() {
            last.converged = false;
            last.note = format!("{}; stopped ({why}) before its search ended", last.note);
        }
    }
    Err(why)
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

/// A stage's report before it has a result: nothing chosen, nothing met yet.
fn empty_report(
    stage: &str,
    kind: TestKind,
    parameter: &Parameter,
    (target, tolerance): (f64, f64),
    bounds: (f64, f64),
    round: usize,
) -> StageReport {
    StageReport {
        stage: stage.into(),
        test: kind,
        parameter: parameter.name(),
        unit: kind.unit().into(),
        target,
        tolerance,
        bounds,
        steps: Vec::new(),
        trace: Vec::new(),
        converged: false,
        result: f64::NAN,
        achieved: f64::NAN,
        scatter: f64::NAN,
        note: String::new(),
        round,
        recheck: false,
    }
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
        bounds: (x, x),
        converged: (step.value - target).abs() <= tolerance,
        result: x,
        achieved: step.value,
        scatter: step.scatter,
        note,
        steps: vec![step],
        ..empty_report(stage, kind, parameter, (target, tolerance), (x, x), round)
    }
}

/// Volume stage: the paper's one-shot scaling of the grain density by target / measured.
///
/// The packing fraction `phi` (bulk / grain density) does not depend on the grain density:
/// rapier's contacts are designed by frequency, so every impulse scales with the mass, and a
/// box filled at any density packs the same (`tests/dependencies.rs`). So the bulk density is
/// `phi` times the grain density exactly, and one scaling meets the target; only `phi` is
/// uncertain. Between fills it scatters more than the tolerance (quick dry sand: 0.527-0.549
/// over four fills, 1.8 % SD, against 1 %), so the stage fills boxes until the standard error of
/// their mean `phi` is a third of the tolerance (or the stage has `max_seeds` fills), and at
/// least as many as the test's known scatter needs for it ([`volume::FILL_SCATTER`]), then
/// scales once. The target is met when twice that error is inside the tolerance.
fn volume(session: &Session<'_>, run: &mut Run, o: &CalibrateOptions, target: f64) -> Result<()> {
    let stage = "volume";
    let parameter = Parameter::Density;
    session
        .progress()
        .set_message(format!("{stage}: bulk density, target {target:.1} kg/m^3"));
    let density = run.spec.particle.density;
    let pooled = |values: &[f64]| {
        let phis: Vec<f64> = values.iter().map(|v| v / density).collect();
        let (phi, sd) = super::mean_sd(&phis);
        let n = phis.len();
        (
            phi,
            (n >= MIN_SEEDS_FOR_ERROR).then(|| sd / (n as f64).sqrt()),
        )
    };
    let goal = o.density_tolerance / 3.0;
    let cap = o.seed_cap();
    let floor = ((volume::FILL_SCATTER / goal).powi(2).ceil() as usize).min(cap);
    let measured = session.measure_until(
        TestKind::Volume,
        stage,
        &run.spec,
        None,
        parameter.short(),
        density,
        1.0,
        |step| {
            let n = step.values.len();
            let (phi, se) = pooled(&step.values);
            more_seeds(n, se.map(|se| se / phi), goal, cap).max(floor.saturating_sub(n))
        },
    );
    let mut report = empty_report(
        stage,
        TestKind::Volume,
        &parameter,
        (target, target * o.density_tolerance),
        (0.0, f64::INFINITY),
        run.round,
    );
    let step = match measured {
        Ok(step) => step,
        Err(e) => {
            report.note = e.to_string();
            run.stages.push(report);
            return Err(e);
        }
    };
    let (phi, se) = pooled(&step.values);
    let scaled = target / phi;
    report.steps = vec![step];
    if !(scaled.is_finite() && scaled > 0.0) {
        report.note = format!("measured packing fraction {phi} cannot be scaled");
        run.stages.push(report);
        return Err(Error::Setup(format!(
            "volume: measured packing fraction {phi} cannot be scaled"
        )));
    }
    let n = report.steps[0].values.len();
    let (lo, hi) = crate::material::DENSITY_RANGE;
    if !(lo..=hi).contains(&scaled) {
        let kept = scaled.clamp(lo, hi);
        report.note = format!(
            "the target needs a grain density of {scaled:.1} kg/m^3 (packing fraction {phi:.4}), \
             outside the {lo}-{hi} kg/m^3 a spec allows; kept {kept:.1}"
        );
        run.warnings.push(format!("volume: {}", report.note));
        report.result = kept;
        report.achieved = kept * phi;
        parameter.apply(&mut run.spec, kept);
        run.achieved.bulk_density = Some(report.achieved);
        run.stages.push(report);
        return Ok(());
    }
    report.result = scaled;
    report.achieved = scaled * phi;
    report.scatter = se.map_or(f64::NAN, |se| scaled * se);
    // Too few fills for an error only when the seed cap allows no more (`--max-seeds 1`):
    // then one fill is judged as every stage judges a single run.
    report.converged = match se {
        Some(se) => 2.0 * se / phi <= o.density_tolerance,
        None => n >= cap,
    };
    report.note = match se {
        Some(se) => format!(
            "scaled once: packing fraction {phi:.4} +- {se:.4} (seed SE, {n} fills) at \
             {density:.1} kg/m^3, so {scaled:.1} kg/m^3 for {target:.1}"
        ),
        None => format!(
            "scaled once from {n} fill(s), too few for a seed error (at most {cap} allowed): \
             packing fraction {phi:.4}"
        ),
    };
    if !report.converged {
        run.warnings.push(format!(
            "volume: the packing fraction's error is not within the tolerance ({}; \
             tolerance {:.1} %): more fills (--max-seeds) would pin it down",
            report.note,
            100.0 * o.density_tolerance
        ));
    }
    parameter.apply(&mut run.spec, scaled);
    run.achieved.bulk_density = Some(report.achieved);
    run.stages.push(report);
    Ok(())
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
        trace: observer.points(),
        ..empty_report(
            stage,
            kind,
            &parameter,
            (target, tolerance),
            (lo, hi),
            run.round,
        )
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
pub(super) fn best_step(steps: &[Step], target: f64) -> Option<&Step> {
    steps.iter().filter(|s| s.value.is_finite()).min_by(|a, b| {
        (a.value - target)
            .abs()
            .total_cmp(&(b.value - target).abs())
    })
}
