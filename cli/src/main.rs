//! The `twinlayer` binary: parses the command line, sets up logging, runs the
//! command, and maps its outcome to an exit code (see the README).

use std::process::ExitCode;

use clap::Parser;
use twinlayer::cli::Cli;

fn main() -> ExitCode {
    let cli = Cli::parse();
    twinlayer::logging::init(cli.verbose, cli.quiet);
    match twinlayer::run(cli) {
        Ok(code) => code.into(),
        Err(err) => {
            eprintln!("error: {err:#}");
            twinlayer::exit_code_of(&err).into()
        }
    }
}
