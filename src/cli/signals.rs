//! SIGINT, SIGTERM and SIGHUP end a run without leaving anything behind: a thread waits for them
//! (they are blocked in every other thread) and, holding the temporaries' lock so that no
//! rename happens meanwhile, removes every temporary file, rolls the run's outputs back and
//! exits with 128 + the signal (130, 143, 129), saying "interrupted".

/// Blocks SIGINT, SIGTERM and SIGHUP and starts the waiting thread; call before any other thread
/// starts, so that every thread inherits the mask.
#[cfg(unix)]
pub fn install() {
    // SAFETY: plain libc calls on a local, initialised signal set.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::sigaddset(&mut set, libc::SIGHUP);
        if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
            return;
        }
        set
    };
    let waiter = std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            loop {
                let mut sig = 0;
                // SAFETY: `set` is initialised; `sig` receives the signal number.
                if unsafe { libc::sigwait(&set, &mut sig) } == 0 {
                    let _held = crate::io::temps::interrupted();
                    eprintln!("interrupted");
                    // SAFETY: ends the process at once: no atexit handler (PROJ's, say) runs
                    // while other threads still work.
                    unsafe { libc::_exit(128 + sig) };
                }
            }
        });
    if waiter.is_err() {
        // No thread: let the signals kill the process as before rather than be ignored.
        // SAFETY: as above.
        unsafe {
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
        }
    }
}

#[cfg(not(unix))]
pub fn install() {}
