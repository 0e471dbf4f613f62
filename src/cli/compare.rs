//! `commnet compare RUN...`: key figures of several runs side by side, one column per run.
//!
//! The rows are the run's identity, its progress, its last and best training epochs, its
//! training time and its latest evaluation. Evaluation numbers are read by name, so a metric a
//! task adds to its report appears as a row of its own.

use super::out;
use anyhow::{Context, Result};
use commnet::repro::export::{RunHistory, marl_eval, scalar_names};
use commnet::runs::RunDir;
use serde_json::{Map, Value};
use std::path::Path;

#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// Run ids under --dir, or paths to run folders.
    #[arg(required = true)]
    pub runs: Vec<String>,
}

/// Training metrics shown as "last" and "best"; `true` where lower is better.
const KEY_METRICS: &[(&str, bool)] = &[
    ("score", false),
    ("success", false),
    ("failure", true),
    ("reward", false),
];
/// Evaluation fields that are not a measure of the policy.
const EVAL_BOOKKEEPING: &[&str] = &["epoch", "eval_seed", "episodes", "hardness"];

/// A count as an integer, any other number to 4 decimals.
fn num(v: Option<&Value>) -> String {
    match v {
        Some(Value::Number(n)) if n.is_u64() || n.is_i64() => n.to_string(),
        Some(v) => v.as_f64().map_or_else(|| "-".into(), |x| format!("{x:.4}")),
        None => "-".into(),
    }
}

struct Column {
    hist: RunHistory,
    status: String,
}

fn best(rows: &[Map<String, Value>], key: &str, lower: bool) -> String {
    let mut found: Option<(f64, &Value)> = None;
    for m in rows {
        if let Some(x) = m.get(key).and_then(Value::as_f64) {
            let better = found.is_none_or(|(b, _)| if lower { x < b } else { x > b });
            if better {
                found = Some((x, m.get("epoch").unwrap_or(&Value::Null)));
            }
        }
    }
    found.map_or_else(
        || "-".into(),
        |(x, e)| format!("{} (epoch {})", num(Some(&Value::from(x))), num(Some(e))),
    )
}

pub fn run(dir: &Path, a: &CompareArgs) -> Result<()> {
    let cols: Vec<Column> = a
        .runs
        .iter()
        .map(|r| {
            let run = RunDir::resolve(dir, r).with_context(|| format!("cannot open run `{r}`"))?;
            let hist = RunHistory::read(&run).with_context(|| format!("cannot read run `{r}`"))?;
            let status = run
                .read_status()?
                .map(|s| {
                    serde_json::to_value(s.state)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default()
                })
                .unwrap_or_else(|| "-".into());
            Ok(Column { hist, status })
        })
        .collect::<Result<_>>()?;
    let mut rows: Vec<(String, Vec<String>)> = Vec::new();
    let mut row = |name: &str, f: &dyn Fn(&Column) -> String| {
        rows.push((name.to_string(), cols.iter().map(f).collect()));
    };
    row("task", &|c| {
        format!(
            "{} {}",
            c.hist.config_str("/task/name").unwrap_or("?"),
            marl_eval::task_label(&c.hist)
        )
    });
    row("model", &|c| marl_eval::algorithm_label(&c.hist));
    row("seed", &|c| c.hist.seed().to_string());
    row("status", &|c| c.status.clone());
    row("epochs", &|c| {
        let total = c.hist.config.pointer("/train/epochs");
        format!("{} / {}", c.hist.metrics.len(), num(total))
    });
    for (k, lower) in KEY_METRICS {
        row(&format!("last {k}"), &|c| {
            num(c.hist.metrics.last().and_then(|m| m.get(*k)))
        });
        row(&format!("best {k}"), &|c| best(&c.hist.metrics, k, *lower));
    }
    row("wall time (s)", &|c| {
        let w = c.hist.metrics.last().and_then(|m| m.get("wall_s"));
        num(w
            .and_then(Value::as_f64)
            .map(|x| Value::from(x.round()))
            .as_ref())
    });
    row("eval at epoch", &|c| {
        num(c.hist.evals.last().and_then(|e| e.get("epoch")))
    });
    row("eval episodes", &|c| {
        num(c.hist.evals.last().and_then(|e| e.get("episodes")))
    });
    let eval_names: Vec<String> = scalar_names(cols.iter().filter_map(|c| c.hist.evals.last()))
        .into_iter()
        .filter(|n| !EVAL_BOOKKEEPING.contains(&n.as_str()))
        .collect();
    for n in &eval_names {
        row(&format!("eval {n}"), &|c| {
            num(c.hist.evals.last().and_then(|e| e.get(n)))
        });
    }
    let name_w = rows.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    let widths: Vec<usize> = cols
        .iter()
        .enumerate()
        .map(|(i, c)| {
            rows.iter()
                .map(|(_, v)| v[i].len())
                .chain([c.hist.id.len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut text = format!("{:name_w$}", "run");
    for (c, w) in cols.iter().zip(&widths) {
        text.push_str(&format!("  {:>w$}", c.hist.id));
    }
    text.push('\n');
    for (name, vals) in &rows {
        text.push_str(&format!("{name:name_w$}"));
        for (v, w) in vals.iter().zip(&widths) {
            text.push_str(&format!("  {v:>w$}"));
        }
        text.push('\n');
    }
    out::text(&text);
    Ok(())
}
