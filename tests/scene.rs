//! `demcal::scene` in a user's rapier scene: calibrated grain pairs, and no side effects on the
//! rest of the scene.
//!
//! | stage | what | check |
//! |---|---|---|
//! | pour | 200 calibrated wheat grains fall on a steel floor whose own friction the user set to 0.2 | grain-grain pairs carry the calibrated grain value, grain-floor pairs the calibrated steel value, rolling joints hold the heap |
//! | shove | a box of friction 0.2 slides along the same floor beside the heap at 1 m/s | box-floor pair carries 0.2 (rapier's `Average` of the user's values) and the box decelerates as in a scene without demcal |
use demcal::scene::{Grains, Material};
use rapier3d::prelude::*;

struct Scene {
    params: IntegrationParameters,
    gravity: Vector,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

impl Scene {
    fn new(material: &Material) -> Self {
        Self {
            params: material.integration_parameters(),
            gravity: material.gravity(),
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        }
    }

    fn step(&mut self, grains: &mut Grains) {
        grains.before_step(
            &self.params,
            &self.bodies,
            &self.colliders,
            &self.narrow_phase,
            &mut self.impulse_joints,
        );
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &*grains,
            &(),
        );
    }

    /// The friction and restitution rapier solves the pair of two colliders with, if they touch.
    fn pair_values(&self, a: ColliderHandle, b: ColliderHandle) -> Option<(f32, f32)> {
        let pair = self.narrow_phase.contact_pair(a, b)?;
        let m = pair.manifolds().iter().find(|m| !m.points.is_empty())?;
        Some((m.data.friction, m.data.restitution))
    }
}

const USER_FRICTION: f32 = 0.2;
const USER_RESTITUTION: f32 = 0.1;

#[test]
fn a_box_beside_a_calibrated_heap_keeps_the_users_friction() {
    let material = Material::load("fixtures/calibrated/wheat.toml").expect("shipped wheat");
    let grain = material.grain_contact();
    let steel = material.surface_contact("steel").expect("steel");
    let mut scene = Scene::new(&material);
    let mut grains = Grains::new(&material);

    // The user's floor, made of the calibrated steel, with the user's own values.
    let floor = material.surface_collider(
        ColliderBuilder::cuboid(1.0, 1.0, 0.01)
            .translation(Vector::new(0.0, 0.0, -0.01))
            .friction(USER_FRICTION)
            .restitution(USER_RESTITUTION),
    );
    let base = scene.bodies.insert(RigidBodyBuilder::fixed());
    let floor = scene
        .colliders
        .insert_with_parent(floor.build(), base, &mut scene.bodies);
    grains
        .add_surface(&scene.colliders, floor, "steel")
        .expect("steel");

    // Pour: a 10 x 10 x 2 lattice of grains dropped from a few diameters.
    let r = material.radius_at(0.5);
    let mut grain_colliders = Vec::new();
    for k in 0..200 {
        let (i, j, l) = ((k % 10) as f32, ((k / 10) % 10) as f32, (k / 100) as f32);
        let p = Vector::new(
            -0.1 + 2.2 * r * (i + 0.3 * l),
            2.2 * r * (j + 0.3 * l),
            (3.0 + 2.5 * l) * r,
        );
        let body = scene.bodies.insert(material.grain_body(p, Vector::ZERO));
        let c =
            scene
                .colliders
                .insert_with_parent(material.grain_collider(r), body, &mut scene.bodies);
        grains.add_grain(&scene.colliders, c).expect("a grain");
        grain_colliders.push(c);
    }
    for _ in 0..300 {
        scene.step(&mut grains);
    }
    assert!(
        grains.rolling().joint_count() > 100,
        "{} rolling joints",
        grains.rolling().joint_count()
    );

    // Every grain pair solves with the calibrated values, whatever the floor holds.
    let mut grain_floor = 0;
    let mut grain_grain = 0;
    for (n, &a) in grain_colliders.iter().enumerate() {
        if let Some(v) = scene.pair_values(a, floor) {
            assert_eq!(v, (steel.friction, steel.restitution), "grain-steel pair");
            grain_floor += 1;
        }
        for &b in &grain_colliders[n + 1..] {
            if let Some(v) = scene.pair_values(a, b) {
                assert_eq!(v, (grain.friction, grain.restitution), "grain-grain pair");
                grain_grain += 1;
            }
        }
    }
    assert!(grain_floor >= 100, "{grain_floor} grains on the floor");
    assert!(grain_grain >= 100, "{grain_grain} grain pairs");

    // The user's box, shoved along the floor beside the heap, and in a scene without demcal.
    let (mu, pair) = shove_box(&mut scene, &mut grains, floor);
    assert_eq!(
        pair,
        Some((USER_FRICTION, USER_RESTITUTION)),
        "the box-floor pair carries the user's values"
    );
    let mut plain = Scene::new(&material);
    let mut none = Grains::new(&material);
    let base = plain.bodies.insert(RigidBodyBuilder::fixed());
    let floor = ColliderBuilder::cuboid(1.0, 1.0, 0.01)
        .translation(Vector::new(0.0, 0.0, -0.01))
        .friction(USER_FRICTION)
        .restitution(USER_RESTITUTION);
    let floor = plain
        .colliders
        .insert_with_parent(floor, base, &mut plain.bodies);
    let (mu_plain, _) = shove_box(&mut plain, &mut none, floor);
    // rapier's Coulomb cones at these settings decelerate the box at 0.94 mu g (0.187 g), with
    // demcal or without; the old encoding of the surface would have given it 0.59 g.
    assert!(
        (mu - mu_plain).abs() < 1e-3 && (mu - USER_FRICTION).abs() < 0.1 * USER_FRICTION,
        "the box slid with friction {mu:.4} beside the heap, {mu_plain:.4} in a plain scene; \
         the user set {USER_FRICTION}"
    );
}

