//! `demcal run`: one test at given parameters, with its plots.
use std::path::PathBuf;

use demcal::procedures::{self, tuning::Tuning, Fidelity, RunOptions, TestKind};

/// Arguments of `demcal run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Which test.
    #[arg(value_enum)]
    pub test: TestArg,
    /// Material spec (TOML).
    #[arg(long)]
    pub material: PathBuf,
    /// Surface to test (slide) or to pour on (repose); default: the spec's first surface.
    #[arg(long)]
    pub surface: Option<String>,
    /// Override a spec value, e.g. `--set particle.friction=0.4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Speed/accuracy preset.
    #[arg(long, value_enum, default_value_t = FidelityArg::Quick)]
    pub fidelity: FidelityArg,
    /// Random seed (0 to 2^53).
    #[arg(long, default_value_t = 1, value_parser = crate::cli::bounds::seed, allow_negative_numbers = true)]
    pub seed: u64,
    /// Turn a fidelity knob away from the preset, as `demcal tradeoff` does, e.g. `--knob
    /// speed=2` (a factor; `iterations=N` a count; repeatable).
    #[arg(long = "knob", value_name = "NAME=VALUE")]
    pub knob: Vec<String>,
    /// Directory for the plots.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Directory for ParaView snapshots (legacy VTK) at the stage boundaries.
    #[arg(long)]
    pub dump: Option<PathBuf>,
    /// Print exactly one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Test names on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum TestArg {
    /// Volume test: bulk density.
    Volume,
    /// Surface friction test: angle to induce flow.
    Slide,
    /// Internal friction test: angle of repose.
    Repose,
    /// Rotating drum: dynamic angle of repose.
    Drum,
    /// Jenike shear cell: internal friction angle from the yield locus.
    Shear,
}

/// Presets on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum FidelityArg {
    /// Fast, small.
    Quick,
    /// The paper's stage times.
    Standard,
    /// Larger and stricter.
    Precise,
}

impl From<TestArg> for TestKind {
    fn from(t: TestArg) -> Self {
        match t {
            TestArg::Volume => TestKind::Volume,
            TestArg::Slide => TestKind::Slide,
            TestArg::Repose => TestKind::Repose,
            TestArg::Drum => TestKind::Drum,
            TestArg::Shear => TestKind::Shear,
        }
    }
}

impl From<FidelityArg> for Fidelity {
    fn from(f: FidelityArg) -> Self {
        match f {
            FidelityArg::Quick => Fidelity::Quick,
            FidelityArg::Standard => Fidelity::Standard,
            FidelityArg::Precise => Fidelity::Precise,
        }
    }
}

/// Runs one test, prints its measurement, writes its plots.
pub fn run_cmd(args: &RunArgs) -> anyhow::Result<()> {
    let spec = crate::load_spec(&args.material, &args.set)?;
    let kind = TestKind::from(args.test);
    let tuning = Tuning::from_knobs(&args.knob).map_err(crate::invalid_input)?;
    if let Some(name) = &args.surface {
        spec.surface(name).map_err(crate::invalid_input)?;
    }
    if kind == TestKind::Slide {
        // A `[rig.slide]` length that does not fit the preset's others, before any output.
        let probe = RunOptions {
            fidelity: args.fidelity.into(),
            tuning,
            ..RunOptions::default()
        };
        procedures::slide::resolve_chute(&spec, &probe).map_err(crate::invalid_input)?;
    }
    // Both paths checked before either directory is created.
    let dirs: Vec<(&str, &std::path::Path)> = std::iter::once(("--out", args.out.as_path()))
        .chain(args.dump.as_deref().map(|d| ("--dump", d)))
        .collect();
    for (flag, dir) in &dirs {
        crate::cli::bounds::not_a_file(flag, dir)?;
    }
    for (flag, dir) in &dirs {
        crate::cli::bounds::out_dir(flag, dir)?;
    }
    let opts = RunOptions {
        fidelity: args.fidelity.into(),
        seed: args.seed,
        surface: args.surface.clone(),
        dump_dir: args.dump.clone(),
        tuning,
    };
    if !args.json {
        note!(
            "running the {} test on '{}' ({} preset{}, seed {})...",
            kind.name(),
            spec.name,
            opts.fidelity.name(),
            match tuning.label().as_str() {
                "preset" => String::new(),
                knobs => format!(", {knobs}"),
            },
            opts.seed
        );
    }
    let m = procedures::run(kind, &spec, &opts)?;
    let files = demcal::report::run_plots::write_run_plots(&m, &args.out)?;
    if args.json {
        let mut v = serde_json::to_value(&m)?;
        v["plots"] = serde_json::json!(files);
        outln!("{}", serde_json::to_string(&v)?)?;
    } else {
        outln!(
            "{}: {:.2} {} (scatter {:.2})",
            kind.name(),
            m.value,
            m.unit,
            m.scatter
        )?;
        outln!(
            "  {} particles, {:.2} s simulated in {:.1} s wall",
            m.particles,
            m.sim_s,
            m.wall_s
        )?;
        for w in &m.warnings {
            outln!("  warning: {w}")?;
        }
        for f in files {
            outln!("  plot: {}", f.display())?;
        }
    }
    Ok(())
}
