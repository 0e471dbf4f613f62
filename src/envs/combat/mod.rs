//! The combat task (paper section 4.3.2): m marines controlled by the model fight m scripted
//! bots on a 15x15 map. The rules follow the authors' `CombatGame.lua` and `CombatAgent.lua`;
//! where the paper's text reads differently, its reading is a value of a config key
//! ([`CombatConfig`]). docs/combat.md lists the rules and every option.
//!
//! Units are numbered 0..2m: 0..m are the model's team (slot j controls unit j, words `agent1`..
//! `agent{m}` and `team1`), m..2m the bots (`agent{m+1}`.. `agent{2m}`, `team2`). Everything
//! here is an inherent API of [`Combat`]; the [`crate::envs::Env`] adapter is `env.rs` alone.

pub mod config;
mod draw;
mod env;
pub mod vocab;

#[cfg(test)]
mod tests;

use std::sync::Arc;

use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use thiserror::Error;

use super::EnvSpec;

pub use config::{BotTarget, CombatConfig, CombatConfigError, HealthPenalty, ShootSlots};
pub use draw::CELL_CHARS;
pub use vocab::CombatVocab;

/// Health every unit starts with.
pub const HEALTH: i32 = 3;
/// Health a hit removes.
pub const ATTACK: i32 = 1;
/// Firing range, Chebyshev: the 3x3 area around the shooter, its own cell included.
pub const FIRING_RANGE: i32 = 1;
/// What a shot sets the cooldown to. Every action then lowers it by one (the code's `regen`), so
/// the shooter shows cooldown 1 on the next step, cannot fire in it, and can the step after.
const COOLDOWN_AFTER_SHOT: u32 = 2;
/// Team reward per point of health the bots keep.
const HEALTH_COST: f32 = 0.1;
/// Team reward of a game not won (a loss, a draw or a time-out).
const NOT_WON_COST: f32 = 1.0;

/// Action 0..3: move one cell up (row - 1), down, left (column - 1), right.
pub const ACTION_UP: usize = 0;
pub const ACTION_DOWN: usize = 1;
pub const ACTION_LEFT: usize = 2;
pub const ACTION_RIGHT: usize = 3;
/// Action 4: do nothing (the code's `fumble`).
pub const ACTION_STAY: usize = 4;
/// Actions from 5 on shoot: with [`ShootSlots::AllUnits`] action 5 + k names unit k, with
/// [`ShootSlots::Enemies`] it names the k-th bot (unit m + k).
pub const ACTION_SHOOT: usize = 5;

/// A map cell (row, column), 1-indexed, (1, 1) at the top left.
pub type Cell = (i32, i32);

/// Chebyshev distance, the code's `distance_measure = 0`, used for range and sight alike.
pub fn chebyshev(a: Cell, b: Cell) -> i32 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

/// The two sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Team {
    /// The model's marines, `team1`.
    Model,
    /// The scripted bots, `team2`.
    Bots,
}

/// One unit's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unit {
    pub cell: Cell,
    /// Health; shots at a dead unit still count, so it can fall below zero.
    pub hp: i32,
    pub cooldown: u32,
    /// Out of play: set once `hp <= 0`, at the unit's own turn or at the end of the step. Until
    /// then a unit shot down earlier in the step still blocks and is still seen, as in the code.
    pub killed: bool,
}

/// A one-cell move.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Move {
    Up,
    Down,
    Left,
    Right,
}

impl Move {
    fn delta(self) -> (i32, i32) {
        match self {
            Move::Up => (-1, 0),
            Move::Down => (1, 0),
            Move::Left => (0, -1),
            Move::Right => (0, 1),
        }
    }
}

/// What a unit does at its turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Move(Move),
    Stay,
    /// Shoot unit k (any unit; naming one's own team is a no-op).
    Shoot(usize),
}

/// How the game stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Outcome {
    #[default]
    Running,
    /// Only the model's team has survivors.
    Win,
    /// Only the bots have survivors.
    Loss,
    /// Nobody survives (the rules cannot produce it: the last unit to fall is hit after its
    /// own turn and nobody acts after it; kept for scripted states).
    Draw,
    /// Both teams still stand after `max_steps` steps: a draw in the paper's terms.
    TimeOut,
}

