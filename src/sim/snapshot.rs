//! Particle snapshots ParaView opens: legacy VTK polydata with a radius and velocity per point.
//!
//! In ParaView: open the `.vtk` files, apply the Glyph filter with a sphere, scale by `radius`.
use super::World;
use crate::error::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// Writes the particles of `world` to `path` as legacy ASCII VTK.
pub fn write_vtk(world: &World, path: &Path) -> Result<()> {
    let ps: Vec<_> = world.particles().collect();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# vtk DataFile Version 3.0\ndemcal particles t={:.4}s\nASCII\nDATASET POLYDATA",
        world.time()
    );
    let _ = writeln!(s, "POINTS {} float", ps.len());
    for p in &ps {
        let _ = writeln!(s, "{} {} {}", p.position.x, p.position.y, p.position.z);
    }
    let _ = writeln!(s, "VERTICES {} {}", ps.len(), 2 * ps.len());
    for i in 0..ps.len() {
        let _ = writeln!(s, "1 {i}");
    }
    let _ = writeln!(
        s,
        "POINT_DATA {}\nSCALARS radius float 1\nLOOKUP_TABLE default",
        ps.len()
    );
    for p in &ps {
        let _ = writeln!(s, "{}", p.radius);
    }
    let _ = writeln!(s, "VECTORS velocity float");
    for p in &ps {
        let _ = writeln!(s, "{} {} {}", p.velocity.x, p.velocity.y, p.velocity.z);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    std::fs::write(path, s).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}
