//! Integration tests for `demcal::report::plot`: every figure is written as PNG and SVG.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use demcal::report::plot::{save_stacked, Chart, Series, SideView};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// A fresh directory under the system temp dir, unique per test and per run; removed when
/// dropped unless `DEMCAL_KEEP_PLOTS` is set (then its path is printed, to look at the images).
struct OutDir(PathBuf);

impl OutDir {
    fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if std::env::var_os("DEMCAL_KEEP_PLOTS").is_some() {
            eprintln!("plots kept in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn out_dir(name: &str) -> OutDir {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    OutDir(std::env::temp_dir().join(format!(
        "demcal-plots-{}-{nanos}-{n}-{name}",
        std::process::id()
    )))
}

/// Checks the two returned paths and returns (png size, svg text).
fn check_pair(paths: &[PathBuf], stem: &Path) -> (u64, String) {
    assert_eq!(paths.len(), 2, "expected a PNG and an SVG: {paths:?}");
    let png = paths
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .expect("a .png path");
    let svg = paths
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "svg"))
        .expect("an .svg path");
    assert_eq!(png.with_extension(""), stem);
    assert_eq!(svg.with_extension(""), stem);
    let bytes = std::fs::read(png).expect("read png");
    assert!(bytes.starts_with(&PNG_SIGNATURE), "{png:?} is not a PNG");
    let text = std::fs::read_to_string(svg).expect("read svg");
    assert!(text.contains("<svg"), "{svg:?} is not an SVG");
    (bytes.len() as u64, text)
}

fn wave(n: usize, phase: f64) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.01;
            (t, 30.0 + 5.0 * (6.0 * t + phase).sin())
        })
        .collect()
}

#[test]
fn chart_with_series_band_and_vline() {
    let dir = out_dir("chart");
    let stem = dir.join("repose_angle");
    let chart = Chart::new("Angle of repose", "time [s]", "angle [deg]")
        .series(Series::line("left flank", wave(200, 0.0)))
        .series(Series::line_points("right flank", wave(40, 1.0)).color(1))
        .hband(29.0, 33.0, "target 31 ± 2 deg")
        .hline(31.0, "target")
        .vline(1.2, "onset 1.20 s")
        .annotate(0.5, 34.0, "peak");
    let paths = chart.save(&stem).expect("save chart");
    let (png_size, svg) = check_pair(&paths, &stem);
    assert!(png_size > 5_000, "PNG suspiciously small: {png_size} bytes");
    for text in [
        "Angle of repose",
        "left flank",
        "right flank",
        "onset 1.20 s",
    ] {
        assert!(svg.contains(text), "SVG lacks {text:?}");
    }

    // The same chart without data must give a different (smaller) image: data is really drawn.
    let empty_stem = dir.join("empty");
    let empty = Chart::new("Angle of repose", "time [s]", "angle [deg]")
        .x_range(0.0, 2.0)
        .y_range(24.0, 36.0);
    let (empty_size, _) = check_pair(&empty.save(&empty_stem).expect("save empty"), &empty_stem);
    assert_ne!(empty_size, png_size);
}

#[test]
fn log_x_chart() {
    let dir = out_dir("log");
    let stem = dir.join("pareto");
    let front: Vec<(f64, f64)> = [(0.5, 9.0), (2.0, 4.0), (12.0, 2.0), (300.0, 0.8)].to_vec();
    let cloud: Vec<(f64, f64)> = (1..60)
        .map(|i| {
            let t = 0.3 * 1.12f64.powi(i);
            (t, 10.0 / t.sqrt() + (i % 7) as f64 * 0.6)
        })
        .collect();
    let chart = Chart::new("Accuracy against wall time", "wall time [s]", "error [%]")
        .log_x(true)
        .series(Series::points("all runs", cloud))
        .series(Series::line_points("Pareto front", front).highlight())
        .annotate(0.5, 9.0, "fast")
        .annotate(300.0, 0.8, "fine")
        .series(Series::points("", vec![(-1.0, 3.0), (f64::NAN, 2.0)]));
    let paths = chart.save(&stem).expect("save log chart");
    let (size, svg) = check_pair(&paths, &stem);
    assert!(size > 5_000);
    assert!(svg.contains("Pareto front") && svg.contains("Accuracy against wall time"));
}

#[test]
fn stacked_charts() {
    let dir = out_dir("stacked");
    let stem = dir.join("slide");
    let top = Chart::new("Chute angle", "bulk displacement [mm]", "angle [deg]")
        .series(Series::line(
            "chute",
            (0..100).map(|i| (i as f64 * 0.2, i as f64 * 0.4)).collect(),
        ))
        .vline(12.0, "slide onset");
    let bottom = Chart::new("Friction coefficient", "iteration", "mu")
        .series(Series::line_points(
            "mu",
            (0..12)
                .map(|i| (i as f64, 0.3 + 0.2 / (1.0 + i as f64)))
                .collect(),
        ))
        .hline(0.31, "converged");
    let paths = save_stacked(&[top, bottom], &stem, 1000, 420).expect("save stacked");
    let (size, svg) = check_pair(&paths, &stem);
    assert!(size > 5_000);
    assert!(svg.contains("Chute angle") && svg.contains("Friction coefficient"));
    assert!(
        svg.contains("height=\"840\""),
        "stacked height should be 2 x 420"
    );
}

