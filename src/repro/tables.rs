//! The paper's tables as data: for every cell, the preset that trains it, the seeds wanted and
//! the paper's number.
//!
//! A cell is one experiment of a results table (Table 1's "CommNet, supervised", Table 2's
//! "medium, CommNet, MLP"). Its preset (`assets/presets/`) is the whole protocol; `reproduce`
//! trains it once per seed and evaluates each final checkpoint. The paper's numbers are copied
//! from the paper's tables (the presets' `paper_cell` text names the same numbers; a test keeps
//! the two in agreement). The seeds wanted follow the results policy: one seed per cell at
//! least, three for each CommNet cell, five for the headline (medium CommNet-MLP); the paper
//! ran five of each (its Section 5.2).

use super::ReproError;

/// What a table measures, read from the evaluation report by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// Traffic junction: share of episodes with a collision, in percent (Table 2, Fig. 3).
    FailurePct,
    /// Combat: share of games won, in percent (Table 3).
    WinPct,
    /// Levers: (distinct - 1)/(m - 1), the code's Table 1 metric (docs/original-code.md §3.1).
    LeverScore,
    /// bAbI: share of a task's test questions answered wrong, in percent (Tables 4-5).
    BabiErrorPct,
}

impl Metric {
    /// The field of the evaluation report (`evals.jsonl`) that holds it.
    pub fn eval_key(self) -> &'static str {
        match self {
            Metric::FailurePct => "failure",
            Metric::WinPct => "success",
            Metric::LeverScore => "score",
            Metric::BabiErrorPct => "test_error",
        }
    }

    /// Factor from the report's fraction to the table's unit.
    pub fn scale(self) -> f64 {
        match self {
            Metric::FailurePct | Metric::WinPct | Metric::BabiErrorPct => 100.0,
            Metric::LeverScore => 1.0,
        }
    }

    /// Decimals shown.
    pub fn decimals(self) -> usize {
        match self {
            Metric::FailurePct | Metric::WinPct | Metric::BabiErrorPct => 2,
            Metric::LeverScore => 4,
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Metric::FailurePct => "failure rate (%)",
            Metric::WinPct => "win rate (%)",
            Metric::LeverScore => "score, (distinct levers - 1)/(m - 1)",
            Metric::BabiErrorPct => "test error (%)",
        }
    }

    pub fn lower_is_better(self) -> bool {
        matches!(self, Metric::FailurePct | Metric::BabiErrorPct)
    }

    /// The task's own outcomes shown beside the metric, read from the report's `outcomes` (the
    /// paper's Table 3 gives only the win rate; a draw and a loss are what the rest is).
    /// Each is (key, label, factor from the report's mean per game to the label's unit).
    pub fn outcomes(self) -> &'static [(&'static str, &'static str, f64)] {
        match self {
            Metric::WinPct => &[
                ("draw", "draw %", 100.0),
                ("loss", "loss %", 100.0),
                ("enemy_health", "enemy hp left", 1.0),
            ],
            _ => &[],
        }
    }
}

/// The paper's number for a cell, in the table's unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Paper {
    pub mean: f64,
    /// The paper's spread over its 5 runs (absent where it gives none).
    pub std: Option<f64>,
    /// Read from the paper's text rather than a table (Fig. 3's "90 % of the time").
    pub approximate: bool,
}

/// One cell of a table.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Short id, used by `--only` and in plans (`medium-commnet-mlp`).
    pub id: String,
    /// The paper's row (the model) and column (module, game version or vision).
    pub row: &'static str,
    pub column: &'static str,
    /// The preset that trains it.
    pub preset: String,
    /// Seeds wanted by default: 1..=seeds.
    pub seeds: u64,
    pub paper: Option<Paper>,
}

/// One results table.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// `table1`, `table2`, `fig3-vision`, `table3`.
    pub id: &'static str,
    pub title: &'static str,
    pub metric: Metric,
    pub cells: Vec<Cell>,
    /// What the table measures, for its header.
    pub about: &'static str,
}

