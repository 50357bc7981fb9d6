//! A calibrated material poured in a Bevy app on bevy_rapier3d: the heap of
//! `examples/user_scene.rs`, with grains and surfaces as Bevy entities.
//!
//! ```sh
//! cargo run --release --features bevy --example bevy_sand [CALIBRATED.toml] [GRAINS|rig] [SEED]
//! ```
//!
//! What a Bevy game needs from demcal, each piece below:
//! - **The engine.** The material holds at the step it was calibrated at. bevy_rapier's default
//!   variable timestep steps up to 1/60 s, and its substeps run several rapier steps with no
//!   system between them, so the rolling resistance would clamp with the wrong `dt`. So: the
//!   material's `IntegrationParameters` on the context, and `TimestepMode::Fixed` at the
//!   material's step with one substep (in a game, run the plugin in `FixedUpdate` at that step:
//!   `RapierPhysicsPlugin::in_fixed_schedule()` with `Time::<Fixed>::from_seconds(dt)`).
//! - **Grains** are entities with `Collider::ball`, the calibrated `Friction` and `Restitution`
//!   (rule `Average`) and density; once bevy_rapier made their rapier body and collider, a
//!   system gives the body demcal's sleep and spin rules and registers the collider with
//!   [`Grains`].
//! - **Surfaces** keep the game's own friction (a box on the floor slides as the game set it)
//!   and ask for the contact hook (`ActiveHooks::MODIFY_SOLVER_CONTACTS`); [`SandHooks`] hands
//!   rapier's hook to [`Grains`], which gives each grain-surface pair its calibrated values.
//! - **Rolling resistance** runs in a system between `PhysicsSet::SyncBackend` and
//!   `PhysicsSet::StepSimulation`, on the context's raw sets. Its joints are raw rapier joints
//!   that bevy_rapier does not track. bevy_rapier reads a joint's `user_data` as the bits of
//!   the entity it belongs to, so [`Grains::set_joint_tag`] gives them one entity of their own,
//!   [`RollingJoints`]: never one of the game's bodies, and the place for
//!   `DebugRenderVisibility::Hidden`, which keeps bevy_rapier's debug render from drawing one
//!   joint per loaded contact (this headless app compiles no render; a game inserts it).
//!
//! Bevy is y-up; demcal's specs are z-up. Gravity is set along -y here and the heap is read
//! with its height along y. Nothing else in the material depends on the axis.
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_rapier3d::prelude::*;
use demcal::measure::{fit_pile, PileFit};
use demcal::scene::{Grains, Material};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[path = "user_scene.rs"]
#[allow(dead_code)]
mod user_scene;
pub use user_scene::{Heap, PourEnd};

/// The sand of the app: the material, its grains and the pour in progress.
#[derive(Resource)]
pub struct Sand {
    material: Material,
    grains: Grains,
    heap: Heap,
    surface: String,
    rng: ChaCha8Rng,
    /// Grain entities with their radius, in pour order.
    poured: Vec<(Entity, f32)>,
    /// The material's step, s.
    dt: f32,
    /// rapier steps taken.
    steps: usize,
    /// Grains stepped, summed over the steps (the cost's unit).
    grain_steps: u64,
    /// When the pour ends, and the settling after it.
    end: PourEnd,
    /// The entity the rolling joints belong to, once spawned.
    joints: Option<Entity>,
    /// Height of the pour region, m (it may ride the heap's apex).
    pour_z: f32,
}

impl Sand {
    /// The material's step, s: every update is one rapier step of it.
    pub fn dt(&self) -> f32 {
        self.dt
    }

    /// The grains: their registry, contact values and rolling resistance.
    pub fn grains(&self) -> &Grains {
        &self.grains
    }

    /// Grains stepped, summed over the steps.
    pub fn grain_steps(&self) -> u64 {
        self.grain_steps
    }

    /// Grains poured so far.
    pub fn poured(&self) -> usize {
        self.poured.len()
    }

