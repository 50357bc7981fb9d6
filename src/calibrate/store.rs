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
        let mut bits = BTreeMap::new();
        for (k, v) in &self.parameters {
            bits.insert(format!("parameters.{k}"), hex(*v));
        }
        bits.insert("measurement".into(), hex(self.measurement));
        bits.insert("scatter".into(), hex(self.scatter));
        self.bits = bits;
        self
    }

    /// Restores the float fields from [`EvaluationRecord::bits`] where present and well formed.
    fn restore_bits(mut self) -> Self {
        let get = |bits: &BTreeMap<String, String>, key: &str| {
            bits.get(key)
                .and_then(|h| u64::from_str_radix(h, 16).ok())
                .map(f64::from_bits)
        };
        for (k, v) in self.parameters.iter_mut() {
            if let Some(x) = get(&self.bits, &format!("parameters.{k}")) {
                *v = x;
            }
        }
        if let Some(x) = get(&self.bits, "measurement") {
            self.measurement = x;
        }
        if let Some(x) = get(&self.bits, "scatter") {
            self.scatter = x;
        }
        self
    }

    /// The key this record answers.
    pub fn key(&self) -> EvalKey {
        EvalKey {
            test: self.test,
            stage: self.stage.clone(),
            parameters: self
                .parameters
                .iter()
                .map(|(k, v)| (k.clone(), v.to_bits()))
                .collect(),
            seed: self.seed,
            fidelity: self.fidelity,
            material: self.material.clone(),
            physics: self.physics,
        }
    }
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

/// The evaluation log of one output directory: records read at open, appended as runs finish.
#[derive(Debug)]
pub struct EvaluationStore {
    path: PathBuf,
    file: File,
    known: HashMap<EvalKey, EvaluationRecord>,
    skipped_lines: usize,
}

impl EvaluationStore {
    /// Opens (creating if needed) `dir/evaluations.jsonl` and reads every complete record.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join(EVALUATIONS_FILE);
        let io = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let mut known = HashMap::new();
        let mut skipped_lines = 0;
        let mut torn_tail = false;
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                torn_tail = !text.is_empty() && !text.ends_with('\n');
                for line in text.lines().filter(|l| !l.trim().is_empty()) {
                    match serde_json::from_str::<EvaluationRecord>(line) {
                        Ok(rec) => {
                            let rec = rec.restore_bits();
                            known.insert(rec.key(), rec);
                        }
                        Err(_) => skipped_lines += 1,
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(e)),
        }
        let mut file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io)?;
        if torn_tail {
            // Start the next record on a fresh line; the torn one stays unparseable and skipped.
            file.write_all(b"\n").map_err(io)?;
        }
        Ok(Self {
            path,
            file,
            known,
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

    /// Appends one record as a single line, flushes and syncs it to disk.
    pub fn append(&mut self, record: EvaluationRecord) -> Result<()> {
        let record = record.with_bits();
        let mut line = serde_json::to_string(&record).map_err(|e| Error::Parse {
            origin: self.path.display().to_string(),
            message: format!("cannot serialise an evaluation record: {e}"),
        })?;
        line.push('\n');
        let io = |source| Error::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(line.as_bytes()).map_err(io)?;
        self.file.flush().map_err(io)?;
        self.file.sync_data().map_err(io)?;
        self.known.insert(record.key(), record);
        Ok(())
    }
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
