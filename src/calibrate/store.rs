//! The evaluation log: one JSON line per finished simulation, appended as it finishes, read back
//! to resume an interrupted calibration.
//!
//! Every record carries the key that identifies a simulation (test, stage, parameters, seed,
//! fidelity, a fingerprint of the fixed part of the material and the physics version of the
//! test, [`TestKind::physics_version`](crate::procedures::TestKind::physics_version)) and what it measured. A rerun
//! with the same output directory looks each simulation up before running it. Floats are written
//! twice: as numbers for people and tools, and as IEEE-754 bit patterns (`bits`) so a resumed run
//! sees exactly the values the first run computed and takes exactly the same solver steps.
//!
//! The store survives what happens to files: the output directory is held by an exclusive lock
//! ([`OutLock`], the file `.demcal.lock`), so a second calibration on it refuses
//! ([`Error::Locked`]) instead of simulating every point again beside the first. A damaged line
//! (torn by a kill mid-write, garbage, bytes that are not UTF-8) is skipped and named by its line
//! number ([`EvaluationStore::damage`]); the log is then repaired: the original is kept as
//! `evaluations.jsonl.bak-<unix time>` and the log is rewritten atomically (a temporary file
//! renamed over it) without the damaged lines, so a later run neither re-reads nor re-reports
//! them.
//!
//! A simulation the guard halted on every retry is kept beside it, in `halted.jsonl` (written
//! only when one halts), under the same key: a resumed calibration drops that seed again without
//! simulating it (a dry-sand box fill with a pinched grain halted all three attempts, about three
//! minutes of CPU, on every resume).
use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::slide::FailureKind;
use crate::procedures::{Fidelity, TestKind};

/// File name of the evaluation log inside the output directory.
pub const EVALUATIONS_FILE: &str = "evaluations.jsonl";

/// File name of the log of simulations the guard halted on every retry.
pub const HALTED_FILE: &str = "halted.jsonl";

/// File name of the lock that holds an output directory for one calibration.
pub const LOCK_FILE: &str = ".demcal.lock";

/// The output directories this process holds, so every holder in it shares one lock.
static HELD: Mutex<Vec<(PathBuf, Weak<File>)>> = Mutex::new(Vec::new());

/// An exclusive hold on an output directory (an OS file lock on `.demcal.lock` inside it),
/// released when the last clone is dropped or the process ends, however it ends. Holders in
/// one process share it ([`OutLock::acquire`] again is free); another process is refused.
#[derive(Debug, Clone)]
pub struct OutLock {
    _file: Arc<File>,
    dir: PathBuf,
}

impl OutLock {
    /// Locks `dir` (which must exist) for this process, or fails with [`Error::Locked`] when
    /// another process holds it.
    pub fn acquire(dir: &Path) -> Result<Self> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::Io { path, source }
        };
        let canonical = dir.canonicalize().map_err(io(dir))?;
        let mut held = HELD.lock().unwrap_or_else(|p| p.into_inner());
        held.retain(|(_, w)| w.strong_count() > 0);
        if let Some(file) = held
            .iter()
            .find(|(d, _)| *d == canonical)
            .and_then(|(_, w)| w.upgrade())
        {
            return Ok(Self {
                _file: file,
                dir: dir.to_path_buf(),
            });
        }
        let lock = canonical.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&lock)
            .map_err(io(&lock))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&lock)
                    .ok()
                    .map(|t| t.trim().to_string())
                    .filter(|t| !t.is_empty())
                    .unwrap_or_else(|| "a process that is starting".into());
                return Err(Error::Locked {
                    dir: dir.to_path_buf(),
                    lock,
                    holder,
                });
            }
            Err(TryLockError::Error(source)) => return Err(io(&lock)(source)),
        }
        // Who holds it, for the message of the one refused (best effort: the lock is what
        // counts, not this text).
        let _ = file.set_len(0).and_then(|()| {
            write!(
                file,
                "pid {} since unix time {}",
                std::process::id(),
                now_unix()
            )
        });
        let file = Arc::new(file);
        held.push((canonical, Arc::downgrade(&file)));
        Ok(Self {
            _file: file,
            dir: dir.to_path_buf(),
        })
    }

    /// The directory held.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// A line of a log that could not be read back, by its number (from 1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DamagedLine {
    /// The log file.
    pub file: PathBuf,
    /// Line number, from 1.
    pub line: usize,
    /// Why it was skipped: not UTF-8, torn (no end of line), not a record.
    pub why: String,
}

