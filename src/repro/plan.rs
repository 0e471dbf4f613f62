//! A sweep plan: the runs of a table, one JSON object per line (JSON Lines).
//!
//! ```text
//! {"table":"table1","cell":"commnet-supervised","preset":"levers-commnet-supervised","seed":1,"overrides":[]}
//! ```
//!
//! `preset`, `seed` and `overrides` (`key=value`, as `commnet train --set`) define the run;
//! `table` and `cell` say what it is for. Blank lines and lines starting with `#` are skipped.
//! Lines are numbered from 0 in file order, skipped lines not counted, so that
//! `commnet sweep run PLAN --index I` runs the I-th run, as a Slurm job array's
//! `$SLURM_ARRAY_TASK_ID` or GNU parallel's `{}` over `seq 0 N-1` hands it out.

use super::ReproError;
use super::records::cell_config;
use super::tables::Table;
use crate::train::ExperimentConfig;
use serde::{Deserialize, Serialize};

/// One run of a plan.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanLine {
    pub table: String,
    pub cell: String,
    pub preset: String,
    pub seed: u64,
    #[serde(default)]
    pub overrides: Vec<String>,
}

impl PlanLine {
    /// The run's whole configuration.
    pub fn config(&self) -> Result<ExperimentConfig, ReproError> {
        cell_config(&self.preset, self.seed, &self.overrides)
    }
}

/// The runs `reproduce` would train for `table`: every cell (or those named in `only`), seeds
/// 1..=`seeds` (default: the cell's own count), each with `overrides`. Every configuration is
/// built once here, so a bad override fails the plan rather than a job of the sweep.
pub fn plan(
    table: &Table,
    seeds: Option<u64>,
    only: &[String],
    overrides: &[String],
) -> Result<Vec<PlanLine>, ReproError> {
    for id in only {
        table.cell(id)?;
    }
    let mut out = Vec::new();
    for c in &table.cells {
        if !only.is_empty() && !only.iter().any(|o| o == &c.id) {
            continue;
        }
        for seed in 1..=seeds.unwrap_or(c.seeds) {
            let line = PlanLine {
                table: table.id.to_string(),
                cell: c.id.clone(),
                preset: c.preset.clone(),
                seed,
                overrides: overrides.to_vec(),
            };
            line.config()?;
            out.push(line);
        }
    }
    Ok(out)
}

/// The plan as JSON Lines.
pub fn to_jsonl(lines: &[PlanLine]) -> String {
    let mut s = String::new();
    for l in lines {
        s.push_str(&serde_json::to_string(l).expect("a plan line serialises"));
        s.push('\n');
    }
    s
}

/// Reads a plan; errors name the line (numbered from 1 in the file).
pub fn parse(text: &str) -> Result<Vec<PlanLine>, ReproError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let l: PlanLine = serde_json::from_str(line).map_err(|e| ReproError::Plan {
            line: i + 1,
            detail: e.to_string(),
        })?;
        out.push(l);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::repro::tables::table;

    #[test]
    fn a_plan_lists_every_cell_and_seed_and_reads_back() {
        let t = table("table2").unwrap();
        let all = plan(&t, None, &[], &[]).unwrap();
        let wanted: u64 = t.cells.iter().map(|c| c.seeds).sum();
        assert_eq!(all.len() as u64, wanted);
        let sets = vec!["train.epochs=2".to_string()];
        let only = vec!["easy-commnet-mlp".to_string()];
        let some = plan(&t, Some(2), &only, &sets).unwrap();
        assert_eq!(some.len(), 2);
        assert_eq!(some[1].seed, 2);
        assert_eq!(some[1].preset, "traffic-easy-commnet-mlp");
        assert_eq!(some[1].config().unwrap().train.epochs, 2);
        let text = format!("# a comment\n\n{}", to_jsonl(&some));
        assert_eq!(parse(&text).unwrap(), some);
    }

    #[test]
    fn bad_cells_overrides_and_lines_are_named() {
        let t = table("table1").unwrap();
        let e = plan(&t, None, &["nope".into()], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope") && e.contains("commnet-reinforce"), "{e}");
        let e = plan(&t, None, &[], &["train.epoch=2".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("train.epoch"), "{e}");
        let e = parse("{\"table\":\"t\"}\n").unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }
}
