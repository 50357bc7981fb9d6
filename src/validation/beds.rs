//! The two bed scenes of the validation suite that no calibration test builds: a box poured
//! full (`in.packing`) and a bed on a slowly tilted plate (`in.tilt`).
use super::RADIUS;
use crate::error::Result;
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion, Surface};
use crate::material::MaterialSpec;
use crate::procedures::{common, tuning::Tuning, volume::CONTACT_DESIGN_DEPTH};
use crate::sim::{GuardSettings, Injector, Pose, Region, SimSettings, Stop, Vector, World};

const D: f64 = 2.0 * RADIUS;

fn world(spec: &MaterialSpec, v_max: f64, layers: f64, reach: f32, tuning: &Tuning) -> World {
    let settings = SimSettings::for_scene(RADIUS, RADIUS, v_max, layers);
    let mut w = World::new(common::grain(spec), tuning.sim(settings, RADIUS, v_max));
    w.set_guard(GuardSettings {
        bounds: Some(([-reach; 3], [reach; 3])),
        ..GuardSettings::default()
    });
    w
}

/// `count` grains placed at random without overlap in `region` at once, falling at 0.5 m/s
/// (LIGGGHTS' `insert/pack`).
fn insert_pack(spec: &MaterialSpec, region: Region, count: usize, seed: u64) -> Injector {
    let sz = common::Sizes::of(spec);
    let m = sz.mean_mass(spec.particle.density);
    // Due within a step or two: the injector places what fits and the rest on the next step.
    Injector::new(
        region,
        1e3 * m * count as f64,
        (sz.r_min as f32, sz.r_max as f32),
        spec.particle.density as f32,
        Stop::Count(count),
        seed,
    )
    .velocity(Vector::new(0.0, 0.0, -0.5))
}

/// What the packing scene measured.
#[derive(Debug, Clone, Copy)]
pub struct Packing {
    /// Solid fraction of the sampling region (2 d from the walls, 2 d above the floor, 3 d
    /// under the surface).
    pub solid_fraction: f64,
    /// Mean of the 5 x 5 columns' top heights, m.
    pub surface_m: f64,
    /// Grains in the box.
    pub grains: usize,
    /// The contacts' overlap, where a bed's compliance shows.
    pub contacts: Overlaps,
}

/// `in.packing`: 2500 grains fall into a 15 d x 15 d box whose walls have the grains' own
/// friction, settle for 2 s, and the solid fraction is sampled inside; `tuning` turns demcal's
/// settings (`demcal validate --knob`).
pub fn packing(spec: &MaterialSpec, seed: u64, tuning: &Tuning) -> Result<Packing> {
    let half = 0.0375;
    // The contacts are designed as the volume test designs its box's, for its settled depth
    // (LIGGGHTS' surface: 49-54 mm, about 11 d), not for the 24 d cloud the grains start as:
    // the packing follows their compliance (docs/validation.md, "Validation against LIGGGHTS").
    let bed_layers = 11.0;
    let mut w = world(spec, 2.0, CONTACT_DESIGN_DEPTH * bed_layers, 0.3, tuning);
    let wall = common::grain_surface(spec);
    w.add_fixture(FixtureBuilder::new("box", wall).parts(shapes::open_box(
        2.0 * half as f32,
        2.0 * half as f32,
        0.14,
        D as f32,
    )))?;
    let region = Region {
        center: Vector::new(0.0, 0.0, 0.065),
        half: Vector::new(0.035, 0.035, 0.06),
    };
    w.add_injector(insert_pack(spec, region, 2500, seed));
    w.run_until(2.0)?;
    let grains: Vec<([f64; 3], f64)> = w
        .particles()
        .map(|p| {
            let c = p.position;
            ([c.x as f64, c.y as f64, c.z as f64], p.radius as f64)
        })
        .collect();
    // Surface: the mean over 5 x 5 columns 3 d wide of the highest grain top in each.
    let mut tops = [0.0f64; 25];
    for (c, r) in &grains {
        let col = |x: f64| (((x + half) / (3.0 * D)).floor() as isize).clamp(0, 4) as usize;
        let k = col(c[0]) * 5 + col(c[1]);
        tops[k] = tops[k].max(c[2] + r);
    }
    let surface_m = tops.iter().sum::<f64>() / 25.0;
    let inner = half - 2.0 * D;
    let lo = [-inner, -inner, 2.0 * D];
    let hi = [inner, inner, surface_m - 3.0 * D];
    Ok(Packing {
        solid_fraction: solid_fraction(&grains, lo, hi, RADIUS / 10.0),
        surface_m,
        grains: grains.len(),
        contacts: overlaps(&grains),
    })
}

/// How the spheres of a bed touch: the pairs that overlap, from their centres and radii alone
/// (as `post_packing.py` reads a LIGGGHTS dump).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overlaps {
    /// Overlapping pairs per sphere, each pair counted at both its spheres (the coordination
    /// number).
    pub per_grain: f64,
    /// Mean overlap of the overlapping pairs, as a share of the pair's mean radius.
    pub mean_over_radius: f64,
}