impl std::fmt::Display for DamagedLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: line {} skipped: {}",
            self.file.display(),
            self.line,
            self.why
        )
    }
}

/// One finished simulation, as written to `evaluations.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRecord {
    /// Which test.
    pub test: TestKind,
    /// Calibration stage, e.g. `volume`, `slide:steel`, `repose`.
    pub stage: String,
    /// Every calibrated parameter of the simulated material, by dotted key.
    pub parameters: BTreeMap<String, f64>,
    /// Random seed of the run.
    pub seed: u64,
    /// Fidelity preset of the run.
    pub fidelity: Fidelity,
    /// Fingerprint of the material's fixed (not calibrated) properties.
    pub material: String,
    /// The test's [physics version](crate::procedures::TestKind::physics_version) in the build
    /// that ran it (1 in records written before it was kept).
    #[serde(default = "first_physics")]
    pub physics: u32,
    /// The measured value.
    pub measurement: f64,
    /// Unit of `measurement`.
    pub unit: String,
    /// The test's own scatter, same unit.
    pub scatter: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// CPU time of the thread that ran it, s (0 in records written before it was kept).
    #[serde(default)]
    pub cpu_s: f64,
    /// Simulated time, s.
    pub sim_s: f64,
    /// Number of particles.
    pub particles: usize,
    /// Warnings of the run.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Seconds since the Unix epoch when the run finished.
    #[serde(default)]
    pub timestamp: u64,
    /// Exact bit patterns (hex) of `parameters`, `measurement` and `scatter`.
    #[serde(default)]
    pub bits: BTreeMap<String, String>,
    /// How the slide test's bed gave way (sliding on the surface or inside the bulk).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure_mode: Option<FailureKind>,
    /// Pictures the evaluator drew of this run (`demcal calibrate`: `runs/<n>_<test>_seed<s>/`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plots: Vec<String>,
}

impl EvaluationRecord {
    /// Fills [`EvaluationRecord::bits`] from the float fields.
    pub fn with_bits(mut self) -> Self {
        let mut bits = parameter_bits(&self.parameters);
        bits.insert("measurement".into(), hex(self.measurement));
        bits.insert("scatter".into(), hex(self.scatter));
        self.bits = bits;
        self
    }

    /// Restores the float fields from [`EvaluationRecord::bits`] where present and well formed.
    fn restore_bits(mut self) -> Self {
        restore_parameters(&mut self.parameters, &self.bits);
        if let Some(x) = from_hex(&self.bits, "measurement") {
            self.measurement = x;
        }
        if let Some(x) = from_hex(&self.bits, "scatter") {
            self.scatter = x;
        }
        self
    }

    /// The key this record answers.
    pub fn key(&self) -> EvalKey {
        EvalKey::new(
            self.test,
            &self.stage,
            &self.parameters,
            self.seed,
            self.fidelity,
            &self.material,
            self.physics,
        )
    }
}

/// A simulation whose every retry the guard halted, as written to `halted.jsonl`: its key and the
/// last attempt's halt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HaltRecord {
    /// Which test.
    pub test: TestKind,
    /// Calibration stage.
    pub stage: String,
    /// Every calibrated parameter of the simulated material, by dotted key.
    pub parameters: BTreeMap<String, f64>,
    /// Random seed of the run (its retries ran others: see the warnings of the calibration).
    pub seed: u64,
    /// Fidelity preset of the run.
    pub fidelity: Fidelity,
    /// Fingerprint of the material's fixed properties.
    pub material: String,
    /// The test's [physics version](crate::procedures::TestKind::physics_version) in the build
    /// that ran it.
    pub physics: u32,
    /// Simulated time at which the last attempt halted, s.
    pub time: f64,
    /// Step at which it halted.
    pub step: u64,
    /// What the guard saw.
    pub what: String,
    /// What the guard advised.
    pub advice: String,
    /// CPU seconds of all the attempts.
    pub cpu_s: f64,
    /// Seconds since the Unix epoch when the last attempt halted.
    pub timestamp: u64,
    /// Exact bit patterns (hex) of `parameters`.
    #[serde(default)]
    pub bits: BTreeMap<String, String>,
}

