//! Configuration of the traffic junction (original-code §3.2, §3.3, §5.6 and §7).
//!
//! Defaults follow the authors' code and README commands, not the paper, where the two differ
//! (original-code §7.9-§7.11). Every field may be left out of a JSON config; the missing
//! ones take the defaults of the chosen `version` and `variant`, so `{"version": "hard"}` is
//! the code's hard task and `{"version": "hard", "variant": "ic3net"}` IC3Net's hard junction
//! (docs/ic3net-junction.md).

use serde::{Deserialize, Deserializer, Serialize};
use thiserror::Error;

/// Which of the three maps (original-code §3.3).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[serde(rename_all = "lowercase")]
pub enum TrafficVersion {
    /// 7x7, two one-way roads, 2 sources x 2 routes.
    Easy,
    /// 14x14, one junction of two two-way roads, 4 sources x 3 routes (the paper's main task).
    #[default]
    Medium,
    /// 18x18, four junctions, 8 sources x 7 routes.
    Hard,
}

/// Whose junction: the CommNet paper's (the default) or IC3Net's, a second benchmark with its
/// own observation, charges, arrivals and episode length on the same maps
/// (docs/ic3net-junction.md; the differences are listed in decisions §9).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[serde(rename_all = "lowercase")]
pub enum TrafficVariant {
    /// The CommNet paper's junction, as its authors' code runs it (original-code §3.2, §3.3).
    #[default]
    CommNet,
    /// IC3Net's junction (Singh et al., ICLR 2019), as its released code runs it.
    Ic3Net,
}

/// A curriculum range, the code's `{current_min, current_max, min, max, increment}` range
/// option (`games/config/crossing*.lua`) with the two "current" fields folded into `start`
/// (the code's configs always set them equal).
///
/// With the curriculum off, the value used is `start` rounded to `increment`; at hardness `h`
/// it is `round((min + h (max - min)) / increment) * increment` (original-code §5.6), see
/// [`CurriculumRange::at_hardness`].
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CurriculumRange {
    /// Value before any `set_curriculum` call (the code's `current_min = current_max`).
    pub start: f64,
    /// Value at hardness 0.
    pub min: f64,
    /// Value at hardness 1.
    pub max: f64,
    /// Every value used is a multiple of this.
    pub increment: f64,
}

/// Round to float32, as storing into a Torch `FloatTensor` does.
fn f32r(x: f64) -> f64 {
    x as f32 as f64
}

impl CurriculumRange {
    /// A range with `start == min`, as in all of the code's configs.
    pub const fn new(min: f64, max: f64, increment: f64) -> CurriculumRange {
        CurriculumRange {
            start: min,
            min,
            max,
            increment,
        }
    }

    /// The value the game uses before any curriculum call: `start` rounded to the increment,
    /// because the code rounds every sampled value (`OptsHelper:generate_gameopts`, original-code §3.3).
    pub fn initial(&self) -> f64 {
        Self::sample(f32r(self.start), f32r(self.increment))
    }

    /// The value the game uses at hardness `h` (clamped to [0, 1]; NaN counts as 0).
    ///
    /// Mimics `OptsHelper:set_hardness` followed by `generate_gameopts` (original-code §5.6): the range
    /// is held in a float32 tensor, so `min + h (max - min)` is computed in double from float32
    /// inputs and stored as float32, rounded half away from zero to a multiple of the increment
    /// and stored as float32 again; the game then re-rounds that value in double. This is why
    /// the hard task's 0.025 start becomes 0.03.
    pub fn at_hardness(&self, h: f64) -> f64 {
        let h = if h.is_nan() { 0.0 } else { h.clamp(0.0, 1.0) };
        let (min, max, inc) = (f32r(self.min), f32r(self.max), f32r(self.increment));
        let raw = f32r(min + h * (max - min));
        let current = f32r((raw / inc).round() * inc);
        Self::sample(current, inc)
    }

    /// `generate_gameopts` with `current_min == current_max`: `torch.uniform(a, a) = a`, then
    /// `torch.round(a / inc) * inc` in double (`f64::round` is half away from zero too).
    fn sample(current: f64, inc: f64) -> f64 {
        (current / inc).round() * inc
    }
}