/// Shoves a 2 cm box of the user's values along `floor` at 1 m/s for 0.2 s: its deceleration
/// over g (the friction it slid with) and the box-floor pair's values.
fn shove_box(
    scene: &mut Scene,
    grains: &mut Grains,
    floor: ColliderHandle,
) -> (f32, Option<(f32, f32)>) {
    let v0 = 1.0;
    let body = scene.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.1, -0.1, 0.01))
            .linvel(Vector::new(0.0, v0, 0.0)),
    );
    let cube = ColliderBuilder::cuboid(0.01, 0.01, 0.01)
        .friction(USER_FRICTION)
        .restitution(USER_RESTITUTION);
    let cube = scene
        .colliders
        .insert_with_parent(cube, body, &mut scene.bodies);
    let steps = 200;
    for _ in 0..steps {
        scene.step(grains);
    }
    let v = scene.bodies[body].linvel().y;
    assert!(v > 0.0, "the box stopped: v {v}");
    let t = steps as f32 * scene.params.dt;
    ((v0 - v) / (9.81 * t), scene.pair_values(cube, floor))
}

#[test]
fn a_surface_is_refused_unless_it_is_known_on_a_body_and_hooked() {
    let material = Material::load("fixtures/calibrated/wheat.toml").expect("shipped wheat");
    let mut grains = Grains::new(&material);
    let mut bodies = RigidBodySet::new();
    let mut colliders = ColliderSet::new();
    let base = bodies.insert(RigidBodyBuilder::fixed());
    let hooked = material.surface_collider(ColliderBuilder::cuboid(1.0, 1.0, 0.01));
    let on_body = colliders.insert_with_parent(hooked.clone(), base, &mut bodies);
    let loose = colliders.insert(hooked);
    let plain =
        colliders.insert_with_parent(ColliderBuilder::cuboid(1.0, 1.0, 0.01), base, &mut bodies);
    let refused = |h, surface| {
        grains
            .clone()
            .add_surface(&colliders, h, surface)
            .expect_err("refused")
            .to_string()
    };
    let msg = refused(on_body, "glass");
    assert!(
        msg.contains("'glass'") && msg.contains("plywood, steel"),
        "{msg}"
    );
    assert!(refused(loose, "steel").contains("no body"));
    assert!(refused(plain, "steel").contains("Material::surface_collider"));
    grains
        .add_surface(&colliders, on_body, "steel")
        .expect("a hooked steel surface on a body");
    let not_a_ball = grains
        .add_grain(&colliders, on_body)
        .expect_err("a cuboid grain");
    assert!(
        not_a_ball.to_string().contains("not a ball"),
        "{not_a_ball}"
    );
}
