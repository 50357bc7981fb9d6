//! DEM parameters (what a spec holds) to the rapier settings demcal applies, in one place.
//!
//! A spec stays in DEM terms, the numbers a user has from LS-DYNA, EDEM, LIGGGHTS or a paper.
//! Everything that builds a collider, demcal's own world ([`crate::sim::World`]) and a user's
//! scene ([`crate::scene`]),
//! takes its values from here. Each mapping is the one measured to reproduce the DEM meaning:
//!
//! | DEM parameter | rapier / demcal | mapping | checked by |
//! |---|---|---|---|
//! | coefficient of restitution `e` | collider `restitution` | identity | `tests/restitution.rs`: the rebound ratio of one impact is `e` (0.1 / 0.5 / 0.9, 0.5-2 m/s, ball on plate and ball on ball, contacts designed for 1 and 30 layers) |
//! | sliding friction `mu` | collider `friction`, Coulomb cone per contact point | identity | `tests/rolling.rs`, `tests/procedures.rs`: a bed that cannot roll slides at `atan(mu)` |
//! | rolling friction `mu_r` | [`RollingResistance`](super::rolling::RollingResistance) lever arm `mu_r R_eff` (type A, or C with `epsd`); spin about the normal resisted by [`TWISTING`](super::rolling::TWISTING) of it (DEM codes have no twisting term; a little lets resting beds sleep) | identity | `tests/rolling.rs`: a ball rests below `tan(theta) = mu_r` and decelerates at `5/7 mu_r g` |
//! | Young's modulus `E`, Poisson ratio `nu` | not in the contacts | none | rapier's contacts are springs of a chosen frequency ([`super::SimSettings::contact_hz`]), designed for a small overlap under the scene's depth; `E` only sets the DEM time steps `demcal timestep` reports. A bed's compliance is the design's: a poured box designed as the volume test's overlaps 0.7 % of a radius and packs as LIGGGHTS' 5 MPa, 5 mm grains do, 1-2 % denser than stiffer grains pack (`demcal validate --scenes packing,packing_stiff`) |
//! | (no DEM counterpart) | contact damping ratio 10 | fixed | rapier's default; with the frequency it keeps a resting pile still, and restitution is applied as a bounce target on top |
//!
//! A pair's value is exact: the grain side holds the grain's value with the `Average` rule, a
//! surface holds `surface / grain` with `Multiply`, which outranks `Average`, so the pair gets
//! `grain x surface / grain = surface` ([`surface_encoding`]).
//!
//! What the identity does not cover: inside a dense, fast pour rapier's sequential impulses
//! dissipate differently from a DEM dashpot, and demcal's rolling resistance is not LIGGGHTS'
//! `cdt` (docs/limits.md, "Known limits", with the numbers of `validation/`). One difference is in
//! rapier's rule itself (`geometry::is_bouncy_simd`): restitution acts only in the first step
//! a pair carries an impulse; a contact that carried one in the step before is resting (unless
//! `e >= 1`), so a grain pressed on by others does not bounce, where a DEM dashpot gives every
//! compression the same `e`.
use crate::material::{MaterialSpec, ParticleSpec, RollingModel, SurfaceSpec};
use crate::sim::settings;
use crate::timestep;
use rapier3d::prelude::{CoefficientCombineRule, Real};

/// The contact properties rapier (and demcal's rolling resistance) use for one kind of pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactMapping {
    /// rapier friction coefficient (Coulomb model).
    pub friction: Real,
    /// rapier restitution (a bounce target per contact).
    pub restitution: Real,
    /// Rolling resistance lever arm as a multiple of the pair's effective radius.
    pub rolling_friction: Real,
    /// How the rolling resistance torque is mobilised.
    pub rolling_model: RollingModel,
}

/// The grain-grain pair of a spec's particles.
pub fn grain_pair(p: &ParticleSpec) -> ContactMapping {
    ContactMapping {
        friction: p.friction as Real,
        restitution: p.restitution as Real,
        rolling_friction: p.rolling_friction as Real,
        rolling_model: p.rolling_model,
    }
}

