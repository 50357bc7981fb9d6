//! The bad-input suite: spec files and command lines a new user might write, each run through
//! the binary as they would run it. Every case must end in its documented exit code (2 for
//! invalid input), within a time limit (no hang), without a panic (no 101, no abort), with a
//! message naming the field or option, and without writing any output.
//!
//! No simulation runs: the commands are `check`, `timestep`, `calibrate --dry-run`, and `run`,
//! `bench`, `tradeoff` with arguments they reject before simulating. The cases are generated from
//! tables; the test prints the counts of each kind of failure before it asserts there are none.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A valid spec; each spec case replaces one of its lines or appends a table.
const GOOD: &str = r#"name = "test beads"

[particle]
radius = 0.0025
density = 2500.0
youngs_modulus = 5.0e6
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
rolling_friction = 0.1
rolling_model = "epsd"

[surfaces.steel]
friction = 0.3
rolling_friction = 0.3
restitution = 0.8

[targets]
bulk_density = 1500.0
angle_of_repose = 25.0
slide_angle = { steel = 20.0 }
"#;

/// Longest a rejected command may take (a debug build on a loaded machine included).
const LIMIT: Duration = Duration::from_secs(30);

/// One case: a command line (with `{spec}` and `{out}` placeholders), the exit code it must end
/// with, and what its stderr must name.
#[derive(Debug, Clone)]
struct Case {
    label: String,
    spec: Option<String>,
    args: Vec<String>,
    code: i32,
    needles: Vec<String>,
}

fn case(label: &str, spec: Option<String>, args: &[&str], needles: &[&str]) -> Case {
    Case {
        label: label.to_string(),
        spec,
        args: args.iter().map(|s| s.to_string()).collect(),
        code: 2,
        needles: needles.iter().map(|s| s.to_string()).collect(),
    }
}

