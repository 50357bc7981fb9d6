//! The plots of one test run, drawn from its [`Trace`](crate::procedures::Trace).
use super::plot::{Chart, Series, SideView};
use crate::error::Result;
use crate::procedures::{Measurement, TestKind};
use std::path::{Path, PathBuf};

/// Writes the plots of `m` into `dir` (PNG and SVG each); returns the files written.
pub fn write_run_plots(m: &Measurement, dir: &Path) -> Result<Vec<PathBuf>> {
    let name = m.test.name();
    let mut files = Vec::new();
    let t = &m.trace;
    let get = |k: &str| named_series(t, k);
    match m.test {
        TestKind::Volume => {
            let mut c = Chart::new(
                "Volume test: bulk density",
                "time [s]",
                "mass inside / box volume [kg/m^3]",
            );
            for (i, (label, pts)) in t.series.iter().enumerate() {
                c = c.series(Series::line(label, pts.clone()).color(i));
            }
            c = c.hline(m.value, &format!("final {:.0} kg/m^3", m.value));
            files.extend(c.save(&dir.join(format!("{name}_density")))?);
        }
        TestKind::Slide => {
            let mut angle = Chart::new("Surface friction test", "time [s]", "chute angle [deg]")
                .series(Series::line("chute angle", get("chute angle")).color(0));
            let mut disp = Chart::new(
                "Bulk displacement along the chute",
                "time [s]",
                "median displacement [diameters]",
            )
            .series(Series::line("median", get("median displacement")).color(1))
            .series(Series::line("fastest 5 %", get("p95 displacement")).color(2));
            if let Some(te) = t.event_time {
                let label = format!("onset {:.1} deg", m.value);
                angle = angle.vline(te, &label);
                disp = disp.vline(te, &label);
            }
            files.extend(super::plot::save_stacked(
                &[angle, disp],
                &dir.join(format!("{name}_onset")),
                1000,
                420,
            )?);
        }
        TestKind::Repose => {
            let mut c = Chart::new(
                "Pile profile",
                "distance from axis [m]",
                "surface height [m]",
            )
            .series(Series::points("top of pile (sector bins)", t.profile.clone()).color(0));
            if let Some(f) = &t.fit {
                c = c.series(Series::line(&f.label, vec![f.a, f.b]).color(1).highlight());
            }
            // The rig (base and rim, pour region, funnel or cylinder) on the same axes: the
            // part of each outline right of the axis.
            for (i, (label, line)) in t.outlines.iter().enumerate() {
                let half = right_half(line);
                if half.iter().any(|p| p.0.is_finite()) {
                    c = c.series(Series::line(label, half).color(3 + i));
                }
            }
            files.extend(c.save(&dir.join(format!("{name}_profile")))?);
        }
        TestKind::Drum => {
            // The angle against time: the transient, the steady flow and its mean +- scatter.
            let mut c = Chart::new(
                "Rotating drum: angle of the free surface",
                "time [s]",
                "surface angle [deg]",
            )
            .series(Series::line_points("fitted surface", get("dynamic angle")).color(0))
            .series(Series::line("from the bed's centroid", get("centroid angle")).color(2))
            .hband(
                m.value - m.scatter,
                m.value + m.scatter,
                &format!("mean +- scatter ({:.1} deg)", m.scatter),
            )
            .hline(m.value, &format!("dynamic angle {:.1} deg", m.value));
            if let Some(te) = t.event_time {
                c = c.vline(te, "steady flow");
            }
            files.extend(c.save(&dir.join(format!("{name}_angle")))?);
            // The cross-section looking along the axis, with the last fitted surface line.
            let mut v = SideView::new("Rotating drum: cross-section (looking along the axis)")
                .particles(t.side_view.clone());
            for (label, line) in &t.outlines {
                v = v.outline(line.clone(), label);
            }
            if let Some(f) = &t.fit {
                v = v.fit_line(f.a, f.b, &f.label);
            }
            files.extend(v.save(&dir.join(format!("{name}_section")))?);
        }
        TestKind::Shear => {
            // Shear force against displacement, one curve per normal load (m -> mm).
            let mut force = Chart::new(
                "Jenike shear cell: shear force against displacement",
                "shear displacement [mm]",
                "shear force on the base [N]",
            );
            let curves = t
                .series
                .iter()
                .filter_map(|(n, p)| n.strip_prefix("shear force @ ").map(|load| (load, p)));
            for (i, (load, pts)) in curves.enumerate() {
                let mm: Vec<(f64, f64)> = pts.iter().map(|&(s, f)| (1e3 * s, f)).collect();
                force = force.series(Series::line(&format!("normal load {load}"), mm).color(i));
            }
            files.extend(force.save(&dir.join(format!("{name}_force")))?);
            // The yield locus: steady (sigma, tau) per load and the least-squares line (Pa -> kPa).
            let kpa = |p: &(f64, f64)| (1e-3 * p.0, 1e-3 * p.1);
            let locus: Vec<(f64, f64)> = t
                .series
                .iter()
                .find(|(n, _)| n == "yield locus")
                .map(|(_, p)| p.iter().map(kpa).collect())
                .unwrap_or_default();
            let s_max = locus.iter().map(|p| p.0).fold(0.0, f64::max);
            let t_max = locus.iter().map(|p| p.1).fold(0.0, f64::max);
            let mut c = Chart::new(
                "Yield locus",
                "normal stress on the shear plane [kPa]",
                "steady shear stress [kPa]",
            )
            .series(Series::points("steady shear, one run per load", locus).color(0));
            let mut t_min = 0.0f64;
            if let Some(f) = &t.fit {
                let line = vec![kpa(&f.a), kpa(&f.b)];
                t_min = t_min.min(line[0].1);
                c = c.series(Series::line(&f.label, line).color(1).highlight());
            }
            if s_max > 0.0 && t_max > 0.0 {
                c = c
                    .x_range(0.0, 1.15 * s_max)
                    .y_range(t_min - 0.05 * t_max, 1.15 * t_max);
            }
            files.extend(c.save(&dir.join(format!("{name}_locus")))?);
        }
    }
    // The drum drew its own cross-section above.
    if !t.side_view.is_empty() && m.test != TestKind::Drum {
        let mut v = SideView::new(&format!("{}: side view (slab through the centre)", name))
            .particles(t.side_view.clone());
        for (label, line) in &t.outlines {
            v = v.outline(line.clone(), label);
        }
        if let (TestKind::Repose, Some(f)) = (m.test, &t.fit) {
            v = v.fit_line(f.a, f.b, &f.label);
        }
        files.extend(v.save(&dir.join(format!("{name}_side")))?);
    }
    Ok(files)
}

