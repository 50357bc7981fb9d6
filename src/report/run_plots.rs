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
            let get = |k: &str| {
                t.series
                    .iter()
                    .find(|(n, _)| n == k)
                    .map(|(_, p)| p.clone())
                    .unwrap_or_default()
            };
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
            files.extend(c.save(&dir.join(format!("{name}_profile")))?);
        }
        TestKind::Drum => {}
        TestKind::Shear => {}
    }
    if !t.side_view.is_empty() {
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
