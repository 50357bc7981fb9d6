//! Rolling resistance, which rapier does not have.
//!
//! After each rapier step, every touching contact gets (and before the next step, again as a
//! warm start) an angular impulse `J` (on the first body,
//! `-J` on the second) that opposes the relative rolling `w = (w1 - w2)` projected on the contact
//! plane. `|J|` never exceeds `mu_r * R_eff * N` (`N` the step's normal impulse), and never
//! exceeds what stops the relative rolling: the model can slow rolling, never reverse it. This is
//! the clamped form recommended by Catto (box3d `contact_solver.c`); a plain constant torque
//! overshoots zero every step and makes piles creep and oscillate.
//!
//! When the contact is sticking (no slip at the contact point), the angular impulse comes with
//! the tangential impulse friction would supply to keep it sticking. Without it a ball on an
//! incline below the threshold would still creep, because a pure torque stops its spin but not
//! its centre. With it, a ball on a floor decelerates as a whole at `(5/7) mu_r g` and a ball on a
//! slope stays put while `tan(theta) < mu_r`: the analytic results `tests/rolling.rs` checks.
//!
//! Two models (Ai, Chen, Rotter & Ooi 2011, Powder Technology 206, 269-282):
//! - [`RollingModel::Constant`] (type A): the full limit `mu_r R_eff F_n` acts at once.
//! - [`RollingModel::Epsd`] (type C, elastic-plastic spring-dashpot): a rotational spring
//!   `k_r = 2.25 k_n mu_r^2 R_eff^2` mobilises the torque with the accumulated relative rotation,
//!   with viscous damping `eta_r * 2 sqrt(I_r k_r)` while elastic; the spring torque is capped at
//!   the same plastic limit.
pub use crate::material::RollingModel;
use rapier3d::math::Vector;

/// Velocity state of one body taking part in a contact (inverse mass 0 for a kinematic fixture).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyVel {
    /// Linear velocity of the centre, m/s.
    pub v: Vector,
    /// Angular velocity, rad/s.
    pub w: Vector,
    /// Inverse mass, 1/kg.
    pub inv_m: f32,
    /// Inverse (isotropic) moment of inertia, 1/(kg m^2).
    pub inv_i: f32,
}

/// One touching contact as the rolling model sees it.
#[derive(Clone, Copy, Debug)]
pub struct RollingContact {
    /// Unit normal from body 1 towards body 2.
    pub n: Vector,
    /// Distance from body 1's centre to the contact point, m.
    pub r1: f32,
    /// Distance from body 2's centre to the contact point, m (any value for a fixture).
    pub r2: f32,
    /// Velocity of the fixture's material at the contact point when body 2 is a fixture
    /// (its linear velocity otherwise).
    pub v2_at_contact: Option<Vector>,
    /// Rolling friction coefficient (dimensionless; lever arm `mu_r * R_eff`).
    pub mu_r: f32,
    /// Sliding friction coefficient, bounding the tangential impulse added while sticking.
    pub mu: f32,
    /// Normal impulse of this step, N s.
    pub normal_impulse: f32,
    /// Friction impulse rapier's solver applied this step, N s: the tangential impulse added
    /// to keep a sticking contact sticking shares the cone `mu N` with it.
    pub friction_impulse: f32,
}

/// Parameters of the EPSD spring (type C).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpsdParams {
    /// Normal contact stiffness `k_n`, N/m.
    pub normal_stiffness: f32,
    /// Viscous damping ratio `eta_r` of the rolling dashpot (0.3 after Ai et al.).
    pub damping_ratio: f32,
}

impl RollingContact {
    /// Effective rolling radius `R_eff = r1 r2 / (r1 + r2)` (the radius itself against a wall).
    pub fn effective_radius(&self) -> f32 {
        if self.v2_at_contact.is_some() {
            self.r1
        } else {
            self.r1 * self.r2 / (self.r1 + self.r2)
        }
    }
}

/// The rolling state one contact carries from step to step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactState {
    /// Accumulated angular impulse on body 1 over one step (`-impulse` on body 2), N m s.
    pub impulse: Vector,
    /// Whether friction held the contact point at the last step.
    pub sticking: bool,
}

