//! The Runs list's filter (`/`) and sort order (`o` column, `O` direction), as lazygit and k9s
//! offer them: the list shows the runs whose id, task or model contains the filter text, in
//! the chosen column's order, and the selection moves among those only.

use super::app::{App, RunRow};
use ratatui::crossterm::event::{KeyCode, KeyEvent};
use std::cmp::Ordering;

/// The column the Runs list is sorted by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RunSort {
    #[default]
    Run,
    Task,
    Status,
    Epochs,
    Best,
    Date,
}

impl RunSort {
    pub const ALL: [RunSort; 6] = [
        RunSort::Run,
        RunSort::Task,
        RunSort::Status,
        RunSort::Epochs,
        RunSort::Best,
        RunSort::Date,
    ];

    /// The column's header in the Runs table.
    pub fn header(self) -> &'static str {
        match self {
            RunSort::Run => "run",
            RunSort::Task => "task",
            RunSort::Status => "status",
            RunSort::Epochs => "epochs",
            RunSort::Best => "best",
            RunSort::Date => "date",
        }
    }

    fn next(self) -> RunSort {
        let i = Self::ALL.iter().position(|&s| s == self).unwrap_or(0);
        Self::ALL[(i + 1) % Self::ALL.len()]
    }

    fn cmp(self, a: &RunRow, b: &RunRow) -> Ordering {
        let (sa, sb) = (
            a.listing.summary.as_ref().ok(),
            b.listing.summary.as_ref().ok(),
        );
        let by = match self {
            RunSort::Run => Ordering::Equal,
            RunSort::Task => task(a).cmp(&task(b)),
            RunSort::Status => sa
                .map(|s| s.state_label())
                .cmp(&sb.map(|s| s.state_label())),
            RunSort::Epochs => sa.map(|s| s.epochs).cmp(&sb.map(|s| s.epochs)),
            RunSort::Best => a.best.partial_cmp(&b.best).unwrap_or(Ordering::Equal),
            RunSort::Date => sa.map(date).cmp(&sb.map(date)),
        };
        by.then_with(|| a.listing.id.cmp(&b.listing.id))
    }
}

fn date(s: &crate::runs::RunSummary) -> u64 {
    s.status
        .as_ref()
        .map_or(s.modified_unix, |x| x.updated_unix)
}

/// A run's task and model, as the filter matches them ("" for a broken run).
fn task(r: &RunRow) -> String {
    r.listing.summary.as_ref().map_or(String::new(), |s| {
        let g = |p: &str| s.config.pointer(p).and_then(|v| v.as_str()).unwrap_or("");
        format!("{} {}", g("/task/name"), g("/model/kind"))
    })
}

impl App {
    /// Indices into `runs` of the runs the list shows, in order.
    pub fn visible_runs(&self) -> Vec<usize> {
        let f = self.run_filter.to_lowercase();
        (0..self.runs.len())
            .filter(|&i| {
                let r = &self.runs[i];
                f.is_empty()
                    || r.listing.id.to_lowercase().contains(&f)
                    || task(r).to_lowercase().contains(&f)
            })
            .collect()
    }

    /// Sort `runs` by the chosen column, keeping the selected run selected.
    pub fn sort_runs(&mut self) {
        let id = self.runs.get(self.run_sel).map(|r| r.listing.id.clone());
        let (key, desc) = (self.run_sort, self.sort_desc);
        self.runs.sort_by(|a, b| {
            let o = key.cmp(a, b);
            if desc { o.reverse() } else { o }
        });
        if let Some(id) = id {
            self.run_sel = self
                .runs
                .iter()
                .position(|r| r.listing.id == id)
                .unwrap_or(0);
        }
    }

    /// Move the selection `delta` rows through the shown runs (wrapping), or onto the first
    /// shown run when the selected one is filtered out.
    pub fn move_run_sel(&mut self, delta: isize) {
        let v = self.visible_runs();
        if v.is_empty() {
            return;
        }
        let n = v.len() as isize;
        self.run_sel = match v.iter().position(|&i| i == self.run_sel) {
            Some(p) => v[(p as isize + delta).rem_euclid(n) as usize],
            None => v[0],
        };
    }

    /// Keys while the filter is being typed: text edits it, Enter keeps it, Esc clears it.
    pub fn filter_key(&mut self, k: KeyEvent) {
        match k.code {
            KeyCode::Enter => self.filter_edit = false,
            KeyCode::Esc => {
                self.filter_edit = false;
                self.run_filter.clear();
            }
            KeyCode::Backspace => {
                self.run_filter.pop();
            }
            KeyCode::Char(c) => self.run_filter.push(c),
            KeyCode::Down | KeyCode::Up => {
                self.filter_edit = false;
                return self.move_run_sel(if k.code == KeyCode::Down { 1 } else { -1 });
            }
            _ => {}
        }
        if !self.visible_runs().contains(&self.run_sel) {
            self.move_run_sel(0);
        }
        let shown = self.visible_runs().len();
        self.message = Some(format!(
            "filter \"{}\": {shown} of {} runs{}",
            self.run_filter,
            self.runs.len(),
            if self.filter_edit {
                " (Enter keeps it, Esc clears it)"
            } else {
                ""
            }
        ));
    }

    /// `o`: sort by the next column; `O`: reverse the order.
    pub fn sort_key(&mut self, reverse: bool) {
        if reverse {
            self.sort_desc = !self.sort_desc;
        } else {
            self.run_sort = self.run_sort.next();
        }
        self.sort_runs();
        self.message = Some(format!(
            "runs sorted by {} ({})",
            self.run_sort.header(),
            if self.sort_desc {
                "descending"
            } else {
                "ascending"
            }
        ));
    }
}
