//! Rolling resistance inside rapier's solve, for demcal's world and for any user's rapier scene.
//!
//! rapier 0.36 has no rolling resistance. A torque applied after its solve is too weak inside a
//! bed: within each step rapier's friction lets upper grains roll over lower ones (a two-layer
//! bed that should slide at atan(0.4) = 21.8 deg failed at 2-3 deg). [`RollingResistance`]
//! instead gives every loaded contact pair an impulse joint that rapier solves with its
//! contacts:
//! - a `GenericJoint` with **no locked axes** (the pair's contacts stay enabled), whose frame
//!   has its x axis along the contact normal, so `AngY` and `AngZ` are the two rolling axes;
//! - velocity motors on `AngY` and `AngZ` (and `AngX`, below) with target 0 and factor 0: rapier
//!   then builds a rigid
//!   velocity row (`MotorModel::combine_coefficients` gives zero compliance) whose impulse is
//!   clamped to `max_force * dt_substep` in every substep;
//! - `max_force = mu_r R_eff N / dt`, `N` the pair's normal impulse of the last step, so the
//!   rolling torque over a step is at most `mu_r R_eff N` (type A, constant directional torque,
//!   Ai et al. 2011). The row can stop the relative rolling, never reverse it: that is the
//!   clamped form of box3d's rolling resistance (Catto), and no plain constant torque.
//!
//! [`RollingModel::Epsd`] (type C) rides on the clamp: a rotational spring of stiffness
//! `k_r = 2.25 k_n mu_r^2 R_eff^2` (`k_n = m_eff omega^2` of rapier's soft contact) mobilises the
//! resisting torque with the accumulated relative rotation `theta`, `|M| <= min(k_r |theta|,
//! mu_r R_eff F_n)`; `theta` is capped at the plastic limit. Unlike a true spring it never pushes
//! a grain back (no stored energy is returned), so it dissipates a little more than EPSD.
//! `theta` grows only while the clamp binds (the pair rolls): a contact its motors hold does
//! not roll, and summing its solver noise random-walked the clamps of a resting bed, which then
//! crept and never slept (1000 grains: awake after 4.5 s; now asleep at 2.0 s).
//!
//! [`RollingModel::EpsdSubstep`] is the same spring solved by rapier: the two rolling axes are
//! force-based position motors of stiffness `k_r` towards the frames' relative rotation,
//! clamped at `mu_r R_eff F_n`. rapier rebuilds joint rows every substep, so the spring is
//! implicit there and a new contact's spring starts from its first substep, where `epsd` sets
//! the clamp once a step from the spins after the last one. The rotation lives in the joint's
//! frames; before a step, where it passed the plastic limit the anchor slips back to it, and
//! the frames are re-anchored on the normal when it tilts or twisting winds them up. What it
//! changes, measured, is in docs/physics.md ("A spring solved inside the substeps").
//!
//! Twisting (spin about the normal, `AngX`) is resisted by a third motor with [`TWISTING`] of
//! the clamp. rapier's Coulomb friction acts at a point and cannot stop a spin about the
//! normal: with no twisting term (as in LIGGGHTS' `cdt` and `epsd2`) grains of a resting bed
//! spun in place and 1000 of them did not sleep in 4.5 s. With the full clamp the bulk was
//! stronger than LIGGGHTS' (in.heap at mu_r 0.1: 36.8 deg, 34.1 without twisting, LIGGGHTS
//! 29.9). A tenth or a fifth of it piles as without (34.1 / 33.8 deg) and lets a bed sleep.
//! Between those, two cases at the edge of stability decided: at 0.1 an elastic frictionless
//! 12 m/s impact in `tests/stability.rs` gained energy past the guard's limit (that cell is
//! chaotic at the margin: it passed at 0.2 and 1, failed at 0, 0.05, 0.1 and 0.5), at 0.2
//! the quick volume test's scraper crushed a dry-sand grain (seed 1, and both of its retries;
//! seeds 2-4 passed). 0.15 passes both; neither is a property of the value.
//!
//! Joints follow contacts: created when a pair carries load, removed when it parts, processed in
//! the order of the pairs' collider handles (never rapier's narrow-phase order or a hash map's),
//! so the same scene and seed give a bit-identical run. A joint is touched only while its clamp
//! binds, and then only when the clamp is off by more than [`FORCE_TOLERANCE`], its frame
//! drifted off the contact normal or it faces a new rolling direction (or when the wanted clamp
//! falls below the torque in use): a resting heap modifies nothing and may sleep. The joints
//! read the contacts through one [`ContactScan`] a step, which also gives the deepest overlap.
//! Once every grain sleeps, rapier's narrow phase leaves their pairs as they are, so a scan would
//! find what the last one found: it is skipped (walking the ~16 candidate pairs a grain cost a
//! resting 4000-grain bed 6.5 ms a step against rapier's 4), until a body wakes or a collider
//! comes or goes.
pub use crate::material::RollingModel;
use rapier3d::math::{Matrix, Pose, Real, Rotation, Vector};
use rapier3d::prelude::{
    ColliderHandle, ColliderSet, GenericJoint, GenericJointBuilder, ImpulseJointHandle,
    ImpulseJointSet, IntegrationParameters, JointAxesMask, JointAxis, MotorModel, NarrowPhase,
    RigidBodyHandle, RigidBodySet,
};
use rustc_hash::FxHashMap;
use std::collections::BTreeMap;

