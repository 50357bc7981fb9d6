//! Speed against accuracy, measured: each test over a grid of fidelity knobs with several
//! seeds, error against the finest setting, the Pareto front, and where the presets fall.
//!
//! The grid turns one knob at a time away from the quick preset (coarser and finer), adds the
//! presets themselves, and a reference with every knob at its finest. Cost is the CPU time of
//! the thread that ran the simulation (Linux `schedstat`; wall time elsewhere): on a shared
//! machine the wall time of identical runs scattered by a factor of two, their CPU time does
//! not, and on an idle core the two are the same. A setting the stability
//! guard stops is kept as a row with its error message: the envelope is part of the answer.
use crate::calibrate::executor::{run_all, RunJob, RunResult};
use crate::calibrate::Executor;
use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::tuning::Tuning;
use crate::procedures::{self, Fidelity, TestKind};
use crate::report::plot::{save_stacked, Chart, Series};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The knobs of the study, by the names `--knobs` takes.
pub const KNOBS: [&str; 8] = [
    "size",
    "dt",
    "substeps",
    "iterations",
    "stiffness",
    "damping",
    "speed",
    "settle",
];

/// One point of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setting {
    /// Short label ("quick", "dt x0.5", "reference").
    pub label: String,
    /// Preset the setting starts from.
    pub fidelity: Fidelity,
    /// Knobs turned away from the preset.
    pub tuning: Tuning,
    /// Preset name when the setting is a preset as shipped.
    pub preset: Option<String>,
    /// Whether this is the reference (every knob at its finest).
    pub reference: bool,
}

/// The grid for `knobs` (all of [`KNOBS`] when empty): the quick preset, one knob at a time
/// coarser and finer, the standard preset when `standard` is set, and the reference.
pub fn grid(knobs: &[String], standard: bool) -> Result<Vec<Setting>> {
    let mut g = knob_grid(knobs)?;
    if standard {
        g.insert(1, standard_preset());
    }
    Ok(g)
}

/// The presets alone: quick, and standard as the reference (does quick read what the larger
/// standard fixture reads? `demcal tradeoff --presets`, docs/performance.md, "Repose presets").
pub fn presets_grid() -> Vec<Setting> {
    let quick = Setting {
        label: "quick".into(),
        fidelity: Fidelity::Quick,
        tuning: Tuning::default(),
        preset: Some("quick".into()),
        reference: false,
    };
    let standard = Setting {
        reference: true,
        ..standard_preset()
    };
    vec![quick, standard]
}

/// The standard preset as a grid point.
pub fn standard_preset() -> Setting {
    Setting {
        label: "standard".into(),
        fidelity: Fidelity::Standard,
        tuning: Tuning::default(),
        preset: Some("standard".into()),
        reference: false,
    }
}

