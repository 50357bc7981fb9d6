//! A calibrated material in your own rapier scene: everything a game or robotics scene needs, in
//! one place and in rapier's `f32`.
//!
//! - [`Material`]: the material, loaded from a `calibrated.toml`, with the engine settings it was
//!   calibrated at ([`Material::integration_parameters`], [`Material::gravity`]), and builders
//!   for grain bodies and colliders that take the radius range, density, friction and restitution
//!   from the spec.
//! - [`Grains`]: the scene's grains and calibrated surfaces. It gives each grain-grain and
//!   grain-surface pair exactly its calibrated friction and restitution, as a rapier
//!   [`PhysicsHooks`] (pass it to `PhysicsPipeline::step`), and carries the rolling resistance
//!   (call [`Grains::before_step`] before every step). Every other pair keeps what you set: a
//!   box on a calibrated floor slides with the box's and the floor's own friction.
//!
//! How the exact pairs are made, and why this way:
//! - a grain collider holds the grain's values with rapier's `Average` rule, so two grains get
//!   exactly those (no hook needed, and rapier keeps recycling their contacts);
//! - a surface collider keeps your friction and restitution and asks for the contact hook
//!   ([`Material::surface_collider`] sets `ActiveHooks::MODIFY_SOLVER_CONTACTS`); the hook
//!   overwrites a manifold's values only when the other collider is a registered grain.
//!
//! (demcal's own worlds, which hold nothing but grains and fixtures, encode the surface value
//! with rapier's `Multiply` rule instead: [`crate::sim::mapping`]. In a user's scene that rule
//! would multiply the friction of every body touching the surface.)
//!
//! Rolling resistance is not part of rapier. The calibrated values assume demcal's, a joint
//! motor per loaded contact that rapier solves with the contacts ([`RollingResistance`]). A scene
//! without it behaves as if `rolling_friction` were 0: grains roll freely, heaps are flatter.
//! Its joints carry [`ROLLING_JOINT_TAG`] in `user_data`, or the tag given to
//! [`Grains::set_joint_tag`].
//!
//! ```
//! use demcal::scene::{Grains, Material};
//! use rapier3d::prelude::*;
//! let material = Material::from_toml_str(r#"
//!     name = "beads"
//!     [particle]
//!     radius = 0.0025
//!     density = 2500.0
//!     youngs_modulus = 5e6
//!     poisson_ratio = 0.22
//!     restitution = 0.9
//!     friction = 0.4
//!     rolling_friction = 0.05
//!     [surfaces.steel]
//!     friction = 0.3
//!     rolling_friction = 0.3
//!     restitution = 0.8
//! "#)?;
//! let params = material.integration_parameters();
//! let (mut bodies, mut colliders) = (RigidBodySet::new(), ColliderSet::new());
//! let mut grains = Grains::new(&material);
//!
//! // A floor of the calibrated steel: its own friction stays 0.7 for everything else.
//! let base = bodies.insert(RigidBodyBuilder::fixed());
//! let floor = material.surface_collider(ColliderBuilder::cuboid(1.0, 1.0, 0.01).friction(0.7));
//! let floor = colliders.insert_with_parent(floor, base, &mut bodies);
//! grains.add_surface(&colliders, floor, "steel")?;
//!
//! let r = material.radius_at(0.5);
//! let body = bodies.insert(material.grain_body(Vector::new(0.0, 0.0, 0.02), Vector::ZERO));
//! let grain = colliders.insert_with_parent(material.grain_collider(r), body, &mut bodies);
//! grains.add_grain(&colliders, grain)?;
//!
//! let pair = grains.pair_contact(grain, floor).expect("a calibrated pair");
//! assert_eq!((pair.friction, pair.restitution), (0.3, 0.8));
//! // Each step: grains.before_step(&params, &bodies, &colliders, &narrow_phase, &mut joints);
//! // then pipeline.step(gravity, &params, ..., &grains, &()).
//! # Ok::<(), demcal::Error>(())
//! ```
use std::path::Path;

