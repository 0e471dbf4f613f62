//! A run's history in formats other tools read: CSV and JSON Lines of the per-epoch metrics,
//! marl-eval's JSON ([`marl_eval`]) and TensorBoard event files ([`tensorboard`]).
//!
//! Metrics and evaluations are read as named numbers, never as a fixed struct, so a metric a
//! task adds (a combat draw rate, an enemy-health figure) flows into every export unchanged.

pub mod marl_eval;
pub mod tensorboard;

use super::ReproError;
use crate::runs::RunDir;
use serde_json::{Map, Value};
use std::fmt::Write as _;

/// What an export reads of a run.
#[derive(Clone, Debug)]
pub struct RunHistory {
    pub id: String,
    /// The `config` object of `config.json`.
    pub config: Value,
    /// `metrics.jsonl`, one object per epoch.
    pub metrics: Vec<Map<String, Value>>,
    /// `evals.jsonl`, one object per evaluation.
    pub evals: Vec<Map<String, Value>>,
}

fn objects(
    run: &RunDir,
    lines: Vec<Value>,
    what: &str,
) -> Result<Vec<Map<String, Value>>, ReproError> {
    lines
        .into_iter()
        .enumerate()
        .map(|(i, v)| match v {
            Value::Object(m) => Ok(m),
            _ => Err(ReproError::Record {
                run: run.id().to_string(),
                detail: format!("{what} line {} is not an object", i + 1),
            }),
        })
        .collect()
}

impl RunHistory {
    pub fn read(run: &RunDir) -> Result<RunHistory, ReproError> {
        let config = run.read_config_value()?;
        let metrics = objects(run, run.read_metrics()?, "metrics.jsonl")?;
        let evals = objects(run, run.read_evals()?, "evals.jsonl")?;
        Ok(RunHistory {
            id: run.id().to_string(),
            config,
            metrics,
            evals,
        })
    }

    /// A string field of the configuration, by JSON pointer.
    pub fn config_str(&self, pointer: &str) -> Option<&str> {
        self.config.pointer(pointer).and_then(Value::as_str)
    }

    /// The seed the run was trained with.
    pub fn seed(&self) -> u64 {
        self.config.get("seed").and_then(Value::as_u64).unwrap_or(0)
    }

    /// The names of the numeric metrics (see [`scalar_names`]).
    pub fn scalar_names(&self) -> Vec<String> {
        scalar_names(self.metrics.iter())
    }
}

/// Names of the numeric fields of `rows`: `epoch` first, then by name.
pub fn scalar_names<'a>(rows: impl Iterator<Item = &'a Map<String, Value>>) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for m in rows {
        for (k, v) in m {
            if v.is_number() && !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    names.sort_by_key(|n| (n != "epoch", n.clone()));
    names
}

/// A CSV field: numbers as JSON writes them, text quoted when it must be, nothing for null.
fn csv_field(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => csv_text(s),
        Some(v @ (Value::Number(_) | Value::Bool(_))) => v.to_string(),
        Some(v) => csv_text(&v.to_string()),
    }
}

fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One row per run and epoch: `run`, then every metric any run records (empty where a run has
/// none of it).
pub fn to_csv(runs: &[RunHistory]) -> String {
    let cols = scalar_names(runs.iter().flat_map(|r| r.metrics.iter()));
    let mut s = String::from("run");
    for c in &cols {
        s.push(',');
        s.push_str(&csv_text(c));
    }
    s.push('\n');
    for r in runs {
        for m in &r.metrics {
            s.push_str(&csv_text(&r.id));
            for c in &cols {
                let _ = write!(s, ",{}", csv_field(m.get(c)));
            }
            s.push('\n');
        }
    }
    s
}

/// One JSON object per line: each epoch's metrics (`"kind": "epoch"`) and each evaluation
/// (`"kind": "eval"`), with the run's id.
pub fn to_jsonl(runs: &[RunHistory]) -> String {
    let mut s = String::new();
    for r in runs {
        for (kind, rows) in [("epoch", &r.metrics), ("eval", &r.evals)] {
            for m in rows {
                let mut o = Map::new();
                o.insert("run".into(), Value::String(r.id.clone()));
                o.insert("kind".into(), Value::String(kind.into()));
                for (k, v) in m {
                    o.insert(k.clone(), v.clone());
                }
                s.push_str(&Value::Object(o).to_string());
                s.push('\n');
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    pub(crate) fn history() -> RunHistory {
        let obj = |v: Value| v.as_object().unwrap().clone();
        RunHistory {
            id: "traffic-easy-commnet-mlp-s1".into(),
            config: json!({"name": "traffic-easy-commnet-mlp", "seed": 1,
                "task": {"name": "traffic", "version": "easy"},
                "model": {"kind": "comm_net", "module": "mlp"},
                "train": {"episodes_per_update": 8}}),
            metrics: vec![
                obj(
                    json!({"epoch": 1, "updates": 2, "failure": 0.5, "wall_s": 1.5, "curriculum_value": null}),
                ),
                obj(
                    json!({"epoch": 2, "updates": 4, "failure": 0.25, "wall_s": 3.0, "curriculum_value": 0.3}),
                ),
            ],
            evals: vec![obj(
                json!({"epoch": 2, "eval_seed": 0, "greedy": false, "episodes": 16, "failure": 0.125, "failure_ci95": [0.0, 0.5]}),
            )],
        }
    }

    #[test]
    fn csv_has_a_row_per_epoch_and_a_column_per_metric() {
        let csv = to_csv(&[history()]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "run,epoch,curriculum_value,failure,updates,wall_s"
        );
        assert_eq!(lines[1], "traffic-easy-commnet-mlp-s1,1,,0.5,2,1.5");
        assert_eq!(lines[2], "traffic-easy-commnet-mlp-s1,2,0.3,0.25,4,3.0");
        assert_eq!(lines.len(), 3);
        assert_eq!(csv_text("a,\"b\""), "\"a,\"\"b\"\"\"");
    }

    #[test]
    fn jsonl_keeps_every_field_with_run_and_kind() {
        let text = to_jsonl(&[history()]);
        let rows: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[1]["kind"], "epoch");
        assert_eq!(rows[1]["failure"], 0.25);
        assert_eq!(rows[2]["kind"], "eval");
        assert_eq!(rows[2]["failure_ci95"], json!([0.0, 0.5]));
        assert!(
            rows.iter()
                .all(|r| r["run"] == "traffic-easy-commnet-mlp-s1")
        );
    }
}