fn knob_grid(knobs: &[String]) -> Result<Vec<Setting>> {
    for k in knobs {
        if !KNOBS.contains(&k.as_str()) {
            return Err(Error::Invalid {
                field: "--knobs".into(),
                value: k.clone(),
                allowed: format!("a comma-separated list of {}", KNOBS.join(", ")),
            });
        }
    }
    let on = |k: &str| knobs.is_empty() || knobs.iter().any(|x| x == k);
    let base = Tuning::default();
    let mut variants: Vec<Tuning> = Vec::new();
    let mut finest = base;
    if on("size") {
        variants.push(Tuning { size: 0.75, ..base });
        variants.push(Tuning { size: 1.25, ..base });
        finest.size = 1.25;
    }
    if on("dt") {
        variants.push(Tuning { dt: 2.0, ..base });
        variants.push(Tuning { dt: 0.5, ..base });
        finest.dt = 0.5;
    }
    if on("substeps") {
        variants.push(Tuning {
            substeps: 0.5,
            ..base
        });
        variants.push(Tuning {
            substeps: 2.0,
            ..base
        });
        finest.substeps = 2.0;
    }
    if on("iterations") {
        let finer = 2 * crate::sim::settings::PGS_ITERATIONS;
        variants.push(Tuning {
            iterations: (crate::sim::settings::PGS_ITERATIONS / 2).max(1),
            ..base
        });
        variants.push(Tuning {
            iterations: finer,
            ..base
        });
        finest.iterations = finer;
    }
    if on("stiffness") {
        // Softer only: stiffer contacts need more substeps to stay stable (omega dt_sub <= 2).
        variants.push(Tuning {
            stiffness: 0.5,
            ..base
        });
    }
    if on("damping") {
        // Not finer or coarser: a less damped contact row (ratio 1 and 0.2 against 10) returns
        // more of its overlap as rebound, the way a DEM dashpot at e 0.5 does.
        variants.push(Tuning {
            damping: 0.1,
            ..base
        });
        variants.push(Tuning {
            damping: 0.02,
            ..base
        });
    }
    if on("speed") {
        // The step at an expected speed without the 0.3 m/s margin (a 4 d fall: 0.7 of it)
        // and with half as much again; the prediction stays the same number of radii.
        variants.push(Tuning { speed: 0.7, ..base });
        variants.push(Tuning { speed: 1.5, ..base });
        finest.speed = 1.5;
    }
    if on("settle") {
        variants.push(Tuning {
            settle: 3.0,
            ..base
        });
        variants.push(Tuning {
            settle: 0.3,
            ..base
        });
        finest.settle = 0.3;
    }
    // Knobs with no finer end (stiffness, damping) alone leave the preset as the reference.
    let mut out = vec![Setting {
        label: "quick".into(),
        fidelity: Fidelity::Quick,
        tuning: base,
        preset: Some("quick".into()),
        reference: finest == base,
    }];
    for t in variants {
        if t != finest {
            out.push(Setting {
                label: t.label(),
                fidelity: Fidelity::Quick,
                tuning: t,
                preset: None,
                reference: false,
            });
        }
    }
    if finest != base {
        out.push(Setting {
            label: format!("reference ({})", finest.label()),
            fidelity: Fidelity::Quick,
            tuning: finest,
            preset: None,
            reference: true,
        });
    }
    Ok(out)
}

/// The result of one setting of one test over the seeds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// Test.
    pub test: TestKind,
    /// The setting.
    pub setting: Setting,
    /// Mean wall time of a run, s.
    pub wall_s: f64,
    /// Mean CPU time of a run, s (the cost the study compares; the wall time where the system
    /// does not report it).
    #[serde(default)]
    pub cpu_s: f64,
    /// Mean particle count.
    pub particles: f64,
    /// Mean simulated time, s.
    pub sim_s: f64,
    /// Mean measurement over the seeds (`None` when a run was stopped).
    pub value: Option<f64>,
    /// Sample standard deviation over the seeds.
    pub scatter: Option<f64>,
    /// |mean - reference mean|, in the test's unit.
    pub error: Option<f64>,
    /// Whether no other setting is both faster and more accurate.
    pub pareto: bool,
    /// Why a run failed (the stability guard's message), if one did.
    pub failure: Option<String>,
    /// The measurement of every seed.
    pub values: Vec<f64>,
}

/// A whole study.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Study {
    /// Material name.
    pub material: String,
    /// Seeds per setting.
    pub seeds: u64,
    /// Every row, test by test in grid order.
    pub rows: Vec<Row>,
}

