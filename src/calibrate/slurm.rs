//! Slurm as an executor: each batch of a calibration point's seeds is one job array, each
//! array task one simulation, run by `demcal worker` and recorded in the evaluation log of
//! `--out`, which every node must see (a shared filesystem).
//!
//! The driver writes the batch (`--out/slurm/<batch>/tasks.json`, every [`Task`] spelled out,
//! and `job.sh` from the sbatch template), submits it with `sbatch --array`, and polls `squeue`
//! until the array has left the queue. It then reads the results back from the log, by key,
//! as it reads a resumed calibration's: the same spec and seeds give the same records and the
//! same decisions on any executor. A task that left no record (it failed, ran out of time or
//! was cancelled) is submitted again, at most [`SlurmExecutor::retries`] times, and then
//! dropped as a seed the guard halted on every retry is. A stop request (Ctrl-C) cancels the
//! array (`scancel`) and keeps the tasks that finished.
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::evaluator::Evaluator;
use super::executor::{run_task, Task};
use super::observer::Progress;
use super::store::{append_halt_to, append_to, write_atomic};
use crate::error::{Error, Result};

/// The sbatch script a batch is submitted with, unless `--slurm-template` names another.
pub const DEFAULT_TEMPLATE: &str = include_str!("slurm_template.sh");

/// The placeholder of a template that the task's command replaces.
pub const WORKER_PLACEHOLDER: &str = "@WORKER@";

/// Times a task that left no record is submitted again before it is dropped.
pub const TASK_RETRIES: usize = 2;

/// Longest pause between two `squeue` polls of a running array: a finished array is noticed
/// within it (each poll costs the controller a few ms of CPU).
const MAX_POLL: Duration = Duration::from_millis(500);

/// Largest array a batch may be (Slurm's default `MaxArraySize` is 1001: indices 0-1000).
pub const MAX_ARRAY_TASKS: usize = 1000;

/// The evaluator an array task measures with: the driver's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WorkerEvaluator {
    /// The rapier simulations ([`super::SimEvaluator`], with the run plots).
    #[default]
    Simulation,
    /// The closed-form stand-ins of a dry run ([`super::AnalyticEvaluator::default`]).
    StandIn,
}

/// What an array task reads (`tasks.json`): a calibration's simulations, or a study's jobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum BatchFile {
    /// Simulations of a calibration point, recorded in its evaluation log.
    Calibration(Batch),
    /// Jobs of a study (`tradeoff`, `validate`), each result written beside the batch.
    Jobs(JobBatch),
}

/// A study's jobs: `name` says which code runs them; job `i`'s result goes to
/// `result-<i>.json` beside the batch file ([`result_path`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobBatch {
    /// Which study (`tradeoff`, `validate`).
    pub name: String,
    /// The jobs, by array index, as that study writes them.
    pub jobs: Vec<serde_json::Value>,
}

/// Where job `index` of the batch in `dir` leaves its result.
pub fn result_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("result-{index}.json"))
}

/// A study job's result as the worker writes it: the value, or why there is none.
pub type JobResult = std::result::Result<serde_json::Value, String>;

/// The simulations of one calibration point (`tasks.json` of a calibration batch).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Batch {
    /// The output directory whose evaluation log the tasks append to.
    pub store: PathBuf,
    /// What the tasks measure with.
    pub evaluator: WorkerEvaluator,
    /// The simulations, by array index.
    pub tasks: Vec<Task>,
}

/// How batches are submitted.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmExecutor {
    /// `--partition`; `None`: the cluster's default.
    pub partition: Option<String>,
    /// `--time` of each task (Slurm's formats, e.g. `30:00`); `None`: the partition's limit.
    pub time: Option<String>,
    /// `--cpus-per-task`: one simulation is one thread, so 1 unless the site asks for more.
    pub cpus_per_task: u32,
    /// More sbatch arguments, as given (`--slurm-extra`).
    pub extra: Vec<String>,
    /// The sbatch script, with [`WORKER_PLACEHOLDER`] where the task's command goes.
    pub template: String,
    /// The demcal binary the tasks run (the driver's own, on a path every node sees).
    pub program: PathBuf,
    /// What the tasks measure with.
    pub evaluator: WorkerEvaluator,
    /// Times a task that left no record is submitted again.
    pub retries: usize,
    /// Where the batches go (one directory each: tasks, script, task logs); every node must
    /// see it.
    pub batches: PathBuf,
}

/// Batches of studies submitted by this process (names their directories).
static STUDY_BATCHES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

