//! A calibration problem: one test, one parameter, one target, as an argmin [`CostFunction`]
//! whose cost is the signed residual `measured(x) - target`.
//!
//! The problem knows nothing about how the root is found (that is [`super::solver`]) or who
//! watches (that is [`super::observer`]); it applies `x` to the material, measures through the
//! [`Session`], and records the [`Step`].
use std::sync::Mutex;

use argmin::core::{CostFunction, Error as ArgminError};
use serde::{Deserialize, Serialize};

use super::session::Session;
use super::Step;
use crate::material::MaterialSpec;
use crate::procedures::TestKind;

/// How the internal friction test varies particle-particle sliding and rolling friction.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RollingCoupling {
    /// Sliding = rolling = x (the paper's `Fric` = `FricR`).
    #[default]
    Equal,
    /// Sliding = x, rolling = ratio * x.
    Ratio(f64),
    /// Sliding = x, rolling held at the spec's value.
    FixedRolling,
    /// Rolling = x, sliding held at the spec's value.
    FixedSliding,
}

/// The material parameter a stage varies.
#[derive(Debug, Clone, PartialEq)]
pub enum Parameter {
    /// Grain density (kg/m^3), volume test.
    Density,
    /// Sliding = rolling friction against the named surface, surface friction test.
    SurfaceFriction(String),
    /// Particle-particle friction, coupled as given, internal friction test.
    ParticleFriction(RollingCoupling),
}

impl Parameter {
    /// Dotted key(s) of the varied value, as shown in reports.
    pub fn name(&self) -> String {
        match self {
            Parameter::Density => "particle.density".into(),
            Parameter::SurfaceFriction(s) => {
                format!("surfaces.{s}.friction = surfaces.{s}.rolling_friction")
            }
            Parameter::ParticleFriction(RollingCoupling::Equal) => {
                "particle.friction = particle.rolling_friction".into()
            }
            Parameter::ParticleFriction(RollingCoupling::Ratio(r)) => {
                format!("particle.friction (rolling_friction = {r} x friction)")
            }
            Parameter::ParticleFriction(RollingCoupling::FixedRolling) => {
                "particle.friction".into()
            }
            Parameter::ParticleFriction(RollingCoupling::FixedSliding) => {
                "particle.rolling_friction".into()
            }
        }
    }

    /// A short label for progress lines and plot axes.
    pub fn short(&self) -> &'static str {
        match self {
            Parameter::Density => "density",
            Parameter::SurfaceFriction(_) => "friction",
            Parameter::ParticleFriction(RollingCoupling::FixedSliding) => "rolling",
            Parameter::ParticleFriction(_) => "friction",
        }
    }

    /// The value in `spec` (NaN if the surface does not exist).
    pub fn get(&self, spec: &MaterialSpec) -> f64 {
        match self {
            Parameter::Density => spec.particle.density,
            Parameter::SurfaceFriction(s) => spec.surfaces.get(s).map_or(f64::NAN, |s| s.friction),
            Parameter::ParticleFriction(RollingCoupling::FixedSliding) => {
                spec.particle.rolling_friction
            }
            Parameter::ParticleFriction(_) => spec.particle.friction,
        }
    }

    /// Sets the parameter (and what is coupled to it) to `x` in `spec`.
    pub fn apply(&self, spec: &mut MaterialSpec, x: f64) {
        match self {
            Parameter::Density => spec.particle.density = x,
            Parameter::SurfaceFriction(s) => {
                if let Some(s) = spec.surfaces.get_mut(s) {
                    s.friction = x;
                    s.rolling_friction = x;
                }
            }
            Parameter::ParticleFriction(c) => match *c {
                RollingCoupling::Equal => {
                    spec.particle.friction = x;
                    spec.particle.rolling_friction = x;
                }
                RollingCoupling::Ratio(r) => {
                    spec.particle.friction = x;
                    spec.particle.rolling_friction = r * x;
                }
                RollingCoupling::FixedRolling => spec.particle.friction = x,
                RollingCoupling::FixedSliding => spec.particle.rolling_friction = x,
            },
        }
    }
}