use rapier3d::prelude::{
    ActiveHooks, Collider, ColliderBuilder, ColliderHandle, ColliderSet,
    ContactModificationContext, ImpulseJointSet, IntegrationParameters, NarrowPhase, PhysicsHooks,
    RigidBody, RigidBodySet, Vector,
};
use rustc_hash::FxHashMap;

pub use crate::sim::engine::Design;
pub use crate::sim::mapping::ContactMapping;
pub use crate::sim::rolling::{RollingResistance, ROLLING_JOINT_TAG};

use crate::error::{Error, Result};
use crate::material::MaterialSpec;
use crate::sim::mapping;
use crate::sim::{Grain, SimSettings};

/// A calibrated material, ready for a scene: its spec and the engine settings it holds at.
#[derive(Clone, Debug)]
pub struct Material {
    spec: MaterialSpec,
    settings: SimSettings,
}

impl Material {
    /// Loads a material from a spec file, most often a `calibrated.toml` that `demcal calibrate`
    /// wrote (or one of `fixtures/calibrated/`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Ok(Self::from_spec(MaterialSpec::from_path(
            path.as_ref(),
            &[],
        )?))
    }

    /// Parses a material from TOML text (the spec format).
    pub fn from_toml_str(text: &str) -> Result<Self> {
        Ok(Self::from_spec(MaterialSpec::from_toml_str(
            text,
            "<material>",
            &[],
        )?))
    }

    /// A material from a parsed spec.
    pub fn from_spec(spec: MaterialSpec) -> Self {
        let settings = spec.scene_settings();
        Self { spec, settings }
    }

    /// The material at settings designed for your scene's fastest grain and depth, when its
    /// engine is demcal's `derived` one (which designs each scene's contacts); any other
    /// `[engine]` profile is one engine for every scene, and `design` changes nothing.
    pub fn designed_for(mut self, design: Design) -> Self {
        self.settings = self.spec.sim_settings(design);
        self
    }

    /// The spec: its targets, the calibrated values, the `[engine]`.
    pub fn spec(&self) -> &MaterialSpec {
        &self.spec
    }

    /// The material's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The rapier settings of the material's engine ([`MaterialSpec::scene_settings`]): with an
    /// `[engine]` other than `derived`, exactly those of every calibration test.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// rapier's integration parameters for the scene, the settings applied to rapier's defaults.
    /// Its step is the one the material was calibrated at: step your scene at it (in Bevy, a
    /// fixed timestep of that length, one rapier step each).
    pub fn integration_parameters(&self) -> IntegrationParameters {
        self.settings.integration_parameters()
    }

    /// Gravity, m/s^2, along -z (the spec's up axis).
    pub fn gravity(&self) -> Vector {
        Vector::new(0.0, 0.0, -self.settings.gravity)
    }

    /// Smallest and largest grain radius, m.
    pub fn radius_range(&self) -> (f32, f32) {
        let (lo, hi) = self.spec.particle.radius_range();
        (lo as f32, hi as f32)
    }

    /// The grain radius at quantile `u` in [0, 1] of the spec's size distribution (uniform in
    /// radius): draw `u` from your own random generator.
    pub fn radius_at(&self, u: f32) -> f32 {
        let (lo, hi) = self.radius_range();
        lo + u.clamp(0.0, 1.0) * (hi - lo)
    }

    /// A grain's dynamic body at `position` moving at `velocity`, with the sleep threshold and
    /// spin rules of the material's engine.
    pub fn grain_body(&self, position: Vector, velocity: Vector) -> RigidBody {
        self.settings.grain_body(position, velocity)
    }

    /// Gives a grain's body made elsewhere (by bevy_rapier, say) the rules of
    /// [`Material::grain_body`].
    pub fn configure_grain_body(&self, body: &mut RigidBody) {
        self.settings.configure_grain_body(body);
    }

    /// A grain's ball collider of `radius` m, with the spec's density and the grain-grain
    /// friction and restitution (rule `Average`, so two grains get exactly those values).
    pub fn grain_collider(&self, radius: f32) -> ColliderBuilder {
        Grain::from_spec(&self.spec.particle).collider(radius)
    }

    /// A surface's collider: `builder` with your own friction and restitution kept, plus the
    /// contact hook [`Grains`] uses to give its grain pairs the calibrated values.
    pub fn surface_collider(&self, builder: ColliderBuilder) -> ColliderBuilder {
        let hooks = builder.active_hooks | ActiveHooks::MODIFY_SOLVER_CONTACTS;
        builder.active_hooks(hooks)
    }

    /// The grain-grain pair: friction, restitution and rolling friction.
    pub fn grain_contact(&self) -> ContactMapping {
        mapping::grain_pair(&self.spec.particle)
    }

    /// The pair of a grain and the spec's `surface` (an error names the known surfaces).
    pub fn surface_contact(&self, surface: &str) -> Result<ContactMapping> {
        Ok(mapping::surface_pair(
            &self.spec.particle,
            self.spec.surface(surface)?,
        ))
    }

    /// The names of the spec's surfaces.
    pub fn surfaces(&self) -> impl Iterator<Item = &str> {
        self.spec.surfaces.keys().map(String::as_str)
    }
}

