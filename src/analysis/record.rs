//! Recorded episodes: every step of played episodes, with what each agent saw, chose and said.
//!
//! # File format (version 2)
//! A JSON document `{"format_version": 2, "task": .., "model": .., "run": .., "scene": ..,
//! "episodes": [...]}`. The header's `scene` is the task's drawing geometry ([`Scene`]: the map's
//! height and width in cells, characters per cell, the vision radius, the action names; `map` is
//! `null` for levers), so a reader draws vision windows and action names without rebuilding the
//! environment. Each episode holds `eval_seed`, `index`, `success`, `total_reward` and `frames`:
//! one frame per step *before* the agents act, plus a final frame after the last step. A frame
//! holds the grid as text rows (`grid`) with a parallel string of style codes (`styles`, one
//! character per grid character: ` ` empty, `r` road, `s` source, `b` block, `c` car, `k` braking
//! car, `x` collision, `h` highlight; cars carry their slot in `colors`), each slot's reward of
//! the step, and one record per agent column: slot, alive, grid position, description (route),
//! the action probabilities of every head, the action taken, the baseline b(s), the final hidden
//! state h and the outgoing communication vector of every hop that sends one (C h + b_C for the
//! linear cell, raw h for LSTM and the deep cell), with its norm, and the task's named values
//! (`columns`: combat's `hp`, `cd`, `target`); for a model with targeted attention the weights
//! it gave itself and each agent it heard in every round (`attention`, `[slot, weight]` pairs),
//! and for a model with a gate the gate it drew (`gate`); both are left out when the model has
//! none, so files without them read unchanged. Combat frames also hold a `trace`
//! ([`crate::envs::StepTrace`]): every unit's cell, health, cooldown and alive flag, and what the
//! step before the frame did (the initiative order, the bots' random draws, every unit's
//! command, the hits), so each frame's state re-derives from the previous frame's with the
//! marines' recorded actions.
//!
//! Version 1 is version 2 without `scene`; [`EpisodeFile::from_json`] reads it by rebuilding the
//! geometry from the header's `task`.

use crate::envs::render::{CellStyle, GridCell, Scene, TextGrid};
use crate::model::controller::column;
use crate::train::rollout::StepView;
use crate::train::{TaskConfig, Trainer};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The recorded-episode format this build writes and the newest it reads.
pub const FORMAT_VERSION: u32 = 2;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentFrame {
    pub slot: usize,
    pub alive: bool,
    pub pos: Option<(i32, i32)>,
    pub label: String,
    /// Probabilities per head.
    pub probs: Vec<Vec<f32>>,
    /// Action per head.
    pub action: Vec<u32>,
    pub baseline: f32,
    pub hidden: Vec<f32>,
    /// Outgoing communication vector per sending hop.
    pub messages: Vec<Vec<f32>>,
    /// Norm of the last hop's outgoing vector (0 when none is sent).
    pub comm_norm: f32,
    /// Slots this agent hears at this step.
    pub hears: Vec<usize>,
    /// The task's named values of the agent ([`crate::envs::EnvView::columns`]: combat's
    /// `hp`, `cd`, `target`); absent for tasks without any.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub columns: Vec<(String, String)>,
    /// Targeted attention (`model.comm = tarmac`): for each round (recurrent modules) or
    /// attending hop (MLP) of the step, in order, the agent's softmax weights a_ij over itself
    /// and the agents it hears, as `(slot, a_ij)`, itself first. Read off the rollout's own
    /// attention op; empty for the mean and for absent agents.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub attention: Vec<Vec<(usize, f32)>>,
    /// The communication gate (`model.gate`) the agent drew at this step: open means it speaks
    /// in the next exchange. Absent for models without a gate and for absent agents.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<bool>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub t: usize,
    pub grid: Vec<String>,
    pub styles: Vec<String>,
    pub colors: Vec<Vec<u8>>,
    pub rewards: Vec<f32>,
    pub agents: Vec<AgentFrame>,
    /// Every unit's state and what the step before this frame did (combat: the initiative
    /// order, the bots' random draws, every unit's command, the hits); absent for other tasks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<crate::envs::StepTrace>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub eval_seed: u64,
    pub index: usize,
    pub success: bool,
    pub total_reward: f32,
    pub frames: Vec<Frame>,
}

/// Played episodes with the geometry to draw them: what [`record_episodes`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    pub scene: Scene,
    pub episodes: Vec<EpisodeRecord>,
}

/// A recorded-episode file (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeFile {
    pub format_version: u32,
    pub task: serde_json::Value,
    pub model: serde_json::Value,
    pub run: Option<String>,
    pub scene: Scene,
    pub episodes: Vec<EpisodeRecord>,
}

