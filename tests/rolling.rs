//! Rolling resistance against analytic results (DESIGN.md section 3).
//!
//! - A sphere on an incline stays at rest while tan(theta) < mu_r and rolls when tan(theta) > mu_r,
//!   then accelerating at (5/7) g (sin(theta) - mu_r cos(theta)).
//! - A ball rolling on a flat floor decelerates at (5/7) mu_r g.
use demcal::fixture::{shapes, FixtureBuilder, Surface};
use demcal::material::RollingModel;
use demcal::sim::{Grain, Pose, Rotation, SimSettings, Vector, World};

const R: f32 = 0.005;
const G: f32 = 9.81;

fn world(mu_r: f32, model: RollingModel, incline: f32) -> (World, demcal::sim::ParticleId) {
    let grain = Grain {
        density: 2500.0,
        friction: 1.0,
        restitution: 0.0,
        rolling_friction: mu_r,
        rolling_model: model,
    };
    // No sleeping: a ball that rests must rest because of the rolling resistance.
    let settings = SimSettings {
        sleeping: false,
        ..SimSettings::for_particles(R as f64, R as f64, 0.5)
    };
    let mut w = World::new(grain, settings);
    let tilt = Rotation::from_axis_angle(Vector::Y, incline);
    let floor = FixtureBuilder::new("incline", Surface::new(1.0, mu_r, 0.0))
        .parts(shapes::plate(2.0, 0.2, 0.01))
        .pose(Pose::from_rotation(tilt));
    w.add_fixture(floor).expect("fixture");
    let id = w.add_particle(tilt * Vector::new(0.0, 0.0, R), R);
    (w, id)
}

/// Distance travelled down the slope after `t` seconds.
fn travel(mu_r: f32, model: RollingModel, theta: f32, t: f64) -> f32 {
    let (mut w, id) = world(mu_r, model, theta);
    let start = w.particle(id).expect("particle").position;
    w.run_until(t).expect("stable");
    let end = w.particle(id).expect("particle").position;
    let downhill = Rotation::from_axis_angle(Vector::Y, theta) * Vector::X;
    (end - start).dot(downhill)
}

#[test]
fn sphere_on_incline_rests_below_and_rolls_above_tan_theta_equals_mu_r() {
    for model in [
        RollingModel::Constant,
        RollingModel::Epsd,
        RollingModel::EpsdSubstep,
    ] {
        for mu_r in [0.1f32, 0.3] {
            let below = (0.8 * mu_r).atan();
            let above = (1.25 * mu_r).atan();
            let t = 1.0;
            let d_below = travel(mu_r, model, below, t);
            let d_above = travel(mu_r, model, above, t);
            // At rest: less than 2 % of a radius in a second (the bare ball rolls 10 radii).
            assert!(
                d_below.abs() < 0.02 * R,
                "{model:?} mu_r {mu_r}: crept {d_below} m below the threshold"
            );
            // Rolling: s = a t^2 / 2 with a = (5/7) g (sin - mu_r cos).
            let a = 5.0 / 7.0 * G * (above.sin() - mu_r * above.cos());
            let expected = 0.5 * a * (t as f32).powi(2);
            assert!(
                (d_above - expected).abs() < 0.1 * expected,
                "{model:?} mu_r {mu_r}: rolled {d_above} m, analytic {expected} m"
            );
        }
    }
}

#[test]
fn rolling_ball_decelerates_at_five_sevenths_mu_r_g() {
    for model in [
        RollingModel::Constant,
        RollingModel::Epsd,
        RollingModel::EpsdSubstep,
    ] {
        let mu_r = 0.1;
        let (mut w, id) = world(mu_r, model, 0.0);
        w.run_until(0.05).expect("stable");
        let v0 = 0.5;
        w.set_particle_velocity(id, Vector::new(v0, 0.0, 0.0), Vector::new(0.0, v0 / R, 0.0));
        let t0 = w.time();
        w.run_until(t0 + 0.1).expect("stable");
        let (ta, va) = (w.time(), w.particle(id).expect("p").velocity.x);
        w.run_until(t0 + 0.5).expect("stable");
        let (tb, vb) = (w.time(), w.particle(id).expect("p").velocity.x);
        let decel = (va - vb) / (tb - ta) as f32;
        let expected = 5.0 / 7.0 * mu_r * G;
        assert!(
            (decel - expected).abs() < 0.05 * expected,
            "{model:?}: deceleration {decel} m/s^2, analytic {expected} m/s^2"
        );
    }
}

#[test]
fn without_rolling_resistance_a_ball_rolls_on_forever() {
    // The control: rapier alone has no rolling resistance.
    let (mut w, id) = world(0.0, RollingModel::Constant, 0.0);
    w.run_until(0.05).expect("stable");
    w.set_particle_velocity(
        id,
        Vector::new(0.5, 0.0, 0.0),
        Vector::new(0.0, 0.5 / R, 0.0),
    );
    w.run_until(1.0).expect("stable");
    let v = w.particle(id).expect("p").velocity.x;
    assert!(v > 0.45, "a free ball lost speed: {v}");
}

