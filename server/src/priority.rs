//! Scheduling priority of the data plane: the threads that carry telemetry
//! (the agent link's sessions, the ingest writer) run at a lower priority
//! than the threads that serve the HTTP API, so an operator's e-stop
//! request is scheduled ahead of a flood of batches when the cores are
//! busy (see `docs/safety.md`, "E-stop latency").
//!
//! On Linux a thread's nice value is its own (`setpriority` on its thread
//! id); raising it needs no privilege. Elsewhere this does nothing.

/// How much lower than the API's threads the data plane runs (nice steps;
/// each step is about 1.25× less CPU share under contention).
pub const DATA_PLANE_NICE: i32 = 5;

/// The data plane's nice steps: [`DATA_PLANE_NICE`], or
/// `AROS_DATA_PLANE_NICE` (0 to 19; 0 keeps every thread equal).
pub fn data_plane_nice() -> i32 {
    std::env::var("AROS_DATA_PLANE_NICE").ok().and_then(|v| v.trim().parse().ok()).filter(|n| (0..=19).contains(n)).unwrap_or(DATA_PLANE_NICE)
}

/// Lowers the calling thread's priority by `steps` nice steps. Best
/// effort: a refusal leaves the thread as it was.
pub fn lower_this_thread(steps: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: `gettid` has no preconditions; `getpriority`/`setpriority`
    // on the caller's own thread id only read and set its nice value.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        *libc::__errno_location() = 0;
        let now = libc::getpriority(libc::PRIO_PROCESS, tid);
        if now == -1 && *libc::__errno_location() != 0 {
            return;
        }
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid, (now + steps).min(19));
    }
    #[cfg(not(target_os = "linux"))]
    let _ = steps;
}

/// The calling thread's nice value (Linux; 0 elsewhere).
pub fn this_thread_nice() -> i32 {
    #[cfg(target_os = "linux")]
    // SAFETY: as in `lower_this_thread`.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::getpriority(libc::PRIO_PROCESS, tid)
    }
    #[cfg(not(target_os = "linux"))]
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_os = "linux")]
    fn a_lowered_thread_runs_below_its_parent() {
        let parent = this_thread_nice();
        let child = std::thread::spawn(|| {
            lower_this_thread(DATA_PLANE_NICE);
            this_thread_nice()
        })
        .join()
        .unwrap();
        assert_eq!(child, (parent + DATA_PLANE_NICE).min(19));
        assert_eq!(this_thread_nice(), parent, "only the calling thread is lowered");
    }
}
