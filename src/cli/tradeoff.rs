//! `demcal tradeoff`: each test over a grid of fidelity knobs, error against wall time.
use std::path::PathBuf;

use anyhow::Context as _;
use demcal::procedures::TestKind;
use demcal::tradeoff;

/// Arguments of `demcal tradeoff`.
#[derive(Debug, clap::Args)]
pub struct TradeoffArgs {
    /// Material spec (TOML).
    #[arg(long, required_unless_present = "replot")]
    pub material: Option<PathBuf>,
    /// Which test, or all three.
    #[arg(long, value_enum, default_value_t = StudyTest::All)]
    pub test: StudyTest,
    /// Seeds a setting (the seed scatter needs at least 2).
    #[arg(long, default_value_t = 2, value_parser = crate::cli::bounds::seed_count_u64, allow_negative_numbers = true)]
    pub seeds: u64,
    /// Directory for tradeoff.png/.svg, tradeoff.json and tradeoff.md.
    #[arg(long, default_value = "out/tradeoff")]
    pub out: PathBuf,
    /// Only these knobs, comma-separated (size, dt, substeps, iterations, stiffness, damping, speed, settle).
    #[arg(long, value_delimiter = ',')]
    pub knobs: Vec<String>,
    /// Also run the standard preset for these tests, comma-separated (minutes a run; hours
    /// for the repose pile).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub standard: Vec<StudyTest>,
    /// Only the quick and standard presets, the standard one as the reference: whether quick
    /// reads what the larger fixture reads (error = |quick - standard|).
    #[arg(long, conflicts_with_all = ["knobs", "standard"])]
    pub presets: bool,
    /// Surface for the slide test (default: the spec's first).
    #[arg(long)]
    pub surface: Option<String>,
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print exactly one JSON object (the study) on stdout.
    #[arg(long)]
    pub json: bool,
    /// Redraw the plot and the table of an earlier study (its tradeoff.json) into `--out`
    /// instead of running one.
    #[arg(long, value_name = "TRADEOFF_JSON", conflicts_with_all = ["knobs", "standard"])]
    pub replot: Option<PathBuf>,
    /// Where the simulations run.
    #[command(flatten)]
    pub executor: crate::cli::executor::ExecutorArgs,
}

/// Tests on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StudyTest {
    /// Volume test.
    Volume,
    /// Surface friction test.
    Slide,
    /// Internal friction test.
    Repose,
    /// The three in order.
    All,
}

impl StudyTest {
    fn kinds(self) -> Vec<TestKind> {
        match self {
            StudyTest::Volume => vec![TestKind::Volume],
            StudyTest::Slide => vec![TestKind::Slide],
            StudyTest::Repose => vec![TestKind::Repose],
            StudyTest::All => vec![TestKind::Volume, TestKind::Slide, TestKind::Repose],
        }
    }
}

/// Runs the study, prints the table (or JSON), writes the plot and the files.
pub fn tradeoff_cmd(args: &TradeoffArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.replot {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading {}", path.display()))
            .map_err(crate::invalid_input)?;
        let study: tradeoff::Study = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a tradeoff.json", path.display()))
            .map_err(crate::invalid_input)?;
        return write_outputs(&study, args);
    }
    let Some(material) = &args.material else {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "--material FILE is needed"
        )));
    };
    let spec = crate::load_spec(material, &args.set)?;
    if let Some(name) = &args.surface {
        spec.surface(name).map_err(crate::invalid_input)?;
    }
    let tests = args.test.kinds();
    let standard: Vec<TestKind> = args.standard.iter().flat_map(|t| t.kinds()).collect();
    let grids: Vec<(TestKind, Vec<tradeoff::Setting>)> = tests
        .iter()
        .map(|&t| {
            if args.presets {
                return Ok((t, tradeoff::presets_grid()));
            }
            tradeoff::grid(&args.knobs, standard.contains(&t))
                .map(|g| (t, g))
                .map_err(crate::invalid_input)
        })
        .collect::<anyhow::Result<_>>()?;
    if args.seeds == 0 {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "--seeds: 0 is not allowed: at least 1"
        )));
    }
    crate::cli::bounds::out_dir("--out", &args.out)?;
    let total = grids.iter().map(|(_, g)| g.len() as u64).sum::<u64>() * args.seeds;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "tradeoff [{bar:30}] {pos}/{len} runs, {elapsed} (eta {eta}) {msg}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    // A bar on a terminal; one line a finished run otherwise (a log, CI), so long studies
    // still show progress.
    let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let progress = |done: usize, total: usize, what: &str| {
        if terminal {
            bar.set_position(done as u64);
            bar.set_message(what.to_string());
        } else {
            note!("tradeoff: {done}/{total} runs done ({what})");
        }
    };
    let executor = args.executor.executor(false, args.out.join("slurm"))?;
    let study = tradeoff::run(
        &spec,
        &grids,
        args.seeds,
        args.surface.as_deref(),
        &executor,
        &progress,
    )?;
    bar.finish_and_clear();
    write_outputs(&study, args)
}

/// Writes the plot, the markdown table and the JSON of a study, and prints them.
fn write_outputs(study: &tradeoff::Study, args: &TradeoffArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut files = tradeoff::plot(study, &args.out.join("tradeoff"))?;
    let table = tradeoff::markdown(study);
    let md = args.out.join("tradeoff.md");
    std::fs::write(&md, &table).with_context(|| format!("writing {}", md.display()))?;
    let json_path = args.out.join("tradeoff.json");
    let json = serde_json::to_string_pretty(study)?;
    std::fs::write(&json_path, &json)
        .with_context(|| format!("writing {}", json_path.display()))?;
    files.extend([md, json_path]);
    if args.json {
        let mut v = serde_json::to_value(study)?;
        v["files"] = serde_json::json!(files);
        outln!("{}", serde_json::to_string(&v)?)?;
    } else {
        out!("{table}")?;
        for f in &files {
            outln!("wrote {}", f.display())?;
        }
    }
    Ok(())
}
