//! demcal: calibrate granular materials (DEM parameters) for the rapier3d physics engine.
//!
//! To use a calibrated material in your own rapier scene, start at [`scene`].
//!
//! Data flows one way (lower layers never import higher ones):
//!
//! ```text
//! scene        a calibrated material in a user's rapier scene: builders, exact pairs, rolling
//!              resistance (imports sim and material only; all a game needs)
//! bench, tradeoff, transfer
//!              studies: benchmarks, the speed-accuracy trade, the shift at other engines
//! validation   the LIGGGHTS reference scenes in demcal, side by side with the reference
//! report/      plots, markdown/HTML reports, calibrated-material output, a transfer's table
//! calibrate/   argmin problems and the sequential pipeline (Jensen, Fraser & Laird 2014)
//! procedures/  one file a test: volume, slide, repose (fixture + stage table + measurement)
//! measure/     pile-angle fit, flat-top check, heap completeness (slide onset, bulk density
//!              and the drum's angle are still measured inside their procedures)
//! sim/         the rapier world: contact properties, rolling resistance, injection, guard,
//!              the engine's settings
//! fixture/     kinematic fixtures (container, chute, cone, scraper) as descriptions sim
//!              builds, the spec's rigs (`[rig.repose]`) and motion curves
//! material, timestep, error
//! ```
#![deny(missing_docs)]
#![forbid(unsafe_code)]

#[cfg(feature = "cli")]
pub mod bench;
#[cfg(feature = "cli")]
pub mod calibrate;
pub mod cpu;
pub mod error;
pub mod fixture;
pub mod interrupt;
pub mod material;
pub mod measure;
#[cfg(feature = "cli")]
pub mod procedures;
#[cfg(feature = "cli")]
pub mod report;
pub mod scene;
pub mod sim;
pub mod timestep;
#[cfg(feature = "cli")]
pub mod tradeoff;
#[cfg(feature = "cli")]
pub mod transfer;
#[cfg(feature = "cli")]
pub mod validation;

pub use error::{Error, Result};
pub use material::MaterialSpec;
