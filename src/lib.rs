//! demcal: calibrate granular materials (DEM parameters) for the rapier3d physics engine.
//!
//! Data flows one way (lower layers never import higher ones):
//!
//! ```text
//! report/      plots, markdown/HTML reports, calibrated-material output
//! calibrate/   argmin problems and the sequential pipeline (Jensen, Fraser & Laird 2014)
//! procedures/  one file a test: volume, slide, repose (fixture + stage table + measurement)
//! measure/     pile-angle fit, slide-onset detection, bulk density
//! fixture/     kinematic fixtures (container, chute, cone, scraper) and motion curves
//! sim/         the rapier world: contact properties, rolling resistance, injection, guard
//! material, timestep, error
//! ```
#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod bench;
pub mod calibrate;
pub mod cpu;
pub mod error;
pub mod fixture;
pub mod material;
pub mod procedures;
pub mod report;
pub mod sim;
pub mod timestep;
pub mod tradeoff;

pub use error::{Error, Result};
pub use material::MaterialSpec;
pub use sim::rolling::RollingResistance;
