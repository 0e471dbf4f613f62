//! The episode player: a policy, a seed, recorded frames, a cursor, and forced actions.
//!
//! Stepping back and forth moves a cursor over recorded frames. Taking the wheel adds a forced
//! action for the selected agent at the current step and re-records the episode with the same
//! seed: every step before it is identical (the environment and the sampler draw from their own
//! seeded streams), and the episode diverges from there.

use crate::analysis::record::{EpisodeRecord, record_episodes};
use crate::envs::Scene;
use crate::train::Trainer;

pub struct Player {
    pub trainer: Trainer,
    /// The task's drawing geometry (vision, cell origins, action names), from the recording's
    /// header, so drawing never needs the environment.
    pub scene: Scene,
    /// Where the policy came from (run id and epoch, or "untrained").
    pub source: String,
    pub seed: u64,
    pub hardness: f64,
    pub overrides: Vec<(usize, usize, usize, u32)>,
    pub record: EpisodeRecord,
    pub frame: usize,
    pub playing: bool,
    /// Index into the current frame's agents.
    pub selected: usize,
    /// The action `Enter` forces (cycled with `[` / `]`).
    pub pick: u32,
    /// The attention round the view shows (`r` cycles; `usize::MAX`: the last).
    pub round: usize,
}

/// How agents are numbered on screen: from 1, as the traffic grid draws cars and its
/// vocabulary names them (`agent{slot+1}`).
pub fn agent_number(slot: usize) -> usize {
    slot + 1
}

impl Player {
    pub fn new(trainer: Trainer, source: String, seed: u64) -> Player {
        let hardness = 1.0;
        let (scene, record) = Self::play(&trainer, seed, hardness, &[]);
        Player {
            trainer,
            scene,
            source,
            seed,
            hardness,
            overrides: Vec::new(),
            record,
            frame: 0,
            playing: false,
            selected: 0,
            pick: 0,
            round: usize::MAX,
        }
    }

    fn play(
        tr: &Trainer,
        seed: u64,
        hardness: f64,
        overrides: &[(usize, usize, usize, u32)],
    ) -> (Scene, EpisodeRecord) {
        let rec = record_episodes(tr, 1, seed, hardness, overrides);
        let episode = rec.episodes.into_iter().next();
        (rec.scene, episode.expect("one episode recorded"))
    }

    pub fn n_frames(&self) -> usize {
        self.record.frames.len()
    }

    pub fn step(&mut self, delta: isize) {
        let last = self.n_frames().saturating_sub(1) as isize;
        self.frame = (self.frame as isize + delta).clamp(0, last) as usize;
        self.clamp_selection();
    }

    pub fn jump_start(&mut self) {
        self.frame = 0;
        self.clamp_selection();
    }

    pub fn jump_end(&mut self) {
        self.frame = self.n_frames().saturating_sub(1);
        self.clamp_selection();
    }

    fn clamp_selection(&mut self) {
        let n = self
            .record
            .frames
            .get(self.frame)
            .map_or(0, |f| f.agents.len());
        if n == 0 {
            self.selected = 0;
        } else if self.selected >= n {
            self.selected = n - 1;
        }
    }

    pub fn select(&mut self, delta: isize) {
        let n = self
            .record
            .frames
            .get(self.frame)
            .map_or(0, |f| f.agents.len()) as isize;
        if n > 0 {
            self.selected = ((self.selected as isize + delta).rem_euclid(n)) as usize;
        }
    }

    /// Actions one agent chooses from (the first action head's).
    pub fn n_actions(&self) -> u32 {
        self.record
            .frames
            .iter()
            .flat_map(|f| f.agents.iter())
            .find_map(|a| a.probs.first().map(|p| p.len() as u32))
            .unwrap_or(self.scene.action_names.len() as u32)
    }

    /// Cycle the action `Enter` forces by `delta` (wrapping).
    pub fn cycle_pick(&mut self, delta: i32) {
        let n = self.n_actions().max(1) as i32;
        self.pick = (self.pick as i32 + delta).rem_euclid(n) as u32;
    }

    /// Name of action `a` (its number when the task names none).
    pub fn action_name(&self, a: u32) -> String {
        self.scene
            .action_names
            .get(a as usize)
            .cloned()
            .unwrap_or_else(|| a.to_string())
    }

    /// Attention rounds of the selected agent at the current frame (0 without attention).
    pub fn rounds(&self) -> usize {
        self.record
            .frames
            .get(self.frame)
            .and_then(|f| f.agents.get(self.selected))
            .map_or(0, |a| a.attention.len())
    }

    /// Show the next attention round (wrapping); `false` when there is one round or none.
    pub fn cycle_round(&mut self) -> bool {
        let n = self.rounds();
        if n < 2 {
            return false;
        }
        self.round = (self.round.min(n - 1) + 1) % n;
        true
    }

    /// Another seed: a fresh episode, overrides cleared.
    pub fn reseed(&mut self, seed: u64) {
        self.seed = seed;
        self.overrides.clear();
        self.record = Self::play(&self.trainer, seed, self.hardness, &[]).1;
        self.frame = 0;
        self.clamp_selection();
    }

    /// Force the selected agent's action at the current step and re-simulate.
    /// Returns `false` when there is nothing to steer (final frame, dead or no agent).
    pub fn take_wheel(&mut self, action: u32) -> bool {
        let Some(f) = self.record.frames.get(self.frame) else {
            return false;
        };
        let Some(a) = f.agents.get(self.selected) else {
            return false;
        };
        if !a.alive || self.frame + 1 >= self.n_frames() {
            return false;
        }
        let n_actions = a.probs.first().map_or(0, |p| p.len()) as u32;
        if action >= n_actions {
            return false;
        }
        let (t, slot) = (f.t, a.slot);
        self.overrides
            .retain(|&(ot, _, os, _)| !(ot == t && os == slot));
        self.overrides.push((t, 0, slot, action));
        self.record = Self::play(&self.trainer, self.seed, self.hardness, &self.overrides).1;
        self.clamp_selection();
        true
    }
}
