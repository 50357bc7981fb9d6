//! A bracketed scalar root finder for noisy, expensive measurements, on argmin's [`Solver`] trait.
//!
//! Each cost evaluation is a simulation (or several seeds of one), so the solver spends them
//! carefully:
//! 1. the starting value (the spec's current parameter);
//! 2. a physically informed first step from the [`StepModel`] (slide: angle = atan(mu), so the
//!    step is exact for a block sliding on a plane up to an offset; repose: a linear slope of
//!    about 35 deg per unit friction);
//! 3. secant steps through the two best points while the root is not bracketed, then
//!    Illinois-modified regula falsi inside the bracket (superlinear, and never leaves it);
//! 4. with a tolerance set and three points, the root of a weighted line through the
//!    [`FIT_POINTS`] points nearest the target ([`LocalFit`], weights from each point's
//!    standard error, [`Uncertain`]) instead: a secant through two noisy points chases the
//!    noise. The search also stops when the fit's band at the best point is inside the
//!    tolerance ([`WITHIN_BAND`]); a single point stops it only when |residual| plus twice its
//!    error is.
//!
//! Every proposal is clamped to the allowed parameter range. When a clamped proposal lands on a
//! bound already evaluated and the root is still not bracketed, the target is out of reach and
//! the solver exits with [`UNREACHABLE`]; the executor's `target_cost` (the tolerance on
//! |measured - target|) and `max_iters` stop it otherwise.
use argmin::core::{
    CostFunction, Error as ArgminError, Problem, Solver, State, TerminationReason, KV,
};

use super::observer::ScalarState;

/// Exit message of [`IllinoisSecant`] when the target lies outside the parameter range.
pub const UNREACHABLE: &str = "target not reachable within the parameter range";

/// Exit message of [`IllinoisSecant`] when a fit of the points near the target says the best
/// point meets it: its predicted residual and twice the prediction's standard error together
/// are within the tolerance (noisy measurements need not land inside it one by one).
pub const WITHIN_BAND: &str = "target within the fit's confidence band at the best point";

/// The cost the executor compares with the tolerance: |residual| plus twice its standard
/// error when known, so a noisy point stops the search only when its band is inside.
fn band(residual: f64, error: f64) -> f64 {
    residual.abs() + if error.is_finite() { 2.0 * error } else { 0.0 }
}

/// A cost function whose values carry an uncertainty.
pub trait Uncertain {
    /// The standard error of the cost last evaluated at `x` (NaN if unknown, e.g. one seed).
    fn uncertainty(&self, x: f64) -> f64;
}

/// A weighted straight line through points near the target: residual = a + b (x - xm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFit {
    xm: f64,
    a: f64,
    b: f64,
    /// Sum of the weights, and of the weighted squared distances from `xm`.
    sw: f64,
    sxx: f64,
    /// Over-dispersion: reduced chi-square of the fit when above 1.
    scale: f64,
}

impl LocalFit {
    /// The fit through `(x, residual, standard error)`, weighted by 1 / (se^2 + (tol/3)^2)
    /// (an unknown se counts as a tolerance); `None` with fewer than 3 points or no spread.
    pub fn of(points: &[(f64, f64, f64)], tol: f64) -> Option<Self> {
        if points.len() < 3 {
            return None;
        }
        let floor = if tol.is_finite() { tol / 3.0 } else { 1.0 };
        let w: Vec<f64> = points
            .iter()
            .map(|p| {
                let se = if p.2.is_finite() { p.2 } else { 3.0 * floor };
                1.0 / (se * se + floor * floor)
            })
            .collect();
        let sw: f64 = w.iter().sum();
        let xm = points.iter().zip(&w).map(|(p, w)| w * p.0).sum::<f64>() / sw;
        let fm = points.iter().zip(&w).map(|(p, w)| w * p.1).sum::<f64>() / sw;
        let sxx: f64 = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.0 - xm).powi(2))
            .sum();
        if sxx.is_nan() || sxx <= 0.0 {
            return None;
        }
        let b = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.0 - xm) * (p.1 - fm))
            .sum::<f64>()
            / sxx;
        let chi2: f64 = points
            .iter()
            .zip(&w)
            .map(|(p, w)| w * (p.1 - fm - b * (p.0 - xm)).powi(2))
            .sum();
        let scale = (chi2 / (points.len() as f64 - 2.0)).max(1.0);
        Some(Self {
            xm,
            a: fm,
            b,
            sw,
            sxx,
            scale,
        })
    }

    /// The residual the fit predicts at `x`, and its standard error.
    pub fn predict(&self, x: f64) -> (f64, f64) {
        let var = (1.0 / self.sw + (x - self.xm).powi(2) / self.sxx) * self.scale;
        (self.a + self.b * (x - self.xm), var.sqrt())
    }

    /// Where the fit crosses zero, if it rises with x.
    pub fn root(&self) -> Option<f64> {
        let x = self.xm - self.a / self.b;
        (self.b > 0.0 && x.is_finite()).then_some(x)
    }
}

