//! The dependency declarations the calibration orders its stages by
//! (`TestKind::depends_on`), shown by measurement: nothing but the bulk density depends on
//! the particle density. Quick preset, 5 mm-radius beads.
use demcal::procedures::{self, Fidelity, Input, Measurement, RunOptions, TestKind};
use demcal::MaterialSpec;

mod common;
use common::{beads, SMALL_HEAP};

fn run(kind: TestKind, spec: &MaterialSpec, seed: u64) -> Measurement {
    let opts = RunOptions {
        fidelity: Fidelity::Quick,
        seed,
        ..RunOptions::default()
    };
    procedures::run(kind, spec, &opts).expect("a stable run")
}

/// `spec` at its own particle density and at twice it, on two threads.
fn at_density_and_twice(
    kind: TestKind,
    spec: &MaterialSpec,
    seed: u64,
) -> (Measurement, Measurement) {
    let mut heavy = spec.clone();
    heavy.particle.density *= 2.0;
    std::thread::scope(|s| {
        let h = s.spawn(|| run(kind, spec, seed));
        let b = run(kind, &heavy, seed);
        (h.join().expect("thread"), b)
    })
}

#[test]
fn only_the_volume_test_declares_the_particle_density() {
    for kind in [
        TestKind::Slide,
        TestKind::Repose,
        TestKind::Drum,
        TestKind::Shear,
    ] {
        assert!(
            !kind.depends_on().contains(&Input::ParticleDensity),
            "{kind:?}"
        );
        assert!(
            kind.depends_on().contains(&Input::ParticleFriction),
            "{kind:?}"
        );
    }
    assert!(TestKind::Volume
        .depends_on()
        .contains(&Input::ParticleDensity));
}

#[test]
fn the_slide_onset_is_the_same_at_twice_the_particle_density_bit_for_bit() {
    // Contacts are designed by frequency, so every impulse scales with the mass and the bed's
    // motion does not change: the same onset to the last bit.
    let (light, heavy) = at_density_and_twice(TestKind::Slide, &beads(&[]), 1);
    assert_eq!(
        light.value.to_bits(),
        heavy.value.to_bits(),
        "{} / {}",
        light.value,
        heavy.value
    );
    assert_eq!(light.particles, heavy.particles);
}

#[test]
fn the_packing_fraction_is_the_same_at_twice_the_particle_density() {
    // The bulk density doubles with the grain density, and only it: the packing fraction
    // (bulk / grain density) stays within a part in a thousand (the fill's arithmetic rounds
    // with the mass), far inside the fills' seed scatter of about 1 %.
    let spec = beads(&[]);
    let (light, heavy) = at_density_and_twice(TestKind::Volume, &spec, 1);
    let phi = |m: &Measurement, rho: f64| m.value / rho;
    let (a, b) = (
        phi(&light, spec.particle.density),
        phi(&heavy, 2.0 * spec.particle.density),
    );
    assert!((a / b - 1.0).abs() < 1e-3, "packing {a} / {b}");
}

#[test]
fn the_heap_stands_the_same_at_twice_the_particle_density_within_its_scatter() {
    // The pour's arithmetic is not exactly scale-free (a grain's mass enters the injector's
    // rounding), so a heap may differ by a grain or two; the angle stays within the spread of
    // one heap's sectors, far inside the seed scatter the calibration's tolerance is set by.
    let spec = beads(&SMALL_HEAP);
    let (light, heavy) = at_density_and_twice(TestKind::Repose, &spec, 1);
    let spread = light.scatter.max(heavy.scatter).max(0.5);
    assert!(
        (light.value - heavy.value).abs() <= spread,
        "{} deg against {} deg at twice the density (sector SD {} / {})",
        light.value,
        heavy.value,
        light.scatter,
        heavy.scatter
    );
}