/// Twisting (spin about the normal) is resisted by this fraction of the rolling clamp: enough
/// for a resting bed to sleep, little enough to leave the bulk's strength to rolling and
/// sliding, as in DEM codes without a twisting term (module docs).
pub const TWISTING: Real = 0.15;

/// `user_data` of the joints [`RollingResistance`] creates unless told otherwise
/// ([`RollingResistance::set_joint_tag`]), so a scene can tell them apart.
pub const ROLLING_JOINT_TAG: u128 = 0xD3CA_1000_0000_0000_0000_0000_0000_0001;

/// A joint's frame is re-aligned once its x axis is this far from the contact normal, rad
/// (2.9 deg: the rolling clamp then leaks at most sin(0.05) = 5 % into twisting).
pub const FRAME_TOLERANCE: Real = 0.05;

/// A binding joint's rolling axes follow the rolling direction once the grains roll by more
/// than this a step, rad (slower, the direction is noise and the clamp is exact to sqrt(2)).
pub const ALIGN_ROTATION: Real = 1e-3;

/// A binding joint's clamp is re-set once the wanted clamp differs by this fraction. A clamp
/// that does not bind (the motors hold the contact with less torque) is left alone until the
/// wanted clamp falls below the torque in use or leaves [0.5, 2] of it: a resting contact's load
/// jitters by a few per cent, and re-setting it every step would keep the heap awake.
pub const FORCE_TOLERANCE: Real = 0.05;

/// What a collider is to the rolling resistance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Role {
    /// A ball of `radius` m whose grain-grain rolling friction is `rolling_friction`.
    Grain {
        /// Ball radius, m.
        radius: Real,
        /// Grain-grain rolling friction (lever arm `mu_r R_eff`); pairs of two grains use the
        /// mean of their values.
        rolling_friction: Real,
    },
    /// A surface (floor, wall, fixture) whose grain-surface rolling friction is
    /// `rolling_friction`.
    Surface {
        /// Grain-surface rolling friction.
        rolling_friction: Real,
    },
}

/// One contact pair's joint and what it was last set to.
#[derive(Clone, Copy, Debug)]
struct ContactJoint {
    joint: ImpulseJointHandle,
    body1: RigidBodyHandle,
    body2: RigidBodyHandle,
    /// The joint frame in body 1's local space (x = contact normal when it was set).
    local_rot1: Rotation,
    /// The motors' clamp, N m.
    max_force: Real,
    /// EPSD: accumulated relative rotation, rad (world axes, tangential).
    theta: Vector,
    /// `epsd_substep`: the spring's stiffness, N m / rad (its rotation is the joint's frames').
    k_r: Real,
    /// Step at which the pair was last seen loaded.
    seen: u64,
}

/// What [`RollingResistance::apply`] found of a loaded pair this step.
#[derive(Clone, Copy, Debug)]
struct PairState {
    /// The bodies' rotations.
    q1: Rotation,
    q2: Rotation,
    /// Relative spin about the tangent plane, rad/s.
    rolling_dir: Vector,
    /// The clamp wanted, N m, and the EPSD rotation with this step's spin.
    force: Real,
    theta: Vector,
    /// The torque the motors used in the last substep, N m, and whether it binds the clamp.
    used: Real,
    binding: bool,
}

/// A loaded contact pair as seen after the last step.
#[derive(Clone, Copy, Debug)]
struct Loaded {
    key: (u64, u64),
    body1: RigidBodyHandle,
    body2: RigidBodyHandle,
    normal: Vector,
    normal_impulse: Real,
    mu_r: Real,
    r_eff: Real,
    m_eff: Real,
}

/// The loaded contact pairs of a step as [`RollingResistance`] reads them (see
/// [`RollingResistance::scan`]), with the deepest overlap of any loaded pair seen on the way.
#[derive(Clone, Debug, Default)]
pub struct ContactScan {
    loaded: Vec<Loaded>,
    /// Deepest overlap of any pair that carried load, m.
    pub max_overlap: Real,
    /// Every dynamic body was asleep when it was read.
    all_asleep: bool,
    /// Not read: everything slept since the last scan that was (see [`Resting`]).
    skipped: bool,
}

