//! Environments: the paper's tasks, each a multi-agent game in the PettingZoo-Parallel spirit.
//!
//! This folder depends on nothing else in the crate: an environment knows nothing of models or
//! training. Every environment owns its seeded RNG, so an episode is a pure function of the seed
//! given to [`Env::reset`] and of the actions it receives.
//!
//! Observations are *sparse*: the list of active input indices of one agent (one-hot words over a
//! vocabulary, see original-code-notes section 1). The model's encoder consumes them as an
//! embedding bag, which equals multiplying the binary vector but is far cheaper.

pub mod combat;
pub mod levers;
pub mod render;
pub mod traffic;

/// What a model must know about an environment to control it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EnvSpec {
    /// Number of agent slots J (N_max for traffic). Slots may be inactive.
    pub n_slots: usize,
    /// Size of the (sparse) input vocabulary: every observation index is `< input_dim`.
    pub input_dim: usize,
    /// Sizes of the softmax action heads (one entry per head; traffic has `[2]`).
    pub action_heads: Vec<usize>,
    /// Fixed episode length in steps (the loop always runs all of them; inactive slots are masked).
    pub max_steps: usize,
}

/// A multi-agent environment with a fixed number of slots.
///
/// The step protocol mirrors the original code's `train_batch` loop (notes 4.1): read the active
/// mask and observations, act, then the environment updates and returns per-slot rewards for the
/// slots that were active at the start of the step.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;
    /// Start a new episode; everything random in it derives from `seed`.
    fn reset(&mut self, seed: u64);
    /// Whether slot `slot` holds a live agent now.
    fn active(&self, slot: usize) -> bool;
    /// Append the active input indices of `slot` to `out` (nothing for an inactive slot).
    fn observe(&self, slot: usize, out: &mut Vec<u32>);
    /// Grid position (row, column), 1-indexed, of an active slot; used for local communication.
    fn position(&self, slot: usize) -> Option<(i32, i32)>;
    /// Apply one action per (slot, head), laid out slot-major: `actions[slot * n_heads + head]`.
    /// Actions of inactive slots are ignored. Writes each slot's reward for this step into
    /// `rewards` (zero for slots inactive at the start of the step) and returns `true` once the
    /// episode is over.
    fn step(&mut self, actions: &[usize], rewards: &mut [f32]) -> bool;
    /// Rewards given once at the end of the episode (combat); zero by default.
    fn terminal_rewards(&self, rewards: &mut [f32]) {
        rewards.iter_mut().for_each(|r| *r = 0.0);
    }
    /// Whether the episode counts as a success (traffic: no collision; levers: all distinct).
    fn success(&self) -> bool;
    /// Set the curriculum hardness h in [0, 1] (notes 4.6); a no-op for tasks without one.
    fn set_curriculum(&mut self, _h: f64) {}
    /// The task's headline score of the finished episode (levers: the code's
    /// (distinct - 1)/(m - 1); by default 1 for a success, 0 otherwise).
    fn score(&self) -> f64 {
        self.success() as u8 as f64
    }
    /// The paper text's version of the score where it differs (levers: distinct / m).
    fn paper_score(&self) -> f64 {
        self.score()
    }
    /// Supervised targets, one action per slot, for tasks that have them (levers: ID ranks).
    /// Returns `false` when the task has none.
    fn supervised_targets(&self, _out: &mut Vec<u32>) -> bool {
        false
    }
    /// The current curriculum value shown in metrics (traffic: p_arrive); `None` without one.
    fn curriculum_value(&self) -> Option<f64> {
        None
    }
    /// The current state as a styled character grid (the TUI and `commnet play` draw this).
    fn render(&self) -> render::TextGrid {
        render::TextGrid::new(0, 0)
    }
    /// A short description of a slot's agent (traffic: its route; levers: its ID).
    fn describe(&self, _slot: usize) -> String {
        String::new()
    }
    /// Where grid cell (row, column), 1-indexed, is drawn in [`Env::render`]'s grid: the
    /// character row and column of its first character, and characters per cell.
    fn grid_origin(&self, _cell: (i32, i32)) -> Option<(usize, usize, usize)> {
        None
    }
    /// The agents' vision radius v in cells, for drawing vision windows.
    fn vision(&self) -> Option<i32> {
        None
    }
    /// Names of the action values of head 0 (for tables).
    fn action_names(&self) -> Vec<String> {
        (0..self.spec().action_heads.first().copied().unwrap_or(0))
            .map(|a| a.to_string())
            .collect()
    }
}
