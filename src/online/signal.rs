//! SIGINT / SIGTERM as a flag the runner polls: the handler only stores to an atomic
//! (async-signal-safe), the runner finishes the frame in hand, flushes its outputs,
//! prints the summary and returns normally (exit status 0).

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by the handler on SIGINT or SIGTERM.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM (once per process; later calls
/// re-install the same handler). Returns the flag the runner polls.
pub fn install() -> &'static AtomicBool {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: `on_signal` only stores to an atomic, which is async-signal-safe;
    // `signal` with a valid handler pointer has no other precondition.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    &STOP
}

/// The flag without installing anything (never set unless [`install`] was called).
pub fn flag() -> &'static AtomicBool {
    &STOP
}
