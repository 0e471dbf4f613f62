//! `commnet`: the binary. Argument parsing and dispatch only; the work lives in the library.

mod cli;

use clap::Parser;
use cli::{Cli, Command};

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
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
    }
}
