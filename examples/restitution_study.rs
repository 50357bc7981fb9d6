//! What rapier's restitution does in demcal's contacts (#11, item 1): the rebound ratio of one
//! impact against the restitution set, ball on plate and ball on ball, at impact speeds
//! 0.05-2 m/s, with the contacts demcal designs for a scene 1 layer deep (its softest) and 30
//! layers deep (its stiffest); and the dense case: the kinetic energy a loose cloud of grains
//! keeps after it has hit a plate, against the restitution set. Prints the tables and writes
//! `plots/restitution.{png,svg}`.
//!
//! ```sh
//! cargo run --release --example restitution_study
//! ```
//!
//! rapier 0.36 has no speed threshold below which a contact stops bouncing: a pair bounces in
//! the first step it carries an impulse and rests afterwards (`geometry::is_bouncy`), so a
//! binary impact rebounds at the value set, at any speed (the scene is the validation suite's,
//! `demcal::validation::rebound`, without gravity).
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use demcal::fixture::{shapes, FixtureBuilder};
use demcal::procedures::common;
use demcal::report::plot::{save_stacked, Chart, Series};
use demcal::sim::{SimSettings, Vector, World};
use demcal::validation::{grains, rebound, RADIUS};

const SPEEDS: [f64; 6] = [0.05, 0.1, 0.2, 0.5, 1.0, 2.0];
const LAYERS: [f64; 2] = [1.0, 30.0];

fn design(layers: f64) -> String {
    if layers == 1.0 {
        "contacts for 1 layer".into()
    } else {
        format!("contacts for {layers} layers")
    }
}

/// Share of its kinetic energy a cloud of 7 x 7 x 8 frictionless grains (a loose lattice,
/// spacing 2.4 r, jittered by up to 0.15 r) keeps 0.1 s after it starts at 1 m/s onto the
/// floor of a 9 d box (the cloud is 8.4 d wide), without gravity: the whole cloud (10 d tall)
/// has arrived by 0.05 s.
fn dense_ke_ratio(e: f64, layers: f64) -> demcal::Result<f64> {
    let spec = grains(0.0, 0.0, e)?;
    let mut settings = SimSettings::for_scene(RADIUS, RADIUS, 2.0, layers);
    settings.gravity = 0.0;
    let mut w = World::new(common::grain(&spec), settings);
    w.set_guard_enabled(false);
    let (r, d) = (RADIUS as f32, 2.0 * RADIUS as f32);
    w.add_fixture(
        FixtureBuilder::new("box", common::grain_surface(&spec)).parts(shapes::open_box(
            9.0 * d,
            9.0 * d,
            20.0 * d,
            d,
        )),
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(12345);
    let mut jitter = || rng.gen_range(-0.15 * r..=0.15 * r);
    let v0 = 1.0f32;
    for i in 0..7 {
        for j in 0..7 {
            for k in 0..8 {
                let at = |n: i32| (n as f32 - 3.0) * 2.4 * r;
                let p = Vector::new(
                    at(i) + jitter(),
                    at(j) + jitter(),
                    2.0 * r + k as f32 * 2.4 * r + jitter().abs(),
                );
                w.add_particle_with_velocity(p, r, Vector::new(0.0, 0.0, -v0));
            }
        }
    }
    let ke = |w: &World| -> f64 {
        w.particles()
            .map(|p| 0.5 * p.mass as f64 * p.velocity.length_squared() as f64)
            .sum()
    };
    let before = ke(&w);
    w.run_until(0.1)?;
    Ok(ke(&w) / before)
}

fn main() -> demcal::Result<()> {
    let es: Vec<f64> = (0..=10).map(|i| i as f64 / 10.0).collect();
    // (layers, e, v) -> (plate, ball)
    let mut rows = Vec::new();
    println!("layers     e   v m/s   plate    ball");
    for &layers in &LAYERS {
        for &e in &es {
            let spec = grains(0.0, 0.0, e)?;
            for &v in &SPEEDS {
                let (plate, ball) = rebound(&spec, v, layers)?;
                println!("{layers:>6} {e:>5.1} {v:>7.2} {plate:>7.3} {ball:>7.3}");
                rows.push((layers, e, v, plate, ball));
            }
        }
    }
    let worst = rows
        .iter()
        .map(|&(_, e, _, p, b)| (p - e).abs().max((b - e).abs()))
        .fold(0.0, f64::max);
    println!("largest |rebound - e| over the grid: {worst:.4}");

    let pick = |layers: f64, v: f64, ball: bool| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.0 == layers && r.2 == v)
            .map(|r| (r.1, if ball { r.4 } else { r.3 }))
            .collect()
    };
    let mut by_e = Chart::new(
        "Rebound ratio of one impact against the restitution set (1 m/s)",
        "restitution set",
        "rebound / impact speed",
    )
    .x_range(0.0, 1.0)
    .y_range(0.0, 1.05)
    .series(Series::line("identity", vec![(0.0, 0.0), (1.0, 1.0)]).color(0));
    for (i, (layers, ball)) in [(1.0, false), (30.0, false), (1.0, true), (30.0, true)]
        .into_iter()
        .enumerate()
    {
        let what = if ball {
            "ball on ball"
        } else {
            "ball on plate"
        };
        by_e = by_e.series(
            Series::points(
                &format!("{what}, {}", design(layers)),
                pick(layers, 1.0, ball),
            )
            .color(i + 1),
        );
    }
    let mut by_v = Chart::new(
        "Rebound ratio against impact speed (ball on plate)",
        "impact speed [m/s]",
        "rebound / impact speed",
    )
    .log_x(true)
    .y_range(0.0, 1.05);
    let mut k = 1;
    for e in [0.1, 0.5, 0.9] {
        by_v = by_v.hline(e, &format!("e = {e}"));
        for &layers in &LAYERS {
            let pts = rows
                .iter()
                .filter(|r| r.0 == layers && (r.1 - e).abs() < 1e-9)
                .map(|r| (r.2, r.3))
                .collect();
            by_v = by_v
                .series(Series::line_points(&format!("e {e}, {}", design(layers)), pts).color(k));
            k += 1;
        }
    }
    let mut dense = Chart::new(
        "Dense case: kinetic energy a cloud of 392 grains keeps after it hit a plate at 1 m/s",
        "restitution set",
        "kinetic energy after / before",
    )
    .x_range(0.0, 1.0)
    .series(
        Series::line(
            "e^2: one binary impact",
            es.iter().map(|&e| (e, e * e)).collect(),
        )
        .color(0),
    );
    println!("dense cloud: layers     e   KE after / before");
    for (i, &layers) in LAYERS.iter().enumerate() {
        let mut pts = Vec::new();
        for &e in &es {
            let k = dense_ke_ratio(e, layers)?;
            println!("             {layers:>6} {e:>5.1} {k:>8.4}");
            pts.push((e, k));
        }
        dense = dense.series(Series::line_points(&design(layers), pts).color(i + 1));
    }
    let files = save_stacked(
        &[by_e, by_v, dense],
        Path::new("plots/restitution"),
        900,
        520,
    )?;
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
