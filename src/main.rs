//! `drillsim` binary: parses the command line and maps failures to exit statuses
//! (2: bad input, refused before any work; 1: a run that failed).

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::main_with(args) {
        eprintln!("{:?}", e.report());
        std::process::exit(e.exit_code());
    }
}
