//! `commnet`: the binary. Argument parsing and dispatch only; the work lives in the library.

mod cli;

use clap::{CommandFactory, FromArgMatches};
use cli::{Cli, Command};

fn main() -> anyhow::Result<()> {
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    // `reproduce` and `sweep` keep their records in docs/results/runs unless --dir says otherwise.
    let records = if matches.value_source("dir") == Some(clap::parser::ValueSource::DefaultValue) {
        std::path::PathBuf::from(cli::reproduce::DEFAULT_RECORDS)
    } else {
        cli.dir.clone()
    };
    match &cli.command {
        None => cli::commands::tui(&cli.dir, &cli::TuiArgs::default()),
        Some(Command::Tui(a)) => cli::commands::tui(&cli.dir, a),
        Some(Command::Train(a)) => cli::commands::train(&cli.dir, a),
        Some(Command::Eval(a)) => cli::commands::eval(&cli.dir, a),
        Some(Command::Runs) => cli::commands::runs(&cli.dir),
        Some(Command::Presets) => cli::commands::list_presets(),
        Some(Command::Bench(a)) => cli::bench::run(a),
        Some(Command::Play(a)) => cli::commands::play(&cli.dir, a),
        Some(Command::Analyze(a)) => cli::commands::analyze(&cli.dir, a),
        Some(Command::Reproduce(a)) => cli::reproduce::reproduce(&records, a),
        Some(Command::Sweep(a)) => cli::reproduce::sweep(&records, a),
        Some(Command::Export(a)) => cli::export::run(&cli.dir, a),
        Some(Command::Compare(a)) => cli::compare::run(&cli.dir, a),
    }
}
