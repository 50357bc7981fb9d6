//! The repose stage's multi-fidelity search: the heaps of the search are small, the preset's
//! heaps only confirm its answer.
//!
//! A heap's cost grows with its grain count, about the cube of its size: shipped dry sand's
//! quick 8 d heap costs 113-160 s of CPU, a 6 d one a fifth of that, and the small heap's angle
//! follows particle friction as the preset's does, a degree or so apart. So the stage
//!
//! 1. brackets and approaches the target on heaps [`SMALL_HEAP_SIZE`] times the preset's (the
//!    [`IllinoisSecant`] search with its local fit, from every small heap measured so far);
//! 2. pours the preset's heap at the best small-heap point, with seeds until its standard error
//!    is a third of the tolerance: the difference of the two at that point, paired by seed
//!    where both ran a seed, is the small heaps' offset from the preset, with its standard
//!    error ([`offset_at`]);
//! 3. if the preset's heap misses the target, searches the small heaps again for the target
//!    less that offset and confirms there, at most [`MAX_CONFIRMATIONS`] times.
//!
//! The reported value is always a preset heap's, with its seed error: the small heaps steer,
//! they never certify.
use std::sync::Mutex;

use argmin::core::observers::ObserverMode;
use argmin::core::{Executor, State, TerminationReason};

use super::observer::{ConvergenceObserver, IterationPoint};
use super::pipeline::best_step;
use super::problem::{seed_error, seeds_near_target, Parameter, StageProblem, MIN_SEEDS_FOR_ERROR};
use super::session::Session;
use super::solver::{IllinoisSecant, StepModel, REPOSE_SLOPE_DEG, UNREACHABLE};
use super::{CalibrateOptions, Step};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::TestKind;

/// Size of the repose stage's search heaps, a factor on the preset's heap: quick's 8 d heap
/// becomes a 6 d one. Shipped dry sand's 6.75 d heap read within a degree of the 8-9 d heaps
/// (docs/performance.md, "Repose presets"); the offset is measured anyway, on paired seeds.
pub const SMALL_HEAP_SIZE: f64 = 0.75;

/// Most preset points (each several seeds) the stage pours to confirm the search.
pub const MAX_CONFIRMATIONS: usize = 3;

/// The small heaps' search stops once a point's band (|residual| + 2 SE) is within this many
/// tolerances: it only picks where the preset's heaps confirm. Shipped pellets' small heaps
/// read 30.5 +- 0.6 deg (3 seeds) at particle friction 0.189 against 30: a band of 1.3 deg,
/// and the search held by the stage's own 1 deg spent four more small points (about 1000 s of
/// CPU) around it, where the preset's heap there read 30.27 +- 0.14, the target met.
pub const SMALL_SEARCH_TOLERANCES: f64 = 1.5;

/// Most seeds a small heap's point takes: enough to tell its side of the target and to weigh
/// it in the local fit; the preset's heaps give the certainty.
pub const SMALL_MAX_SEEDS: usize = MIN_SEEDS_FOR_ERROR;

/// The stage name that keys a size's records and seed scatter: `repose` at the preset's size,
/// `repose@0.75` at three quarters of it.
pub fn sized_stage(stage: &str, size: f64) -> String {
    if size == 1.0 {
        stage.to_string()
    } else {
        format!("{stage}@{size}")
    }
}

/// What the search found.
#[derive(Debug, Clone, Default)]
pub struct Search {
    /// Every point, small heaps and preset heaps, in the order measured.
    pub steps: Vec<Step>,
    /// Every point as the convergence plot draws it.
    pub trace: Vec<IterationPoint>,
    /// The preset point closest to the target (what the stage reports).
    pub chosen: Option<Step>,
    /// The small heaps' offset from the preset's (preset - small, deg) and its standard error,
    /// from the paired seeds of the last confirmation.
    pub offset: Option<(f64, f64)>,
    /// Why it stopped.
    pub note: String,
    /// Whether the search ended on its bound with the target beyond it.
    pub unreachable: bool,
}

/// The offset `preset - small` of two points at the same parameter, and its standard error:
/// the paired differences of the seeds both ran when there are two or more ([`paired_offset`]),
/// else the difference of the means, with the errors of both (a one-seed small point's from
/// the small heaps' seed scatter `small_sd`, or the preset's when that is not known yet).
pub fn offset_at(preset: &Step, small: &Step, small_sd: Option<f64>) -> Option<(f64, f64)> {
    if let Some(paired) = paired_offset(preset, small).filter(|p| p.1.is_finite()) {
        return Some(paired);
    }
    let se = |s: &Step, sd: f64| sd / (s.seeds.len().max(1) as f64).sqrt();
    let preset_sd = if preset.seeds.len() >= 2 {
        preset.scatter
    } else {
        f64::NAN
    };
    let small_sd = if small.seeds.len() >= 2 {
        small.scatter
    } else {
        small_sd.unwrap_or(preset_sd)
    };
    let d = preset.value - small.value;
    d.is_finite()
        .then(|| (d, se(preset, preset_sd).hypot(se(small, small_sd))))
}

