//! The Story view's state: a bAbI model (a saved run's best-validation parameters, or a
//! preset's untrained model), the test questions, the one on show with its sentence agents, and
//! the sentences the user hid. Every change re-runs the question through the model
//! ([`crate::analysis::story::trace_question`]); drawing only reads the trace.

use crate::analysis::story::{StoryTrace, trace_question};
use crate::babi::BabiData;
use crate::model::babi::BabiModel;
use crate::runs::RunDir;
use crate::session::babi::BabiSession;
use crate::train::babi::{BabiMetrics, BabiTrainer};
use crate::train::{ExperimentConfig, TaskConfig};
use crate::tui::app::App;
use ratatui::crossterm::event::{KeyCode, KeyEvent};
use std::path::{Path, PathBuf};

/// What the Runs and Train views show of a saved bAbI run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BabiSummary {
    pub tasks: Vec<usize>,
    /// `CommNet` or `Independent` (communication off).
    pub model: &'static str,
    pub metrics: Vec<BabiMetrics>,
    /// The latest test error (`commnet eval`, or the end of training), if any.
    pub test_error: Option<f64>,
}

impl BabiSummary {
    /// The run's bAbI record, or `None` for another task's run.
    pub fn read(path: &Path) -> Option<BabiSummary> {
        let run = RunDir::open(path).ok()?;
        let cfg = run.read_config_value().ok()?;
        if cfg.pointer("/task/name").and_then(|v| v.as_str()) != Some("babi") {
            return None;
        }
        let tasks = cfg
            .pointer("/task/data/tasks")
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|t| t.as_u64().map(|t| t as usize))
                    .collect()
            })
            .unwrap_or_default();
        let comm = cfg
            .pointer("/task/model/comm")
            .and_then(|v| v.as_bool())
            .unwrap_or(true);
        let test_error = run
            .read_evals::<serde_json::Value>()
            .ok()
            .and_then(|e| e.last()?.get("test_error")?.as_f64());
        Some(BabiSummary {
            tasks,
            model: if comm { "CommNet" } else { "Independent" },
            metrics: run.read_metrics().unwrap_or_default(),
            test_error,
        })
    }

    /// `bAbI 1`, `bAbI 1,2`, or `bAbI 1-20` for the joint model.
    pub fn task_label(&self) -> String {
        let t = &self.tasks;
        let contiguous = t.windows(2).all(|w| w[1] == w[0] + 1);
        match t.as_slice() {
            [] => "bAbI".into(),
            [one] => format!("bAbI {one}"),
            [a, .., b] if contiguous && t.len() > 2 => format!("bAbI {a}-{b}"),
            _ => format!(
                "bAbI {}",
                t.iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            ),
        }
    }

    /// The best validation error so far and its epoch.
    pub fn best_valid(&self) -> Option<(f64, usize)> {
        self.metrics
            .last()
            .map(|m| (m.best_valid_error, m.best_epoch))
    }

    /// The error the Runs list shows: the test error, else the best validation error.
    pub fn error(&self) -> Option<(f64, &'static str)> {
        self.test_error
            .map(|e| (e, "test"))
            .or_else(|| self.best_valid().map(|(e, _)| (e, "valid")))
    }
}

pub struct StoryView {
    /// The run shown (`None`: a preset's untrained model), its experiment's name, and where
    /// its parameters came from.
    pub run: Option<String>,
    pub name: String,
    pub source: String,
    pub model: BabiModel,
    pub data: BabiData,
    pub summary: BabiSummary,
    /// The test question on show, the selected sentence agent (row), the hidden ones.
    pub index: usize,
    pub selected: usize,
    pub hidden: Vec<bool>,
    pub trace: StoryTrace,
}

