//! The `elocate` binary: parse the command line, dispatch to a command, print the error chain,
//! and exit with 0 (success), 1 (a failed check or a numerical failure) or 2 (bad input or usage).

mod cli;
mod commands;

use clap::Parser;

fn main() {
    let cli = cli::Cli::parse();
    let code = match commands::dispatch(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error}");
            let mut source = std::error::Error::source(&error);
            while let Some(cause) = source {
                eprintln!("  caused by: {cause}");
                source = cause.source();
            }
            error.exit_code()
        }
    };
    std::process::exit(code);
}
