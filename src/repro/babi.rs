//! Tables 4 and 5 (bAbI question answering) from the run records.
//!
//! One model per task and model type (presets `babi-taskN-commnet`, `babi-taskN-independent`),
//! each tested on its task's test file with its best-validation parameters, as `commnet eval`
//! does (the report in the run's `evals.jsonl`). Table 4 is the mean test error over the 20
//! tasks and the number of failed tasks (error above 5 %); Table 5 (the paper's appendix) gives
//! the error of each task, of which the paper prints seven (2, 3, 15-19). Beside CommNet's
//! column stand the per-task errors the authors' code reports in its README (docs/original-code.md
//! §6), which agree with the paper's.
//!
//! The paper gives one number per task and no spread, so one seed per task is wanted; more
//! seeds are averaged per task before the mean over tasks.

use super::report::{CellSummary, command};
use super::tables::{Cell, Metric, Paper, Table};
use crate::session::babi::data_config;
use serde_json::Value;
use std::fmt::Write as _;

/// bAbI's tasks.
pub const TASKS: usize = 20;

/// A task fails when its test error is above this (percent; Table 4's "err. > 5 %").
pub const FAIL_ABOVE_PCT: f64 = 5.0;

const COLUMNS: [&str; TASKS] = [
    "task 1", "task 2", "task 3", "task 4", "task 5", "task 6", "task 7", "task 8", "task 9",
    "task 10", "task 11", "task 12", "task 13", "task 14", "task 15", "task 16", "task 17",
    "task 18", "task 19", "task 20",
];

/// The paper's Table 5: (task, CommNet, Independent), test error in percent.
const PAPER_TABLE5: [(usize, f64, f64); 7] = [
    (2, 3.2, 69.0),
    (3, 68.3, 69.5),
    (15, 0.0, 29.4),
    (16, 51.3, 47.4),
    (17, 15.1, 4.0),
    (18, 1.4, 0.6),
    (19, 0.0, 45.8),
];

/// The authors' code's README: CommNet's test error (%) on tasks 1-20 (docs/original-code.md §6).
const CODE_README: [f64; TASKS] = [
    0.00, 3.23, 68.35, 0.00, 1.71, 0.00, 0.60, 0.50, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00,
    51.31, 15.12, 1.41, 0.00, 0.00,
];

/// The paper's Table 4: (model, mean error %, failed tasks). The first three are the marks the
/// paper compares with (not trained here).
const PAPER_TABLE4: [(&str, f64, usize); 5] = [
    ("LSTM", 36.4, 16),
    ("MemN2N", 4.2, 3),
    ("DMN+", 2.8, 1),
    ("Independent (MLP module)", 15.2, 9),
    ("CommNet (MLP module)", 7.1, 3),
];

/// Our two models: (Table 4's row, the cells' `row`, the preset's suffix).
const MODELS: [(&str, &str, &str); 2] = [
    ("Independent (MLP module)", "Independent", "independent"),
    ("CommNet (MLP module)", "CommNet", "commnet"),
];

/// Table 5's number for `task` of the model `row`, if the paper prints it.
fn paper_task(row: &str, task: usize) -> Option<f64> {
    PAPER_TABLE5
        .iter()
        .find(|(t, ..)| *t == task)
        .map(|&(_, c, i)| if row == "CommNet" { c } else { i })
}

/// Tables 4-5: one cell per task and model, CommNet's first.
pub fn table4() -> Table {
    let mut cells = Vec::new();
    for (_, row, model) in MODELS.iter().rev() {
        for (i, column) in COLUMNS.iter().enumerate() {
            let task = i + 1;
            cells.push(Cell {
                id: format!("task{task}-{model}"),
                row,
                column,
                preset: format!("babi-task{task}-{model}"),
                seeds: 1,
                paper: paper_task(row, task).map(|mean| Paper {
                    mean,
                    std: None,
                    approximate: false,
                }),
            });
        }
    }
    Table {
        id: "table4",
        title: "Tables 4 and 5: bAbI question answering (10K data)",
        metric: Metric::BabiErrorPct,
        about: "each task's test questions answered wrong by its own model, with the \
                parameters of its best validation error (the last 10 % of the training \
                questions held out), as `commnet eval` reports it",
        cells,
    }
}

/// The task a cell of [`table4`] stands for.
fn task_of(c: &Cell) -> usize {
    COLUMNS
        .iter()
        .position(|col| *col == c.column)
        .map_or(0, |i| i + 1)
}

/// One model's row of Table 4 from its cells.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSummary {
    /// Tasks measured, with their error (%; the mean over seeds).
    pub tasks: Vec<(usize, f64)>,
    pub mean: Option<f64>,
    /// Measured tasks whose error is above [`FAIL_ABOVE_PCT`].
    pub failed: Vec<usize>,
    pub runs: usize,
    pub wall_s: f64,
}