/// Runs each test over its grid, `seeds` seeds a setting, in parallel on `executor`;
/// `progress` hears of each finished run as `(done, total, what)`.
pub fn run(
    spec: &MaterialSpec,
    grids: &[(TestKind, Vec<Setting>)],
    seeds: u64,
    surface: Option<&str>,
    executor: &Executor,
    progress: &(dyn Fn(usize, usize, &str) + Sync),
) -> Result<Study> {
    if seeds == 0 {
        return Err(Error::Invalid {
            field: "--seeds".into(),
            value: "0".into(),
            allowed: "at least 1".into(),
        });
    }
    // A job: (grid index, setting index, seed).
    let jobs: Vec<(usize, usize, u64)> = grids
        .iter()
        .enumerate()
        .flat_map(|(g, (_, set))| {
            (0..set.len()).flat_map(move |i| (1..=seeds).map(move |s| (g, i, s)))
        })
        .collect();
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    // Costliest first, so the last minutes are not one long run on one core.
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    let setting = |j: &(usize, usize, u64)| &grids[j.0].1[j.1];
    let cost = |j: &(usize, usize, u64)| {
        let s = setting(j);
        let t = &s.tuning;
        let preset = if s.fidelity == Fidelity::Quick {
            1.0
        } else {
            6.0
        };
        preset * t.size.powi(3) / t.dt * t.substeps * t.iterations as f64
    };
    order.sort_by(|&a, &b| cost(&jobs[b]).total_cmp(&cost(&jobs[a])));
    let job = |k: usize| {
        let (g, _, seed) = jobs[k];
        let s = setting(&jobs[k]);
        RunJob {
            test: grids[g].0,
            spec: spec.clone(),
            fidelity: s.fidelity,
            seed,
            surface: surface.map(str::to_string),
            tuning: s.tuning,
        }
    };
    // The value with the run, so a long study's log says something before it ends.
    let report = |k: usize, r: &RunResult| {
        let (g, _, seed) = jobs[k];
        let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        let outcome = match r {
            Ok((m, cpu)) => format!("{:.2} {}, {cpu:.0} s CPU", m.value, m.unit),
            Err(e) => format!("failed: {e}"),
        };
        let label = &setting(&jobs[k]).label;
        progress(
            n,
            total,
            &format!("{} {label} seed {seed}: {outcome}", grids[g].0.name()),
        );
    };
    let batch: Vec<RunJob> = order.iter().map(|&k| job(k)).collect();
    let results = run_all(executor, &batch, &|i, r| report(order[i], r))?;
    let results: Vec<(usize, RunResult)> = order.iter().copied().zip(results).collect();
    let mut by_job: Vec<Option<RunResult>> = (0..total).map(|_| None).collect();
    for (k, r) in results {
        by_job[k] = Some(r);
    }
    let mut rows = Vec::new();
    for (g, (test, settings)) in grids.iter().enumerate() {
        let test = *test;
        let mut test_rows = Vec::new();
        for (i, s) in settings.iter().enumerate() {
            let runs: Vec<&RunResult> = jobs
                .iter()
                .zip(&by_job)
                .filter(|((gj, j, _), _)| *gj == g && *j == i)
                .filter_map(|(_, r)| r.as_ref())
                .collect();
            test_rows.push(summarise(test, s.clone(), &runs));
        }
        let reference = test_rows
            .iter()
            .find(|r| r.setting.reference)
            .and_then(|r| r.value);
        for r in &mut test_rows {
            r.error = match (r.value, reference) {
                (Some(v), Some(rf)) => Some((v - rf).abs()),
                _ => None,
            };
        }
        mark_pareto(&mut test_rows);
        rows.extend(test_rows);
    }
    Ok(Study {
        material: spec.name.clone(),
        seeds,
        rows,
    })
}