/// Why a scripted change was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CombatSetError {
    #[error("unit {unit} out of range (there are {units} units)")]
    Unit { unit: usize, units: usize },
    #[error("cell ({0}, {1}) is off the map")]
    Cell(i32, i32),
    #[error("an initiative order must list every unit 0..{0} once")]
    Order(usize),
}

/// Word ids an observation needs, looked up once.
#[derive(Debug)]
struct Words {
    marine: u32,
    mana0: u32,
    shields0: u32,
    /// `agent{k+1}` per unit.
    agent: Vec<u32>,
    /// `health{h}` for h in -3..=10, at index h + 3.
    health: Vec<u32>,
    /// `cooldown{c}` for c in 0..=5.
    cooldown: Vec<u32>,
    /// `team1`, `team2`.
    team: [u32; 2],
    /// `ay{y}x{x}` per cell, row-major.
    ay: Vec<u32>,
}

#[derive(Debug)]
struct Static {
    cfg: CombatConfig,
    vocab: CombatVocab,
    words: Words,
}

/// The combat game. Cloning gives an independent copy, RNG included.
#[derive(Clone, Debug)]
pub struct Combat {
    stat: Arc<Static>,
    spec: EnvSpec,
    rng: SmallRng,
    units: Vec<Unit>,
    steps: usize,
    outcome: Outcome,
    /// The initiative order of the last step.
    order: Vec<usize>,
    /// A scripted order used instead of a random one (scenarios, tests).
    fixed_order: Option<Vec<usize>>,
    /// What each unit did on the last step (`None`: it was out of play at its turn).
    last: Vec<Option<Command>>,
    /// The last step's random draws after the order, (unit, value), and its hits.
    draws: Vec<(usize, f64)>,
    hits: Vec<(usize, usize)>,
    /// Draws to use instead of the RNG's, in order (re-deriving a recorded step).
    scripted_draws: Option<std::collections::VecDeque<f64>>,
}

impl Combat {
    /// Build the game; the error names the bad config key. The state is that of `start(0)`.
    pub fn new(cfg: CombatConfig) -> Result<Combat, CombatConfigError> {
        cfg.validate()?;
        let n = 2 * cfg.agents;
        let vocab = CombatVocab::new(n, cfg.size);
        let words = Words::new(&vocab, n, cfg.size);
        let side = 2 * cfg.vision + 1;
        let spec = EnvSpec {
            n_slots: cfg.agents,
            input_dim: side * side * vocab.len(),
            action_heads: vec![cfg.n_actions()],
            max_steps: cfg.max_steps,
        };
        let unit = Unit {
            cell: (1, 1),
            hp: HEALTH,
            cooldown: 0,
            killed: false,
        };
        let mut g = Combat {
            stat: Arc::new(Static { cfg, vocab, words }),
            spec,
            rng: SmallRng::seed_from_u64(0),
            units: vec![unit; n],
            steps: 0,
            outcome: Outcome::Running,
            order: (0..n).collect(),
            fixed_order: None,
            last: vec![None; n],
            draws: Vec::new(),
            hits: Vec::new(),
            scripted_draws: None,
        };
        g.start(0);
        Ok(g)
    }

    pub fn config(&self) -> &CombatConfig {
        &self.stat.cfg
    }

    pub fn vocab(&self) -> &CombatVocab {
        &self.stat.vocab
    }

    pub fn env_spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// m, units per team.
    pub fn agents(&self) -> usize {
        self.stat.cfg.agents
    }

    /// Every unit, the model's team first.
    pub fn units(&self) -> &[Unit] {
        &self.units
    }

    pub fn team_of(&self, unit: usize) -> Team {
        if unit < self.agents() {
            Team::Model
        } else {
            Team::Bots
        }
    }

    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    pub fn steps_done(&self) -> usize {
        self.steps
    }

