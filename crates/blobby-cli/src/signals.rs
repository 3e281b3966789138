//! Signals: an interrupted run leaves no temporary file behind.
//!
//! SIGINT, SIGTERM and SIGHUP are taken by a thread that removes the temporary files of the
//! writes in progress ([`blobby::io::remove_temporary_files`]) and ends the process with the
//! usual status, 128 plus the signal's number. SIGXFSZ (a file-size limit reached) is caught
//! and ignored, so that the write fails with an error, and its temporary file is removed
//! like that of any other failed write (a full disk), instead of the process being killed
//! mid-write.

/// Installs the handlers, once per process. Only the binary calls it: a program embedding
/// `run` keeps its own signal handling.
pub fn install() {
    #[cfg(unix)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(unix::install);
    }
}

#[cfg(unix)]
mod unix {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM, SIGXFSZ};
    use signal_hook::iterator::Signals;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    pub(super) fn install() {
        // The flag is never read: registering a handler is what keeps SIGXFSZ from killing.
        let _ = signal_hook::flag::register(SIGXFSZ, Arc::new(AtomicBool::new(false)));
        let Ok(mut signals) = Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
            return;
        };
        let _ = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                if let Some(sig) = signals.forever().next() {
                    let name = match sig {
                        SIGINT => "interrupted",
                        SIGTERM => "terminated",
                        _ => "hung up",
                    };
                    // The files are removed, and the process ends, under the lock that
                    // creating a temporary file takes: none can appear in between.
                    blobby::io::remove_temporary_files_then(|_| {
                        say!("blobby: {name}; no output written");
                        std::process::exit(128 + sig)
                    });
                }
            });
    }
}