/// One test aiming at one target by varying one parameter of a base material.
pub struct StageProblem<'s, 'a> {
    session: &'s Session<'a>,
    kind: TestKind,
    stage: String,
    base: MaterialSpec,
    parameter: Parameter,
    target: f64,
    surface: Option<String>,
    steps: &'s Mutex<Vec<Step>>,
    tolerance: f64,
    max_seeds: usize,
    /// Fixture size of every simulation, a factor on the preset's.
    size: f64,
}

/// Most seeds a step near the target grows to when its uncertainty is too large. The quick
/// chute's onset scatters about 1 deg between seeds (shipped dry sand): 8 seeds left a 0.35 deg
/// standard error a point against a 0.5 deg tolerance; 16 bring it to 0.25, and the local fit
/// over the points near the target below that.
pub const MAX_SEEDS: usize = 16;

/// A bed failing inside whose onset rose by less than this fraction of a sliding block's
/// (atan mu) between two surface frictions does not follow the surface (a target this
/// response could still reach lies four block-widths of friction away; dry sand's mixed-mode
/// bed rose at about half a block's rate; `StageProblem::bulk_fails_first`).
pub const FLAT_FRACTION: f64 = 0.25;

/// Two points closer than this many tolerances of a sliding block's gain cannot show a flat
/// response through the seed scatter (`StageProblem::bulk_fails_first`).
pub const FLAT_SPAN_TOLERANCES: f64 = 3.0;

pub use super::MIN_SEEDS_FOR_ERROR;

