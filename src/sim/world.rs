//! The simulation world: owns the rapier sets, the particles, the fixtures and the injectors,
//! and steps them with demcal's additions (exact pair properties, rolling resistance, guard).
//!
//! Callers see [`ParticleId`] and [`FixtureId`], never rapier handles.
use super::guard::{self, EnergyWatch, GuardSettings};
use super::inject::Injector;
use super::rolling::{ContactScan, RollingModel, RollingResistance};
use super::settings::SimSettings;
use crate::error::{Error, Result};
use crate::fixture::{FixtureBuilder, Motion, Part};
use crate::material::ParticleSpec;
use rapier3d::prelude::*;
use std::time::{Duration, Instant};

const PARTICLE_TAG: u128 = 1 << 64;
const FIXTURE_TAG: u128 = 2 << 64;

/// Stable identifier of a particle in a [`World`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParticleId(pub u32);

/// Stable identifier of a fixture in a [`World`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FixtureId(pub u32);

/// Particle-particle contact properties and particle density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grain {
    /// Particle density, kg/m^3.
    pub density: f32,
    /// Particle-particle sliding friction.
    pub friction: f32,
    /// Particle-particle restitution.
    pub restitution: f32,
    /// Particle-particle rolling friction.
    pub rolling_friction: f32,
    /// Rolling resistance model.
    pub rolling_model: RollingModel,
}

impl Grain {
    /// The grain of a material spec.
    pub fn from_spec(p: &ParticleSpec) -> Self {
        let c = super::mapping::grain_pair(p);
        Self {
            density: p.density as f32,
            friction: c.friction,
            restitution: c.restitution,
            rolling_friction: c.rolling_friction,
            rolling_model: c.rolling_model,
        }
    }

    /// A ball collider of `radius` m of this grain: its density, and its friction and
    /// restitution with rapier's `Average` rule, so two grains get exactly those values
    /// (demcal's worlds and a user's scene build grains alike).
    pub fn collider(&self, radius: f32) -> ColliderBuilder {
        ColliderBuilder::ball(radius)
            .density(self.density)
            .friction(self.friction)
            .friction_combine_rule(CoefficientCombineRule::Average)
            .restitution(self.restitution)
            .restitution_combine_rule(CoefficientCombineRule::Average)
    }
}

/// A snapshot of one particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleState {
    /// Identifier.
    pub id: ParticleId,
    /// Centre, m.
    pub position: Vector,
    /// Linear velocity, m/s.
    pub velocity: Vector,
    /// Angular velocity, rad/s.
    pub angvel: Vector,
    /// Radius, m.
    pub radius: f32,
    /// Mass, kg.
    pub mass: f32,
}

#[derive(Clone, Debug)]
struct Particle {
    body: RigidBodyHandle,
    collider: ColliderHandle,
    radius: f32,
    mass: f32,
}

#[derive(Clone, Debug)]
struct Fixture {
    name: String,
    body: RigidBodyHandle,
    base: Pose,
    motion: Motion,
    /// A loaded lid (see [`World::add_loaded_lid`]): the constant force on it, N.
    load: Option<Vector>,
}

/// Where the wall-clock time of the steps went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimings {
    /// Time inside rapier's `step`.
    pub rapier: Duration,
    /// Time in demcal's own per-step work (fixtures, injection, rolling resistance, guard).
    pub demcal: Duration,
    /// Particles advanced, summed over the steps (the work done).
    pub particle_steps: u64,
}

/// The simulation world.
pub struct World {
    physics: PhysicsWorld,
    settings: SimSettings,
    guard: GuardSettings,
    grain: Grain,
    particles: Vec<Option<Particle>>,
    live: usize,
    min_radius: f32,
    fixtures: Vec<Fixture>,
    injectors: Vec<Injector>,
    rolling: RollingResistance,
    /// The contacts of the last step, read once for the guard and the rolling joints.
    scan: ContactScan,
    energy: EnergyWatch,
    time: f64,
    step: u64,
    timings: StepTimings,
    max_overlap: f32,
    rolling_enabled: bool,
    guard_enabled: bool,
}