/// The paired differences `a - b` of the seeds two steps share: mean and standard error (NaN
/// with fewer than two pairs).
pub fn paired_offset(a: &Step, b: &Step) -> Option<(f64, f64)> {
    let diffs: Vec<f64> = a
        .seeds
        .iter()
        .zip(&a.values)
        .filter_map(|(seed, va)| {
            let i = b.seeds.iter().position(|s| s == seed)?;
            Some(va - b.values[i])
        })
        .collect();
    if diffs.is_empty() {
        return None;
    }
    let (mean, sd) = super::mean_sd(&diffs);
    let se = if diffs.len() >= 2 {
        sd / (diffs.len() as f64).sqrt()
    } else {
        f64::NAN
    };
    Some((mean, se))
}

/// What the search aims at: one test's target, by one parameter, with small heaps of `size`.
#[derive(Debug, Clone)]
pub struct Aim<'a> {
    /// The test.
    pub kind: TestKind,
    /// The stage name (its preset-size records' key).
    pub stage: &'a str,
    /// The parameter varied.
    pub parameter: Parameter,
    /// The target, in the test's unit.
    pub target: f64,
    /// Allowed |measured - target|.
    pub tolerance: f64,
    /// The small heaps' size, a factor on the preset's.
    pub size: f64,
}

/// Runs the search for `aim` from `base`. What it measured comes back also when it stopped
/// on an error (a stop request, the budget), beside that error.
pub fn search(
    session: &Session<'_>,
    o: &CalibrateOptions,
    base: &MaterialSpec,
    aim: &Aim<'_>,
) -> (Search, Result<()>) {
    let mut out = Search::default();
    let outcome = confirmations(&mut out, session, o, base, aim);
    let target = aim.target;
    let preset: Vec<Step> = out
        .steps
        .iter()
        .filter(|s| s.size == 1.0)
        .cloned()
        .collect();
    out.chosen = best_step(&preset, target).cloned();
    // The small searches number their points among themselves: number them in measured order.
    for (i, s) in out.steps.iter_mut().enumerate() {
        s.iteration = i;
    }
    out.trace = out
        .steps
        .iter()
        .map(|s| IterationPoint {
            iteration: s.iteration as u64,
            parameter: s.parameter,
            measured: s.value,
        })
        .collect();
    (out, outcome)
}

