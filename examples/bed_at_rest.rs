//! Why a bed does or does not fall asleep: the benchmark's box pour (`demcal bench`), stepped on
//! after the pour, with a line every quarter second of simulated time: grains asleep, grains
//! faster than the sleep speed (moving, or spinning at the rim), the fastest grain and where it
//! is, how often the rolling joints changed, and the wall milliseconds a step spent in rapier
//! and in demcal's own work (rolling joints, guard) over the quarter.
//!
//! ```sh
//! cargo run --release --example bed_at_rest [GRAINS] [SECONDS] [rolling|bare] [PGS_ITERATIONS]
//! ```
//!
//! rapier puts a whole island (every grain that touches another) to sleep at once, after each
//! of its bodies has been slower than the threshold for 2 s; one grain that moves resets the
//! wait for all of them.
use demcal::bench::{box_pour_with, RADIUS, V_MAX};
use demcal::sim::SimSettings;

fn arg<T: std::str::FromStr>(i: usize, name: &str, default: T) -> T {
    match std::env::args().nth(i) {
        None => default,
        Some(s) => s.parse().unwrap_or_else(|_| {
            eprintln!("{name}: cannot read '{s}'");
            std::process::exit(2)
        }),
    }
}

fn main() -> demcal::Result<()> {
    let n: usize = arg(1, "GRAINS", 4000);
    let t_end: f64 = arg(2, "SECONDS", 4.5);
    let rolling = match std::env::args().nth(3).as_deref() {
        None | Some("rolling") => true,
        Some("bare") => false,
        Some(other) => {
            eprintln!("third argument: 'rolling' or 'bare', not '{other}'");
            std::process::exit(2)
        }
    };
    let mut settings = SimSettings::for_particles(RADIUS as f64, RADIUS as f64, V_MAX);
    settings.pgs_iterations = arg(4, "PGS_ITERATIONS", settings.pgs_iterations).max(1);
    let mut w = box_pour_with(n, 1, settings);
    w.set_rolling_resistance(rolling);
    w.set_guard_enabled(rolling);
    let threshold = w.settings().sleep_speed;
    let mut last = w.rolling_changes();
    let (mut last_timings, mut last_step) = (w.timings(), w.steps());
    let mut t_next = 0.25;
    println!("t s | asleep | moving | spinning | fastest m/s at (x, y, z) mm | joints: created removed reforced realigned | ms/step rapier demcal");
    while w.time() < t_end {
        w.step()?;
        if w.time() + 1e-9 < t_next {
            continue;
        }
        t_next += 0.25;
        let grains: Vec<_> = w.particles().collect();
        let moving = grains.iter().filter(|p| p.velocity.length() > threshold);
        let spinning = grains
            .iter()
            .filter(|p| p.angvel.length() * p.radius > threshold);
        let fastest = grains
            .iter()
            .max_by(|a, b| a.velocity.length().total_cmp(&b.velocity.length()));
        let c = w.rolling_changes();
        let at = fastest.map_or(String::from("-"), |p| {
            let x = 1e3 * p.position;
            format!(
                "{:.1e} at ({:.0}, {:.0}, {:.0})",
                p.velocity.length(),
                x.x,
                x.y,
                x.z
            )
        });
        let t = w.timings();
        let steps = (w.steps() - last_step).max(1) as f64;
        let ms = |now: std::time::Duration, then: std::time::Duration| {
            1e3 * (now - then).as_secs_f64() / steps
        };
        let (rapier_ms, demcal_ms) = (
            ms(t.rapier, last_timings.rapier),
            ms(t.demcal, last_timings.demcal),
        );
        (last_timings, last_step) = (t, w.steps());
        println!(
            "{:.2} | {} | {} | {} | {at} | {} {} {} {} | {rapier_ms:.2} {demcal_ms:.2}",
            w.time(),
            w.sleeping_count(),
            moving.count(),
            spinning.count(),
            c.created - last.created,
            c.removed - last.removed,
            c.reforced - last.reforced,
            c.realigned - last.realigned
        );
        last = c;
    }
    Ok(())
}