impl World {
    /// An empty world for particles of `grain`, stepped with `settings`.
    pub fn new(grain: Grain, settings: SimSettings) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -settings.gravity);
        settings.apply(&mut physics.integration_parameters);
        Self {
            physics,
            settings,
            guard: GuardSettings::default(),
            grain,
            particles: Vec::new(),
            live: 0,
            min_radius: f32::INFINITY,
            fixtures: Vec::new(),
            injectors: Vec::new(),
            rolling: RollingResistance::new(grain.rolling_model),
            scan: ContactScan::default(),
            energy: EnergyWatch::default(),
            time: 0.0,
            step: 0,
            timings: StepTimings::default(),
            max_overlap: 0.0,
            rolling_enabled: true,
            guard_enabled: true,
        }
    }

    /// The settings this world steps with.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// rapier's integration parameters this world steps with.
    pub fn integration_parameters(&self) -> &rapier3d::prelude::IntegrationParameters {
        &self.physics.integration_parameters
    }

    /// The gravity this world steps with, m/s^2.
    pub fn gravity(&self) -> Vector {
        self.physics.gravity
    }

    /// The grain properties.
    pub fn grain(&self) -> &Grain {
        &self.grain
    }

    /// Replaces the guard thresholds.
    pub fn set_guard(&mut self, guard: GuardSettings) {
        self.guard = guard;
    }

    /// The guard thresholds.
    pub fn guard(&self) -> &GuardSettings {
        &self.guard
    }

    /// Switches rolling resistance on or off (off reproduces bare rapier, for comparisons).
    pub fn set_rolling_resistance(&mut self, on: bool) {
        self.rolling_enabled = on;
        if !on {
            self.rolling.clear(&mut self.physics.impulse_joints);
        }
    }

    /// Switches the stability guard on or off (off only for benchmarks of bare stepping).
    pub fn set_guard_enabled(&mut self, on: bool) {
        self.guard_enabled = on;
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Time step, s.
    pub fn dt(&self) -> f64 {
        self.settings.dt
    }

    /// Wall-clock time spent so far, split between rapier and demcal.
    pub fn timings(&self) -> StepTimings {
        self.timings
    }

    /// Deepest overlap seen in the last step, m.
    pub fn max_overlap(&self) -> f32 {
        self.max_overlap
    }

    /// Number of particles in the world.
    pub fn particle_count(&self) -> usize {
        self.live
    }

    /// How often the rolling joints were created, removed, re-clamped or re-aligned so far.
    pub fn rolling_changes(&self) -> super::rolling::JointChanges {
        self.rolling.changes()
    }

    /// Steps whose rolling-resistance contact scan was skipped because every grain slept.
    pub fn rolling_reused_scans(&self) -> u64 {
        self.rolling.reused_scans()
    }

    /// Number of rolling joints alive.
    pub fn rolling_joint_count(&self) -> usize {
        self.rolling.joint_count()
    }

    /// Number of particles rapier has put to sleep (a resting bulk costs little).
    pub fn sleeping_count(&self) -> usize {
        self.particles
            .iter()
            .flatten()
            .filter(|p| self.physics.bodies[p.body].is_sleeping())
            .count()
    }

    /// Adds a particle at rest at `position`.
    pub fn add_particle(&mut self, position: Vector, radius: f32) -> ParticleId {
        self.add_particle_with_velocity(position, radius, Vector::ZERO)
    }

    /// Adds a particle with an initial velocity.
    pub fn add_particle_with_velocity(
        &mut self,
        position: Vector,
        radius: f32,
        velocity: Vector,
    ) -> ParticleId {
        let id = self.particles.len() as u32;
        let body = self.settings.grain_body(position, velocity);
        let collider = self
            .grain
            .collider(radius)
            .user_data(PARTICLE_TAG | id as u128)
            .build();
        let (body, collider) = self.physics.insert(body, collider);
        self.rolling
            .add_grain(collider, radius, self.grain.rolling_friction);
        let mass = self.grain.density * 4.0 / 3.0 * std::f32::consts::PI * radius.powi(3);
        self.particles.push(Some(Particle {
            body,
            collider,
            radius,
            mass,
        }));
        self.live += 1;
        self.min_radius = self.min_radius.min(radius);
        self.energy.reset();
        ParticleId(id)
    }

    /// Removes a particle (e.g. one scraped off a container); returns whether it existed.
    pub fn remove_particle(&mut self, id: ParticleId) -> bool {
        let Some(slot) = self.particles.get_mut(id.0 as usize) else {
            return false;
        };
        let Some(p) = slot.take() else { return false };
        // rapier removes the body's joints with it.
        self.physics.remove_body(p.body);
        self.rolling.remove_collider(p.collider);
        self.live -= 1;
        self.energy.reset();
        true
    }

    /// Removes every particle matching `pred`; returns how many went.
    pub fn remove_particles_where(
        &mut self,
        mut pred: impl FnMut(&ParticleState) -> bool,
    ) -> usize {
        let doomed: Vec<ParticleId> = self.particles().filter(|p| pred(p)).map(|p| p.id).collect();
        doomed
            .into_iter()
            .filter(|&id| self.remove_particle(id))
            .count()
    }

    /// Snapshot of one particle.
    pub fn particle(&self, id: ParticleId) -> Option<ParticleState> {
        let p = self.particles.get(id.0 as usize)?.as_ref()?;
        let b = &self.physics.bodies[p.body];
        Some(ParticleState {
            id,
            position: b.translation(),
            velocity: b.linvel(),
            angvel: b.angvel(),
            radius: p.radius,
            mass: p.mass,
        })
    }

    /// Snapshots of every particle, in id order.
    pub fn particles(&self) -> impl Iterator<Item = ParticleState> + '_ {
        (0..self.particles.len() as u32).filter_map(|i| self.particle(ParticleId(i)))
    }

    /// Sets a particle's velocities (e.g. to launch a ball in a test).
    pub fn set_particle_velocity(&mut self, id: ParticleId, v: Vector, w: Vector) {
        if let Some(Some(p)) = self.particles.get(id.0 as usize) {
            let b = &mut self.physics.bodies[p.body];
            b.set_linvel(v, true);
            b.set_angvel(w, true);
            // Energy fed in by hand: the no-input energy check starts afresh.
            self.energy.reset();
        }
    }

    /// Adds a kinematic fixture; its colliders carry its surface's exact contact properties.
    pub fn add_fixture(&mut self, f: FixtureBuilder) -> Result<FixtureId> {
        let pose0 = f.motion.displacement_at(self.time) * f.pose;
        let body = self.physics.insert_body(
            RigidBodyBuilder::kinematic_position_based()
                .pose(pose0)
                .build(),
        );
        self.attach_fixture(f, body, None)
    }

    /// Adds a loaded lid (a shear-cell cover, a press plate): a dynamic body of `mass` kg made
    /// of the fixture's parts, free only to translate along z, pressed by the constant `force`
    /// (N; gravity does not act on it, so `force` is the whole load). Horizontally it follows
    /// the fixture's [`Motion`] exactly (its x, y velocity is set each step to reach the
    /// prescribed position); rotations are locked. Contacts with particles count as with any
    /// fixture: the surface's exact properties, [`World::fixture_contact_force`]. Loaded lids
    /// touch particles and kinematic fixtures, never each other.
    pub fn add_loaded_lid(
        &mut self,
        f: FixtureBuilder,
        force: Vector,
        mass: f32,
    ) -> Result<FixtureId> {
        if !(mass.is_finite() && mass > 0.0 && force.is_finite()) {
            return Err(Error::Setup(format!(
                "loaded lid '{}': mass {mass} kg and force {force:?} N must be finite, mass > 0",
                f.name
            )));
        }
        let pose0 = f.motion.displacement_at(self.time) * f.pose;
        let mut body = RigidBodyBuilder::dynamic()
            .pose(pose0)
            .lock_rotations()
            .enabled_translations(false, false, true)
            .gravity_scale(0.0)
            .additional_mass(mass)
            .can_sleep(false)
            .build();
        body.add_force(force, true);
        let body = self.physics.insert_body(body);
        self.attach_fixture(f, body, Some(force))
    }

    /// Replaces the constant force on a loaded lid, N (no effect on other fixtures).
    pub fn set_lid_force(&mut self, id: FixtureId, force: Vector) {
        if let Some(f) = self.fixtures.get_mut(id.0 as usize) {
            if f.load.is_some() {
                f.load = Some(force);
                let b = &mut self.physics.bodies[f.body];
                b.reset_forces(true);
                b.add_force(force, true);
            }
        }
    }

    /// The force the particles exerted on a fixture during the last step, N: the sum over its
    /// contacts of the normal and friction impulses (summed over the substeps) divided by `dt`.
    pub fn fixture_contact_force(&self, id: FixtureId) -> Vector {
        use rapier3d::utils::OrthonormalBasis;
        let mut impulse = Vector::ZERO;
        for pair in self.physics.narrow_phase.contact_pairs() {
            let (Some(o1), Some(o2)) = (self.owner(pair.collider1), self.owner(pair.collider2))
            else {
                continue;
            };
            // The fixture's side: +1 if it is collider 1, -1 if collider 2.
            let sign = match (o1, o2) {
                (Err(f), Ok(_)) if f == id.0 as usize => 1.0,
                (Ok(_), Err(f)) if f == id.0 as usize => -1.0,
                _ => continue,
            };
            for m in pair.solver_manifolds() {
                // rapier's solver pushes body 1 along `dir = -normal` and spans friction with
                // the deterministic basis `(t1, dir x t1)`, t1 = dir.orthonormal_vector()
                // (`compute_tangent_contact_directions`); impulses act on body 1.
                let dir = -m.data.normal;
                let t1 = dir.orthonormal_vector();
                let t2 = dir.cross(t1);
                for pt in &m.points {
                    let ti = pt.data.tangent_impulse;
                    impulse += sign * (dir * pt.data.impulse + t1 * ti[0] + t2 * ti[1]);
                }
            }
        }
        impulse / self.settings.dt as f32
    }

    /// Every particle touching fixture `id`, with the deepest overlap it has, to the fixture or
    /// to a neighbour (m): how hard a moving fixture presses each grain it meets. In id order.
    pub fn pressed_by(&self, id: FixtureId) -> Vec<(ParticleId, f32)> {
        let Some(fixture) = self.fixtures.get(id.0 as usize) else {
            return Vec::new();
        };
        let contacts = &self.physics.narrow_phase;
        let deepest = |c: ColliderHandle| {
            contacts
                .contact_pairs_with(c)
                .flat_map(|pair| pair.solver_manifolds())
                .flat_map(|m| m.points.iter())
                .fold(0.0f32, |d, pt| d.max(-pt.dist))
        };
        let mut pressed = Vec::new();
        for &part in self.physics.bodies[fixture.body].colliders() {
            for pair in contacts.contact_pairs_with(part) {
                let other = if pair.collider1 == part {
                    pair.collider2
                } else {
                    pair.collider1
                };
                if let Some(Ok(i)) = self.owner(other) {
                    if pair.has_any_active_contact() {
                        pressed.push((ParticleId(i as u32), deepest(other)));
                    }
                }
            }
        }
        pressed.sort_unstable_by_key(|&(id, _)| id);
        pressed.dedup_by_key(|&mut (id, _)| id);
        pressed
    }

    /// Lets particle `id` pass through fixture `fixture` from now on, as a grain a blade rides
    /// over; every other contact of both stays. The fixture takes a collision group of its
    /// own for it (bits 3-32, by its index; a loaded lid keeps its group and is left alone).
    pub fn let_pass_through(&mut self, fixture: FixtureId, id: ParticleId) {
        let (Some(f), Some(Some(p))) = (
            self.fixtures.get(fixture.0 as usize),
            self.particles.get(id.0 as usize),
        ) else {
            return;
        };
        if f.load.is_some() {
            return;
        }
        let own = Group::from_bits_retain(1 << (2 + fixture.0 % 30));
        for &c in self.physics.bodies[f.body].colliders() {
            let filter = self.physics.colliders[c].collision_groups().filter;
            self.physics.colliders[c].set_collision_groups(InteractionGroups::new(
                own,
                filter,
                InteractionTestMode::And,
            ));
        }
        let grain = &mut self.physics.colliders[p.collider];
        let g = grain.collision_groups();
        grain.set_collision_groups(InteractionGroups::new(
            g.memberships,
            g.filter.difference(own),
            InteractionTestMode::And,
        ));
    }

    /// Attaches a fixture's parts to `body` and records the fixture.
    fn attach_fixture(
        &mut self,
        f: FixtureBuilder,
        body: RigidBodyHandle,
        load: Option<Vector>,
    ) -> Result<FixtureId> {
        let id = self.fixtures.len() as u32;
        // Exact pair properties through rapier's combine rules (sim::mapping), so contact
        // recycling stays on.
        let encode = super::mapping::surface_encoding;
        let (fr, fr_rule) = encode(f.surface.friction, self.grain.friction);
        let (re, re_rule) = encode(f.surface.restitution, self.grain.restitution);
        for part in &f.parts {
            let builder = match part {
                Part::Cuboid { half, pose } => {
                    ColliderBuilder::cuboid(half.x, half.y, half.z).position(*pose)
                }
                Part::Cylinder {
                    half_height,
                    radius,
                    pose,
                } => {
                    // rapier's cylinders stand along y; ours along z.
                    let to_z = Rotation::from_rotation_arc(Vector::Y, Vector::Z);
                    ColliderBuilder::cylinder(*half_height, *radius)
                        .position(*pose * Pose::from_rotation(to_z))
                }
                Part::Cone {
                    half_height,
                    radius,
                    pose,
                } => {
                    let to_z = Rotation::from_rotation_arc(Vector::Y, Vector::Z);
                    ColliderBuilder::cone(*half_height, *radius)
                        .position(*pose * Pose::from_rotation(to_z))
                }
                Part::TriMesh { vertices, indices } => {
                    ColliderBuilder::trimesh(vertices.clone(), indices.clone()).map_err(|e| {
                        Error::Setup(format!("fixture '{}': bad triangle mesh: {e}", f.name))
                    })?
                }
            };
            // A lid's mass is its `additional_mass` alone, and lids do not collide with each
            // other (a shear cell's lid inside its floating ring).
            let builder = if load.is_some() {
                builder
                    .density(0.0)
                    .collision_groups(InteractionGroups::new(
                        Group::GROUP_2,
                        Group::ALL.difference(Group::GROUP_2),
                        InteractionTestMode::And,
                    ))
            } else {
                builder
            };
            let collider = builder
                .friction(fr)
                .friction_combine_rule(fr_rule)
                .restitution(re)
                .restitution_combine_rule(re_rule)
                .user_data(FIXTURE_TAG | id as u128)
                .build();
            let handle = self.physics.insert_collider(collider, Some(body));
            self.rolling.add_surface(handle, f.surface.rolling_friction);
        }
        self.fixtures.push(Fixture {
            name: f.name,
            body,
            base: f.pose,
            motion: f.motion,
            load,
        });
        Ok(FixtureId(id))
    }

    /// The current pose of a fixture.
    pub fn fixture_pose(&self, id: FixtureId) -> Option<Pose> {
        let f = self.fixtures.get(id.0 as usize)?;
        Some(*self.physics.bodies[f.body].position())
    }

    /// The name of a fixture.
    pub fn fixture_name(&self, id: FixtureId) -> Option<&str> {
        self.fixtures.get(id.0 as usize).map(|f| f.name.as_str())
    }

    /// Replaces a fixture's motion from now on (e.g. start tipping once settled). The new curves
    /// act on the fixture's base pose; pass curves that start at the current displacement.
    pub fn set_fixture_motion(&mut self, id: FixtureId, motion: Motion) {
        if let Some(f) = self.fixtures.get_mut(id.0 as usize) {
            f.motion = motion;
        }
    }

    /// Adds an injector.
    pub fn add_injector(&mut self, injector: Injector) -> usize {
        self.injectors.push(injector);
        self.injectors.len() - 1
    }

    /// The injectors, in the order added.
    pub fn injectors(&self) -> &[Injector] {
        &self.injectors
    }

    /// Moves an injector's region (e.g. to keep it inside a rising funnel).
    pub fn set_injector_region(&mut self, index: usize, region: super::inject::Region) {
        if let Some(inj) = self.injectors.get_mut(index) {
            inj.region = region;
        }
    }

    /// Removes every injector (e.g. once a container is full: nothing more falls in).
    pub fn clear_injectors(&mut self) {
        self.injectors.clear();
    }

    /// Whether any injector is still releasing.
    pub fn injecting(&self) -> bool {
        self.injectors.iter().any(|i| !i.is_done())
    }

    /// Total kinetic energy of the particles, J.
    pub fn kinetic_energy(&self) -> f64 {
        self.particles()
            .map(|p| {
                let i = 0.4 * p.mass * p.radius * p.radius;
                0.5 * (p.mass * p.velocity.length_squared() + i * p.angvel.length_squared()) as f64
            })
            .sum()
    }

    /// Largest particle speed, m/s.
    pub fn max_speed(&self) -> f32 {
        self.particles()
            .map(|p| p.velocity.length())
            .fold(0.0, f32::max)
    }

    /// Total particle mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.particles().map(|p| p.mass as f64).sum()
    }

    /// Advances one step: fixtures, injection, rapier, rolling resistance, guard.
    pub fn step(&mut self) -> Result<()> {
        crate::interrupt::check()?;
        let t0 = Instant::now();
        let t_next = self.time + self.settings.dt;
        self.drive_fixtures(t_next);
        self.inject(t_next);
        self.update_rolling();
        let t1 = Instant::now();
        self.physics.step();
        let t2 = Instant::now();
        self.time = t_next;
        self.step += 1;
        self.contacts_pass();
        let result = if self.guard_enabled {
            self.check_guard()
        } else {
            Ok(())
        };
        let t3 = Instant::now();
        self.timings.rapier += t2 - t1;
        self.timings.demcal += (t1 - t0) + (t3 - t2);
        self.timings.particle_steps += self.live as u64;
        result
    }

    /// Steps until simulated time reaches `t` (no-op if already past it).
    pub fn run_until(&mut self, t: f64) -> Result<()> {
        while self.time + 0.5 * self.settings.dt < t {
            self.step()?;
        }
        Ok(())
    }

    /// The friction and restitution rapier's solver uses for every touching pair, as
    /// `(other side, friction, restitution)`: `None` for a particle-particle pair, the fixture
    /// otherwise. A diagnostic: it reads the solver manifolds themselves.
    pub fn contact_properties(&self) -> Vec<(Option<FixtureId>, f32, f32)> {
        let mut out = Vec::new();
        for pair in self.physics.narrow_phase.contact_pairs() {
            let (Some(o1), Some(o2)) = (self.owner(pair.collider1), self.owner(pair.collider2))
            else {
                continue;
            };
            let other = match (o1, o2) {
                (Ok(_), Ok(_)) => None,
                (Err(f), _) | (_, Err(f)) => Some(FixtureId(f as u32)),
            };
            for m in pair.solver_manifolds() {
                if !m.data.solver_contacts.is_empty() {
                    out.push((other, m.data.friction, m.data.restitution));
                }
            }
        }
        out
    }

    fn drive_fixtures(&mut self, t: f64) {
        let dt = self.settings.dt as f32;
        for f in &self.fixtures {
            let pose = f.motion.displacement_at(t) * f.base;
            let body = &mut self.physics.bodies[f.body];
            if f.load.is_some() {
                // A loaded lid: x and y are locked against contacts, so the velocity set here
                // is the one it moves with; z stays free under its load.
                let gap = pose.translation - body.translation();
                let v = body.linvel();
                body.set_linvel(Vector::new(gap.x / dt, gap.y / dt, v.z), true);
            } else {
                body.set_next_kinematic_position(pose);
            }
        }
    }

    fn inject(&mut self, t: f64) {
        if !self.injecting() {
            return;
        }
        // Candidates for overlap: particles near any injector region.
        let regions: Vec<_> = self
            .injectors
            .iter()
            .filter(|i| !i.is_done())
            .map(|i| (i.region, i.radius.1))
            .collect();
        let near: Vec<(Vector, f32)> = self
            .particles()
            .filter(|p| {
                regions.iter().any(|(reg, rmax)| {
                    let d =
                        (p.position - reg.center).abs() - reg.half - Vector::splat(p.radius + rmax);
                    d.max_element() <= 0.0
                })
            })
            .map(|p| (p.position, p.radius))
            .collect();
        let mut fresh = Vec::new();
        for inj in self.injectors.iter_mut().filter(|i| !i.is_done()) {
            let mut existing = near.clone();
            existing.extend(
                fresh
                    .iter()
                    .map(|n: &super::inject::NewParticle| (n.position, n.radius)),
            );
            fresh.extend(inj.release(t, &existing));
        }
        for n in fresh {
            self.add_particle_with_velocity(n.position, n.radius, n.velocity);
        }
    }

    /// Classifies a collider: `Ok(particle index)` or `Err(fixture index)`.
    fn owner(&self, h: ColliderHandle) -> Option<std::result::Result<usize, usize>> {
        let ud = self.physics.colliders.get(h)?.user_data;
        let idx = (ud & 0xFFFF_FFFF) as usize;
        match ud & !0xFFFF_FFFF_FFFF_FFFF {
            PARTICLE_TAG => Some(Ok(idx)),
            FIXTURE_TAG => Some(Err(idx)),
            _ => None,
        }
    }

    /// After the step: one pass over the contacts, for the guard's deepest overlap and (with
    /// rolling resistance on) the next step's rolling joints.
    fn contacts_pass(&mut self) {
        let PhysicsWorld {
            bodies,
            colliders,
            narrow_phase,
            ..
        } = &self.physics;
        if self.rolling_enabled {
            self.scan = self.rolling.scan(bodies, colliders, narrow_phase);
            self.max_overlap = self.scan.max_overlap;
            return;
        }
        let mut max_overlap = 0.0f32;
        for pair in narrow_phase.contact_pairs() {
            for m in pair.solver_manifolds() {
                for pt in &m.points {
                    max_overlap = max_overlap.max(-pt.dist);
                }
            }
        }
        self.max_overlap = max_overlap;
    }

    /// Before the step: rolling joints follow the contacts of the last step (see
    /// [`RollingResistance`]).
    fn update_rolling(&mut self) {
        if !self.rolling_enabled {
            return;
        }
        let PhysicsWorld {
            integration_parameters,
            bodies,
            impulse_joints,
            ..
        } = &mut self.physics;
        self.rolling.apply(
            std::mem::take(&mut self.scan),
            integration_parameters,
            bodies,
            impulse_joints,
        );
    }

    fn check_guard(&mut self) -> Result<()> {
        let (time, step) = (self.time, self.step);
        // rapier disables bodies whose state went non-finite ("quarantine"): that is our NaN.
        if let Some(&h) = self.physics.quarantine().colliders().first() {
            let i = self.owner(h).and_then(|o| o.ok()).unwrap_or(usize::MAX);
            return Err(guard::non_finite(i, time, step));
        }
        if !self.physics.quarantine().bodies().is_empty() {
            return Err(guard::non_finite(usize::MAX, time, step));
        }
        let omega_dt = self.settings.omega_dt_substep();
        if self.live > 0 && omega_dt > self.guard.max_omega_dt_substep {
            let limit = self.guard.max_omega_dt_substep;
            return Err(guard::substep_too_long(omega_dt, limit, time, step));
        }
        let g = self.settings.gravity as f64;
        let mut energy = 0.0f64;
        let mut mass = 0.0f64;
        let mut rsum = 0.0f64;
        for (i, slot) in self.particles.iter().enumerate() {
            let Some(p) = slot else { continue };
            let b = &self.physics.bodies[p.body];
            let (x, v, w) = (b.translation(), b.linvel(), b.angvel());
            if !(x.is_finite() && v.is_finite() && w.is_finite()) {
                return Err(guard::non_finite(i, time, step));
            }
            if let Some((lo, hi)) = self.guard.bounds {
                if (0..3).any(|k| x[k] < lo[k] || x[k] > hi[k]) {
                    return Err(guard::escaped(i, x.to_array(), time, step));
                }
            }
            let m = p.mass as f64;
            let inertia = 0.4 * m * (p.radius as f64).powi(2);
            energy += 0.5 * (m * v.length_squared() as f64 + inertia * w.length_squared() as f64)
                + m * g * x.z as f64;
            mass += m;
            rsum += p.radius as f64;
        }
        if self.live > 0 && self.max_overlap > self.guard.max_overlap_fraction * self.min_radius {
            return Err(guard::overlap(
                self.max_overlap,
                self.min_radius,
                self.guard.max_overlap_fraction,
                time,
                step,
            ));
        }
        // A loaded lid does work on the bulk as it settles: an energy input.
        let input = self.injecting()
            || self
                .fixtures
                .iter()
                .any(|f| f.load.is_some() || f.motion.is_moving_at(time));
        if input || self.live == 0 {
            self.energy.reset();
            return Ok(());
        }
        let tol = self.guard.energy_rise_radii * mass * g * rsum / self.live as f64;
        self.energy.check(energy, tol, time, step)
    }
}
