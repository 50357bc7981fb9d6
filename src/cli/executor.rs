//! `--executor` and its `--slurm-*` options, shared by the commands that run many simulations,
//! and `demcal worker`, the command an array task runs.
use std::path::PathBuf;

use demcal::calibrate::executor;
use demcal::calibrate::slurm::{
    self, BatchFile, JobResult, SlurmExecutor, WorkerEvaluator, WORKER_PLACEHOLDER,
};
use demcal::calibrate::{AnalyticEvaluator, Evaluator, Executor, Progress};
use demcal::validation;

use crate::cli::calibrate::PlottingEvaluator;

/// Where the simulations run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExecutorArg {
    /// This machine's cores, one simulation a core.
    Local,
    /// Slurm: each batch of seeds one job array (`sbatch --array`), one simulation a task.
    /// `--out` must be on a filesystem every node sees.
    Slurm,
}

impl ExecutorArg {
    /// The name `--executor` takes.
    pub fn name(self) -> &'static str {
        match self {
            ExecutorArg::Local => "local",
            ExecutorArg::Slurm => "slurm",
        }
    }
}

/// The executor options.
#[derive(Debug, Clone, clap::Args)]
pub struct ExecutorArgs {
    /// Where the simulations run: `local` (this machine's cores) or `slurm` (job arrays).
    #[arg(long, value_enum, default_value_t = ExecutorArg::Local)]
    pub executor: ExecutorArg,
    /// Slurm partition of the array tasks (default: the cluster's default).
    #[arg(long, value_name = "NAME")]
    pub slurm_partition: Option<String>,
    /// Time limit of each array task, in sbatch's formats (`30`, `1:30:00`, `1-0`).
    #[arg(long, value_name = "TIME")]
    pub slurm_time: Option<String>,
    /// CPUs of each array task (a simulation is one thread; 1 to 256).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub slurm_cpus: u32,
    /// More sbatch arguments, split at spaces (`--slurm-extra "--account=lab --qos=short"`;
    /// repeatable).
    #[arg(long, value_name = "ARGS", allow_hyphen_values = true)]
    pub slurm_extra: Vec<String>,
    /// The sbatch script of each array (default: the template `demcal worker --template`
    /// prints); it must hold the line `@WORKER@`.
    #[arg(long, value_name = "FILE")]
    pub slurm_template: Option<PathBuf>,
}

impl ExecutorArgs {
    /// The executor these options ask for; `stand_in`: the tasks measure with a dry run's
    /// closed-form stand-ins; `batches`: where Slurm batches go (under the command's `--out`).
    pub fn executor(&self, stand_in: bool, batches: PathBuf) -> anyhow::Result<Executor> {
        let slurm_only = self.slurm_partition.is_some()
            || self.slurm_time.is_some()
            || self.slurm_cpus != 1
            || !self.slurm_extra.is_empty()
            || self.slurm_template.is_some();
        if self.executor == ExecutorArg::Local {
            if slurm_only {
                return Err(crate::invalid_input(anyhow::anyhow!(
                    "the --slurm-* options need --executor slurm"
                )));
            }
            return Ok(Executor::Local);
        }
        if let Some(t) = &self.slurm_time {
            slurm::check_time(t)
                .map_err(|why| crate::invalid_input(anyhow::anyhow!("--slurm-time {t}: {why}")))?;
        }
        let template = match &self.slurm_template {
            None => None,
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|e| {
                    crate::invalid_input(anyhow::anyhow!(
                        "--slurm-template {}: cannot read it ({e})",
                        path.display()
                    ))
                })?;
                if !text.contains(WORKER_PLACEHOLDER) {
                    return Err(crate::invalid_input(anyhow::anyhow!(
                        "--slurm-template {}: has no line {WORKER_PLACEHOLDER}, where the task's \
                         command goes",
                        path.display()
                    )));
                }
                Some(text)
            }
        };
        // Last, as the slowest: a machine where no cluster answers is a bad argument too.
        slurm::check_cluster(self.slurm_partition.as_deref()).map_err(crate::invalid_input)?;
        let program = std::env::current_exe()
            .map_err(|e| anyhow::anyhow!("cannot find demcal's own binary for the tasks: {e}"))?;
        let evaluator = if stand_in {
            WorkerEvaluator::StandIn
        } else {
            WorkerEvaluator::Simulation
        };
        let batches = std::path::absolute(&batches).map_err(|e| {
            anyhow::anyhow!("--out {}: cannot make it absolute ({e})", batches.display())
        })?;
        let mut s = SlurmExecutor::new(program, evaluator, batches);
        s.partition = self.slurm_partition.clone();
        s.time = self.slurm_time.clone();
        s.cpus_per_task = self.slurm_cpus;
        s.extra = self
            .slurm_extra
            .iter()
            .flat_map(|a| a.split_whitespace().map(String::from))
            .collect();
        if let Some(text) = template {
            s.template = text;
        }
        Ok(Executor::Slurm(s))
    }
}

