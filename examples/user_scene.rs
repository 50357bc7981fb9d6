//! A plain rapier scene, built the way a game or robotics user builds one (their own
//! `PhysicsPipeline` and sets, no demcal `World`), that pours a heap of calibrated glass beads
//! onto a rimmed disc with demcal's rolling resistance, then prints the heap's angle.
//!
//! ```sh
//! cargo run --release --example user_scene [MATERIAL.toml] [GRAINS] [SEED] [key=value ...]
//! ```
//!
//! What demcal contributes is three calls: `apply_to_collider` / `surface_collider` (exact
//! grain-grain and grain-surface friction and restitution), `SimSettings::apply` (rapier
//! settings: the spec's `[engine]`, from `MaterialSpec::scene_settings`, or settings for
//! millimetre grains designed for the heap) and `RollingResistance::before_step` once per step.
use demcal::calibrate::apply::{apply_to_collider, rolling_resistance, surface_collider};
use demcal::procedures::repose::{fit_pile, PileFit};
use demcal::sim::SimSettings;
use demcal::MaterialSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

/// The heap to pour: a disc with a rim, grains dropped from a cylindrical region above it.
#[derive(Clone, Copy, Debug)]
pub struct Heap {
    /// Disc radius, m.
    pub base_radius: f32,
    /// Rim height, m.
    pub rim_height: f32,
    /// Radius of the pour region, m.
    pub pour_radius: f32,
    /// Height of the pour region above the disc, m.
    pub pour_height: f32,
    /// Grains per second.
    pub rate: f32,
    /// Grains poured.
    pub count: usize,
    /// Downward speed at insertion, m/s.
    pub speed: f32,
    /// Simulated time after the last grain, s.
    pub settle: f32,
}

