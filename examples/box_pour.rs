//! The benchmark's box pour (`demcal bench`: glass beads on a loose lattice, rolling
//! resistance and the guard on) stepped for a given simulated time, then its kinetic energy:
//! one whole-process workload for timing two builds against each other, e.g. with and without
//! `--features parallel` (docs/performance.md, "Benchmark"); equal energies say the builds agree.
//!
//! ```sh
//! cargo run --release [--features parallel] --example box_pour [GRAINS] [SECONDS]
//! ```
use demcal::bench::box_pour;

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
    let seconds: f64 = arg(2, "SECONDS", 0.5);
    let mut w = box_pour(n, 1);
    w.run_until(seconds)?;
    println!(
        "{n} grains, {seconds} s: kinetic energy {:.6e} J",
        w.kinetic_energy()
    );
    Ok(())
}