/// What the correction needs to know about the step and the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepParams {
    /// Rolling resistance model.
    pub model: RollingModel,
    /// EPSD spring parameters (ignored by the constant model).
    pub epsd: EpsdParams,
    /// Step length, s.
    pub dt: f32,
    /// Share of the impulse the warm start applied before the step ([`warm_start_fraction`]).
    pub warm_fraction: f32,
}

/// Mass-like coefficients of one contact.
struct Coupling {
    /// Inverse rolling inertia: change of relative rolling per unit angular impulse.
    k_eff: f32,
    /// `r1 / I1 - r2 / I2`, coupling of the angular impulse into the contact slip.
    lever: f32,
    /// Inverse effective mass of the contact slip.
    lin: f32,
}

fn coupling(c: &RollingContact, b1: &BodyVel, b2: &BodyVel, sticking: bool) -> Coupling {
    let inv_i = b1.inv_i + b2.inv_i;
    let lever = c.r1 * b1.inv_i - c.r2 * b2.inv_i;
    let lin = b1.inv_m + b2.inv_m + c.r1 * c.r1 * b1.inv_i + c.r2 * c.r2 * b2.inv_i;
    let k_eff = if sticking && lin > 0.0 {
        inv_i - lever * lever / lin
    } else {
        inv_i
    };
    Coupling { k_eff, lever, lin }
}

/// Applies angular impulse `j` to body 1 (`-j` to body 2), with the tangential impulse that
/// keeps a sticking contact sticking (within what rapier's friction left of `mu N`).
fn apply_impulse(
    c: &RollingContact,
    b1: &mut BodyVel,
    b2: &mut BodyVel,
    j: Vector,
    sticking: bool,
) {
    let k = coupling(c, b1, b2, sticking);
    let n = c.n;
    let mut p = Vector::ZERO;
    if sticking && k.lin > 0.0 {
        p = -j.cross(n) * (k.lever / k.lin);
        let cap = (c.mu * c.normal_impulse - c.friction_impulse).max(0.0);
        let pl = p.length();
        if pl > cap && pl > 0.0 {
            p *= cap / pl;
        }
    }
    b1.v += p * b1.inv_m;
    b1.w += (j + (n * c.r1).cross(p)) * b1.inv_i;
    b2.v -= p * b2.inv_m;
    b2.w += (-j + (n * c.r2).cross(p)) * b2.inv_i;
}

/// Rolling friction from which a grain's rotation is locked instead of resisted.
///
/// A lever arm `mu_r R` of a whole radius or more is no contact patch but a grain that cannot
/// roll, and that limit is exact only inside the solver: the correction after each step holds
/// a single ball (tests/rolling.rs) but lets a bed two layers deep roll over itself a little
/// every step, and on a tilted chute that bed then slid at 12.7 deg instead of atan(0.4) =
/// 21.8 deg. With rotations locked the same bed slides at 22.8 deg. A locked grain cannot
/// roll on any surface either, whatever the surface's own rolling friction.
pub const LOCKED_ROLLING_FRICTION: f32 = 1.0;

/// Share of last step's rolling impulse re-applied before the next step, for `substeps`
/// solver substeps: `(n + 1) / (2 n)`.
///
/// Applied only after the step, the resisting impulse lets a ball on a slope move downhill
/// during every step: inside the step its velocity grows from 0 to `V`, and rapier's substeps
/// integrate positions with the velocity at the end of each substep, `V k / n`, so it creeps
/// `V dt (n + 1) / (2 n)` a step. Applying the share `a` before the step starts the velocity at
/// `-a V`; the mean over the substeps vanishes for `a = (n + 1) / (2 n)`: no drift.
pub fn warm_start_fraction(substeps: usize) -> f32 {
    let n = substeps.max(1) as f32;
    (n + 1.0) / (2.0 * n)
}

