//! The one tracing subscriber of the program, on stderr.
//!
//! Level policy: `error` — a command failed; `warn` — something the user must
//! know about a result (an assumption of the paper stopped holding, a
//! breakdown, a handled fault); `info` — lifecycle (where the run folder is,
//! what is starting); `debug` — per-step detail; `trace` — every message.
//! `TWINLAYER_LOG` (an `EnvFilter` directive, e.g. `twinlayer=debug`)
//! overrides `-v`/`-q`. iceoryx2's own log is routed into the same
//! subscriber: its errors always, its warnings from `-v` on.

use std::io::IsTerminal as _;
use std::sync::atomic::{AtomicBool, Ordering};

use tracing_subscriber::EnvFilter;

static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether `-q` was given: commands print no tables.
pub fn is_quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// Sets whether commands print their tables (a command running another quietly).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Installs the subscriber: `verbose` raises the level, `quiet` shows errors only.
pub fn init(verbose: u8, quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
    let default = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn,twinlayer=info",
        (false, 1) => "info,twinlayer=debug",
        (false, _) => "debug,twinlayer=trace",
    };
    let filter = EnvFilter::try_from_env("TWINLAYER_LOG").unwrap_or_else(|_| EnvFilter::new(default));
    twinlayer_ipc::set_log_verbosity(if quiet { 0 } else { verbose });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .without_time()
        .try_init();
}