/// The last scan that found every dynamic body asleep: while they sleep, rapier does not touch
/// their pairs, so it is what every later scan would find.
#[derive(Clone, Debug)]
struct Resting {
    loaded: Vec<Loaded>,
    max_overlap: Real,
    /// No collider came or went since: a later scan may be skipped (a skipped scan already
    /// taken still stands for the pairs as they were).
    reusable: bool,
}

/// Rolling resistance for the ball colliders of a rapier scene (see the module docs).
///
/// Register every grain and every surface collider once, then call [`Self::before_step`] before
/// each `PhysicsPipeline::step` (or `PhysicsWorld::step`) with the scene's sets, and set
/// `integration_parameters.warmstart_joints = true`. Colliders that were never registered take
/// no part (their contacts roll freely).
///
/// ```
/// use demcal::sim::rolling::{RollingModel, RollingResistance};
/// use rapier3d::prelude::*;
/// let mut world = PhysicsWorld::new();
/// world.integration_parameters.warmstart_joints = true;
/// let mut rolling = RollingResistance::new(RollingModel::Constant);
/// let floor = world.insert_collider(ColliderBuilder::cuboid(1.0, 1.0, 0.01).build(), None);
/// rolling.add_surface(floor, 0.1);
/// let (_, ball) = world.insert(
///     RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 0.0125)).build(),
///     ColliderBuilder::ball(0.0025).build(),
/// );
/// rolling.add_grain(ball, 0.0025, 0.1);
/// for _ in 0..10 {
///     let PhysicsWorld { integration_parameters, bodies, colliders, narrow_phase, impulse_joints, .. } = &mut world;
///     rolling.before_step(integration_parameters, bodies, colliders, narrow_phase, impulse_joints);
///     world.step();
/// }
/// ```
#[derive(Clone, Debug)]
pub struct RollingResistance {
    model: RollingModel,
    roles: FxHashMap<ColliderHandle, Role>,
    contacts: BTreeMap<(u64, u64), ContactJoint>,
    step: u64,
    changes: JointChanges,
    resting: Option<Resting>,
    reused_scans: u64,
    /// `user_data` of the joints created.
    joint_tag: u128,
}

/// How often the joints were touched since the start: a resting bed should touch none (every
/// change is motion rapier must solve, and a body whose joint changes cannot sleep).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct JointChanges {
    /// Joints created (a pair began to carry load).
    pub created: u64,
    /// Joints removed (a pair parted or lost its load).
    pub removed: u64,
    /// Clamps re-set (the wanted torque moved out of tolerance).
    pub reforced: u64,
    /// Frames re-aligned (the normal tilted or the rolling direction turned).
    pub realigned: u64,
}

/// Whether every dynamic body sleeps (fixed and kinematic ones do not count).
fn all_asleep(bodies: &RigidBodySet) -> bool {
    bodies
        .iter()
        .all(|(_, b)| !b.is_dynamic() || b.is_sleeping())
}

fn key_of(h: ColliderHandle) -> u64 {
    let (i, g) = h.into_raw_parts();
    ((i as u64) << 32) | g as u64
}

/// The EPSD spring's stiffness of a pair, N m / rad: `k_r = 2.25 k_n mu_r^2 R_eff^2` with
/// `k_n = m_eff omega^2` of rapier's soft contact (Ai et al. 2011, after Iwashita & Oda).
fn spring_stiffness(l: &Loaded, params: &IntegrationParameters) -> Real {
    let omega = std::f32::consts::TAU * params.contact_softness.natural_frequency;
    2.25 * l.m_eff * omega * omega * (l.mu_r * l.r_eff).powi(2)
}

/// Whether a joint clamped at `current` N m is re-clamped to `wanted`: where it binds (or uses
/// more torque than `wanted`) and is off by more than [`FORCE_TOLERANCE`], or anywhere once
/// `wanted` leaves [0.5, 2] of it.
fn needs_new_clamp(current: Real, wanted: Real, used: Real, binding: bool) -> bool {
    let off = (wanted - current).abs() > FORCE_TOLERANCE * current;
    off && (binding || used > wanted) || !(0.5 * current..=2.0 * current).contains(&wanted)
}

/// Sets a joint's clamp: `force` on the rolling axes, [`TWISTING`] of it on twisting.
fn set_clamp(joint: &mut GenericJoint, force: Real) {
    joint
        .set_motor_max_force(JointAxis::AngX, TWISTING * force)
        .set_motor_max_force(JointAxis::AngY, force)
        .set_motor_max_force(JointAxis::AngZ, force);
}

