//! Configuration of the combat game (docs/combat.md). Every key has the authors' code's
//! behaviour as its default; the paper's reading, where it differs, is a value of its own key.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest team size accepted: the vocabulary grows with `agent{k}` words for any m, so the
/// bound only keeps the action head and the per-step work sane.
pub const MAX_AGENTS: usize = 100;
/// Largest map side accepted.
pub const MAX_SIZE: usize = 100;

/// Which units a shoot action can name.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ShootSlots {
    /// The code: one shoot action per unit on the map (2m), `shoot_agent1..shoot_agent{2m}`;
    /// naming oneself or a teammate does nothing and costs no cooldown.
    #[default]
    AllUnits,
    /// The paper: "there are m attack actions, each corresponding to one enemy agent".
    Enemies,
}

/// When the health term of the reward, -0.1 x the bots' remaining health, is paid.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum HealthPenalty {
    /// The code: once, at the end of the game, with the -1 of a loss, draw or time-out.
    #[default]
    Terminal,
    /// The paper's sentence read as a running cost: -0.1 x the bots' health after every step
    /// (to every slot of the team, dead or alive, so that dying does not save cost), and the
    /// -1 of a loss, draw or time-out at the end.
    EveryStep,
}

/// Which enemy a bot walks towards when it does not shoot.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum BotTarget {
    /// The code: the nearest living enemy, visible or not; the bot stays put when its team
    /// cannot see that enemy.
    #[default]
    Nearest,
    /// The paper: "it approaches the nearest visible enemy agent within visual range" (the
    /// shot still goes to the nearest enemy when it is in range).
    NearestVisible,
}

/// Settings of [`super::Combat`]. A JSON config may leave any key out; unknown keys are refused.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Eq)]
#[serde(deny_unknown_fields, default)]
pub struct CombatConfig {
    /// m, the units per team (`--nagents`): 5 in the paper's main table, 3 and 10 in its
    /// variants. The code's vocabulary stops at `agent10` (m = 5); ours has a word per unit.
    pub agents: usize,
    /// Side of the square map (15).
    pub size: usize,
    /// Sight v (`--visibility`): a unit observes the (2v+1)x(2v+1) window around it. 1 is the
    /// paper's 3x3, 2 its "5x5 vision" variant.
    pub vision: usize,
    /// The bots' sight; `null` (the default) follows `vision`, as in the code, so the 5x5
    /// variant widens the bots' sight too.
    pub bot_vision: Option<usize>,
    /// Episode length (`--max_steps`, 40); a game still running then is a draw (time-out).
    pub max_steps: usize,
    /// Units start at their team's centre plus offsets uniform in [-d, d] on each axis, clamped
    /// to the map: 5 in the code (an 11x11 square), 2 for the paper's 5x5 square.
    pub dispersion: usize,
    /// See [`ShootSlots`].
    pub shoot_slots: ShootSlots,
    /// See [`HealthPenalty`].
    pub health_penalty: HealthPenalty,
    /// See [`BotTarget`].
    pub bot_target: BotTarget,
}

impl Default for CombatConfig {
    fn default() -> Self {
        CombatConfig {
            agents: 5,
            size: 15,
            vision: 1,
            bot_vision: None,
            max_steps: 40,
            dispersion: 5,
            shoot_slots: ShootSlots::AllUnits,
            health_penalty: HealthPenalty::Terminal,
            bot_target: BotTarget::Nearest,
        }
    }
}

/// A bad combat setting; `key` is the config key as `--set` spells it.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("combat: `{key}` {reason}")]
pub struct CombatConfigError {
    pub key: &'static str,
    pub reason: String,
}

fn invalid(key: &'static str, reason: String) -> CombatConfigError {
    CombatConfigError { key, reason }
}

impl CombatConfig {
    /// The bots' sight radius.
    pub fn bot_sight(&self) -> usize {
        self.bot_vision.unwrap_or(self.vision)
    }

    /// Number of actions: 4 moves, stay, and the shoot slots.
    pub fn n_actions(&self) -> usize {
        5 + match self.shoot_slots {
            ShootSlots::AllUnits => 2 * self.agents,
            ShootSlots::Enemies => self.agents,
        }
    }

    /// Check every key; the error names the first bad one.
    pub fn validate(&self) -> Result<(), CombatConfigError> {
        if self.agents == 0 || self.agents > MAX_AGENTS {
            return Err(invalid(
                "task.agents",
                format!("is {}; a team needs 1 to {MAX_AGENTS} units", self.agents),
            ));
        }
        if self.size == 0 || self.size > MAX_SIZE {
            return Err(invalid(
                "task.size",
                format!("is {}; the map side must be 1 to {MAX_SIZE}", self.size),
            ));
        }
        for (key, v) in [
            ("task.vision", self.vision),
            ("task.bot_vision", self.bot_sight()),
        ] {
            if 2 * v + 1 > self.size {
                return Err(invalid(
                    key,
                    format!(
                        "is {v}: a {0}x{0} window is larger than the {1}x{1} map",
                        2 * v + 1,
                        self.size
                    ),
                ));
            }
        }
        if self.max_steps == 0 {
            return Err(invalid("task.max_steps", "must be at least 1".into()));
        }
        if self.dispersion >= self.size.max(2) * 2 {
            return Err(invalid(
                "task.dispersion",
                format!(
                    "is {}; offsets beyond twice the map side only pile units on the edges",
                    self.dispersion
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_codes_and_json_fills_them() {
        let c: CombatConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c, CombatConfig::default());
        assert_eq!((c.agents, c.size, c.vision, c.max_steps), (5, 15, 1, 40));
        assert_eq!(c.n_actions(), 15);
        assert_eq!(c.bot_sight(), 1);
        let p: CombatConfig = serde_json::from_str(
            r#"{"agents": 3, "vision": 2, "dispersion": 2, "shoot_slots": "enemies",
                "health_penalty": "every_step", "bot_target": "nearest_visible"}"#,
        )
        .unwrap();
        assert_eq!(p.n_actions(), 8);
        assert_eq!(p.bot_sight(), 2);
        assert_eq!(p.validate(), Ok(()));
        let back: CombatConfig = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn bad_values_name_their_key() {
        let key = |c: CombatConfig| c.validate().err().map(|e| e.key);
        let d = CombatConfig::default;
        assert_eq!(key(CombatConfig { agents: 0, ..d() }), Some("task.agents"));
        assert_eq!(key(CombatConfig { agents: 20, ..d() }), None);
        assert_eq!(key(CombatConfig { vision: 8, ..d() }), Some("task.vision"));
        assert_eq!(key(CombatConfig { vision: 7, ..d() }), None);
        assert_eq!(
            key(CombatConfig {
                bot_vision: Some(9),
                ..d()
            }),
            Some("task.bot_vision")
        );
        assert_eq!(
            key(CombatConfig {
                max_steps: 0,
                ..d()
            }),
            Some("task.max_steps")
        );
        assert_eq!(key(CombatConfig { size: 0, ..d() }), Some("task.size"));
        let msg = CombatConfig { agents: 0, ..d() }
            .validate()
            .unwrap_err()
            .to_string();
        assert!(msg.contains("`task.agents`"), "{msg}");
        let e = serde_json::from_str::<CombatConfig>(r#"{"agnets": 3}"#).unwrap_err();
        assert!(e.to_string().contains("agnets"), "{e}");
        let e = serde_json::from_str::<CombatConfig>(r#"{"shoot_slots": "friends"}"#).unwrap_err();
        assert!(e.to_string().contains("enemies"), "{e}");
    }
}
