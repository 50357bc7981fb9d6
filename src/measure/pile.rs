//! The angle of a conical heap from the tops of its grains.
//!
//! The tops `(x, y, z_top)` are binned by radius (one diameter a bin) and by azimuth
//! ([`SECTORS`] sectors); each cell keeps its highest grain. In each sector a Theil-Sen line is
//! fitted over the flank (the cells between [`FLANK`] of that sector's height), and the angle is
//! the mean over the sectors, the scatter their standard deviation. Two checks say when a heap
//! has no angle to give: its flat top ([`PileFit::plateau_radius`]) and, on a fixed base,
//! whether the heap grew out to the rim ([`heap_completeness`]).
use crate::error::{Error, Result};

/// Azimuthal sectors the angle is fitted in.
pub const SECTORS: usize = 8;
/// The flank: the part of each sector's profile between these fractions of the pile height.
pub const FLANK: (f64, f64) = (0.2, 0.8);

/// The fitted pile.
#[derive(Clone, Debug, PartialEq)]
pub struct PileFit {
    /// Mean flank angle over the sectors, deg.
    pub angle_deg: f64,
    /// Standard deviation over the sectors, deg.
    pub scatter_deg: f64,
    /// Pile height above the plate, m.
    pub height: f64,
    /// Height where the mean flank line meets the axis, m (`h = intercept - tan(angle) r`).
    pub intercept: f64,
    /// Radius of the flat top, m: the bins out from the axis whose median top (over the
    /// sectors) lies within one diameter of the highest median top.
    pub plateau_radius: f64,
    /// The highest grain top of each sector that has grains, m.
    pub sector_heights: Vec<f64>,
    /// The highest grain of every (sector, radial bin) cell as (radius, top height), for the
    /// profile plot.
    pub profile: Vec<(f64, f64)>,
}

impl PileFit {
    /// Radius where the mean flank line meets the base (`z = 0`), m.
    pub fn foot_radius(&self) -> f64 {
        let slope = self.angle_deg.to_radians().tan();
        if slope > 0.0 {
            self.intercept / slope
        } else {
            f64::INFINITY
        }
    }
}

/// Fits the angle of repose from the tops `(x, y, z_top)` of the particles of a pile centred on
/// the z axis, with bins one diameter `d` wide.
pub fn fit_pile(tops: &[(f64, f64, f64)], d: f64) -> Result<PileFit> {
    let r_max = tops.iter().map(|t| t.0.hypot(t.1)).fold(0.0, f64::max);
    let bins = (r_max / d).ceil() as usize + 1;
    let top = top_grid(tops, d, bins);
    let height = tops.iter().map(|t| t.2).fold(0.0, f64::max);
    let plateau_radius = plateau_radius(&top, d);
    let mut angles = Vec::new();
    let mut flank = Vec::new();
    let mut profile = Vec::new();
    let mut sector_heights = Vec::new();
    for row in &top {
        let pts: Vec<(f64, f64)> = row.iter().copied().filter(|p| p.1.is_finite()).collect();
        profile.extend(&pts);
        let h = pts.iter().map(|p| p.1).fold(0.0, f64::max);
        if !pts.is_empty() {
            sector_heights.push(h);
        }
        let sel: Vec<(f64, f64)> = pts
            .into_iter()
            .filter(|p| p.1 >= FLANK.0 * h && p.1 <= FLANK.1 * h)
            .collect();
        if sel.len() >= 3 {
            let slope = theil_sen(&sel);
            angles.push((-slope).atan().to_degrees());
            flank.extend(sel.iter().map(|&(r, z)| (r, z, slope)));
        }
    }
    if angles.len() < SECTORS / 2 {
        // A heap that spread to a layer or two has no flank to fit: its angle is the slope from
        // its top to its rim, a few degrees (what a free-rolling bulk does on a smooth plate).
        if height < 3.0 * d && r_max > 0.0 {
            let angle_deg = (height / r_max).atan().to_degrees();
            return Ok(PileFit {
                angle_deg,
                scatter_deg: 0.0,
                height,
                intercept: height,
                plateau_radius,
                sector_heights,
                profile,
            });
        }
        return Err(Error::Setup(format!(
            "no pile to fit: only {} of {SECTORS} sectors have a flank of 3 bins or more (pile {:.1} diameters high)",
            angles.len(),
            height / d
        )));
    }
    let n = angles.len() as f64;
    let mean = angles.iter().sum::<f64>() / n;
    let var = angles.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let slope = -mean.to_radians().tan();
    let mut icpt: Vec<f64> = flank.iter().map(|&(r, z, _)| z - slope * r).collect();
    icpt.sort_by(|a, b| a.total_cmp(b));
    let intercept = icpt.get(icpt.len() / 2).copied().unwrap_or(height);
    Ok(PileFit {
        angle_deg: mean,
        scatter_deg: var.sqrt(),
        height,
        intercept,
        plateau_radius,
        sector_heights,
        profile,
    })
}

