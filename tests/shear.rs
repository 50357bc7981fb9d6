//! Jenike shear cell: the steady shear stress grows linearly with the normal stress through
//! (about) the origin, the friction angle grows with the particle friction, the least-squares
//! fit is exact on exact data, and a bad load is a clear error.
use demcal::procedures::shear::{self, CellSize, ShearConfig};
use demcal::procedures::{Fidelity, Measurement, RunOptions};
use demcal::{Error, MaterialSpec};
use std::sync::OnceLock;

mod common;
use common::beads;

/// A small cell (8 diameters across, 3 + 3 high, about 300 grains) at the quick preset's three
/// lightest loads.
fn small(spec: &MaterialSpec) -> ShearConfig {
    let mut cfg = ShearConfig::preset(spec, Fidelity::Quick);
    cfg.cell = CellSize {
        diameter: 8.0,
        base_height: 3.0,
        ring_height: 3.0,
    };
    cfg.loads = shear::default_loads(spec, Fidelity::Quick)[..3].to_vec();
    // A shorter travel than the preset's: the small cell is at its steady state after half a
    // diameter, and the shrinking overlap of ring and base matters less.
    cfg.travel = 1.2;
    cfg
}

fn opts() -> RunOptions {
    RunOptions {
        fidelity: Fidelity::Quick,
        seed: 1,
        ..RunOptions::default()
    }
}

/// The yield loci at particle friction 0.1 and 0.8, computed once for the tests that use them.
fn loci() -> &'static [(f64, Measurement); 2] {
    static LOCI: OnceLock<[(f64, Measurement); 2]> = OnceLock::new();
    LOCI.get_or_init(|| {
        [0.1, 0.8].map(|mu| {
            let spec = beads(&[&format!("particle.friction={mu}")]);
            let m = shear::run_with(&spec, &opts(), &small(&spec)).expect("a stable shear run");
            println!(
                "mu {mu}: phi {:.2} +- {:.2} deg, c {:.0} Pa, R^2 {:.4}, {} grains, {:.1} s, points {}",
                m.value,
                m.scatter,
                num(&m, "cohesion_pa"),
                num(&m, "r2"),
                m.particles,
                m.wall_s,
                m.extra["points"]
            );
            (mu, m)
        })
    })
}

fn num(m: &Measurement, key: &str) -> f64 {
    m.extra[key].as_f64().expect("a number")
}

/// `(applied, sigma, tau)` of each load.
fn points(m: &Measurement) -> Vec<(f64, f64, f64)> {
    m.extra["points"]
        .as_array()
        .expect("points")
        .iter()
        .map(|p| {
            let f = |k: &str| p[k].as_f64().expect("a number");
            (f("applied_pa"), f("sigma_pa"), f("tau_pa"))
        })
        .collect()
}

#[test]
fn shear_stress_rises_linearly_with_normal_stress() {
    // The locus at friction 0.1 (at 0.8 the small cell's steady stress is noisier: stick-slip).
    {
        let (mu, m) = &loci()[0];
        let pts = points(m);
        assert_eq!(pts.len(), 3);
        let sigma_max = pts.iter().map(|p| p.1).fold(0.0, f64::max);
        // A straight line: the fit explains the points.
        assert!(
            num(m, "r2") > 0.95,
            "mu {mu}: R^2 {} for {pts:?}",
            num(m, "r2")
        );
        // Through about the origin (dry, cohesionless grains).
        let c = num(m, "cohesion_pa");
        assert!(
            c.abs() < 0.15 * sigma_max,
            "mu {mu}: cohesion {c:.0} Pa against sigma up to {sigma_max:.0} Pa"
        );
        for w in pts.windows(2) {
            assert!(w[1].2 > w[0].2, "mu {mu}: tau does not rise: {pts:?}");
        }
        // The measured normal stress on the shear plane is the lid's load plus the weight of
        // the grains in the ring (3 diameters of bulk), plus at most what the ring, held down
        // with `RING_LOAD` x the lid's force, presses onto the bulk through wall friction.
        let ring_weight = 0.65 * 2500.0 * 9.81 * 3.0 * 0.01;
        for &(applied, sigma, _) in &pts {
            assert!(
                sigma > applied && sigma < (1.0 + shear::RING_LOAD) * applied + ring_weight,
                "mu {mu}: sigma {sigma:.0} Pa at an applied {applied:.0} Pa"
            );
        }
    }
}

