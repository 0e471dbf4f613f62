//! Lever pulling (paper section 4.2, original-code §3.1): m agents drawn from a pool of N see only their
//! own ID and must each pull a different one of m levers, in a single round.

use super::render::{CellStyle, Scene, TextGrid};
use super::{Env, EnvSpec, EnvView};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Lever game settings. Defaults are the paper's and the README replication's: m = 5 levers,
/// 5 agents per game, a pool of N = 500 IDs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeversConfig {
    /// Pool size N.
    pub pool: usize,
    /// Number of levers m.
    pub levers: usize,
    /// Agents per game (the code's `--apg`; equal to m in the paper).
    pub agents: usize,
}

impl Default for LeversConfig {
    fn default() -> Self {
        Self {
            pool: 500,
            levers: 5,
            agents: 5,
        }
    }
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum LeversConfigError {
    #[error("task.levers must be at least 2")]
    Levers,
    #[error("task.agents must be at least 2")]
    Agents,
    #[error("task.pool must be at least task.agents")]
    Pool,
}

impl LeversConfig {
    pub fn validate(&self) -> Result<(), LeversConfigError> {
        if self.levers < 2 {
            return Err(LeversConfigError::Levers);
        }
        if self.agents < 2 {
            return Err(LeversConfigError::Agents);
        }
        if self.pool < self.agents {
            return Err(LeversConfigError::Pool);
        }
        Ok(())
    }
}

/// One lever game.
pub struct Levers {
    cfg: LeversConfig,
    spec: EnvSpec,
    rng: SmallRng,
    ids: Vec<u32>,
    pulled: Vec<usize>,
    done: bool,
}

impl Levers {
    pub fn new(cfg: LeversConfig) -> Self {
        let spec = EnvSpec {
            n_slots: cfg.agents,
            input_dim: cfg.pool,
            action_heads: vec![cfg.levers],
            max_steps: 1,
        };
        Self {
            ids: vec![0; cfg.agents],
            pulled: vec![usize::MAX; cfg.agents],
            cfg,
            spec,
            rng: SmallRng::seed_from_u64(0),
            done: false,
        }
    }

    /// The agents' IDs (0-based), drawn independently *with replacement* as in the code's
    /// `make_batch` (original-code §3.1), so a game can hold the same ID twice.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Levers pulled in the last step (`usize::MAX` before it).
    pub fn pulled(&self) -> &[usize] {
        &self.pulled
    }

    /// The supervised target of each agent: its rank by ID among the game's agents (smallest ID
    /// pulls lever 0; ties follow a stable sort, original-code §3.1), capped at m - 1.
    pub fn targets(&self, out: &mut Vec<u32>) {
        out.clear();
        out.resize(self.ids.len(), 0);
        let mut order: Vec<usize> = (0..self.ids.len()).collect();
        order.sort_by_key(|&j| self.ids[j]);
        for (rank, &j) in order.iter().enumerate() {
            out[j] = rank.min(self.cfg.levers - 1) as u32;
        }
    }

    /// Number of distinct levers pulled.
    pub fn distinct(&self) -> usize {
        let mut seen = vec![false; self.cfg.levers];
        self.pulled
            .iter()
            .filter(|&&l| l < self.cfg.levers)
            .for_each(|&l| seen[l] = true);
        seen.iter().filter(|&&s| s).count()
    }

    /// The original code's score, (distinct - 1) / (m - 1): what Table 1 reports (original-code §3.1).
    pub fn code_score(&self) -> f64 {
        (self.distinct() as f64 - 1.0).max(0.0) / (self.cfg.levers as f64 - 1.0)
    }

    /// The paper text's score, distinct / m.
    pub fn paper_score(&self) -> f64 {
        self.distinct() as f64 / self.cfg.levers as f64
    }
}

impl Env for Levers {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) {
        self.rng = SmallRng::seed_from_u64(seed);
        for id in &mut self.ids {
            *id = self.rng.random_range(0..self.cfg.pool as u32);
        }
        self.pulled.iter_mut().for_each(|p| *p = usize::MAX);
        self.done = false;
    }

    fn active(&self, _slot: usize) -> bool {
        !self.done
    }

    fn observe(&self, slot: usize, out: &mut Vec<u32>) {
        if !self.done {
            out.push(self.ids[slot]);
        }
    }

    fn position(&self, _slot: usize) -> Option<(i32, i32)> {
        None
    }

    /// Every agent receives the same reward (distinct - 1) / (m - 1) (original-code §3.1 `get_reward`).
    fn step(&mut self, actions: &[usize], rewards: &mut [f32]) -> bool {
        self.pulled.copy_from_slice(&actions[..self.cfg.agents]);
        let r = self.code_score() as f32;
        rewards.iter_mut().for_each(|x| *x = r);
        self.done = true;
        true
    }

    fn success(&self) -> bool {
        self.distinct() == self.cfg.levers.min(self.cfg.agents)
    }

    fn score(&self) -> f64 {
        self.code_score()
    }

    fn paper_score(&self) -> f64 {
        Levers::paper_score(self)
    }