/// The sector of a point, `0..SECTORS`.
fn sector(x: f64, y: f64) -> usize {
    (((y.atan2(x) + std::f64::consts::PI) / std::f64::consts::TAU * SECTORS as f64) as usize)
        .min(SECTORS - 1)
}

/// The highest grain per (sector, radial bin) as `(radius, height)`: at the grain's own radius,
/// not the bin's centre (the highest grain of a bin sits nearer its inner edge the more grains
/// the bin holds, which bent the profile by a few tenths of a degree); NaN where empty.
fn top_grid(tops: &[(f64, f64, f64)], d: f64, bins: usize) -> Vec<Vec<(f64, f64)>> {
    let mut top = vec![vec![(f64::NAN, f64::NAN); bins]; SECTORS];
    for &(x, y, z) in tops {
        let r = x.hypot(y);
        let bin = ((r / d) as usize).min(bins - 1);
        let cell = &mut top[sector(x, y)][bin];
        if cell.1.is_nan() || z > cell.1 {
            *cell = (r, z);
        }
    }
    top
}

/// Radius of the flat top: the run of bins from the axis whose median top over the sectors
/// stays within one diameter of the highest median top (empty bins end the run).
fn plateau_radius(top: &[Vec<(f64, f64)>], d: f64) -> f64 {
    let bins = top.first().map_or(0, Vec::len);
    let medians: Vec<f64> = (0..bins)
        .map(|b| {
            let mut col: Vec<f64> = top
                .iter()
                .map(|row| row[b].1)
                .filter(|z| z.is_finite())
                .collect();
            col.sort_by(|a, b| a.total_cmp(b));
            col.get(col.len() / 2).copied().unwrap_or(f64::NAN)
        })
        .collect();
    let peak = medians
        .iter()
        .copied()
        .filter(|z| z.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    let run = medians
        .iter()
        .take_while(|z| z.is_finite() && **z >= peak - d)
        .count();
    run as f64 * d
}

/// Whether a heap on a fixed base grew out to the base's rim: only then is its angle the
/// fixed-base angle of repose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeapCompleteness {
    /// Radius where the mean flank line meets the base, m.
    pub foot_radius: f64,
    /// Sectors with grains in the outermost two diameters of the base.
    pub edge_sectors: usize,
    /// Grains that left the base over its edge.
    pub spilled: usize,
    /// A heap (a sloped flank, its top at least two diameters above the rim) whose flank foot
    /// lies within two diameters of the edge (or beyond), with grains at the edge in at least
    /// three quarters of the sectors, and grains spilled over. A layer spread over the whole
    /// disc reaches the edge too, but is no heap.
    pub complete: bool,
}

/// Judges whether a heap fitted as `fit` from `tops` filled a base of radius `base_radius`
/// with a rim `rim_height` high (`d` the grain diameter, `spilled` the grains that fell off
/// the edge).
pub fn heap_completeness(
    fit: &PileFit,
    tops: &[(f64, f64, f64)],
    base_radius: f64,
    rim_height: f64,
    d: f64,
    spilled: usize,
) -> HeapCompleteness {
    let mut at_edge = [false; SECTORS];
    for &(x, y, _) in tops {
        let r = x.hypot(y);
        if r >= base_radius - 2.0 * d && r <= base_radius + 0.5 * d {
            at_edge[sector(x, y)] = true;
        }
    }
    let edge_sectors = at_edge.iter().filter(|&&b| b).count();
    let foot_radius = fit.foot_radius();
    let heap = fit.angle_deg > 1.0 && fit.height >= rim_height + 2.0 * d;
    let complete = heap
        && foot_radius >= base_radius - 2.0 * d
        && 4 * edge_sectors >= 3 * SECTORS
        && spilled > 0;
    HeapCompleteness {
        foot_radius,
        edge_sectors,
        spilled,
        complete,
    }
}