/// How the measured value is expected to depend on the parameter, for the first step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepModel {
    /// measured = atan(x) in degrees + offset (a block sliding on a plane).
    Atan,
    /// measured = slope * x + offset, slope in measured units per unit parameter.
    Linear {
        /// d measured / d parameter.
        slope: f64,
    },
}

/// Default slope of the angle of repose against particle friction, deg per unit friction.
pub const REPOSE_SLOPE_DEG: f64 = 35.0;

impl StepModel {
    /// The parameter that cancels `residual` (measured - target) at `x` under this model.
    pub fn step(&self, x: f64, residual: f64) -> f64 {
        match *self {
            StepModel::Atan => {
                let angle = x.atan().to_degrees() - residual;
                angle.clamp(0.1, 85.0).to_radians().tan()
            }
            StepModel::Linear { slope } => x - residual / slope,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Bracket {
    a: f64,
    fa: f64,
    b: f64,
    fb: f64,
    /// Which end was replaced last: -1 = b, 1 = a, 0 = none yet.
    side: i8,
}

/// Secant, then Illinois regula falsi, for a root of `measured(x) - target` in `[lo, hi]`.
#[derive(Debug, Clone)]
pub struct IllinoisSecant {
    lo: f64,
    hi: f64,
    model: StepModel,
    points: Vec<(f64, f64)>,
    /// Standard error of each point's residual (NaN: unknown).
    errors: Vec<f64>,
    tolerance: f64,
    bracket: Option<Bracket>,
}

/// Points nearest the target a [`LocalFit`] uses.
pub const FIT_POINTS: usize = 4;

/// Points further than this many tolerances from the target stay out of the local fit: the
/// line is a local model, and the repose response bends (it saturates with friction). Dry sand
/// read 19.2 / 37.3 / 40.6 deg at friction 0.02 / 0.28 / 0.50 against 33; the line through all
/// three put its root at 0.28 again, a wasted heap, where the bracket's regula falsi gives 0.22.
pub const FIT_REACH: f64 = 4.0;

impl IllinoisSecant {
    /// A solver searching `[lo, hi]` with `model` for the first step.
    pub fn new(lo: f64, hi: f64, model: StepModel) -> Self {
        Self {
            lo: lo.min(hi),
            hi: hi.max(lo),
            model,
            points: Vec::new(),
            errors: Vec::new(),
            tolerance: f64::INFINITY,
            bracket: None,
        }
    }

    /// The tolerance on |residual|: it weighs the points of the local fit and decides
    /// [`WITHIN_BAND`]. Without it the solver is a plain secant / regula falsi.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// The solver with points already measured, `(x, residual, standard error)`: a search that
    /// goes on from an earlier one (the repose stage's search heaps, against a target the
    /// preset's heaps have corrected) starts from every point so far and proposes its first
    /// step from them instead of measuring the start again.
    pub fn with_points(mut self, points: &[(f64, f64, f64)]) -> Self {
        for &(x, f, e) in points {
            self.push(x, f, e);
        }
        self
    }

    /// The weighted line through the [`FIT_POINTS`] points nearest the target (within
    /// [`FIT_REACH`] tolerances of it).
    pub fn local_fit(&self) -> Option<LocalFit> {
        if !self.tolerance.is_finite() {
            return None;
        }
        let mut near: Vec<(f64, f64, f64)> = self
            .points
            .iter()
            .zip(&self.errors)
            .map(|(&(x, f), &e)| (x, f, e))
            .filter(|p| p.1.abs() <= FIT_REACH * self.tolerance)
            .collect();
        near.sort_by(|p, q| p.1.abs().total_cmp(&q.1.abs()));
        near.truncate(FIT_POINTS);
        LocalFit::of(&near, self.tolerance)
    }

    /// The best point so far (smallest |residual|).
    fn best(&self) -> Option<(f64, f64)> {
        self.points
            .iter()
            .copied()
            .min_by(|p, q| p.1.abs().total_cmp(&q.1.abs()))
    }

    /// Whether the local fit puts the best point within tolerance, noise included.
    fn within_band(&self) -> bool {
        match (self.local_fit(), self.best()) {
            (Some(fit), Some((x, _))) => {
                let (f, se) = fit.predict(x);
                se.is_finite() && band(f, se) <= self.tolerance
            }
            _ => false,
        }
    }

    /// Every `(parameter, residual)` evaluated so far, in order.
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    /// The next parameter to evaluate, or `None` if the target is out of reach.
    fn propose(&self) -> Option<f64> {
        let &(xn, fnn) = self.points.last()?;
        let seen = |x: f64| self.points.iter().any(|p| p.0 == x);
        // Noisy measurements: the root of a weighted line through the points near the target,
        // not of a secant through two of them (which chases the noise).
        if let Some(x) = self.local_fit().and_then(|f| f.root()) {
            let (l, h) = match self.bracket {
                Some(br) => (br.a.min(br.b), br.a.max(br.b)),
                None => (self.lo, self.hi),
            };
            let x = x.clamp(l, h);
            if !seen(x) {
                return Some(x);
            }
        }
        if let Some(br) = self.bracket {
            let (l, h) = (br.a.min(br.b), br.a.max(br.b));
            let x = (br.a * br.fb - br.b * br.fa) / (br.fb - br.fa);
            return Some(if x.is_finite() && x > l && x < h {
                x
            } else {
                0.5 * (l + h)
            });
        }
        let mut best: Vec<(f64, f64)> = self.points.clone();
        best.sort_by(|p, q| p.1.abs().total_cmp(&q.1.abs()));
        let (xb, fb) = best.first().copied().unwrap_or((xn, fnn));
        let raw = match best.get(1) {
            Some(&(x2, f2)) if x2 != xb => {
                let slope = (fb - f2) / (xb - x2);
                if slope.is_finite() && slope > 0.0 {
                    xb - fb / slope
                } else {
                    self.model.step(xb, fb)
                }
            }
            _ => self.model.step(xb, fb),
        };
        let raw = if raw.is_finite() { raw } else { xb };
        let x = raw.clamp(self.lo, self.hi);
        if !seen(x) {
            return Some(x);
        }
        // The measurement did not respond to the last step (a flat or noisy stretch): widen the
        // model's step, doubling, until it reaches a new point. A bound proposed again means
        // the target lies beyond it.
        let dir = self.model.step(xb, fb) - xb;
        let mut k = 2.0;
        while dir != 0.0 && k < 1e6 {
            let x = (xb + dir * k).clamp(self.lo, self.hi);
            if !seen(x) {
                return Some(x);
            }
            if x == self.lo || x == self.hi {
                return None;
            }
            k *= 2.0;
        }
        None
    }

    /// Measures `x` (residual and its standard error) and records the point.
    fn evaluate<O>(&mut self, problem: &mut Problem<O>, x: f64) -> Result<(f64, f64), ArgminError>
    where
        O: CostFunction<Param = f64, Output = f64> + Uncertain,
    {
        let f = problem.cost(&x)?;
        let e = problem
            .problem
            .as_ref()
            .map_or(f64::NAN, |p| p.uncertainty(x));
        self.push(x, f, e);
        Ok((f, e))
    }

    /// Records a new point and updates the bracket.
    fn push(&mut self, x: f64, f: f64, error: f64) {
        self.errors.push(error);
        match &mut self.bracket {
            Some(br) => {
                if f.signum() == br.fb.signum() {
                    br.b = x;
                    br.fb = f;
                    if br.side == -1 {
                        br.fa *= 0.5;
                    }
                    br.side = -1;
                } else {
                    br.a = x;
                    br.fa = f;
                    if br.side == 1 {
                        br.fb *= 0.5;
                    }
                    br.side = 1;
                }
            }
            None => {
                let opposite = self
                    .points
                    .iter()
                    .filter(|p| p.1.signum() != f.signum() && p.1 != 0.0 && f != 0.0)
                    .min_by(|p, q| (p.0 - x).abs().total_cmp(&(q.0 - x).abs()));
                if let Some(&(a, fa)) = opposite {
                    self.bracket = Some(Bracket {
                        a,
                        fa,
                        b: x,
                        fb: f,
                        side: 0,
                    });
                }
            }
        }
        self.points.push((x, f));
    }

    fn kv(x: f64, f: f64) -> KV {
        let mut kv = KV::new();
        kv.insert("x", x.into());
        kv.insert("residual", f.into());
        kv
    }
}

impl<O> Solver<O, ScalarState> for IllinoisSecant
where
    O: CostFunction<Param = f64, Output = f64> + Uncertain,
{
    fn name(&self) -> &str {
        "Illinois secant"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: ScalarState,
    ) -> Result<(ScalarState, Option<KV>), ArgminError> {
        let start = state
            .get_param()
            .copied()
            .unwrap_or(0.5 * (self.lo + self.hi));
        if !self.points.is_empty() {
            // Going on from earlier points: the first step is a proposal from all of them.
            let Some(x) = self.propose() else {
                return Ok((
                    state.terminate_with(TerminationReason::SolverExit(UNREACHABLE.into())),
                    None,
                ));
            };
            let (f, e) = self.evaluate(problem, x)?;
            return Ok((state.param(x).cost(band(f, e)), Some(Self::kv(x, f))));
        }
        let x = if start.is_finite() {
            start.clamp(self.lo, self.hi)
        } else {
            0.5 * (self.lo + self.hi)
        };
        let (f, e) = self.evaluate(problem, x)?;
        Ok((state.param(x).cost(band(f, e)), Some(Self::kv(x, f))))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: ScalarState,
    ) -> Result<(ScalarState, Option<KV>), ArgminError> {
        let Some(x) = self.propose() else {
            return Ok((
                state.terminate_with(TerminationReason::SolverExit(UNREACHABLE.into())),
                None,
            ));
        };
        let (f, e) = self.evaluate(problem, x)?;
        let state = state.param(x).cost(band(f, e));
        if band(f, e) > self.tolerance && self.within_band() {
            return Ok((
                state.terminate_with(TerminationReason::SolverExit(WITHIN_BAND.into())),
                Some(Self::kv(x, f)),
            ));
        }
        Ok((state, Some(Self::kv(x, f))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use argmin::core::Executor;

    struct Lin;
    impl Uncertain for Lin {
        fn uncertainty(&self, _: f64) -> f64 {
            0.0
        }
    }
    impl CostFunction for Lin {
        type Param = f64;
        type Output = f64;
        fn cost(&self, x: &f64) -> Result<f64, ArgminError> {
            Ok(15.0 + 30.0 * x - 30.0)
        }
    }

    #[test]
    fn far_points_of_a_bending_response_stay_out_of_the_local_fit() {
        // Dry sand's repose against 33 deg: 40.6 at 0.50, 37.3 at 0.284, 19.2 at 0.02. A line
        // through all three roots at 0.28 (the point just measured); the bracket's regula
        // falsi, between 0.02 and 0.284, lands inside it.
        let mut s =
            IllinoisSecant::new(0.02, 1.5, StepModel::Linear { slope: 35.0 }).tolerance(1.0);
        for (x, f) in [(0.5, 7.6), (0.284, 4.3), (0.02, -13.8)] {
            s.push(x, f, f64::NAN);
        }
        let x = s.propose().expect("a next point");
        assert!(x > 0.1 && x < 0.25, "{x}");
    }

    #[test]
    fn linear_root_in_three_evaluations() {
        let res = Executor::new(
            Lin,
            IllinoisSecant::new(0.02, 1.5, StepModel::Linear { slope: 35.0 }),
        )
        .configure(|s| s.param(0.3).max_iters(5).target_cost(1e-9))
        .run()
        .expect("runs");
        let best = res.state().get_best_param().copied().unwrap_or(f64::NAN);
        assert!((best - 0.5).abs() < 1e-9, "{best}");
        assert!(res.state().get_iter() <= 2);
    }

    #[test]
    fn out_of_range_exits() {
        struct High;
        impl Uncertain for High {
            fn uncertainty(&self, _: f64) -> f64 {
                0.0
            }
        }
        impl CostFunction for High {
            type Param = f64;
            type Output = f64;
            fn cost(&self, x: &f64) -> Result<f64, ArgminError> {
                Ok(x.atan().to_degrees() - 70.0)
            }
        }
        let res = Executor::new(High, IllinoisSecant::new(0.02, 1.5, StepModel::Atan))
            .configure(|s| s.param(0.4).max_iters(10).target_cost(0.5))
            .run()
            .expect("runs");
        assert_eq!(
            res.state().get_termination_reason(),
            Some(&TerminationReason::SolverExit(UNREACHABLE.into()))
        );
    }

    #[test]
    fn a_flat_stretch_in_the_measurement_is_not_taken_for_an_unreachable_target() {
        // Regression: the slide onset is quantised (one sampling interval); two nearby frictions
        // measured the same angle, the secant slope was zero, and the solver gave up.
        struct Stepped;
        impl Uncertain for Stepped {
            fn uncertainty(&self, _: f64) -> f64 {
                0.0
            }
        }
        impl CostFunction for Stepped {
            type Param = f64;
            type Output = f64;
            fn cost(&self, x: &f64) -> Result<f64, ArgminError> {
                let angle = if *x < 0.33 {
                    11.2
                } else {
                    11.2 + 20.0 * (x - 0.33)
                };
                Ok(angle - 12.0)
            }
        }
        let res = Executor::new(Stepped, IllinoisSecant::new(0.02, 1.5, StepModel::Atan))
            .configure(|s| s.param(0.3).max_iters(8).target_cost(0.5))
            .run()
            .expect("runs");
        assert_ne!(
            res.state().get_termination_reason(),
            Some(&TerminationReason::SolverExit(UNREACHABLE.into()))
        );
        let best = res.state().get_best_param().copied().unwrap_or(f64::NAN);
        assert!(
            (Stepped.cost(&best).unwrap_or(f64::NAN)).abs() <= 0.5,
            "best {best}"
        );
    }
}
