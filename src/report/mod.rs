//! Plots and reports: PNG + SVG charts, stacked charts and particle side views.

pub mod plot;
pub mod report;
pub mod run_plots;
pub mod transfer;

pub use report::{write_outputs, CALIBRATED_FILE};