impl HaltRecord {
    /// The record of the simulation `key` when `error` is the guard's halt (`None` for any
    /// other error), with the CPU seconds of all its attempts.
    pub fn of(key: &EvalKey, error: &Error, cpu_s: f64) -> Option<Self> {
        let Error::Unstable {
            time,
            step,
            what,
            advice,
        } = error
        else {
            return None;
        };
        Some(Self {
            test: key.test,
            stage: key.stage.clone(),
            parameters: key
                .parameters
                .iter()
                .map(|(k, v)| (k.clone(), f64::from_bits(*v)))
                .collect(),
            seed: key.seed,
            fidelity: key.fidelity,
            material: key.material.clone(),
            physics: key.physics,
            time: *time,
            step: *step,
            what: what.clone(),
            advice: advice.clone(),
            cpu_s,
            timestamp: now_unix(),
            bits: Default::default(),
        })
    }

    /// The key this record answers.
    pub fn key(&self) -> EvalKey {
        EvalKey::new(
            self.test,
            &self.stage,
            &self.parameters,
            self.seed,
            self.fidelity,
            &self.material,
            self.physics,
        )
    }

    /// The guard's error, as the simulation returned it.
    pub fn error(&self) -> Error {
        Error::Unstable {
            time: self.time,
            step: self.step,
            what: self.what.clone(),
            advice: self.advice.clone(),
        }
    }
}

fn parameter_bits(parameters: &BTreeMap<String, f64>) -> BTreeMap<String, String> {
    parameters
        .iter()
        .map(|(k, v)| (format!("parameters.{k}"), hex(*v)))
        .collect()
}

fn restore_parameters(parameters: &mut BTreeMap<String, f64>, bits: &BTreeMap<String, String>) {
    for (k, v) in parameters.iter_mut() {
        if let Some(x) = from_hex(bits, &format!("parameters.{k}")) {
            *v = x;
        }
    }
}

fn from_hex(bits: &BTreeMap<String, String>, key: &str) -> Option<f64> {
    bits.get(key)
        .and_then(|h| u64::from_str_radix(h, 16).ok())
        .map(f64::from_bits)
}

fn first_physics() -> u32 {
    1
}

/// What identifies one simulation: parameters compared bit for bit.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct EvalKey {
    /// Which test.
    pub test: TestKind,
    /// Calibration stage.
    pub stage: String,
    /// Parameters as IEEE-754 bit patterns.
    pub parameters: BTreeMap<String, u64>,
    /// Random seed.
    pub seed: u64,
    /// Fidelity preset.
    pub fidelity: Fidelity,
    /// Fingerprint of the fixed material properties.
    pub material: String,
    /// The test's [physics version](crate::procedures::TestKind::physics_version).
    pub physics: u32,
}

impl EvalKey {
    /// The key of a simulation of `test` at `parameters` (compared bit for bit).
    pub fn new(
        test: TestKind,
        stage: &str,
        parameters: &BTreeMap<String, f64>,
        seed: u64,
        fidelity: Fidelity,
        material: &str,
        physics: u32,
    ) -> Self {
        Self {
            test,
            stage: stage.to_string(),
            parameters: parameters
                .iter()
                .map(|(k, v)| (k.clone(), v.to_bits()))
                .collect(),
            seed,
            fidelity,
            material: material.to_string(),
            physics,
        }
    }
}