    /// rapier steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The entity the rolling joints belong to ([`RollingJoints`]), once the app started.
    pub fn joints_entity(&self) -> Option<Entity> {
        self.joints
    }

    /// Whether the pour and the settling are over.
    pub fn done(&self) -> bool {
        self.end
            .settled(&self.heap, self.steps as f64 * self.dt as f64)
    }
}

/// A grain entity (its collider is a ball of the material).
#[derive(Component)]
pub struct Grain;

/// The entity the rolling joints belong to, as bevy_rapier reads their `user_data`. A game with
/// bevy_rapier's debug render inserts `DebugRenderVisibility::Hidden` on it.
#[derive(Component)]
pub struct RollingJoints;

/// A collider made of the material's surface of this name.
#[derive(Component)]
pub struct Surface(pub String);

/// rapier's contact hook, handed to the grains (bevy_rapier builds it as a system parameter).
#[derive(SystemParam)]
pub struct SandHooks<'w> {
    sand: Res<'w, Sand>,
}

impl BevyPhysicsHooks for SandHooks<'_> {
    fn modify_solver_contacts(&self, context: ContactModificationContextView) {
        rapier3d::prelude::PhysicsHooks::modify_solver_contacts(&self.sand.grains, context.raw);
    }
}

/// The app: a headless Bevy app (no window or renderer), bevy_rapier at the material's engine,
/// the pour and the rolling resistance. `app.update()` is one rapier step.
pub fn sand_app(material: &Material, heap: Heap, seed: u64) -> App {
    // With demcal's derived engine, settings designed for this heap's fall and depth (as in
    // examples/user_scene.rs); with any other `[engine]`, exactly the calibrated one.
    let design = heap.design(material.radius_range().1);
    let material = material.clone().designed_for(design);
    let dt = material.settings().dt as f32;
    let radius_mean = material.radius_at(0.5);
    let surface = material.surfaces().next().unwrap_or_default().to_string();
    let sand = Sand {
        grains: Grains::new(&material),
        surface,
        material,
        heap,
        rng: ChaCha8Rng::seed_from_u64(seed),
        poured: Vec::new(),
        dt,
        steps: 0,
        grain_steps: 0,
        end: PourEnd::default(),
        joints: None,
        pour_z: heap.start_z(2.0 * radius_mean),
    };
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        RapierPhysicsPlugin::<SandHooks>::default(),
    ))
    .insert_resource(TimestepMode::Fixed { dt, substeps: 1 })
    .insert_resource(sand)
    .add_systems(Startup, (engine, base, rolling_joints))
    .add_systems(Update, pour)
    .add_systems(
        PostUpdate,
        (register, roll)
            .chain()
            .after(PhysicsSet::SyncBackend)
            .before(PhysicsSet::StepSimulation),
    );
    app.finish();
    app.cleanup();
    app
}

/// The material's engine on bevy_rapier's context, gravity along Bevy's -y.
fn engine(
    sand: Res<Sand>,
    mut context: Query<(&mut RapierContextSimulation, &mut RapierConfiguration)>,
) {
    for (mut sim, mut config) in &mut context {
        sim.integration_parameters = sand.material.integration_parameters();
        config.gravity = Vec3::new(0.0, -sand.material.settings().gravity, 0.0);
    }
}

/// The entity the rolling joints belong to: every joint created carries its bits.
fn rolling_joints(mut commands: Commands, mut sand: ResMut<Sand>) {
    let entity = commands
        .spawn((Name::new("demcal rolling joints"), RollingJoints))
        .id();
    sand.grains.set_joint_tag(entity.to_bits() as u128);
    sand.joints = Some(entity);
}