#[test]
fn friction_angle_rises_with_particle_friction() {
    // Sphere packings gain most of their friction angle below a particle friction of about
    // 0.3 and little above 0.5 (four PGS iterations: 23.3 / 28.6 / 32.2 deg at 0.1 / 0.2 /
    // 0.8 in this cell, standard errors 0.7 / 0.7 / 2.6), so the span is wide.
    let [(_, low), (_, high)] = loci();
    let se = low.scatter.hypot(high.scatter);
    assert!(
        high.value > low.value + 4.0 && high.value > low.value + 2.0 * se,
        "phi {:.1} deg at mu 0.8 vs {:.1} deg at mu 0.1 (combined standard error {se:.1})",
        high.value,
        low.value
    );
    // Friction angles of sphere packings lie well inside (10, 50) deg.
    for m in [low, high] {
        assert!((10.0..50.0).contains(&m.value), "phi {:.1} deg", m.value);
        assert!(m.scatter.is_finite() && m.scatter >= 0.0);
        assert_eq!(m.unit, "deg");
        // The cost counts every load's world on the thread that ran it (the waiting thread
        // alone read 0.004 s for the four loads of a quick cell).
        assert!(m.cost.cpu_s > 0.5, "{:?}", m.cost);
    }
}

#[test]
fn yield_locus_fit_is_exact_on_exact_data() {
    let tan = 30f64.to_radians().tan();
    let exact: Vec<(f64, f64)> = [500.0, 1000.0, 2000.0, 3500.0]
        .iter()
        .map(|&s| (s, 120.0 + s * tan))
        .collect();
    let f = shear::fit_yield_locus(&exact).expect("fit");
    assert!((f.phi_deg - 30.0).abs() < 1e-9, "{f:?}");
    assert!((f.cohesion - 120.0).abs() < 1e-7, "{f:?}");
    assert!(f.phi_se_deg < 1e-9 && f.cohesion_se < 1e-6, "{f:?}");
    assert!((f.r2 - 1.0).abs() < 1e-12);

    // By hand: (1,1), (2,2), (3,2): slope 1/2, intercept 2/3, residual variance 1/6,
    // Sxx = 2, so the slope's standard error is sqrt(1/12).
    let f = shear::fit_yield_locus(&[(1.0, 1.0), (2.0, 2.0), (3.0, 2.0)]).expect("fit");
    assert!((f.slope - 0.5).abs() < 1e-12 && (f.cohesion - 2.0 / 3.0).abs() < 1e-12);
    assert!((f.slope_se - (1.0f64 / 12.0).sqrt()).abs() < 1e-12, "{f:?}");
    let phi_se = (1.0f64 / 12.0).sqrt() / 1.25;
    assert!((f.phi_se_deg - phi_se.to_degrees()).abs() < 1e-9);
    assert!((f.r2 - 0.75).abs() < 1e-12, "{f:?}");

    assert!(shear::fit_yield_locus(&exact[..2]).is_err());
    assert!(shear::fit_yield_locus(&[(1.0, 1.0); 3]).is_err());
}

#[test]
fn a_zero_or_negative_load_is_a_clear_error() {
    let spec = beads(&[]);
    for bad in [0.0, -500.0, f64::NAN] {
        let mut cfg = small(&spec);
        cfg.loads[1] = bad;
        match shear::run_with(&spec, &opts(), &cfg) {
            Err(Error::Invalid { field, allowed, .. }) => {
                assert_eq!(field, "shear.loads");
                assert!(allowed.contains("positive"), "{allowed}");
            }
            other => panic!("load {bad}: expected an error, got {other:?}"),
        }
    }
    let mut cfg = small(&spec);
    cfg.loads.truncate(2);
    assert!(matches!(
        shear::run_with(&spec, &opts(), &cfg),
        Err(Error::Invalid { .. })
    ));
    let cfg = small(&spec);
    let err = shear::shear_one(&spec, &opts(), &cfg, -1.0, 1000.0).map(|_| ());
    assert!(matches!(err, Err(Error::Invalid { .. })), "{err:?}");
}
