//! A results table as Markdown, built from the run records alone.
//!
//! Nothing in it depends on when or where it was built (no dates, no folder names, no machine),
//! so the same records always give the same bytes: a second `reproduce` with nothing to train
//! rewrites the table identically, and a table rebuilt from a sweep's records (`--from`) equals
//! the sequential one but for the wall times the runs measured.

use super::ReproError;
use super::records::{CellRecords, EVAL_SEED, RunIndex, cell_config, cell_records};
use super::stats::{BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_ci95, mean, std};
use super::tables::{Cell, Metric, Paper, Table};
use std::fmt::Write as _;

/// One cell's figures, in the table's unit.
#[derive(Clone, Debug, PartialEq)]
pub struct CellSummary {
    pub cell: Cell,
    pub records: CellRecords,
    /// Per seed, in the table's unit.
    pub values: Vec<f64>,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub ci95: Option<(f64, f64)>,
    pub episodes: usize,
    pub wall_s: f64,
}

/// Reads every cell's records from `index` (runs of the cell's preset with `overrides`).
pub fn summarize(
    table: &Table,
    index: &RunIndex,
    overrides: &[String],
) -> Result<Vec<CellSummary>, ReproError> {
    let m = table.metric;
    table
        .cells
        .iter()
        .map(|c| {
            let cfg = cell_config(&c.preset, 1, overrides)?;
            let records = cell_records(index, &cfg, m.eval_key())?;
            let values: Vec<f64> = records.done.iter().map(|r| r.value * m.scale()).collect();
            Ok(CellSummary {
                cell: c.clone(),
                mean: mean(&values),
                std: std(&values),
                ci95: bootstrap_ci95(&values, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
                episodes: records.done.iter().map(|r| r.episodes).sum(),
                wall_s: records.done.iter().map(|r| r.wall_s).sum(),
                values,
                records,
            })
        })
        .collect()
}

fn num(m: Metric, x: f64) -> String {
    format!("{x:.*}", m.decimals())
}

fn paper_text(p: Option<Paper>) -> String {
    match p {
        None => "-".into(),
        Some(p) => {
            let mut s = if p.approximate {
                format!("~{}", p.mean)
            } else {
                format!("{}", p.mean)
            };
            if let Some(sd) = p.std {
                let _ = write!(s, " +- {sd}");
            }
            if p.approximate {
                s.push_str(" (text)");
            }
            s
        }
    }
}

/// Seconds as `1234 s` (`3.2 s` below ten), or `-` for none.
fn wall(s: f64) -> String {
    if s >= 10.0 {
        format!("{s:.0} s")
    } else if s > 0.0 {
        format!("{s:.1} s")
    } else {
        "-".into()
    }
}

/// Seeds found, and how many the cell wants where fewer.
fn seeds_text(found: usize, wanted: u64) -> String {
    if found as u64 >= wanted {
        found.to_string()
    } else {
        format!("{found} of {wanted}")
    }
}

/// The command that regenerates the table.
pub fn command(table: &Table, overrides: &[String]) -> String {
    let mut c = format!("commnet reproduce {}", table.id);
    for o in overrides {
        let _ = write!(c, " --set {o}");
    }
    c
}

/// A task's own outcomes (Table 3's draw, loss, enemy health) as the mean over the seeds'
/// final evaluations, `-` where a seed's report lacks one.
fn outcomes_text(m: Metric, c: &CellSummary) -> Vec<String> {
    m.outcomes()
        .iter()
        .map(|(key, _, scale)| {
            let xs: Option<Vec<f64>> = c
                .records
                .done
                .iter()
                .map(|r| r.eval.get("outcomes")?.get(*key)?.as_f64())
                .collect();
            match xs.and_then(|xs| mean(&xs)) {
                Some(x) => format!("{:.1}", x * scale),
                None => "-".into(),
            }
        })
        .collect()
}

/// Runs not yet counted: unfinished (with the epoch reached and the last evaluation on the way,
/// which is not a result) or finished and not yet evaluated.
fn pending_text(m: Metric, c: &CellSummary) -> String {
    c.records
        .pending
        .iter()
        .map(|p| {
            let mut t = if p.epochs_done >= p.epochs {
                format!("s{}: finished, not yet evaluated", p.seed)
            } else {
                format!(
                    "s{}: in progress, epoch {}/{}",
                    p.seed, p.epochs_done, p.epochs
                )
            };
            if let Some((epoch, v)) = p.provisional {
                let _ = write!(t, "; {} at epoch {epoch}", num(m, v * m.scale()));
            }
            t
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The table's Markdown.
pub fn render(table: &Table, cells: &[CellSummary], overrides: &[String]) -> String {
    if table.metric == Metric::BabiErrorPct {
        return super::babi::render(table, cells, overrides);
    }
    let m = table.metric;
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", table.title);
    let _ = writeln!(
        s,
        "Generated from the run records by `{}`; edit the records, not this file \
         (docs/reproduce.md).\n",
        command(table, overrides)
    );
    let _ = writeln!(
        s,
        "Metric: {}, {}. Each cell's preset is trained once per seed (seeds 1, 2, ...); every \
         run's final checkpoint is evaluated on its preset's `train.eval_episodes` fresh \
         episodes (evaluation seed {EVAL_SEED}, never seen in training). *ours*: mean +- sample \
         standard deviation over seeds; *seeds*: runs finished and evaluated (and the seeds the cell wants, where fewer); *episodes*: \
         evaluated in all; *95 % CI*: percentile bootstrap of the mean over seeds \
         ({BOOTSTRAP_RESAMPLES} resamples, fixed seed); *wall time*: training, summed over \
         the seeds.\n",
        m.label(),
        table.about
    );
    if !overrides.is_empty() {
        let _ = writeln!(
            s,
            "Every run here was trained with `{}`: not the paper's protocol.\n",
            overrides.join(" ")
        );
    }
    let extra: String = m
        .outcomes()
        .iter()
        .map(|(_, label, _)| format!(" {label} |"))
        .collect();
    if !m.outcomes().is_empty() {
        let _ = writeln!(
            s,
            "Beside the metric, the mean over seeds of the evaluation's other outcomes: {}.\n",
            m.outcomes()
                .iter()
                .map(|(_, label, _)| *label)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let _ = writeln!(
        s,
        "| column | model | preset | paper | ours |{extra} per seed | seeds | episodes | 95 % CI | wall time |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|{}---|---|---|---|---|",
        "---|".repeat(m.outcomes().len())
    );
    for c in cells {
        let ours = match (c.mean, c.std) {
            (Some(mu), Some(sd)) => format!("{} +- {}", num(m, mu), num(m, sd)),
            (Some(mu), None) => num(m, mu),
            _ => "-".into(),
        };
        let per_seed = if c.values.is_empty() {
            "-".to_string()
        } else {
            c.records
                .done
                .iter()
                .zip(&c.values)
                .map(|(r, v)| format!("{} (s{})", num(m, *v), r.seed))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let per_seed = match (per_seed.as_str(), pending_text(m, c)) {
            (_, p) if p.is_empty() => per_seed,
            ("-", p) => p,
            (d, p) => format!("{d}; {p}"),
        };
        let mut seeds = seeds_text(c.values.len(), c.cell.seeds);
        if !c.records.pending.is_empty() {
            let _ = write!(seeds, " (+{} unfinished)", c.records.pending.len());
        }
        let extra: String = outcomes_text(m, c)
            .iter()
            .map(|x| format!(" {x} |"))
            .collect();
        let ci = c.ci95.map_or_else(
            || "-".to_string(),
            |(lo, hi)| format!("[{}, {}]", num(m, lo), num(m, hi)),
        );
        let _ = writeln!(
            s,
            "| {} | {} | `{}` | {} | {} |{extra} {} | {} | {} | {} | {} |",
            c.cell.column,
            c.cell.row,
            c.cell.preset,
            paper_text(c.cell.paper),
            ours,
            per_seed,
            seeds,
            c.episodes,
            ci,
            wall(c.wall_s)
        );
    }
    s.push_str(&ordering(table, cells));
    s
}

/// For each column with two models or more: which is best here and in the paper.
fn ordering(table: &Table, cells: &[CellSummary]) -> String {
    let m = table.metric;
    let better = |a: f64, b: f64| if m.lower_is_better() { a < b } else { a > b };
    // The best value and every model that reaches it (a tie names them all).
    let best = |xs: Vec<(&'static str, f64)>| {
        let top = xs
            .iter()
            .map(|(_, v)| *v)
            .reduce(|a, b| if better(b, a) { b } else { a })?;
        let rows: Vec<&str> = xs
            .iter()
            .filter(|(_, v)| *v == top)
            .map(|(r, _)| *r)
            .collect();
        Some((rows.join(" = "), top))
    };
    let mut s = String::from(
        "\n## Ordering\n\nThe best model of each column, here and in the paper.\n\n\
         | column | best here | best in the paper | same |\n|---|---|---|---|\n",
    );
    let mut any = false;
    for col in table.columns() {
        let here: Vec<&CellSummary> = cells.iter().filter(|c| c.cell.column == col).collect();
        if here.len() < 2 {
            continue;
        }
        let ours = best(
            here.iter()
                .filter_map(|c| c.mean.map(|v| (c.cell.row, v)))
                .collect(),
        );
        let paper = best(
            here.iter()
                .filter_map(|c| {
                    c.cell
                        .paper
                        .filter(|p| !p.approximate)
                        .map(|p| (c.cell.row, p.mean))
                })
                .collect(),
        );
        let measured = here.iter().filter(|c| c.mean.is_some()).count();
        let shown = |b: &Option<(String, f64)>, f: &dyn Fn(f64) -> String| {
            b.as_ref()
                .map_or_else(|| "-".to_string(), |(r, v)| format!("{r} ({})", f(*v)))
        };
        let same = match (&ours, &paper) {
            _ if measured < here.len() => format!("({measured} of {} measured)", here.len()),
            (Some((a, _)), Some((b, _))) => if a == b { "yes" } else { "no" }.to_string(),
            _ => "-".to_string(),
        };
        let _ = writeln!(
            s,
            "| {col} | {} | {} | {same} |",
            shown(&ours, &|v| num(m, v)),
            shown(&paper, &|v| v.to_string())
        );
        any = true;
    }
    if any { s } else { String::new() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::repro::records::{Pending, SeedResult};
    use crate::repro::tables::table;

    fn summary(t: &Table, id: &str, vals: &[f64]) -> CellSummary {
        let cell = t.cell(id).unwrap().clone();
        let done: Vec<SeedResult> = vals
            .iter()
            .enumerate()
            .map(|(i, v)| SeedResult {
                seed: i as u64 + 1,
                run_id: format!("{id}-s{}", i + 1),
                value: *v,
                episodes: 1000,
                wall_s: 10.0,
                eval: serde_json::Value::Null,
            })
            .collect();
        let values: Vec<f64> = vals.iter().map(|v| v * 100.0).collect();
        CellSummary {
            cell,
            mean: mean(&values),
            std: std(&values),
            ci95: bootstrap_ci95(&values, 100, 1),
            episodes: 1000 * vals.len(),
            wall_s: 10.0 * vals.len() as f64,
            values,
            records: CellRecords {
                done,
                pending: vec![],
            },
        }
    }

    #[test]
    fn rows_show_the_paper_the_seeds_and_the_ordering() {
        let t = table("table2").unwrap();
        let cells: Vec<CellSummary> = t
            .cells
            .iter()
            .map(|c| match c.id.as_str() {
                "medium-commnet-mlp" => summary(&t, &c.id, &[0.01, 0.03]),
                "medium-independent-mlp" => summary(&t, &c.id, &[0.2]),
                "medium-fc-lstm" | "medium-commnet-lstm" => summary(&t, &c.id, &[0.05]),
                _ => summary(&t, &c.id, &[]),
            })
            .collect();
        let md = render(&t, &cells, &[]);
        assert!(
            md.contains(
                "| MLP | CommNet | `traffic-medium-commnet-mlp` | 2.2 +- 0.6 | 2.00 +- 1.41 | \
                 1.00 (s1), 3.00 (s2) | 2 of 5 | 2000 | [1.00, 3.00] | 20 s |"
            ),
            "{md}"
        );
        assert!(
            md.contains("| MLP | Independent | `traffic-medium-independent-mlp` | 20.6 +- 14.1 | 20.00 | 20.00 (s1) | 1 | 1000 | - | 10 s |"),
            "{md}"
        );
        assert!(md.contains("| RNN | Fully-connected | `traffic-medium-fc-rnn` | 34.8 +- 19.7 | - | - | 0 of 1 | 0 | - | - |"), "{md}");
        assert!(
            md.contains("| MLP | CommNet (2.00) | CommNet (2.2) | (2 of 4 measured) |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| LSTM | Fully-connected = CommNet (5.00) | CommNet (1.6) | (2 of 4 measured) |"
            ),
            "a tie names both: {md}"
        );
        assert!(md.contains("`commnet reproduce table2`"));
        assert_eq!(
            md,
            render(&t, &cells, &[]),
            "the same figures, the same bytes"
        );
        let tiny = render(&t, &cells, &["train.epochs=2".into()]);
        assert!(tiny.contains("`commnet reproduce table2 --set train.epochs=2`"));
        assert!(tiny.contains("not the paper's protocol"));
    }

    #[test]
    fn a_run_in_progress_is_shown_as_such_and_combat_cells_show_their_outcomes() {
        let t = table("table3").unwrap();
        let mut cells: Vec<CellSummary> = t.cells.iter().map(|c| summary(&t, &c.id, &[])).collect();
        let i = t.cells.iter().position(|c| c.id == "commnet-mlp").unwrap();
        cells[i].records.pending.push(Pending {
            seed: 1,
            run_id: "combat-commnet-mlp-s1".into(),
            epochs_done: 250,
            epochs: 300,
            provisional: Some((244, 0.263)),
        });
        let j = t
            .cells
            .iter()
            .position(|c| c.id == "independent-mlp")
            .unwrap();
        cells[j] = summary(&t, "independent-mlp", &[0.3, 0.4]);
        for (r, (draw, hp)) in cells[j]
            .records
            .done
            .iter_mut()
            .zip([(0.5, 3.0), (0.4, 4.0)])
        {
            r.eval = serde_json::json!({"outcomes": {"win": r.value, "draw": draw,
                "loss": 1.0 - r.value - draw, "enemy_health": hp}});
        }
        let md = render(&t, &cells, &[]);
        assert!(
            md.contains("| column | model | preset | paper | ours | draw % | loss % | enemy hp left | per seed |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| MLP | CommNet | `combat-commnet-mlp` | 44.5 +- 13.4 | - | - | - | - | \
                 s1: in progress, epoch 250/300; 26.30 at epoch 244 | 0 of 3 (+1 unfinished) | 0 | - | - |"
            ),
            "{md}"
        );
        assert!(
            md.contains(
                "| MLP | Independent | `combat-independent-mlp` | 34.2 +- 1.3 | 35.00 +- 7.07 | \
                 45.0 | 20.0 | 3.5 | 30.00 (s1), 40.00 (s2) | 2 |"
            ),
            "{md}"
        );
        // Other tables have no outcome columns.
        let t1 = table("table1").unwrap();
        let c1: Vec<CellSummary> = t1.cells.iter().map(|c| summary(&t1, &c.id, &[])).collect();
        assert!(
            render(&t1, &c1, &[]).contains("| column | model | preset | paper | ours | per seed |")
        );
    }
}
