//! Particle injection: a box or plane region (or the cylinder or disc inscribed in it, see
//! [`Injector::round`]) that releases particles at a set mass flow rate.
//!
//! Radii are drawn uniformly in `[r_min, r_max]` (uniform in radius, not in volume: the
//! number-based distribution sieve curves are usually not, but it is the documented default of
//! LIGGGHTS' `radius uniform`). Positions are drawn uniformly in the region; a candidate that
//! overlaps a particle already present is redrawn (up to `attempts` times), and if the region is
//! full the particle waits for the next step, so the mass rate lags rather than overlaps appear.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::Vector;

/// Where particles appear: an axis-aligned box (a plane when one half extent is 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    /// Centre, m.
    pub center: Vector,
    /// Half extents, m (a plane region has `half.z = 0`).
    pub half: Vector,
}

/// When an injector stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stop {
    /// After releasing this much mass, kg.
    Mass(f64),
    /// After releasing this many particles.
    Count(usize),
}

/// A particle source.
#[derive(Clone, Debug)]
pub struct Injector {
    /// The region particles appear in.
    pub region: Region,
    /// Mass flow rate, kg/s.
    pub mass_rate: f64,
    /// Smallest and largest radius, m.
    pub radius: (f32, f32),
    /// Particle density, kg/m^3.
    pub density: f32,
    /// Initial velocity of every particle, m/s.
    pub velocity: Vector,
    /// When to stop.
    pub stop: Stop,
    /// Time the injection starts, s.
    pub start: f64,
    /// Placement attempts per particle per step.
    pub attempts: usize,
    /// Whether positions are drawn in the cylinder inscribed in the region (about z) instead
    /// of the whole box.
    pub round: bool,
    rng: ChaCha8Rng,
    released_mass: f64,
    released: usize,
    next_radius: Option<f32>,
}

/// A particle the injector wants placed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewParticle {
    /// Centre, m.
    pub position: Vector,
    /// Radius, m.
    pub radius: f32,
    /// Initial velocity, m/s.
    pub velocity: Vector,
}

impl Injector {
    /// An injector releasing `mass_rate` kg/s of particles with radii in `radius` into `region`.
    pub fn new(
        region: Region,
        mass_rate: f64,
        radius: (f32, f32),
        density: f32,
        stop: Stop,
        seed: u64,
    ) -> Self {
        Self {
            region,
            mass_rate,
            radius: (radius.0.min(radius.1), radius.0.max(radius.1)),
            density,
            velocity: Vector::ZERO,
            stop,
            start: 0.0,
            attempts: 40,
            round: false,
            rng: ChaCha8Rng::seed_from_u64(seed),
            released_mass: 0.0,
            released: 0,
            next_radius: None,
        }
    }

    /// Sets the initial velocity of released particles.
    #[must_use]
    pub fn velocity(mut self, v: Vector) -> Self {
        self.velocity = v;
        self
    }

    /// Draws positions in the cylinder (a disc for a plane region) inscribed in the region
    /// about the z axis: a round pour region or funnel outlet.
    #[must_use]
    pub fn round(mut self) -> Self {
        self.round = true;
        self
    }

    /// Sets the start time.
    #[must_use]
    pub fn start_at(mut self, t: f64) -> Self {
        self.start = t;
        self
    }

    /// Mass released so far, kg.
    pub fn released_mass(&self) -> f64 {
        self.released_mass
    }

    /// Number of particles released so far.
    pub fn released(&self) -> usize {
        self.released
    }

    /// Whether the stop condition has been reached.
    pub fn is_done(&self) -> bool {
        match self.stop {
            Stop::Mass(m) => self.released_mass >= m,
            Stop::Count(n) => self.released >= n,
        }
    }

    fn mass_of(&self, r: f32) -> f64 {
        self.density as f64 * 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3)
    }

    /// The particles due by time `t`, placed so they overlap neither `existing` (centre, radius)
    /// nor each other.
    pub fn release(&mut self, t: f64, existing: &[(Vector, f32)]) -> Vec<NewParticle> {
        let mut out: Vec<NewParticle> = Vec::new();
        if t < self.start {
            return out;
        }
        let due = self.mass_rate * (t - self.start);
        while !self.is_done() {
            let r = match self.next_radius {
                Some(r) => r,
                None => {
                    let (lo, hi) = self.radius;
                    let r = if hi > lo {
                        self.rng.gen_range(lo..=hi)
                    } else {
                        lo
                    };
                    self.next_radius = Some(r);
                    r
                }
            };
            let m = self.mass_of(r);
            // Release a particle once at least half its mass is due: the running error stays
            // within half a particle mass either way.
            if self.released_mass + 0.5 * m > due {
                break;
            }
            let Some(p) = self.place(r, existing, &out) else {
                break;
            };
            out.push(NewParticle {
                position: p,
                radius: r,
                velocity: self.velocity,
            });
            self.released_mass += m;
            self.released += 1;
            self.next_radius = None;
        }
        out
    }

    fn place(
        &mut self,
        r: f32,
        existing: &[(Vector, f32)],
        fresh: &[NewParticle],
    ) -> Option<Vector> {
        let h = self.region.half;
        // Keep the whole ball inside the region where the region is wide enough.
        let span = |half: f32| (half - r).max(0.0);
        for _ in 0..self.attempts {
            let mut d = Vector::ZERO;
            for (k, half) in [h.x, h.y, h.z].into_iter().enumerate() {
                let s = span(half);
                d[k] = if s > 0.0 {
                    self.rng.gen_range(-s..=s)
                } else {
                    0.0
                };
            }
            if self.round {
                // Uniform in the inscribed ellipse: the box's x and y draws are replaced.
                let (sx, sy) = (span(h.x), span(h.y));
                let rho = self.rng.gen::<f32>().sqrt();
                let phi = self.rng.gen::<f32>() * std::f32::consts::TAU;
                d.x = sx * rho * phi.cos();
                d.y = sy * rho * phi.sin();
            }
            let p = self.region.center + d;
            let clear = existing
                .iter()
                .all(|&(q, rq)| (p - q).length_squared() >= (r + rq) * (r + rq))
                && fresh
                    .iter()
                    .all(|f| (p - f.position).length_squared() >= (r + f.radius) * (r + f.radius));
            if clear {
                return Some(p);
            }
        }
        None
    }
}