/// The evaluation log of one output directory: records read at open, appended as runs finish.
#[derive(Debug)]
pub struct EvaluationStore {
    path: PathBuf,
    file: File,
    known: HashMap<EvalKey, EvaluationRecord>,
    halted: HashMap<EvalKey, HaltRecord>,
    damage: Vec<String>,
    skipped_lines: usize,
    _lock: OutLock,
}

impl EvaluationStore {
    /// Locks `dir` ([`OutLock`]), opens (creating if needed) `dir/evaluations.jsonl` and reads
    /// every record; damaged lines are skipped and the log repaired (module docs).
    pub fn open(dir: &Path) -> Result<Self> {
        let lock = OutLock::acquire(dir)?;
        Self::read(dir, lock)
    }

    /// Reads the logs of `dir`, held by `lock`, again: the records other processes appended
    /// since (the array tasks of [`super::slurm`], through [`append_to`]) join the ones known.
    /// A damaged line is repaired as at open ([`EvaluationStore::damage`] then names it).
    pub fn refresh(&mut self) -> Result<()> {
        *self = Self::read(&self.dir(), self._lock.clone())?;
        Ok(())
    }

    fn read(dir: &Path, lock: OutLock) -> Result<Self> {
        let path = dir.join(EVALUATIONS_FILE);
        let mut damage = Vec::new();
        let (known, skipped) = read_and_repair(&path, &mut damage, |rec: EvaluationRecord| {
            let rec = rec.restore_bits();
            (rec.key(), rec)
        })?;
        let halted_path = dir.join(HALTED_FILE);
        let (halted, skipped_halts) =
            read_and_repair(&halted_path, &mut damage, |mut h: HaltRecord| {
                restore_parameters(&mut h.parameters, &h.bits);
                (h.key(), h)
            })?;
        let file = open_for_append(&path)?;
        Ok(Self {
            path,
            file,
            known,
            halted,
            damage,
            skipped_lines: skipped + skipped_halts,
            _lock: lock,
        })
    }

    /// What was wrong with the logs at open, one message a damaged line (with its number) and
    /// one for the repair; empty when nothing was.
    pub fn damage(&self) -> &[String] {
        &self.damage
    }

    /// The output directory the log is in.
    pub fn dir(&self) -> PathBuf {
        self.path.parent().unwrap_or(Path::new(".")).to_path_buf()
    }

    /// The log file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of records read at open or appended since.
    pub fn len(&self) -> usize {
        self.known.len()
    }

    /// True if the log holds no record.
    pub fn is_empty(&self) -> bool {
        self.known.is_empty()
    }

    /// Lines that could not be parsed at open (a torn last line after a kill, for instance).
    pub fn skipped_lines(&self) -> usize {
        self.skipped_lines
    }

    /// The recorded simulation with this key, if any.
    pub fn get(&self, key: &EvalKey) -> Option<&EvaluationRecord> {
        self.known.get(key)
    }

    /// The simulation with this key the guard halted on every retry, if any.
    pub fn halted(&self, key: &EvalKey) -> Option<&HaltRecord> {
        self.halted.get(key)
    }

    /// Appends one record as a single line, flushes and syncs it to disk.
    pub fn append(&mut self, record: EvaluationRecord) -> Result<()> {
        let record = record.with_bits();
        write_line(&mut self.file, &self.path, &record)?;
        self.known.insert(record.key(), record);
        Ok(())
    }

    /// Appends a simulation the guard halted on every retry to `halted.jsonl` (created by the
    /// first one).
    pub fn append_halt(&mut self, halt: HaltRecord) -> Result<()> {
        let halt = append_halt_to(&self.dir(), halt)?;
        self.halted.insert(halt.key(), halt);
        Ok(())
    }
}

/// Appends `record` to the evaluation log of `dir` from a process that does not hold it (an
/// array task of [`super::slurm`]): one line, written under the log's file lock, so writers in
/// any number of processes never interleave or tear each other's lines.
pub fn append_to(dir: &Path, record: EvaluationRecord) -> Result<()> {
    let path = dir.join(EVALUATIONS_FILE);
    write_line(&mut open_for_append(&path)?, &path, &record.with_bits())
}

