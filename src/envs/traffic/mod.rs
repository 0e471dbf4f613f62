//! The traffic junction task (paper section 4.3.1 and appendix C), reproducing the authors'
//! `games/Traffic.lua` family step for step (original-code §2, §3.2, §3.3, §5.6).
//!
//! Cars are agent *slots*: a fixed number `n_max` of slots, each holding at most one car at a
//! time. Cars arrive at the sources, drive along a fixed route with two actions,
//! [`ACTION_GAS`] (advance one cell) and [`ACTION_BRAKE`] (stay), and leave on reaching the
//! route's last cell, freeing the slot. Collisions (two cars in one cell) cost reward but do not
//! change the traffic. Where the paper and the code disagree, the code is the default and the
//! paper an option ([`ReuseReward`], [`RemovalOrder`]) or a documented non-default setting.
//!
//! [`TrafficVariant::Ic3Net`] runs IC3Net's junction on the same maps instead ([`ic3net`]):
//! the same environment, slots and drawing, with IC3Net's step, charges and observation.

pub mod config;
mod draw;
pub mod ic3net;
pub mod layout;
pub mod vocab;

#[cfg(test)]
mod ic3net_tests;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use thiserror::Error;

use super::{Env, EnvSpec, EnvView};

pub use config::{
    CurriculumRange, RemovalOrder, ReuseReward, TrafficConfig, TrafficConfigError, TrafficVariant,
    TrafficVersion,
};
pub use layout::{Cell, Heading, Layout, Source};
pub use vocab::Vocab;

/// Action 0: advance one cell along the route (the code's action 1, `gas`).
pub const ACTION_GAS: usize = 0;
/// Action 1: stay put (the code's action 2, `brake`). Any other non-zero value is treated as
/// brake too (and trips a debug assertion).
pub const ACTION_BRAKE: usize = 1;
/// Characters per map cell in [`TrafficJunction::render`]: a marker and a two-digit slot id.
pub const CELL_CHARS: usize = 3;

/// Time penalty per step of age (the code's `costs.wait`).
const R_TIME: f64 = 0.01;
/// Collision penalty per unit of collision (the code's `costs.collision`); each car in a shared
/// cell is charged half a unit.
const R_COLLISION: f64 = 10.0;

/// Word ids needed to build observations, looked up once.
#[derive(Debug)]
struct WordIds {
    agent: u32,
    block: u32,
    /// `agent{slot+1}` per slot.
    agent_slot: Vec<u32>,
    /// `route{r+1}` per route.
    route: Vec<u32>,
    /// `ay{y}x{x}` per cell, row-major.
    ay: Vec<u32>,
    /// `talk{k+1}` per discrete-communication word.
    talk: Vec<u32>,
}

/// Everything fixed by the configuration, shared between clones.
#[derive(Debug)]
struct Static {
    config: TrafficConfig,
    layout: Layout,
    vocab: Vocab,
    words: WordIds,
    road: Vec<bool>,
    block: Vec<bool>,
    source_cell: Vec<bool>,
    /// IC3Net's cell classes, for its variant only.
    ic3net: Option<ic3net::CellClasses>,
}

/// The state of one slot. Fields of an inactive slot describe its last car.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct SlotState {
    active: bool,
    /// 0-based route index.
    route: usize,
    /// 0-based index into the route's cells.
    pos: usize,
    /// τ: steps since arrival, counting the current one once it has been checked.
    age: u32,
    /// The age of the car that was checked in the last step (differs from `age` after reuse).
    step_age: u32,
    was_active: bool,
    braked: bool,
    collisions: f64,
    passed: bool,
    spawned: bool,
    /// IC3Net's junction: whether the slot's last action was brake. Kept when a new car takes
    /// the slot, as IC3Net's `car_last_act` is; cleared by `reset`.
    last_brake: bool,
}

