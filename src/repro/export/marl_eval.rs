//! marl-eval's JSON layout, for its IQM and probability-of-improvement plots.
//!
//! marl-eval (`pip install id-marl-eval`, `marl_eval.utils.data_processing_utils`) reads
//!
//! ```text
//! { ENV: { TASK: { ALGORITHM: { RUN: {
//!     "step_0": { "step_count": N, "elapsed_time": S, "METRIC": [x, ...], ... },
//!     ...,
//!     "absolute_metrics": { "METRIC": [x, ...], ... } } } } } }
//! ```
//!
//! Here ENV is the task's name (`traffic`, `levers`, `combat`); TASK its variant, from the
//! task's fields that tell variants apart (`medium-vision1`, `agents5-vision1`); ALGORITHM the
//! model (`comm_net-mlp`, with the communication range and a training method other than
//! REINFORCE appended); RUN `seed_N`. Each epoch is one step: `step_count` the episodes trained
//! so far, `elapsed_time` the training seconds so far, and the epoch's means of the metrics the
//! evaluation reports (success, failure, reward, score, ...), each a one-element list.
//! `absolute_metrics` holds the run's latest evaluation of its final epoch (one-element lists of
//! its numbers), or, for a run never evaluated, its last epoch's metrics, and the whole training
//! time as `elapsed_time` (marl-eval's `DiagnoseData` wants the same keys in every step).

use super::RunHistory;
use serde_json::{Map, Value};

/// Metric fields that are bookkeeping or timing, not a measure of the policy.
const NOT_METRICS: &[&str] = &[
    "epoch",
    "updates",
    "epoch_s",
    "wall_s",
    "episodes_per_s",
    "agent_steps_per_s",
    "hardness",
];
/// Evaluation fields that describe the evaluation rather than measure the policy.
const NOT_EVAL_METRICS: &[&str] = &["epoch", "eval_seed", "episodes", "hardness"];

/// Task fields that name a variant, in the order they are joined.
const VARIANT_FIELDS: &[&str] = &["version", "agents", "levers", "pool", "vision"];

/// `medium-vision1`: the variant fields present in the task's configuration.
pub fn task_label(run: &RunHistory) -> String {
    let task = run.config.get("task");
    let parts: Vec<String> = VARIANT_FIELDS
        .iter()
        .filter_map(|k| {
            let v = task?.get(*k)?;
            match (k, v) {
                (&"version", Value::String(s)) => Some(s.clone()),
                (_, Value::Number(n)) => Some(format!("{k}{n}")),
                (_, Value::String(s)) => Some(format!("{k}-{s}")),
                _ => None,
            }
        })
        .collect();
    if parts.is_empty() {
        "default".into()
    } else {
        parts.join("-")
    }
}

/// `comm_net-mlp`, `comm_net-rnn-range5`, `independent-mlp-supervised`.
pub fn algorithm_label(run: &RunHistory) -> String {
    let mut s = format!(
        "{}-{}",
        run.config_str("/model/kind").unwrap_or("model"),
        run.config_str("/model/module").unwrap_or("module")
    );
    if let Some(r) = run
        .config
        .pointer("/model/comm_range")
        .and_then(Value::as_u64)
    {
        s.push_str(&format!("-range{r}"));
    }
    match run.config_str("/train/method") {
        Some("reinforce") | None => {}
        Some(m) => s.push_str(&format!("-{m}")),
    }
    s.replace(',', "_")
}

fn listed(m: &Map<String, Value>, skip: &[&str]) -> Map<String, Value> {
    m.iter()
        .filter(|(k, v)| v.is_number() && !skip.contains(&k.as_str()))
        .map(|(k, v)| (k.clone(), Value::Array(vec![v.clone()])))
        .collect()
}

