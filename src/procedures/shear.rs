//! Jenike shear cell (ASTM D6128): the yield locus and the internal friction angle (an extension
//! the paper names).
//!
//! The cell is the standard's three parts, scaled to the particle by the sizing rules instead of
//! the standard's 95 mm: a cylindrical **base** (a cup), a **ring** of the same inner diameter
//! standing on it with a gap of [`GAP_DIAMETERS`] (too narrow for a grain), and a **lid** that
//! rests on the bulk inside the ring. Walls are solid cuboid staves ([`shapes::cylinder_wall`]);
//! they are thicker than the shear travel, so a grain can neither fall out past the base's rim
//! nor rise past the ring's lower edge while the ring is displaced. Inner diameter and the two
//! heights are given in mean particle diameters by [`cell_size`] (10 across, 3 + 3 high at the
//! quick preset: above the 8-diameter minimum of the sizing rules, but far fewer diameters than
//! the standard's 95 mm cell spans for the powders it is made for; treat the quick preset's
//! numbers as a fast estimate: two seeds gave 31.4 and 30.1 deg for 5 mm glass beads).
//!
//! Load control: the lid is a dynamic body ([`World::add_loaded_lid`]) that can move only
//! vertically, with no weight of its own, pressed by a constant force = normal stress x cell
//! area (force control, as in the standard's weights on the hanger). Horizontally it follows the
//! ring. The ring is displaced at constant speed (displacement control, the [`Curve::ramp`] the
//! lid follows too); vertically it floats like the standard's ring, weightless (a downward force
//! of [`RING_LOAD`] x the lid's, zero by default). A ring fixed in height let wall friction press
//! extra load onto the shear plane (the normal stress doubled in a trial); a ring held down hard
//! pinched grains between its lower edge and the bulk below. Lid and ring do not collide with
//! each other. Either way the normal stress is measured on the plane, not assumed.
//!
//! Measurement: the base is fixed, so the force the grains exert on it is what crosses the shear
//! plane (plus the weight of the grains below the plane): the shear force is its horizontal
//! component along the travel, the normal force on the plane its vertical component minus the
//! weight of the grains whose centres lie below the plane (so the normal stress is measured, wall
//! friction in the ring included, not assumed). Forces come from the contact impulses (summed
//! over the substeps) divided by the step. Stresses are forces over the cell's nominal area (the
//! same area for both, so their ratio is exact). The steady shear stress is the mean over the
//! last [`STEADY_FRACTION`] of the travel; the same window gives the normal stress. Each normal
//! load runs in its own world (in parallel) from the same seed, and the yield locus
//! `tau = c + sigma tan(phi)` is fitted by least squares ([`fit_yield_locus`]): `value` is `phi`,
//! `scatter` its standard error from the fit, and `extra` holds the cohesion (`cohesion_pa`,
//! `cohesion_se_pa`), `tan_phi`, the fit's `r2`, `cell_diameter_m` and the per-load `points`
//! (applied and measured normal stress, steady and peak shear stress, Pa). `particles` is the
//! largest count of one cell, `sim_s` the simulated time summed over the loads.
//!
//! Each load is consolidated at its own stress and then sheared to a steady state, so the locus
//! is the locus of steady (critical-state) shear, not a Jenike instantaneous yield locus at one
//! preshear consolidation; for a dry cohesionless bulk they share the friction angle's meaning
//! (the standard's effective angle of friction) and the cohesion should be about zero.
//!
//! | stage         | standard (s) | quick (s)  |
//! |---------------|--------------|------------|
//! | injection     | 0 - 2        | 0 - 0.4    |
//! | settling      | 2 - 3        | 0.4 - 0.65 |
//! | consolidation | 3 - 4.5      | 0.65 - 0.95 |
//! | shear         | 4.5 - end    | 0.95 - end |
//!
//! Between settling and consolidation the bulk is levelled at the ring's top (grains reaching
//! above it are removed, like the standard's scraping) and the lid is placed on it. The load is
//! ramped up over the first [`LOAD_RAMP_S`] of consolidation; the shear stage lasts
//! travel / speed ([`shear_motion`]). Settling and consolidation end early once the bulk is at
//! rest.
//!
//! Default normal stresses ([`default_loads`]) are the overburden of 5 to 20 particle layers
//! (quick) or 10 to 40 (standard), so the contact stiffness (designed by
//! [`crate::sim::SimSettings::for_scene`] for the deepest load) keeps overlaps small at every load.
//!
//! For the plots the trace holds one series per load named `"shear force @ <sigma> Pa"` (shear
//! displacement in m, shear force in N), a series `"yield locus"` of `(sigma, tau)` points in Pa,
//! and the fitted line in `fit` (endpoints `(sigma, tau)` in Pa, not metres as for the pile).
use super::common::{self, stage, Sizes, Stage};
use super::{Cost, Fidelity, FitLine, Measurement, RunOptions, TestKind, Trace};
use crate::error::{Error, Result};
use crate::fixture::{shapes, Curve, FixtureBuilder, Motion, Part};
use crate::material::MaterialSpec;
use crate::sim::engine::Design;
use crate::sim::{FixtureId, GuardSettings, Pose, Region, Vector, World};
use rayon::prelude::*;
use std::time::Instant;

