//! Environments: the paper's tasks, each a multi-agent game in the PettingZoo-Parallel spirit.
//!
//! This folder depends on nothing else in the crate: an environment knows nothing of models or
//! training. Every environment owns its seeded RNG, so an episode is a pure function of the seed
//! given to [`Env::reset`] and of the actions it receives.
//!
//! Observations are *sparse*: the list of active input indices of one agent (one-hot words over a
//! vocabulary, see original-code §2). The model's encoder consumes them as an
//! embedding bag, which equals multiplying the binary vector but is far cheaper.

pub mod combat;
pub mod levers;
pub mod render;
pub mod traffic;

pub use render::{MapGeometry, Scene, StepTrace, TextGrid, UnitTrace};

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

/// The simulation of a multi-agent environment with a fixed number of slots: everything the
/// trainer needs (stepping, rewards, scores, supervised targets, curriculum) and nothing about
/// drawing, which is [`EnvView`]'s.
///
/// The step protocol mirrors the original code's `train_batch` loop (original-code §5.1): read the active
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
    /// `rewards` (zero for slots inactive at the start of the step, except a charge on arrival
    /// where a task has one: IC3Net's junction, decisions §9) and returns `true` once the
    /// episode is over.
    fn step(&mut self, actions: &[usize], rewards: &mut [f32]) -> bool;
    /// Rewards given once at the end of the episode (combat); zero by default.
    fn terminal_rewards(&self, rewards: &mut [f32]) {
        rewards.iter_mut().for_each(|r| *r = 0.0);
    }
    /// Whether the episode counts as a success (traffic: no collision; levers: all distinct).
    fn success(&self) -> bool;
    /// Names of the task's own per-episode outcome values beyond success and score (combat:
    /// `win`, `draw`, `loss`, `enemy_health`); the trainer sums them over episodes and the
    /// metrics show their means under these names. None by default.
    fn outcome_names(&self) -> &'static [&'static str] {
        &[]
    }
    /// Add the finished episode's outcome values to `sums`, one per name of
    /// [`Env::outcome_names`], in that order.
    fn add_outcomes(&self, _sums: &mut [f64]) {}
    /// Set the curriculum hardness h in [0, 1] (original-code §5.6); a no-op for tasks without one.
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
    /// The same environment seen as a picture. The recorder watches the trainer's own
    /// environments as they step, so the simulation lends its drawing side rather than the
    /// trainer keeping a second object per episode; an implementation returns `self`.
    fn view(&self) -> &dyn EnvView;
}

/// What draws an environment: the TUI, `commnet play` and the episode recorder use it, the
/// trainer never does.
///
/// [`EnvView::scene`] is the fixed geometry, the same for every state of one configuration, so a
/// recording stores it once in its header and a front end draws a recorded episode (vision
/// windows, communication ranges, action names) without building the environment again.
/// [`EnvView::render`] and [`EnvView::describe`] depend on the current state and are recorded
/// per frame.
pub trait EnvView {
    /// The drawing geometry of this configuration.
    fn scene(&self) -> Scene;
    /// The current state as a styled character grid.
    fn render(&self) -> TextGrid;
    /// A short description of a slot's agent (traffic: its route; levers: its ID).
    fn describe(&self, slot: usize) -> String;
    /// Named values of a slot's agent for the agent table beside the map, in column order
    /// (combat: health, cooldown, target); none by default.
    fn columns(&self, _slot: usize) -> Vec<(&'static str, String)> {
        Vec::new()
    }
    /// Every unit's state and what the last step did, for tasks whose steps are sequential
    /// turns with random draws (combat); recorded per frame so a recording can be re-derived
    /// step by step. `None` by default.
    fn trace(&self) -> Option<StepTrace> {
        None
    }
}
