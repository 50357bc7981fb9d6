//! CPU time of the simulating thread: the cost measure on a shared machine, where wall time of
//! identical runs scattered by 2x and CPU time did not.
//!
//! Built with `--features parallel`, rapier steps a world on a pool of threads, and the thread
//! that calls `step` does only part of the work: the measure is then the whole process's CPU
//! time, which is a simulation's own only while it runs alone (`demcal run`, `demcal bench`;
//! not the seeds of a calibration step, which share the process).

/// CPU time the calling thread has used so far, s (Linux `schedstat`; `None` elsewhere).
pub fn thread_cpu_s() -> Option<f64> {
    schedstat_s("/proc/thread-self/schedstat")
}

/// CPU time every thread of this process has used so far, ended ones included, s (Linux
/// `/proc/self/stat`, user + system, in clock ticks of 10 ms; `None` elsewhere).
pub fn process_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name may hold spaces: the fields that follow it are after the last ')'.
    let fields: Vec<&str> = text.rsplit_once(')')?.1.split_whitespace().collect();
    // utime and stime are the 14th and 15th fields; the state, the 3rd, is first here.
    let ticks = |i: usize| fields.get(i)?.parse::<f64>().ok();
    // USER_HZ: 100 on every Linux platform (the kernel's ABI for these fields).
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

fn schedstat_s(path: impl AsRef<std::path::Path>) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// The cost clock: the calling thread's CPU time, or the process's where rapier runs its own
/// threads (module docs).
fn cost_clock_s() -> Option<f64> {
    if cfg!(feature = "parallel") {
        process_cpu_s()
    } else {
        thread_cpu_s()
    }
}

/// Runs `f` and returns its result with the CPU seconds it took on this thread (wall seconds
/// where the thread's CPU time cannot be read).
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let (c0, w0) = (cost_clock_s(), std::time::Instant::now());
    let out = f();
    let s = match (c0, cost_clock_s()) {
        (Some(a), Some(b)) => b - a,
        _ => w0.elapsed().as_secs_f64(),
    };
    (out, s)
}

/// The CPU of work that ran `own` seconds on the calling thread's cost clock and handed parts
/// to worker threads that reported `workers` seconds of their own. A worker's thread clock is
/// invisible to the caller's (a shear cell's four loads read 0.004 s on the thread that waited
/// for them), but the caller may have run some parts itself (a rayon worker steals its own
/// jobs), so the larger of the two. The process clock of `--features parallel` already counts
/// every thread, and the workers' overlapping readings of it would count them again.
pub fn with_workers(own: f64, workers: f64) -> f64 {
    if cfg!(feature = "parallel") {
        own
    } else {
        own.max(workers)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_process_clock_counts_every_thread_ended_ones_too() {
        // Each spins until its own thread has used 0.2 s of CPU, however busy the machine.
        let spin = || {
            let Some(t0) = thread_cpu_s() else { return };
            while thread_cpu_s().is_some_and(|t| t - t0 < 0.2) {
                std::hint::black_box(0u64);
            }
        };
        let (Some(p0), Some(t0)) = (process_cpu_s(), thread_cpu_s()) else {
            return; // not Linux: nothing to read
        };
        std::thread::spawn(spin).join().expect("worker");
        spin();
        let (p, t) = (process_cpu_s().unwrap() - p0, thread_cpu_s().unwrap() - t0);
        // The worker's 0.2 s count after it ended, at the clock's 10 ms resolution.
        assert!(t >= 0.2 && p >= t + 0.2 - 0.03, "thread {t}, process {p}");
    }
}