/// Why a recorded-episode file cannot be read.
#[derive(Debug, Error)]
pub enum RecordingError {
    #[error("not a recorded-episode file: {0}")]
    Corrupt(String),
    #[error(
        "recorded episodes of a newer format (version {found}); this build reads versions 1 to {FORMAT_VERSION}"
    )]
    Newer { found: u64 },
    #[error(
        "recorded episodes of format version 1 carry no geometry, and their task cannot rebuild it: {0}"
    )]
    OldTask(String),
}

impl EpisodeFile {
    /// Parse a recorded-episode file of any version up to [`FORMAT_VERSION`], returned in the
    /// current format. Version 1 files have no `scene`: the geometry is a function of the task
    /// configuration alone, so it is rebuilt from their `task`.
    pub fn from_json(bytes: &[u8]) -> Result<EpisodeFile, RecordingError> {
        let corrupt = |e: serde_json::Error| RecordingError::Corrupt(e.to_string());
        let mut doc: serde_json::Value = serde_json::from_slice(bytes).map_err(corrupt)?;
        let found = doc
            .get("format_version")
            .ok_or_else(|| RecordingError::Corrupt("no `format_version`".into()))?
            .as_u64()
            .ok_or_else(|| RecordingError::Corrupt("`format_version` is not a number".into()))?;
        match found {
            0 => return Err(RecordingError::Corrupt("format version 0".into())),
            1 => {
                let task: TaskConfig = serde_json::from_value(doc["task"].clone())
                    .map_err(|e| RecordingError::OldTask(e.to_string()))?;
                crate::train::trainer::validate_task(&task)
                    .map_err(|e| RecordingError::OldTask(e.to_string()))?;
                let scene = crate::train::trainer::make_env(&task).view().scene();
                let scene = serde_json::to_value(scene).map_err(corrupt)?;
                if let Some(obj) = doc.as_object_mut() {
                    obj.insert("scene".into(), scene);
                }
            }
            v if v > FORMAT_VERSION as u64 => return Err(RecordingError::Newer { found }),
            _ => {}
        }
        let mut file: EpisodeFile = serde_json::from_value(doc).map_err(corrupt)?;
        file.format_version = FORMAT_VERSION;
        Ok(file)
    }
}

fn style_code(s: CellStyle) -> (char, u8) {
    match s {
        CellStyle::Empty => (' ', 0),
        CellStyle::Road => ('r', 0),
        CellStyle::Source => ('s', 0),
        CellStyle::Block => ('b', 0),
        CellStyle::Car { color_index } => ('c', color_index),
        CellStyle::Braking { color_index } => ('k', color_index),
        CellStyle::Collision => ('x', 0),
        CellStyle::Highlight => ('h', 0),
    }
}

fn style_from(code: char, color: u8) -> CellStyle {
    match code {
        'r' => CellStyle::Road,
        's' => CellStyle::Source,
        'b' => CellStyle::Block,
        'c' => CellStyle::Car { color_index: color },
        'k' => CellStyle::Braking { color_index: color },
        'x' => CellStyle::Collision,
        'h' => CellStyle::Highlight,
        _ => CellStyle::Empty,
    }
}

impl Frame {
    fn with_grid(t: usize, g: &TextGrid) -> Frame {
        let mut grid = Vec::with_capacity(g.height);
        let mut styles = Vec::with_capacity(g.height);
        let mut colors = Vec::with_capacity(g.height);
        for r in 0..g.height {
            let row = &g.cells[r * g.width..(r + 1) * g.width];
            grid.push(row.iter().map(|c| c.ch).collect());
            styles.push(row.iter().map(|c| style_code(c.style).0).collect());
            colors.push(row.iter().map(|c| style_code(c.style).1).collect());
        }
        Frame {
            t,
            grid,
            styles,
            colors,
            rewards: Vec::new(),
            agents: Vec::new(),
            trace: None,
        }
    }

    /// The grid back as styled characters.
    pub fn text_grid(&self) -> TextGrid {
        let height = self.grid.len();
        let width = self.grid.first().map_or(0, |r| r.chars().count());
        let mut g = TextGrid::new(width, height);
        for (r, (row, st)) in self.grid.iter().zip(&self.styles).enumerate() {
            for (c, (ch, code)) in row.chars().zip(st.chars()).enumerate() {
                let color = self
                    .colors
                    .get(r)
                    .and_then(|v| v.get(c))
                    .copied()
                    .unwrap_or(0);
                g.set(
                    r,
                    c,
                    GridCell {
                        ch,
                        style: style_from(code, color),
                    },
                );
            }
        }
        g
    }
}