    /// The initiative order of the last step.
    pub fn last_order(&self) -> &[usize] {
        &self.order
    }

    /// What each unit did on the last step; `None` for a unit out of play at its turn.
    pub fn last_commands(&self) -> &[Option<Command>] {
        &self.last
    }

    /// Units of `team` still in play.
    pub fn alive(&self, team: Team) -> usize {
        self.team_units(team)
            .filter(|&u| !self.units[u].killed)
            .count()
    }

    /// Health left on `team`, over the units in play.
    pub fn health(&self, team: Team) -> i32 {
        self.team_units(team)
            .filter(|&u| !self.units[u].killed)
            .map(|u| self.units[u].hp.max(0))
            .sum()
    }

    fn team_units(&self, team: Team) -> std::ops::Range<usize> {
        let m = self.agents();
        match team {
            Team::Model => 0..m,
            Team::Bots => m..2 * m,
        }
    }

    /// A new game (`CombatGame:place_agents`): each team's centre uniform on the map, each unit
    /// at the centre plus offsets uniform in [-d, d], clamped; no emptiness check, so units may
    /// share a cell. Health 3, cooldown 0. Everything random derives from `seed`.
    pub fn start(&mut self, seed: u64) {
        self.rng = SmallRng::seed_from_u64(seed);
        let size = self.stat.cfg.size as i32;
        let d = self.stat.cfg.dispersion as i32;
        let m = self.agents();
        for team in 0..2 {
            let centre = (
                self.rng.random_range(1..=size),
                self.rng.random_range(1..=size),
            );
            for u in team * m..(team + 1) * m {
                let dy = self.rng.random_range(-d..=d);
                let dx = self.rng.random_range(-d..=d);
                self.units[u] = Unit {
                    cell: (
                        (centre.0 + dy).clamp(1, size),
                        (centre.1 + dx).clamp(1, size),
                    ),
                    hp: HEALTH,
                    cooldown: 0,
                    killed: false,
                };
            }
        }
        self.steps = 0;
        self.outcome = Outcome::Running;
        self.last.iter_mut().for_each(|c| *c = None);
        self.order.clear();
        self.draws.clear();
        self.hits.clear();
    }

    /// Put unit `unit` at `cell` with `hp` and `cooldown` (scripted scenarios); a unit with
    /// `hp <= 0` is out of play. The game's outcome is not re-evaluated until the next step.
    pub fn place_unit(
        &mut self,
        unit: usize,
        cell: Cell,
        hp: i32,
        cooldown: u32,
    ) -> Result<(), CombatSetError> {
        let units = self.units.len();
        if unit >= units {
            return Err(CombatSetError::Unit { unit, units });
        }
        if !self.on_map(cell) {
            return Err(CombatSetError::Cell(cell.0, cell.1));
        }
        self.units[unit] = Unit {
            cell,
            hp,
            cooldown,
            killed: hp <= 0,
        };
        Ok(())
    }

    /// Use `order` as every step's initiative order instead of a random one (`None` restores
    /// the random draw). It must list every unit once.
    pub fn set_initiative(&mut self, order: Option<Vec<usize>>) -> Result<(), CombatSetError> {
        if let Some(o) = &order {
            let mut seen = vec![false; self.units.len()];
            for &u in o {
                if u >= seen.len() || std::mem::replace(&mut seen[u], true) {
                    return Err(CombatSetError::Order(seen.len()));
                }
            }
            if o.len() != seen.len() {
                return Err(CombatSetError::Order(seen.len()));
            }
        }
        self.fixed_order = order;
        Ok(())
    }

    fn on_map(&self, (y, x): Cell) -> bool {
        let s = self.stat.cfg.size as i32;
        (1..=s).contains(&y) && (1..=s).contains(&x)
    }

    /// Whether slot `slot`'s marine can act: the game runs and the unit is in play.
    pub fn is_active(&self, slot: usize) -> bool {
        self.outcome == Outcome::Running
            && slot < self.agents()
            && self.units.get(slot).is_some_and(|u| !u.killed)
    }