impl SlurmExecutor {
    /// Batches of `evaluator` run by `program`, written under `batches`, with the default
    /// template and no site options.
    pub fn new(program: PathBuf, evaluator: WorkerEvaluator, batches: PathBuf) -> Self {
        Self {
            partition: None,
            time: None,
            cpus_per_task: 1,
            extra: Vec::new(),
            template: DEFAULT_TEMPLATE.to_string(),
            program,
            evaluator,
            retries: TASK_RETRIES,
            batches,
        }
    }

    /// Writes `batch` into `dir` (created, emptied of an earlier batch's files): `tasks.json`
    /// and the sbatch script `job.sh`.
    pub fn prepare(&self, dir: &Path, batch: &BatchFile) -> Result<()> {
        let n = match batch {
            BatchFile::Calibration(b) => b.tasks.len(),
            BatchFile::Jobs(j) => j.jobs.len(),
        };
        if n > MAX_ARRAY_TASKS {
            return Err(Error::Setup(format!(
                "a batch of {n} simulations is more than the {MAX_ARRAY_TASKS} tasks a Slurm \
                 array takes by default; use fewer seeds a point or a smaller grid"
            )));
        }
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::Io { path, source }
        };
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(io(dir))?;
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let tasks = dir.join("tasks.json");
        let text = serde_json::to_vec_pretty(batch).map_err(|e| Error::Parse {
            origin: tasks.display().to_string(),
            message: format!("cannot write the batch: {e}"),
        })?;
        write_atomic(&tasks, &text).map_err(io(&tasks))?;
        let worker = format!(
            "exec {} worker {} --index \"$SLURM_ARRAY_TASK_ID\"",
            shell_quote(&self.program.display().to_string()),
            shell_quote(&tasks.display().to_string())
        );
        let script = dir.join("job.sh");
        write_atomic(
            &script,
            self.template
                .replace(WORKER_PLACEHOLDER, &worker)
                .as_bytes(),
        )
        .map_err(io(&script))
    }

    /// Submits the tasks `indices` of the batch in `dir` as one array; returns the job id.
    pub fn submit(&self, dir: &Path, indices: &[usize]) -> Result<String> {
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable")
            .arg("--job-name=demcal")
            .arg(format!("--array={}", array_spec(indices)))
            .arg(format!("--output={}", dir.join("task-%a.log").display()))
            .arg(format!("--cpus-per-task={}", self.cpus_per_task));
        if let Some(p) = &self.partition {
            cmd.arg(format!("--partition={p}"));
        }
        if let Some(t) = &self.time {
            cmd.arg(format!("--time={t}"));
        }
        cmd.args(&self.extra).arg(dir.join("job.sh"));
        let out = run(&mut cmd, "sbatch")?;
        // `--parsable`: "jobid" or "jobid;cluster".
        let id = out.split(';').next().unwrap_or("").trim().to_string();
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
            return Err(Error::Setup(format!(
                "sbatch printed '{out}', not a job id"
            )));
        }
        Ok(id)
    }

    /// Runs a study's `jobs` as one array (`name` tells `demcal worker` how to run each) and
    /// returns their results in order; `done(i, result)` hears of each as it is read. A job
    /// that left no result is submitted again, [`SlurmExecutor::retries`] times, and then is
    /// an error result naming its log. A stop request cancels the array ([`Error::Interrupted`]).
    pub fn map_jobs<T: Serialize, R: serde::de::DeserializeOwned>(
        &self,
        name: &str,
        jobs: &[T],
        done: &dyn Fn(usize, &std::result::Result<R, String>),
    ) -> Result<Vec<std::result::Result<R, String>>> {
        let n = STUDY_BATCHES.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let dir = self
            .batches
            .join(format!("{name}-{}-{n:04}", std::process::id()));
        let jobs = jobs
            .iter()
            .map(serde_json::to_value)
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::Setup(format!("cannot write a {name} job: {e}")))?;
        let count = jobs.len();
        self.prepare(
            &dir,
            &BatchFile::Jobs(JobBatch {
                name: name.to_string(),
                jobs,
            }),
        )?;
        let mut results: Vec<Option<std::result::Result<R, String>>> =
            (0..count).map(|_| None).collect();
        let (_, stopped) = self.run_batch(
            &dir,
            count,
            &mut |missing| {
                Ok(missing
                    .into_iter()
                    .filter(|&i| {
                        let Ok(text) = std::fs::read_to_string(result_path(&dir, i)) else {
                            return true;
                        };
                        let r = match serde_json::from_str::<JobResult>(&text) {
                            Ok(Ok(v)) => serde_json::from_value(v).map_err(|e| e.to_string()),
                            Ok(Err(e)) => Err(e),
                            Err(e) => Err(format!("unreadable result: {e}")),
                        };
                        done(i, &r);
                        results[i] = Some(r);
                        false
                    })
                    .collect())
            },
            &|_, _| {},
        )?;
        if stopped {
            return Err(Error::Interrupted);
        }
        Ok(results
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                r.unwrap_or_else(|| {
                    Err(format!(
                        "the array task left no result in {} tries (failed, out of time or \
                         cancelled); its log: {}",
                        self.retries + 1,
                        dir.join(format!("task-{i}.log")).display()
                    ))
                })
            })
            .collect())
    }

    /// Submits the `count` tasks of the batch in `dir` as one array and waits for it; then
    /// `missing_after(indices)` says which of them left no result, and those are submitted
    /// again, [`SlurmExecutor::retries`] times (`resubmitted(attempt, n)` hears of each). Returns
    /// the indices still missing, and whether a stop request cancelled the array (the results
    /// of the tasks that finished are read all the same).
    pub fn run_batch(
        &self,
        dir: &Path,
        count: usize,
        missing_after: &mut dyn FnMut(Vec<usize>) -> Result<Vec<usize>>,
        resubmitted: &dyn Fn(usize, usize),
    ) -> Result<(Vec<usize>, bool)> {
        let mut missing: Vec<usize> = (0..count).collect();
        for attempt in 0..=self.retries {
            if attempt > 0 {
                resubmitted(attempt, missing.len());
            }
            let id = self.submit(dir, &missing)?;
            let waited = self.wait(&id);
            missing = missing_after(missing)?;
            match waited {
                Err(Error::Interrupted) => return Ok((missing, true)),
                r => r?,
            }
            if missing.is_empty() {
                break;
            }
        }
        Ok((missing, false))
    }

    /// Waits until job `id` has left the queue. A stop request cancels it (`scancel`), waits
    /// for its tasks to end, and returns [`Error::Interrupted`].
    pub fn wait(&self, id: &str) -> Result<()> {
        let mut pause = Duration::from_millis(50);
        let mut cancelled = false;
        loop {
            if !cancelled && crate::interrupt::requested() {
                cancel(id)?;
                cancelled = true;
            }
            if !in_queue(id)? {
                return if cancelled {
                    Err(Error::Interrupted)
                } else {
                    Ok(())
                };
            }
            std::thread::sleep(pause);
            pause = (pause * 3 / 2).min(MAX_POLL);
        }
    }
}