/// Gap between the base's rim and the ring, in mean diameters (narrower than any grain).
pub const GAP_DIAMETERS: f64 = 0.1;
/// Radial clearance between the lid and the ring, in mean diameters (narrower than a grain,
/// wider than rapier's prediction distance so the lid never touches the ring).
pub const LID_CLEARANCE_DIAMETERS: f64 = 0.2;
/// The part of the travel (its end) over which the steady shear stress is averaged.
pub const STEADY_FRACTION: f64 = 0.5;
/// Time over which the normal load is ramped up at the start of consolidation, s.
pub const LOAD_RAMP_S: f64 = 0.1;
/// The downward force on the floating ring, as a fraction of the lid's force. Zero: in trials
/// 1.0 pinched grains under the ring's edge (overlaps above a radius in a 10-diameter cell) and
/// 0.25 gave erratic loci.
pub const RING_LOAD: f64 = 0.0;
/// Number of staves of each cylindrical wall.
pub const STAVES: u32 = 24;

/// The stage table of a preset (times in s; the shear stage runs until the travel is done).
pub fn stages(f: Fidelity) -> [Stage; 4] {
    match f {
        Fidelity::Quick => [
            stage("injection", 0.0, 0.4),
            stage("settling", 0.4, 0.65),
            stage("consolidation", 0.65, 0.95),
            stage("shear", 0.95, f64::INFINITY),
        ],
        Fidelity::Standard | Fidelity::Precise => [
            stage("injection", 0.0, 2.0),
            stage("settling", 2.0, 3.0),
            stage("consolidation", 3.0, 4.5),
            stage("shear", 4.5, f64::INFINITY),
        ],
    }
}

/// Cell geometry in mean particle diameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellSize {
    /// Inner diameter of base and ring.
    pub diameter: f64,
    /// Inner depth of the base (below the shear plane).
    pub base_height: f64,
    /// Height of the ring (above the shear plane).
    pub ring_height: f64,
}

/// The cell of a preset, in mean particle diameters.
pub fn cell_size(f: Fidelity) -> CellSize {
    let (diameter, base_height, ring_height) =
        common::pick(f, ((10.0, 3.0, 3.0), (16.0, 5.0, 5.0), (20.0, 6.0, 6.0)));
    CellSize {
        diameter,
        base_height,
        ring_height,
    }
}

/// Shear travel and speed of a preset, in mean diameters and diameters per second.
///
/// The speed keeps the shear slow: with a shear zone about three diameters thick the inertial
/// number `I = gamma_dot d / sqrt(sigma / rho)` is about 0.01 at the quick preset's smallest
/// load (5 mm glass beads, 3 d/s, 370 Pa) and below 0.005 at the standard preset's loads and
/// speed (quasi-static flow is `I < 1e-3`; the friction rises only slowly with `I` up to 0.01).
pub fn shear_motion(f: Fidelity) -> (f64, f64) {
    common::pick(f, ((1.5, 3.0), (1.5, 1.5), (2.0, 1.0)))
}

