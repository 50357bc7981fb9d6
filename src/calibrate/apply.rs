//! Using a calibrated material in your own rapier scene.
//!
//! rapier stores one friction and one restitution per collider and combines the two colliders'
//! values by a rule. demcal encodes exact pair values the way its own simulations do (the DEM
//! to rapier mapping and its evidence: [`crate::sim::mapping`]):
//! - a grain collider ([`apply_to_collider`]) holds the grain's value with the `Average` rule, so
//!   grain-grain pairs get exactly that value;
//! - a surface collider ([`surface_collider`]) holds `surface / grain` with the `Multiply` rule,
//!   which outranks `Average`, so a grain-surface pair gets `grain x surface / grain = surface`;
//!   for a frictionless grain it holds the surface value with `Max` (`max(0, s) = s`).
//!
//! Rolling resistance is **not** part of rapier: `rolling_friction` cannot be set on a collider.
//! The calibrated values assume demcal's rolling resistance, a joint motor per contact that
//! rapier solves with the contacts ([`RollingResistance`]). Take one from
//! [`rolling_resistance`], register your grain and surface colliders with it and call its
//! `before_step` before every rapier step (`examples/user_scene.rs` does exactly that). A scene
//! without it behaves as if `rolling_friction` were 0: grains roll freely, piles are flatter and
//! slide angles lower.
use rapier3d::prelude::{CoefficientCombineRule, ColliderBuilder, Real};

pub use crate::sim::rolling::RollingResistance;

use crate::error::Result;
use crate::material::MaterialSpec;
use crate::sim::mapping;

/// Sets a grain (ball) collider's density, friction and restitution from a calibrated spec.
///
/// ```
/// use demcal::calibrate::{apply_to_collider, surface_collider};
/// use demcal::MaterialSpec;
/// use rapier3d::prelude::ColliderBuilder;
/// let spec = MaterialSpec::from_toml_str(r#"
///     name = "beads"
///     [particle]
///     radius = 0.0025
///     density = 2500.0
///     youngs_modulus = 5e6
///     poisson_ratio = 0.22
///     restitution = 0.9
///     friction = 0.4
///     rolling_friction = 0.05
///     [surfaces.steel]
///     friction = 0.3
///     rolling_friction = 0.3
///     restitution = 0.8
/// "#, "<doc>", &[])?;
/// let r = spec.particle.mean_radius() as f32;
/// let grain = apply_to_collider(ColliderBuilder::ball(r), &spec).build();
/// let floor = surface_collider(ColliderBuilder::cuboid(1.0, 1.0, 0.01), &spec, "steel")?.build();
/// assert_eq!(grain.density(), 2500.0);
/// // Multiply outranks Average: the grain-steel pair gets 0.4 * (0.3 / 0.4) = 0.3.
/// assert!((grain.friction() * floor.friction() - 0.3).abs() < 1e-6);
/// assert!((grain.restitution() * floor.restitution() - 0.8).abs() < 1e-6);
/// # Ok::<(), demcal::Error>(())
/// ```
pub fn apply_to_collider(builder: ColliderBuilder, spec: &MaterialSpec) -> ColliderBuilder {
    let c = mapping::grain_pair(&spec.particle);
    builder
        .density(spec.particle.density as Real)
        .friction(c.friction)
        .friction_combine_rule(CoefficientCombineRule::Average)
        .restitution(c.restitution)
        .restitution_combine_rule(CoefficientCombineRule::Average)
}

/// Sets a scene surface collider's friction and restitution so that grain-surface contacts get
/// exactly the spec's values for `surface` (an error names the known surfaces if it is unknown).
pub fn surface_collider(
    builder: ColliderBuilder,
    spec: &MaterialSpec,
    surface: &str,
) -> Result<ColliderBuilder> {
    let grain = mapping::grain_pair(&spec.particle);
    let pair = mapping::surface_pair(&spec.particle, spec.surface(surface)?);
    let (fr, fr_rule) = mapping::surface_encoding(pair.friction, grain.friction);
    let (re, re_rule) = mapping::surface_encoding(pair.restitution, grain.restitution);
    Ok(builder
        .friction(fr)
        .friction_combine_rule(fr_rule)
        .restitution(re)
        .restitution_combine_rule(re_rule))
}

/// Rolling resistance of the spec's model, for a user's rapier scene: register each grain
/// collider with `add_grain(handle, radius, spec.particle.rolling_friction)` and each surface
/// with `add_surface(handle, spec.surface(name)?.rolling_friction)`.
pub fn rolling_resistance(spec: &MaterialSpec) -> RollingResistance {
    RollingResistance::new(spec.particle.rolling_model)
}