/// Pours `heap` with grains of `spec` (monodisperse, its mean radius); returns the pile fit
/// and the number of grains left on the disc.
pub fn pour_heap(spec: &MaterialSpec, heap: &Heap, seed: u64) -> demcal::Result<(PileFit, usize)> {
    let r = spec.particle.mean_radius() as f32;
    let surface = spec.surfaces.keys().next().cloned().unwrap_or_default();

    // rapier settings from demcal: the engine the material was calibrated at (a game's step,
    // say), or without one, settings for millimetre grains designed for this heap.
    let settings = if spec.engine.is_some() {
        spec.scene_settings()
    } else {
        let v_max = (2.0 * 9.81 * heap.pour_height as f64).sqrt() + heap.speed as f64;
        let layers = (heap.base_radius / (2.0 * r)) as f64;
        SimSettings::for_scene(r as f64, r as f64, v_max, layers)
    };
    let mut params = IntegrationParameters::default();
    settings.apply(&mut params);
    let gravity = Vector::new(0.0, 0.0, -settings.gravity);

    let mut pipeline = PhysicsPipeline::new();
    let mut islands = IslandManager::new();
    let mut broad_phase = BroadPhaseBvh::new();
    let mut narrow_phase = NarrowPhase::new();
    let mut bodies = RigidBodySet::new();
    let mut colliders = ColliderSet::new();
    let mut impulse_joints = ImpulseJointSet::new();
    let mut multibody_joints = MultibodyJointSet::new();
    let mut soft_bodies = SoftBodySet::new();
    let mut ccd = CCDSolver::new();
    let mut rolling = rolling_resistance(spec);

    // The disc and its rim: one fixed body, colliders made of the named surface.
    let base = bodies.insert(RigidBodyBuilder::fixed().build());
    let wall = 0.005;
    let mut parts = vec![
        ColliderBuilder::cylinder(wall / 2.0, heap.base_radius + wall)
            .rotation(Vector::X * std::f32::consts::FRAC_PI_2)
            .translation(Vector::new(0.0, 0.0, -wall / 2.0)),
    ];
    let staves = 64;
    let chord = std::f32::consts::TAU * heap.base_radius / staves as f32;
    for k in 0..staves {
        let phi = k as f32 * std::f32::consts::TAU / staves as f32;
        let (s, c) = phi.sin_cos();
        parts.push(
            ColliderBuilder::cuboid(wall / 2.0, 0.6 * chord, heap.rim_height / 2.0)
                .rotation(Vector::Z * phi)
                .translation(Vector::new(
                    c * (heap.base_radius + wall / 2.0),
                    s * (heap.base_radius + wall / 2.0),
                    heap.rim_height / 2.0,
                )),
        );
    }
    for part in parts {
        let collider = surface_collider(part, spec, &surface)?.build();
        let h = colliders.insert_with_parent(collider, base, &mut bodies);
        rolling.add_surface(h, spec.surface(&surface)?.rolling_friction as f32);
    }

    // Pour: grains appear at random spots of the pour region, never on top of one another.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut grains: Vec<RigidBodyHandle> = Vec::new();
    let steps_pour = (heap.count as f32 / heap.rate / params.dt).ceil() as usize;
    let steps_settle = (heap.settle / params.dt).ceil() as usize;
    for step in 0..steps_pour + steps_settle {
        let due = ((step + 1) as f32 * params.dt * heap.rate).min(heap.count as f32) as usize;
        // Grains still near the region (the last ones poured) block a spot.
        let mut recent: Vec<Vector> = grains
            .iter()
            .rev()
            .take(64)
            .filter_map(|h| bodies.get(*h).map(|b| b.translation()))
            .filter(|p| p.z > heap.pour_height - 4.0 * r)
            .collect();
        while grains.len() < due {
            let placed = (0..20).find_map(|_| {
                let (a, q) = (rng.gen::<f32>() * std::f32::consts::TAU, rng.gen::<f32>());
                let rr = (heap.pour_radius - r) * q.sqrt();
                let p = Vector::new(rr * a.cos(), rr * a.sin(), heap.pour_height);
                recent
                    .iter()
                    .all(|o| (*o - p).length() > 2.05 * r)
                    .then_some(p)
            });
            let Some(p) = placed else { break };
            let h = bodies.insert(settings.grain_body(p, Vector::new(0.0, 0.0, -heap.speed)));
            let collider = apply_to_collider(ColliderBuilder::ball(r), spec).build();
            let c = colliders.insert_with_parent(collider, h, &mut bodies);
            rolling.add_grain(c, r, spec.particle.rolling_friction as f32);
            grains.push(h);
            recent.push(p);
        }

        rolling.before_step(
            &params,
            &bodies,
            &colliders,
            &narrow_phase,
            &mut impulse_joints,
        );
        pipeline.step(
            gravity,
            &params,
            &mut islands,
            &mut broad_phase,
            &mut narrow_phase,
            &mut bodies,
            &mut colliders,
            &mut impulse_joints,
            &mut multibody_joints,
            &mut soft_bodies,
            &mut ccd,
            &(),
            &(),
        );
    }

    // The heap: every grain still above the disc.
    let tops: Vec<(f64, f64, f64)> = grains
        .iter()
        .filter_map(|h| bodies.get(*h))
        .map(|b| b.translation())
        .filter(|p| p.z > -r && p.truncate().length() < heap.base_radius + r)
        .map(|p| (p.x as f64, p.y as f64, (p.z + r) as f64))
        .collect();
    let fit = fit_pile(&tops, 2.0 * r as f64)?;
    Ok((fit, tops.len()))
}

/// The heap `main` pours: a 20-diameter disc of calibrated 5 mm glass beads.
pub const HEAP: Heap = Heap {
    base_radius: 0.1,
    rim_height: 0.005,
    pour_radius: 0.015,
    pour_height: 0.12,
    rate: 1000.0,
    count: 5000,
    speed: 0.3,
    settle: 1.5,
};

#[allow(dead_code)] // the tests include this file for `pour_heap` alone
fn main() -> demcal::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("fixtures/materials/glass_beads.toml", String::as_str);
    let spec = MaterialSpec::from_path(path.as_ref(), args.get(4..).unwrap_or_default())?;
    let mut heap = HEAP;
    if let Some(n) = args.get(2) {
        heap.count = n
            .parse()
            .map_err(|_| demcal::Error::Setup(format!("GRAINS must be a count, got '{n}'")))?;
    }
    let seed = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let (fit, on_disc) = pour_heap(&spec, &heap, seed)?;
    println!(
        "{}: {} of {} grains on the disc, heap {:.1} mm high, angle of repose {:.1} deg (sector scatter {:.1})",
        spec.name,
        on_disc,
        heap.count,
        fit.height * 1e3,
        fit.angle_deg,
        fit.scatter_deg
    );
    Ok(())
}