/// The default normal stresses of a preset, Pa: the overburden of 5, 10, 15 and 20 layers of
/// the spec's particles at a solid fraction of 0.6 (quick), of 10, 20, 30 and 40 layers
/// otherwise. The deepest load sets the contact stiffness and so the substeps: the quick
/// preset's lighter loads halve its cost.
pub fn default_loads(spec: &MaterialSpec, f: Fidelity) -> Vec<f64> {
    let layer = 0.6 * spec.particle.density * 9.81 * Sizes::of(spec).d;
    let step = common::pick(f, (5.0, 10.0, 10.0));
    (1..=4).map(|k| k as f64 * step * layer).collect()
}

/// What to run: the normal stresses and the cell's scale.
#[derive(Clone, Debug, PartialEq)]
pub struct ShearConfig {
    /// Normal stresses applied by the lid, Pa (at least three, each positive).
    pub loads: Vec<f64>,
    /// Cell geometry in mean diameters.
    pub cell: CellSize,
    /// Shear travel in mean diameters.
    pub travel: f64,
    /// Shear speed in mean diameters per second.
    pub speed: f64,
}

impl ShearConfig {
    /// The preset's cell and motion with the [`default_loads`].
    pub fn preset(spec: &MaterialSpec, f: Fidelity) -> Self {
        let (travel, speed) = shear_motion(f);
        Self {
            loads: default_loads(spec, f),
            cell: cell_size(f),
            travel,
            speed,
        }
    }

    /// Checks the loads and the scale; the error names the offending field.
    pub fn validate(&self) -> Result<()> {
        if self.loads.len() < 3 {
            return Err(Error::Invalid {
                field: "shear.loads".into(),
                value: format!("{:?}", self.loads),
                allowed: "at least three normal stresses (a line through two points has no \
                          standard error)"
                    .into(),
            });
        }
        if let Some(bad) = self.loads.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
            return Err(Error::Invalid {
                field: "shear.loads".into(),
                value: bad.to_string(),
                allowed: "every normal stress must be a positive, finite number of Pa".into(),
            });
        }
        let c = &self.cell;
        let checks = [
            ("shear.cell.diameter", c.diameter, 8.0),
            ("shear.cell.base_height", c.base_height, 2.0),
            ("shear.cell.ring_height", c.ring_height, 2.0),
            ("shear.travel", self.travel, 0.2),
            ("shear.speed", self.speed, 1e-3),
        ];
        for (field, v, min) in checks {
            if !(v.is_finite() && v >= min) {
                return Err(Error::Invalid {
                    field: field.into(),
                    value: v.to_string(),
                    allowed: format!("at least {min} (in mean particle diameters)"),
                });
            }
        }
        if self.travel > 0.5 * c.diameter {
            return Err(Error::Invalid {
                field: "shear.travel".into(),
                value: self.travel.to_string(),
                allowed: "at most half the cell diameter".into(),
            });
        }
        Ok(())
    }
}

/// The result of shearing at one normal load.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadPoint {
    /// Normal stress the lid applied, Pa.
    pub applied: f64,
    /// Normal stress measured on the shear plane over the steady window, Pa.
    pub sigma: f64,
    /// Steady shear stress, Pa.
    pub tau: f64,
    /// Largest shear stress over the travel (binned), Pa.
    pub peak_tau: f64,
    /// Standard deviation of the binned shear stress over the steady window, Pa.
    pub tau_sd: f64,
    /// Shear force against displacement `(m, N)`, averaged in bins of a few steps.
    pub curve: Vec<(f64, f64)>,
    /// Particles in the cell.
    pub particles: usize,
    /// Simulated time, s.
    pub sim_s: f64,
    /// Warnings of this run.
    pub warnings: Vec<String>,
    /// What this load's world cost (its CPU set by [`run_with`], which times each load on the
    /// thread that ran it).
    pub cost: Cost,
}

/// A least-squares yield locus `tau = cohesion + sigma tan(phi)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocusFit {
    /// Intercept, Pa.
    pub cohesion: f64,
    /// Standard error of the intercept, Pa.
    pub cohesion_se: f64,
    /// Slope `tan(phi)`.
    pub slope: f64,
    /// Standard error of the slope.
    pub slope_se: f64,
    /// Internal friction angle, deg.
    pub phi_deg: f64,
    /// Standard error of the angle, deg (`slope_se / (1 + slope^2)`).
    pub phi_se_deg: f64,
    /// Coefficient of determination.
    pub r2: f64,
}