    /// The command a model action stands for (out-of-range values stay put).
    pub fn command(&self, action: usize) -> Command {
        match action {
            ACTION_UP => Command::Move(Move::Up),
            ACTION_DOWN => Command::Move(Move::Down),
            ACTION_LEFT => Command::Move(Move::Left),
            ACTION_RIGHT => Command::Move(Move::Right),
            a if (ACTION_SHOOT..self.stat.cfg.n_actions()).contains(&a) => {
                let k = a - ACTION_SHOOT;
                Command::Shoot(match self.stat.cfg.shoot_slots {
                    ShootSlots::AllUnits => k,
                    ShootSlots::Enemies => self.agents() + k,
                })
            }
            _ => Command::Stay,
        }
    }

    /// One step (`CombatGame:update`): a fresh initiative order (the code sorts 1 + N(0, 1)
    /// draws, which is a uniform permutation); in it each unit with health left acts, the
    /// model's with its action, a bot by [`Combat::bot_command`] on the state the units before
    /// it left, then its cooldown drops by one; a unit with no health left at its turn is put out
    /// of play and does nothing. Then every unit at 0 or below is out of play, and the game ends
    /// when at most one team has survivors, or after `max_steps` steps. Returns whether it is
    /// over. `actions[j]` is slot j's action; a finished game does not move.
    pub fn advance(&mut self, actions: &[usize]) -> bool {
        if self.outcome != Outcome::Running {
            return true;
        }
        let m = self.agents();
        self.draws.clear();
        self.hits.clear();
        match &self.fixed_order {
            Some(o) => self.order.clone_from(o),
            None => {
                self.order.clear();
                self.order.extend(0..2 * m);
                self.order.shuffle(&mut self.rng);
            }
        }
        for k in 0..self.order.len() {
            let u = self.order[k];
            if self.units[u].hp <= 0 {
                self.units[u].killed = true;
                self.last[u] = None;
                continue;
            }
            let cmd = if u < m {
                self.command(actions.get(u).copied().unwrap_or(ACTION_STAY))
            } else {
                self.bot_command(u)
            };
            self.apply(u, cmd);
            self.last[u] = Some(cmd);
            let c = &mut self.units[u].cooldown;
            *c = c.saturating_sub(1);
        }
        for u in &mut self.units {
            u.killed |= u.hp <= 0;
        }
        self.steps += 1;
        let (model, bots) = (self.alive(Team::Model), self.alive(Team::Bots));
        self.outcome = match (model > 0, bots > 0) {
            (false, false) => Outcome::Draw,
            (true, false) => Outcome::Win,
            (false, true) => Outcome::Loss,
            (true, true) if self.steps >= self.stat.cfg.max_steps => Outcome::TimeOut,
            (true, true) => Outcome::Running,
        };
        self.outcome != Outcome::Running
    }

    /// Carry out `cmd` for unit `u` (`add_default_shoot_action` and the move actions).
    fn apply(&mut self, u: usize, cmd: Command) {
        match cmd {
            Command::Stay => {}
            Command::Move(mv) => {
                let (dy, dx) = mv.delta();
                let cell = self.units[u].cell;
                let to = (cell.0 + dy, cell.1 + dx);
                let blocked = self
                    .units
                    .iter()
                    .enumerate()
                    .any(|(k, o)| k != u && !o.killed && o.cell == to);
                if self.on_map(to) && !blocked {
                    self.units[u].cell = to;
                }
            }
            Command::Shoot(t) => {
                // Own team (oneself included): no effect and no cooldown. Otherwise the
                // cooldown is spent before the range is checked, and a dead target still counts.
                if t >= self.units.len()
                    || self.team_of(t) == self.team_of(u)
                    || self.units[u].cooldown > 0
                {
                    return;
                }
                self.units[u].cooldown = COOLDOWN_AFTER_SHOT;
                if chebyshev(self.units[u].cell, self.units[t].cell) <= FIRING_RANGE {
                    self.units[t].hp -= ATTACK;
                    self.hits.push((u, t));
                }
            }
        }
    }