impl StoryView {
    /// A saved bAbI run at its best-validation parameters (the ones `commnet eval` tests).
    pub fn open(dir: &Path, id: &str) -> Result<StoryView, String> {
        let s = BabiSession::open(dir, id, None, 1).map_err(|e| e.to_string())?;
        let summary = BabiSummary::read(s.run.path()).unwrap_or_default();
        let t = s.trainer;
        let st = &t.state;
        let source = if st.epoch == 0 {
            format!("{} (untrained)", s.run.id())
        } else {
            format!(
                "{} @ epoch {}, best validation epoch {}",
                s.run.id(),
                st.epoch,
                st.best_epoch
            )
        };
        let name = t.cfg.name.clone();
        let mut model = t.model;
        model.params = t.best;
        let mut v = Self::new(Some(s.run.id().to_string()), source, model, t.data, summary)?;
        v.name = name;
        Ok(v)
    }

    /// A new run of a bAbI preset, untrained (its seed's initialisation). The data folder is
    /// the config's, else `COMMNET_BABI_DIR`.
    pub fn untrained(cfg: &ExperimentConfig) -> Result<StoryView, String> {
        let TaskConfig::Babi(b) = &cfg.task else {
            return Err(format!("{} is not a bAbI experiment", cfg.name));
        };
        let mut b = b.clone();
        if b.data.dir.is_none() {
            b.data.dir = std::env::var_os("COMMNET_BABI_DIR").map(PathBuf::from);
        }
        let t = BabiTrainer::new(cfg.clone(), b.clone(), 1).map_err(|e| {
            format!("{e} (name the bAbI folder with --babi-dir or COMMNET_BABI_DIR)")
        })?;
        let summary = BabiSummary {
            tasks: b.data.tasks.clone(),
            model: if b.model.comm {
                "CommNet"
            } else {
                "Independent"
            },
            ..BabiSummary::default()
        };
        let source = format!("{} (untrained, seed {})", cfg.name, cfg.seed);
        let mut v = Self::new(None, source, t.model, t.data, summary)?;
        v.name = cfg.name.clone();
        Ok(v)
    }

    fn new(
        run: Option<String>,
        source: String,
        model: BabiModel,
        data: BabiData,
        summary: BabiSummary,
    ) -> Result<StoryView, String> {
        let q = data
            .test
            .first()
            .ok_or("the bAbI data has no test questions")?;
        let trace = trace_question(&model, &data, q, &[]).ok_or("a test question has no story")?;
        Ok(StoryView {
            run,
            name: String::new(),
            source,
            model,
            data,
            summary,
            index: 0,
            selected: 0,
            hidden: Vec::new(),
            trace,
        })
    }

    /// The 1-based number of test question `i`'s story among the test stories.
    pub fn story_number(&self, i: usize) -> usize {
        let qs = &self.data.test[..=i.min(self.data.test.len() - 1)];
        1 + qs.windows(2).filter(|w| w[0].story != w[1].story).count()
    }

    pub fn n_questions(&self) -> usize {
        self.data.test.len()
    }

    /// Re-run the question on show with the current hidden sentences.
    fn retrace(&mut self) -> bool {
        let q = &self.data.test[self.index];
        match trace_question(&self.model, &self.data, q, &self.hidden) {
            Some(t) => {
                self.trace = t;
                true
            }
            None => false,
        }
    }

    /// Show test question `i` (clamped), every sentence shown again.
    pub fn jump(&mut self, i: usize) {
        self.index = i.min(self.n_questions() - 1);
        self.hidden.clear();
        self.retrace();
        self.selected = self.selected.min(self.trace.agents.len().saturating_sub(1));
    }

    pub fn step(&mut self, delta: isize) {
        let last = self.n_questions() as isize - 1;
        self.jump((self.index as isize + delta).clamp(0, last) as usize);
    }

    /// The first question of the next (`delta` 1) or previous (-1) story.
    pub fn step_story(&mut self, delta: isize) {
        let qs = &self.data.test;
        let cur = qs[self.index].story;
        let i = if delta > 0 {
            (self.index..qs.len()).find(|&i| qs[i].story != cur)
        } else {
            let prev = (0..self.index).rev().find(|&i| qs[i].story != cur);
            prev.map(|p| {
                let s = qs[p].story;
                (0..=p)
                    .rev()
                    .take_while(|&i| qs[i].story == s)
                    .last()
                    .unwrap_or(p)
            })
        };
        if let Some(i) = i {
            self.jump(i);
        }
    }