/// Which car's age enters the time penalty when a slot is freed and refilled in one step.
///
/// The code computes rewards after `Traffic:update`, reading the slot's agent object, whose age
/// `add_agent` has already reset to 0 for the new car (`games/Traffic.lua`, `games/batch.lua`);
/// the collision part still belongs to the leaving car (original-code §3.2). The paper's formula
/// charges each car its own age τ.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ReuseReward {
    /// The code: the new car's age, 0 (the leaving car's last time penalty is lost).
    #[default]
    NewCarAge,
    /// The paper: the leaving car's age, including this step.
    LeavingCarAge,
}

/// How the collision check and the removal of arrived cars interleave.
///
/// The code (`Traffic:update`) checks and removes car by car, in the order the cars became
/// active; a car on its destination leaves the map before the next car is checked. Because a
/// destination cell is never mid-route for another route, this only matters when two cars reach
/// the same destination in the same step (they must have shared the previous cell): the first
/// one in arrival order is charged 0.5, the second nothing (original-code §3.2). The paper's
/// formula counts both as colliding.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum RemovalOrder {
    /// The code: check, then remove, one car at a time in arrival order.
    #[default]
    Sequential,
    /// The paper: every car is checked before any car leaves.
    Simultaneous,
}

/// Configuration of [`super::TrafficJunction`].
///
/// Deserialising fills missing fields with the defaults of `version` (which itself defaults to
/// medium), rejects unknown fields and validates the result.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, try_from = "RawTrafficConfig")]
pub struct TrafficConfig {
    /// The map.
    pub version: TrafficVersion,
    /// Whose rules: see [`TrafficVariant`]. Saved configurations without it read as the
    /// CommNet paper's junction.
    pub variant: TrafficVariant,
    /// Car slots J = N_max (`--nagents`): 5 easy, 10 medium, 20 hard (original-code §3.3). At most 10
    /// for easy and medium and 20 for hard, the `agent{n}` words the vocabulary holds.
    pub n_max: usize,
    /// Episode length (`--max_steps`): 20 easy (README), 40 medium and hard. No early end.
    pub max_steps: usize,
    /// Vision v (`--visibility`): the observation window is (2v+1)x(2v+1). 0 for easy (README
    /// command, original-code §7.11), 1 for medium and hard.
    pub vision: usize,
    /// Arrival probability per source and step: medium 0.05 -> 0.20, easy 0.1 -> 0.3, hard
    /// 0.025 -> 0.10 (the code's range, not the paper's 0.02 -> 0.05; original-code §7.10), all in
    /// steps of 0.01. IC3Net's junction: easy 0.1 -> 0.3, medium 0.05 throughout, hard
    /// 0.02 -> 0.05, reached by IC3Net's own rule (`start` must equal `min`; see
    /// [`super::ic3net::arrival_rate`]).
    pub p_arrive: CurriculumRange,
    /// Cap on simultaneously active cars (the code's `max_agents`, the paper's N_total) when it
    /// has its own curriculum: easy 3 -> n_max in steps of 1. `None` (medium, hard) means the
    /// cap is `n_max`.
    pub n_total: Option<CurriculumRange>,
    /// K words of discrete communication (`--nactions_comm`); they enter the vocabulary as
    /// `talk1..talkK` after `goal`. 0 = off (the default); 1 is rejected, since the code only
    /// enables the words for K > 1.
    pub discrete_comm_words: usize,
    /// See [`ReuseReward`]; the code's behaviour by default.
    pub reuse_reward: ReuseReward,
    /// See [`RemovalOrder`]; the code's behaviour by default.
    pub removal_order: RemovalOrder,
}