    /// Whether `team`'s shared vision covers unit `u`: `u` is in play and within the sight of
    /// some member of `team`, in play or not (the code's fog counts dead units too). The bots
    /// see `bot_vision` cells far, the marines `vision`.
    pub fn seen_by(&self, team: Team, u: usize) -> bool {
        let sight = match team {
            Team::Model => self.stat.cfg.vision,
            Team::Bots => self.stat.cfg.bot_sight(),
        } as i32;
        let cell = self.units[u].cell;
        !self.units[u].killed
            && self
                .team_units(team)
                .any(|k| chebyshev(self.units[k].cell, cell) <= sight)
    }

    /// Whether the bots' shared vision covers unit `u`.
    pub fn visible_to_bots(&self, u: usize) -> bool {
        self.seen_by(Team::Bots, u)
    }

    /// The nearest enemy of `b` with health left that passes `keep`, ties to the lowest index.
    pub(crate) fn nearest_enemy(
        &self,
        b: usize,
        keep: impl Fn(usize) -> bool,
    ) -> Option<(usize, i32)> {
        let cell = self.units[b].cell;
        let enemies = match self.team_of(b) {
            Team::Bots => self.team_units(Team::Model),
            Team::Model => self.team_units(Team::Bots),
        };
        enemies
            .filter(|&e| self.units[e].hp > 0 && keep(e))
            .map(|e| (e, chebyshev(self.units[e].cell, cell)))
            .min_by_key(|&(e, d)| (d, e))
    }

    /// The bot policy (`CombatAgent:default_choose_action`, attack type `nearest`), decided at
    /// the bot's own turn: shoot the nearest enemy with health left if it is in range and the
    /// bot is ready; else walk towards it if the bot team sees it (with
    /// [`BotTarget::NearestVisible`], towards the nearest enemy it sees); else stay. With no
    /// enemy left the bot stays (the code then walks towards unit 1 at distance 99999; the game
    /// ends with this step either way). For a marine `u` it is the same policy with the
    /// marines' shared vision, a scripted opponent for tests; a walk draws from the game's RNG.
    pub fn bot_command(&mut self, u: usize) -> Command {
        let Some((target, dist)) = self.nearest_enemy(u, |_| true) else {
            return Command::Stay;
        };
        if dist <= FIRING_RANGE && self.units[u].cooldown == 0 {
            return Command::Shoot(target);
        }
        let team = self.team_of(u);
        let goal = match self.stat.cfg.bot_target {
            BotTarget::Nearest => self.seen_by(team, target).then_some(target),
            BotTarget::NearestVisible => self
                .nearest_enemy(u, |e| self.seen_by(team, e))
                .map(|(e, _)| e),
        };
        match goal {
            Some(t) => Command::Move(self.step_towards(u, t)),
            None => Command::Stay,
        }
    }

    /// The model action that issues `cmd`, if one does (the paper's enemy-only slots cannot
    /// name a teammate).
    pub fn action_for(&self, cmd: Command) -> Option<usize> {
        match cmd {
            Command::Move(Move::Up) => Some(ACTION_UP),
            Command::Move(Move::Down) => Some(ACTION_DOWN),
            Command::Move(Move::Left) => Some(ACTION_LEFT),
            Command::Move(Move::Right) => Some(ACTION_RIGHT),
            Command::Stay => Some(ACTION_STAY),
            Command::Shoot(t) => {
                let slot = match self.stat.cfg.shoot_slots {
                    ShootSlots::AllUnits => t,
                    ShootSlots::Enemies => t.checked_sub(self.agents())?,
                };
                (ACTION_SHOOT + slot < self.stat.cfg.n_actions()).then_some(ACTION_SHOOT + slot)
            }
        }
    }