/// What a registered collider is.
#[derive(Clone, Copy, Debug)]
enum Member {
    Grain,
    /// Index into [`Grains::surfaces`].
    Surface(usize),
}

/// A scene's grains and calibrated surfaces: their exact contacts and their rolling resistance.
///
/// Register each grain collider ([`Grains::add_grain`]) and each collider made of one of the
/// spec's surfaces ([`Grains::add_surface`]); call [`Grains::before_step`] before every rapier
/// step and pass the `Grains` as the step's `hooks`. If your scene has hooks of its own, call
/// this one's `modify_solver_contacts` from yours.
#[derive(Clone, Debug)]
pub struct Grains {
    grain: ContactMapping,
    /// The spec's surfaces by name, with their grain pair.
    surfaces: Vec<(String, ContactMapping)>,
    members: FxHashMap<ColliderHandle, Member>,
    rolling: RollingResistance,
}

impl Grains {
    /// No grains or surfaces yet, for `material`.
    pub fn new(material: &Material) -> Self {
        let p = &material.spec.particle;
        let surfaces = material
            .spec
            .surfaces
            .iter()
            .map(|(name, s)| (name.clone(), mapping::surface_pair(p, s)))
            .collect();
        Self {
            grain: mapping::grain_pair(p),
            surfaces,
            members: FxHashMap::default(),
            rolling: RollingResistance::new(p.rolling_model),
        }
    }

    /// Registers a grain: a ball collider (built by [`Material::grain_collider`]) on a dynamic
    /// body. Its radius is read from the ball.
    pub fn add_grain(&mut self, colliders: &ColliderSet, collider: ColliderHandle) -> Result<()> {
        let c = attached(colliders, collider, "grain")?;
        let radius = c.shape().as_ball().map(|b| b.radius).ok_or_else(|| {
            Error::Setup(format!(
                "grain collider {collider:?} is a {:?}, not a ball: demcal's grains are balls",
                c.shape().shape_type()
            ))
        })?;
        self.members.insert(collider, Member::Grain);
        self.rolling
            .add_grain(collider, radius, self.grain.rolling_friction);
        Ok(())
    }