/// The disc and its rim: one fixed body, its colliders made of the material's surface, with
/// the game's own friction and the contact hook.
fn base(mut commands: Commands, sand: Res<Sand>) {
    let heap = sand.heap;
    let wall = 0.005;
    let surface = |collider: Collider, at: Transform| {
        (
            collider,
            at,
            Friction::coefficient(0.7),
            ActiveHooks::MODIFY_SOLVER_CONTACTS,
            Surface(sand.surface.clone()),
        )
    };
    commands
        .spawn((RigidBody::Fixed, Transform::IDENTITY))
        .with_children(|base| {
            base.spawn(surface(
                Collider::cylinder(wall / 2.0, heap.base_radius + wall),
                Transform::from_xyz(0.0, -wall / 2.0, 0.0),
            ));
            let staves = 64;
            let chord = std::f32::consts::TAU * heap.base_radius / staves as f32;
            for k in 0..staves {
                let phi = k as f32 * std::f32::consts::TAU / staves as f32;
                let (s, c) = phi.sin_cos();
                let at = Transform::from_xyz(
                    c * (heap.base_radius + wall / 2.0),
                    heap.rim_height / 2.0,
                    s * (heap.base_radius + wall / 2.0),
                )
                .with_rotation(Quat::from_rotation_y(-phi));
                base.spawn(surface(
                    Collider::cuboid(wall / 2.0, heap.rim_height / 2.0, 0.6 * chord),
                    at,
                ));
            }
        });
}

/// The pour: grains appear at random spots of the pour region, never on top of one another.
fn pour(
    mut commands: Commands,
    mut sand: ResMut<Sand>,
    at: Query<(&Transform, &Velocity), With<Grain>>,
) {
    let sand = &mut *sand;
    let heap = sand.heap;
    let dt = sand.dt;
    let d_mean = 2.0 * sand.material.radius_at(0.5);
    let poured = &sand.poured;
    sand.end
        .update(&heap, sand.steps as f64 * dt as f64, poured.len(), || {
            let lost = |p: Vec3| heap.off_the_base(p.x.hypot(p.z), p.y, d_mean);
            poured
                .iter()
                .filter(|(e, _)| at.get(*e).is_ok_and(|(t, _)| lost(t.translation)))
                .count()
        });
    if sand.end.over() {
        return;
    }
    let due = ((sand.steps + 1) as f32 * dt * heap.rate).min(heap.count as f32) as usize;
    let r_max = sand.material.radius_range().1;
    if due > sand.poured.len() {
        let grains = sand.poured.iter().filter_map(|(e, r)| {
            let (t, v) = at.get(*e).ok()?;
            Some((t.translation.y, *r, v.linear.length()))
        });
        sand.pour_z = heap.pour_z(sand.pour_z, grains, d_mean);
    }
    let pour_z = sand.pour_z;
    let mut recent: Vec<Vec3> = sand
        .poured
        .iter()
        .rev()
        .take(64)
        .filter_map(|(e, _)| at.get(*e).ok().map(|(t, _)| t.translation))
        .filter(|p| p.y > pour_z - 4.0 * r_max)
        .collect();
    let grain = sand.material.grain_contact();
    while sand.poured.len() < due {
        let rng = &mut sand.rng;
        let placed = (0..20).find_map(|_| {
            let (a, q) = (rng.gen::<f32>() * std::f32::consts::TAU, rng.gen::<f32>());
            let rr = (heap.pour_radius - r_max) * q.sqrt();
            let p = Vec3::new(rr * a.cos(), pour_z, rr * a.sin());
            recent
                .iter()
                .all(|o| (*o - p).length() > 2.05 * r_max)
                .then_some(p)
        });
        let Some(p) = placed else { break };
        let r = sand.material.radius_at(sand.rng.gen());
        let entity = commands
            .spawn((
                Grain,
                RigidBody::Dynamic,
                Transform::from_translation(p),
                Velocity::linear(Vec3::new(0.0, -heap.speed, 0.0)),
                Collider::ball(r),
                ColliderMassProperties::Density(sand.material.spec().particle.density as f32),
                Friction {
                    coefficient: grain.friction,
                    combine_rule: CoefficientCombineRule::Average,
                },
                Restitution {
                    coefficient: grain.restitution,
                    combine_rule: CoefficientCombineRule::Average,
                },
            ))
            .id();
        sand.poured.push((entity, r));
        recent.push(p);
    }
}