/// GOOD with the line `key = ...` of `section` (the first after its header) set to `value`.
fn with(section: &str, key: &str, value: &str) -> String {
    let mut out = String::new();
    let mut in_section = section.is_empty();
    let mut done = false;
    for line in GOOD.lines() {
        if line.starts_with('[') {
            in_section = line == format!("[{section}]");
        }
        if in_section && !done && line.starts_with(&format!("{key} = ")) {
            out.push_str(&format!("{key} = {value}\n"));
            done = true;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(done, "{section}.{key} is not a line of GOOD");
    out
}

/// GOOD with a `[rig.repose]` table of `lines`.
fn with_rig(lines: &[&str]) -> String {
    format!("{GOOD}\n[rig.repose]\n{}\n", lines.join("\n"))
}

/// GOOD with a `[rig.slide]` table of `lines`.
fn with_slide(lines: &[&str]) -> String {
    format!("{GOOD}\n[rig.slide]\n{}\n", lines.join("\n"))
}

/// Spec files that must be rejected, each with the dotted field its message names.
fn spec_cases() -> Vec<(String, String, String)> {
    let mut cases = Vec::new();
    let mut add = |field: &str, text: String, value: &str| {
        cases.push((field.to_string(), text, value.to_string()));
    };
    let numbers: &[(&str, &str, &[&str])] = &[
        (
            "particle",
            "radius",
            &["0", "-1", "1e308", "nan", "inf", "1e-9", "0.1", "5e-324"],
        ),
        (
            "particle",
            "density",
            &["0", "-1", "1e308", "1e-300", "nan", "inf", "5.0", "40000.0"],
        ),
        (
            "particle",
            "youngs_modulus",
            &["1e308", "5e-324", "0", "-5.0", "nan", "1e13"],
        ),
        (
            "particle",
            "poisson_ratio",
            &["0.5", "-0.1", "nan", "1e308"],
        ),
        ("particle", "restitution", &["1.5", "-0.1", "nan", "inf"]),
        (
            "particle",
            "friction",
            &["1e308", "-0.1", "nan", "inf", "11.0"],
        ),
        (
            "particle",
            "rolling_friction",
            &["1e308", "-1", "nan", "11.0"],
        ),
        ("surfaces.steel", "friction", &["1e308", "-1", "nan"]),
        ("surfaces.steel", "rolling_friction", &["1e308", "-inf"]),
        ("surfaces.steel", "restitution", &["2.0", "-1"]),
        (
            "targets",
            "bulk_density",
            &["0", "-1", "1e308", "nan", "inf", "30000.0"],
        ),
        (
            "targets",
            "angle_of_repose",
            &["0", "90", "1e308", "nan", "-5"],
        ),
    ];
    for (section, key, values) in numbers {
        for v in *values {
            add(&format!("{section}.{key}"), with(section, key, v), v);
        }
    }
    for v in ["{ steel = 95.0 }", "{ steel = nan }", "{ steel = 1e308 }"] {
        add(
            "targets.slide_angle.steel",
            with("targets", "slide_angle", v),
            "",
        );
    }
    add(
        "targets.slide_angle.pvc",
        with("targets", "slide_angle", "{ pvc = 10.0 }"),
        "",
    );
    add("name", with("", "name", "\"\""), "");
    add(
        "name",
        with("", "name", &format!("\"{}\"", "x".repeat(300))),
        "",
    );
    // Wrong types and unknown keys: parse errors that name the key.
    add("density", with("particle", "density", "\"heavy\""), "");
    add(
        "rolling_model",
        with("particle", "rolling_model", "\"spring\""),
        "",
    );
    add(
        "frction",
        GOOD.replace("friction = 0.5", "frction = 0.5"),
        "",
    );
    add("density", with("particle", "density", ""), "");
    // The repose rig: lengths, speeds, rates and counts.
    let rig: &[(&str, &[&str])] = &[
        (
            "base_radius",
            &[
                "base_radius = 1e308",
                "base_radius = -1",
                "base_radius = nan",
            ],
        ),
        ("rim_height", &["rim_height = 1e308"]),
        ("pour_radius", &["pour_radius = 1e308"]),
    ];
    for (key, lines) in rig {
        for line in *lines {
            add(&format!("rig.repose.{key}"), with_rig(&[line]), "");
        }
    }
    let fixed: &[(&str, &str)] = &[
        ("pour_gap", "pour_gap = 1e308"),
        ("pour_speed", "pour_speed = 1e308"),
        ("pour_speed", "pour_speed = -1"),
        ("pour_rate", "pour_rate = 1e308"),
        ("pour_rate", "pour_rate = 0"),
        ("pour_count", "pour_count = 10"),
        ("pour_count", "pour_count = 3000000000"),
        ("pour_count", "pour_count = -5"),
        ("pour_height", "pour_height = 1e308"),
    ];
    for (key, line) in fixed {
        let field = if line.contains("-5") {
            key.to_string()
        } else {
            format!("rig.repose.{key}")
        };
        add(&field, with_rig(&["method = \"fixed_base\"", line]), "");
    }
    // The slide chute (d = 5 mm: width and gated length >= 0.02 m, depth >= 0.005 m).
    let slide: &[(&str, &[&str])] = &[
        (
            "width",
            &["width = 1e308", "width = -1", "width = nan", "width = 0.01"],
        ),
        ("length", &["length = 1e308", "length = 0.001"]),
        (
            "gated_length",
            &["gated_length = 0", "gated_length = 1e308"],
        ),
        ("depth", &["depth = 0.001", "depth = inf"]),
    ];
    for (key, lines) in slide {
        for line in *lines {
            add(&format!("rig.slide.{key}"), with_slide(&[line]), "");
        }
    }
    add(
        "rig.slide.length",
        with_slide(&["length = 0.1", "gated_length = 0.1"]),
        "",
    );
    add("height", with_slide(&["height = 0.1"]), "");
    add("width", with_slide(&["width = \"wide\""]), "");
    for line in ["lift_speed = 1e308", "cylinder_height = 1e308"] {
        let key = line.split(' ').next().unwrap_or_default();
        add(
            &format!("rig.repose.{key}"),
            with_rig(&["method = \"lifted_cylinder\"", line]),
            "",
        );
    }
    cases
}

/// Every case: each bad spec through `check` (and the numeric ones through `timestep`,
/// `calibrate --dry-run` and `run` too), then the bad command lines.
fn cases(good: &str) -> Vec<Case> {
    let mut all = Vec::new();
    for (i, (field, text, value)) in spec_cases().into_iter().enumerate() {
        let mut needles = vec![field.clone()];
        // The value as the message shows it (shortest form, scientific when large or small).
        if let Ok(v) = value.parse::<f64>() {
            if v.is_finite() {
                needles.push(if v != 0.0 && !(1e-6..1e15).contains(&v.abs()) {
                    format!("{v:e}")
                } else {
                    format!("{v}")
                });
            }
        }
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        let spec = Some(text);
        let label = format!("spec {i}: {field} {value}");
        all.push(case(&label, spec.clone(), &["check", "{spec}"], &needles));
        if field.starts_with("particle.") {
            all.push(case(
                &label,
                spec.clone(),
                &["timestep", "{spec}"],
                &needles,
            ));
        }
        if field.starts_with("targets.") || field.starts_with("particle.density") {
            all.push(case(
                &label,
                spec.clone(),
                &["calibrate", "{spec}", "--dry-run", "--out", "{out}"],
                &needles,
            ));
        }
        if field.starts_with("rig.slide") {
            all.push(case(
                &label,
                spec.clone(),
                &["run", "slide", "--material", "{spec}", "--out", "{out}"],
                &needles,
            ));
        } else if field.starts_with("rig.") || field.starts_with("particle.friction") {
            all.push(case(
                &label,
                spec.clone(),
                &["run", "repose", "--material", "{spec}", "--out", "{out}"],
                &needles,
            ));
        }
    }
    let cal = |extra: &[&str]| {
        let mut a = vec!["calibrate", good, "--dry-run", "--out", "{out}"];
        a.extend_from_slice(extra);
        a.into_iter().map(str::to_string).collect::<Vec<_>>()
    };
    let mut line = |label: &str, args: Vec<String>, needles: &[&str]| {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        all.push(case(label, None, &refs, needles));
    };
    for v in [
        "-1",
        "18446744073709551615",
        "9223372036854775807",
        "9007199254740993",
        "abc",
        "1.5",
    ] {
        line(
            "calibrate --seed",
            cal(&["--seed", v]),
            &["--seed", "9007199254740992"],
        );
        line(
            "run --seed",
            vec![
                "run".into(),
                "volume".into(),
                "--material".into(),
                good.into(),
                "--out".into(),
                "{out}".into(),
                "--seed".into(),
                v.into(),
            ],
            &["--seed", "9007199254740992"],
        );
    }
    for flag in ["--seeds", "--max-seeds"] {
        for v in [
            "0",
            "-1",
            "1025",
            "1099511627776",
            "9223372036854775807",
            "18446744073709551615",
        ] {
            line("calibrate seed count", cal(&[flag, v]), &[flag, "1024"]);
        }
    }
    for flag in ["--slide-tolerance", "--repose-tolerance"] {
        for v in ["-1", "0", "nan", "inf", "1e308", "100", "1e999"] {
            line(
                "calibrate tolerance",
                cal(&[flag, v]),
                &[flag, "from 0.01 to 10"],
            );
        }
    }
    for v in ["-1", "1e308", "nan", "bogus", "11"] {
        line(
            "calibrate coupling",
            cal(&["--rolling-coupling", v]),
            &["--rolling-coupling"],
        );
    }
    for (set, needle) in [
        ("particle.friction=1e999", "particle.friction"),
        ("particle.friction=-1e999", "particle.friction"),
        ("particle.friction=1e308", "particle.friction"),
        ("particle.density=1e308", "particle.density"),
        ("targets.bulk_density=1e308", "targets.bulk_density"),
        ("particle.youngs_modulus=5e-324", "particle.youngs_modulus"),
        ("particle.friction", "--set"),
        ("=1", "--set"),
        ("particle..friction=1", "--set"),
        ("particle.frction=0.3", "particle.frction"),
        ("particle.density=heavy", "particle.density"),
        ("rig.repose.pour_count=-5", "rig.repose.pour_count"),
        ("rig.repose.pour_speed=1e308", "rig.repose.pour_speed"),
        ("surfaces.steel.friction=nan", "surfaces.steel.friction"),
    ] {
        line("calibrate --set", cal(&["--set", set]), &[needle]);
        line(
            "check --set",
            vec!["check".into(), good.into(), "--set".into(), set.into()],
            &[needle],
        );
    }
    let ts = |extra: &[&str]| {
        let mut a = vec!["timestep", good];
        a.extend_from_slice(extra);
        a.into_iter().map(str::to_string).collect::<Vec<_>>()
    };
    for v in ["-1", "0", "1e308", "nan", "inf", "1e-9", "1e999"] {
        line("timestep --v-max", ts(&["--v-max", v]), &["--v-max"]);
        line("timestep --normk", ts(&["--normk", v]), &["--normk"]);
    }
    let run = |extra: &[&str]| {
        let mut a = vec!["run", "volume", "--material", good, "--out", "{out}"];
        a.extend_from_slice(extra);
        a.into_iter().map(str::to_string).collect::<Vec<_>>()
    };
    for knob in [
        "size=1e300",
        "size=-1",
        "dt=0",
        "speed=nan",
        "iterations=1e9",
        "iterations=0.5",
        "bogus=1",
        "speed",
    ] {
        line("run --knob", run(&["--knob", knob]), &["--knob"]);
    }
    line("run --surface", run(&["--surface", "nope"]), &["nope"]);
    // A chute the spec's check passes but the preset's other lengths do not fit: the run
    // rejects it before it builds anything (d = 5 mm; the quick gated length is 0.06 m).
    let big = &[
        "rig.slide.length=5",
        "rig.slide.gated_length=4",
        "rig.slide.width=4",
        "rig.slide.depth=1",
    ];
    let chutes: &[(&[&str], &[&str])] = &[
        (
            &["rig.slide.length=0.04"],
            &["rig.slide.length", "diameters"],
        ),
        (
            &["rig.slide.gated_length=0.2"],
            &["rig.slide.gated_length", "diameters"],
        ),
        (big, &["rig.slide", "2000000 grains"]),
    ];
    for (sets, needles) in chutes {
        let mut args: Vec<String> = ["run", "slide", "--material", good, "--out", "{out}"]
            .map(str::to_string)
            .into();
        for set in *sets {
            args.extend(["--set".to_string(), set.to_string()]);
        }
        line("run slide --set rig.slide", args, needles);
        let mut args = cal(&[]);
        for set in *sets {
            args.extend(["--set".to_string(), set.to_string()]);
        }
        line("calibrate --set rig.slide", args, needles);
    }
    line("run --dump file", run(&["--dump", good]), &["--dump"]);
    line(
        "run --out file",
        vec![
            "run".into(),
            "volume".into(),
            "--material".into(),
            good.into(),
            "--out".into(),
            good.into(),
        ],
        &["--out"],
    );
    line(
        "calibrate --out file",
        vec![
            "calibrate".into(),
            good.into(),
            "--dry-run".into(),
            "--out".into(),
            good.into(),
        ],
        &["--out", "not a directory"],
    );
    line(
        "calibrate --out uncreatable",
        vec![
            "calibrate".into(),
            good.into(),
            "--dry-run".into(),
            "--out".into(),
            format!("{good}/below-a-file"),
        ],
        &["--out", "cannot be created"],
    );
    line(
        "check missing file",
        vec!["check".into(), "/nonexistent/spec.toml".into()],
        &["/nonexistent/spec.toml"],
    );
    for v in ["0", "-1", "2000000"] {
        line(
            "bench --sizes",
            vec!["bench".into(), "--sizes".into(), v.into()],
            &["--sizes"],
        );
    }
    for v in ["-1", "1e308", "nan", "0"] {
        line(
            "bench --sim-seconds",
            vec!["bench".into(), "--sim-seconds".into(), v.into()],
            &["--sim-seconds"],
        );
    }
    line(
        "bench --seed",
        vec!["bench".into(), "--seed".into(), "-1".into()],
        &["--seed"],
    );
    line(
        "tradeoff --out file",
        vec![
            "tradeoff".into(),
            "--material".into(),
            good.into(),
            "--out".into(),
            good.into(),
        ],
        &["--out", "not a directory"],
    );
    for v in ["0", "-1", "5000"] {
        line(
            "tradeoff --seeds",
            vec![
                "tradeoff".into(),
                "--material".into(),
                good.into(),
                "--seeds".into(),
                v.into(),
                "--out".into(),
                "{out}".into(),
            ],
            &["--seeds"],
        );
    }
    all
}

/// How a case went wrong.
#[derive(Debug, Default)]
struct Tally {
    cases: usize,
    crashes: Vec<String>,
    hangs: Vec<String>,
    accepted: Vec<String>,
    wrong_code: Vec<String>,
    unclear: Vec<String>,
    wrote: Vec<String>,
}

/// Runs `args` with a time limit; `None` if it had to be killed.
fn run_limited(args: &[String]) -> Option<std::process::Output> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("waits").is_some() {
            return Some(child.wait_with_output().expect("output"));
        }
        if start.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("demcal-bad-inputs-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn check_case(c: &Case, i: usize, root: &Path, good: &str, tally: &mut Tally) {
    let spec = root.join(format!("spec-{i}.toml"));
    if let Some(text) = &c.spec {
        std::fs::write(&spec, text).expect("write spec");
    }
    let out = root.join(format!("out-{i}"));
    let args: Vec<String> = c
        .args
        .iter()
        .map(|a| {
            a.replace("{spec}", &spec.display().to_string())
                .replace("{out}", &out.display().to_string())
        })
        .collect();
    let what = format!("{} [{}]", c.label, args.join(" ").replace(good, "GOOD"));
    tally.cases += 1;
    let Some(o) = run_limited(&args) else {
        tally.hangs.push(what);
        return;
    };
    let stderr = String::from_utf8_lossy(&o.stderr);
    match o.status.code() {
        None | Some(101) | Some(134) => {
            tally
                .crashes
                .push(format!("{what}: {:?} {stderr}", o.status));
            return;
        }
        Some(0) => {
            tally.accepted.push(what);
            return;
        }
        Some(code) if code != c.code => {
            tally
                .wrong_code
                .push(format!("{what}: exit {code}: {stderr}"));
            return;
        }
        Some(_) => {}
    }
    if stderr.contains("panicked") || !c.needles.iter().all(|n| stderr.contains(n.as_str())) {
        tally
            .unclear
            .push(format!("{what}: wanted {:?} in: {stderr}", c.needles));
    }
    if out.exists() {
        tally.wrote.push(what);
    }
}

#[test]
fn every_bad_input_is_rejected_clearly_without_a_crash_a_hang_or_an_output() {
    let root = temp_dir("suite");
    let good_path = root.join("good.toml");
    std::fs::write(&good_path, GOOD).expect("write the good spec");
    let good = good_path.display().to_string();
    // The good spec itself passes, so the rejections below are the bad values'.
    let ok = run_limited(&["check".into(), good.clone()]).expect("check ends");
    assert_eq!(ok.status.code(), Some(0), "{ok:?}");
    let all = cases(&good);
    let spec_files = spec_cases().len();
    let on_spec_files = all.iter().filter(|c| c.spec.is_some()).count();
    eprintln!(
        "bad-input suite: {spec_files} spec files in {on_spec_files} cases, {} command lines",
        all.len() - on_spec_files
    );
    let mut tally = Tally::default();
    for (i, c) in all.iter().enumerate() {
        check_case(c, i, &root, &good, &mut tally);
    }
    eprintln!(
        "bad-input suite: {} cases, {} crashes, {} hangs, {} accepted, {} wrong exit codes, {} \
         unclear messages, {} wrote an output",
        tally.cases,
        tally.crashes.len(),
        tally.hangs.len(),
        tally.accepted.len(),
        tally.wrong_code.len(),
        tally.unclear.len(),
        tally.wrote.len()
    );
    let _ = std::fs::remove_dir_all(&root);
    assert!(tally.cases >= 100, "only {} cases", tally.cases);
    for (kind, list) in [
        ("crash", &tally.crashes),
        ("hang", &tally.hangs),
        ("accepted", &tally.accepted),
        ("wrong exit code", &tally.wrong_code),
        ("unclear", &tally.unclear),
        ("wrote an output", &tally.wrote),
    ] {
        assert!(
            list.is_empty(),
            "{} {kind}:\n{}",
            list.len(),
            list.join("\n")
        );
    }
}

#[test]
fn a_closed_pipe_ends_quietly_and_a_full_disk_in_one_line() {
    let root = temp_dir("io");
    let good = root.join("good.toml");
    std::fs::write(&good, GOOD).expect("write");
    for args in [
        vec!["check".to_string(), good.display().to_string()],
        vec![
            "timestep".to_string(),
            good.display().to_string(),
            "--json".to_string(),
        ],
    ] {
        // A reader that is gone before the first line.
        let mut child = Command::new(env!("CARGO_BIN_EXE_demcal"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starts");
        drop(child.stdout.take());
        let out = child.wait_with_output().expect("ends");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        if Path::new("/dev/full").exists() {
            let full = std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/full")
                .expect("/dev/full");
            let out = Command::new(env!("CARGO_BIN_EXE_demcal"))
                .args(&args)
                .stdout(full)
                .output()
                .expect("runs");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
            assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
            assert!(stderr.contains("writing to stdout"), "{args:?}: {stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_first_ctrl_c_ends_a_dry_run_within_a_second() {
    let root = temp_dir("sigint");
    // 1024 seeds a step: the stand-ins take seconds, long enough to be interrupted.
    let child = Command::new(env!("CARGO_BIN_EXE_demcal"))
        .args([
            "calibrate",
            "fixtures/materials/dry_sand.toml",
            "--dry-run",
            "--quiet",
            "--seeds",
            "1024",
            "--max-seeds",
            "1024",
            "--out",
        ])
        .arg(root.join("out"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    std::thread::sleep(Duration::from_millis(300));
    let signal = Command::new("sh")
        .arg("-c")
        .arg(format!("kill -INT {}", child.id()))
        .status()
        .expect("sends the signal");
    assert!(signal.success());
    let sent = Instant::now();
    let out = child.wait_with_output().expect("exits");
    let waited = sent.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let _ = std::fs::remove_dir_all(&root);
    if out.status.code() == Some(0) {
        // Finished before the signal came (a fast machine): nothing to measure.
        return;
    }
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(waited < Duration::from_secs(1), "{waited:?}: {stderr}");
}