/// The trace's time series called `name` (empty if the test did not record it).
fn named_series(t: &crate::procedures::Trace, name: &str) -> Vec<(f64, f64)> {
    t.series
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, p)| p.clone())
        .unwrap_or_default()
}

/// The part of a side-view polyline at `x >= 0`, as a line broken (NaN) where it leaves that
/// half; a segment crossing the axis is cut at it.
fn right_half(line: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let gap = (f64::NAN, f64::NAN);
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, &p) in line.iter().enumerate() {
        if i > 0 {
            let q = line[i - 1];
            if (q.0 < 0.0) != (p.0 < 0.0) {
                let s = q.0 / (q.0 - p.0);
                let cut = (0.0, q.1 + s * (p.1 - q.1));
                if p.0 < 0.0 {
                    out.push(cut);
                    out.push(gap);
                } else {
                    out.push(cut);
                }
            }
        }
        if p.0 >= 0.0 {
            out.push(p);
        } else if out.last().is_some_and(|l| l.0.is_finite()) {
            out.push(gap);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::right_half;

    #[test]
    fn right_half_cuts_at_the_axis() {
        // A disc with a rim: from the axis out to the rim and up it.
        let base = right_half(&[(-2.0, 1.0), (-2.0, 0.0), (2.0, 0.0), (2.0, 1.0)]);
        assert_eq!(base, vec![(0.0, 0.0), (2.0, 0.0), (2.0, 1.0)]);
        // A line wholly left of the axis leaves nothing drawable.
        assert!(right_half(&[(-1.0, 0.0), (-1.0, 2.0)])
            .iter()
            .all(|p| p.0.is_nan()));
        // A closed box around the axis: two cuts, one gap between the halves.
        let rect = right_half(&[(-1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 1.0)]);
        assert_eq!(rect.first(), Some(&(0.0, 0.0)));
        assert_eq!(rect.get(3), Some(&(0.0, 1.0)));
    }
}