/// Fits `tau = c + sigma tan(phi)` to `(sigma, tau)` points by least squares, with standard
/// errors from the residuals (`n - 2` degrees of freedom). Needs three points with distinct
/// normal stresses.
pub fn fit_yield_locus(points: &[(f64, f64)]) -> Result<LocusFit> {
    let n = points.len();
    let bad = |why: &str| Error::Invalid {
        field: "yield locus points".into(),
        value: format!("{points:?}"),
        allowed: why.into(),
    };
    if n < 3 {
        return Err(bad("at least three (sigma, tau) points"));
    }
    if points
        .iter()
        .any(|(s, t)| !(s.is_finite() && t.is_finite()))
    {
        return Err(bad("finite stresses"));
    }
    let nf = n as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = points.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 1e-12 * (mx * mx).max(1e-300) * nf {
        return Err(bad("distinct normal stresses"));
    }
    let slope = sxy / sxx;
    let cohesion = my - slope * mx;
    let ssr: f64 = points
        .iter()
        .map(|p| (p.1 - cohesion - slope * p.0).powi(2))
        .sum();
    let s2 = ssr / (nf - 2.0);
    let slope_se = (s2 / sxx).sqrt();
    let cohesion_se = (s2 * (1.0 / nf + mx * mx / sxx)).sqrt();
    let r2 = if syy > 0.0 { 1.0 - ssr / syy } else { 1.0 };
    Ok(LocusFit {
        cohesion,
        cohesion_se,
        slope,
        slope_se,
        phi_deg: slope.atan().to_degrees(),
        phi_se_deg: (slope_se / (1.0 + slope * slope)).to_degrees(),
        r2,
    })
}

/// Runs the shear test at the preset's loads; returns the internal friction angle, deg.
pub fn run(spec: &MaterialSpec, opts: &RunOptions) -> Result<Measurement> {
    let mut cfg = ShearConfig::preset(spec, opts.fidelity);
    // The size knob widens the cell (more grains) at the same depths and loads.
    cfg.cell.diameter *= opts.tuning.size;
    run_with(spec, opts, &cfg)
}

