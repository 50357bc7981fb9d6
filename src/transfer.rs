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
use crate::report::report::write_file;
use crate::sim::engine::EngineSpec;
use serde::{Deserialize, Serialize};

/// One target of the spec, as the calibration names its stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// The stage name (`volume`, `slide:steel`, `repose`, `drum`).
    pub stage: String,
    /// Which test measures it.
    pub test: TestKind,
    /// The surface of a slide.
    pub surface: Option<String>,
    /// The measured target value (kg/m^3 or deg).
    pub value: f64,
}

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

/// One target at one engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Mean over the seeds that ran, or `None` when none did.
    pub value: Option<f64>,
    /// Standard error of the mean (0 with one seed).
    pub se: f64,
    /// Seeds that ran to the end.
    pub seeds: usize,
    /// Seeds the guard stopped.
    pub halted: usize,
    /// Shift from the spec's own engine, or `None` when either has no value.
    pub shift: Option<f64>,
    /// Standard error of the shift.
    pub shift_se: f64,
    /// CPU time of the seeds, s.
    pub cpu_s: f64,
    /// Why nothing ran (an engine the grains cannot hold at), or the last halt.
    pub note: Option<String>,
}

/// One target across the engines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The target.
    pub target: Target,
    /// The unit of every value.
    pub unit: String,
    /// One cell an engine, in [`Transfer::engines`]' order.
    pub cells: Vec<Cell>,
}

/// A transfer study: the spec's engine first, then the others.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transfer {
    /// The material's name.
    pub material: String,
    /// Preset of every run.
    pub fidelity: Fidelity,
    /// Seeds of every cell.
    pub seeds: Vec<u64>,
    /// The engines' labels, the spec's own first.
    pub engines: Vec<String>,
    /// The engines.
    pub engine_specs: Vec<EngineSpec>,
    /// One row a target.
    pub rows: Vec<Row>,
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

impl Transfer {
    /// The table's rows: the target, then a cell an engine (the value with its seed error and
    /// the shift from the spec's own engine), then the CPU of each engine.
    pub fn table_rows(&self) -> Vec<Vec<String>> {
        let mut rows: Vec<Vec<String>> = self
            .rows
            .iter()
            .map(|row| {
                let mut r = vec![format!(
                    "{} ({}, target {})",
                    row.target.stage, row.unit, row.target.value
                )];
                r.extend(
                    row.cells
                        .iter()
                        .enumerate()
                        .map(|(i, c)| cell_text(c, i == 0)),
                );
                r
            })
            .collect();
        let mut cpu = vec!["CPU".to_string()];
        cpu.extend((0..self.engines.len()).map(|i| {
            let c: f64 = self.rows.iter().map(|r| r.cells[i].cpu_s).sum();
            format!("{c:.0} s")
        }));
        rows.push(cpu);
        rows
    }

    /// The table as Markdown ([`Transfer::table_rows`]).
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "| target | {} |\n|---|{}\n",
            self.engines.join(" | "),
            "---|".repeat(self.engines.len())
        );
        for row in self.table_rows() {
            s.push_str(&format!("| {} |\n", row.join(" | ")));
        }
        s
    }

    /// The study a `transfer.json` in `dir` holds, if it is one.
    pub fn read(dir: &std::path::Path) -> Option<Self> {
        let text = std::fs::read_to_string(dir.join("transfer.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Writes `transfer.md`, `transfer.json` and `transfer.png`/`.svg` (the shifts, in % of the
    /// value at the spec's own engine) into `dir`.
    pub fn write(&self, dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.into(),
            source,
        })?;
        let notes: Vec<String> = self
            .rows
            .iter()
            .flat_map(|r| r.cells.iter().zip(&self.engines))
            .filter_map(|(c, e)| c.note.as_ref().map(|n| format!("- {e}: {n}")))
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let md = format!(
            "# {}: the calibrated targets at other engines\n\n{} preset, seeds {:?}; each cell \
             is the mean with its standard error over the seeds, and the shift from the \
             spec's own engine (first column).\n\n{}\n{}\n",
            self.material,
            self.fidelity.name(),
            self.seeds,
            self.markdown(),
            notes.join("\n")
        );
        let mut written = Vec::new();
        let md_path = dir.join("transfer.md");
        write_file(&md_path, &md)?;
        written.push(md_path);
        let json_path = dir.join("transfer.json");
        let json = serde_json::to_string_pretty(self).map_err(|e| Error::Invalid {
            field: "transfer".into(),
            value: "(serialising)".into(),
            allowed: e.to_string(),
        })?;
        write_file(&json_path, &json)?;
        written.push(json_path);
        written.extend(self.plot(&dir.join("transfer"))?);
        written.extend(self.add_to_report(dir)?);
        Ok(written)
    }

    /// Adds (or replaces) the transfer section of the calibration report in `dir`, if there is
    /// one: `report.md` and `report.html`.
    fn add_to_report(&self, dir: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
        let mut written = Vec::new();
        let md_path = dir.join("report.md");
        if let Ok(md) = std::fs::read_to_string(&md_path) {
            let text = crate::report::report::with_transfer_markdown(&md, self);
            write_file(&md_path, &text)?;
            written.push(md_path);
        }
        let html_path = dir.join("report.html");
        if let Ok(page) = std::fs::read_to_string(&html_path) {
            let text = crate::report::report::with_transfer_html(&page, dir, self);
            write_file(&html_path, &text)?;
            written.push(html_path);
        }
        Ok(written)
    }

    /// The shifts against the engine, in % of the value at the spec's own engine.
    fn plot(&self, stem: &std::path::Path) -> Result<Vec<std::path::PathBuf>> {
        use crate::report::plot::{Chart, Series};
        let mut chart = Chart::new(
            &format!("{}: shift from the calibrated engine", self.material),
            &format!("engine: {}", self.engines.join(" / ")),
            "shift (% of the calibrated engine's value)",
        )
        .hline(0.0, "calibrated engine");
        for (k, row) in self.rows.iter().enumerate() {
            let Some(own) = row.cells[0].value.filter(|v| *v != 0.0) else {
                continue;
            };
            let (points, errors): (Vec<_>, Vec<_>) = row
                .cells
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    c.shift
                        .map(|s| ((i as f64, 100.0 * s / own), 100.0 * c.shift_se / own.abs()))
                })
                .unzip();
            chart = chart.series(
                Series::line_points(&row.target.stage, points)
                    .error_bars(errors)
                    .color(k),
            );
        }
        chart
            .x_range(-0.5, self.engines.len() as f64 - 0.5)
            .save(stem)
    }
}

fn cell_text(c: &Cell, own: bool) -> String {
    let Some(v) = c.value else {
        return if c
            .note
            .as_deref()
            .is_some_and(|n| n.starts_with("does not hold"))
        {
            "does not hold".into()
        } else {
            format!("halted ({} of {} seeds)", c.halted, c.halted + c.seeds)
        };
    };
    let halted = if c.halted > 0 {
        format!(", {} halted", c.halted)
    } else {
        String::new()
    };
    let digits = if v.abs() >= 100.0 { 1 } else { 2 };
    let value = format!("{v:.digits$} ± {:.digits$}", c.se);
    match (own, c.shift) {
        (false, Some(s)) => format!("{value} ({s:+.digits$} ± {:.digits$}{halted})", c.shift_se),
        _ if halted.is_empty() => value,
        _ => format!("{value} ({})", &halted[2..]),
    }
}
