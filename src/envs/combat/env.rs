//! The [`Env`] and [`EnvView`] adapters of [`Combat`]: every method forwards to the game's
//! inherent API, so that the adapters alone follow changes of the traits.

use super::{CELL_CHARS, Combat, Outcome};
use crate::envs::render::{MapGeometry, Scene, TextGrid};
use crate::envs::{Env, EnvSpec, EnvView};

impl Env for Combat {
    fn spec(&self) -> &EnvSpec {
        self.env_spec()
    }

    fn reset(&mut self, seed: u64) {
        self.start(seed);
    }

    /// A marine is active while the game runs and it is in play: dead marines are masked out
    /// of communication, the loss and the baseline.
    fn active(&self, slot: usize) -> bool {
        self.is_active(slot)
    }

    fn observe(&self, slot: usize, out: &mut Vec<u32>) {
        self.observe_into(slot, out);
    }

    fn position(&self, slot: usize) -> Option<(i32, i32)> {
        self.is_active(slot).then(|| self.units()[slot].cell)
    }

    /// One step; every slot gets [`Combat::step_reward`] (zero with the code's terminal-only
    /// reward).
    fn step(&mut self, actions: &[usize], rewards: &mut [f32]) -> bool {
        let over = self.advance(actions);
        let r = self.step_reward();
        rewards.iter_mut().for_each(|x| *x = r);
        over
    }

    /// Every slot of the team, dead or alive, gets [`Combat::terminal_reward`].
    fn terminal_rewards(&self, rewards: &mut [f32]) {
        let r = self.terminal_reward();
        rewards.iter_mut().for_each(|x| *x = r);
    }

    /// A win: only the model's team has survivors.
    fn success(&self) -> bool {
        self.outcome() == Outcome::Win
    }

    /// The paper's Table 3 reports the win rate; beside it, the rates of a draw (a time-out
    /// included, as the paper counts it) and of a loss, and the bots' health left.
    fn outcome_names(&self) -> &'static [&'static str] {
        &["win", "draw", "loss", "enemy_health"]
    }

    fn add_outcomes(&self, sums: &mut [f64]) {
        let o = self.outcome();
        let values = [
            (o == Outcome::Win) as u8 as f64,
            matches!(o, Outcome::Draw | Outcome::TimeOut | Outcome::Running) as u8 as f64,
            (o == Outcome::Loss) as u8 as f64,
            self.health(super::Team::Bots) as f64,
        ];
        sums.iter_mut().zip(values).for_each(|(s, v)| *s += v);
    }

    fn view(&self) -> &dyn EnvView {
        self
    }
}

impl EnvView for Combat {
    /// The 15 x 15 map drawn [`CELL_CHARS`] characters per cell (the status rows below it are
    /// not cells), with the marines' vision radius and the action labels.
    fn scene(&self) -> Scene {
        let size = self.config().size as i32;
        Scene {
            map: Some(MapGeometry {
                height: size,
                width: size,
                cell_chars: CELL_CHARS,
                vision: self.config().vision as i32,
            }),
            action_names: self.action_labels(),
        }
    }

    fn render(&self) -> TextGrid {
        self.draw()
    }

    fn describe(&self, slot: usize) -> String {
        self.describe_unit(slot)
    }

    /// `hp` and `cd` of the slot's marine and its `target`: the nearest enemy with health left
    /// and its distance, `B2@1` (in range at 1).
    fn columns(&self, slot: usize) -> Vec<(&'static str, String)> {
        self.unit_columns(slot)
    }

    fn trace(&self) -> Option<crate::envs::StepTrace> {
        Some(self.step_trace())
    }
}