/// Moves a joint's frames to `local1` and `local2` (`basis` in world axes), carrying the
/// warm-start impulses of its rolling axes, which were `y_now` and `z_now`, into the new ones.
fn set_frames(
    joint: &mut GenericJoint,
    (y_now, z_now): (Vector, Vector),
    basis: Rotation,
    local1: Rotation,
    local2: Rotation,
) {
    let (iy, iz) = (
        joint.motors[JointAxis::AngY as usize].impulse,
        joint.motors[JointAxis::AngZ as usize].impulse,
    );
    let torque = y_now * iy + z_now * iz;
    joint
        .set_local_frame1(Pose::from_rotation(local1))
        .set_local_frame2(Pose::from_rotation(local2));
    joint.motors[JointAxis::AngY as usize].impulse = torque.dot(basis * Vector::Y);
    joint.motors[JointAxis::AngZ as usize].impulse = torque.dot(basis * Vector::Z);
}

/// A rotation whose x axis is `n` and whose y axis is `hint` made orthogonal to it.
fn frame(n: Vector, hint: Vector) -> Rotation {
    let mut y = hint - n * hint.dot(n);
    if y.length_squared() < 1e-12 {
        y = n.any_orthonormal_vector();
    }
    let y = y.normalize();
    Rotation::from_mat3(&Matrix::from_cols(n, y, n.cross(y)))
}

impl RollingResistance {
    /// Rolling resistance of the given model, with no colliders registered yet.
    pub fn new(model: RollingModel) -> Self {
        Self {
            model,
            roles: FxHashMap::default(),
            contacts: BTreeMap::new(),
            step: 0,
            changes: JointChanges::default(),
            resting: None,
            reused_scans: 0,
            joint_tag: ROLLING_JOINT_TAG,
        }
    }

    /// The `user_data` the joints created from now on carry (default [`ROLLING_JOINT_TAG`]).
    /// bevy_rapier reads a joint's `user_data` as the bits of the entity it belongs to, and its
    /// debug render skips the joints of an entity with `DebugRenderVisibility::Hidden`: a Bevy
    /// scene passes such an entity's `to_bits()` here, before the first step.
    pub fn set_joint_tag(&mut self, tag: u128) {
        self.joint_tag = tag;
    }

    /// The `user_data` of the joints created.
    pub fn joint_tag(&self) -> u128 {
        self.joint_tag
    }

    /// Registers a ball collider of `radius` m with grain-grain rolling friction `mu_r`.
    pub fn add_grain(&mut self, collider: ColliderHandle, radius: Real, mu_r: Real) {
        self.stop_reusing_the_scan();
        self.roles.insert(
            collider,
            Role::Grain {
                radius,
                rolling_friction: mu_r,
            },
        );
    }

    /// Registers a surface collider with grain-surface rolling friction `mu_r`.
    pub fn add_surface(&mut self, collider: ColliderHandle, mu_r: Real) {
        self.stop_reusing_the_scan();
        self.roles.insert(
            collider,
            Role::Surface {
                rolling_friction: mu_r,
            },
        );
    }

    /// Forgets a collider (call it when you remove one; its joints go at the next step).
    pub fn remove_collider(&mut self, collider: ColliderHandle) {
        self.stop_reusing_the_scan();
        self.roles.remove(&collider);
    }

    /// A collider came or went: the next scan reads rapier's pairs again.
    fn stop_reusing_the_scan(&mut self) {
        if let Some(r) = &mut self.resting {
            r.reusable = false;
        }
    }

    /// Steps whose contact scan was skipped because every body slept (see the module docs).
    pub fn reused_scans(&self) -> u64 {
        self.reused_scans
    }

    /// Number of rolling joints alive (one per loaded contact pair).
    pub fn joint_count(&self) -> usize {
        self.contacts.len()
    }

    /// The joint changes so far.
    pub fn changes(&self) -> JointChanges {
        self.changes
    }

    /// Removes every rolling joint from `joints` (e.g. to switch rolling resistance off).
    pub fn clear(&mut self, joints: &mut ImpulseJointSet) {
        self.resting = None;
        for c in std::mem::take(&mut self.contacts).into_values() {
            joints.remove(c.joint, true);
        }
    }

