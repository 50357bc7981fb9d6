//! A plain rapier scene, built the way a game or robotics user builds one (their own
//! `PhysicsPipeline` and sets, no demcal `World`), that pours a heap of a calibrated material
//! onto a rimmed disc with demcal's rolling resistance, then prints the heap's angle next to the
//! material's target.
//!
//! ```sh
//! cargo run --release --example user_scene [CALIBRATED.toml] [GRAINS|rig] [SEED]
//! ```
//!
//! Without GRAINS (or with `rig`) it pours the heap the calibration measured: the quick
//! preset's fixed-base rig for the material (or the spec's own `[rig.repose]`), its pour region
//! riding the heap's apex, poured until the heap spills and read from its height as the
//! calibration read it, so the angle compares with the calibrated one. With GRAINS, that many
//! grains onto a disc 20 diameters in radius from a fixed height, read from the flanks: a scene,
//! not the calibration's rig.
//!
//! What demcal contributes is [`demcal::scene`]: a [`Material`] (the engine settings, grain
//! bodies and colliders), and [`Grains`], which gives grain pairs their calibrated friction and
//! restitution as the step's contact hook and carries the rolling resistance (`before_step`
//! once a step).
use demcal::measure::{fit_pile, PileFit};
use demcal::procedures::repose::{heap_spills, riding_height};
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
    /// Grains poured (at most).
    pub count: usize,
    /// Stop pouring once the heap is full, as demcal's preset rig does: most of what fell on it
    /// over the last [`FULL_WINDOW_S`](demcal::procedures::repose::FULL_WINDOW_S) ran off ([`PourEnd`]).
    pub until_full: bool,
    /// Downward speed at insertion, m/s.
    pub speed: f32,
    /// Simulated time after the pour, s.
    pub settle: f32,
    /// The pour region rides this far above the heap's apex (up to `pour_height`), m, like a
    /// funnel raised as the heap grows; `None`: it stays at `pour_height`.
    pub pour_gap: Option<f32>,
    /// Read the angle from the heap's height (ISO 4324: `atan((height - rim) / base_radius)`)
    /// rather than from its flanks.
    pub from_height: bool,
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
    let d_mean = 2.0 * material.radius_at(0.5);
    let mut pour_z = heap.start_z(d_mean);
    let mut end = PourEnd::default();
    let mut step = 0;
    while !end.settled(heap, step as f64 * params.dt as f64) {
        let due = if end.over() {
            0
        } else {
            ((step + 1) as f32 * params.dt * heap.rate).min(heap.count as f32) as usize
        };
        if due > poured.len() {
            let grains = poured.iter().filter_map(|(h, r)| {
                let b = bodies.get(*h)?;
                Some((b.translation().z, *r, b.linvel().length()))
            });
            pour_z = heap.pour_z(pour_z, grains, d_mean);
        }
        // Grains still near the region (the last ones poured) block a spot.
        let mut recent: Vec<Vector> = poured
            .iter()
            .rev()
            .take(64)
            .filter_map(|(h, _)| bodies.get(*h).map(|b| b.translation()))
            .filter(|p| p.z > pour_z - 4.0 * r_max)
            .collect();
        while poured.len() < due {
            let placed = (0..20).find_map(|_| {
                let (a, q) = (rng.gen::<f32>() * std::f32::consts::TAU, rng.gen::<f32>());
                let rr = (heap.pour_radius - r_max) * q.sqrt();
                let p = Vector::new(rr * a.cos(), rr * a.sin(), pour_z);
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
        step += 1;
        end.update(heap, step as f64 * params.dt as f64, poured.len(), || {
            let lost = |p: Vector| heap.off_the_base(p.truncate().length(), p.z, d_mean);
            poured
                .iter()
                .filter(|(h, _)| bodies.get(*h).is_some_and(|b| lost(b.translation())))
                .count()
        });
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

/// When a pour ends: once `count` grains are placed, once the heap is full (an `until_full`
/// heap: [`FULL_SPILL`](demcal::procedures::repose::FULL_SPILL) of the grains placed over the last [`FULL_WINDOW_S`](demcal::procedures::repose::FULL_WINDOW_S) left the base), or
/// after three times its nominal time; the heap then settles for `settle` s. demcal's own rule.
#[derive(Clone, Debug, Default)]
pub struct PourEnd {
    /// (time s, grains placed, grains lost) every 0.05 s (f64, as demcal's worlds keep time).
    history: Vec<(f64, usize, usize)>,
    /// When the pour ended, s.
    ended: Option<f64>,
}

impl PourEnd {
    /// Whether the pour is over.
    pub fn over(&self) -> bool {
        self.ended.is_some()
    }

    /// Whether the heap has settled for its time after the pour, at time `t`.
    pub fn settled(&self, heap: &Heap, t: f64) -> bool {
        self.ended
            .is_some_and(|t_end| t >= t_end + heap.settle as f64)
    }

    /// After a step to time `t` with `placed` grains placed; `lost` counts the grains that left
    /// the base (asked for every 0.05 s at most).
    pub fn update(&mut self, heap: &Heap, t: f64, placed: usize, lost: impl FnOnce() -> usize) {
        if self.over() {
            return;
        }
        let nominal = heap.count as f64 / heap.rate as f64;
        if placed >= heap.count || t > 3.0 * nominal + 1.0 {
            self.ended = Some(t);
            return;
        }
        if self.history.last().is_some_and(|h| t < h.0 + 0.05 - 1e-6) {
            return;
        }
        let now = (t, placed, lost());
        if heap.until_full && heap_spills(&self.history, now) {
            self.ended = Some(t);
        }
        self.history.push(now);
    }
}

impl Heap {
    /// Whether a grain `radial` m from the axis at height `z` has left the base for good
    /// (fallen two diameters below it, or two past its edge).
    pub fn off_the_base(&self, radial: f32, z: f32, d: f32) -> bool {
        z < -2.0 * d || radial > self.base_radius + 2.0 * d
    }

    /// What the heap's contacts are designed for with demcal's derived engine: a grain's speed
    /// after the fall, and the depth of a heap filling the disc.
    pub fn design(&self, r_max: f32) -> Design {
        Design {
            v_max: (2.0 * 9.81 * self.pour_height as f64).sqrt() + self.speed as f64,
            layers: (self.base_radius / (2.0 * r_max)) as f64,
        }
    }

    /// Where the pour region starts, m: `pour_height`, or riding an empty disc.
    pub fn start_z(&self, d: f32) -> f32 {
        match self.pour_gap {
            Some(gap) => (gap + d).min(self.pour_height),
            None => self.pour_height,
        }
    }

    /// Where the pour region is now, m, from where it was (`z`) and the grains as `(height of
    /// the centre, radius, speed)`: it rides `pour_gap` above the apex, the top of the highest
    /// grain below the region that is not falling, and never comes down (demcal's own rule).
    pub fn pour_z(&self, z: f32, grains: impl Iterator<Item = (f32, f32, f32)>, d: f32) -> f32 {
        let Some(gap) = self.pour_gap else {
            return z;
        };
        riding_height(z - d, gap as f64, d as f64, grains)
            .min(self.pour_height)
            .max(z)
    }

    /// The heap's angle, deg, read as this heap is read.
    pub fn angle_deg(&self, fit: &PileFit) -> f64 {
        if self.from_height {
            ((fit.height - self.rim_height as f64).max(0.0) / self.base_radius as f64)
                .atan()
                .to_degrees()
        } else {
            fit.angle_deg
        }
    }

    /// The heap the calibration measured for `material`: the spec's fixed-base `[rig.repose]`,
    /// or the quick preset's rig without one, settling `settle` s after the pour.
    pub fn of_calibration(material: &Material, settle: f32) -> demcal::Result<Heap> {
        let opts = demcal::procedures::RunOptions::default();
        let rig = demcal::procedures::repose::resolve_rig(material.spec(), &opts);
        if rig.method != demcal::material::ReposeMethod::FixedBase {
            return Err(demcal::Error::Setup(format!(
                "the calibration's repose rig is {}, not a fixed base: give GRAINS to pour a heap \
                 of your own",
                rig.method.name()
            )));
        }
        // A fixed-base rig always has its rate, count and speed.
        let given = |v: Option<f64>| v.unwrap_or_default() as f32;
        Ok(Heap {
            base_radius: rig.base_radius as f32,
            rim_height: rig.rim_height as f32,
            pour_radius: rig.pour_radius as f32,
            pour_height: rig.pour_height as f32,
            rate: given(rig.pour_rate),
            count: rig.pour_count.unwrap_or_default(),
            until_full: rig.until_full,
            speed: given(rig.pour_speed),
            settle,
            pour_gap: rig.pour_gap.map(|g| g as f32),
            from_height: rig.reading == Some(demcal::material::ReposeReading::Height),
        })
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
            until_full: false,
            speed: 0.3,
            settle: 1.5,
            pour_gap: None,
            from_height: false,
        }
    }
}

/// The command line of both examples: `[CALIBRATED.toml] [GRAINS|rig] [SEED]`.
pub fn args() -> demcal::Result<(Material, Heap, u64)> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("fixtures/calibrated/wheat.toml", String::as_str);
    let material = Material::load(path)?;
    let heap = match args.get(2).map(String::as_str) {
        // The quick preset's longest settling.
        None | Some("rig") => Heap::of_calibration(&material, 2.5)?,
        Some(n) => Heap {
            count: n.parse().map_err(|_| {
                demcal::Error::Setup(format!("GRAINS must be a count or 'rig', got '{n}'"))
            })?,
            ..Heap::for_diameter(2.0 * material.radius_at(0.5))
        },
    };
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
    let (reading, rig) = if heap.from_height {
        ("from its height", "on the calibration's rig")
    } else {
        ("from its flanks", "on its own rig, not this one")
    };
    format!(
        "{}: {} grains on the disc (of at most {} poured), heap {:.1} mm high, angle of repose \
         {:.1} deg {reading} (flank sectors scatter {:.1}; {target}, measured by demcal {rig})",
        material.name(),
        on_disc,
        heap.count,
        fit.height * 1e3,
        heap.angle_deg(fit),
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
