//! The evaluation log: one JSON line per finished simulation, appended as it finishes, read back
//! to resume an interrupted calibration.
//!
//! Every record carries the key that identifies a simulation (test, stage, parameters, seed,
//! fidelity, a fingerprint of the fixed part of the material and the physics version of the
//! build, [`PHYSICS_VERSION`](crate::procedures::PHYSICS_VERSION)) and what it measured. A rerun
//! with the same output directory looks each simulation up before running it. Floats are written
//! twice: as numbers for people and tools, and as IEEE-754 bit patterns (`bits`) so a resumed run
//! sees exactly the values the first run computed and takes exactly the same solver steps. A torn
//! last line (the process was killed while writing) is skipped, not an error.
//!
//! A simulation the guard halted on every retry is kept beside it, in `halted.jsonl` (written
//! only when one halts), under the same key: a resumed calibration drops that seed again without
//! simulating it (a dry-sand box fill with a pinched grain halted all three attempts, about three
//! minutes of CPU, on every resume).
use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::procedures::slide::FailureKind;
use crate::procedures::{Fidelity, TestKind};

/// File name of the evaluation log inside the output directory.
pub const EVALUATIONS_FILE: &str = "evaluations.jsonl";

/// File name of the log of simulations the guard halted on every retry.
pub const HALTED_FILE: &str = "halted.jsonl";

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
    /// [`PHYSICS_VERSION`](crate::procedures::PHYSICS_VERSION) of the build that ran it (1 in records written before it was kept).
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
    /// [`PHYSICS_VERSION`](crate::procedures::PHYSICS_VERSION) of the build that ran it.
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
    /// [`PHYSICS_VERSION`](crate::procedures::PHYSICS_VERSION) of the run.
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
    skipped_lines: usize,
}

impl EvaluationStore {
    /// Opens (creating if needed) `dir/evaluations.jsonl` and reads every complete record.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join(EVALUATIONS_FILE);
        let (known, skipped, torn_tail) = read_lines(&path, |rec: EvaluationRecord| {
            let rec = rec.restore_bits();
            (rec.key(), rec)
        })?;
        let halted_path = dir.join(HALTED_FILE);
        let (halted, skipped_halts, torn_halt) = read_lines(&halted_path, |mut h: HaltRecord| {
            restore_parameters(&mut h.parameters, &h.bits);
            (h.key(), h)
        })?;
        if torn_halt {
            open_for_append(&halted_path, true)?;
        }
        let skipped_lines = skipped + skipped_halts;
        let file = open_for_append(&path, torn_tail)?;
        Ok(Self {
            path,
            file,
            known,
            halted,
            skipped_lines,
        })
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
    pub fn append_halt(&mut self, mut halt: HaltRecord) -> Result<()> {
        halt.bits = parameter_bits(&halt.parameters);
        let path = self.path.with_file_name(HALTED_FILE);
        write_line(&mut open_for_append(&path, false)?, &path, &halt)?;
        self.halted.insert(halt.key(), halt);
        Ok(())
    }
}

/// Reads every complete JSON line of `path` (none if it does not exist) into a map, with the
/// number of lines that did not parse and whether the last line is torn.
fn read_lines<R: serde::de::DeserializeOwned, V>(
    path: &Path,
    entry: impl Fn(R) -> (EvalKey, V),
) -> Result<(HashMap<EvalKey, V>, usize, bool)> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(source) => {
            return Err(Error::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let torn_tail = !text.is_empty() && !text.ends_with('\n');
    let mut map = HashMap::new();
    let mut skipped = 0;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        match serde_json::from_str::<R>(line) {
            Ok(r) => {
                let (k, v) = entry(r);
                map.insert(k, v);
            }
            Err(_) => skipped += 1,
        }
    }
    Ok((map, skipped, torn_tail))
}

/// Opens `path` for appending, creating it if needed; after a torn last line (`torn`) the next
/// record starts on a fresh line, and the torn one stays unparseable and skipped.
fn open_for_append(path: &Path, torn: bool) -> Result<File> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    if torn {
        file.write_all(b"\n").map_err(io)?;
    }
    Ok(file)
}

/// Writes `value` as one JSON line, flushed and synced to disk.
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
    file.write_all(line.as_bytes()).map_err(io)?;
    file.flush().map_err(io)?;
    file.sync_data().map_err(io)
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

    fn halt(seed: u64) -> HaltRecord {
        HaltRecord {
            test: TestKind::Volume,
            stage: "volume".into(),
            parameters: BTreeMap::from([("particle.density".into(), 2650.0 / 3.0)]),
            seed,
            fidelity: Fidelity::Quick,
            material: "abc".into(),
            physics: crate::procedures::PHYSICS_VERSION,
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
}
