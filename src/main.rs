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
    if matches!(
        cli.command,
        cli::Command::Optimize(_) | cli::Command::Experiment(_) | cli::Command::Compare(_)
    ) {
        on_interrupt_say_resume();
    }
    match commands::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", printable(&format!("{e:#}")));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Ctrl-C during a run: say how to continue, then end as an interrupted process does (status
/// 130). Every file is written atomically and results are published in one rename, so ending
/// at any instant leaves the last checkpoint and no half-written folder.
fn on_interrupt_say_resume() {
    #[cfg(unix)]
    {
        extern "C" fn handler(_: libc::c_int) {
            const MSG: &[u8] = b"\ninterrupted: rerun the same command with --resume to continue \
from the last checkpoint\n";
            // SAFETY: write(2) and _exit(2) are async-signal-safe; MSG is a static buffer.
            unsafe {
                libc::write(2, MSG.as_ptr().cast(), MSG.len());
                libc::_exit(130);
            }
        }
        // SAFETY: installs a handler that only calls async-signal-safe functions, before any
        // thread starts.
        unsafe {
            libc::signal(libc::SIGINT, handler as *const () as libc::sighandler_t);
        }
    }
}

/// An error message safe for a terminal: control characters (an ESC from a file's parameter
/// name, say) are shown escaped, and a run of more than 200 characters without a space (a
/// 4 MB token from a damaged file) is cut, saying how long it was.
fn printable(msg: &str) -> String {
    const LONGEST: usize = 200;
    let mut out = String::with_capacity(msg.len().min(4096));
    for (i, word) in msg.split(' ').enumerate() {
        if i > 0 {
            out.push(' ');
        }
        let chars = word.chars().count();
        for c in word.chars().take(LONGEST) {
            if c.is_control() && c != '\n' && c != '\t' {
                out.extend(c.escape_default());
            } else {
                out.push(c);
            }
        }
        if chars > LONGEST {
            out.push_str(&format!("… ({chars} characters)"));
        }
    }
    out
}