/// Arguments of `demcal worker`.
#[derive(Debug, clap::Args)]
pub struct WorkerArgs {
    /// The batch (`tasks.json` in `--out/slurm/<batch>/`).
    #[arg(required_unless_present = "template")]
    pub batch: Option<PathBuf>,
    /// Which task of the batch (Slurm's `$SLURM_ARRAY_TASK_ID`).
    #[arg(long, required_unless_present = "template")]
    pub index: Option<usize>,
    /// Print the default sbatch template and exit.
    #[arg(long)]
    pub template: bool,
}

/// Runs one array task: its simulation, recorded in the batch's evaluation log.
pub fn worker_cmd(args: &WorkerArgs) -> anyhow::Result<()> {
    if args.template {
        out!("{}", slurm::DEFAULT_TEMPLATE)?;
        return Ok(());
    }
    let (Some(path), Some(index)) = (&args.batch, args.index) else {
        return Err(crate::invalid_input(anyhow::anyhow!(
            "demcal worker needs a batch file and --index"
        )));
    };
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    match slurm::read_batch(path).map_err(crate::invalid_input)? {
        BatchFile::Calibration(batch) => {
            let stand_in = AnalyticEvaluator::default();
            let plotting = PlottingEvaluator::new(
                batch
                    .store
                    .join("runs")
                    .join(format!("slurm-{}-{index}", batch_name(path))),
            );
            let evaluator: &dyn Evaluator = match batch.evaluator {
                WorkerEvaluator::StandIn => &stand_in,
                WorkerEvaluator::Simulation => &plotting,
            };
            // The task log (sbatch --output) keeps its result line and any retries.
            slurm::run_worker(&batch, index, evaluator, &Progress::new(false))?;
        }
        BatchFile::Jobs(batch) => {
            let job = batch.jobs.get(index).ok_or_else(|| {
                crate::invalid_input(anyhow::anyhow!(
                    "--index {index}: the batch has {} jobs",
                    batch.jobs.len()
                ))
            })?;
            let result: JobResult = match batch.name.as_str() {
                executor::RUN_JOBS => serde_json::from_value(job.clone())
                    .map_err(|e| e.to_string())
                    .and_then(|job| {
                        serde_json::to_value(executor::run_job(&job)).map_err(|e| e.to_string())
                    }),
                validation::SCENE_JOBS => serde_json::from_value(job.clone())
                    .map_err(|e| e.to_string())
                    .and_then(|job| {
                        serde_json::to_value(validation::run_job(&job)).map_err(|e| e.to_string())
                    }),
                other => Err(format!("no study '{other}' in this demcal")),
            };
            let out = slurm::result_path(dir, index);
            demcal::calibrate::store::write_atomic(&out, &serde_json::to_vec(&result)?)
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", out.display()))?;
        }
    }
    Ok(())
}

/// The batch's directory name (its number).
fn batch_name(path: &std::path::Path) -> String {
    path.parent()
        .and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}