impl<'s, 'a> StageProblem<'s, 'a> {
    /// A problem measuring `kind` for stage `stage`; every step is pushed onto `steps`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        session: &'s Session<'a>,
        kind: TestKind,
        stage: &str,
        base: MaterialSpec,
        parameter: Parameter,
        target: f64,
        surface: Option<String>,
        steps: &'s Mutex<Vec<Step>>,
    ) -> Self {
        Self {
            session,
            kind,
            stage: stage.to_string(),
            base,
            parameter,
            target,
            surface,
            steps,
            tolerance: f64::INFINITY,
            max_seeds: MAX_SEEDS,
            size: 1.0,
        }
    }

    /// The problem on fixtures `size` times the preset's (the repose stage's search heaps);
    /// its records and seed scatter are keyed apart ([`super::multifidelity::sized_stage`]).
    pub fn sized(mut self, size: f64) -> Self {
        self.size = size;
        self.stage = super::multifidelity::sized_stage(&self.stage, size);
        self
    }

    /// Noise-aware steps: a step within 3 tolerances of the target whose seed error is unknown
    /// (fewer than [`MIN_SEEDS_FOR_ERROR`] seeds) or above a third of `tolerance` gets more
    /// seeds, up to `max_seeds` (and the session's own count, whichever is larger).
    pub fn with_tolerance(mut self, tolerance: f64, max_seeds: usize) -> Self {
        self.tolerance = tolerance;
        self.max_seeds = max_seeds;
        self
    }

    /// The point that, with `step`, says the slide target is out of the surface's reach (see
    /// [`Self::flat_below`]), once `step` has [`MIN_SEEDS_FOR_ERROR`] seeds. Then the surface
    /// holds the base layer, more friction (or more seeds) cannot lift the angle, and only a
    /// stronger bulk can (the repose stage, then the stage loop).
    ///
    /// One point's failure mode is no verdict: a bed whose base creeps while its upper layers
    /// shear is classed as failing inside, yet its onset still follows the surface. Shipped
    /// dry sand on steel 0.64 (round 3, particle friction 0.21) failed inside at 27.2 deg, and
    /// at 32.3 / 36.6 deg (seeds 2 / 1) on steel 1.0; in round 1 steel 0.643 read 29.65 deg
    /// over 16 seeds and 0.658 read 30.26 over 11, most failing inside: the atan slope (0.60
    /// deg), not a flat response.
    fn bulk_fails_first(&self, step: &Step) -> Option<Step> {
        self.flat_below(step)
            .filter(|_| step.seeds.len() >= MIN_SEEDS_FOR_ERROR)
    }

    /// The earlier point at the lowest surface friction where the bed also failed inside, if
    /// `step` fails inside below the target and, from that point,
    /// - a block sliding on the surface (atan mu) gains at least [`FLAT_SPAN_TOLERANCES`]
    ///   tolerances (closer points say nothing through the scatter: dry sand's 0.646 and 0.654,
    ///   a block's 0.33 deg apart, read 26.77 and 26.89 deg where single beds at 0.658 read 27.8
    ///   and 31.7), and
    /// - `step` rose by less than [`FLAT_FRACTION`] of that gain, by more than the rise's
    ///   standard error (dry sand, particle friction 0.19: steel 0.651 read 27.47 deg over 12
    ///   seeds, 0.716 read 28.60 over 3, a rise of 1.13 +- 0.8 against a block's 2.53: slower
    ///   than the surface, not flat; 0.816 then met the target).
    fn flat_below(&self, step: &Step) -> Option<Step> {
        if self.kind != TestKind::Slide || !step.fails_inside() || step.value >= self.target {
            return None;
        }
        let steps = self.steps.lock().ok()?;
        let below = steps
            .iter()
            .filter(|s| s.parameter < step.parameter && s.fails_inside())
            .min_by(|a, b| a.parameter.total_cmp(&b.parameter))?;
        let block = (step.parameter.atan() - below.parameter.atan()).to_degrees();
        // The rise's own error, from each point's seeds (the stage's seed scatter where a
        // point has one seed): the rise must fall short of the mark by more than that.
        let sd = self.session.seed_scatter(&self.stage).unwrap_or(0.0);
        let se = |s: &Step| seed_error(s).unwrap_or(sd / (s.seeds.len() as f64).sqrt());
        let rise_se = se(step).hypot(se(below));
        (block >= FLAT_SPAN_TOLERANCES * self.tolerance
            && step.value - below.value + rise_se < FLAT_FRACTION * block)
            .then(|| below.clone())
    }

    /// Measures the material with the parameter at `x` and records the step.
    pub fn measure(&self, x: f64) -> crate::Result<Step> {
        let mut spec = self.base.clone();
        self.parameter.apply(&mut spec, x);
        // Extra seeds at this point count as one measurement point.
        let mut step = self.session.measure_until(
            self.kind,
            &self.stage,
            &spec,
            self.surface.as_deref(),
            self.parameter.short(),
            x,
            self.size,
            |step| match self.flat_below(step) {
                // A flat response: decided on enough seeds, else confirmed with them.
                Some(_) => MIN_SEEDS_FOR_ERROR.saturating_sub(step.seeds.len()),
                None => seeds_near_target(
                    self.kind,
                    step,
                    self.target,
                    self.tolerance,
                    self.session.seed_scatter(&self.stage),
                    self.max_seeds,
                ),
            },
        )?;
        if let Ok(mut steps) = self.steps.lock() {
            step.iteration = steps.len();
            steps.push(step.clone());
        }
        Ok(step)
    }
}

/// How many more seeds `step` needs (0: none): near the target, enough to estimate the seed
/// error ([`MIN_SEEDS_FOR_ERROR`]), then as many as the measured scatter says bring the point's
/// error ([`point_error`]) down to a third of the tolerance, at most `cap` seeds in all. Near
/// is within 3 tolerances; beyond that but within twice the stage's seed scatter `sd`, a point
/// takes [`MIN_SEEDS_FOR_ERROR`] seeds to tell its side: a single run that far off may lie on
/// the wrong side of the target (dry sand's chute, seed SD 1.3 deg against a 0.5 deg tolerance: one
/// bed at steel 0.658 read 31.7 deg, above the 30 deg target, three at 0.654 read 26.9, and the
/// search spent its points inside that false bracket). The count depends on the values only,
/// not on the machine.
pub(super) fn seeds_near_target(
    kind: TestKind,
    step: &Step,
    target: f64,
    tolerance: f64,
    sd: Option<f64>,
    cap: usize,
) -> usize {
    let off = (step.value - target).abs();
    if off > 3.0 * tolerance {
        // Within the scatter but beyond 3 tolerances: enough seeds to tell the side.
        let n = step.seeds.len();
        let unsure = off <= 2.0 * sd.unwrap_or(0.0) && n < MIN_SEEDS_FOR_ERROR;
        return if unsure { MIN_SEEDS_FOR_ERROR - n } else { 0 };
    }
    more_seeds(
        step.seeds.len(),
        point_error(kind, step, sd),
        tolerance / 3.0,
        cap,
    )
}