/// A bad configuration value; `field` names it (dotted for nested fields).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrafficConfigError {
    #[error("traffic config: `{field}` {reason}")]
    Invalid { field: &'static str, reason: String },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> TrafficConfigError {
    TrafficConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

impl TrafficConfig {
    /// The defaults of a version (original-code §3.3 and the README commands).
    pub fn for_version(version: TrafficVersion) -> TrafficConfig {
        match version {
            TrafficVersion::Easy => TrafficConfig::easy(),
            TrafficVersion::Medium => TrafficConfig::medium(),
            TrafficVersion::Hard => TrafficConfig::hard(),
        }
    }

    /// The defaults of a version of a variant: IC3Net's README commands for its junction
    /// (docs/ic3net-junction.md).
    pub fn for_variant(version: TrafficVersion, variant: TrafficVariant) -> TrafficConfig {
        match variant {
            TrafficVariant::CommNet => TrafficConfig::for_version(version),
            TrafficVariant::Ic3Net => TrafficConfig::ic3net(version),
        }
    }

    /// IC3Net's junction: 5 / 10 / 20 cars, 20 / 40 / 80 steps, vision 0 (its README sets
    /// `--vision 0` for easy and changes it for no other version), arrivals 0.1 -> 0.3 (easy),
    /// 0.05 (medium: the README's `add_rate_max` of 0.02 lies below its minimum, which the code
    /// takes as no curriculum) and 0.02 -> 0.05 (hard).
    pub fn ic3net(version: TrafficVersion) -> TrafficConfig {
        let (n_max, max_steps, (min, max)) = match version {
            TrafficVersion::Easy => (5, 20, (0.1, 0.3)),
            TrafficVersion::Medium => (10, 40, (0.05, 0.05)),
            TrafficVersion::Hard => (20, 80, (0.02, 0.05)),
        };
        TrafficConfig {
            version,
            variant: TrafficVariant::Ic3Net,
            n_max,
            max_steps,
            vision: 0,
            p_arrive: CurriculumRange::new(min, max, 0.01),
            n_total: None,
            discrete_comm_words: 0,
            reuse_reward: ReuseReward::default(),
            removal_order: RemovalOrder::default(),
        }
    }

    /// Easy: 5 slots, 20 steps, vision 0, p_arrive 0.1 -> 0.3, N_total 3 -> 5.
    pub fn easy() -> TrafficConfig {
        TrafficConfig {
            version: TrafficVersion::Easy,
            variant: TrafficVariant::CommNet,
            n_max: 5,
            max_steps: 20,
            vision: 0,
            p_arrive: CurriculumRange::new(0.1, 0.3, 0.01),
            n_total: Some(Self::easy_n_total(5)),
            discrete_comm_words: 0,
            reuse_reward: ReuseReward::default(),
            removal_order: RemovalOrder::default(),
        }
    }

    /// Medium: 10 slots, 40 steps, vision 1, p_arrive 0.05 -> 0.20.
    pub fn medium() -> TrafficConfig {
        TrafficConfig {
            version: TrafficVersion::Medium,
            variant: TrafficVariant::CommNet,
            n_max: 10,
            max_steps: 40,
            vision: 1,
            p_arrive: CurriculumRange::new(0.05, 0.20, 0.01),
            n_total: None,
            discrete_comm_words: 0,
            reuse_reward: ReuseReward::default(),
            removal_order: RemovalOrder::default(),
        }
    }

    /// Hard: 20 slots, 40 steps, vision 1, p_arrive 0.025 -> 0.10 (0.03 -> 0.10 once rounded).
    pub fn hard() -> TrafficConfig {
        TrafficConfig {
            version: TrafficVersion::Hard,
            variant: TrafficVariant::CommNet,
            n_max: 20,
            max_steps: 40,
            vision: 1,
            p_arrive: CurriculumRange::new(0.025, 0.10, 0.01),
            n_total: None,
            discrete_comm_words: 0,
            reuse_reward: ReuseReward::default(),
            removal_order: RemovalOrder::default(),
        }
    }

    /// The easy N_total range `{3, 3, nagents, 1}` of `config/crossing_easy.lua`, with 3
    /// lowered to `n_max` if there are fewer slots.
    fn easy_n_total(n_max: usize) -> CurriculumRange {
        let lo = 3.min(n_max) as f64;
        CurriculumRange::new(lo, n_max as f64, 1.0)
    }

    /// Largest `agent{n}` word of the version's vocabulary (original-code §2).
    pub fn max_slots(version: TrafficVersion) -> usize {
        match version {
            TrafficVersion::Easy | TrafficVersion::Medium => 10,
            TrafficVersion::Hard => 20,
        }
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TrafficConfigError> {
        if self.variant == TrafficVariant::Ic3Net {
            return self.validate_ic3net();
        }
        let max_slots = Self::max_slots(self.version);
        if self.n_max == 0 {
            return Err(invalid("n_max", "must be at least 1"));
        }
        if self.n_max > max_slots {
            return Err(invalid(
                "n_max",
                format!(
                    "is {} but the {:?} vocabulary has only agent1..agent{max_slots}",
                    self.n_max, self.version
                ),
            ));
        }
        if self.max_steps == 0 {
            return Err(invalid("max_steps", "must be at least 1"));
        }
        if self.vision > 18 {
            return Err(invalid(
                "vision",
                format!("is {}; no map is wider than 18 cells", self.vision),
            ));
        }
        check_p_range(&self.p_arrive)?;
        if let Some(n) = &self.n_total {
            check_n_range(n, self.n_max)?;
        }
        if self.discrete_comm_words == 1 {
            return Err(invalid(
                "discrete_comm_words",
                "must be 0 (off) or at least 2 (the code needs nactions_comm > 1)",
            ));
        }
        if self.discrete_comm_words > 1000 {
            return Err(invalid("discrete_comm_words", "must be at most 1000"));
        }
        Ok(())
    }
}

impl TrafficConfig {
    /// IC3Net's junction: no slot words (any number of cars up to [`IC3NET_MAX_CARS`]), none of
    /// the CommNet junction's own options, and arrivals by IC3Net's rule.
    fn validate_ic3net(&self) -> Result<(), TrafficConfigError> {
        if self.n_max == 0 || self.n_max > IC3NET_MAX_CARS {
            return Err(invalid(
                "n_max",
                format!("is {}; must lie in 1..={IC3NET_MAX_CARS}", self.n_max),
            ));
        }
        if self.max_steps == 0 {
            return Err(invalid("max_steps", "must be at least 1"));
        }
        // IC3Net requires `dim >= 4 + vision` on the easy (dim 6) and medium (dim 14) maps.
        let widest = match self.version {
            TrafficVersion::Easy => 2,
            TrafficVersion::Medium => 10,
            TrafficVersion::Hard => 18,
        };
        if self.vision > widest {
            return Err(invalid(
                "vision",
                format!(
                    "is {}; IC3Net's {:?} map takes at most {widest}",
                    self.vision, self.version
                ),
            ));
        }
        let p = &self.p_arrive;
        for (name, v) in [("p_arrive.min", p.min), ("p_arrive.max", p.max)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(invalid(name, format!("is {v}; must lie in [0, 1]")));
            }
        }
        if p.start != p.min {
            return Err(invalid(
                "p_arrive.start",
                format!(
                    "is {} but IC3Net's curriculum starts at its minimum {}",
                    p.start, p.min
                ),
            ));
        }
        if !(p.increment.is_finite() && p.increment > 0.0) {
            return Err(invalid(
                "p_arrive.increment",
                format!("is {}; must be positive", p.increment),
            ));
        }
        let not_here = |field, what: &str| {
            Err(invalid(
                field,
                format!("{what}; IC3Net's junction has no such option"),
            ))
        };
        if self.n_total.is_some() {
            return not_here("n_total", "must be null");
        }
        if self.discrete_comm_words != 0 {
            return not_here("discrete_comm_words", "must be 0");
        }
        if self.reuse_reward != ReuseReward::default() {
            return not_here("reuse_reward", "must be the default");
        }
        if self.removal_order != RemovalOrder::default() {
            return not_here("removal_order", "must be the default");
        }
        Ok(())
    }
}

/// Most cars IC3Net's junction takes (its cell counts are bytes).
pub const IC3NET_MAX_CARS: usize = 100;

fn check_p_range(r: &CurriculumRange) -> Result<(), TrafficConfigError> {
    let fields = [
        ("p_arrive.start", r.start),
        ("p_arrive.min", r.min),
        ("p_arrive.max", r.max),
    ];
    for (name, v) in fields {
        if !(0.0..=1.0).contains(&v) {
            return Err(invalid(name, format!("is {v}; must lie in [0, 1]")));
        }
    }
    if r.min > r.max {
        return Err(invalid("p_arrive.min", "must not exceed p_arrive.max"));
    }
    if !(r.increment.is_finite() && r.increment > 0.0) {
        return Err(invalid(
            "p_arrive.increment",
            format!("is {}; must be positive", r.increment),
        ));
    }
    Ok(())
}

fn check_n_range(r: &CurriculumRange, n_max: usize) -> Result<(), TrafficConfigError> {
    let fields = [
        ("n_total.start", r.start),
        ("n_total.min", r.min),
        ("n_total.max", r.max),
    ];
    for (name, v) in fields {
        if !(v.is_finite() && v >= 0.0 && v <= n_max as f64) {
            return Err(invalid(
                name,
                format!("is {v}; must lie in [0, n_max = {n_max}]"),
            ));
        }
    }
    if r.min > r.max {
        return Err(invalid("n_total.min", "must not exceed n_total.max"));
    }
    if !(r.increment.is_finite() && r.increment >= 1.0 && r.increment.fract() == 0.0) {
        return Err(invalid(
            "n_total.increment",
            format!("is {}; must be a positive whole number", r.increment),
        ));
    }
    Ok(())
}

impl Default for TrafficConfig {
    /// The paper's main task, medium.
    fn default() -> TrafficConfig {
        TrafficConfig::medium()
    }
}

/// What a config file may hold: every field optional except that unknown ones are refused.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrafficConfig {
    #[serde(default)]
    version: TrafficVersion,
    #[serde(default)]
    variant: TrafficVariant,
    n_max: Option<usize>,
    max_steps: Option<usize>,
    vision: Option<usize>,
    p_arrive: Option<CurriculumRange>,
    /// Absent = the version's default; `null` = no separate cap.
    #[serde(default, deserialize_with = "present")]
    n_total: Option<Option<CurriculumRange>>,
    discrete_comm_words: Option<usize>,
    reuse_reward: Option<ReuseReward>,
    removal_order: Option<RemovalOrder>,
}