/// A live car, for the UI and the recorder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarInfo {
    /// 0-based slot; the car's ID word is `agent{slot+1}`.
    pub slot: usize,
    /// 0-based route index into [`Layout::routes`]; the route word is `route{route+1}`.
    pub route: usize,
    /// 0-based index of the current cell in the route.
    pub route_pos: usize,
    /// Current cell.
    pub cell: Cell,
    /// τ: steps since arrival (0 for a car that arrived at the end of the last step).
    pub age: u32,
    /// Whether the car braked on the last step.
    pub braked: bool,
    /// Collisions charged to the car on the last step (0.5 when it shared its cell; 1 crash on
    /// IC3Net's junction).
    pub collisions: f64,
    /// Whether the car arrived at the end of the last step.
    pub spawned: bool,
}

/// What happened to one slot on the last step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlotStep {
    /// Whether the slot held a car at the start of the step (and so got a reward).
    pub was_active: bool,
    /// Whether that car braked.
    pub braked: bool,
    /// Collisions charged to that car (0.5 per step while sharing a cell). On IC3Net's
    /// junction: crashes (1 per step while sharing a cell) charged to the slot's car at the end
    /// of the step, a car that arrived in it included.
    pub collisions: f64,
    /// Whether that car reached its destination and left.
    pub passed: bool,
    /// Whether a new car arrived in the slot at the end of the step.
    pub spawned: bool,
}

/// Per-episode counters for metrics (reset by [`Env::reset`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    /// Steps taken.
    pub steps: usize,
    /// Total collisions: 0.5 per car per step spent sharing a cell, so two cars overlapping for
    /// one step count 1 (the code's `ncollision_total`).
    pub collisions: f64,
    /// Cars that arrived through the sources (scripted [`TrafficJunction::place_car`] cars are
    /// not counted).
    pub cars_spawned: usize,
    /// Cars that reached their destination (the code's `success_pass`).
    pub cars_passed: usize,
    /// Sum over steps of the number of slots active at the start of the step.
    pub active_slot_steps: usize,
}

/// Why [`TrafficJunction::place_car`] refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PlaceCarError {
    #[error("slot {slot} out of range (there are {n_slots} slots)")]
    SlotOutOfRange { slot: usize, n_slots: usize },
    #[error("slot {slot} already holds a car")]
    SlotActive { slot: usize },
    #[error("route {route} out of range (there are {n_routes} routes)")]
    RouteOutOfRange { route: usize, n_routes: usize },
    #[error(
        "position {pos} invalid on a route of {len} cells (a car never rests on its last cell)"
    )]
    PositionOutOfRange { pos: usize, len: usize },
}

/// A bad value for a direct setter.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrafficSetError {
    #[error("p_arrive must lie in [0, 1], got {0}")]
    PArrive(f64),
    #[error("max_agents must lie in [0, n_max = {n_max}], got {value}")]
    MaxAgents { value: usize, n_max: usize },
}

/// The traffic junction environment. See the module documentation.
///
/// Cloning is cheap (the layout and vocabulary are shared) and gives an independent copy of the
/// state, RNG included.
#[derive(Clone, Debug)]
pub struct TrafficJunction {
    stat: Arc<Static>,
    spec: EnvSpec,
    /// Current arrival probability per source and step.
    p_arrive: f64,
    /// Current cap on active cars (`max_agents`: N_total in easy, `n_max` otherwise).
    max_agents: usize,
    rng: SmallRng,
    slots: Vec<SlotState>,
    /// Active slots in the order their cars arrived: the code's `agents_active` list, which
    /// fixes the order of the check-and-remove loop.
    order: Vec<usize>,
    /// Number of cars per cell, row-major.
    occupancy: Vec<u8>,
    stats: EpisodeStats,
    /// The active cars in arrival order as every observation reads them: cell and the words
    /// they show ([`CarWords`]). Rebuilt after each change of the cars (`refresh_view`), so
    /// that each of the step's up to `n_max` observations scans a short flat list instead of
    /// chasing the route tables and word maps for every car again.
    view: Vec<CarWords>,
}

/// One active car as observations see it: its cell and its four words (`agent`,
/// `agent{slot+1}`, `route{r+1}`, `ay{y}x{x}`), in increasing order.
#[derive(Clone, Copy, Debug)]
struct CarWords {
    cell: Cell,
    words: [u32; 4],
}