    /// The bot's step towards unit `t`: vertical with probability 1 - |dx| / dist (Chebyshev
    /// dist), else horizontal. On the target's own cell the code computes 0 / 0, which fails
    /// the vertical test and moves left; that is kept.
    fn step_towards(&mut self, b: usize, t: usize) -> Move {
        let (from, to) = (self.units[b].cell, self.units[t].cell);
        let (dy, dx) = (to.0 - from.0, to.1 - from.1);
        let dist = chebyshev(from, to);
        let draw: f64 = match self.scripted_draws.as_mut() {
            Some(script) => script.pop_front().unwrap_or(1.0),
            None => self.rng.random(),
        };
        self.draws.push((b, draw));
        let vertical = dist > 0 && draw < 1.0 - dx.abs() as f64 / dist as f64;
        match (vertical, dy > 0, dx > 0) {
            (true, true, _) => Move::Down,
            (true, false, _) => Move::Up,
            (false, _, true) => Move::Right,
            (false, _, false) => Move::Left,
        }
    }

    /// The last step's hits, (shooter, target), in turn order.
    pub fn last_hits(&self) -> &[(usize, usize)] {
        &self.hits
    }

    /// Every unit's state and what the last step did (see [`crate::envs::StepTrace`]).
    pub fn step_trace(&self) -> crate::envs::StepTrace {
        let ran = self.steps > 0;
        crate::envs::StepTrace {
            steps: self.steps,
            units: self
                .units
                .iter()
                .map(|u| crate::envs::UnitTrace {
                    cell: u.cell,
                    hp: u.hp,
                    cooldown: u.cooldown,
                    alive: !u.killed,
                })
                .collect(),
            order: if ran { self.order.clone() } else { Vec::new() },
            draws: self.draws.clone(),
            commands: self
                .last
                .iter()
                .map(|c| {
                    c.map(|c| match c {
                        Command::Move(Move::Up) => ACTION_UP,
                        Command::Move(Move::Down) => ACTION_DOWN,
                        Command::Move(Move::Left) => ACTION_LEFT,
                        Command::Move(Move::Right) => ACTION_RIGHT,
                        Command::Stay => ACTION_STAY,
                        Command::Shoot(t) => ACTION_SHOOT + t,
                    })
                })
                .collect(),
            hits: self.hits.clone(),
        }
    }

    /// Put the game in a traced state (every unit, the step count, the game running), so the
    /// next step can be re-derived from it.
    pub fn restore(&mut self, trace: &crate::envs::StepTrace) -> Result<(), CombatSetError> {
        let units = self.units.len();
        if trace.units.len() != units {
            return Err(CombatSetError::Unit {
                unit: trace.units.len(),
                units,
            });
        }
        for (u, t) in self.units.iter_mut().zip(&trace.units) {
            *u = Unit {
                cell: t.cell,
                hp: t.hp,
                cooldown: t.cooldown,
                killed: !t.alive,
            };
        }
        self.steps = trace.steps;
        self.outcome = Outcome::Running;
        Ok(())
    }

    /// One step with a given initiative order and the given random draws in place of the RNG's
    /// (the recorded ones of a step): the same rules as [`Combat::advance`].
    pub fn advance_scripted(
        &mut self,
        actions: &[usize],
        order: &[usize],
        draws: &[f64],
    ) -> Result<bool, CombatSetError> {
        let saved = self.fixed_order.take();
        self.set_initiative(Some(order.to_vec()))?;
        self.scripted_draws = Some(draws.iter().copied().collect());
        let over = self.advance(actions);
        self.scripted_draws = None;
        self.fixed_order = saved;
        Ok(over)
    }

    /// The reward every slot gets for the step just taken: -0.1 x the bots' health with
    /// [`HealthPenalty::EveryStep`], nothing with the code's terminal reward.
    pub fn step_reward(&self) -> f32 {
        match self.stat.cfg.health_penalty {
            HealthPenalty::Terminal => 0.0,
            HealthPenalty::EveryStep => -HEALTH_COST * self.health(Team::Bots) as f32,
        }
    }

    /// The reward every slot gets once the game is over (the code's terminal reward): -0.1 x
    /// the bots' remaining health (unless it was paid every step), and -1 more for anything but
    /// a win; a game not over counts as a time-out.
    pub fn terminal_reward(&self) -> f32 {
        let health = match self.stat.cfg.health_penalty {
            HealthPenalty::Terminal => -HEALTH_COST * self.health(Team::Bots) as f32,
            HealthPenalty::EveryStep => 0.0,
        };
        match self.outcome {
            Outcome::Win => health,
            _ => health - NOT_WON_COST,
        }
    }