/// How many more runs bring `n` runs with standard error `se` (`None`: not known yet) to
/// `goal`, at most `cap` runs in all: enough to estimate the error ([`MIN_SEEDS_FOR_ERROR`]),
/// then as many as `se` falling as `1 / sqrt(n)` asks for, but at most doubling the runs in
/// one batch. Three runs estimate their scatter to within a factor of two: glass beads' first
/// three box fills (SD 16.5 kg/m^3 against 9 over fourteen) asked for eleven more at once, where
/// two or three would have met the goal.
pub(super) fn more_seeds(n: usize, se: Option<f64>, goal: f64, cap: usize) -> usize {
    if n >= cap {
        return 0;
    }
    let want = match se {
        Some(se) if se <= goal => return 0,
        Some(se) => ((n as f64 * (se / goal).powi(2)).ceil() as usize).min(2 * n),
        // An unknown (or NaN) error asks for enough seeds to estimate it.
        None => MIN_SEEDS_FOR_ERROR,
    };
    want.clamp(n + 1, cap) - n
}

/// A step's seed error, once it has enough seeds to trust one: two that happen to agree say
/// little, so it takes [`MIN_SEEDS_FOR_ERROR`].
pub(super) fn seed_error(step: &Step) -> Option<f64> {
    step.standard_error()
        .filter(|_| step.seeds.len() >= MIN_SEEDS_FOR_ERROR)
}

/// The error a point's seeds certify: their seed error, and for the slide test no less than
/// the stage's pooled seed scatter `sd` over the square root of the seeds. A chute bed's onset
/// scatters alike over the frictions a stage explores (slide-bed.md), and three seeds estimate
/// it only to within a factor of two: the game sand's three beds at steel 0.657 read 29.47 deg
/// with an SD of 0.23 where the stage's was 1.0, so they passed for a 0.13 deg error and the
/// search ended on that point, 0.53 deg off (sixteen beds there read 30.62). A heap's scatter
/// moves with its friction, and its own error stands.
pub(super) fn point_error(kind: TestKind, step: &Step, sd: Option<f64>) -> Option<f64> {
    let own = seed_error(step)?;
    Some(match (kind, sd) {
        (TestKind::Slide, Some(sd)) => own.max(sd / (step.seeds.len() as f64).sqrt()),
        _ => own,
    })
}

impl super::solver::Uncertain for StageProblem<'_, '_> {
    fn uncertainty(&self, x: f64) -> f64 {
        let steps = match self.steps.lock() {
            Ok(s) => s,
            Err(_) => return f64::NAN,
        };
        let sd = self.session.seed_scatter(&self.stage);
        steps
            .iter()
            .rev()
            .find(|s| s.parameter == x)
            .and_then(|s| point_error(self.kind, s, sd))
            .unwrap_or(f64::NAN)
    }
}

impl CostFunction for StageProblem<'_, '_> {
    type Param = f64;
    type Output = f64;

