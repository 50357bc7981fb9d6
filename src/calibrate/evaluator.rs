//! What a calibration step calls to measure a material: real simulations or a cheap stand-in.
//!
//! The calibration loop only sees the [`Evaluator`] trait, so it can be tested (and
//! documented) against [`AnalyticEvaluator`], closed-form curves with seed-dependent noise,
//! while [`SimEvaluator`] runs the rapier tests of [`crate::procedures`].
use crate::error::Result;
use crate::material::MaterialSpec;
use crate::procedures::{self, Measurement, RunOptions, TestKind, Trace};

/// Measures one test for one material; called from several threads at once (one run a thread).
pub trait Evaluator: Sync {
    /// Runs `kind` on `spec` with `opts` (seed, fidelity, surface) and returns the measurement.
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement>;
}

/// The real thing: [`procedures::run`], one rapier world a call.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimEvaluator;

impl Evaluator for SimEvaluator {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        procedures::run(kind, spec, opts)
    }
}

/// A closed-form stand-in for the tests, for tests, examples and dry runs, whose tests depend
/// on the calibrated inputs as the real ones do ([`TestKind::depends_on`]).
///
/// - bulk density = grain density x (`packing` - `packing_per_friction` x (particle friction -
///   0.4)): a stronger bulk packs looser, the grain density only scales it;
/// - slide angle = atan(surface friction) in degrees + `slide_per_friction` x (particle friction
///   - 0.4): a weaker bulk slides earlier;
/// - angle of repose = 15 + 30 x particle friction degrees, clipped to [15, 60], plus
///   `heap_per_size` x (size - 1) for a heap `size` times the preset's (small heaps stand lower).
///
/// Each value gets a deterministic seed-dependent noise of at most `noise_deg` (angles) or
/// `noise_rel` (relative, density).
#[derive(Debug, Clone, Copy)]
pub struct AnalyticEvaluator {
    /// Solid fraction of the poured bulk at particle friction 0.4.
    pub packing: f64,
    /// How much the solid fraction falls per unit of particle friction (shipped materials:
    /// 0.06-0.1, from the 2-4 % their bulk rose when the repose stage lowered friction by 0.3).
    pub packing_per_friction: f64,
    /// How much the slide angle rises per unit of particle friction, deg.
    pub slide_per_friction: f64,
    /// How much the heap's angle rises per unit of fixture size, deg.
    pub heap_per_size: f64,
    /// Largest angle noise, deg.
    pub noise_deg: f64,
    /// Largest relative density noise.
    pub noise_rel: f64,
}

impl Default for AnalyticEvaluator {
    fn default() -> Self {
        Self {
            packing: 0.6,
            packing_per_friction: 0.1,
            slide_per_friction: 7.0,
            heap_per_size: 4.0,
            noise_deg: 0.1,
            noise_rel: 0.001,
        }
    }
}

impl AnalyticEvaluator {
    /// A stand-in whose tests do not move each other's measurements (every test depends on
    /// its own parameter only) and whose heaps do not depend on their size.
    pub fn independent() -> Self {
        Self {
            packing_per_friction: 0.0,
            slide_per_friction: 0.0,
            heap_per_size: 0.0,
            ..Self::default()
        }
    }

    /// The noise-free value of `kind` for `spec` on `surface`, at the preset's size.
    pub fn exact(&self, kind: TestKind, spec: &MaterialSpec, surface: Option<&str>) -> f64 {
        self.exact_sized(kind, spec, surface, 1.0)
    }

    /// The noise-free value of `kind` for `spec` on `surface`, on fixtures `size` times the
    /// preset's.
    pub fn exact_sized(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        surface: Option<&str>,
        size: f64,
    ) -> f64 {
        let bulk = spec.particle.friction - 0.4;
        match kind {
            TestKind::Volume => {
                (self.packing - self.packing_per_friction * bulk) * spec.particle.density
            }
            TestKind::Slide => {
                let mu = surface
                    .and_then(|s| spec.surfaces.get(s))
                    .or_else(|| spec.surfaces.values().next())
                    .map_or(0.0, |s| s.friction);
                mu.atan().to_degrees() + self.slide_per_friction * bulk
            }
            TestKind::Repose => {
                (15.0 + 30.0 * spec.particle.friction).clamp(15.0, 60.0)
                    + self.heap_per_size * (size - 1.0)
            }
            // Stand-ins that rise with particle friction like the real tests.
            TestKind::Drum => (20.0 + 30.0 * spec.particle.friction).clamp(20.0, 65.0),
            TestKind::Shear => spec.particle.friction.atan().to_degrees() + 10.0,
        }
    }
}

/// A number in [-1, 1] from a seed (splitmix64).
fn unit_noise(seed: u64) -> f64 {
    let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

impl Evaluator for AnalyticEvaluator {
    fn evaluate(
        &self,
        kind: TestKind,
        spec: &MaterialSpec,
        opts: &RunOptions,
    ) -> Result<Measurement> {
        let exact = self.exact_sized(kind, spec, opts.surface.as_deref(), opts.tuning.size);
        let n = unit_noise(opts.seed);
        let value = match kind {
            TestKind::Volume => exact * (1.0 + self.noise_rel * n),
            _ => exact + self.noise_deg * n,
        };
        let scatter = match kind {
            TestKind::Volume => exact * self.noise_rel,
            _ => self.noise_deg,
        };
        Ok(Measurement {
            test: kind,
            value,
            unit: kind.unit().to_string(),
            scatter,
            wall_s: 0.0,
            sim_s: 0.0,
            particles: 0,
            seed: opts.seed,
            fidelity: opts.fidelity,
            warnings: Vec::new(),
            extra: Default::default(),
            rig: None,
            cost: Default::default(),
            trace: Trace::default(),
        })
    }
}