    /// The pair's rolling friction, effective radius and effective mass, or `None` if the pair
    /// has no rolling resistance (no grain in it, or an unregistered collider).
    fn pair_props(
        &self,
        c1: ColliderHandle,
        c2: ColliderHandle,
        m1: Real,
        m2: Real,
    ) -> Option<(Real, Real, Real)> {
        let m_eff = |a: Real, b: Real| {
            if a > 0.0 && b > 0.0 {
                a * b / (a + b)
            } else {
                a.max(b)
            }
        };
        match (self.roles.get(&c1)?, self.roles.get(&c2)?) {
            (
                Role::Grain {
                    radius: r1,
                    rolling_friction: f1,
                },
                Role::Grain {
                    radius: r2,
                    rolling_friction: f2,
                },
            ) => Some((0.5 * (f1 + f2), r1 * r2 / (r1 + r2), m_eff(m1, m2))),
            (
                Role::Grain { radius, .. },
                Role::Surface {
                    rolling_friction: f,
                },
            )
            | (
                Role::Surface {
                    rolling_friction: f,
                },
                Role::Grain { radius, .. },
            ) => Some((*f, *radius, m_eff(m1, m2))),
            _ => None,
        }
    }

    /// Reads the loaded, resisted pairs of the last step (in key order) and the deepest
    /// overlap of any loaded pair: one pass over rapier's contact pairs, which a caller that
    /// needs the overlap too (demcal's stability guard) need not walk again. [`Self::apply`]
    /// takes it before the next step; [`Self::before_step`] does both.
    pub fn scan(
        &self,
        bodies: &RigidBodySet,
        colliders: &ColliderSet,
        narrow_phase: &NarrowPhase,
    ) -> ContactScan {
        let all_asleep = all_asleep(bodies);
        if let (true, Some(r @ Resting { reusable: true, .. })) = (all_asleep, &self.resting) {
            return ContactScan {
                loaded: Vec::new(),
                max_overlap: r.max_overlap,
                all_asleep,
                skipped: true,
            };
        }
        let mut out = Vec::new();
        let mut max_overlap: Real = 0.0;
        for pair in narrow_phase.contact_pairs() {
            let mut normal_impulse = 0.0;
            for m in pair.solver_manifolds() {
                for pt in &m.points {
                    normal_impulse += pt.data.impulse;
                    max_overlap = max_overlap.max(-pt.dist);
                }
            }
            if normal_impulse <= 0.0 {
                continue;
            }
            let (Some(k1), Some(k2)) =
                (colliders.get(pair.collider1), colliders.get(pair.collider2))
            else {
                continue;
            };
            let (Some(body1), Some(body2)) = (k1.parent(), k2.parent()) else {
                continue;
            };
            let (Some(b1), Some(b2)) = (bodies.get(body1), bodies.get(body2)) else {
                continue;
            };
            let mass = |b: &rapier3d::prelude::RigidBody| {
                if b.is_dynamic() {
                    b.mass()
                } else {
                    0.0
                }
            };
            let Some((mu_r, r_eff, m_eff)) =
                self.pair_props(pair.collider1, pair.collider2, mass(b1), mass(b2))
            else {
                continue;
            };
            if mu_r <= 0.0 {
                continue;
            }
            let normal = match (
                self.roles.get(&pair.collider1),
                self.roles.get(&pair.collider2),
            ) {
                // Between two balls the line of centres is the exact normal.
                (Some(Role::Grain { .. }), Some(Role::Grain { .. })) => {
                    (b2.translation() - b1.translation()).normalize_or_zero()
                }
                _ => pair
                    .solver_manifolds()
                    .iter()
                    .find(|m| !m.points.is_empty())
                    .map_or(Vector::ZERO, |m| m.data.normal),
            };
            if normal == Vector::ZERO {
                continue;
            }
            out.push(Loaded {
                key: (key_of(pair.collider1), key_of(pair.collider2)),
                body1,
                body2,
                normal,
                normal_impulse,
                mu_r,
                r_eff,
                m_eff,
            });
        }
        out.sort_by_key(|l| l.key);
        ContactScan {
            loaded: out,
            max_overlap,
            all_asleep,
            skipped: false,
        }
    }

    /// The clamp a pair's motors want, N m, and the updated EPSD rotation.
    fn wanted_force(
        &self,
        l: &Loaded,
        theta: Vector,
        w_rel: Vector,
        params: &IntegrationParameters,
    ) -> (Real, Vector) {
        let dt = params.dt;
        let limit = l.mu_r * l.r_eff * l.normal_impulse / dt;
        match self.model {
            // The substep spring's clamp is always the limit: its rotation is rapier's.
            RollingModel::Constant | RollingModel::EpsdSubstep => (limit, Vector::ZERO),
            RollingModel::Epsd => {
                let k_r = spring_stiffness(l, params);
                if k_r <= 0.0 {
                    return (limit, Vector::ZERO);
                }
                let mut theta = theta + (w_rel - l.normal * w_rel.dot(l.normal)) * dt;
                theta -= l.normal * theta.dot(l.normal);
                let cap = limit / k_r;
                if theta.length() > cap {
                    theta *= cap / theta.length();
                }
                (k_r * theta.length(), theta)
            }
        }
    }