/// [`append_to`] for `halted.jsonl`; returns the record as written (with its bits).
pub fn append_halt_to(dir: &Path, mut halt: HaltRecord) -> Result<HaltRecord> {
    halt.bits = parameter_bits(&halt.parameters);
    let path = dir.join(HALTED_FILE);
    write_line(&mut open_for_append(&path)?, &path, &halt)?;
    Ok(halt)
}

/// Reads every record of the JSON-lines log `path` (none if it does not exist) into a map, with
/// the number of lines skipped. Each damaged line (not UTF-8, not a record, torn) is reported in
/// `damage` by its number; then the log is repaired: copied to `<name>.bak-<unix time>` and
/// rewritten atomically with its good lines only. A repair that fails is reported, not an error
/// (the damaged lines are then skipped again next time).
fn read_and_repair<R: serde::de::DeserializeOwned, V>(
    path: &Path,
    damage: &mut Vec<String>,
    entry: impl Fn(R) -> (EvalKey, V),
) -> Result<(HashMap<EvalKey, V>, usize)> {
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(source) => {
            return Err(Error::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let torn_tail = !bytes.is_empty() && !bytes.ends_with(b"\n");
    let mut map = HashMap::new();
    let mut good: Vec<&[u8]> = Vec::new();
    let mut damaged = Vec::new();
    let lines: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
    let count = if bytes.ends_with(b"\n") {
        lines.len() - 1
    } else {
        lines.len()
    };
    for (i, raw) in lines.iter().take(count).enumerate() {
        let last = i + 1 == count;
        let why = match std::str::from_utf8(raw) {
            Err(e) => Some(format!("not UTF-8 (byte {})", e.valid_up_to() + 1)),
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => match serde_json::from_str::<R>(line) {
                Ok(r) => {
                    let (k, v) = entry(r);
                    map.insert(k, v);
                    good.push(raw);
                    None
                }
                Err(_) if last && torn_tail => {
                    Some("torn (no end of line: a run killed while writing it)".to_string())
                }
                Err(e) => Some(format!("not a record ({e})")),
            },
        };
        if let Some(why) = why {
            damaged.push(DamagedLine {
                file: path.to_path_buf(),
                line: i + 1,
                why,
            });
        }
    }
    let skipped = damaged.len();
    // At most a few lines a file in the warnings: a log of garbage is one message, not 10 000.
    const SHOWN: usize = 5;
    damage.extend(damaged.iter().take(SHOWN).map(|d| d.to_string()));
    if skipped > SHOWN {
        damage.push(format!(
            "{}: {} more damaged line(s) skipped",
            path.display(),
            skipped - SHOWN
        ));
    }
    if skipped > 0 {
        match repair(path, &bytes, &good) {
            Ok(backup) => damage.push(format!(
                "{}: rewritten without the {skipped} damaged line(s); the original is kept as {}",
                path.display(),
                backup.display()
            )),
            Err(e) => damage.push(format!(
                "{}: could not be repaired ({e}); its damaged lines are skipped",
                path.display()
            )),
        }
    }
    Ok((map, skipped))
}

/// Keeps `original` (the bytes of `path`) as `<path>.bak-<unix time>` and replaces `path` by
/// `good` (one line each), atomically; returns the copy's path.
fn repair(path: &Path, original: &[u8], good: &[&[u8]]) -> Result<PathBuf> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stamp = now_unix();
    let mut backup = path.with_file_name(format!("{name}.bak-{stamp}"));
    let mut n = 1;
    while backup.exists() && n < 1000 {
        backup = path.with_file_name(format!("{name}.bak-{stamp}-{n}"));
        n += 1;
    }
    write_atomic(&backup, original).map_err(io(&backup))?;
    let mut text = Vec::with_capacity(original.len());
    for line in good {
        text.extend_from_slice(line);
        text.push(b'\n');
    }
    write_atomic(path, &text).map_err(io(path))?;
    Ok(backup)
}

/// Writes `bytes` to `path` through a temporary file in the same directory, synced and renamed
/// into place: a reader (or a crash) sees the old file or the new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Whether `path` exists and its last byte is not an end of line (a torn last line).
fn ends_torn(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = File::open(path) else {
        return false;
    };
    let mut last = [0u8; 1];
    f.seek(SeekFrom::End(-1))
        .and_then(|_| f.read_exact(&mut last))
        .is_ok_and(|()| last[0] != b'\n')
}

/// Opens `path` for appending, creating it if needed.
fn open_for_append(path: &Path) -> Result<File> {
    OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })
}