/// Play `episodes` episodes of the trainer's current policy from evaluation seed stream
/// `eval_seed` (at curriculum hardness `hardness`) and record every step, with the task's
/// drawing geometry. `overrides` forces head-0 actions `(step, episode, slot, action)` ("take
/// the wheel").
pub fn record_episodes(
    tr: &Trainer,
    episodes: usize,
    eval_seed: u64,
    hardness: f64,
    overrides: &[(usize, usize, usize, u32)],
) -> Recording {
    let mut recs: Vec<EpisodeRecord> = (0..episodes)
        .map(|i| EpisodeRecord {
            eval_seed,
            index: i,
            success: false,
            total_reward: 0.0,
            frames: Vec::new(),
        })
        .collect();
    let (_, shard) = tr.play_with(
        episodes,
        eval_seed,
        hardness,
        overrides,
        &mut |v: StepView<'_, '_>| {
            for (e, rec) in recs.iter_mut().enumerate() {
                let env = &v.envs[e];
                let mut f = Frame::with_grid(v.t, &env.view().render());
                f.trace = env.view().trace();
                let n_heads = v.out.log_probs.len();
                let gr = v.heard;
                for c in 0..v.col_ep.len() {
                    if v.col_ep[c] as usize != e {
                        continue;
                    }
                    let slot = v.col_slot[c] as usize;
                    let probs: Vec<Vec<f32>> = v
                        .out
                        .log_probs
                        .iter()
                        .map(|&lp| {
                            column(v.graph.value(lp), c)
                                .iter()
                                .map(|x| x.exp())
                                .collect()
                        })
                        .collect();
                    let messages: Vec<Vec<f32>> = v
                        .out
                        .messages
                        .iter()
                        .map(|&m| column(v.graph.value(m), c).to_vec())
                        .collect();
                    let comm_norm = if v.alive[c] {
                        messages
                            .last()
                            .map_or(0.0, |m| m.iter().map(|x| x * x).sum::<f32>().sqrt())
                    } else {
                        0.0
                    };
                    let hears = (gr.offsets()[c] as usize..gr.offsets()[c + 1] as usize)
                        .map(|k| v.col_slot[gr.senders()[k] as usize] as usize)
                        .collect();
                    let attention = if v.alive[c] {
                        v.out
                            .attention
                            .iter()
                            .filter_map(|&r| v.graph.attention_weights(r))
                            .map(|w| w.of(c).map(|(s, a)| (v.col_slot[s] as usize, a)).collect())
                            .collect()
                    } else {
                        Vec::new()
                    };
                    let gate = v.gate.filter(|_| v.alive[c]).map(|g| g[c] == 1);
                    f.agents.push(AgentFrame {
                        slot,
                        alive: v.alive[c],
                        pos: if v.alive[c] { env.position(slot) } else { None },
                        label: if v.alive[c] {
                            env.view().describe(slot)
                        } else {
                            String::new()
                        },
                        probs,
                        action: (0..n_heads).map(|h| v.actions[c * n_heads + h]).collect(),
                        baseline: v.graph.value(v.out.baseline)[(0, c)],
                        hidden: column(v.graph.value(v.out.hidden), c).to_vec(),
                        messages,
                        comm_norm,
                        hears,
                        columns: if v.alive[c] {
                            env.view()
                                .columns(slot)
                                .into_iter()
                                .map(|(k, v)| (k.to_string(), v))
                                .collect()
                        } else {
                            Vec::new()
                        },
                        attention,
                        gate,
                    });
                }
                rec.frames.push(f);
            }
        },
    );
    for (e, rec) in recs.iter_mut().enumerate() {
        for (t, f) in rec.frames.iter_mut().enumerate() {
            f.rewards = shard.step_rewards(e, t).to_vec();
        }
        let env = &shard.envs[e];
        let t = rec.frames.len();
        let mut last = Frame::with_grid(t, &env.view().render());
        last.trace = env.view().trace();
        rec.frames.push(last);
        rec.success = env.success();
        rec.total_reward = rec
            .frames
            .iter()
            .map(|f| f.rewards.iter().sum::<f32>())
            .sum::<f32>()
            + shard.terminal(e).iter().sum::<f32>();
    }
    // The geometry of one configuration is the same in every episode.
    let scene = match shard.envs.first() {
        Some(env) => env.view().scene(),
        None => crate::train::trainer::make_env(&tr.cfg.task).view().scene(),
    };
    Recording {
        scene,
        episodes: recs,
    }
}