/// Distinguish a present `null` (Some(None)) from an absent field (None, via `default`).
fn present<'de, D, T>(d: D) -> Result<Option<Option<T>>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<T>::deserialize(d).map(Some)
}

impl TryFrom<RawTrafficConfig> for TrafficConfig {
    type Error = TrafficConfigError;

    fn try_from(raw: RawTrafficConfig) -> Result<TrafficConfig, TrafficConfigError> {
        let mut c = TrafficConfig::for_variant(raw.version, raw.variant);
        if let Some(n) = raw.n_max {
            c.n_max = n;
            if c.version == TrafficVersion::Easy && c.variant == TrafficVariant::CommNet {
                c.n_total = Some(TrafficConfig::easy_n_total(n));
            }
        }
        if let Some(v) = raw.max_steps {
            c.max_steps = v;
        }
        if let Some(v) = raw.vision {
            c.vision = v;
        }
        if let Some(v) = raw.p_arrive {
            c.p_arrive = v;
        }
        if let Some(v) = raw.n_total {
            c.n_total = v;
        }
        if let Some(v) = raw.discrete_comm_words {
            c.discrete_comm_words = v;
        }
        if let Some(v) = raw.reuse_reward {
            c.reuse_reward = v;
        }
        if let Some(v) = raw.removal_order {
            c.removal_order = v;
        }
        c.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-6
    }

