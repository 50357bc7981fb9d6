//! The shift of a calibrated material when the scene's engine differs from the one it was
//! calibrated at: each calibrated test rerun at other `[engine]`s, with its seed error.
//!
//! This is the trade a user makes when they change their step: measured for their material,
//! not asserted. Every target of the spec is one row; every engine one column, the spec's own
//! first. An engine the grains cannot hold at is reported with the reason
//! ([`crate::procedures::check_engine`]) and not run; a run the guard stops is counted as halted.
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::{self, Fidelity, RunOptions, TestKind};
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
/// `engines`, `seeds` each. `progress` hears each run as it starts.
pub fn run(
    spec: &MaterialSpec,
    engines: &[EngineSpec],
    fidelity: Fidelity,
    seeds: &[u64],
    progress: &dyn Fn(&str),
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
    let mut rows: Vec<Row> = targets
        .iter()
        .map(|t| Row {
            target: t.clone(),
            unit: t.test.unit().into(),
            cells: Vec::new(),
        })
        .collect();
    for engine in &all {
        let at = MaterialSpec {
            engine: Some(engine.clone()),
            ..spec.clone()
        };
        let refused = procedures::check_engine(&at, fidelity).err();
        for row in &mut rows {
            let cell = match &refused {
                Some(e) => Cell {
                    value: None,
                    se: 0.0,
                    seeds: 0,
                    halted: 0,
                    shift: None,
                    shift_se: 0.0,
                    cpu_s: 0.0,
                    note: Some(format!("does not hold: {e}")),
                },
                None => measure(&at, &row.target, fidelity, seeds, &engine.label(), progress)?,
            };
            row.cells.push(cell);
        }
    }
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

/// One target at one engine over the seeds. Only the guard's stops are counted; any other
/// error ends the study.
fn measure(
    spec: &MaterialSpec,
    target: &Target,
    fidelity: Fidelity,
    seeds: &[u64],
    label: &str,
    progress: &dyn Fn(&str),
) -> Result<Cell> {
    let mut values = Vec::new();
    let (mut halted, mut cpu_s, mut note) = (0, 0.0, None);
    for &seed in seeds {
        crate::interrupt::check()?;
        progress(&format!("{} at {label}, seed {seed}", target.stage));
        let opts = RunOptions {
            fidelity,
            seed,
            surface: target.surface.clone(),
            ..RunOptions::default()
        };
        match procedures::run(target.test, spec, &opts) {
            Ok(m) => {
                cpu_s += m.cost.cpu_s;
                values.push(m.value);
            }
            Err(e @ Error::Unstable { .. }) => {
                halted += 1;
                note = Some(e.to_string());
            }
            Err(e) => return Err(e),
        }
    }
    let n = values.len();
    let (mean, sd) = crate::calibrate::mean_sd(&values);
    let mean = (n > 0).then_some(mean);
    let se = sd / (n.max(1) as f64).sqrt();
    Ok(Cell {
        value: mean,
        se,
        seeds: n,
        halted,
        shift: None,
        shift_se: 0.0,
        cpu_s,
        note,
    })
}