/// The search's rounds of small heaps and preset confirmations, recorded in `out`.
fn confirmations(
    out: &mut Search,
    session: &Session<'_>,
    o: &CalibrateOptions,
    base: &MaterialSpec,
    aim: &Aim<'_>,
) -> Result<()> {
    let &Aim {
        kind,
        stage,
        ref parameter,
        target,
        tolerance,
        size,
    } = aim;
    let (lo, hi) = o.friction_bounds;
    let small_stage = sized_stage(stage, size);
    let mut small: Vec<Step> = Vec::new();
    let mut offset = 0.0;
    let start = parameter.get(base);
    for confirmation in 1..=MAX_CONFIRMATIONS {
        // 1. The small heaps, aimed at the target less the offset the preset showed.
        let goal = target - offset;
        session.progress().set_message(format!(
            "{stage}: small heaps ({size} x the preset), {} for {goal:.2} deg",
            parameter.short()
        ));
        let known = small.len();
        // The small heaps steer; the preset's heaps certify. A point whose band is within
        // this wider tolerance is close enough to confirm.
        let steer = SMALL_SEARCH_TOLERANCES * tolerance;
        let steps = Mutex::new(small.clone());
        let problem = StageProblem::new(
            session,
            kind,
            stage,
            base.clone(),
            parameter.clone(),
            goal,
            None,
            &steps,
        )
        .with_tolerance(tolerance, SMALL_MAX_SEEDS.max(session.seeds().len()))
        .sized(size);
        let seeded: Vec<(f64, f64, f64)> = small
            .iter()
            .map(|s| {
                (
                    s.parameter,
                    s.value - goal,
                    seed_error(s).unwrap_or(f64::NAN),
                )
            })
            .collect();
        let solver = IllinoisSecant::new(
            lo,
            hi,
            StepModel::Linear {
                slope: REPOSE_SLOPE_DEG,
            },
        )
        .tolerance(steer)
        .with_points(&seeded);
        let observer = ConvergenceObserver::new(goal);
        let max_iters = o.max_evaluations_per_stage.saturating_sub(1) as u64;
        let result = Executor::new(problem, solver)
            .configure(|s| s.param(start).max_iters(max_iters).target_cost(steer))
            .add_observer(observer, ObserverMode::Always)
            .run()
            .map(|res| res.state().get_termination_reason().cloned());
        small = steps.into_inner().unwrap_or_default();
        out.steps.extend(small[known..].iter().cloned());
        let reason = match result {
            Ok(reason) => reason,
            Err(e) => {
                return Err(match e.downcast::<Error>() {
                    Ok(e) => e,
                    Err(e) => Error::Setup(format!("{stage}: solver failed: {e}")),
                })
            }
        };
        out.unreachable =
            matches!(&reason, Some(TerminationReason::SolverExit(why)) if why == UNREACHABLE);
        let Some(best) = best_step(&small, goal).cloned() else {
            return Err(Error::Setup(format!("{stage}: no small heap finished")));
        };
        if crate::interrupt::requested() {
            break;
        }
        session.check_budget()?;

        // 2. The preset's heap at the best small-heap point; the offset from the two there.
        let x = best.parameter;
        let mut spec = base.clone();
        parameter.apply(&mut spec, x);
        session.progress().set_message(format!(
            "{stage}: preset heaps at {} = {x:.4} (confirmation {confirmation})",
            parameter.short()
        ));
        let cap = o.seed_cap();
        let sd = session.seed_scatter(stage);
        let preset = session.measure_until(
            kind,
            stage,
            &spec,
            None,
            parameter.short(),
            x,
            1.0,
            |step| seeds_near_target(kind, step, target, tolerance, sd, cap),
        )?;
        out.offset = offset_at(&preset, &best, session.seed_scatter(&small_stage));
        out.steps.push(preset.clone());
        let met = (preset.value - target).abs() <= tolerance;
        if let Some((d, _)) = out.offset {
            offset = d;
        }
        out.note = format!(
            "{} preset point(s) after {} small heap point(s); small heaps read {}",
            confirmation,
            small.len(),
            out.offset.map_or("no paired offset".into(), |(d, se)| {
                format!(
                    "{:+.2} +- {:.2} deg under the preset's at the same friction",
                    d, se
                )
            })
        );
        if met || crate::interrupt::requested() {
            break;
        }
        session.check_budget()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(seeds: &[u64], values: &[f64]) -> Step {
        let (value, scatter) = crate::calibrate::mean_sd(values);
        Step {
            iteration: 0,
            parameter: 0.2,
            value,
            scatter,
            wall_s: 0.0,
            cpu_s: 0.0,
            seeds: seeds.to_vec(),
            values: values.to_vec(),
            resumed: 0,
            particles: 0,
            failed_inside: 0,
            plots: Vec::new(),
            size: 1.0,
        }
    }

    #[test]
    fn the_offset_pairs_the_seeds_both_steps_ran() {
        let preset = step(&[1, 2, 3, 4], &[34.0, 33.0, 35.0, 34.0]);
        // Seed 5 has no preset heap; seed 4 no small one.
        let small = step(&[1, 2, 3, 5], &[33.0, 32.5, 33.5, 30.0]);
        let (d, se) = paired_offset(&preset, &small).expect("three pairs");
        assert!((d - (1.0 + 0.5 + 1.5) / 3.0).abs() < 1e-12, "{d}");
        assert!(se > 0.0 && se < 0.5, "{se}");
        assert!(paired_offset(&preset, &step(&[9], &[1.0])).is_none());
    }

    #[test]
    fn without_two_shared_seeds_the_offset_is_the_difference_of_the_means() {
        let preset = step(&[1, 2, 3, 4], &[34.0, 33.0, 35.0, 34.0]);
        let small = step(&[7], &[32.0]);
        // The small heap's one seed carries the small heaps' scatter, 1 deg.
        let (d, se) = offset_at(&preset, &small, Some(1.0)).expect("an offset");
        assert!((d - 2.0).abs() < 1e-12, "{d}");
        let want = (preset.scatter / 2.0).hypot(1.0);
        assert!((se - want).abs() < 1e-12, "{se} against {want}");
    }

    #[test]
    fn a_size_keys_its_own_stage() {
        assert_eq!(sized_stage("repose", 1.0), "repose");
        assert_eq!(sized_stage("repose", 0.75), "repose@0.75");
    }
}
