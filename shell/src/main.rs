//! The `dembpo` command line. Library errors are typed (thiserror); here, at the edge, they become
//! one-line messages (anyhow) and exit codes: 2 for bad input, 1 for anything else.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // An interruption is what the user asked for: said plainly, not as an error.
            let prefix = if cli::interruption(&err).is_some() {
                ""
            } else {
                "error: "
            };
            eprintln!("{prefix}{}", cli::one_line(&err));
            ExitCode::from(cli::exit_code(&err))
        }
    }
}
