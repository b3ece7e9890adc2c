//! Cooperative cancellation of a library call: the Python package's Ctrl-C.
//!
//! The CLI ends a run on SIGINT from its signal thread (`cli::signals`); a library call has no
//! such thread and must not exit the host process, so a caller that wants to stop a call in
//! flight sets [`request`] and the long loops (chunks read, georeferenced or gathered,
//! iterations) return [`crate::Error::Interrupted`] at their next [`check`]; a journaled call
//! then rolls its outputs back as any failed one does. One flag for the process: a request
//! stops every call in flight, and [`Scope`] clears it when a call starts and ends.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks the calls in flight to stop at their next [`check`].
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// `Err(Interrupted)` once a stop was asked for.
#[inline]
pub fn check() -> crate::Result<()> {
    if requested() {
        Err(crate::Error::Interrupted)
    } else {
        Ok(())
    }
}

/// Clears the flag for a new call, and again when dropped.
pub struct Scope;

impl Scope {
    pub fn new() -> Scope {
        REQUESTED.store(false, Ordering::SeqCst);
        Scope
    }
}

impl Default for Scope {
    fn default() -> Self {
        Scope::new()
    }
}

impl Drop for Scope {
    fn drop(&mut self) {
        REQUESTED.store(false, Ordering::SeqCst);
    }
}
