//! `drillsim` binary: parses the command line and maps failures to exit statuses
//! (2: bad input, refused before any work; 1: a run that failed).

// `!(x > 0.0)` is used on purpose throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod cli;

use clap::Parser;

fn main() {
    // Behave like other Unix tools when the reader of stdout goes away (`drillsim static | head`):
    // end quietly instead of panicking on a broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    if let Err(e) = cli::main_with(args) {
        eprintln!("{:?}", e.report());
        std::process::exit(e.exit_code());
    }
}
