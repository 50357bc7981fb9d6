//! Plots and reports: PNG + SVG charts, stacked charts and particle side views.

pub mod plot;
pub mod report;
pub mod run_plots;