    /// Append slot `slot`'s observation (nothing when it is out of play): the bag of words of
    /// the (2v+1)x(2v+1) window around its marine. Every unit in play in the window gives
    /// `marine, agent{k}, health{h}, cooldown{c}, team{1|2}, ay{y}x{x}, mana0, shields0` at index
    /// `(wy * (2v+1) + wx) * n_words + word`, (wy, wx) its window cell; each index once (the
    /// code's OR), sorted. Off-map cells stay empty.
    pub fn observe_into(&self, slot: usize, out: &mut Vec<u32>) {
        if !self.is_active(slot) {
            return;
        }
        let st = &*self.stat;
        let w = &st.words;
        let v = st.cfg.vision as i32;
        let side = 2 * v + 1;
        let n_words = st.vocab.len() as u32;
        let (cy, cx) = self.units[slot].cell;
        let start = out.len();
        for (k, u) in self.units.iter().enumerate() {
            let (dy, dx) = (u.cell.0 - cy, u.cell.1 - cx);
            if u.killed || dy.abs() > v || dx.abs() > v {
                continue;
            }
            let base = ((dy + v) * side + (dx + v)) as u32 * n_words;
            let team = (k >= self.agents()) as usize;
            let cell = ((u.cell.0 - 1) * st.cfg.size as i32 + u.cell.1 - 1) as usize;
            out.extend(
                [
                    w.marine,
                    w.agent[k],
                    w.health[(u.hp.clamp(-3, 10) + 3) as usize],
                    w.cooldown[u.cooldown.min(5) as usize],
                    w.team[team],
                    w.ay[cell],
                    w.mana0,
                    w.shields0,
                ]
                .map(|word| base + word),
            );
        }
        let tail = &mut out[start..];
        tail.sort_unstable();
        let mut kept = 0;
        for i in 0..tail.len() {
            if kept == 0 || tail[i] != tail[kept - 1] {
                tail[kept] = tail[i];
                kept += 1;
            }
        }
        out.truncate(start + kept);
    }

    /// A unit's name on the map: `A{k}` for the model's k-th marine, `B{k}` for the k-th bot.
    pub fn unit_label(&self, unit: usize) -> String {
        let m = self.agents();
        if unit < m {
            format!("A{}", unit + 1)
        } else {
            format!("B{}", unit - m + 1)
        }
    }

    /// Names of the model's actions, in action order.
    pub fn action_labels(&self) -> Vec<String> {
        let mut names: Vec<String> = ["up", "down", "left", "right", "stay"]
            .map(String::from)
            .into();
        for a in ACTION_SHOOT..self.stat.cfg.n_actions() {
            if let Command::Shoot(t) = self.command(a) {
                names.push(format!("shoot {}", self.unit_label(t)));
            }
        }
        names
    }
}

impl Words {
    /// Every word exists by construction of [`CombatVocab::new`] for `units` and `size`.
    fn new(vocab: &CombatVocab, units: usize, size: usize) -> Words {
        let id = |w: String| {
            vocab
                .index_of(&w)
                .unwrap_or_else(|| unreachable!("the combat vocabulary holds `{w}`"))
        };
        let mut ay = Vec::with_capacity(size * size);
        for y in 1..=size {
            for x in 1..=size {
                ay.push(id(format!("ay{y}x{x}")));
            }
        }
        Words {
            marine: id("marine".into()),
            mana0: id("mana0".into()),
            shields0: id("shields0".into()),
            agent: (1..=units).map(|k| id(format!("agent{k}"))).collect(),
            health: (-3..=10).map(|h| id(format!("health{h}"))).collect(),
            cooldown: (0..=5).map(|c| id(format!("cooldown{c}"))).collect(),
            team: [id("team1".into()), id("team2".into())],
            ay,
        }
    }
}
