//! Jenike shear cell (ASTM D6128): yield locus and internal friction angle (paper's extension).
use super::{Measurement, RunOptions};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;

/// Runs the test (being built).
pub fn run(_spec: &MaterialSpec, _opts: &RunOptions) -> Result<Measurement> {
    Err(Error::Setup("the shear test is being built".into()))
}
