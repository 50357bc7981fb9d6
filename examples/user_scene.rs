//! A plain rapier scene, built the way a game or robotics user builds one (their own
//! `PhysicsPipeline` and sets, no demcal `World`), that pours a heap of a calibrated material
//! onto a rimmed disc with demcal's rolling resistance, then prints the heap's angle next to the
//! material's target.
//!
//! ```sh
//! cargo run --release --example user_scene [CALIBRATED.toml] [GRAINS] [SEED]
//! ```
//!
//! What demcal contributes is [`demcal::scene`]: a [`Material`] (the engine settings, grain
//! bodies and colliders), and [`Grains`], which gives grain pairs their calibrated friction and
//! restitution as the step's contact hook and carries the rolling resistance (`before_step`
//! once a step).
use demcal::measure::{fit_pile, PileFit};
use demcal::scene::{Design, Grains, Material};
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

/// Pours `heap` with grains of `material` (sizes drawn from its distribution); returns the
/// pile fit and the number of grains left on the disc.
pub fn pour_heap(material: &Material, heap: &Heap, seed: u64) -> demcal::Result<(PileFit, usize)> {
    let r_max = material.radius_range().1;
    let surface = material.surfaces().next().unwrap_or_default().to_string();

    // rapier settings from demcal: the engine the material was calibrated at (a game's step,
    // say); with demcal's derived engine, settings designed for this heap's fall and depth.
    let design = heap.design(r_max);
    let material = material.clone().designed_for(design);
    let params = material.integration_parameters();
    let gravity = material.gravity();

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
    let mut grains = Grains::new(&material);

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
        let collider = material.surface_collider(part).build();
        let h = colliders.insert_with_parent(collider, base, &mut bodies);
        grains.add_surface(&colliders, h, &surface)?;
    }

    // Pour: grains appear at random spots of the pour region, never on top of one another.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut poured: Vec<(RigidBodyHandle, f32)> = Vec::new();
    let steps_pour = (heap.count as f32 / heap.rate / params.dt).ceil() as usize;
    let steps_settle = (heap.settle / params.dt).ceil() as usize;
    for step in 0..steps_pour + steps_settle {
        let due = ((step + 1) as f32 * params.dt * heap.rate).min(heap.count as f32) as usize;
        // Grains still near the region (the last ones poured) block a spot.
        let mut recent: Vec<Vector> = poured
            .iter()
            .rev()
            .take(64)
            .filter_map(|(h, _)| bodies.get(*h).map(|b| b.translation()))
            .filter(|p| p.z > heap.pour_height - 4.0 * r_max)
            .collect();
        while poured.len() < due {
            let placed = (0..20).find_map(|_| {
                let (a, q) = (rng.gen::<f32>() * std::f32::consts::TAU, rng.gen::<f32>());
                let rr = (heap.pour_radius - r_max) * q.sqrt();
                let p = Vector::new(rr * a.cos(), rr * a.sin(), heap.pour_height);
                recent
                    .iter()
                    .all(|o| (*o - p).length() > 2.05 * r_max)
                    .then_some(p)
            });
            let Some(p) = placed else { break };
            let r = material.radius_at(rng.gen());
            let h = bodies.insert(material.grain_body(p, Vector::new(0.0, 0.0, -heap.speed)));
            let c = colliders.insert_with_parent(material.grain_collider(r), h, &mut bodies);
            grains.add_grain(&colliders, c)?;
            poured.push((h, r));
            recent.push(p);
        }

        grains.before_step(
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
            &grains,
            &(),
        );
    }

    // The heap: every grain still above the disc.
    let tops: Vec<(f64, f64, f64)> = poured
        .iter()
        .filter_map(|(h, r)| bodies.get(*h).map(|b| (b.translation(), *r)))
        .filter(|(p, r)| p.z > -r && p.truncate().length() < heap.base_radius + r)
        .map(|(p, r)| (p.x as f64, p.y as f64, (p.z + r) as f64))
        .collect();
    let d = material.radius_at(0.5) as f64 * 2.0;
    let fit = fit_pile(&tops, d)?;
    Ok((fit, tops.len()))
}

