//! The shift of a calibrated material when the scene's engine differs from the one it was
//! calibrated at: each calibrated test rerun at other `[engine]`s, with its seed error.
//!
//! This is the trade a user makes when they change their step: measured for their material,
//! not asserted. Every target of the spec is one row; every engine one column, the spec's own
//! first. An engine the grains cannot hold at is reported with the reason
//! ([`crate::procedures::check_engine`]) and not run; a run the guard stops is counted as halted.
use crate::calibrate::executor::{run_all, RunJob, RunResult};
use crate::calibrate::Executor;
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::{self, Fidelity, TestKind};
pub use crate::report::transfer::{Cell, Row, Target, Transfer};
use crate::sim::engine::EngineSpec;

/// The targets `transfer` reruns: every target of the spec but the shear cell's (its yield
/// locus takes several loads a point; not built).
pub fn targets(spec: &MaterialSpec) -> Vec<Target> {
    let t = &spec.targets;
    let mut out = Vec::new();
    let mut push = |stage: String, test, surface, value: Option<f64>| {
        if let Some(value) = value {
            out.push(Target {
                stage,
                test,
                surface,
                value,
            });
        }
    };
    push("volume".into(), TestKind::Volume, None, t.bulk_density);
    for (name, a) in &t.slide_angle {
        push(
            format!("slide:{name}"),
            TestKind::Slide,
            Some(name.clone()),
            Some(*a),
        );
    }
    push("repose".into(), TestKind::Repose, None, t.angle_of_repose);
    push("drum".into(), TestKind::Drum, None, t.dynamic_angle);
    out
}

/// Reruns every target of `spec` ([`targets`]) at the spec's own engine and at each of
/// `engines`, `seeds` each, every run at once on `executor`. `progress` hears each run as it
/// ends.
pub fn run(
    spec: &MaterialSpec,
    engines: &[EngineSpec],
    fidelity: Fidelity,
    seeds: &[u64],
    executor: &Executor,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Transfer> {
    if seeds.is_empty() {
        return Err(Error::Invalid {
            field: "--seeds".into(),
            value: "0".into(),
            allowed: "at least one seed".into(),
        });
    }
    let mut all = vec![spec.engine()];
    all.extend(engines.iter().cloned());
    let targets = targets(spec);
    // Every run of every engine that holds the grains: (engine, target) by job.
    let mut jobs = Vec::new();
    let mut cell_of = Vec::new();
    let mut refused = Vec::new();
    for (e, engine) in all.iter().enumerate() {
        let at = MaterialSpec {
            engine: Some(engine.clone()),
            ..spec.clone()
        };
        refused.push(procedures::check_engine(&at, fidelity).err());
        if refused[e].is_some() {
            continue;
        }
        for (t, target) in targets.iter().enumerate() {
            for &seed in seeds {
                jobs.push(RunJob {
                    test: target.test,
                    spec: at.clone(),
                    fidelity,
                    seed,
                    surface: target.surface.clone(),
                    tuning: Default::default(),
                });
                cell_of.push((e, t));
            }
        }
    }
    let results = run_all(executor, &jobs, &|i, r| {
        let (e, t) = cell_of[i];
        let outcome = match r {
            Ok((m, _)) => format!("{:.2} {}", m.value, m.unit),
            Err(f) => format!("failed: {f}"),
        };
        progress(&format!(
            "{} at {}, seed {}: {outcome}",
            targets[t].stage,
            all[e].label(),
            jobs[i].seed
        ));
    })?;
    crate::interrupt::check()?;
    // Only the guard's stops are counted; any other failure ends the study.
    if let Some(f) = results
        .iter()
        .find_map(|r| r.as_ref().err().filter(|f| !f.halted))
    {
        return Err(Error::Setup(f.message.clone()));
    }
    let mut rows: Vec<Row> = targets
        .iter()
        .enumerate()
        .map(|(t, target)| Row {
            target: target.clone(),
            unit: target.test.unit().into(),
            cells: all
                .iter()
                .enumerate()
                .map(|(e, _)| match &refused[e] {
                    Some(why) => Cell {
                        value: None,
                        se: 0.0,
                        seeds: 0,
                        halted: 0,
                        shift: None,
                        shift_se: 0.0,
                        cpu_s: 0.0,
                        note: Some(format!("does not hold: {why}")),
                    },
                    None => cell(
                        cell_of
                            .iter()
                            .zip(&results)
                            .filter(|(&c, _)| c == (e, t))
                            .map(|(_, r)| r),
                    ),
                })
                .collect(),
        })
        .collect();
    for row in &mut rows {
        let (own, own_se) = (row.cells[0].value, row.cells[0].se);
        for c in &mut row.cells {
            if let (Some(a), Some(b)) = (c.value, own) {
                c.shift = Some(a - b);
                c.shift_se = (c.se * c.se + own_se * own_se).sqrt();
            }
        }
    }
    Ok(Transfer {
        material: spec.name.clone(),
        fidelity,
        seeds: seeds.to_vec(),
        engines: all.iter().map(EngineSpec::label).collect(),
        engine_specs: all,
        rows,
    })
}

/// One target at one engine from its runs, in seed order.
fn cell<'a>(runs: impl Iterator<Item = &'a RunResult>) -> Cell {
    let mut values = Vec::new();
    let (mut halted, mut cpu_s, mut note) = (0, 0.0, None);
    for r in runs {
        match r {
            Ok((m, _)) => {
                cpu_s += m.cost.cpu_s;
                values.push(m.value);
            }
            Err(f) => {
                halted += 1;
                note = Some(f.message.clone());
            }
        }
    }
    let n = values.len();
    let (mean, sd) = crate::calibrate::mean_sd(&values);
    let mean = (n > 0).then_some(mean);
    let se = sd / (n.max(1) as f64).sqrt();
    Cell {
        value: mean,
        se,
        seeds: n,
        halted,
        shift: None,
        shift_se: 0.0,
        cpu_s,
        note,
    }
}