    fn supervised_targets(&self, out: &mut Vec<u32>) -> bool {
        self.targets(out);
        true
    }

    fn view(&self) -> &dyn EnvView {
        self
    }
}

impl EnvView for Levers {
    /// No map (agents have no position); the actions are the levers `L0..L{m-1}`.
    fn scene(&self) -> Scene {
        Scene {
            map: None,
            action_names: (0..self.cfg.levers).map(|l| format!("L{l}")).collect(),
        }
    }

    /// One line per agent: its ID and, once pulled, its lever drawn on a row of m levers. Agents
    /// are numbered from 1, as every view numbers them; levers keep their action index `L0..`.
    fn render(&self) -> TextGrid {
        let m = self.cfg.levers;
        let width = 16 + 3 * m;
        let mut g = TextGrid::new(width, self.cfg.agents + 2);
        let header: String = (0..m).map(|l| format!("L{l:<2}")).collect();
        g.put_str(0, 16, &header, CellStyle::Road);
        let mut count = vec![0usize; m];
        self.pulled
            .iter()
            .filter(|&&l| l < m)
            .for_each(|&l| count[l] += 1);
        for (j, &id) in self.ids.iter().enumerate() {
            let row = j + 1;
            g.put_str(
                row,
                0,
                &format!("agent {} id {id:>3}", j + 1),
                CellStyle::Car {
                    color_index: j as u8,
                },
            );
            for (l, &n_pulls) in count.iter().enumerate() {
                let pulled = self.pulled[j] == l;
                let style = match (pulled, n_pulls > 1) {
                    (true, true) => CellStyle::Collision,
                    (true, false) => CellStyle::Car {
                        color_index: j as u8,
                    },
                    _ => CellStyle::Empty,
                };
                g.put_str(row, 16 + 3 * l, if pulled { " # " } else { " . " }, style);
            }
        }
        let status = if self.done {
            format!("{} distinct of {m}", self.distinct())
        } else {
            "choosing...".to_string()
        };
        g.put_str(self.cfg.agents + 1, 0, &status, CellStyle::Highlight);
        g
    }

    fn describe(&self, slot: usize) -> String {
        format!("id {}", self.ids[slot])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_and_targets() {
        let mut g = Levers::new(LeversConfig::default());
        g.reset(3);
        g.ids.copy_from_slice(&[40, 7, 300, 7, 12]);
        let mut t = Vec::new();
        g.targets(&mut t);
        assert_eq!(t, vec![3, 0, 4, 1, 2], "ranks by ID, ties in slot order");
        let mut r = vec![0.0; 5];
        assert!(g.step(&[0, 1, 1, 4, 4], &mut r));
        assert_eq!(g.distinct(), 3);
        assert!((r[0] - 0.5).abs() < 1e-6 && r.iter().all(|&x| x == r[0]));
        assert!((g.paper_score() - 0.6).abs() < 1e-12);
        assert!(!g.success());
    }

    #[test]
    fn the_scene_names_the_levers_and_has_no_map() {
        let g = Levers::new(LeversConfig {
            levers: 3,
            ..LeversConfig::default()
        });
        let scene = g.view().scene();
        assert_eq!(scene.map, None);
        assert_eq!(scene.action_names, ["L0", "L1", "L2"]);
    }

    #[test]
    fn the_grid_numbers_agents_from_one() {
        let mut g = Levers::new(LeversConfig::default());
        g.reset(3);
        g.ids.copy_from_slice(&[40, 7, 300, 7, 12]);
        let text = g.view().render().to_string();
        let rows: Vec<&str> = text.lines().collect();
        assert!(rows[1].starts_with("agent 1 id  40"), "{text}");
        assert!(rows[5].starts_with("agent 5 id  12"), "{text}");
        assert!(!text.contains("agent 0"), "{text}");
    }

    #[test]
    fn random_play_scores_chance() {
        // Chance on the code's metric is 0.590 (original-code §3.1): E[distinct] = 5 (1 - (4/5)^5) = 3.3616.
        let mut g = Levers::new(LeversConfig::default());
        let mut rng = SmallRng::seed_from_u64(1);
        let (mut code, mut paper) = (0.0, 0.0);
        let n = 40_000;
        let mut r = vec![0.0; 5];
        for i in 0..n {
            g.reset(i);
            let a: Vec<usize> = (0..5).map(|_| rng.random_range(0..5)).collect();
            g.step(&a, &mut r);
            code += g.code_score();
            paper += g.paper_score();
        }
        assert!(
            (code / n as f64 - 0.5904).abs() < 0.005,
            "{}",
            code / n as f64
        );
        assert!((paper / n as f64 - 0.6723).abs() < 0.005);
    }

    #[test]
    fn same_seed_same_game() {
        let mut a = Levers::new(LeversConfig::default());
        let mut b = Levers::new(LeversConfig::default());
        a.reset(77);
        b.reset(77);
        assert_eq!(a.ids(), b.ids());
        b.reset(78);
        assert_ne!(a.ids(), b.ids());
    }
}