/// The overlapping pairs of `spheres` (centre, radius), found through a grid of cells as wide
/// as the largest diameter.
pub fn overlaps(spheres: &[([f64; 3], f64)]) -> Overlaps {
    let cell = 2.0 * spheres.iter().map(|s| s.1).fold(0.0, f64::max);
    let key = |c: &[f64; 3]| c.map(|x| (x / cell).floor() as i64);
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
    for (i, (c, _)) in spheres.iter().enumerate() {
        grid.entry(key(c)).or_default().push(i);
    }
    let (mut pairs, mut sum) = (0usize, 0.0);
    for (i, (a, ra)) in spheres.iter().enumerate() {
        let k = key(a);
        for d in 0..27i64 {
            let near = [k[0] + d / 9 - 1, k[1] + d / 3 % 3 - 1, k[2] + d % 3 - 1];
            for &j in grid.get(&near).into_iter().flatten().filter(|&&j| j > i) {
                let (b, rb) = &spheres[j];
                let overlap = ra + rb - (0..3).map(|n| (a[n] - b[n]).powi(2)).sum::<f64>().sqrt();
                if overlap > 0.0 {
                    pairs += 1;
                    sum += overlap / (0.5 * (ra + rb));
                }
            }
        }
    }
    Overlaps {
        per_grain: 2.0 * pairs as f64 / spheres.len().max(1) as f64,
        mean_over_radius: if pairs > 0 { sum / pairs as f64 } else { 0.0 },
    }
}

/// The share of the box `[lo, hi]` inside any of the spheres `(centre, radius)`, from a lattice
/// of spacing `h` (a sphere cut by the box counts its inside part; overlaps count once).
pub fn solid_fraction(spheres: &[([f64; 3], f64)], lo: [f64; 3], hi: [f64; 3], h: f64) -> f64 {
    let n: Vec<usize> = (0..3)
        .map(|k| ((hi[k] - lo[k]) / h).floor().max(0.0) as usize)
        .collect();
    let total = n[0] * n[1] * n[2];
    if total == 0 {
        return f64::NAN;
    }
    let mut inside = vec![false; total];
    // Lattice point (i, j, k) sits at lo + (index + 0.5) h.
    let index = |x: f64, k: usize| ((x - lo[k]) / h - 0.5).clamp(0.0, n[k] as f64 - 1.0);
    for (c, r) in spheres {
        let range = |k: usize| {
            let a = index(c[k] - r, k).floor() as usize;
            let b = index(c[k] + r, k).ceil() as usize;
            a..=b.min(n[k] - 1)
        };
        if (0..3).any(|k| c[k] + r < lo[k] || c[k] - r > hi[k]) {
            continue;
        }
        for i in range(0) {
            let dx = lo[0] + (i as f64 + 0.5) * h - c[0];
            for j in range(1) {
                let dy = lo[1] + (j as f64 + 0.5) * h - c[1];
                for k in range(2) {
                    let dz = lo[2] + (k as f64 + 0.5) * h - c[2];
                    if dx * dx + dy * dy + dz * dz <= r * r {
                        inside[(i * n[1] + j) * n[2] + k] = true;
                    }
                }
            }
        }
    }
    inside.iter().filter(|&&b| b).count() as f64 / total as f64
}

/// What the tilted-bed scene measured.
#[derive(Debug, Clone, Copy)]
pub struct Tilt {
    /// Tilt at which the grains' mean displacement down the plate passed half a diameter, deg
    /// (`None`: not by the end of the run).
    pub onset_deg: Option<f64>,
    /// Tilt at the end of the run, deg.
    pub max_tilt_deg: f64,
    /// Grains in the bed.
    pub grains: usize,
}

/// Tilting rate of `in.tilt`, deg/s.
pub const TILT_RATE_DEG: f64 = 1.0;