    /// Registers a collider made of the spec's `surface` (built by
    /// [`Material::surface_collider`], so that its contacts reach the hook), attached to a body
    /// (a fixed one for a floor or a wall: a rolling joint joins two bodies). An unknown
    /// surface is an error naming the known ones.
    pub fn add_surface(
        &mut self,
        colliders: &ColliderSet,
        collider: ColliderHandle,
        surface: &str,
    ) -> Result<()> {
        let Some(index) = self.surfaces.iter().position(|(n, _)| n == surface) else {
            let known: Vec<&str> = self.surfaces.iter().map(|(n, _)| n.as_str()).collect();
            return Err(Error::Setup(format!(
                "unknown surface '{surface}': the material has [{}]",
                known.join(", ")
            )));
        };
        let c = attached(colliders, collider, "surface")?;
        if !c
            .active_hooks()
            .contains(ActiveHooks::MODIFY_SOLVER_CONTACTS)
        {
            return Err(Error::Setup(format!(
                "surface collider {collider:?} does not ask for the contact hook: build it with \
                 Material::surface_collider, or its grains get rapier's combination of the two \
                 colliders' friction instead of the calibrated one"
            )));
        }
        self.members.insert(collider, Member::Surface(index));
        self.rolling
            .add_surface(collider, self.surfaces[index].1.rolling_friction);
        Ok(())
    }

    /// Forgets a collider you removed from the scene (its rolling joints go at the next step).
    pub fn remove_collider(&mut self, collider: ColliderHandle) {
        self.members.remove(&collider);
        self.rolling.remove_collider(collider);
    }

    /// The calibrated values of the pair of two colliders, if they are two grains or a grain and
    /// a calibrated surface (`None` for every other pair: rapier combines those as you set them).
    pub fn pair_contact(&self, a: ColliderHandle, b: ColliderHandle) -> Option<ContactMapping> {
        match (self.members.get(&a)?, self.members.get(&b)?) {
            (Member::Grain, Member::Grain) => Some(self.grain),
            (Member::Grain, Member::Surface(i)) | (Member::Surface(i), Member::Grain) => {
                Some(self.surfaces[*i].1)
            }
            (Member::Surface(_), Member::Surface(_)) => None,
        }
    }

    /// Updates the rolling resistance from the last step's contacts. Call it before every rapier
    /// step, with the step's own parameters (its clamp is a torque over that `dt`).
    pub fn before_step(
        &mut self,
        params: &IntegrationParameters,
        bodies: &RigidBodySet,
        colliders: &ColliderSet,
        narrow_phase: &NarrowPhase,
        impulse_joints: &mut ImpulseJointSet,
    ) {
        self.rolling
            .before_step(params, bodies, colliders, narrow_phase, impulse_joints);
    }

    /// The `user_data` the rolling joints created from now on carry (default
    /// [`ROLLING_JOINT_TAG`]); in a Bevy scene, the bits of an entity that carries
    /// `DebugRenderVisibility::Hidden`, so bevy_rapier's debug render leaves the joints out
    /// ([`RollingResistance::set_joint_tag`]). Call it before the first step.
    pub fn set_joint_tag(&mut self, tag: u128) {
        self.rolling.set_joint_tag(tag);
    }

    /// The rolling resistance (its joint count and changes).
    pub fn rolling(&self) -> &RollingResistance {
        &self.rolling
    }
}

/// The collider `handle` of `colliders`, if it exists and is attached to a body.
fn attached<'a>(
    colliders: &'a ColliderSet,
    handle: ColliderHandle,
    what: &str,
) -> Result<&'a Collider> {
    let c = colliders
        .get(handle)
        .ok_or_else(|| Error::Setup(format!("{what} collider {handle:?} is not in the set")))?;
    if c.parent().is_none() {
        return Err(Error::Setup(format!(
            "{what} collider {handle:?} has no body: attach it to one (RigidBodyBuilder::fixed() \
             for a floor), since rolling resistance is a joint between two bodies"
        )));
    }
    Ok(c)
}

impl PhysicsHooks for Grains {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let Some(pair) = self.pair_contact(context.collider1, context.collider2) else {
            return;
        };
        if let Some(manifold) = context.rigid_mut() {
            *manifold.friction = pair.friction;
            *manifold.restitution = pair.restitution;
        }
    }
}