    /// Creates, re-aligns and removes the rolling joints from the contacts of the last step.
    /// Call it before every step, with the same sets the step gets.
    pub fn before_step(
        &mut self,
        params: &IntegrationParameters,
        bodies: &RigidBodySet,
        colliders: &ColliderSet,
        narrow_phase: &NarrowPhase,
        joints: &mut ImpulseJointSet,
    ) {
        let scan = self.scan(bodies, colliders, narrow_phase);
        self.apply(scan, params, bodies, joints);
    }

    /// Creates, re-aligns and removes the rolling joints from a [`ContactScan`] of the last
    /// step (bodies removed since are skipped).
    pub fn apply(
        &mut self,
        scan: ContactScan,
        params: &IntegrationParameters,
        bodies: &RigidBodySet,
        joints: &mut ImpulseJointSet,
    ) {
        self.step += 1;
        let loaded = if scan.skipped {
            self.reused_scans += 1;
            // Nothing woke since (a joint, a lid's force or a velocity set between the steps
            // can wake a body): nothing to do. Otherwise, what the skipped scan would have read.
            match &self.resting {
                Some(_) if all_asleep(bodies) => return,
                Some(r) => r.loaded.clone(),
                None => Vec::new(),
            }
        } else {
            self.resting = scan.all_asleep.then(|| Resting {
                loaded: scan.loaded.clone(),
                max_overlap: scan.max_overlap,
                reusable: true,
            });
            scan.loaded
        };
        let step = self.step;
        let dt_sub = params.dt / params.num_solver_iterations.max(1) as Real;
        let asleep = |h: RigidBodyHandle| {
            bodies
                .get(h)
                .is_none_or(|b| !b.is_dynamic() || b.is_sleeping())
        };
        for l in loaded {
            let (Some(b1), Some(b2)) = (bodies.get(l.body1), bodies.get(l.body2)) else {
                continue;
            };
            let w_rel = b1.angvel() - b2.angvel();
            let rolling_dir = w_rel - l.normal * w_rel.dot(l.normal);
            let q1 = *b1.rotation();
            if let Some(c) = self.contacts.get_mut(&l.key) {
                c.seen = step;
                if asleep(l.body1) && asleep(l.body2) {
                    continue;
                }
            }
            let existing = self.contacts.get(&l.key).copied();
            if self.model == RollingModel::EpsdSubstep {
                let (limit, _) = self.wanted_force(&l, Vector::ZERO, Vector::ZERO, params);
                match existing {
                    None => {
                        let pair = PairState {
                            q1,
                            q2: *b2.rotation(),
                            rolling_dir,
                            force: limit,
                            theta: Vector::ZERO,
                            used: 0.0,
                            binding: false,
                        };
                        let k_r = spring_stiffness(&l, params);
                        self.create_joint(&l, &pair, k_r, step, joints);
                    }
                    Some(c) => self.update_spring(&l, c, (q1, *b2.rotation()), limit, joints),
                }
                continue;
            }
            // The torque the motors applied in the last substep, per axis, N m: the clamp
            // matters only where it binds, so a contact held below its clamp (a resting heap)
            // needs no new clamp and no new axes.
            let used = existing.map_or(0.0, |c| {
                joints.get(c.joint).map_or(0.0, |j| {
                    let m = &j.data.motors;
                    m[JointAxis::AngY as usize]
                        .impulse
                        .abs()
                        .max(m[JointAxis::AngZ as usize].impulse.abs())
                        / dt_sub
                })
            });
            let binding = existing.is_none_or(|c| used >= 0.9 * c.max_force);
            // A contact its motors hold does not roll: its relative spin is the solver's
            // noise, and summing it into the EPSD rotation would random-walk the clamp of
            // a resting heap (the clamp falls, a grain creeps, the heap never sleeps).
            let (force, theta) = self.wanted_force(
                &l,
                existing.map_or(Vector::ZERO, |c| c.theta),
                if binding { w_rel } else { Vector::ZERO },
                params,
            );
            let pair = PairState {
                q1,
                q2: *b2.rotation(),
                rolling_dir,
                force,
                theta,
                used,
                binding,
            };
            match existing {
                None => self.create_joint(&l, &pair, 0.0, step, joints),
                Some(c) => self.update_joint(&l, c, &pair, params.dt, joints),
            }
        }
        // Pairs that parted (or lost their load) lose their joint; sleeping pairs keep theirs.
        let gone: Vec<(u64, u64)> = self
            .contacts
            .iter()
            .filter(|(_, c)| c.seen != step && !(asleep(c.body1) && asleep(c.body2)))
            .map(|(k, _)| *k)
            .collect();
        for k in gone {
            if let Some(c) = self.contacts.remove(&k) {
                joints.remove(c.joint, false);
                self.changes.removed += 1;
            }
        }
    }