/// Writes `value` as one JSON line, flushed and synced to disk, under an exclusive lock on the
/// file: other writers (array tasks on other nodes, through [`append_to`]) wait, so no two
/// lines interleave, and a line a killed writer tore is ended first.
fn write_line(file: &mut File, path: &Path, value: &impl Serialize) -> Result<()> {
    let mut line = serde_json::to_string(value).map_err(|e| Error::Parse {
        origin: path.display().to_string(),
        message: format!("cannot serialise a log record: {e}"),
    })?;
    line.push('\n');
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    file.lock().map_err(io)?;
    if ends_torn(path) {
        line.insert(0, '\n');
    }
    let written = file
        .write_all(line.as_bytes())
        .and_then(|()| file.flush())
        .and_then(|()| file.sync_data());
    let _ = file.unlock();
    written.map_err(io)
}

/// Hex bit pattern of a float.
fn hex(x: f64) -> String {
    format!("{:016x}", x.to_bits())
}

/// Fingerprint (FNV-1a, hex) of the material with every calibrated value and the targets blanked,
/// so records stay valid while calibration changes them but not if the grain itself changes.
pub fn material_fingerprint(spec: &MaterialSpec) -> String {
    let mut s = spec.clone();
    s.name.clear();
    s.particle.density = 0.0;
    s.particle.friction = 0.0;
    s.particle.rolling_friction = 0.0;
    for surface in s.surfaces.values_mut() {
        surface.friction = 0.0;
        surface.rolling_friction = 0.0;
    }
    s.targets = Default::default();
    let text = serde_json::to_string(&s).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The calibrated parameters of a material, by dotted key.
pub fn calibrated_parameters(spec: &MaterialSpec) -> BTreeMap<String, f64> {
    let mut p = BTreeMap::new();
    p.insert("particle.density".into(), spec.particle.density);
    p.insert("particle.friction".into(), spec.particle.friction);
    p.insert(
        "particle.rolling_friction".into(),
        spec.particle.rolling_friction,
    );
    for (name, s) in &spec.surfaces {
        p.insert(format!("surfaces.{name}.friction"), s.friction);
        p.insert(
            format!("surfaces.{name}.rolling_friction"),
            s.rolling_friction,
        );
    }
    p
}

/// Seconds since the Unix epoch (0 if the clock is before it).
pub fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped stores are keyed by their specs' fingerprints: a change to what a spec
    /// serialises (a new optional table, a renamed key) must leave a spec without it as it was.
    #[test]
    fn shipped_stores_match_their_specs() {
        let shipped = [
            (
                include_str!("../../fixtures/calibrated/dry_sand.toml"),
                include_str!("../../fixtures/calibrated/dry_sand.evaluations.jsonl"),
            ),
            (
                include_str!("../../fixtures/calibrated/wheat.toml"),
                include_str!("../../fixtures/calibrated/wheat.evaluations.jsonl"),
            ),
            (
                include_str!("../../fixtures/calibrated/plastic_pellets.toml"),
                include_str!("../../fixtures/calibrated/plastic_pellets.evaluations.jsonl"),
            ),
        ];
        for (toml, store) in shipped {
            let spec = MaterialSpec::from_toml_str(toml, "<shipped>", &[]).expect("spec");
            let first = store.lines().next().expect("a record");
            let record: EvaluationRecord = serde_json::from_str(first).expect("record");
            assert_eq!(
                material_fingerprint(&spec),
                record.material,
                "{}",
                spec.name
            );
        }
    }

    fn halt(seed: u64) -> HaltRecord {
        HaltRecord {
            test: TestKind::Volume,
            stage: "volume".into(),
            parameters: BTreeMap::from([("particle.density".into(), 2650.0 / 3.0)]),
            seed,
            fidelity: Fidelity::Quick,
            material: "abc".into(),
            physics: TestKind::Volume.physics_version(),
            time: 2.45,
            step: 2365,
            what: "overlap".into(),
            advice: "stiffen".into(),
            cpu_s: 1.0,
            timestamp: 0,
            bits: Default::default(),
        }
    }

    #[test]
    fn halts_survive_a_reopen_exactly_and_a_torn_line_loses_only_itself() {
        let dir = std::env::temp_dir().join(format!("demcal-halts-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut store = EvaluationStore::open(&dir).unwrap();
        assert!(!dir.join(HALTED_FILE).exists(), "created before any halt");
        store.append_halt(halt(2)).unwrap();
        // Killed while writing the next one.
        let mut f = OpenOptions::new()
            .append(true)
            .open(dir.join(HALTED_FILE))
            .unwrap();
        f.write_all(b"{\"test\":\"volume\",\"sta").unwrap();
        drop((f, store));
        let mut store = EvaluationStore::open(&dir).unwrap();
        assert_eq!(store.skipped_lines(), 1);
        store.append_halt(halt(3)).unwrap();
        let store = EvaluationStore::open(&dir).unwrap();
        for seed in [2, 3] {
            let h = store.halted(&halt(seed).key()).expect("kept");
            assert_eq!(h.parameters, halt(seed).parameters, "bit for bit");
            assert!(matches!(h.error(), Error::Unstable { step: 2365, .. }));
        }
        assert!(store.halted(&halt(4).key()).is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn record(seed: u64, writer: usize) -> EvaluationRecord {
        EvaluationRecord {
            test: TestKind::Slide,
            stage: format!("slide:writer{writer}"),
            parameters: BTreeMap::from([("surfaces.steel.friction".into(), 0.1 + seed as f64)]),
            seed,
            fidelity: Fidelity::Quick,
            material: "abc".into(),
            physics: TestKind::Slide.physics_version(),
            measurement: 20.0 / 3.0,
            unit: "deg".into(),
            scatter: 0.1,
            wall_s: 1.0,
            cpu_s: 1.0,
            sim_s: 1.0,
            particles: 10,
            // Lines of 20 kB: far beyond what one write() is atomic for on a pipe or NFS.
            warnings: vec![format!("writer {writer} ").repeat(2000)],
            timestamp: 0,
            bits: Default::default(),
            failure_mode: None,
            plots: Vec::new(),
        }
    }

    /// Array tasks append to one log at once; the log's file lock keeps every line whole, and
    /// the driver's refresh reads every one of them.
    #[test]
    fn concurrent_writers_never_tear_a_line() {
        let dir = std::env::temp_dir().join(format!("demcal-writers-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut store = EvaluationStore::open(&dir).unwrap();
        let (writers, each) = (8, 40);
        std::thread::scope(|s| {
            for w in 0..writers {
                let dir = &dir;
                s.spawn(move || {
                    for seed in 0..each {
                        append_to(dir, record(seed, w)).unwrap();
                    }
                });
            }
        });
        let text = std::fs::read_to_string(dir.join(EVALUATIONS_FILE)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), writers * each as usize);
        for line in lines {
            let r: EvaluationRecord = serde_json::from_str(line).expect("a whole record a line");
            let w: usize = r.stage.trim_start_matches("slide:writer").parse().unwrap();
            assert_eq!(r.warnings[0], format!("writer {w} ").repeat(2000));
        }
        assert!(store.is_empty());
        store.refresh().unwrap();
        assert_eq!(store.len(), writers * each as usize);
        assert!(store.damage().is_empty());
        let back = store.get(&record(7, 3).key()).expect("refreshed");
        assert_eq!(back.measurement.to_bits(), (20.0f64 / 3.0).to_bits());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
