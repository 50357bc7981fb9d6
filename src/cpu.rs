//! CPU time of the calling thread: the cost measure on a shared machine, where wall time of
//! identical runs scattered by 2x and CPU time did not.

/// CPU time the calling thread has used so far, s (Linux `schedstat`; `None` elsewhere).
pub fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Runs `f` and returns its result with the CPU seconds it took on this thread (wall seconds
/// where the thread's CPU time cannot be read).
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let (c0, w0) = (thread_cpu_s(), std::time::Instant::now());
    let out = f();
    let s = match (c0, thread_cpu_s()) {
        (Some(a), Some(b)) => b - a,
        _ => w0.elapsed().as_secs_f64(),
    };
    (out, s)
}