/// Table 4's figures for the cells of model `row`.
pub fn model_summary(cells: &[CellSummary], row: &str) -> ModelSummary {
    let mine: Vec<&CellSummary> = cells.iter().filter(|c| c.cell.row == row).collect();
    let tasks: Vec<(usize, f64)> = mine
        .iter()
        .filter_map(|c| Some((task_of(&c.cell), c.mean?)))
        .collect();
    let mean =
        (!tasks.is_empty()).then(|| tasks.iter().map(|(_, e)| e).sum::<f64>() / tasks.len() as f64);
    ModelSummary {
        failed: tasks
            .iter()
            .filter(|(_, e)| *e > FAIL_ABOVE_PCT)
            .map(|(t, _)| *t)
            .collect(),
        mean,
        runs: mine.iter().map(|c| c.values.len()).sum(),
        wall_s: mine.iter().map(|c| c.wall_s).sum(),
        tasks,
    }
}

fn pct(x: f64) -> String {
    format!("{x:.2}")
}

fn wall(s: f64) -> String {
    if s >= 10.0 {
        format!("{s:.0} s")
    } else if s > 0.0 {
        format!("{s:.1} s")
    } else {
        "-".into()
    }
}

/// A task's own figure: the error, its seeds where several, or what is missing.
fn ours(c: &CellSummary) -> String {
    let mut s = match (c.mean, c.std) {
        (Some(m), Some(sd)) => format!("{} +- {} ({} seeds)", pct(m), pct(sd), c.values.len()),
        (Some(m), None) => pct(m),
        _ => "-".into(),
    };
    for p in &c.records.pending {
        let state = if p.epochs_done >= p.epochs {
            "not yet evaluated".to_string()
        } else {
            format!("epoch {}/{}", p.epochs_done, p.epochs)
        };
        let _ = write!(s, " (s{}: {state})", p.seed);
    }
    s
}