impl Table {
    pub fn cell(&self, id: &str) -> Result<&Cell, ReproError> {
        self.cells
            .iter()
            .find(|c| c.id == id)
            .ok_or_else(|| ReproError::UnknownCell {
                table: self.id.to_string(),
                cell: id.to_string(),
                available: self
                    .cells
                    .iter()
                    .map(|c| c.id.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The columns in the order of their first cell.
    pub fn columns(&self) -> Vec<&'static str> {
        let mut out: Vec<&'static str> = Vec::new();
        for c in &self.cells {
            if !out.contains(&c.column) {
                out.push(c.column);
            }
        }
        out
    }
}

/// Every table id `reproduce` knows, in the paper's order.
pub const TABLE_IDS: &[&str] = &["table1", "table2", "fig3-vision", "table3", "table4"];

fn p(mean: f64, std: f64) -> Option<Paper> {
    Some(Paper {
        mean,
        std: Some(std),
        approximate: false,
    })
}

fn p_single(mean: f64) -> Option<Paper> {
    Some(Paper {
        mean,
        std: None,
        approximate: false,
    })
}

/// Seeds wanted for a cell of model `row`: three for CommNet, one for a baseline.
fn seeds_for(row: &str) -> u64 {
    if row.starts_with("CommNet") { 3 } else { 1 }
}

fn cell(
    id: impl Into<String>,
    row: &'static str,
    column: &'static str,
    preset: impl Into<String>,
    paper: Option<Paper>,
) -> Cell {
    Cell {
        id: id.into(),
        row,
        column,
        preset: preset.into(),
        seeds: seeds_for(row),
        paper,
    }
}

/// The table called `id`, or why it cannot be had.
pub fn table(id: &str) -> Result<Table, ReproError> {
    match id {
        "table1" => Ok(table1()),
        "table2" => Ok(table2()),
        "fig3-vision" => Ok(fig3_vision()),
        "table3" => Ok(table3()),
        "table4" => Ok(super::babi::table4()),
        _ => Err(ReproError::UnknownTable {
            table: id.to_string(),
            available: TABLE_IDS.join(", "),
        }),
    }
}

/// Table 1: lever pulling, m = 5 of N = 500, supervised and REINFORCE.
fn table1() -> Table {
    Table {
        id: "table1",
        title: "Table 1: lever pulling (m = 5 levers, pool N = 500)",
        metric: Metric::LeverScore,
        about: "the code's (distinct - 1)/(m - 1) over fresh games, actions sampled as the code \
                does at test time (docs/original-code.md §3.1)",
        cells: vec![
            cell(
                "independent-supervised",
                "Independent",
                "Supervised",
                "levers-independent-supervised",
                p_single(0.59),
            ),
            cell(
                "independent-reinforce",
                "Independent",
                "Reinforcement",
                "levers-independent-reinforce",
                p_single(0.59),
            ),
            cell(
                "commnet-supervised",
                "CommNet",
                "Supervised",
                "levers-commnet-supervised",
                p_single(0.99),
            ),
            cell(
                "commnet-reinforce",
                "CommNet",
                "Reinforcement",
                "levers-commnet-reinforce",
                p_single(0.94),
            ),
        ],
    }
}

/// Table 2: the traffic junction, both halves (module types on medium; easy and hard).
fn table2() -> Table {
    let mut cells = Vec::new();
    let left = [
        (
            "MLP",
            "mlp",
            [(20.6, 14.1), (12.5, 4.4), (15.8, 9.3), (2.2, 0.6)],
        ),
        (
            "RNN",
            "rnn",
            [(19.5, 4.5), (34.8, 19.7), (15.2, 2.1), (7.6, 1.4)],
        ),
        (
            "LSTM",
            "lstm",
            [(9.4, 5.6), (4.8, 2.4), (8.4, 3.4), (1.6, 1.0)],
        ),
    ];
    for (column, module, papers) in left {
        let models = [
            ("Independent", "independent"),
            ("Fully-connected", "fc"),
            ("Discrete comm.", "discrete"),
            ("CommNet", "commnet"),
        ];
        for ((row, model), (mean, std)) in models.into_iter().zip(papers) {
            let id = format!("medium-{model}-{module}");
            let preset = format!("traffic-medium-{model}-{module}");
            cells.push(cell(id, row, column, preset, p(mean, std)));
        }
    }
    // The headline cell gets five seeds, as the paper's five runs.
    if let Some(c) = cells.iter_mut().find(|c| c.id == "medium-commnet-mlp") {
        c.seeds = 5;
    }
    cells.extend([
        cell(
            "easy-independent-mlp",
            "Independent",
            "Easy (MLP)",
            "traffic-easy-independent-mlp",
            p(15.8, 12.5),
        ),
        cell(
            "easy-discrete-mlp",
            "Discrete comm.",
            "Easy (MLP)",
            "traffic-easy-discrete-mlp",
            p(1.1, 2.4),
        ),
        cell(
            "easy-commnet-mlp",
            "CommNet",
            "Easy (MLP)",
            "traffic-easy-commnet-mlp",
            p(0.3, 0.1),
        ),
        cell(
            "hard-independent-rnn",
            "Independent",
            "Hard (RNN)",
            "traffic-hard-independent-rnn",
            p(26.9, 6.0),
        ),
        cell(
            "hard-discrete-rnn",
            "Discrete comm.",
            "Hard (RNN)",
            "traffic-hard-discrete-rnn",
            p(28.2, 5.7),
        ),
        cell(
            "hard-commnet-rnn",
            "CommNet",
            "Hard (RNN)",
            "traffic-hard-commnet-rnn",
            p(22.5, 6.1),
        ),
        cell(
            "hard-commnet-local-rnn",
            "CommNet local",
            "Hard (RNN)",
            "traffic-hard-commnet-rnn-local",
            p(21.1, 3.4),
        ),
    ]);
    Table {
        id: "table2",
        title: "Table 2: traffic junction",
        metric: Metric::FailurePct,
        about: "share of fresh episodes with a collision at the final curriculum (p_arrive 0.20 \
                medium, 0.10 hard, 0.30 easy), actions sampled as the code does",
        cells,
    }
}

/// Fig. 3 (right): failure against vision range on the medium junction, CommNet and
/// Independent MLP. Vision 1 is Table 2's medium MLP cell (the same runs). The paper gives
/// only a curve; its text says blind CommNet cars (vision 0) succeed 90 % of the time.
fn fig3_vision() -> Table {
    let one = |mut c: Cell| {
        c.seeds = 1;
        c
    };
    Table {
        id: "fig3-vision",
        title: "Fig. 3 (right): traffic junction (medium), failure against vision range",
        metric: Metric::FailurePct,
        about: "share of fresh episodes with a collision at the final curriculum (p_arrive \
                0.20), actions sampled; vision v shows each car the (2v+1)x(2v+1) window",
        cells: vec![
            one(cell(
                "vision0-independent",
                "Independent",
                "vision 0",
                "traffic-medium-independent-mlp-vision0",
                None,
            )),
            one(cell(
                "vision0-commnet",
                "CommNet",
                "vision 0",
                "traffic-medium-commnet-mlp-vision0",
                Some(Paper {
                    mean: 10.0,
                    std: None,
                    approximate: true,
                }),
            )),
            one(cell(
                "vision1-independent",
                "Independent",
                "vision 1",
                "traffic-medium-independent-mlp",
                p(20.6, 14.1),
            )),
            one(cell(
                "vision1-commnet",
                "CommNet",
                "vision 1",
                "traffic-medium-commnet-mlp",
                p(2.2, 0.6),
            )),
            one(cell(
                "vision2-independent",
                "Independent",
                "vision 2",
                "traffic-medium-independent-mlp-vision2",
                None,
            )),
            one(cell(
                "vision2-commnet",
                "CommNet",
                "vision 2",
                "traffic-medium-commnet-mlp-vision2",
                None,
            )),
        ],
    }
}

/// Table 3: combat, 5 against 5 (module types), and the variations m = 3, m = 10, 5x5 vision.
fn table3() -> Table {
    let mut cells = Vec::new();
    let left = [
        (
            "MLP",
            "mlp",
            [(34.2, 1.3), (17.7, 7.1), (29.1, 6.7), (44.5, 13.4)],
        ),
        (
            "RNN",
            "rnn",
            [(37.3, 4.6), (2.9, 1.8), (33.4, 9.4), (44.4, 11.9)],
        ),
        (
            "LSTM",
            "lstm",
            [(44.3, 0.4), (19.6, 4.2), (46.4, 0.7), (49.5, 12.6)],
        ),
    ];
    let models = [
        ("Independent", "independent"),
        ("Fully-connected", "fc"),
        ("Discrete comm.", "discrete"),
        ("CommNet", "commnet"),
    ];
    for (column, module, papers) in left {
        for ((row, model), (mean, std)) in models.into_iter().zip(papers) {
            let id = format!("{model}-{module}");
            let preset = format!("combat-{model}-{module}");
            cells.push(cell(id, row, column, preset, p(mean, std)));
        }
    }
    let right = [
        ("m = 3", "m3", (29.2, 5.9), (51.0, 14.1)),
        ("m = 10", "m10", (30.5, 8.7), (45.4, 12.4)),
        ("5x5 vision", "vision2", (60.5, 2.1), (73.0, 0.7)),
    ];
    for (column, variant, ind, comm) in right {
        for (row, model, (mean, std)) in [
            ("Independent", "independent", ind),
            ("CommNet", "commnet", comm),
        ] {
            let id = format!("{variant}-{model}-mlp");
            let preset = format!("combat-{variant}-{model}-mlp");
            cells.push(cell(id, row, column, preset, p(mean, std)));
        }
    }
    Table {
        id: "table3",
        title: "Table 3: combat",
        metric: Metric::WinPct,
        about: "share of fresh games won (only the model's team has survivors), actions sampled; \
                rules in docs/combat.md",
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::presets;

    fn defined() -> Vec<Table> {
        TABLE_IDS.iter().filter_map(|id| table(id).ok()).collect()
    }

    #[test]
    fn every_cell_names_a_shipped_preset_whose_paper_cell_states_the_same_number() {
        for t in defined() {
            assert!(!t.cells.is_empty(), "{}", t.id);
            for c in &t.cells {
                let cfg = presets::load(&c.preset).unwrap_or_else(|e| panic!("{}: {e}", c.id));
                let text = cfg.paper_cell.unwrap_or_default();
                // bAbI's per-task numbers are Table 5's; its presets state the 20-task mean
                // (checked in `repro::babi`).
                if t.metric == Metric::BabiErrorPct {
                    continue;
                }
                if let Some(pp) = c.paper.filter(|pp| !pp.approximate) {
                    let want = match (t.metric, pp.std) {
                        (Metric::LeverScore, _) => format!("{:.2}", pp.mean),
                        (_, Some(s)) => format!("{:.1} +- {:.1} %", pp.mean, s),
                        (_, None) => format!("{:.1}", pp.mean),
                    };
                    assert!(
                        text.contains(&want),
                        "{} / {}: `{text}` does not state {want}",
                        t.id,
                        c.id
                    );
                }
            }
        }
    }

    #[test]
    fn cell_ids_are_unique_and_seeds_follow_the_policy() {
        for t in defined() {
            let mut ids: Vec<&str> = t.cells.iter().map(|c| c.id.as_str()).collect();
            ids.sort();
            ids.dedup();
            assert_eq!(ids.len(), t.cells.len(), "{}", t.id);
        }
        let t2 = table("table2").unwrap();
        assert_eq!(t2.cells.len(), 19);
        assert_eq!(t2.cell("medium-commnet-mlp").unwrap().seeds, 5);
        assert_eq!(t2.cell("hard-commnet-local-rnn").unwrap().seeds, 3);
        assert_eq!(t2.cell("medium-fc-rnn").unwrap().seeds, 1);
        assert_eq!(table("table3").unwrap().cells.len(), 18);
        assert_eq!(
            t2.columns(),
            ["MLP", "RNN", "LSTM", "Easy (MLP)", "Hard (RNN)"]
        );
    }

    #[test]
    fn unknown_tables_and_cells_say_so() {
        let e = table("table9").unwrap_err().to_string();
        assert!(e.contains("table9") && e.contains("fig3-vision"), "{e}");
        let e = table("table1")
            .unwrap()
            .cell("nope")
            .unwrap_err()
            .to_string();
        assert!(e.contains("commnet-supervised"), "{e}");
    }
}
