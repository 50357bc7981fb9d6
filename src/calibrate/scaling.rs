//! A calibration's wall time against the number of task slots (nodes x cores a node), from the
//! batches it ran.
//!
//! The stages limit how far a calibration spreads: a point's seeds run at once, but a point
//! waits for the one before it (its parameter comes from that one's measurement), and a point's
//! extra seeds wait for its first ones (the batch sizes come from their scatter). So a
//! calibration is a sequence of batches; each takes the time its tasks need on the slots
//! (longest first, each on the slot free first) plus the executor's dispatch latency. Beyond the
//! largest batch, more slots change nothing. Replayed from the log ([`super::Calibration::batches`]
//! holds every batch, resumed ones too), this is the calibration's own wall time, not a guess.
use serde::Serialize;

/// Wall seconds of `batches` (each the CPU seconds of its simulations) on `slots` task slots,
/// with `latency_s` of dispatch a batch.
pub fn wall_time(batches: &[Vec<f64>], slots: usize, latency_s: f64) -> f64 {
    batches
        .iter()
        .map(|b| makespan(b, slots.max(1)) + latency_s)
        .sum()
}

/// How long `tasks` take on `slots` slots, longest first, each on the slot free first.
fn makespan(tasks: &[f64], slots: usize) -> f64 {
    let mut sorted = tasks.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let mut free = vec![0.0f64; slots.min(sorted.len()).max(1)];
    for t in sorted {
        let first = free
            .iter_mut()
            .min_by(|a, b| a.total_cmp(b))
            .expect("at least one slot");
        *first += t;
    }
    free.into_iter().fold(0.0, f64::max)
}

/// One line of the scaling table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalingRow {
    /// Task slots (nodes x cores a node).
    pub slots: usize,
    /// Wall seconds with no dispatch cost (this machine's cores).
    pub wall_s: f64,
    /// Wall seconds with `latency_s` a batch (a Slurm array).
    pub wall_slurm_s: f64,
}

/// The slot counts of the table.
pub const SLOTS: [usize; 8] = [1, 2, 4, 8, 16, 32, 64, 128];

/// Dispatch latency of one Slurm array assumed by the table, s: measured on the one-node
/// cluster of `ci/slurm/` (`ci/slurm/dispatch.sh`: 14 arrays in 0.98 s each); a busy site's
/// queue adds its own wait.
pub const SLURM_LATENCY_S: f64 = 1.0;

/// The scaling table of `batches` over [`SLOTS`], up to the first count that holds the
/// largest batch at once (more change nothing).
pub fn table(batches: &[Vec<f64>]) -> Vec<ScalingRow> {
    let widest = batches.iter().map(Vec::len).max().unwrap_or(1);
    let mut rows = Vec::new();
    for slots in SLOTS {
        rows.push(ScalingRow {
            slots,
            wall_s: wall_time(batches, slots, 0.0),
            wall_slurm_s: wall_time(batches, slots, SLURM_LATENCY_S),
        });
        if slots >= widest {
            break;
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sequence_of_batches_stops_gaining_at_its_widest_batch() {
        // A point alone, then four seeds, then eight (what a noise-aware point asks for).
        let batches = vec![vec![10.0], vec![10.0; 4], vec![10.0; 8]];
        assert_eq!(wall_time(&batches, 1, 0.0), 130.0);
        assert_eq!(wall_time(&batches, 2, 0.0), 10.0 + 20.0 + 40.0);
        assert_eq!(wall_time(&batches, 8, 0.0), 30.0);
        assert_eq!(wall_time(&batches, 64, 0.0), 30.0);
        assert_eq!(wall_time(&batches, 8, 1.5), 34.5);
        let rows = table(&batches);
        assert_eq!(rows.last().map(|r| r.slots), Some(8));
        // Longest first: 7 + 5 on one slot would be worse than 7 | 5 + 4.
        assert_eq!(makespan(&[4.0, 7.0, 5.0], 2), 9.0);
    }
}