#[test]
fn side_view_with_many_circles() {
    let dir = out_dir("side");
    let stem = dir.join("pile");
    // A triangular pile of 2000 particles of radius 1-1.5 mm on a floor at z = 0.
    let mut circles = Vec::new();
    let mut depth = Vec::new();
    let mut s: u64 = 12345;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    while circles.len() < 2000 {
        let x = (rnd() - 0.5) * 0.2;
        let z = rnd() * 0.06;
        if z < 0.06 - 0.6 * x.abs() {
            circles.push((x, z + 0.001, 0.001 + 0.0005 * rnd()));
            depth.push(rnd() * 0.05);
        }
    }
    let view = SideView::new("Pile after discharge")
        .particles(circles.clone())
        .particle_colors(depth)
        .outline(vec![(-0.12, 0.0), (0.12, 0.0)], "floor")
        .outline(
            vec![(-0.01, 0.12), (-0.01, 0.08), (0.01, 0.08), (0.01, 0.12)],
            "funnel",
        )
        .fit_line((0.0, 0.06), (0.1, 0.0), "31.0 deg");
    let paths = view.save(&stem).expect("save side view");
    let (size, svg) = check_pair(&paths, &stem);
    assert!(size > 5_000);
    assert!(svg.contains("Pile after discharge") && svg.contains("31.0 deg"));
    assert!(svg.matches("<circle").count() >= 2000);

    // Single colour, explicit bounds, custom size.
    let stem2 = dir.join("pile_plain");
    let plain = SideView::new("Plain")
        .particles(circles)
        .bounds(-0.15, 0.15, -0.01, 0.1)
        .size(800, 500);
    let (size2, svg2) = check_pair(&plain.save(&stem2).expect("save plain"), &stem2);
    assert!(size2 > 5_000);
    assert!(svg2.contains("width=\"800\""));
}

#[test]
fn chart_without_finite_points_still_saves() {
    let dir = out_dir("degenerate");
    let stem = dir.join("nan");
    let chart = Chart::new("Nothing finite", "x", "y")
        .series(Series::line(
            "nan",
            vec![(f64::NAN, 1.0), (1.0, f64::INFINITY)],
        ))
        .series(Series::points("empty", Vec::new()))
        .hband(f64::NAN, 1.0, "bad band")
        .vline(f64::NAN, "bad vline");
    check_pair(&chart.save(&stem).expect("save"), &stem);

    let stem = dir.join("single");
    let single = Chart::new("One point", "x", "y").series(Series::points("p", vec![(2.0, 2.0)]));
    check_pair(&single.save(&stem).expect("save"), &stem);

    let stem = dir.join("zero_log");
    let log = Chart::new("Log without positive x", "x", "y")
        .log_x(true)
        .series(Series::line("neg", vec![(-1.0, 0.0), (0.0, 1.0)]));
    check_pair(&log.save(&stem).expect("save"), &stem);

    let stem = dir.join("short_log");
    let short = Chart::new("Log x within one decade", "wall time [s]", "y")
        .log_x(true)
        .series(Series::line_points(
            "run",
            vec![(3.0, 1.0), (5.0, 2.0), (8.0, 1.5)],
        ));
    check_pair(&short.save(&stem).expect("save"), &stem);

    let stem = dir.join("empty_view");
    check_pair(&SideView::new("empty").save(&stem).expect("save"), &stem);
}

#[test]
fn unwritable_path_is_an_error() {
    let dir = out_dir("unwritable");
    std::fs::create_dir_all(&dir.0).expect("create dir");
    let file = dir.join("regular_file");
    std::fs::write(&file, b"not a directory").expect("write file");
    let stem = file.join("sub").join("chart");
    let chart = Chart::new("t", "x", "y").series(Series::line("a", vec![(0.0, 0.0), (1.0, 1.0)]));
    assert!(chart.save(&stem).is_err());
    assert!(SideView::new("t").save(&stem).is_err());
    assert!(save_stacked(&[chart], &stem, 400, 300).is_err());
    // A stem whose parent exists but is a file: the image itself cannot be created.
    assert!(Chart::new("t", "x", "y").save(&file.join("chart")).is_err());
}

/// Regression: a calibration at a 1e308 bulk-density target hung in plotters' tick search
/// (an axis span that overflows to infinity). The axes are clamped; the save ends, and a
/// save leaves no temporary file beside the pictures.
#[test]
fn chart_with_values_near_the_largest_double_saves_and_ends() {
    let dir = out_dir("huge");
    let stem = dir.join("huge");
    let chart = Chart::new("Near f64::MAX", "iteration", "value")
        .series(Series::line_points(
            "measured",
            vec![(0.0, -1e308), (1.0, 1.6e308), (2.0, f64::MAX)],
        ))
        .hband(1e308 * 0.99, 1e308 * 1.01, "target")
        .hline(1e308, "target");
    let (tx, rx) = std::sync::mpsc::channel();
    let s = stem.clone();
    std::thread::spawn(move || {
        let _ = tx.send(chart.save(&s).map(|p| p.len()));
    });
    let saved = rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("the save ends");
    assert_eq!(saved.expect("saved"), 2);
    let stray: Vec<_> = std::fs::read_dir(&dir.0)
        .expect("dir")
        .map(|e| e.expect("entry").file_name())
        .filter(|n| n.to_string_lossy().starts_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}