/// What [`register`] reads of a collider bevy_rapier has just made: its rapier handles, and
/// whether it is a grain or a surface.
type NewCollider<'a> = (
    &'a RapierColliderHandle,
    Option<&'a RapierRigidBodyHandle>,
    Option<&'a Surface>,
    Has<Grain>,
);

/// Registers the grains and surfaces bevy_rapier has just made rapier colliders for.
fn register(
    mut sand: ResMut<Sand>,
    mut context: WriteRapierContext,
    new: Query<NewCollider, Added<RapierColliderHandle>>,
) {
    let Ok(mut context) = context.single_mut() else {
        return;
    };
    let sand = &mut *sand;
    for (collider, body, surface, grain) in &new {
        let colliders = &context.colliders.colliders;
        let registered = if grain {
            sand.grains.add_grain(colliders, collider.0)
        } else if let Some(Surface(name)) = surface {
            sand.grains.add_surface(colliders, collider.0, name)
        } else {
            Ok(())
        };
        if let Err(e) = registered {
            panic!("demcal could not register a collider: {e}");
        }
        if let (true, Some(body)) = (grain, body) {
            if let Some(b) = context.rigidbody_set.bodies.get_mut(body.0) {
                sand.material.configure_grain_body(b);
            }
        }
    }
}

/// The rolling resistance, from the last step's contacts, before this one.
fn roll(mut sand: ResMut<Sand>, mut context: WriteRapierContext) {
    let Ok(mut context) = context.single_mut() else {
        return;
    };
    sand.grains.before_step(
        &context.simulation.integration_parameters,
        &context.rigidbody_set.bodies,
        &context.colliders.colliders,
        &context.simulation.narrow_phase,
        &mut context.joints.impulse_joints,
    );
    sand.steps += 1;
    sand.grain_steps += sand.poured.len() as u64;
}

/// The heap: every grain still above the disc, as (x, z, top) with demcal's z-up pile fit.
pub fn heap_of(app: &mut App) -> demcal::Result<(PileFit, usize)> {
    let mut at = app.world_mut().query::<&Transform>();
    let world = app.world();
    let sand = world.resource::<Sand>();
    let tops: Vec<(f64, f64, f64)> = sand
        .poured
        .iter()
        .filter_map(|(e, r)| at.get(world, *e).ok().map(|t| (t.translation, *r)))
        .filter(|(p, r)| p.y > -r && (p.x * p.x + p.z * p.z).sqrt() < sand.heap.base_radius + r)
        .map(|(p, r)| (p.x as f64, p.z as f64, (p.y + r) as f64))
        .collect();
    let d = 2.0 * sand.material.radius_at(0.5) as f64;
    Ok((fit_pile(&tops, d)?, tops.len()))
}

#[allow(dead_code)] // the tests include this file for `sand_app` alone
fn main() -> demcal::Result<()> {
    let (material, heap, seed) = user_scene::args()?;
    let cpu0 = demcal::cpu::process_cpu_s();
    let mut app = sand_app(&material, heap, seed);
    while !app.world().resource::<Sand>().done() {
        app.update();
    }
    let cpu_s = demcal::cpu::process_cpu_s().zip(cpu0).map(|(b, a)| b - a);
    let (fit, on_disc) = heap_of(&mut app)?;
    let sand = app.world().resource::<Sand>();
    println!(
        "in Bevy, {}",
        user_scene::describe(&material, &heap, &fit, on_disc)
    );
    if let Some(cpu_s) = cpu_s {
        // The cost a game pays: CPU per grain and step, and how many grains one core keeps in
        // real time at this step.
        let us = 1e6 * cpu_s / sand.grain_steps().max(1) as f64;
        println!(
            "cost: {cpu_s:.0} s CPU for {} steps of {:.3} ms, {us:.1} us a grain and step: \
             about {:.0} grains in real time a core",
            sand.steps(),
            1e3 * sand.dt(),
            1e6 * sand.dt() as f64 / us
        );
    }
    Ok(())
}
