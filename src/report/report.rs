//! The calibration report: `report.md`, a self-contained `report.html` (plots embedded as
//! base64 data URIs) and the convergence plot `convergence.png`/`.svg`.
//!
//! Both documents say the same: the material, its targets, what was achieved (with scatter),
//! every stage's iteration table, the warnings and the total wall time. A failed calibration
//! still gets a report, marked partial, with the error at the top.
// `report::report` is the agreed path; the module is the report document, its parent all outputs.
#![allow(clippy::module_inception)]
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::calibrate::{Calibration, StageReport, Step};
use crate::error::{Error, Result};
use crate::procedures::TestKind;
use crate::report::plot::{save_stacked, Chart, Series};
use crate::report::transfer::Transfer;
pub use crate::report::transfer::{transfer_markdown, with_transfer_html, with_transfer_markdown};

/// File stem of the convergence plot inside the output directory.
pub const CONVERGENCE_STEM: &str = "convergence";

/// File name of the calibrated material inside the output directory.
pub const CALIBRATED_FILE: &str = "calibrated.toml";

/// What a calibration's output directory already holds, judged by its `calibrated.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// No `calibrated.toml` (or one demcal did not write).
    None,
    /// The outputs of a stopped calibration (`PARTIAL` in the header).
    Partial,
    /// The outputs of a calibration that ran to the end.
    Complete,
}

/// What `dir` already holds ([`Existing`]): a stopped calibration must not replace complete
/// outputs with its partial ones.
pub fn existing_outputs(dir: &Path) -> Existing {
    let Ok(bytes) = std::fs::read(dir.join(CALIBRATED_FILE)) else {
        return Existing::None;
    };
    let first = bytes.split(|&b| b == b'\n').next().unwrap_or_default();
    let first = String::from_utf8_lossy(first);
    if !first.starts_with("# Calibrated by demcal.") {
        Existing::None
    } else if first.contains("PARTIAL") {
        Existing::Partial
    } else {
        Existing::Complete
    }
}

/// Writes every output of a calibration into `dir`: `calibrated.toml` (headed by the verdict
/// per target), `report.md`, `report.html` and the convergence plot. `failure` is the error a
/// stopped calibration ended with (the report is then marked partial). Returns the files.
///
/// Each file is written to a temporary file beside it and renamed into place, so a failure
/// (a full disk, a kill) leaves the old file whole, never a part of the new one.
pub fn write_outputs(dir: &Path, cal: &Calibration, failure: Option<&str>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let toml_path = dir.join(CALIBRATED_FILE);
    let mut text = String::from("# Calibrated by demcal.");
    if let Some(err) = failure {
        let first = err.lines().next().unwrap_or("");
        let _ = write!(text, " PARTIAL: the calibration stopped: {first}");
    }
    let _ = write!(
        text,
        "\n# Holds for demcal's physics version {} (the tests' settings, contacts and rigs), \
         fidelity {}, {} order, {} round(s).\n# Per target (report.md has the detail):\n",
        crate::procedures::PHYSICS_VERSION,
        cal.fidelity.name(),
        cal.order.name(),
        cal.rounds
    );
    for [target, verdict, why] in verdict_rows(cal) {
        let _ = writeln!(
            text,
            "#   {target}: {verdict}{}",
            if why.is_empty() {
                String::new()
            } else {
                format!(" ({why})")
            }
        );
    }
    let _ = writeln!(text, "# Engine: {}.", engine_line(&cal.spec));
    text.push_str("# rapier values these DEM values map to (demcal::sim::mapping):\n");
    for line in crate::sim::mapping::describe(&cal.spec) {
        let _ = writeln!(text, "#   {line}");
    }
    text.push('\n');
    text.push_str(&cal.spec.to_toml_string()?);
    write_file(&toml_path, &text)?;
    let mut written = vec![toml_path];
    written.extend(write(dir, cal, failure)?);
    Ok(written)
}

/// The engine a calibration ran at, for a header: the spec's `[engine]` and what a user's scene
/// gets from it, or demcal's derived settings.
pub fn engine_line(spec: &crate::MaterialSpec) -> String {
    match &spec.engine {
        None => "none given: demcal's derived settings, each test its own (demcal check shows \
                 them); step a scene as the tests did"
            .into(),
        Some(e) => {
            let s = spec.scene_settings();
            format!(
                "{}; a scene steps at dt {:.6} s, {} substeps, {} PGS iterations, contacts {:.1} \
                 Hz (damping {}), prediction {:.4} m, length_unit {} m \
                 (MaterialSpec::integration_parameters)",
                e.label(),
                s.dt,
                s.substeps,
                s.pgs_iterations,
                s.contact_hz,
                s.contact_damping,
                s.prediction_distance,
                s.length_unit
            )
        }
    }
}