/// Runs the shear test with an explicit configuration (loads, cell, travel).
pub fn run_with(spec: &MaterialSpec, opts: &RunOptions, cfg: &ShearConfig) -> Result<Measurement> {
    let started = Instant::now();
    cfg.validate()?;
    let sz = Sizes::of(spec);
    let mut warnings = Vec::new();
    common::check_opening(
        &mut warnings,
        "cell diameter",
        cfg.cell.diameter * sz.d,
        sz.d,
    );
    let max_load = cfg.loads.iter().copied().fold(0.0, f64::max);
    let results: Vec<Result<(LoadPoint, Option<World>)>> = cfg
        .loads
        .par_iter()
        .map(|&load| {
            let keep = load == max_load;
            let (run, cpu_s) = crate::cpu::timed(|| shear_one(spec, opts, cfg, load, max_load));
            run.map(|(mut p, w)| {
                p.cost.cpu_s = cpu_s;
                (p, keep.then_some(w))
            })
        })
        .collect();
    let mut points = Vec::new();
    let mut world = None;
    for r in results {
        let (p, w) = r?;
        if w.is_some() {
            world = w;
        }
        warnings.extend(p.warnings.iter().cloned());
        points.push(p);
    }
    let world = world.ok_or_else(|| Error::Setup("no shear run finished".into()))?;
    let locus: Vec<(f64, f64)> = points.iter().map(|p| (p.sigma, p.tau)).collect();
    let fit = fit_yield_locus(&locus)?;
    if fit.cohesion.abs() > 0.1 * max_load {
        warnings.push(format!(
            "cohesion {:.0} Pa is more than 10 % of the largest normal stress: the locus is not \
             a line through the origin",
            fit.cohesion
        ));
    }
    for p in &points {
        if p.peak_tau > 1.5 * p.tau {
            warnings.push(format!(
                "at {:.0} Pa the shear stress fell from a peak of {:.0} Pa to {:.0} Pa: the \
                 steady state may not be reached within the travel",
                p.applied, p.peak_tau, p.tau
            ));
        }
    }

    let mut trace = Trace::default();
    for p in &points {
        trace.series.push((
            format!("shear force @ {:.0} Pa", p.applied),
            p.curve.clone(),
        ));
    }
    trace.series.push(("yield locus".into(), locus.clone()));
    let s_hi = 1.1 * locus.iter().map(|p| p.0).fold(0.0, f64::max);
    trace.fit = Some(FitLine {
        a: (0.0, fit.cohesion),
        b: (s_hi, fit.cohesion + fit.slope * s_hi),
        label: format!(
            "phi = {:.1} +- {:.1} deg, c = {:.0} Pa",
            fit.phi_deg, fit.phi_se_deg, fit.cohesion
        ),
    });
    trace.side_view = common::side_slab(&world, sz.d);
    trace.outlines = outlines(&world, cfg, sz.d);

    let mut m = common::measurement(
        TestKind::Shear,
        fit.phi_deg,
        fit.phi_se_deg,
        &world,
        started,
        opts,
        warnings,
        trace,
    );
    m.sim_s = points.iter().map(|p| p.sim_s).sum();
    // Every load's world, not only the one kept for the plots.
    m.cost = points.iter().fold(Cost::default(), |a, p| a + p.cost);
    m.particles = points.iter().map(|p| p.particles).max().unwrap_or(0);
    let json_points: Vec<serde_json::Value> = points
        .iter()
        .map(|p| {
            serde_json::json!({
                "applied_pa": p.applied,
                "sigma_pa": p.sigma,
                "tau_pa": p.tau,
                "peak_tau_pa": p.peak_tau,
                "tau_sd_pa": p.tau_sd,
                "particles": p.particles,
            })
        })
        .collect();
    let extra = [
        ("cohesion_pa", serde_json::json!(fit.cohesion)),
        ("cohesion_se_pa", serde_json::json!(fit.cohesion_se)),
        ("tan_phi", serde_json::json!(fit.slope)),
        ("r2", serde_json::json!(fit.r2)),
        (
            "cell_diameter_m",
            serde_json::json!(cfg.cell.diameter * sz.d),
        ),
        ("points", serde_json::Value::Array(json_points)),
    ];
    for (k, v) in extra {
        m.extra.insert(k.to_string(), v);
    }
    Ok(m)
}

/// Fixture outlines of the side view (slab y = 0): base and ring, at the end of the travel.
fn outlines(world: &World, cfg: &ShearConfig, d: f64) -> Vec<(String, Vec<(f64, f64)>)> {
    let r = 0.5 * cfg.cell.diameter * d;
    let hb = cfg.cell.base_height * d;
    let z0 = hb + GAP_DIAMETERS * d;
    let z1 = z0 + cfg.cell.ring_height * d;
    let s = cfg.travel * d;
    let mut out = vec![
        (
            "base".to_string(),
            vec![(-r, hb), (-r, 0.0), (r, 0.0), (r, hb)],
        ),
        ("ring (left)".to_string(), vec![(s - r, z0), (s - r, z1)]),
        ("ring (right)".to_string(), vec![(s + r, z0), (s + r, z1)]),
    ];
    let lid = crate::sim::FixtureId(2);
    if let (Some("lid"), Some(lid)) = (world.fixture_name(lid), world.fixture_pose(lid)) {
        let z = lid.translation.z as f64;
        let rl = r - LID_CLEARANCE_DIAMETERS * d;
        out.push(("lid".to_string(), vec![(s - rl, z), (s + rl, z)]));
    }
    out
}

/// The cell's dimensions for grains of mean diameter `d`, m (and its area, m^2).
#[derive(Clone, Copy, Debug)]
struct Cell {
    d: f64,
    r_cell: f64,
    /// Height of the base, and of the gap between base and ring.
    hb: f64,
    gap: f64,
    z_ring: f64,
    z_top: f64,
    /// How far the ring and lid travel.
    travel: f64,
    area: f64,
    /// Mass of the ring and of the lid: about one layer of grains, heavy enough for stiff
    /// contacts with the base, light enough for the solver (a much heavier body sinks into
    /// light grains).
    plate_mass: f32,
}