    #[test]
    fn defaults_per_version() {
        let e = TrafficConfig::easy();
        assert_eq!((e.n_max, e.max_steps, e.vision), (5, 20, 0));
        assert_eq!(e.n_total, Some(CurriculumRange::new(3.0, 5.0, 1.0)));
        let m = TrafficConfig::medium();
        assert_eq!((m.n_max, m.max_steps, m.vision), (10, 40, 1));
        assert_eq!(m.n_total, None);
        let h = TrafficConfig::hard();
        assert_eq!((h.n_max, h.max_steps, h.vision), (20, 40, 1));
        for c in [e, m, h] {
            assert_eq!(c.validate(), Ok(()));
        }
    }

    #[test]
    fn curriculum_rounding_mimics_float32_half_away_from_zero() {
        let m = TrafficConfig::medium().p_arrive;
        assert!(close(m.initial(), 0.05));
        assert!(close(m.at_hardness(0.0), 0.05));
        // 0.125 / 0.01 = 12.5 rounds away from zero to 13.
        assert!(close(m.at_hardness(0.5), 0.13));
        assert!(close(m.at_hardness(1.0), 0.20));
        let h = TrafficConfig::hard().p_arrive;
        // 0.025 / 0.01 = 2.5 -> 3: the hard task starts at 0.03, curriculum or not.
        assert!(close(h.initial(), 0.03));
        assert!(close(h.at_hardness(0.0), 0.03));
        assert!(close(h.at_hardness(0.5), 0.06));
        assert!(close(h.at_hardness(1.0), 0.10));
        // The value is the double product of the float32 increment, as in the code.
        assert_eq!(h.at_hardness(0.0), 3.0 * (0.01f32 as f64));
        let n = TrafficConfig::easy().n_total.unwrap();
        assert_eq!(n.at_hardness(0.25), 4.0); // 3.5 -> 4
        assert_eq!(n.at_hardness(2.0), 5.0); // clamped
        assert_eq!(n.at_hardness(f64::NAN), 3.0);
    }