impl TrafficJunction {
    /// Build the environment; the error names the bad config field. The state is that of
    /// `reset(0)`; call [`Env::reset`] before each episode.
    pub fn new(config: TrafficConfig) -> Result<TrafficJunction, TrafficConfigError> {
        config.validate()?;
        let ic3 = config.variant == TrafficVariant::Ic3Net;
        let layout = if ic3 {
            ic3net::layout(config.version)
        } else {
            Layout::for_version(config.version)
        };
        let vocab = Vocab::traffic(config.version, config.discrete_comm_words);
        let words = WordIds::new(&vocab, &layout, &config)?;
        let classes = ic3.then(|| ic3net::CellClasses::new(config.version, &layout));
        let side = 2 * config.vision + 1;
        let input_dim = match &classes {
            Some(c) => ic3net::input_dim(layout.routes.len(), config.vision, c),
            None => side * side * vocab.len(),
        };
        let spec = EnvSpec {
            n_slots: config.n_max,
            input_dim,
            action_heads: vec![2],
            max_steps: config.max_steps,
        };
        let road = layout.road_mask();
        let block = layout.block_mask();
        let mut source_cell = vec![false; road.len()];
        for s in &layout.sources {
            source_cell[layout.cell_index(s.cell)] = true;
        }
        let p_arrive = if ic3 {
            ic3net::arrival_rate(&config.p_arrive, 0.0)
        } else {
            config.p_arrive.initial()
        }
        .clamp(0.0, 1.0);
        let max_agents = match &config.n_total {
            Some(r) => (r.initial().max(0.0) as usize).min(config.n_max),
            None => config.n_max,
        };
        let n_cells = road.len();
        let n_slots = config.n_max;
        let mut env = TrafficJunction {
            stat: Arc::new(Static {
                config,
                layout,
                vocab,
                words,
                road,
                block,
                source_cell,
                ic3net: classes,
            }),
            spec,
            p_arrive,
            max_agents,
            rng: SmallRng::seed_from_u64(0),
            slots: vec![SlotState::default(); n_slots],
            order: Vec::with_capacity(n_slots),
            occupancy: vec![0; n_cells],
            stats: EpisodeStats::default(),
            view: Vec::with_capacity(n_slots),
        };
        env.reset(0);
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &TrafficConfig {
        &self.stat.config
    }

    /// The map.
    pub fn layout(&self) -> &Layout {
        &self.stat.layout
    }

    /// The observation vocabulary; index `((wy * (2v+1) + wx) * vocab.len() + word)` (not used
    /// by IC3Net's junction, whose layout is [`ic3net::input_dim`]'s).
    pub fn vocab(&self) -> &Vocab {
        &self.stat.vocab
    }

    /// Current arrival probability per source and step.
    pub fn p_arrive(&self) -> f64 {
        self.p_arrive
    }

    /// Current cap on simultaneously active cars (N_total in easy, `n_max` otherwise).
    pub fn max_agents(&self) -> usize {
        self.max_agents
    }

    /// Set p_arrive directly, bypassing the curriculum and its rounding (for tests, scripted
    /// scenarios and evaluation at a fixed rate). Takes effect at the next arrival phase.
    pub fn set_p_arrive(&mut self, p: f64) -> Result<(), TrafficSetError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(TrafficSetError::PArrive(p));
        }
        self.p_arrive = p;
        Ok(())
    }

    /// Set the cap on active cars directly (any version). Takes effect at the next arrival
    /// phase; cars already present stay.
    pub fn set_max_agents(&mut self, n: usize) -> Result<(), TrafficSetError> {
        if n > self.slots.len() {
            return Err(TrafficSetError::MaxAgents {
                value: n,
                n_max: self.slots.len(),
            });
        }
        self.max_agents = n;
        Ok(())
    }

    /// Per-episode counters.
    pub fn stats(&self) -> &EpisodeStats {
        &self.stats
    }

    /// Steps taken in this episode.
    pub fn steps_done(&self) -> usize {
        self.stats.steps
    }

    /// Number of cars on the map.
    pub fn n_active(&self) -> usize {
        self.order.len()
    }

    /// Active slots in the order their cars arrived.
    pub fn active_slots(&self) -> &[usize] {
        &self.order
    }

    /// The car in `slot`, if any.
    pub fn car(&self, slot: usize) -> Option<CarInfo> {
        let s = self.slots.get(slot)?;
        if !s.active {
            return None;
        }
        Some(CarInfo {
            slot,
            route: s.route,
            route_pos: s.pos,
            cell: self.cell_of(s),
            age: s.age,
            braked: s.braked && !s.spawned,
            // On IC3Net's junction the charge is the present car's (it may arrive on an
            // occupied source); on the paper's a refilled slot's charge was the leaving car's.
            collisions: if s.spawned && self.stat.ic3net.is_none() {
                0.0
            } else {
                s.collisions
            },
            spawned: s.spawned,
        })
    }

    /// What happened to `slot` on the last step (`None` if out of range).
    pub fn slot_step(&self, slot: usize) -> Option<SlotStep> {
        let s = self.slots.get(slot)?;
        Some(SlotStep {
            was_active: s.was_active,
            braked: s.braked,
            collisions: s.collisions,
            passed: s.passed,
            spawned: s.spawned,
        })
    }

    /// Input index of discrete-communication word `k` (0-based, word `talk{k+1}`) in the
    /// centre cell of an observation, where the code writes received words (original-code §4.4).
    /// `None` when discrete communication is off or `k` is out of range.
    pub fn talk_index(&self, k: usize) -> Option<u32> {
        let w = *self.stat.words.talk.get(k)?;
        let v = self.stat.config.vision as u32;
        let side = 2 * v + 1;
        Some((v * side + v) * self.stat.vocab.len() as u32 + w)
    }

    /// Put a car into an empty slot at position `route_pos` (0-based) of route `route`
    /// (0-based), with age `age`, for scripted scenarios. It joins the end of the arrival
    /// order, as an arriving car would. Nothing else changes: an overlap it creates is charged
    /// at the next step's check.
    pub fn place_car(
        &mut self,
        slot: usize,
        route: usize,
        route_pos: usize,
        age: u32,
    ) -> Result<(), PlaceCarError> {
        let n_slots = self.slots.len();
        let s = self
            .slots
            .get(slot)
            .ok_or(PlaceCarError::SlotOutOfRange { slot, n_slots })?;
        if s.active {
            return Err(PlaceCarError::SlotActive { slot });
        }
        let n_routes = self.stat.layout.routes.len();
        let len = self
            .stat
            .layout
            .routes
            .get(route)
            .ok_or(PlaceCarError::RouteOutOfRange { route, n_routes })?
            .len();
        if route_pos + 1 >= len {
            return Err(PlaceCarError::PositionOutOfRange {
                pos: route_pos,
                len,
            });
        }
        self.activate(slot, route, route_pos, age);
        self.refresh_view();
        Ok(())
    }

    /// Rebuild [`Self::view`] from the slots (after `reset`, `step` and `place_car`).
    fn refresh_view(&mut self) {
        let st = &*self.stat;
        self.view.clear();
        for &slot in &self.order {
            let car = &self.slots[slot];
            let cell = st.layout.routes[car.route][car.pos];
            let w = &st.words;
            let mut words = [
                w.agent,
                w.agent_slot[slot],
                w.route[car.route],
                w.ay[st.layout.cell_index(cell)],
            ];
            words.sort_unstable();
            self.view.push(CarWords { cell, words });
        }
    }

    fn cell_of(&self, s: &SlotState) -> Cell {
        self.stat.layout.routes[s.route][s.pos]
    }

    fn cell_idx(&self, s: &SlotState) -> usize {
        self.stat.layout.cell_index(self.cell_of(s))
    }

    fn activate(&mut self, slot: usize, route: usize, pos: usize, age: u32) {
        let s = &mut self.slots[slot];
        s.active = true;
        s.route = route;
        s.pos = pos;
        s.age = age;
        let s = self.slots[slot];
        let idx = self.cell_idx(&s);
        self.occupancy[idx] += 1;
        self.order.push(slot);
    }

    /// Age and collision check of one car: the first half of one pass of the loop in
    /// `Traffic:update` (original-code §3.2). A cell "holds more than one car" by the occupancy count.
    fn check_car(&mut self, slot: usize) {
        let s = self.slots[slot];
        let idx = self.cell_idx(&s);
        let st = &mut self.slots[slot];
        st.age += 1;
        st.step_age = st.age;
        if self.occupancy[idx] > 1 {
            st.collisions += 0.5;
            self.stats.collisions += 0.5;
        }
    }

    /// The second half of that pass: a car on its route's last cell leaves and frees its slot
    /// (the code parks it invisibly at (1,1)).
    fn remove_if_arrived(&mut self, slot: usize) {
        let s = self.slots[slot];
        if s.pos + 1 == self.stat.layout.routes[s.route].len() {
            let idx = self.cell_idx(&s);
            let st = &mut self.slots[slot];
            st.active = false;
            st.passed = true;
            self.occupancy[idx] -= 1;
            self.stats.cars_passed += 1;
        }
    }

    /// The arrival phase, `Traffic:add_agent` (original-code §3.2): sources in order; stop once
    /// `max_agents` cars are active; draw the route first, then the arrival coin, then a
    /// uniformly random free slot; no check that the source cell is empty.
    fn arrivals(&mut self) {
        for src in 0..self.stat.layout.sources.len() {
            if self.order.len() >= self.max_agents {
                return;
            }
            let routes = &self.stat.layout.sources[src].routes;
            let route = routes[self.rng.random_range(0..routes.len())];
            if self.rng.random::<f64>() < self.p_arrive {
                let n_free = self.slots.len() - self.order.len();
                if n_free == 0 {
                    return;
                }
                let k = self.rng.random_range(0..n_free);
                let slot = self
                    .slots
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| !s.active)
                    .nth(k)
                    .map(|(i, _)| i);
                if let Some(slot) = slot {
                    self.activate(slot, route, 0, 0);
                    self.slots[slot].spawned = true;
                    self.stats.cars_spawned += 1;
                }
            }
        }
    }
}