/// One row per target stage: the stage, "met" or "MISSED", and why it was missed.
pub fn verdict_rows(cal: &Calibration) -> Vec<[String; 3]> {
    let converged = cal.converged();
    converged
        .iter()
        .map(|(stage, &ok)| {
            let last = cal.stages.iter().rev().find(|s| &s.stage == stage);
            // Why it was missed: the last search's note (unreachable, budget spent...).
            let search = cal
                .stages
                .iter()
                .rev()
                .find(|s| &s.stage == stage && !s.recheck);
            let why = match last {
                Some(s) => {
                    let achieved = if s.achieved.is_finite() {
                        format!("{:.2} {}", s.achieved, s.unit)
                    } else {
                        "no value yet".into()
                    };
                    let mut why =
                        format!("{achieved} against {:.2} +- {:.2}", s.target, s.tolerance);
                    if let (false, Some(note)) = (ok, search.map(|s| s.note.as_str())) {
                        if let Some(line) = note.lines().next().filter(|l| !l.is_empty()) {
                            why = format!("{why}; {line}");
                        }
                    }
                    why
                }
                None => "not run: the calibration stopped before this stage".into(),
            };
            let verdict = if ok { "met" } else { "MISSED" };
            [stage.clone(), verdict.to_string(), why]
        })
        .collect()
}

/// Writes `report.md`, `report.html` and (if a stage iterated) `convergence.png`/`.svg` into
/// `dir`; `failure` marks the report partial and shows the error. Returns the files written.
pub fn write(dir: &Path, cal: &Calibration, failure: Option<&str>) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let charts = convergence_charts(cal);
    let mut png = None;
    if !charts.is_empty() {
        let stem = dir.join(CONVERGENCE_STEM);
        let files = save_stacked(&charts, &stem, 900, 300)?;
        png = files
            .iter()
            .find(|p| p.extension().is_some_and(|e| e == "png"))
            .cloned();
        written.extend(files);
    }
    let md_path = dir.join("report.md");
    let transfer = Transfer::read(dir);
    let mut md = markdown(cal, failure, png.is_some());
    if let Some(t) = &transfer {
        md.push_str(&transfer_markdown(t));
    }
    write_file(&md_path, &md)?;
    written.push(md_path);
    let png_data = match &png {
        Some(p) => Some(std::fs::read(p).map_err(|source| Error::Io {
            path: p.clone(),
            source,
        })?),
        None => None,
    };
    let html_path = dir.join("report.html");
    let mut page = html(cal, failure, png_data.as_deref());
    if let Some(t) = &transfer {
        page = with_transfer_html(&page, dir, t);
    }
    write_file(&html_path, &page)?;
    written.push(html_path);
    Ok(written)
}