/// `in.tilt`: 800 grains (friction `spec`'s) settle on a plate of friction `plate_mu` and
/// rolling friction `plate_mur` between frictionless side walls 10 d apart and end walls 20 d
/// apart; the end walls go, the bed relaxes, and the plate tips at 1 deg/s until the mean
/// displacement passes 10 mm (or 40 deg). The onset: the mean displacement passes 0.5 d.
pub fn tilt(
    spec: &MaterialSpec,
    plate_mu: f64,
    plate_mur: f64,
    seed: u64,
    tuning: &Tuning,
) -> Result<Tilt> {
    let e = spec.particle.restitution as f32;
    let mut w = world(spec, 1.5, 4.0, 0.5, tuning);
    let plate_len = 0.25f32;
    let wall_h = 0.07f32;
    let smooth = Surface::new(0.0, 0.0, e);
    let plate = Surface::new(plate_mu as f32, plate_mur as f32, e);
    let t = D as f32;
    let sides = |y: f32| {
        shapes::cuboid(
            Vector::new(0.0, y, 0.5 * wall_h),
            Vector::new(plate_len, 0.5 * t, 0.5 * wall_h),
        )
    };
    let floor = w.add_fixture(FixtureBuilder::new("plate", plate).parts([shapes::cuboid(
        Vector::new(0.0, 0.0, -0.5 * t),
        Vector::new(plate_len, 0.025 + t, 0.5 * t),
    )]))?;
    let walls = w.add_fixture(
        FixtureBuilder::new("side walls", smooth)
            .parts([sides(-0.025 - 0.5 * t), sides(0.025 + 0.5 * t)]),
    )?;
    let end = |x: f32| {
        shapes::cuboid(
            Vector::new(x, 0.0, 0.5 * wall_h),
            Vector::new(0.5 * t, 0.025, 0.5 * wall_h),
        )
    };
    let (settle, relax) = (1.5, 2.0);
    // The end walls leave upwards in one step's time after the settling (frictionless).
    let lift = Motion::fixed().then(Curve::ramp(
        Vector::new(0.0, 0.0, 0.3),
        settle,
        settle + 0.01,
    ));
    w.add_fixture(
        FixtureBuilder::new("end walls", smooth)
            .parts([end(-0.05 - 0.5 * t), end(0.05 + 0.5 * t)])
            .motion(lift),
    )?;
    let region = Region {
        center: Vector::new(0.0, 0.0, 0.0315),
        half: Vector::new(0.0475, 0.0225, 0.0285),
    };
    w.add_injector(insert_pack(spec, region, 800, seed));
    w.run_until(relax)?;
    // Tip plate and side walls together about the y axis through the bed's centre; a rotation
    // about +y lowers the +x end, so downslope is +x.
    let rate = TILT_RATE_DEG.to_radians() as f32;
    let tip = Motion::fixed().then(Curve::rotate(
        Vector::Y,
        Vector::ZERO,
        rate,
        relax,
        f64::INFINITY,
    ));
    w.set_fixture_motion(floor, tip.clone());
    w.set_fixture_motion(walls, tip);
    let start: Vec<(crate::sim::ParticleId, f32)> =
        w.particles().map(|p| (p.id, p.position.x)).collect();
    let grains = start.len();
    let angle = |w: &World| (w.time() - relax) * TILT_RATE_DEG;
    let mut onset = None;
    loop {
        w.run_until(w.time() + 0.1 / TILT_RATE_DEG)?;
        // LIGGGHTS' plate is unbounded: a grain that rolled off this one's end has gone
        // further than any criterion, so it is removed and counts as a plate length.
        w.remove_particles_where(|p| p.position.z < -0.05);
        let inv = w.fixture_pose(floor).unwrap_or(Pose::IDENTITY).inverse();
        let moved = |(id, x0): &(crate::sim::ParticleId, f32)| {
            w.particle(*id)
                .map_or(plate_len, |p| (inv * p.position).x - x0) as f64
        };
        let mean = start.iter().map(moved).sum::<f64>() / grains.max(1) as f64;
        if onset.is_none() && mean > 0.5 * D {
            onset = Some(angle(&w));
        }
        if mean > 0.010 || angle(&w) >= 40.0 {
            break;
        }
    }
    Ok(Tilt {
        onset_deg: onset,
        max_tilt_deg: angle(&w),
        grains,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lattice_counts_a_sphere_inside_whole_a_cut_one_by_its_part_and_overlaps_once() {
        let (r, box_half) = (1.0f64, 2.0f64);
        let (lo, hi) = ([-box_half; 3], [box_half; 3]);
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let volume = (2.0 * box_half).powi(3);
        let whole = solid_fraction(&[([0.0; 3], r)], lo, hi, 0.02);
        assert!((whole / (sphere / volume) - 1.0).abs() < 0.01, "{whole}");
        // Centred on a face: half of it is inside.
        let cut = solid_fraction(&[([box_half, 0.0, 0.0], r)], lo, hi, 0.02);
        assert!((cut / (0.5 * sphere / volume) - 1.0).abs() < 0.02, "{cut}");
        // The same sphere twice is one sphere.
        let twice = solid_fraction(&[([0.0; 3], r), ([0.0; 3], r)], lo, hi, 0.02);
        assert_eq!(twice, whole);
    }

    #[test]
    fn overlaps_count_each_touching_pair_once_at_its_depth() {
        // A row of three unit spheres 1.98 apart (overlap 0.02 = 2 % of a radius) and one far
        // away: two pairs, four of their ends among four spheres.
        let row = [
            ([0.0, 0.0, 0.0], 1.0),
            ([1.98, 0.0, 0.0], 1.0),
            ([3.96, 0.0, 0.0], 1.0),
            ([0.0, 9.0, 0.0], 1.0),
        ];
        let o = overlaps(&row);
        assert!((o.per_grain - 1.0).abs() < 1e-12, "{o:?}");
        assert!((o.mean_over_radius - 0.02).abs() < 1e-9, "{o:?}");
        // Across a cell boundary (negative coordinates included) as within one.
        let shifted: Vec<_> = row.iter().map(|(c, r)| (c.map(|x| x - 2.5), *r)).collect();
        assert_eq!(overlaps(&shifted).per_grain, o.per_grain);
        assert_eq!(overlaps(&[]).per_grain, 0.0);
    }
}