/// The grain-surface pair of a spec's particles on surface `s` (its restitution defaults to
/// the particles').
pub fn surface_pair(p: &ParticleSpec, s: &SurfaceSpec) -> ContactMapping {
    ContactMapping {
        friction: s.friction as Real,
        restitution: s.restitution.unwrap_or(p.restitution) as Real,
        rolling_friction: s.rolling_friction as Real,
        rolling_model: p.rolling_model,
    }
}

/// The value and combine rule a surface collider holds so that its pair with a grain holding
/// `grain` (rule `Average`) gets exactly `pair`.
pub fn surface_encoding(pair: Real, grain: Real) -> (Real, CoefficientCombineRule) {
    if grain > 0.0 {
        (pair / grain, CoefficientCombineRule::Multiply)
    } else {
        // A frictionless (or perfectly plastic) grain cannot be divided by: `max(0, s) = s`.
        (pair, CoefficientCombineRule::Max)
    }
}

/// The mapped values of a spec, one line per pair and one for the contacts, for `demcal check`
/// and the header of `calibrated.toml`.
pub fn describe(spec: &MaterialSpec) -> Vec<String> {
    let p = &spec.particle;
    let grain = grain_pair(p);
    let lever = |c: &ContactMapping| {
        let model = c.rolling_model.name();
        format!(
            "rolling lever {} R_eff ({model} joint motor)",
            c.rolling_friction
        )
    };
    let mut lines = vec![format!(
        "grain-grain     friction {} (Coulomb), restitution {}, {}",
        grain.friction,
        grain.restitution,
        lever(&grain)
    )];
    for (name, s) in &spec.surfaces {
        let c = surface_pair(p, s);
        let (fr, _) = surface_encoding(c.friction, grain.friction);
        let (re, _) = surface_encoding(c.restitution, grain.restitution);
        // The collider values are the encoding of demcal's own worlds (`Multiply`); a user's
        // scene gives the pair these values through `demcal::scene` and sets none of them.
        lines.push(format!(
            "grain-{name:<9} friction {} (demcal's worlds: collider {fr}), restitution {} \
             (collider {re}), {}",
            c.friction,
            c.restitution,
            lever(&c)
        ));
    }
    // A scene's contacts: the engine's, or demcal's design for one (the same as the tests'
    // design for a bulk of DESIGN_LAYERS).
    let s = spec.scene_settings();
    let design = if spec.engine().profile == crate::material::engine::Profile::Derived {
        format!(
            "designed for a {:.1} % overlap under {} layers",
            100.0 * settings::OVERLAP_TARGET,
            settings::DESIGN_LAYERS
        )
    } else {
        "the engine's".to_string()
    };
    let inputs = timestep::TimestepInputs::from_material(
        spec,
        timestep::DEFAULT_V_MAX,
        timestep::DEFAULT_NORMK,
    );
    lines.push(format!(
        "contacts        {:.0} Hz, damping ratio {} ({design}); youngs_modulus enters only the \
         DEM time steps (Hertz contact {:.2e} s at {} m/s)",
        s.contact_hz,
        s.contact_damping,
        timestep::critical_timesteps(&inputs).hertz_s,
        timestep::DEFAULT_V_MAX
    ));
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_surface_encoding_combines_with_the_grain_to_the_pair_value() {
        for (pair, grain) in [(0.3, 0.4), (0.9, 0.2), (0.5, 0.0), (0.0, 0.7)] {
            let (v, rule) = surface_encoding(pair, grain);
            let combined = match rule {
                CoefficientCombineRule::Multiply => v * grain,
                CoefficientCombineRule::Max => v.max(grain),
                other => panic!("unexpected rule {other:?}"),
            };
            assert!((combined - pair).abs() < 1e-6, "{pair} {grain}: {combined}");
        }
    }
}