    /// A joint for a pair that began to carry load, its frame on the contact normal and its
    /// first rolling axis along the rolling direction. With `k_r` > 0 (`epsd_substep`) the two
    /// rolling axes are force-based position motors of that stiffness towards the frames'
    /// relative rotation at creation (none), clamped at the rolling limit: rapier rebuilds
    /// their rows every substep, so the spring is implicit there. Otherwise they are rigid
    /// velocity rows; twisting is one in both.
    fn create_joint(
        &mut self,
        l: &Loaded,
        p: &PairState,
        k_r: Real,
        step: u64,
        joints: &mut ImpulseJointSet,
    ) {
        let basis = frame(l.normal, p.rolling_dir);
        let local_rot1 = p.q1.inverse() * basis;
        let rolling = |b: GenericJointBuilder, axis| {
            let b = if k_r > 0.0 {
                b.motor_position(axis, 0.0, k_r, 0.0)
                    .motor_model(axis, MotorModel::ForceBased)
            } else {
                b.motor_velocity(axis, 0.0, 0.0)
            };
            b.motor_max_force(axis, p.force)
        };
        let joint = GenericJointBuilder::new(JointAxesMask::empty())
            .contacts_enabled(true)
            .local_frame1(Pose::from_rotation(local_rot1))
            .local_frame2(Pose::from_rotation(p.q2.inverse() * basis))
            .motor_velocity(JointAxis::AngX, 0.0, 0.0)
            .motor_max_force(JointAxis::AngX, TWISTING * p.force);
        let joint = rolling(rolling(joint, JointAxis::AngY), JointAxis::AngZ)
            .user_data(self.joint_tag)
            .build();
        let joint = joints.insert(l.body1, l.body2, joint, false);
        self.changes.created += 1;
        self.contacts.insert(
            l.key,
            ContactJoint {
                joint,
                body1: l.body1,
                body2: l.body2,
                local_rot1,
                max_force: p.force,
                theta: p.theta,
                k_r,
                seen: step,
            },
        );
    }

    /// `epsd_substep`: reads the spring's rotation off the joint's frames and re-anchors them
    /// where the rotation passed the plastic limit (the anchor slips back to it), the frame
    /// left the contact normal, twisting wound up the frames or the clamp binds off the rolling
    /// direction; re-clamps as the other models do. A resting contact touches nothing.
    fn update_spring(
        &mut self,
        l: &Loaded,
        c: ContactJoint,
        (q1, q2): (Rotation, Rotation),
        limit: Real,
        joints: &mut ImpulseJointSet,
    ) {
        // Read first: `get_mut` marks a joint modified, and a resting contact must not be.
        let Some(j) = joints.get(c.joint) else {
            return;
        };
        let f1 = q1 * c.local_rot1;
        let f2 = q2 * j.data.local_frame2.rotation;
        // The relative rotation in frame 1's axes: x is twisting, y and z the spring's.
        let rotation = (f1.inverse() * f2).to_scaled_axis();
        let theta = f1 * Vector::new(0.0, rotation.y, rotation.z);
        let theta = theta - l.normal * theta.dot(l.normal);
        let cap = limit / c.k_r;
        let torque = c.k_r * theta.length();
        let binding = torque >= 0.9 * c.max_force.min(limit);
        let (y_now, z_now) = (f1 * Vector::Y, f1 * Vector::Z);
        let tilted = (f1 * Vector::X).dot(l.normal) < FRAME_TOLERANCE.cos();
        let twisted = rotation.x.abs() > FRAME_TOLERANCE;
        let slipped = theta.length() > cap * (1.0 + FORCE_TOLERANCE);
        let turned = binding
            && theta.length() > 0.0
            && theta.normalize().dot(y_now).abs() < FRAME_TOLERANCE.cos();
        let reforce = needs_new_clamp(c.max_force, limit, torque, binding);
        let reanchor = tilted || twisted || slipped || turned;
        if !(reanchor || reforce) {
            return;
        }
        let Some(j) = joints.get_mut(c.joint, false) else {
            return;
        };
        let entry = self.contacts.get_mut(&l.key).expect("looked up above");
        if reanchor {
            self.changes.realigned += 1;
            let hint = if theta.length() > 0.0 { theta } else { y_now };
            let basis = frame(l.normal, hint);
            let theta = theta * (cap / theta.length()).min(1.0);
            entry.local_rot1 = q1.inverse() * basis;
            let local2 = q2.inverse() * Rotation::from_scaled_axis(theta) * basis;
            set_frames(&mut j.data, (y_now, z_now), basis, entry.local_rot1, local2);
        }
        if reforce {
            self.changes.reforced += 1;
            entry.max_force = limit;
            set_clamp(&mut j.data, limit);
        }
    }