impl Cell {
    fn of(spec: &MaterialSpec, cfg: &ShearConfig) -> Self {
        let sz = Sizes::of(spec);
        let d = sz.d;
        let r_cell = 0.5 * cfg.cell.diameter * d;
        let hb = cfg.cell.base_height * d;
        let gap = GAP_DIAMETERS * d;
        let z_ring = hb + gap;
        let area = std::f64::consts::PI * r_cell * r_cell;
        Self {
            d,
            r_cell,
            hb,
            gap,
            z_ring,
            z_top: z_ring + cfg.cell.ring_height * d,
            travel: cfg.travel * d,
            area,
            plate_mass: (0.6 * area / (d * d) * sz.mean_mass(spec.particle.density)) as f32,
        }
    }
}

/// The world of one cell: the base and the floating ring, contacts designed for the deepest
/// overburden of the locus (`max_load`, Pa). Returns the world, the base and the ring.
fn build_cell(
    spec: &MaterialSpec,
    opts: &RunOptions,
    cfg: &ShearConfig,
    cell: &Cell,
    max_load: f64,
) -> Result<(World, FixtureId, FixtureId)> {
    let d = cell.d;
    let wall = cell.travel + d;
    // Contacts designed for the deepest overburden: the largest load as layers of bulk.
    let layer = 0.6 * spec.particle.density * 9.81 * d;
    let layers = max_load / layer + cfg.cell.base_height + cfg.cell.ring_height;
    let drop = cell.z_top + 3.0 * d;
    let v_max = (2.0 * 9.81 * drop).sqrt() + 0.3;
    let settings = common::settings(spec, opts, Design { v_max, layers });
    let mut world = World::new(common::grain(spec), settings);
    let reach = (cell.r_cell + wall + 10.0 * d) as f32;
    world.set_guard(GuardSettings {
        bounds: Some((
            [-reach, -reach, -(5.0 * d) as f32],
            [reach, reach, (drop + 10.0 * d) as f32],
        )),
        ..GuardSettings::default()
    });
    let walls = common::grain_surface(spec);
    let (rc, t) = (cell.r_cell as f32, wall as f32);
    let mut base_parts = shapes::cylinder_wall(rc, 0.0, cell.hb as f32, t, STAVES);
    let plate = rc + t;
    base_parts.push(shapes::cuboid(
        Vector::new(0.0, 0.0, -0.5 * d as f32),
        Vector::new(plate, plate, 0.5 * d as f32),
    ));
    let base = world.add_fixture(FixtureBuilder::new("base", walls).parts(base_parts))?;
    // The ring floats like the standard's: free to move vertically, pressed down by
    // RING_LOAD x the lid's force once the lid is on (see the module doc).
    let ring_parts = shapes::cylinder_wall(rc, cell.z_ring as f32, cell.z_top as f32, t, STAVES);
    let ring = world.add_loaded_lid(
        FixtureBuilder::new("ring", walls).parts(ring_parts),
        Vector::ZERO,
        cell.plate_mass,
    )?;
    Ok((world, base, ring))
}