impl WordIds {
    fn new(
        vocab: &Vocab,
        layout: &Layout,
        config: &TrafficConfig,
    ) -> Result<WordIds, TrafficConfigError> {
        // Every word below exists by construction of the vocabulary, except `agent{n}` for too
        // many slots, which validate() already refuses; report rather than panic regardless.
        let look = |w: String, field: &'static str| {
            vocab
                .index_of(&w)
                .ok_or_else(|| TrafficConfigError::Invalid {
                    field,
                    reason: format!("needs the word `{w}`, missing from the vocabulary"),
                })
        };
        let mut ay = Vec::with_capacity((layout.height * layout.width) as usize);
        for y in 1..=layout.height {
            for x in 1..=layout.width {
                ay.push(look(format!("ay{y}x{x}"), "version")?);
            }
        }
        Ok(WordIds {
            agent: look("agent".into(), "version")?,
            block: look("block".into(), "version")?,
            agent_slot: (1..=config.n_max)
                .map(|i| look(format!("agent{i}"), "n_max"))
                .collect::<Result<_, _>>()?,
            route: (1..=layout.routes.len())
                .map(|r| look(format!("route{r}"), "version"))
                .collect::<Result<_, _>>()?,
            ay,
            talk: if config.discrete_comm_words > 1 {
                (1..=config.discrete_comm_words)
                    .map(|k| look(format!("talk{k}"), "discrete_comm_words"))
                    .collect::<Result<_, _>>()?
            } else {
                Vec::new()
            },
        })
    }
}