/// Before a step: re-applies [`warm_start_fraction`] of last step's rolling impulse (a warm
/// start, as box3d does), projected on the current contact plane, so the solver's friction sees
/// the resisting torque inside the step.
pub fn warm_start(
    c: &RollingContact,
    b1: &mut BodyVel,
    b2: &mut BodyVel,
    state: &mut ContactState,
    fraction: f32,
) {
    let n = c.n;
    state.impulse -= n * state.impulse.dot(n);
    let limit = c.mu_r * c.effective_radius() * c.normal_impulse;
    let len = state.impulse.length();
    if len > limit && len > 0.0 {
        state.impulse *= limit / len;
    }
    // Angular part only: inside the step rapier's friction supplies the tangential impulse
    // that goes with it, within its own cone. Adding ours too (even capped by what last step's
    // friction left of `mu N`) let a grain that cannot roll hold on at tan(theta) = 1.1 mu;
    // without it such a grain creeps ~0.15 radii/s below the threshold (tests/rolling.rs).
    // Only contacts that were sticking: a sliding contact's impulse is no guide to the next
    // step, and re-applying it kicked settling beds (mean spin of a 1000-ball bed 0.29 rad/s at
    // 2 s with every contact warm-started, 0.02 rad/s like bare rapier with sticking ones only).
    if state.impulse != Vector::ZERO && state.sticking {
        apply_impulse(c, b1, b2, state.impulse * fraction, false);
    }
}