    #[test]
    fn validate_names_the_bad_field() {
        let field_of = |c: &TrafficConfig| match c.validate() {
            Err(TrafficConfigError::Invalid { field, .. }) => field,
            Ok(()) => "ok",
        };
        let mut c = TrafficConfig::medium();
        c.n_max = 11;
        assert_eq!(field_of(&c), "n_max");
        c.n_max = 0;
        assert_eq!(field_of(&c), "n_max");
        let mut c = TrafficConfig::hard();
        c.n_max = 20;
        assert_eq!(field_of(&c), "ok");
        c.max_steps = 0;
        assert_eq!(field_of(&c), "max_steps");
        let mut c = TrafficConfig::medium();
        c.p_arrive.max = 1.5;
        assert_eq!(field_of(&c), "p_arrive.max");
        c.p_arrive.max = 0.2;
        c.p_arrive.increment = 0.0;
        assert_eq!(field_of(&c), "p_arrive.increment");
        c.p_arrive.increment = f64::NAN;
        assert_eq!(field_of(&c), "p_arrive.increment");
        let mut c = TrafficConfig::easy();
        c.n_total = Some(CurriculumRange::new(3.0, 6.0, 1.0));
        assert_eq!(field_of(&c), "n_total.max");
        c.n_total = Some(CurriculumRange::new(3.0, 5.0, 0.5));
        assert_eq!(field_of(&c), "n_total.increment");
        let mut c = TrafficConfig::medium();
        c.discrete_comm_words = 1;
        assert_eq!(field_of(&c), "discrete_comm_words");
        let msg = TrafficConfig {
            n_max: 11,
            ..TrafficConfig::medium()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(msg.contains("`n_max`"), "{msg}");
    }

    #[test]
    fn json_fills_version_defaults_and_round_trips() {
        let c: TrafficConfig = serde_json::from_str(r#"{"version": "hard"}"#).unwrap();
        assert_eq!(c, TrafficConfig::hard());
        let c: TrafficConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c, TrafficConfig::medium());
        let c: TrafficConfig =
            serde_json::from_str(r#"{"version": "easy", "n_max": 4, "vision": 1}"#).unwrap();
        assert_eq!(c.n_total, Some(CurriculumRange::new(3.0, 4.0, 1.0)));
        assert_eq!(c.vision, 1);
        let c: TrafficConfig =
            serde_json::from_str(r#"{"version": "easy", "n_total": null}"#).unwrap();
        assert_eq!(c.n_total, None);
        for c in [
            TrafficConfig::easy(),
            TrafficConfig::medium(),
            TrafficConfig::hard(),
        ] {
            let s = serde_json::to_string(&c).unwrap();
            let back: TrafficConfig = serde_json::from_str(&s).unwrap();
            assert_eq!(back, c);
        }
        let c: TrafficConfig = serde_json::from_str(
            r#"{"reuse_reward": "leaving_car_age", "removal_order": "simultaneous"}"#,
        )
        .unwrap();
        assert_eq!(c.reuse_reward, ReuseReward::LeavingCarAge);
        assert_eq!(c.removal_order, RemovalOrder::Simultaneous);
    }

    #[test]
    fn json_rejects_unknown_and_invalid_fields() {
        let e = serde_json::from_str::<TrafficConfig>(r#"{"nmax": 3}"#).unwrap_err();
        assert!(e.to_string().contains("nmax"), "{e}");
        let e = serde_json::from_str::<TrafficConfig>(
            r#"{"p_arrive": {"start": 0.1, "min": 0.1, "max": 0.2, "inc": 0.01}}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("inc"), "{e}");
        let e = serde_json::from_str::<TrafficConfig>(r#"{"version": "hard", "n_max": 21}"#)
            .unwrap_err();
        assert!(e.to_string().contains("n_max"), "{e}");
    }
}