fn summarise(test: TestKind, setting: Setting, runs: &[&RunResult]) -> Row {
    let cpu: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.as_ref().ok().map(|(_, c)| *c))
        .collect();
    let ok: Vec<&procedures::Measurement> = runs
        .iter()
        .filter_map(|r| r.as_ref().ok().map(|(m, _)| m))
        .collect();
    let failure = runs
        .iter()
        .find_map(|r| r.as_ref().err().map(|e| e.message.clone()));
    let n = ok.len().max(1) as f64;
    let mean =
        |f: &dyn Fn(&procedures::Measurement) -> f64| ok.iter().map(|m| f(m)).sum::<f64>() / n;
    let values: Vec<f64> = ok.iter().map(|m| m.value).collect();
    let complete = failure.is_none() && !values.is_empty();
    let value = complete.then(|| values.iter().sum::<f64>() / values.len() as f64);
    let scatter = value.map(|v| {
        if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|x| (x - v).powi(2)).sum::<f64>() / (values.len() - 1) as f64).sqrt()
        }
    });
    Row {
        test,
        setting,
        wall_s: mean(&|m| m.wall_s),
        cpu_s: cpu.iter().sum::<f64>() / n,
        particles: mean(&|m| m.particles as f64),
        sim_s: mean(&|m| m.sim_s),
        value,
        scatter,
        error: None,
        pareto: false,
        failure,
        values,
    }
}

/// Marks the rows no other row dominates (at most as costly in CPU time and at most as wrong,
/// better in one).
pub fn mark_pareto(rows: &mut [Row]) {
    let pts: Vec<Option<(f64, f64)>> = rows.iter().map(|r| r.error.map(|e| (r.cpu_s, e))).collect();
    for (i, r) in rows.iter_mut().enumerate() {
        r.pareto = match pts[i] {
            None => false,
            Some((t, e)) => !pts.iter().enumerate().any(|(j, p)| {
                j != i && p.is_some_and(|(tj, ej)| tj <= t && ej <= e && (tj < t || ej < e))
            }),
        };
    }
}

/// Draws error against wall time, one panel a test: every setting, the Pareto front joined,
/// presets and the reference labelled. Writes `stem.png` and `stem.svg`.
pub fn plot(study: &Study, stem: &Path) -> Result<Vec<PathBuf>> {
    let mut charts = Vec::new();
    let mut tests: Vec<TestKind> = Vec::new();
    for r in &study.rows {
        if !tests.contains(&r.test) {
            tests.push(r.test);
        }
    }
    for test in tests {
        let rows: Vec<&Row> = study.rows.iter().filter(|r| r.test == test).collect();
        let pts = |f: &dyn Fn(&&Row) -> bool| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|r| f(r))
                .filter_map(|r| r.error.map(|e| (r.cpu_s, e)))
                .collect()
        };
        let mut front = pts(&|r| r.pareto);
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut c = Chart::new(
            &format!(
                "{} test: error against CPU time ({} seeds a setting)",
                test.name(),
                study.seeds
            ),
            "CPU time of one run [s] (log; = wall time on an idle core)",
            &format!("|mean - reference| [{}]", test.unit()),
        )
        .log_x(true)
        .series(Series::points("settings", pts(&|r| !r.pareto)).color(0))
        .series(
            Series::line_points("Pareto front", front)
                .color(1)
                .highlight(),
        );
        // Labels on the presets, the reference and the front; the rest are in the table.
        for r in &rows {
            let Some(e) = r.error else { continue };
            let name = match (&r.setting.preset, r.setting.reference, r.pareto) {
                (Some(p), _, _) => p.clone(),
                (None, true, _) => "reference".into(),
                (None, false, true) => r.setting.label.clone(),
                _ => continue,
            };
            c = c.annotate(r.cpu_s, e, &name);
        }
        charts.push(c);
    }
    let h = 420;
    save_stacked(&charts, stem, 1000, h)
}

/// The study as a markdown table (the README's).
pub fn markdown(study: &Study) -> String {
    let mut s = String::from(
        "| test | setting | particles | CPU s / run | wall s / run | mean | seed scatter | error | Pareto |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &study.rows {
        let num = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
        let p = if r.test == TestKind::Volume { 0 } else { 1 };
        let label = match (&r.setting.preset, &r.failure) {
            (_, Some(f)) => format!("{} (stopped: {})", r.setting.label, first_line(f)),
            (Some(_), None) => format!("**{}**", r.setting.label),
            _ => r.setting.label.clone(),
        };
        s.push_str(&format!(
            "| {} | {} | {:.0} | {:.1} | {:.1} | {} | {} | {} | {} |\n",
            r.test.name(),
            label,
            r.particles,
            r.cpu_s,
            r.wall_s,
            num(r.value, p),
            num(r.scatter, p + 1),
            num(r.error, p + 1),
            if r.pareto { "yes" } else { "" }
        ));
    }
    s
}