    /// Re-aligns or re-clamps the joint `c` of a pair still loaded, where it binds and is off by
    /// more than the tolerances; records its EPSD rotation.
    fn update_joint(
        &mut self,
        l: &Loaded,
        c: ContactJoint,
        p: &PairState,
        dt: Real,
        joints: &mut ImpulseJointSet,
    ) {
        let basis_now = p.q1 * c.local_rot1;
        let x_now = basis_now * Vector::X;
        let y_now = basis_now * Vector::Y;
        let tilted = x_now.dot(l.normal) < FRAME_TOLERANCE.cos();
        // The three rows share one clamp, so a frame off the normal only turns the
        // clamp's box: it matters only where the clamp binds.
        let drifted = tilted && p.binding;
        let reforce = needs_new_clamp(c.max_force, p.force, p.used, p.binding);
        // Keep the first rolling axis along the rolling direction while the clamp
        // binds (it is a box per axis, sqrt(2) wider along a diagonal).
        let turned = p.binding
            && p.rolling_dir.length() * dt > ALIGN_ROTATION
            && p.rolling_dir.normalize().dot(y_now).abs() < FRAME_TOLERANCE.cos();
        let entry = self.contacts.get_mut(&l.key).expect("looked up above");
        entry.theta = p.theta;
        if !(drifted || turned || reforce) {
            return;
        }
        let Some(j) = joints.get_mut(c.joint, false) else {
            return;
        };
        if drifted || turned {
            self.changes.realigned += 1;
            let hint = if p.rolling_dir.length() > 1e-3 {
                p.rolling_dir
            } else {
                y_now
            };
            let basis = frame(l.normal, hint);
            entry.local_rot1 = p.q1.inverse() * basis;
            let z_now = basis_now * Vector::Z;
            let local2 = p.q2.inverse() * basis;
            set_frames(&mut j.data, (y_now, z_now), basis, entry.local_rot1, local2);
        }
        if reforce {
            self.changes.reforced += 1;
            entry.max_force = p.force;
            set_clamp(&mut j.data, p.force);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_puts_x_on_the_normal_and_y_on_the_rolling_direction() {
        let n = Vector::new(0.0, 0.6, 0.8);
        let hint = Vector::new(1.0, 0.3, 0.0);
        let q = frame(n, hint);
        assert!((q * Vector::X - n).length() < 1e-5);
        let y = q * Vector::Y;
        assert!(y.dot(n).abs() < 1e-5);
        let expected = (hint - n * hint.dot(n)).normalize();
        assert!((y - expected).length() < 1e-5);
        // A hint along the normal still gives a valid frame.
        let q = frame(n, n);
        assert!(((q * Vector::Y).length() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn epsd_clamp_grows_with_rotation_up_to_the_plastic_limit() {
        let r = RollingResistance::new(RollingModel::Epsd);
        let params = IntegrationParameters {
            dt: 0.01,
            ..IntegrationParameters::default()
        };
        let l = Loaded {
            key: (0, 0),
            body1: RigidBodyHandle::invalid(),
            body2: RigidBodyHandle::invalid(),
            normal: Vector::Z,
            normal_impulse: 0.01,
            mu_r: 0.1,
            r_eff: 0.0025,
            m_eff: 1e-4,
        };
        let limit = 0.1 * 0.0025 * 0.01 / 0.01;
        let (f1, th1) = r.wanted_force(&l, Vector::ZERO, Vector::new(0.1, 0.0, 0.0), &params);
        assert!(f1 > 0.0 && f1 < limit, "{f1} vs {limit}");
        assert!(th1.z.abs() < 1e-9, "spin about the normal is not rolling");
        let (f2, _) = r.wanted_force(&l, th1, Vector::new(0.1, 0.0, 0.0), &params);
        assert!(
            (f2 - 2.0 * f1).abs() < 1e-6 * limit,
            "linear in rotation while elastic"
        );
        let (f3, th3) = r.wanted_force(&l, Vector::ZERO, Vector::new(1e6, 0.0, 0.0), &params);
        assert!(
            (f3 - limit).abs() < 1e-4 * limit,
            "plastic limit {f3} vs {limit}"
        );
        // Unwinding lowers the clamp again.
        let (f4, _) = r.wanted_force(&l, th3, Vector::new(-1e3, 0.0, 0.0), &params);
        assert!(f4 < f3);
    }
}
