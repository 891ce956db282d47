//! `bench`: the command-line interface of the harness.
use clap::Parser;
use std::process::ExitCode;

mod cli;
mod commands;

/// mimalloc keeps freed pages for reuse: the training loop allocates and frees large
/// tensors every step, which with the system allocator means mmap/munmap and page faults.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    /// mimalloc's `mi_option_set` (linked in by `libmimalloc-sys`).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}

/// `mi_option_purge_delay` in mimalloc v3's `mi_option_e` (libmimalloc-sys 0.1.49, pinned
/// by Cargo.lock; its `c_src/mimalloc/v3/include/mimalloc.h`).
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

/// Never hand freed pages back to the OS: a training step frees and reallocates the same
/// large buffers, and each purge made the next step fault and zero them again (measured
/// with `bench bench-bioslam`: a BioSLAM step 475 → 427 ms).
fn keep_freed_pages() {
    // SAFETY: sets a process-wide allocator option; takes plain integers and is safe to
    // call at any time (mimalloc reads the option each time it considers a purge).
    unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

fn main() -> ExitCode {
    keep_freed_pages();
    // A closed stdout (`bench status run | head -1`) ends the process quietly, as other
    // command-line tools do, instead of panicking in println!.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = cli::Cli::parse();
    match commands::dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