/// Fills the cell from above, lets it settle and levels it at the ring's top; returns the
/// bulk's surface height, m.
fn fill(
    world: &mut World,
    spec: &MaterialSpec,
    opts: &RunOptions,
    cell: &Cell,
    load: f64,
    v_rest: f32,
    warnings: &mut Vec<String>,
) -> Result<f64> {
    let table = stages(opts.fidelity);
    let sz = Sizes::of(spec);
    let (d, r_cell, z_top) = (cell.d, cell.r_cell, cell.z_top);
    // Injection: about a diameter's layer more than a loose packing (0.58) fills, released
    // above the ring. More would heap up to the release plane and keep the injector going.
    let inj = common::find(&table, "injection");
    let mass = 0.58 * cell.area * (z_top + d) * spec.particle.density;
    let half = (r_cell / std::f64::consts::SQRT_2 - sz.r_max) as f32;
    let region = Region {
        center: Vector::new(0.0, 0.0, (z_top + 2.0 * d) as f32),
        half: Vector::new(half, half, 0.0),
    };
    world.add_injector(
        common::injector(spec, &sz, region, inj, mass, opts.seed)
            .velocity(Vector::new(0.0, 0.0, -0.3)),
    );
    common::dump(world, opts, TestKind::Shear, "start")?;
    // Grains that spill over the ring's top while filling leave the scene.
    let spilled = |w: &mut World| {
        w.remove_particles_where(|p| {
            (p.position.x.hypot(p.position.y) as f64) > r_cell + 0.5 * d
                && (p.position.z as f64) < z_top
        })
    };
    while world.time() + 0.5 * world.dt() < inj.end {
        world.run_until((world.time() + 0.02).min(inj.end))?;
        spilled(world);
    }
    let settle = common::find(&table, "settling");
    while world.time() < settle.end && !common::settled(world, v_rest) {
        world.run_until(world.time() + 0.02)?;
        spilled(world);
    }
    // Level at the ring's top: nothing more falls in; remove every grain reaching above the
    // top, and any outside the cell.
    if world.injecting() {
        warnings.push(format!(
            "load {load:.0} Pa: the injector had not released its mass when the settling ended"
        ));
    }
    world.clear_injectors();
    world.remove_particles_where(|p| {
        let z = p.position.z as f64;
        let rad = (p.position.x.hypot(p.position.y)) as f64;
        z + p.radius as f64 > z_top || rad > r_cell + d
    });
    common::dump(world, opts, TestKind::Shear, "levelled")?;
    let surface = world
        .particles()
        .map(|p| (p.position.z + p.radius) as f64)
        .fold(0.0, f64::max);
    if surface < cell.z_ring + d {
        return Err(Error::Setup(format!(
            "the shear cell did not fill: the bulk reaches {:.1} diameters, the shear plane is \
             at {:.1}",
            surface / d,
            cell.z_ring / d
        )));
    }
    Ok(surface)
}

/// Puts the lid just on the bulk's `surface` and ramps it (and the ring, by [`RING_LOAD`]) up to
/// `load` (Pa); consolidates until the bulk rests. Returns the lid.
#[allow(clippy::too_many_arguments)]
fn consolidate(
    world: &mut World,
    spec: &MaterialSpec,
    opts: &RunOptions,
    cell: &Cell,
    ring: FixtureId,
    surface: f64,
    load: f64,
    v_rest: f32,
) -> Result<FixtureId> {
    let d = cell.d;
    let cons = common::find(&stages(opts.fidelity), "consolidation");
    let t_cons = world.time();
    let lid_r = (cell.r_cell - LID_CLEARANCE_DIAMETERS * d) as f32;
    let force = load * cell.area;
    let lid = world.add_loaded_lid(
        FixtureBuilder::new("lid", common::grain_surface(spec))
            .part(Part::Cylinder {
                half_height: 0.5 * d as f32,
                radius: lid_r,
                pose: Pose::translation(0.0, 0.0, 0.5 * d as f32),
            })
            .pose(Pose::translation(0.0, 0.0, (surface + 0.02 * d) as f32)),
        Vector::ZERO,
        cell.plate_mass,
    )?;
    let ramp_steps = 10;
    for k in 1..=ramp_steps {
        let f = force * k as f64 / ramp_steps as f64;
        world.set_lid_force(lid, Vector::new(0.0, 0.0, -f as f32));
        world.set_lid_force(ring, Vector::new(0.0, 0.0, -(RING_LOAD * f) as f32));
        world.run_until(t_cons + LOAD_RAMP_S * k as f64 / ramp_steps as f64)?;
    }
    let cons_end = t_cons + (cons.end - cons.start);
    let t_min = t_cons + 2.0 * LOAD_RAMP_S;
    while world.time() < cons_end && (world.time() < t_min || !common::settled(world, v_rest)) {
        world.run_until(world.time() + 0.05)?;
    }
    common::dump(world, opts, TestKind::Shear, "consolidated")?;
    Ok(lid)
}

