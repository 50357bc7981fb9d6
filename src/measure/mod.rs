//! Measurements taken from a finished simulation, independent of how the scene was built: the
//! pile-angle fit, the flat-top (plateau) check and heap completeness on a fixed base
//! ([`pile`]). Slide-onset detection still lives in `procedures::slide`, bulk density in
//! `procedures::volume`, the drum's surface angle in `procedures::drum`.
pub mod pile;

pub use pile::{fit_pile, heap_completeness, theil_sen, HeapCompleteness, PileFit, FLANK, SECTORS};
