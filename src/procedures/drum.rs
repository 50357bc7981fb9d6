//! Rotating drum: the dynamic angle of repose of a rotating bulk (paper's extension).
use super::{Measurement, RunOptions};
use crate::error::{Error, Result};
use crate::material::MaterialSpec;

/// Runs the test (being built).
pub fn run(_spec: &MaterialSpec, _opts: &RunOptions) -> Result<Measurement> {
    Err(Error::Setup("the drum test is being built".into()))
}