/// Whether `t` is a time limit sbatch takes: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`,
/// `D-HH:MM:SS`, or `UNLIMITED` / `infinite`; the error says what is allowed.
pub fn check_time(t: &str) -> std::result::Result<(), String> {
    let allowed = "sbatch's formats are MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS or \
                   UNLIMITED (e.g. 30, 1:30:00, 2-0)";
    if t.eq_ignore_ascii_case("unlimited") || t.eq_ignore_ascii_case("infinite") {
        return Ok(());
    }
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let fields: Vec<&str> = rest.split(':').collect();
    let numbers = days
        .into_iter()
        .chain(fields.iter().copied())
        .all(|f| !f.is_empty() && f.len() <= 6 && f.bytes().all(|b| b.is_ascii_digit()));
    let shape = (1..=3).contains(&fields.len());
    let positive = t.bytes().any(|b| (b'1'..=b'9').contains(&b));
    if numbers && shape && positive {
        Ok(())
    } else {
        Err(format!("not a time limit: {allowed}, and more than zero"))
    }
}

/// Fails unless a Slurm cluster answers here (`sinfo` lists its partitions, `sbatch`, `squeue`
/// and `scancel` run) and has `partition`, when one is asked for; the error says which
/// partitions there are.
pub fn check_cluster(partition: Option<&str>) -> Result<()> {
    let listed = ["sbatch", "squeue", "scancel"]
        .into_iter()
        .try_for_each(|name| run(Command::new(name).arg("--version"), name).map(drop))
        .and_then(|()| {
            run(
                Command::new("sinfo").args(["--noheader", "--format=%R"]),
                "sinfo",
            )
        })
        .map_err(|e| {
            let why = match e {
                Error::Setup(why) => why,
                other => other.to_string(),
            };
            Error::Setup(format!(
                "no Slurm cluster answers ({why}); on a login node, SLURM_CONF or the site's \
                 slurm.conf says where its controller is"
            ))
        })?;
    let partitions: Vec<&str> = listed.lines().map(str::trim).collect();
    match partition {
        Some(p) if !partitions.contains(&p) => Err(Error::Invalid {
            field: "--slurm-partition".into(),
            value: p.to_string(),
            allowed: format!("a partition of this cluster: {}", partitions.join(", ")),
        }),
        _ => Ok(()),
    }
}