impl Heap {
    /// What the heap's contacts are designed for with demcal's derived engine: a grain's speed
    /// after the fall, and the depth of a heap filling the disc.
    pub fn design(&self, r_max: f32) -> Design {
        Design {
            v_max: (2.0 * 9.81 * self.pour_height as f64).sqrt() + self.speed as f64,
            layers: (self.base_radius / (2.0 * r_max)) as f64,
        }
    }

    /// The heap `main` pours, for grains of diameter `d`: a disc 20 diameters in radius with a
    /// rim of one, 5000 grains poured at 1000 a second from 24 diameters up.
    pub fn for_diameter(d: f32) -> Heap {
        Heap {
            base_radius: 20.0 * d,
            rim_height: d,
            pour_radius: 3.0 * d,
            pour_height: 24.0 * d,
            rate: 1000.0,
            count: 5000,
            speed: 0.3,
            settle: 1.5,
        }
    }
}

impl Heap {
    /// The heap of a spec's fixed-base `[rig.repose]` (the pour count given), settling `settle`
    /// s after the last grain; `None` names the first dimension the rig leaves out.
    pub fn of_rig(
        rig: &demcal::material::ReposeRigSpec,
        settle: f32,
    ) -> Result<Heap, &'static str> {
        Ok(Heap {
            base_radius: rig.base_radius.ok_or("base_radius")? as f32,
            rim_height: rig.rim_height.ok_or("rim_height")? as f32,
            pour_radius: rig.pour_radius.ok_or("pour_radius")? as f32,
            pour_height: rig.pour_height.ok_or("pour_height")? as f32,
            rate: rig.pour_rate.ok_or("pour_rate")? as f32,
            count: rig.pour_count.ok_or("pour_count")? as usize,
            speed: rig.pour_speed.ok_or("pour_speed")? as f32,
            settle,
        })
    }
}

/// The command line of both examples: `[CALIBRATED.toml] [GRAINS] [SEED]`.
pub fn args() -> demcal::Result<(Material, Heap, u64)> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("fixtures/calibrated/wheat.toml", String::as_str);
    let material = Material::load(path)?;
    let mut heap = Heap::for_diameter(2.0 * material.radius_at(0.5));
    if let Some(n) = args.get(2) {
        heap.count = n
            .parse()
            .map_err(|_| demcal::Error::Setup(format!("GRAINS must be a count, got '{n}'")))?;
    }
    let seed = match args.get(3) {
        Some(s) => s
            .parse()
            .map_err(|_| demcal::Error::Setup(format!("SEED must be a whole number, got '{s}'")))?,
        None => 1,
    };
    Ok((material, heap, seed))
}

/// One line on the heap, its angle next to the material's target.
pub fn describe(material: &Material, heap: &Heap, fit: &PileFit, on_disc: usize) -> String {
    let target = material
        .spec()
        .targets
        .angle_of_repose
        .map_or("no target".to_string(), |t| format!("target {t:.1} deg"));
    format!(
        "{}: {} of {} grains on the disc, heap {:.1} mm high, angle of repose {:.1} deg \
         (sector scatter {:.1}; {target}, measured by demcal on its own rig)",
        material.name(),
        on_disc,
        heap.count,
        fit.height * 1e3,
        fit.angle_deg,
        fit.scatter_deg
    )
}

#[allow(dead_code)] // the tests include this file for `pour_heap` alone
fn main() -> demcal::Result<()> {
    let (material, heap, seed) = args()?;
    let (fit, on_disc) = pour_heap(&material, &heap, seed)?;
    println!("{}", describe(&material, &heap, &fit, on_disc));
    Ok(())
}