/// Writes `text` to `path` atomically (a temporary file renamed into place).
pub(crate) fn write_file(path: &Path, text: &str) -> Result<()> {
    crate::calibrate::store::write_atomic(path, text.as_bytes()).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// One size's points of a round: whether small, (measurement, value), error bars, and
/// (measurement, parameter).
type SizeSeries = (bool, Vec<(f64, f64)>, Vec<f64>, Vec<(f64, f64)>);

/// Two charts per iterative stage: measured value (with the target band) and parameter, both
/// against iteration.
pub fn convergence_charts(cal: &Calibration) -> Vec<Chart> {
    let mut names: Vec<&str> = Vec::new();
    for st in &cal.stages {
        if !names.contains(&st.stage.as_str()) {
            names.push(&st.stage);
        }
    }
    let mut charts = Vec::new();
    for name in &names {
        let runs: Vec<&StageReport> = cal.stages.iter().filter(|s| s.stage == *name).collect();
        let Some(first) = runs.first() else { continue };
        // Every measurement in order, numbered across the rounds; one series per round.
        let mut k = 0usize;
        let mut measured = Chart::new(
            &format!("{name}: measured (bars: {})", bar_kinds(&runs)),
            "measurement",
            &format!("measured ({})", first.unit),
        )
        .hband(
            first.target - first.tolerance,
            first.target + first.tolerance,
            &format!("target +- {:.2}", first.tolerance),
        )
        .hline(first.target, &format!("target {:.2}", first.target));
        let mut parameter = Chart::new(
            &format!("{name}: parameter"),
            "measurement",
            &short_param(first),
        );
        let mut rounds: Vec<usize> = runs.iter().map(|s| s.round).collect();
        rounds.dedup();
        for (j, round) in rounds.iter().enumerate() {
            let steps: Vec<(&StageReport, &Step)> = runs
                .iter()
                .filter(|s| s.round == *round)
                .flat_map(|s| s.steps.iter().map(move |p| (*s, p)))
                .collect();
            // The repose stage's small search heaps get a series of their own: they steer,
            // the preset's heaps give the value.
            let mut by_size: Vec<SizeSeries> = Vec::new();
            for (st, step) in steps {
                let small = step.size != 1.0;
                if by_size.iter().all(|b| b.0 != small) {
                    by_size.push((small, Vec::new(), Vec::new(), Vec::new()));
                }
                if let Some(b) = by_size.iter_mut().find(|b| b.0 == small) {
                    b.1.push((k as f64, step.value));
                    b.2.push(uncertainty(st.test, step).0);
                    b.3.push((k as f64, step.parameter));
                }
                k += 1;
            }
            let sized = by_size.len() > 1;
            for (i, (small, pts, errs, params)) in by_size.into_iter().enumerate() {
                let mut label = if rounds.len() > 1 {
                    format!("round {round}")
                } else {
                    "measured".into()
                };
                if sized {
                    let heaps = if small { "small heaps" } else { "preset heaps" };
                    label = format!("{label}, {heaps}");
                }
                let color = j + i * rounds.len();
                measured = measured.series(
                    Series::line_points(&label, pts)
                        .error_bars(errs)
                        .color(color),
                );
                parameter = parameter.series(Series::line_points(&label, params).color(color));
            }
            // The volume stage's one-shot scaling: the density chosen, never simulated (the
            // bulk density is the packing fraction times it).
            let scalings: Vec<&StageReport> = runs
                .iter()
                .filter(|s| s.round == *round && s.test == TestKind::Volume && !s.recheck)
                .filter(|s| s.result.is_finite())
                .copied()
                .collect();
            for st in scalings {
                let label = format!("scaled once (round {round})");
                let color = j + 2 * rounds.len();
                measured = measured.series(
                    Series::line_points(&label, vec![(k as f64, st.achieved)])
                        .error_bars(vec![st.scatter])
                        .color(color),
                );
                parameter = parameter
                    .series(Series::line_points(&label, vec![(k as f64, st.result)]).color(color));
                k += 1;
            }
        }
        let span = (k as f64 - 0.8).max(1.2);
        charts.push(measured.x_range(-0.2, span));
        charts.push(parameter.x_range(-0.2, span));
    }
    charts
}

/// The kinds of uncertainty a stage's error bars show, e.g. "seed SE" or "sector SD".
fn bar_kinds(runs: &[&StageReport]) -> String {
    let mut kinds: Vec<&str> = Vec::new();
    for st in runs {
        for step in &st.steps {
            let k = uncertainty(st.test, step).1;
            if !kinds.contains(&k) {
                kinds.push(k);
            }
        }
    }
    kinds.join(", ")
}

/// A step's uncertainty and what kind it is: the standard error over its seeds when it has
/// several, else the one simulation's own spread, which is not a seed error (the repose pile's
/// scatter over its sectors, the slide's sampling step of the tipping angle).
pub fn uncertainty(test: TestKind, step: &Step) -> (f64, &'static str) {
    if let Some(se) = step.standard_error() {
        return (se, "seed SE");
    }
    let kind = match test {
        TestKind::Slide => "sampling step",
        TestKind::Repose | TestKind::Drum => "sector SD",
        TestKind::Shear => "fit SE",
        TestKind::Volume => "one seed",
    };
    (step.scatter, kind)
}

fn short_param(st: &StageReport) -> String {
    st.parameter
        .split_whitespace()
        .next()
        .unwrap_or("parameter")
        .to_string()
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// Rows (quantity, target, achieved, scatter, unit) of the summary table.
fn summary_rows(cal: &Calibration) -> Vec<[String; 5]> {
    let t = &cal.spec.targets;
    // The last report of a stage holds the final verdict (a stage-loop re-check, say).
    let stage = |name: &str| cal.stages.iter().rev().find(|s| s.stage == name);
    let scatter = |name: &str| {
        let chosen = stage(name)
            .filter(|s| s.achieved.is_finite())
            .and_then(|s| {
                // The volume stage judges its points by the packing fraction of all its fills.
                if s.test == TestKind::Volume && !s.recheck && s.scatter.is_finite() {
                    return Some((s.scatter, "pooled SE"));
                }
                let step = s
                    .steps
                    .iter()
                    .find(|p| p.parameter == s.result && p.size == 1.0)
                    .or(s.steps.last())?;
                Some(uncertainty(s.test, step))
            });
        match chosen {
            Some((u, kind)) if u.is_finite() => format!("{u:.2} ({kind})"),
            _ => "-".into(),
        }
    };
    let mut rows = Vec::new();
    if let Some(b) = t.bulk_density {
        rows.push([
            "bulk density".into(),
            format!("{b:.1}"),
            fmt_opt(cal.achieved.bulk_density, 1),
            scatter("volume"),
            "kg/m^3".into(),
        ]);
    }
    for (s, a) in &t.slide_angle {
        rows.push([
            format!("slide angle on {s}"),
            format!("{a:.2}"),
            fmt_opt(cal.achieved.slide_angle.get(s).copied(), 2),
            scatter(&format!("slide:{s}")),
            "deg".into(),
        ]);
    }
    if let Some(a) = t.angle_of_repose {
        rows.push([
            "angle of repose".into(),
            format!("{a:.2}"),
            fmt_opt(cal.achieved.angle_of_repose, 2),
            scatter("repose"),
            "deg".into(),
        ]);
    }
    if let Some(a) = t.dynamic_angle {
        rows.push([
            "dynamic angle (drum)".into(),
            format!("{a:.2}"),
            fmt_opt(cal.achieved.dynamic_angle, 2),
            scatter("drum"),
            "deg".into(),
        ]);
    }
    if let Some(a) = t.internal_friction_angle {
        rows.push([
            "internal friction angle (shear cell)".into(),
            format!("{a:.2}"),
            fmt_opt(cal.achieved.internal_friction_angle, 2),
            scatter("shear"),
            "deg".into(),
        ]);
    }
    rows
}

/// Rows (parameter, initial, calibrated) of the parameter table.
fn parameter_rows(cal: &Calibration) -> Vec<[String; 3]> {
    let (a, b) = (&cal.initial, &cal.spec);
    let mut rows = vec![
        [
            "particle.density".to_string(),
            format!("{:.2}", a.particle.density),
            format!("{:.2}", b.particle.density),
        ],
        [
            "particle.friction".to_string(),
            format!("{:.4}", a.particle.friction),
            format!("{:.4}", b.particle.friction),
        ],
        [
            "particle.rolling_friction".to_string(),
            format!("{:.4}", a.particle.rolling_friction),
            format!("{:.4}", b.particle.rolling_friction),
        ],
    ];
    for (name, s) in &b.surfaces {
        let s0 = a.surfaces.get(name);
        rows.push([
            format!("surfaces.{name}.friction"),
            fmt_opt(s0.map(|s| s.friction), 4),
            format!("{:.4}", s.friction),
        ]);
        rows.push([
            format!("surfaces.{name}.rolling_friction"),
            fmt_opt(s0.map(|s| s.rolling_friction), 4),
            format!("{:.4}", s.rolling_friction),
        ]);
    }
    rows
}

/// Rows of one stage's iteration table.
fn step_rows(st: &StageReport) -> Vec<[String; 8]> {
    st.steps
        .iter()
        .map(|s| {
            let seeds: Vec<String> = s.seeds.iter().map(u64::to_string).collect();
            [
                if s.size == 1.0 {
                    s.iteration.to_string()
                } else {
                    format!("{} (heap x{})", s.iteration, s.size)
                },
                format!("{:.5}", s.parameter),
                format!("{:.3}", s.value),
                {
                    let (u, kind) = uncertainty(st.test, s);
                    format!("{u:.3} ({kind})")
                },
                format!("{:+.3}", s.value - st.target),
                format!("{:.1}", s.wall_s),
                // Records written before the CPU time was kept carry none.
                if s.cpu_s > 0.0 {
                    format!("{:.1}", s.cpu_s)
                } else {
                    "-".into()
                },
                format!(
                    "{}{}{}",
                    seeds.join(" "),
                    if s.resumed > 0 {
                        format!(" ({} resumed)", s.resumed)
                    } else {
                        String::new()
                    },
                    if s.failed_inside > 0 {
                        format!("; {} failed inside the bulk", s.failed_inside)
                    } else {
                        String::new()
                    }
                ),
            ]
        })
        .collect()
}

/// The order the stages ran in and why, and how many rounds the stage loop took.
fn order_lines(cal: &Calibration) -> Vec<String> {
    let mut lines = cal.order_reasons.clone();
    lines.push(format!(
        "{} round(s) of the stage loop{}",
        cal.rounds,
        if cal.rounds == 1 {
            ": no stage's inputs changed after it ran"
        } else {
            ""
        }
    ));
    lines
}

const COST_HEADER: [&str; 6] = [
    "stage",
    "round",
    "points",
    "simulations",
    "at the preset's size",
    "CPU s",
];

/// What the scaling table is ([`crate::calibrate::scaling`]).
pub fn scaling_note(cal: &Calibration) -> String {
    let widest = cal.batches.iter().map(Vec::len).max().unwrap_or(0);
    format!(
        "This calibration's {} batches (a point's seeds, or the extra seeds it asked for), \
         replayed on more task slots (nodes x cores): a batch runs at once, the next waits for \
         it. The widest batch holds {widest} simulation(s), so more slots than that change \
         nothing; more `--seeds` a point widen the batches. Slurm adds {:.1} s an array (the \
         one-node cluster's dispatch; a busy site's queue adds its own).",
        cal.batches.len(),
        crate::calibrate::scaling::SLURM_LATENCY_S
    )
}

/// The scaling table's rows: slots, wall time locally and on Slurm.
fn scaling_rows(cal: &Calibration) -> Vec<[String; 3]> {
    crate::calibrate::scaling::table(&cal.batches)
        .iter()
        .map(|r| {
            [
                r.slots.to_string(),
                duration(r.wall_s),
                duration(r.wall_slurm_s),
            ]
        })
        .collect()
}

/// Seconds as `42 s`, `12.5 min` or `3.1 h`.
pub fn duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// One row per stage run: its points, simulations and CPU, then the total.
fn cost_rows(cal: &Calibration) -> Vec<[String; 6]> {
    let costs = cal.stage_costs();
    let mut rows: Vec<[String; 6]> = costs
        .iter()
        .map(|c| {
            [
                c.stage.clone(),
                format!("{}{}", c.round, if c.recheck { " (re-check)" } else { "" }),
                c.points.to_string(),
                c.simulations.to_string(),
                c.preset_simulations.to_string(),
                format!("{:.0}", c.cpu_s),
            ]
        })
        .collect();
    rows.push([
        "total".into(),
        String::new(),
        costs.iter().map(|c| c.points).sum::<usize>().to_string(),
        costs
            .iter()
            .map(|c| c.simulations)
            .sum::<usize>()
            .to_string(),
        costs
            .iter()
            .map(|c| c.preset_simulations)
            .sum::<usize>()
            .to_string(),
        format!("{:.0}", costs.iter().map(|c| c.cpu_s).sum::<f64>()),
    ]);
    rows
}

const STEP_HEADER: [&str; 8] = [
    "#",
    "parameter",
    "measured",
    "uncertainty",
    "measured - target",
    "wall s",
    "CPU s",
    "seeds",
];

fn stage_title(st: &StageReport) -> String {
    format!(
        "{}: {} -> target {:.2} +- {:.2} {}",
        st.stage, st.parameter, st.target, st.tolerance, st.unit
    )
}

fn stage_summary(st: &StageReport) -> String {
    if st.result.is_finite() {
        format!(
            "{} {}; chosen {:.5} -> {:.3} +- {:.3} {}. {}",
            if st.converged {
                "Within tolerance"
            } else {
                "NOT within tolerance"
            },
            format_args!("after {} step(s)", st.steps.len()),
            st.result,
            st.achieved,
            st.scatter,
            st.unit,
            st.note
        )
    } else {
        format!("Failed after {} step(s): {}", st.steps.len(), st.note)
    }
}

fn md_table<const N: usize>(out: &mut String, header: [&str; N], rows: &[[String; N]]) {
    let _ = writeln!(out, "| {} |", header.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(N));
    for r in rows {
        let _ = writeln!(out, "| {} |", r.join(" | "));
    }
    out.push('\n');
}

/// The markdown report.
pub fn markdown(cal: &Calibration, failure: Option<&str>, has_plot: bool) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "# Calibration report: {}\n", cal.spec.name);
    if let Some(err) = failure {
        let _ = writeln!(
            o,
            "**PARTIAL REPORT: calibration stopped with an error.**\n\n```text\n{err}\n```\n"
        );
    }
    let _ = writeln!(o, "## Verdict\n");
    md_table(&mut o, ["target", "verdict", "detail"], &verdict_rows(cal));
    let _ = writeln!(
        o,
        "Fidelity `{}`, seeds {:?} per step; {} simulation(s) run, {} resumed from \
         `evaluations.jsonl`; total wall time {:.1} s, {:.1} s of CPU in the simulations run.\n",
        cal.fidelity.name(),
        cal.seeds,
        cal.evaluations,
        cal.resumed,
        cal.wall_s,
        cal.cpu_s
    );
    let _ = writeln!(o, "Engine: {}.\n", engine_line(&cal.spec));
    let _ = writeln!(o, "## Order and cost\n");
    for line in order_lines(cal) {
        let _ = writeln!(o, "- {line}");
    }
    let _ = writeln!(o);
    md_table(&mut o, COST_HEADER, &cost_rows(cal));
    let _ = writeln!(o, "## Wall time against task slots\n");
    let _ = writeln!(o, "{}\n", scaling_note(cal));
    md_table(
        &mut o,
        ["task slots", "wall time, local", "wall time, Slurm"],
        &scaling_rows(cal),
    );
    let _ = writeln!(o, "## Targets and achieved values\n");
    md_table(
        &mut o,
        ["quantity", "target", "achieved", "uncertainty", "unit"],
        &summary_rows(cal),
    );
    let _ = writeln!(o, "## Parameters\n");
    md_table(
        &mut o,
        ["parameter", "initial", "calibrated"],
        &parameter_rows(cal),
    );
    let _ = writeln!(o, "## Stages\n");
    for st in &cal.stages {
        let _ = writeln!(o, "### {}\n", stage_title(st));
        md_table(&mut o, STEP_HEADER, &step_rows(st));
        let _ = writeln!(o, "{}\n", stage_summary(st));
    }
    if has_plot {
        let _ = writeln!(o, "![convergence](convergence.png)\n");
    }
    let finals = final_pictures(cal);
    if !finals.is_empty() {
        let _ = writeln!(o, "## Final simulation of each stage\n");
        for (stage, pics) in &finals {
            let _ = writeln!(o, "### {stage}\n");
            for p in pics {
                let shown = dir_relative(p);
                let _ = writeln!(o, "![{stage}]({shown})");
            }
            let _ = writeln!(o);
        }
    }
    let _ = writeln!(o, "## Warnings\n");
    if cal.warnings.is_empty() {
        let _ = writeln!(o, "None.\n");
    }
    for w in &cal.warnings {
        let _ = writeln!(o, "- {w}");
    }
    o
}

pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn html_table<const N: usize>(out: &mut String, header: [&str; N], rows: &[[String; N]]) {
    out.push_str("<table><thead><tr>");
    for h in header {
        let _ = write!(out, "<th>{}</th>", esc(h));
    }
    out.push_str("</tr></thead><tbody>\n");
    for r in rows {
        out.push_str("<tr>");
        for c in r {
            let _ = write!(out, "<td>{}</td>", esc(c));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table>\n");
}

/// The self-contained HTML report; `png` is embedded as a data URI.
pub fn html(cal: &Calibration, failure: Option<&str>, png: Option<&[u8]>) -> String {
    let mut o = String::new();
    let title = format!("Calibration report: {}", cal.spec.name);
    let _ = write!(
        o,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n\
         <style>body{{font-family:sans-serif;max-width:62em;margin:2em auto;padding:0 1em}}\
         table{{border-collapse:collapse;margin:0.5em 0 1em}}td,th{{border:1px solid #bbb;\
         padding:0.2em 0.6em;text-align:right}}th{{background:#eee}}.err{{background:#fdd;\
         padding:0.5em 1em;border:1px solid #c66}}img{{max-width:100%}}</style></head><body>\n\
         <h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    if let Some(err) = failure {
        let _ = writeln!(
            o,
            "<div class=\"err\"><b>Partial report: calibration stopped with an error.</b>\
             <pre>{}</pre></div>",
            esc(err)
        );
    }
    o.push_str("<h2>Verdict</h2>\n");
    html_table(&mut o, ["target", "verdict", "detail"], &verdict_rows(cal));
    let _ = writeln!(
        o,
        "<p>Fidelity <code>{}</code>, seeds {:?} per step; {} simulation(s) run, {} resumed from \
         <code>evaluations.jsonl</code>; total wall time {:.1} s, {:.1} s of CPU in the simulations run.</p>",
        cal.fidelity.name(),
        cal.seeds,
        cal.evaluations,
        cal.resumed,
        cal.wall_s,
        cal.cpu_s
    );
    let _ = writeln!(o, "<p>Engine: {}.</p>", esc(&engine_line(&cal.spec)));
    o.push_str("<h2>Order and cost</h2>\n<ul>\n");
    for line in order_lines(cal) {
        let _ = writeln!(o, "<li>{}</li>", esc(&line));
    }
    o.push_str("</ul>\n");
    html_table(&mut o, COST_HEADER, &cost_rows(cal));
    o.push_str("<h2>Targets and achieved values</h2>\n");
    html_table(
        &mut o,
        ["quantity", "target", "achieved", "uncertainty", "unit"],
        &summary_rows(cal),
    );
    o.push_str("<h2>Parameters</h2>\n");
    html_table(
        &mut o,
        ["parameter", "initial", "calibrated"],
        &parameter_rows(cal),
    );
    o.push_str("<h2>Stages</h2>\n");
    for st in &cal.stages {
        let _ = writeln!(o, "<h3>{}</h3>", esc(&stage_title(st)));
        html_table(&mut o, STEP_HEADER, &step_rows(st));
        let _ = writeln!(o, "<p>{}</p>", esc(&stage_summary(st)));
    }
    if let Some(png) = png {
        let _ = writeln!(
            o,
            "<h2>Convergence</h2>\n<img alt=\"convergence\" src=\"data:image/png;base64,{}\">",
            base64(png)
        );
    }
    let finals = final_pictures(cal);
    if !finals.is_empty() {
        o.push_str("<h2>Final simulation of each stage</h2>\n");
        for (stage, pics) in &finals {
            let _ = writeln!(o, "<h3>{}</h3>", esc(stage));
            for p in pics {
                if let Ok(data) = std::fs::read(p) {
                    let _ = writeln!(
                        o,
                        "<img alt=\"{}\" src=\"data:image/png;base64,{}\">",
                        esc(stage),
                        base64(&data)
                    );
                }
            }
        }
    }
    o.push_str("<h2>Warnings</h2>\n");
    if cal.warnings.is_empty() {
        o.push_str("<p>None.</p>\n");
    } else {
        o.push_str("<ul>\n");
        for w in &cal.warnings {
            let _ = writeln!(o, "<li>{}</li>", esc(w));
        }
        o.push_str("</ul>\n");
    }
    o.push_str("</body></html>\n");
    o
}

/// Per stage, the pictures of the simulation at its final parameters (the chosen step of the
/// last search, or its re-check): pile side view and profile, chute at onset, filled box.
fn final_pictures(cal: &Calibration) -> Vec<(String, Vec<std::path::PathBuf>)> {
    let converged = cal.converged();
    converged
        .keys()
        .filter_map(|stage| {
            let pics = cal
                .stages
                .iter()
                .rev()
                .filter(|s| &s.stage == stage)
                .filter_map(|s| {
                    // The point chosen; the volume stage's scaled density was never simulated,
                    // so its picture is of the fills it scaled from.
                    let chosen = s
                        .steps
                        .iter()
                        .find(|p| p.parameter == s.result && p.size == 1.0);
                    chosen.or(s.steps.last()).map(|p| p.plots.clone())
                })
                .find(|p| !p.is_empty())?;
            Some((stage.clone(), pics))
        })
        .collect()
}

/// A picture path as the report (in the output directory) links it: from `runs/` on.
fn dir_relative(p: &std::path::Path) -> String {
    let text = p.display().to_string();
    match text.find("runs/") {
        Some(i) => text[i..].to_string(),
        None => text,
    }
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(data: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if i <= chunk.len() {
                out.push(ALPHABET[((n >> shift) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (inp, exp) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(inp.as_bytes()), exp);
        }
    }
}