impl Env for TrafficJunction {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// All slots empty, counters zeroed, RNG reseeded. The arrival rate and cap set by the
    /// curriculum or the setters are kept. No car is present at step 1 (original-code §3.2).
    fn reset(&mut self, seed: u64) {
        self.rng = SmallRng::seed_from_u64(seed);
        self.slots
            .iter_mut()
            .for_each(|s| *s = SlotState::default());
        self.order.clear();
        self.occupancy.iter_mut().for_each(|o| *o = 0);
        self.stats = EpisodeStats::default();
        self.refresh_view();
    }

    fn active(&self, slot: usize) -> bool {
        self.slots.get(slot).is_some_and(|s| s.active)
    }

    /// The bag of words of the (2v+1)x(2v+1) window centred on the car (original-code §2):
    /// for every active car in the window, `agent`, `agent{slot+1}`, `route{r+1}` and
    /// `ay{y}x{x}` (its absolute cell); `block` for visible block cells (easy); nothing for
    /// cells off the map or for an inactive slot. Index = `(wy * (2v+1) + wx) * n_words + word`
    /// with (wy, wx) the window row and column; each index appears once (the code's OR), and
    /// the appended indices are sorted.
    fn observe(&self, slot: usize, out: &mut Vec<u32>) {
        if self.stat.ic3net.is_some() {
            return self.observe_ic3net(slot, out);
        }
        let Some(me) = self.slots.get(slot) else {
            return;
        };
        if !me.active {
            return;
        }
        let st = &*self.stat;
        let (cy, cx) = self.cell_of(me);
        let v = st.config.vision as i32;
        let side = 2 * v + 1;
        let n_words = st.vocab.len() as u32;
        let start = out.len();
        out.reserve(4 * self.view.len() + (side * side) as usize);
        // The visible cars by window cell: each car's words are sorted (`refresh_view`), so
        // cars in distinct cells, taken in window order, give the sorted tail directly. A cell
        // holding several cars, visible blocks, or more cars than the buffer holds take the
        // general path: everything appended, then sorted and deduplicated.
        let window = |car: &CarWords| {
            let (dy, dx) = (car.cell.0 - cy, car.cell.1 - cx);
            (dy.abs() <= v && dx.abs() <= v).then(|| ((dy + v) * side + (dx + v)) as u32)
        };
        let mut seen = [(0u32, 0u32); 32];
        let mut n_seen = 0;
        for (k, car) in self.view.iter().enumerate() {
            if let Some(win) = window(car) {
                if n_seen < seen.len() {
                    seen[n_seen] = (win, k as u32);
                }
                n_seen += 1;
            }
        }
        if !st.layout.blocks_visible && n_seen <= seen.len() {
            let seen = &mut seen[..n_seen];
            seen.sort_unstable_by_key(|&(win, _)| win);
            if seen.windows(2).all(|p| p[0].0 != p[1].0) {
                for &(win, k) in seen.iter() {
                    let base = win * n_words;
                    out.extend(self.view[k as usize].words.iter().map(|&w| base + w));
                }
                return;
            }
        }
        for car in &self.view {
            if let Some(win) = window(car) {
                let base = win * n_words;
                out.extend(car.words.iter().map(|&w| base + w));
            }
        }
        if st.layout.blocks_visible {
            for wy in 0..side {
                for wx in 0..side {
                    let cell = (cy + wy - v, cx + wx - v);
                    if st.layout.contains(cell) && st.block[st.layout.cell_index(cell)] {
                        out.push(((wy * side + wx) as u32) * n_words + st.words.block);
                    }
                }
            }
        }
        // Sort and deduplicate the appended tail in place (no allocation).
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

    fn position(&self, slot: usize) -> Option<(i32, i32)> {
        let s = self.slots.get(slot)?;
        s.active.then(|| self.cell_of(s))
    }

    /// One step of `Traffic:update` (original-code §3.2): every active car applies its action; then
    /// each car, in arrival order, ages by 1, is charged 0.5 collisions if its cell holds more
    /// than one car, and leaves if it is on its route's last cell; then cars arrive. Rewards,
    /// for slots active at the start of the step: -10 x collisions - 0.01 x τ (see
    /// [`ReuseReward`] for a slot refilled in the same step). Returns true once `max_steps`
    /// steps are done; there is no early end.
    ///
    /// IC3Net's junction steps by its own rules instead (`step_ic3net` in [`ic3net`]): its
    /// rewards go to the cars on the map at the end of the step, so a car arriving on an
    /// occupied source is charged in the slot it arrived in.
    ///
    /// Panics if `actions` or `rewards` is not `n_slots` long.
    fn step(&mut self, actions: &[usize], rewards: &mut [f32]) -> bool {
        let n = self.slots.len();
        assert_eq!(actions.len(), n, "one action per slot");
        assert_eq!(rewards.len(), n, "one reward per slot");
        for s in &mut self.slots {
            s.was_active = s.active;
            s.braked = false;
            s.collisions = 0.0;
            s.passed = false;
            s.spawned = false;
        }
        self.stats.active_slot_steps += self.order.len();
        if self.stat.ic3net.is_some() {
            self.step_ic3net(actions, rewards);
            return self.stats.steps >= self.stat.config.max_steps;
        }

        // 1. Actions.
        for (slot, &a) in actions.iter().enumerate() {
            let s = self.slots[slot];
            if !s.active {
                continue;
            }
            debug_assert!(a < 2, "traffic action {a} is neither gas (0) nor brake (1)");
            if a == ACTION_GAS {
                let len = self.stat.layout.routes[s.route].len();
                let old = self.cell_idx(&s);
                let st = &mut self.slots[slot];
                st.pos = (st.pos + 1).min(len - 1);
                let new = self
                    .stat
                    .layout
                    .cell_index(self.stat.layout.routes[st.route][st.pos]);
                self.occupancy[old] -= 1;
                self.occupancy[new] += 1;
            } else {
                self.slots[slot].braked = true;
            }
        }
        self.stats.steps += 1;

        // 2. Age, collision check, removal.
        match self.stat.config.removal_order {
            RemovalOrder::Sequential => {
                for k in 0..self.order.len() {
                    self.check_car(self.order[k]);
                    self.remove_if_arrived(self.order[k]);
                }
            }
            RemovalOrder::Simultaneous => {
                for k in 0..self.order.len() {
                    self.check_car(self.order[k]);
                }
                for k in 0..self.order.len() {
                    self.remove_if_arrived(self.order[k]);
                }
            }
        }
        let slots = &self.slots;
        self.order.retain(|&s| slots[s].active);

        // 3. Arrivals.
        self.arrivals();
        self.refresh_view();

        // 4. Rewards.
        let reuse = self.stat.config.reuse_reward;
        for (r, s) in rewards.iter_mut().zip(&self.slots) {
            *r = if s.was_active {
                let age = match reuse {
                    ReuseReward::NewCarAge => s.age,
                    ReuseReward::LeavingCarAge => s.step_age,
                };
                (-R_COLLISION * s.collisions - R_TIME * age as f64) as f32
            } else {
                0.0
            };
        }
        self.stats.steps >= self.stat.config.max_steps
    }

    fn success(&self) -> bool {
        self.stats.collisions == 0.0
    }

    /// p_arrive (and N_total in easy) at hardness `h`, rounded as the code does (original-code §5.6);
    /// call it between episodes, as the code does at the start of each epoch. IC3Net's junction
    /// follows its own curriculum, [`ic3net::arrival_rate`].
    fn set_curriculum(&mut self, h: f64) {
        let c = &self.stat.config;
        if c.variant == TrafficVariant::Ic3Net {
            self.p_arrive = ic3net::arrival_rate(&c.p_arrive, h).clamp(0.0, 1.0);
            return;
        }
        self.p_arrive = c.p_arrive.at_hardness(h).clamp(0.0, 1.0);
        if let Some(r) = &c.n_total {
            self.max_agents = (r.at_hardness(h).max(0.0) as usize).min(c.n_max);
        }
    }

    fn curriculum_value(&self) -> Option<f64> {
        Some(self.p_arrive)
    }

    fn view(&self) -> &dyn EnvView {
        self
    }
}
