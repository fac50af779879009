//! The `mocap-retarget` binary: parse the command line, validate it, run, exit.

mod cli;
mod commands;

use clap::Parser;

fn main() -> std::process::ExitCode {
    // Mesa's Vulkan drivers print "XDG_RUNTIME_DIR is invalid" when it is unset (headless
    // machines, CI). Give them the temp dir; this runs before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    // A closed stdout (`| head`) ends the program quietly, as it does for any Unix tool,
    // instead of every later `println!` panicking on EPIPE (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = cli::Cli::parse();
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