/// Cancels job `id` (every task of the array).
pub fn cancel(id: &str) -> Result<()> {
    run(Command::new("scancel").arg(id), "scancel").map(drop)
}

/// Whether job `id` still has a task pending, running or completing.
fn in_queue(id: &str) -> Result<bool> {
    let out = Command::new("squeue")
        .args(["--noheader", "--format=%i", "--jobs", id])
        .output()
        .map_err(|e| Error::Setup(format!("cannot run squeue: {e}")))?;
    if out.status.success() {
        return Ok(!String::from_utf8_lossy(&out.stdout).trim().is_empty());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    // A job that ended longer ago than the cluster's MinJobAge is unknown to it.
    if err.contains("Invalid job id") {
        return Ok(false);
    }
    Err(Error::Setup(format!(
        "squeue --jobs {id} failed: {}",
        err.trim()
    )))
}

/// Runs `cmd` and returns its stdout, or an error with its stderr.
fn run(cmd: &mut Command, name: &str) -> Result<String> {
    let out = cmd.output().map_err(|e| {
        Error::Setup(format!(
            "cannot run {name} ({e}): --executor slurm needs Slurm's commands on the PATH"
        ))
    })?;
    if !out.status.success() {
        return Err(Error::Setup(format!(
            "{name} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// `--array` of `indices` (ascending): runs as ranges, `0-3,5,7-8`.
pub fn array_spec(indices: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            indices[i].to_string()
        } else {
            format!("{}-{}", indices[i], indices[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// Single-quoted for sh.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Reads the batch file `path`.
pub fn read_batch(path: &Path) -> Result<BatchFile> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Parse {
        origin: path.display().to_string(),
        message: e.to_string(),
    })
}

/// What an array task does: runs task `index` of `batch` with `evaluator` and appends its
/// record (or, when the guard halted every retry, its halt) to the batch's log. Any other
/// failure is returned, and leaves no record: the driver submits the task again.
pub fn run_worker(
    batch: &Batch,
    index: usize,
    evaluator: &dyn Evaluator,
    progress: &Progress,
) -> Result<()> {
    let task = batch.tasks.get(index).ok_or_else(|| {
        Error::Setup(format!(
            "--index {index}: the batch has {} tasks (0 to {})",
            batch.tasks.len(),
            batch.tasks.len().saturating_sub(1)
        ))
    })?;
    let outcome = run_task(evaluator, task, progress);
    if let Some(halt) = outcome.halt {
        append_halt_to(&batch.store, halt)?;
    }
    let record = outcome.record?;
    progress.line(&format!(
        "{}: {:.4} {} ({:.1} s CPU)",
        task.describe(),
        record.measurement,
        record.unit,
        record.cpu_s
    ));
    append_to(&batch.store, record)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_limits_are_sbatch_formats() {
        for ok in [
            "30",
            "1:30",
            "1:30:00",
            "2-0",
            "2-12:00",
            "1-0:0:30",
            "UNLIMITED",
        ] {
            assert_eq!(check_time(ok), Ok(()), "{ok}");
        }
        for bad in [
            "",
            "0",
            "0:00",
            "-5",
            "1:2:3:4",
            "1h",
            "30 min",
            "1-",
            "1-1:2:3:4",
        ] {
            assert!(check_time(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn array_specs_are_ranges() {
        assert_eq!(array_spec(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_spec(&[1, 3, 4, 5, 9]), "1,3-5,9");
        assert_eq!(array_spec(&[7]), "7");
    }

    #[test]
    fn the_template_runs_the_worker_on_the_batch() {
        let dir = std::env::temp_dir().join(format!("demcal-slurm-prep-{}", std::process::id()));
        let exec = SlurmExecutor::new(
            PathBuf::from("/opt/it's/demcal"),
            WorkerEvaluator::StandIn,
            dir.clone(),
        );
        let batch = BatchFile::Calibration(Batch {
            store: dir.clone(),
            evaluator: WorkerEvaluator::StandIn,
            tasks: Vec::new(),
        });
        exec.prepare(&dir.join("b"), &batch).unwrap();
        let script = std::fs::read_to_string(dir.join("b/job.sh")).unwrap();
        let last = script.lines().last().unwrap();
        assert!(
            last.starts_with(r"exec '/opt/it'\''s/demcal' worker '"),
            "{last}"
        );
        assert!(
            last.ends_with("tasks.json' --index \"$SLURM_ARRAY_TASK_ID\""),
            "{last}"
        );
        assert_eq!(read_batch(&dir.join("b/tasks.json")).unwrap(), batch);
        std::fs::remove_dir_all(&dir).ok();
    }
}