/// One run's steps and absolute metrics. The steps carry the metrics the absolute ones do (the
/// evaluation's measures), as marl-eval's data checks want the same metrics throughout.
fn run_entry(run: &RunHistory) -> Map<String, Value> {
    let final_epoch = run.metrics.last().and_then(|m| m.get("epoch")).cloned();
    let eval = run
        .evals
        .iter()
        .rev()
        .find(|e| final_epoch.is_some() && e.get("epoch") == final_epoch.as_ref());
    let absolute = match (eval, run.metrics.last()) {
        (Some(e), _) => listed(e, NOT_EVAL_METRICS),
        (None, Some(m)) => listed(m, NOT_METRICS),
        (None, None) => Map::new(),
    };
    let per_update = run
        .config
        .pointer("/train/episodes_per_update")
        .and_then(Value::as_u64)
        .unwrap_or(1);
    let mut steps = Map::new();
    for (k, m) in run.metrics.iter().enumerate() {
        let mut step = Map::new();
        let updates = m.get("updates").and_then(Value::as_u64).unwrap_or(0);
        step.insert("step_count".into(), Value::from(updates * per_update));
        let elapsed = m.get("wall_s").cloned().unwrap_or(Value::from(0.0));
        step.insert("elapsed_time".into(), elapsed);
        step.extend(
            listed(m, NOT_METRICS)
                .into_iter()
                .filter(|(name, _)| absolute.contains_key(name)),
        );
        steps.insert(format!("step_{k}"), Value::Object(step));
    }
    // Every step carries `elapsed_time`, and marl-eval's data check wants one set of keys in
    // every step, the absolute one included: there it is the whole training time.
    let mut absolute = absolute;
    if let Some(last) = run.metrics.last() {
        let elapsed = last.get("wall_s").cloned().unwrap_or(Value::from(0.0));
        absolute.insert("elapsed_time".into(), elapsed);
    }
    steps.insert("absolute_metrics".into(), Value::Object(absolute));
    steps
}

/// The marl-eval JSON of `runs`.
pub fn to_marl_eval(runs: &[RunHistory]) -> Value {
    let mut root = Map::new();
    for r in runs {
        let env = r.config_str("/task/name").unwrap_or("task").to_string();
        let algos = root
            .entry(env)
            .or_insert_with(|| Value::Object(Map::new()))
            .as_object_mut()
            .expect("an object")
            .entry(task_label(r))
            .or_insert_with(|| Value::Object(Map::new()))
            .as_object_mut()
            .expect("an object")
            .entry(algorithm_label(r))
            .or_insert_with(|| Value::Object(Map::new()))
            .as_object_mut()
            .expect("an object");
        let mut key = format!("seed_{}", r.seed());
        if algos.contains_key(&key) {
            key = format!("{key}_{}", r.id);
        }
        algos.insert(key, Value::Object(run_entry(r)));
    }
    Value::Object(root)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_becomes_env_task_algorithm_run_steps_and_absolute_metrics() {
        let run = super::super::tests::history();
        let v = to_marl_eval(std::slice::from_ref(&run));
        let r = &v["traffic"]["easy"]["comm_net-mlp"]["seed_1"];
        assert_eq!(r["step_0"]["step_count"], 16);
        assert_eq!(r["step_1"]["step_count"], 32);
        assert_eq!(r["step_1"]["elapsed_time"], 3.0);
        assert_eq!(r["step_1"]["failure"], serde_json::json!([0.25]));
        assert!(r["step_1"].get("wall_s").is_none() && r["step_1"].get("epoch").is_none());
        assert!(
            r["step_1"].get("curriculum_value").is_none(),
            "only the evaluation's measures"
        );
        assert_eq!(r["absolute_metrics"]["failure"], serde_json::json!([0.125]));
        assert!(r["absolute_metrics"].get("eval_seed").is_none());
        assert_eq!(r["absolute_metrics"]["elapsed_time"], 3.0);
        let keys = |k: &str| {
            let mut v: Vec<&String> = r[k].as_object().unwrap().keys().collect();
            v.retain(|n| *n != "step_count");
            v
        };
        assert_eq!(keys("step_0"), keys("absolute_metrics"));
        assert_eq!(r.as_object().unwrap().len(), 3);
        let mut twin = run.clone();
        twin.id = "again".into();
        let v = to_marl_eval(&[run, twin]);
        let runs = v["traffic"]["easy"]["comm_net-mlp"].as_object().unwrap();
        assert!(runs.contains_key("seed_1") && runs.contains_key("seed_1_again"));
    }
}