fn first_line(s: &str) -> String {
    let l = s.lines().next().unwrap_or("");
    if l.len() > 80 {
        format!(
            "{}...",
            &l[..l.char_indices().nth(77).map_or(l.len(), |(i, _)| i)]
        )
    } else {
        l.to_string()
    }
}

#[cfg(test)]
mod tests {
    use crate::procedures::tuning::Tuning;

    #[test]
    fn every_knob_of_the_study_turns_by_its_name() {
        for k in super::KNOBS {
            let t = Tuning::from_knobs(&[format!("{k}=3")]).unwrap();
            assert_ne!(t, Tuning::default(), "{k}");
        }
    }

    #[test]
    fn the_presets_grid_compares_quick_with_standard_as_the_reference() {
        let g = super::presets_grid();
        let labels: Vec<&str> = g.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(labels, ["quick", "standard"]);
        assert!(!g[0].reference && g[1].reference);
        assert_eq!(g[1].fidelity, super::Fidelity::Standard);
    }

    use super::*;

    fn row(wall: f64, err: Option<f64>) -> Row {
        Row {
            test: TestKind::Slide,
            setting: grid(&[], false).expect("grid")[0].clone(),
            wall_s: wall,
            cpu_s: wall,
            particles: 0.0,
            sim_s: 0.0,
            value: err,
            scatter: None,
            error: err,
            pareto: false,
            failure: None,
            values: vec![],
        }
    }

    #[test]
    fn the_pareto_front_keeps_exactly_the_undominated_settings() {
        let mut rows = vec![
            row(1.0, Some(3.0)), // fastest: on the front
            row(2.0, Some(1.0)), // on the front
            row(3.0, Some(2.0)), // dominated by (2, 1)
            row(4.0, Some(0.0)), // most accurate: on the front
            row(0.5, None),      // failed: never on the front
            row(2.0, Some(1.0)), // a tie is not domination
        ];
        mark_pareto(&mut rows);
        let front: Vec<bool> = rows.iter().map(|r| r.pareto).collect();
        assert_eq!(front, [true, true, false, true, false, true]);
    }

    #[test]
    fn the_grid_has_the_presets_one_knob_variants_and_a_reference_at_the_finest() {
        let g = grid(&[], true).expect("grid");
        assert_eq!(g[0].preset.as_deref(), Some("quick"));
        assert_eq!(g[1].preset.as_deref(), Some("standard"));
        let r = g.last().expect("reference");
        assert!(r.reference);
        assert_eq!(
            (r.tuning.size, r.tuning.dt, r.tuning.settle, r.tuning.speed),
            (1.25, 0.5, 0.3, 1.5)
        );
        assert_eq!(g.iter().filter(|s| s.reference).count(), 1);
        // Only dt: quick, dt x2 and the reference (dt x0.5, not listed twice).
        let dt = grid(&["dt".into()], false).expect("grid");
        assert_eq!(dt.len(), 3, "{dt:?}");
        // A knob with no finer end: the preset itself is the reference, run once.
        let damping = grid(&["damping".into()], false).expect("grid");
        assert_eq!(damping.len(), 3, "{damping:?}");
        assert!(damping[0].reference && damping[0].preset.is_some());
        let base = crate::sim::SimSettings::for_particles(0.0025, 0.0025, 1.0);
        let ratio = damping[1].tuning.sim(base, 0.0025, 1.0).contact_damping;
        assert!((ratio - 1.0).abs() < 1e-6, "{ratio}");
        assert!(matches!(
            grid(&["velocity".into()], false),
            Err(Error::Invalid { .. })
        ));
    }
}
