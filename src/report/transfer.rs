//! A transfer study's results: the table of each calibrated target at each engine, its files
//! (`transfer.md`, `transfer.json`, `transfer.png`) and its section in a calibration's report.
//! [`crate::transfer`] runs the study.
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::procedures::{Fidelity, TestKind};
use crate::report::report::{base64, esc, write_file};
use crate::sim::engine::EngineSpec;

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
            let text = with_transfer_markdown(&md, self);
            write_file(&md_path, &text)?;
            written.push(md_path);
        }
        let html_path = dir.join("report.html");
        if let Ok(page) = std::fs::read_to_string(&html_path) {
            let text = with_transfer_html(&page, dir, self);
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

/// Heads the engine-transfer section of a report (`demcal transfer --out` a calibration's
/// directory adds it; a later report keeps it while `transfer.json` is there).
const TRANSFER_HEADING: &str = "Engine transfer";

/// The engine-transfer section of `report.md`.
pub fn transfer_markdown(t: &Transfer) -> String {
    format!(
        "\n## {TRANSFER_HEADING}\n\nThe calibrated targets rerun at other engines ({} preset, \
         seeds {:?}): each cell is the mean with its standard error, and the shift from the \
         calibrated engine (first column). `transfer.json` has every figure.\n\n{}\n\
         ![shift from the calibrated engine](transfer.png)\n",
        t.fidelity.name(),
        t.seeds,
        t.markdown()
    )
}

/// `md` (a report's Markdown) with its engine-transfer section replaced by `t`'s.
pub fn with_transfer_markdown(md: &str, t: &Transfer) -> String {
    let heading = format!("\n## {TRANSFER_HEADING}\n");
    let kept = md.find(&heading).map_or(md, |i| &md[..i]);
    format!("{kept}{}", transfer_markdown(t))
}

/// `page` (a report's HTML) with its engine-transfer section replaced by `t`'s, the plot
/// embedded from `dir/transfer.png` when it is there.
pub fn with_transfer_html(page: &str, dir: &Path, t: &Transfer) -> String {
    let start = format!("<h2>{TRANSFER_HEADING}</h2>");
    let body_end = page.rfind("</body>").unwrap_or(page.len());
    let cut = page[..body_end].find(&start).unwrap_or(body_end);
    let mut o = page[..cut].to_string();
    let _ = writeln!(
        o,
        "{start}\n<p>The calibrated targets rerun at other engines ({} preset, seeds {:?}): \
         each cell is the mean with its standard error, and the shift from the calibrated \
         engine (first column).</p>",
        t.fidelity.name(),
        t.seeds
    );
    let mut header = vec!["target".to_string()];
    header.extend(t.engines.iter().cloned());
    o.push_str("<table><tr>");
    for h in &header {
        let _ = write!(o, "<th>{}</th>", esc(h));
    }
    o.push_str("</tr>\n");
    for row in t.table_rows() {
        o.push_str("<tr>");
        for c in row {
            let _ = write!(o, "<td>{}</td>", esc(&c));
        }
        o.push_str("</tr>\n");
    }
    o.push_str("</table>\n");
    if let Ok(png) = std::fs::read(dir.join("transfer.png")) {
        let _ = writeln!(
            o,
            "<img alt=\"shift from the calibrated engine\" src=\"data:image/png;base64,{}\">",
            base64(&png)
        );
    }
    o.push_str("</body></html>\n");
    o
}