/// Theil-Sen slope: the median of the pairwise slopes (robust to a few stray bins).
pub fn theil_sen(pts: &[(f64, f64)]) -> f64 {
    let mut slopes = Vec::new();
    for (i, a) in pts.iter().enumerate() {
        for b in &pts[i + 1..] {
            if (b.0 - a.0).abs() > 1e-12 {
                slopes.push((b.1 - a.1) / (b.0 - a.0));
            }
        }
    }
    slopes.sort_by(|a, b| a.total_cmp(b));
    slopes.get(slopes.len() / 2).copied().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Grain tops on a cone of `angle_deg` and apex height `h` (d = 1) cut flat at `flat` and
    /// at the base radius `base`: about 1.2 grains per unit area, each top jittered by up to
    /// `noise` in height and half that sideways.
    fn cone(
        angle_deg: f64,
        h: f64,
        flat: f64,
        base: f64,
        noise: f64,
        seed: u64,
    ) -> Vec<(f64, f64, f64)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tan = angle_deg.to_radians().tan();
        let n = (1.2 * std::f64::consts::PI * base * base) as usize;
        let mut jitter = |a: f64| {
            if a > 0.0 {
                rng.gen_range(-a..a)
            } else {
                0.0
            }
        };
        let mut out = Vec::new();
        for _ in 0..n {
            let (u, v) = (jitter(1.0), jitter(1.0));
            let r = base * (0.5 * (u + 1.0)).sqrt();
            let phi = std::f64::consts::PI * v;
            let z = (h - r * tan).min(flat);
            if z <= 0.0 {
                continue;
            }
            let (x, y) = (
                r * phi.cos() + jitter(0.5 * noise),
                r * phi.sin() + jitter(0.5 * noise),
            );
            out.push((x, y, (z + jitter(noise)).max(0.5)));
        }
        out
    }

    #[test]
    fn recovers_a_clean_cone_within_a_fifth_of_a_degree() {
        for angle in [22.0f64, 30.0, 38.0] {
            let h = 20.0;
            let tops = cone(angle, h, h, h / angle.to_radians().tan(), 0.0, 1);
            let fit = fit_pile(&tops, 1.0).expect("fit");
            assert!(
                (fit.angle_deg - angle).abs() < 0.2,
                "{angle}: {}",
                fit.angle_deg
            );
        }
    }

    #[test]
    fn recovers_a_noisy_cone_within_a_fifth_of_a_degree() {
        for (angle, seed) in [(25.0f64, 2), (32.0, 3)] {
            let h = 20.0;
            let tops = cone(angle, h, h, h / angle.to_radians().tan(), 0.3, seed);
            let fit = fit_pile(&tops, 1.0).expect("fit");
            assert!(
                (fit.angle_deg - angle).abs() < 0.2,
                "{angle}: {}",
                fit.angle_deg
            );
        }
    }

    #[test]
    fn a_flat_top_does_not_bias_the_flank_but_is_measured() {
        let (angle, h) = (28.0f64, 22.0);
        let tan = angle.to_radians().tan();
        // Cut 6 diameters out from the axis: a plateau 12 d wide.
        let flat = h - 6.0 * tan;
        let tops = cone(angle, h, flat, h / tan, 0.3, 4);
        let fit = fit_pile(&tops, 1.0).expect("fit");
        assert!((fit.angle_deg - angle).abs() < 0.2, "{}", fit.angle_deg);
        assert!(
            (5.0..=8.0).contains(&fit.plateau_radius),
            "{}",
            fit.plateau_radius
        );
        // A sharp cone's top is a bin or two, not a plateau.
        let sharp = fit_pile(&cone(angle, h, h, h / tan, 0.3, 4), 1.0).expect("fit");
        assert!(sharp.plateau_radius <= 3.0, "{}", sharp.plateau_radius);
    }

    #[test]
    fn a_heap_short_of_the_rim_is_incomplete() {
        let (angle, base) = (30.0f64, 30.0);
        let tan = angle.to_radians().tan();
        // Full: the cone meets the base beyond the edge, grains cut at the edge, some spilled.
        let full = cone(angle, base * tan + 1.0, 1e9, base, 0.3, 5);
        let fit = fit_pile(&full, 1.0).expect("fit");
        let c = heap_completeness(&fit, &full, base, 0.0, 1.0, 12);
        assert!(c.complete, "{c:?}");
        // Nothing spilled: not proven complete.
        assert!(!heap_completeness(&fit, &full, base, 0.0, 1.0, 0).complete);
        // Half-grown: the foot is at 18 d on a 30 d base.
        let part = cone(angle, 18.0 * tan, 1e9, 18.0, 0.3, 6);
        let fit = fit_pile(&part, 1.0).expect("fit");
        let c = heap_completeness(&fit, &part, base, 0.0, 1.0, 3);
        assert!(!c.complete, "{c:?}");
        assert!((c.foot_radius - 18.0).abs() < 2.0, "{c:?}");
        assert_eq!(c.edge_sectors, 0);
        // A layer two grains deep over the whole disc reaches the edge but is no heap.
        let layer: Vec<_> = cone(0.0, 1.5, 1e9, base, 0.3, 7);
        let fit = fit_pile(&layer, 1.0).expect("fit");
        let c = heap_completeness(&fit, &layer, base, 0.0, 1.0, 40);
        assert!(!c.complete, "{c:?} {fit:?}");
        assert_eq!(c.edge_sectors, SECTORS);
        // Nor is a heap whose top is barely above a high rim.
        let low = heap_completeness(
            &fit_pile(&full, 1.0).expect("fit"),
            &full,
            base,
            17.0,
            1.0,
            12,
        );
        assert!(!low.complete, "{low:?}");
    }

    #[test]
    fn theil_sen_ignores_an_outlier() {
        let mut pts: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 2.0 - 0.5 * i as f64)).collect();
        pts[3].1 = 100.0;
        assert!((theil_sen(&pts) + 0.5).abs() < 1e-9);
    }
}