/// Ring and lid travel together at constant speed; returns, every step, (displacement m, shear
/// force on the base N, normal force on the shear plane N: the base's load less the weight of
/// the grains below the plane).
fn shear(
    world: &mut World,
    cfg: &ShearConfig,
    cell: &Cell,
    (base, ring, lid): (FixtureId, FixtureId, FixtureId),
) -> Result<Vec<(f64, f64, f64)>> {
    let t0 = world.time();
    let duration = cfg.travel / cfg.speed;
    let motion = Motion::fixed().then(Curve::ramp(
        Vector::new(cell.travel as f32, 0.0, 0.0),
        t0,
        t0 + duration,
    ));
    world.set_fixture_motion(ring, motion.clone());
    world.set_fixture_motion(lid, motion);
    let g = 9.81;
    let z_plane = cell.hb + 0.5 * cell.gap;
    let mut samples = Vec::new();
    while world.time() + 0.5 * world.dt() < t0 + duration {
        world.step()?;
        let f = world.fixture_contact_force(base);
        let below: f64 = world
            .particles()
            .filter(|p| (p.position.z as f64) < z_plane)
            .map(|p| p.mass as f64 * g)
            .sum();
        let s = cell.travel * ((world.time() - t0) / duration).clamp(0.0, 1.0);
        samples.push((s, f.x as f64, -(f.z as f64) - below));
    }
    Ok(samples)
}

/// The shear curve in bins of 1/40 of the `travel` (the per-step force is noisy), as
/// (displacement, shear N, normal N).
fn binned(samples: &[(f64, f64, f64)], travel: f64) -> Vec<(f64, f64, f64)> {
    let bins = 40usize;
    let mut binned = Vec::new();
    for b in 0..bins {
        let (lo, hi) = (
            travel * b as f64 / bins as f64,
            travel * (b + 1) as f64 / bins as f64,
        );
        let inside: Vec<&(f64, f64, f64)> = samples
            .iter()
            .filter(|s| s.0 > lo && s.0 <= hi + 1e-12)
            .collect();
        if inside.is_empty() {
            continue;
        }
        let k = inside.len() as f64;
        binned.push((
            0.5 * (lo + hi),
            inside.iter().map(|s| s.1).sum::<f64>() / k,
            inside.iter().map(|s| s.2).sum::<f64>() / k,
        ));
    }
    binned
}

/// Fills, consolidates at `load` (Pa) and shears one cell; returns the point and the world.
/// `max_load` sets the contact stiffness, identical for every load of a locus.
pub fn shear_one(
    spec: &MaterialSpec,
    opts: &RunOptions,
    cfg: &ShearConfig,
    load: f64,
    max_load: f64,
) -> Result<(LoadPoint, World)> {
    if !(load.is_finite() && load > 0.0) {
        return Err(Error::Invalid {
            field: "shear.loads".into(),
            value: load.to_string(),
            allowed: "a positive, finite normal stress in Pa".into(),
        });
    }
    let cell = Cell::of(spec, cfg);
    let (mut world, base, ring) = build_cell(spec, opts, cfg, &cell, max_load.max(load))?;
    let v_rest = common::settle_speed(cell.d) * opts.tuning.settle as f32;
    let mut warnings = Vec::new();
    let surface = fill(&mut world, spec, opts, &cell, load, v_rest, &mut warnings)?;
    let lid = consolidate(&mut world, spec, opts, &cell, ring, surface, load, v_rest)?;
    let samples = shear(&mut world, cfg, &cell, (base, ring, lid))?;
    common::dump(&world, opts, TestKind::Shear, "sheared")?;

    let binned = binned(&samples, cell.travel);
    let steady: Vec<&(f64, f64, f64)> = binned
        .iter()
        .filter(|b| b.0 >= (1.0 - STEADY_FRACTION) * cell.travel)
        .collect();
    if steady.is_empty() {
        return Err(Error::Setup("the shear travel produced no samples".into()));
    }
    let (k, area) = (steady.len() as f64, cell.area);
    let tau = steady.iter().map(|b| b.1).sum::<f64>() / k / area;
    let sigma = steady.iter().map(|b| b.2).sum::<f64>() / k / area;
    let tau_sd = (steady
        .iter()
        .map(|b| (b.1 / area - tau).powi(2))
        .sum::<f64>()
        / k)
        .sqrt();
    let peak_tau = binned.iter().map(|b| b.1).fold(f64::MIN, f64::max) / area;
    let point = LoadPoint {
        applied: load,
        sigma,
        tau,
        peak_tau,
        tau_sd,
        curve: binned.iter().map(|b| (b.0, b.1)).collect(),
        particles: world.particle_count(),
        sim_s: world.time(),
        warnings,
        cost: Cost::of(&world),
    };
    Ok((point, world))
}
