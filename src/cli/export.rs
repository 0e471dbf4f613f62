//! `commnet export RUN... --format csv|jsonl|marl-eval|tensorboard`: runs' histories for other
//! tools (the formats are described in `src/repro/export/`).

use super::out;
use anyhow::{Context, Result, bail};
use commnet::repro::export::{self, RunHistory, marl_eval, tensorboard};
use commnet::runs::RunDir;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One row per run and epoch, a column per metric.
    Csv,
    /// One JSON object per epoch and per evaluation.
    Jsonl,
    /// marl-eval's env -> task -> algorithm -> run -> step_k JSON.
    MarlEval,
    /// TensorBoard event files, one folder per run under --out.
    Tensorboard,
}

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// Run ids under --dir, or paths to run folders.
    #[arg(required = true)]
    pub runs: Vec<String>,
    #[arg(long, value_enum)]
    pub format: Format,
    /// The file (a folder for tensorboard) to write; standard output otherwise.
    #[arg(long, value_name = "PATH")]
    pub out: Option<PathBuf>,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
}

fn write(path: &Path, bytes: &[u8], force: bool) -> Result<()> {
    commnet::runs::check_output_path(path, force).map_err(|e| match e {
        commnet::runs::RunError::AlreadyExists { .. } => {
            anyhow::anyhow!("{e}; --force replaces it")
        }
        e => e.into(),
    })?;
    commnet::runs::atomic_write(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

pub fn run(dir: &Path, a: &ExportArgs) -> Result<()> {
    let runs: Vec<RunHistory> = a
        .runs
        .iter()
        .map(|r| {
            let run = RunDir::resolve(dir, r).with_context(|| format!("cannot open run `{r}`"))?;
            RunHistory::read(&run).with_context(|| format!("cannot read run `{r}`"))
        })
        .collect::<Result<_>>()?;
    let text = match a.format {
        Format::Csv => export::to_csv(&runs),
        Format::Jsonl => export::to_jsonl(&runs),
        Format::MarlEval => {
            let mut s = serde_json::to_string_pretty(&marl_eval::to_marl_eval(&runs))?;
            s.push('\n');
            s
        }
        Format::Tensorboard => {
            let Some(base) = &a.out else {
                bail!(
                    "--format tensorboard writes a folder of event files: give it with --out DIR"
                );
            };
            for (r, name) in runs.iter().zip(&a.runs) {
                let run = RunDir::resolve(dir, name)?;
                let end = run.read_status()?.map_or(0, |s| s.updated_unix);
                let (bytes, start) = tensorboard::event_file(r, end);
                let folder = base.join(&r.id);
                std::fs::create_dir_all(&folder)
                    .with_context(|| format!("cannot create {}", folder.display()))?;
                let path = folder.join(tensorboard::file_name(start));
                write(&path, &bytes, a.force)?;
                outln!(
                    "wrote {} ({} epochs, {} evaluations)",
                    path.display(),
                    r.metrics.len(),
                    r.evals.len()
                );
            }
            return Ok(());
        }
    };
    match &a.out {
        Some(path) => {
            write(path, text.as_bytes(), a.force)?;
            outln!("wrote {}", path.display());
        }
        None => out::text(&text),
    }
    Ok(())
}