#[test]
fn a_ball_that_cannot_roll_slides_like_a_block_at_tan_theta_equals_mu() {
    // Rolling resisted beyond every slope tried (mu_r = 0.9 > 1.3 mu, and mu_r = 5): the
    // joint motors hold the rotation inside rapier's solve, no rotation is locked, and the ball
    // is a rigid block; it slides once tan(theta) > mu.
    let mu = 0.4f32;
    let cases = [(0.8f32, false), (0.9, false), (1.1, true), (1.3, true)];
    for (mu_r, (factor, slides)) in [0.9f32, 5.0]
        .into_iter()
        .flat_map(|m| cases.map(|c| (m, c)))
    {
        let theta = (factor * mu).atan();
        let grain = Grain {
            density: 2500.0,
            friction: mu,
            restitution: 0.0,
            rolling_friction: mu_r,
            rolling_model: RollingModel::Constant,
        };
        let settings = SimSettings {
            sleeping: false,
            ..SimSettings::for_particles(R as f64, R as f64, 0.5)
        };
        let mut w = World::new(grain, settings);
        let tilt = Rotation::from_axis_angle(Vector::Y, theta);
        w.add_fixture(
            FixtureBuilder::new("incline", Surface::new(mu, mu_r, 0.0))
                .parts(shapes::plate(2.0, 0.2, 0.01))
                .pose(Pose::from_rotation(tilt)),
        )
        .expect("fixture");
        let id = w.add_particle(tilt * Vector::new(0.0, 0.0, R), R);
        let downhill = tilt * Vector::X;
        if slides {
            let start = w.particle(id).expect("p").position;
            w.run_until(1.0).expect("stable");
            let p = w.particle(id).expect("p");
            let d = (p.position - start).dot(downhill);
            // Sliding: s = g (sin - mu cos) t^2 / 2 (no 5/7: nothing rolls).
            let expected = 0.5 * G * (theta.sin() - mu * theta.cos());
            assert!(
                (d - expected).abs() < 0.15 * expected,
                "mu_r {mu_r}, tan = {factor} mu: slid {d} m, block {expected} m"
            );
            assert!(
                p.angvel.length() * R < 0.05 * p.velocity.length(),
                "mu_r {mu_r}, tan = {factor} mu: it slid while rolling: w R = {}, v = {}",
                p.angvel.length() * R,
                p.velocity.length()
            );
        } else {
            // The contact (and its rolling joint) forms in the first steps, while the ball
            // moves about 3 % of a radius; from then on it must rest.
            w.run_until(0.1).expect("stable");
            let start = w.particle(id).expect("p").position;
            w.run_until(1.1).expect("stable");
            let d = (w.particle(id).expect("p").position - start).dot(downhill);
            assert!(
                d.abs() < 0.02 * R,
                "mu_r {mu_r}, tan = {factor} mu: crept {d} m in a second"
            );
        }
    }
}

/// A resting bed with rolling resistance on must cost nothing: its joints stop changing and
/// rapier puts its grains to sleep (the EPSD rotation of a held contact must not random-walk,
/// and spin about a normal must be resisted, or a resting bed never sleeps).
#[test]
fn a_poured_bed_with_rolling_resistance_comes_to_rest_and_sleeps() {
    for model in [
        RollingModel::Epsd,
        RollingModel::Constant,
        RollingModel::EpsdSubstep,
    ] {
        let grain = Grain {
            rolling_model: model,
            ..demcal::bench::glass_beads()
        };
        let r = demcal::bench::RADIUS;
        let settings = SimSettings::for_particles(r as f64, r as f64, demcal::bench::V_MAX);
        let mut w = demcal::bench::box_pour_of(grain, 300, 1, settings);
        let mut asleep_at = None;
        // Measured: both asleep by 1.5 s; with the EPSD rotation summing held contacts'
        // noise the bed took 3.9 s (300 grains) and never slept at 1000.
        while w.time() < 2.0 {
            w.step().expect("stable");
            if w.sleeping_count() == w.particle_count() {
                asleep_at = Some(w.time());
                break;
            }
        }
        let t = asleep_at.unwrap_or_else(|| {
            panic!(
                "{model:?}: {} of {} asleep after 2 s, max speed {:.4} m/s",
                w.sleeping_count(),
                w.particle_count(),
                w.max_speed()
            )
        });
        assert!(
            w.rolling_joint_count() > 300,
            "{model:?}: the bed is resisted"
        );
        let (before, reused) = (w.rolling_changes(), w.rolling_reused_scans());
        for _ in 0..50 {
            w.step().expect("stable");
        }
        assert_eq!(
            w.rolling_changes(),
            before,
            "{model:?}: joints changed in a sleeping bed (asleep at {t:.2} s)"
        );
        assert_eq!(w.sleeping_count(), w.particle_count());
        // Nothing moves, so rapier's pairs stay as they were and are not walked again (the
        // first sleeping step's scan is kept for the rest).
        assert!(
            w.rolling_reused_scans() - reused >= 49,
            "{model:?}: {} of 50 sleeping steps reused the scan",
            w.rolling_reused_scans() - reused
        );
        // A grain knocked between two steps wakes its island: the contacts are read again
        // from the next step on, and the bed comes to rest again.
        let top = w
            .particles()
            .max_by(|a, b| a.position.z.total_cmp(&b.position.z))
            .expect("grains");
        w.set_particle_velocity(top.id, Vector::new(0.05, 0.0, 0.0), Vector::ZERO);
        w.step().expect("stable");
        let reused = w.rolling_reused_scans();
        w.step().expect("stable");
        assert_eq!(
            w.rolling_reused_scans(),
            reused,
            "{model:?}: a woken bed was not scanned"
        );
        assert!(w.sleeping_count() < w.particle_count());
        while w.time() < t + 3.0 && w.sleeping_count() < w.particle_count() {
            w.step().expect("stable");
        }
        assert_eq!(
            w.sleeping_count(),
            w.particle_count(),
            "{model:?}: the knocked bed did not rest again, max speed {:.4} m/s",
            w.max_speed()
        );
    }
}