/// The training files that did not come from the data set the preset names (task 3's 1k
/// fallback), from the runs' own test reports: (task, `folder/file`).
fn fallbacks(
    cells: &[CellSummary],
    overrides: &[String],
) -> Vec<(usize, String, Vec<&'static str>)> {
    let mut out: Vec<(usize, String, Vec<&'static str>)> = Vec::new();
    for c in cells {
        let set = super::records::cell_config(&c.cell.preset, 1, overrides)
            .ok()
            .and_then(|cfg| data_config(&cfg).map(|d| d.set.clone()))
            .unwrap_or_default();
        for r in &c.records.done {
            let Some(files) = r.eval.get("train_files").and_then(Value::as_object) else {
                continue;
            };
            for (task, path) in files {
                let (Ok(task), Some(path)) = (task.parse::<usize>(), path.as_str()) else {
                    continue;
                };
                let p = std::path::Path::new(path);
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("?");
                let folder = p
                    .parent()
                    .and_then(|d| d.file_name())
                    .and_then(|n| n.to_str())
                    .unwrap_or("?");
                if folder == set {
                    continue;
                }
                let file = format!("{folder}/{name}");
                match out.iter_mut().find(|(t, f, _)| *t == task && *f == file) {
                    Some((_, _, rows)) if !rows.contains(&c.cell.row) => rows.push(c.cell.row),
                    Some(_) => {}
                    None => out.push((task, file, vec![c.cell.row])),
                }
            }
        }
    }
    out.sort();
    out
}

/// Tables 4 and 5 as Markdown, from the cells' records alone.
pub fn render(table: &Table, cells: &[CellSummary], overrides: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", table.title);
    let _ = writeln!(
        s,
        "Generated from the run records by `{} --babi-dir DIR`; edit the records, not this \
         file (docs/reproduce.md).\n",
        command(table, overrides)
    );
    let _ = writeln!(
        s,
        "Metric: {}, {}. One model per task and model type, one seed per task (the paper gives \
         one number per task); where a task has several seeds, its error is their mean \
         (+- the sample standard deviation). A task *fails* when its error is above \
         {FAIL_ABOVE_PCT} %. *-*: no finished, evaluated run in the records (its state in \
         brackets where a run exists).\n",
        table.metric.label(),
        table.about
    );
    if !overrides.is_empty() {
        let _ = writeln!(
            s,
            "Every run here was trained with `{}`: not the paper's protocol.\n",
            overrides.join(" ")
        );
    }
    s.push_str("## Table 4: mean over the 20 tasks\n\n");
    s.push_str(
        "| model | paper: mean error (%) | ours | paper: failed tasks | ours | tasks measured | \
         runs | wall time |\n|---|---|---|---|---|---|---|---|\n",
    );
    let summaries: Vec<(&str, ModelSummary)> = MODELS
        .iter()
        .map(|(name, row, _)| (*name, model_summary(cells, row)))
        .collect();
    for (name, mean, failed) in PAPER_TABLE4 {
        match summaries.iter().find(|(n, _)| *n == name) {
            Some((_, m)) => {
                let _ = writeln!(
                    s,
                    "| {name} | {mean} | {} | {failed} | {} | {} of {TASKS} | {} | {} |",
                    m.mean.map_or_else(|| "-".into(), pct),
                    if m.tasks.is_empty() {
                        "-".to_string()
                    } else {
                        m.failed.len().to_string()
                    },
                    m.tasks.len(),
                    m.runs,
                    wall(m.wall_s)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {name} | {mean} | (not trained here) | {failed} | - | - | - | - |"
                );
            }
        }
    }
    s.push('\n');
    for (name, m) in &summaries {
        if m.tasks.is_empty() {
            continue;
        }
        let list = if m.failed.is_empty() {
            "none".to_string()
        } else {
            m.failed
                .iter()
                .map(|t| t.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(s, "- {name}: failed here: {list}.");
    }
    let comm = &summaries[1].1;
    let ind = &summaries[0].1;
    if let (Some(c), Some(i)) = (comm.mean, ind.mean) {
        let same = comm
            .tasks
            .iter()
            .map(|(t, _)| t)
            .eq(ind.tasks.iter().map(|(t, _)| t));
        let _ = writeln!(
            s,
            "- CommNet's mean error {} Independent's here ({} against {}{}); in the paper it is \
             lower (7.1 against 15.2).",
            if c < i {
                "is lower than"
            } else {
                "is not lower than"
            },
            pct(c),
            pct(i),
            if same && comm.tasks.len() == TASKS {
                String::new()
            } else if same {
                format!(", over the same {} tasks", comm.tasks.len())
            } else {
                ", over different tasks".to_string()
            }
        );
    }
    s.push_str(
        "\n## Table 5: error on each task (%)\n\nThe paper prints tasks 2, 3 and 15-19; *code*: \
         the per-task errors the authors' code reports in its README (docs/original-code.md \
         §6).\n\n| task | CommNet: paper | code | ours | Independent: paper | ours |\n\
         |---|---|---|---|---|---|\n",
    );
    for task in 1..=TASKS {
        let of = |row: &str| {
            cells
                .iter()
                .find(|c| c.cell.row == row && task_of(&c.cell) == task)
        };
        let paper =
            |row: &str| paper_task(row, task).map_or_else(|| "-".into(), |p| format!("{p:.1}"));
        let ours_of = |row: &str| of(row).map_or_else(|| "-".into(), ours);
        let _ = writeln!(
            s,
            "| {task} | {} | {} | {} | {} | {} |",
            paper("CommNet"),
            pct(CODE_README[task - 1]),
            ours_of("CommNet"),
            paper("Independent"),
            ours_of("Independent")
        );
    }
    s.push_str(
        "\nTask 3's presets read its training file from `en/` (the 1k set, the first 1,000 of \
         its questions) when `en-10k/` lacks it, as some copies of v1.2 do (`data.fallback_set`, \
         docs/babi.md); its test file is still `en-10k/`'s.\n",
    );
    let fb = fallbacks(cells, overrides);
    for (task, file, rows) in &fb {
        let _ = writeln!(
            s,
            "- Task {task} ({}) was trained on `{file}` here.",
            rows.join(", ")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::presets;

    #[test]
    fn every_cell_names_a_preset_of_its_task_and_model_whose_text_states_table_4() {
        let t = table4();
        assert_eq!(t.cells.len(), 2 * TASKS);
        for c in &t.cells {
            let cfg = presets::load(&c.preset).unwrap_or_else(|e| panic!("{}: {e}", c.id));
            let d = data_config(&cfg).expect("a bAbI preset");
            assert_eq!(d.tasks, vec![task_of(c)], "{}", c.id);
            let crate::train::TaskConfig::Babi(b) = &cfg.task else {
                unreachable!()
            };
            assert_eq!(b.model.comm, c.row == "CommNet", "{}", c.id);
            let (_, mean, failed) = PAPER_TABLE4
                .iter()
                .find(|(n, ..)| n.starts_with(c.row))
                .expect("a Table 4 row");
            let text = cfg.paper_cell.unwrap_or_default();
            let want = format!("{mean} % mean error, {failed} failed");
            assert!(text.contains(&want), "{}: `{text}` lacks `{want}`", c.id);
        }
        assert_eq!(t.cell("task3-commnet").unwrap().paper.unwrap().mean, 68.3);
        assert_eq!(
            t.cell("task17-independent").unwrap().paper.unwrap().mean,
            4.0
        );
        assert_eq!(t.cell("task1-commnet").unwrap().paper, None);
    }

    #[test]
    fn the_code_readme_agrees_with_the_paper() {
        // Its mean is 7.11 with tasks 3, 16 and 17 failed; Table 5's CommNet row rounds it.
        let mean: f64 = CODE_README.iter().sum::<f64>() / TASKS as f64;
        assert!((mean - 7.11).abs() < 0.01, "{mean}");
        let failed: Vec<usize> = (1..=TASKS)
            .filter(|t| CODE_README[t - 1] > FAIL_ABOVE_PCT)
            .collect();
        assert_eq!(failed, [3, 16, 17]);
        for (task, c, _) in PAPER_TABLE5 {
            assert!((CODE_README[task - 1] - c).abs() < 0.06, "task {task}");
        }
    }
}
