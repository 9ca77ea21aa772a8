//! `tandem`: the desktop app (with no subcommand: the window) and its command line.

use clap::Parser;
use tandem::cli;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    ignore_file_size_signal();
    keep_freed_memory();
    runtime_dir();
    let args = cli::Cli::parse();
    if args.opens_window() {
        software_rasteriser_threads();
    } else {
        quiet_closed_pipe();
    }
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A file-size limit (`ulimit -f`) must stop a recording with an error naming the file, not
/// kill the process: ignore SIGXFSZ so the write returns EFBIG instead.
fn ignore_file_size_signal() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// A subcommand whose reader goes away (`tandem episodes DIR | head -1`) ends as every Unix
/// tool does, by SIGPIPE, instead of panicking in `println!`. Only the command line: the
/// window keeps the signal ignored, so a dropped spacenavd socket is an error, not a kill.
fn quiet_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Mesa's window-system code wants `XDG_RUNTIME_DIR` (a private folder) and prints an error
/// on every renderer start without one, also headless where it is not used: give it a
/// private folder of our own when the session has none, as a login session would.
fn runtime_dir() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        let usable = |dir: &std::path::Path| {
            std::fs::metadata(dir).is_ok_and(|m| {
                // SAFETY: getuid has no preconditions.
                m.is_dir()
                    && m.uid() == unsafe { libc::getuid() }
                    && m.permissions().mode() & 0o077 == 0
            })
        };
        if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| usable(std::path::Path::new(&d))) {
            return;
        }
        // SAFETY: getuid has no preconditions.
        let dir =
            std::env::temp_dir().join(format!("tandem-runtime-{}", unsafe { libc::getuid() }));
        let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
        if usable(&dir) {
            // SAFETY: at start-up, before any thread exists, so nothing reads the environment
            // at the same time.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
        }
    }
}

/// Camera frames (about 1 MB each, several per control step) are allocated and freed all the
/// time. glibc hands such blocks back to the kernel at once, and taking them again costs page
/// faults and zeroing on every thread of the process (window frame p99 about 0.8 ms longer).
/// Keep them: large blocks come from the heap and freed memory stays for reuse.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; called before any thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}

/// Mesa's software rasteriser (llvmpipe, lavapipe) runs one thread per core, and a window
/// frame waits for its slowest tile thread: when the session, camera or writer thread takes a
/// core, the frame stalls behind it. With twice as many rasteriser threads as cores the other
/// one carries on (frame p99 30 → 24 ms on 2 cores). An explicit `LP_NUM_THREADS` is kept, and
/// hardware drivers ignore the variable.
fn software_rasteriser_threads() {
    if std::env::var_os("LP_NUM_THREADS").is_some() {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // SAFETY: at start-up, before any thread exists, so nothing reads the environment at the
    // same time.
    unsafe {
        std::env::set_var("LP_NUM_THREADS", (2 * cores).min(16).to_string());
    }
}