/// After a step: corrects this step's rolling impulse from the relative rolling that is left,
/// within `|J| <= mu_r R_eff N`, and applies the change. Returns the step's total angular
/// impulse on body 1 (warm start included).
pub fn correct(
    p: &StepParams,
    c: &RollingContact,
    b1: &mut BodyVel,
    b2: &mut BodyVel,
    state: &mut ContactState,
) -> Vector {
    let StepParams {
        model,
        epsd,
        dt,
        warm_fraction: fraction,
    } = *p;
    if c.mu_r <= 0.0 || c.normal_impulse <= 0.0 || dt <= 0.0 {
        *state = ContactState::default();
        return Vector::ZERO;
    }
    let n = c.n;
    let tangential = |x: Vector| x - n * x.dot(n);
    let w_rel = tangential(b1.w - b2.w);
    let w_mag = w_rel.length();

    // Slip at the contact point decides whether friction holds the contact (then the rolling
    // impulse acts on the whole rolling mode, centre included).
    let u1 = b1.v + b1.w.cross(n * c.r1);
    let u2 = match c.v2_at_contact {
        Some(v) => v,
        None => b2.v + b2.w.cross(-n * c.r2),
    };
    let slip = tangential(u1 - u2).length();
    let speed_scale = (b1.v - b2.v).length() + c.r1 * b1.w.length() + c.r2 * b2.w.length();
    let sticking = slip <= 0.05 * speed_scale + 1e-6;
    // The warm start ran this step only if the contact was sticking in the last one.
    let warm_started = state.sticking;
    state.sticking = sticking;

    let k = coupling(c, b1, b2, sticking);
    if k.k_eff <= 0.0 {
        return state.impulse;
    }
    let r_eff = c.effective_radius();
    let limit = c.mu_r * r_eff * c.normal_impulse;
    // The impulse that would stop the relative rolling left after this step.
    let stop = -w_rel / k.k_eff;
    // What the warm start already applied this step (nothing on a contact that was sliding:
    // counting it anyway left a sliding grain less than half its resisting torque).
    let old = if warm_started {
        tangential(state.impulse) * fraction
    } else {
        Vector::ZERO
    };
    let mut delta = match model {
        RollingModel::Constant => stop,
        RollingModel::Epsd => {
            // Spring-dashpot increment: k_r times this step's relative rotation, as an impulse
            // over the step, plus viscous damping while the spring is elastic.
            let k_r = 2.25 * epsd.normal_stiffness * c.mu_r * c.mu_r * r_eff * r_eff;
            let c_r = epsd.damping_ratio * 2.0 * (k_r / k.k_eff).sqrt();
            let spring = -w_rel * (k_r * dt * dt);
            let damp = -w_rel * (c_r * dt);
            let d = spring + damp;
            // Never more than what stops the rolling in this step.
            if d.length() > stop.length() {
                stop
            } else {
                d
            }
        }
    };
    let mut new = old + delta;
    let len = new.length();
    if len > limit && len > 0.0 {
        new *= limit / len; // plastic: fully mobilised rolling resistance
        delta = new - old;
    }
    // The change must not reverse the rolling: its component along the rolling direction is
    // capped by what stops it.
    if w_mag > 0.0 {
        let dir = w_rel / w_mag;
        let along = -delta.dot(dir);
        let cap = stop.length();
        if along > cap {
            delta += dir * (along - cap);
            new = old + delta;
        }
    }
    apply_impulse(c, b1, b2, delta, sticking);
    state.impulse = new;
    new
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(m: f32, r: f32) -> BodyVel {
        BodyVel {
            v: Vector::ZERO,
            w: Vector::ZERO,
            inv_m: 1.0 / m,
            inv_i: 1.0 / (0.4 * m * r * r),
        }
    }
    fn params(model: RollingModel, normal_stiffness: f32) -> StepParams {
        StepParams {
            model,
            epsd: EpsdParams {
                normal_stiffness,
                damping_ratio: 0.3,
            },
            dt: 0.01,
            warm_fraction: 0.0,
        }
    }
    const WALL: BodyVel = BodyVel {
        v: Vector::ZERO,
        w: Vector::ZERO,
        inv_m: 0.0,
        inv_i: 0.0,
    };

    fn floor_contact(r: f32, mu_r: f32, n_imp: f32) -> RollingContact {
        RollingContact {
            n: -Vector::Z,
            r1: r,
            r2: 0.0,
            v2_at_contact: Some(Vector::ZERO),
            mu_r,
            mu: 0.5,
            normal_impulse: n_imp,
            friction_impulse: 0.0,
        }
    }

    #[test]
    fn rolling_ball_on_floor_loses_momentum_of_the_whole_rolling_mode() {
        // A ball rolling without slip at v = 1 m/s along x: w = v / r about -y... (w x (-r z) = v x).
        let (m, r) = (0.1, 0.01);
        let mut b = ball(m, r);
        b.v = Vector::X;
        b.w = Vector::new(0.0, 1.0 / r, 0.0);
        let c = floor_contact(r, 0.1, m * 9.81 * 0.01);
        let mut state = ContactState::default();
        let mut wall = WALL;
        correct(
            &params(RollingModel::Constant, 0.0),
            &c,
            &mut b,
            &mut wall,
            &mut state,
        );
        // dv = (5/7) mu_r g dt = (5/7) * 0.1 * 9.81 * 0.01
        let expected = 1.0 - 5.0 / 7.0 * 0.1 * 9.81 * 0.01;
        assert!((b.v.x - expected).abs() < 1e-5, "{}", b.v.x);
        // Still rolling without slip.
        assert!((b.w.y * r - b.v.x).abs() < 1e-5);
    }

    #[test]
    fn never_reverses_the_spin() {
        let (m, r) = (0.1, 0.01);
        let mut b = ball(m, r);
        b.w = Vector::new(0.0, 0.5, 0.0);
        b.v = Vector::new(0.5 * r, 0.0, 0.0);
        let c = floor_contact(r, 1.0, 10.0); // huge limit
        for model in [RollingModel::Constant, RollingModel::Epsd] {
            let mut bb = b;
            let mut state = ContactState::default();
            let mut wall = WALL;
            correct(&params(model, 1e5), &c, &mut bb, &mut wall, &mut state);
            assert!(bb.w.y >= -1e-6 && bb.w.y <= 0.5, "{model:?}: {}", bb.w.y);
        }
    }

    #[test]
    fn equal_balls_rolling_on_each_other_need_no_linear_impulse() {
        let (m, r) = (0.1, 0.01);
        let mut b1 = ball(m, r);
        let mut b2 = ball(m, r);
        b1.w = Vector::new(0.0, 1.0, 0.0);
        b2.w = Vector::new(0.0, -1.0, 0.0);
        let c = RollingContact {
            n: Vector::X,
            r1: r,
            r2: r,
            v2_at_contact: None,
            mu_r: 0.1,
            mu: 0.5,
            normal_impulse: 1.0,
            friction_impulse: 0.0,
        };
        let mut state = ContactState::default();
        correct(
            &params(RollingModel::Constant, 0.0),
            &c,
            &mut b1,
            &mut b2,
            &mut state,
        );
        assert!(b1.v.length() < 1e-7 && b2.v.length() < 1e-7);
        // Angular momentum is conserved by the internal couple.
        assert!((b1.w + b2.w).length() < 1e-5);
    }
}