    /// The next test question (after the one on show, wrapping) the model answers wrongly with
    /// every sentence shown; `false` when it answers all of them rightly.
    pub fn next_wrong(&mut self) -> bool {
        let n = self.n_questions();
        for k in 1..=n {
            let i = (self.index + k) % n;
            let q = &self.data.test[i];
            if let Some(t) = trace_question(&self.model, &self.data, q, &[])
                && t.predicted != q.answer
            {
                self.jump(i);
                return true;
            }
        }
        false
    }

    pub fn select(&mut self, delta: isize) {
        let last = self.trace.agents.len() as isize - 1;
        self.selected = (self.selected as isize + delta).clamp(0, last.max(0)) as usize;
    }

    /// Hide the selected sentence, or show it again; the answer is re-computed. `Err` when it is
    /// the last one shown (a question needs a sentence to be answered from).
    pub fn toggle_hidden(&mut self) -> Result<bool, String> {
        let i = self.selected;
        if self.hidden.len() < self.trace.agents.len() {
            self.hidden.resize(self.trace.agents.len(), false);
        }
        self.hidden[i] = !self.hidden[i];
        if !self.retrace() {
            self.hidden[i] = false;
            return Err("the last sentence shown stays: the question needs one".into());
        }
        Ok(self.hidden[i])
    }

    /// Show every sentence again.
    pub fn restore(&mut self) {
        self.hidden.clear();
        self.retrace();
    }

    /// The preset to name when telling how to train this experiment.
    pub fn preset_hint(&self) -> &str {
        if self.name.is_empty() {
            "NAME"
        } else {
            &self.name
        }
    }

    /// A word of the vocabulary.
    pub fn word(&self, w: u32) -> &str {
        self.data
            .vocab
            .words
            .get(w as usize)
            .map_or("?", String::as_str)
    }
}

impl App {
    /// The Story view's keys: the Episode view's for stepping (←/→ a question, Home/End the
    /// first and last, ↑/↓ a sentence), and taking the wheel (space hides or shows a sentence).
    pub(super) fn story_key(&mut self, k: KeyEvent) {
        let Some(v) = &mut self.story else {
            self.message = Some("no bAbI run open: open one from the Runs view (3)".into());
            return;
        };
        match k.code {
            KeyCode::Right | KeyCode::Char('l') => v.step(1),
            KeyCode::Left | KeyCode::Char('h') => v.step(-1),
            KeyCode::Home => v.jump(0),
            KeyCode::End => v.jump(usize::MAX),
            KeyCode::PageDown => v.step(10),
            KeyCode::PageUp => v.step(-10),
            KeyCode::Char('n') => v.step_story(1),
            KeyCode::Char('N') => v.step_story(-1),
            KeyCode::Down | KeyCode::Char('j') => v.select(1),
            KeyCode::Up | KeyCode::Char('k') => v.select(-1),
            // `w` jumps in the guard; the message only when there is nowhere to jump.
            KeyCode::Char('w') if !v.next_wrong() => {
                self.message = Some("the model answers every test question rightly".into());
            }
            KeyCode::Char(' ') | KeyCode::Enter => {
                let i = v.selected;
                self.message = Some(match v.toggle_hidden() {
                    Ok(h) => format!(
                        "sentence {} {}: the model now answers {} ({:.3})",
                        v.trace.agents[i].statement + 1,
                        if h { "hidden" } else { "shown again" },
                        v.word(v.trace.predicted),
                        v.trace.probs[v.trace.predicted as usize]
                    ),
                    Err(e) => e,
                });
            }
            KeyCode::Char('x') => {
                v.restore();
                self.message = Some("every sentence shown again".into());
            }
            _ => {}
        }
    }
}