    fn cost(&self, x: &f64) -> Result<f64, ArgminError> {
        let step = self.measure(*x)?;
        if let Some(below) = self.bulk_fails_first(&step) {
            return Err(crate::Error::FailsInside {
                stage: self.stage.clone(),
                parameter: self.parameter.short().into(),
                at: *x,
                angle: step.value,
                below_at: below.parameter,
                below_angle: below.value,
                target: self.target,
            }
            .into());
        }
        Ok(step.value - self.target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_seed(value: f64) -> Step {
        Step {
            iteration: 0,
            parameter: 0.658,
            value,
            scatter: 0.12,
            wall_s: 0.0,
            cpu_s: 0.0,
            seeds: vec![1],
            values: vec![value],
            resumed: 0,
            particles: 0,
            failed_inside: 0,
            plots: Vec::new(),
            size: 1.0,
        }
    }

    #[test]
    fn a_single_run_within_twice_the_stage_scatter_takes_seeds() {
        // Dry sand's chute: one bed read 31.7 deg against 30 +- 0.5, beyond 3 tolerances but
        // within twice the stage's seed SD of 1.3 deg: it may lie on the wrong side.
        let step = one_seed(31.7);
        assert_eq!(
            seeds_near_target(TestKind::Slide, &step, 30.0, 0.5, None, 16),
            0
        );
        assert_eq!(
            seeds_near_target(TestKind::Slide, &step, 30.0, 0.5, Some(1.3), 16),
            MIN_SEEDS_FOR_ERROR - 1
        );
        // Three tell the side; the tolerance's error goal is for points near the target.
        let mut three = step.clone();
        three.seeds = vec![1, 2, 3];
        three.values = vec![31.7, 30.2, 32.9];
        three.scatter = 1.35;
        assert_eq!(
            seeds_near_target(TestKind::Slide, &three, 30.0, 0.5, Some(1.3), 16),
            0
        );
        // Far beyond the scatter too: one run shows the direction.
        assert_eq!(
            seeds_near_target(TestKind::Slide, &one_seed(35.0), 30.0, 0.5, Some(1.3), 16),
            0
        );
        // A quiet stage keeps the 3-tolerance window.
        assert_eq!(
            seeds_near_target(TestKind::Slide, &one_seed(31.7), 30.0, 0.5, Some(0.3), 16),
            0
        );
    }

    #[test]
    fn three_quiet_beds_do_not_pass_for_a_small_error_in_a_scattered_stage() {
        // The game sand's chute: three beds at steel 0.657 read 29.47 deg with an SD of 0.23
        // (a 0.13 deg error, under the goal of 0.5 / 3) where the stage's pooled SD was 1.0.
        let mut three = one_seed(29.47);
        three.seeds = vec![1, 2, 3];
        three.values = vec![29.25, 29.47, 29.69];
        three.scatter = 0.23;
        let own = seed_error(&three).unwrap();
        assert!(own < 0.5 / 3.0, "own error {own}");
        let floored = point_error(TestKind::Slide, &three, Some(1.0)).unwrap();
        assert!((floored - 1.0 / 3f64.sqrt()).abs() < 1e-12, "{floored}");
        // So the point takes seeds (doubling), where its own error alone asked for none.
        assert_eq!(
            seeds_near_target(TestKind::Slide, &three, 30.0, 0.5, None, 16),
            0
        );
        assert_eq!(
            seeds_near_target(TestKind::Slide, &three, 30.0, 0.5, Some(1.0), 16),
            3
        );
        // A heap keeps its own error: its scatter moves with the friction.
        assert_eq!(point_error(TestKind::Repose, &three, Some(1.0)), Some(own));
        assert_eq!(
            seeds_near_target(TestKind::Repose, &three, 30.0, 1.0, Some(1.0), 16),
            0
        );
        // A point noisier than its stage keeps its own, larger error.
        three.scatter = 2.0;
        assert_eq!(
            point_error(TestKind::Slide, &three, Some(1.0)),
            seed_error(&three)
        );
    }

    #[test]
    fn extra_seeds_follow_the_error_but_at_most_double_a_batch() {
        // Unknown error: enough seeds to estimate one.
        assert_eq!(more_seeds(1, None, 1.0, 16), MIN_SEEDS_FOR_ERROR - 1);
        // Met: none.
        assert_eq!(more_seeds(3, Some(0.9), 1.0, 16), 0);
        // 1.2x the goal asks for 3 * 1.44 = 4.3, so 5 runs: 2 more.
        assert_eq!(more_seeds(3, Some(1.2), 1.0, 16), 2);
        // Twice the goal would ask for 12 runs; the batch only doubles them.
        assert_eq!(more_seeds(3, Some(2.0), 1.0, 16), 3);
        assert_eq!(more_seeds(6, Some(2.0), 1.0, 16), 6);
        // The cap still holds.
        assert_eq!(more_seeds(12, Some(2.0), 1.0, 16), 4);
        assert_eq!(more_seeds(16, Some(2.0), 1.0, 16), 0);
    }
}
