//! IC3Net's traffic junction (Singh et al., ICLR 2019), the second benchmark on the same maps:
//! its route order, its observation, its step and charges, and its arrival curriculum, as its
//! released code runs them (docs/ic3net-junction.md; every difference from the CommNet
//! paper's junction is listed in decisions §9).
//!
//! The road geometry is the CommNet junction's: IC3Net's route finder produces exactly the
//! routes of [`Layout`] (tested), only in another order, so the variant's layout is the same
//! routes renumbered. What differs is the rest: a car sits on its destination until it drives
//! off, collisions are checked after the arrivals and cost 10 per car, and a car sees its
//! last action, its route and the road cells of its window with a count of the cars there.

use rand::RngExt;

use super::config::{CurriculumRange, TrafficVersion};
use super::layout::{Cell, Layout, Source};
use super::{ACTION_GAS, TrafficJunction};

/// Time penalty per step in the system (IC3Net's `TIMESTEP_PENALTY`, -0.01 x wait).
const R_TIME: f64 = 0.01;
/// Charge per car standing in a cell with another car, per step (IC3Net's `CRASH_PENALTY`).
const R_CRASH: f64 = 10.0;

/// IC3Net's curriculum adds its step once per epoch over this many epochs (its README's
/// `--curr_start 250 --curr_end 1250`); hardness h stands for round(h x this) additions.
pub const CURRICULUM_ADDITIONS: usize = 1000;

/// IC3Net's order of sources and, per source, of its routes' destinations (1-based cells):
/// the output of its route finder, `get_routes`, and of `_set_paths_easy`
/// (docs/ic3net-junction.md, "Maps and routes").
fn route_order(version: TrafficVersion) -> Vec<(Cell, Vec<Cell>)> {
    match version {
        TrafficVersion::Easy => vec![((1, 4), vec![(7, 4)]), ((4, 1), vec![(4, 7)])],
        TrafficVersion::Medium => vec![
            ((1, 7), vec![(14, 7), (7, 1), (8, 14)]),
            ((14, 8), vec![(1, 8), (8, 14), (7, 1)]),
            ((8, 1), vec![(8, 14), (14, 7), (1, 8)]),
            ((7, 14), vec![(7, 1), (1, 8), (14, 7)]),
        ],
        TrafficVersion::Hard => {
            let (n1, n6, n13, n18) = ((1, 6), (1, 14), (18, 5), (18, 13));
            let (w5, w13, e6, e14) = ((5, 1), (13, 1), (6, 18), (14, 18));
            vec![
                ((1, 5), vec![n13, w13, e14, w5, e6, n18, n6]),
                ((1, 13), vec![n18, w13, e14, w5, n1, n13, e6]),
                ((6, 1), vec![e6, n18, n6, n13, w13, e14, n1]),
                ((14, 1), vec![e14, n18, n6, n13, n1, e6, w5]),
                ((18, 6), vec![n1, e6, w5, e14, n18, n6, w13]),
                ((18, 14), vec![n6, e6, w5, e14, w13, n1, n13]),
                ((5, 18), vec![w5, n1, n13, n6, n18, w13, e14]),
                ((13, 18), vec![w13, n1, n13, n6, e6, w5, n18]),
            ]
        }
    }
}

/// The variant's map: IC3Net's sources and routes in IC3Net's order (route `r` is its
/// `route_id` r), on the CommNet junction's roads, with no blocks (IC3Net has none) and
/// IC3Net's easy map of two straight routes only.
pub fn layout(version: TrafficVersion) -> Layout {
    let commnet = Layout::for_version(version);
    let mut routes = Vec::new();
    let mut sources = Vec::new();
    for (cell, dests) in route_order(version) {
        let heading = commnet
            .sources
            .iter()
            .find(|s| s.cell == cell)
            .map(|s| s.heading)
            .expect("IC3Net's sources are the CommNet junction's");
        let first = routes.len();
        for d in dests {
            let r = commnet
                .routes
                .iter()
                .find(|r| r[0] == cell && *r.last().expect("routes are non-empty") == d)
                .expect("IC3Net's routes are the CommNet junction's");
            routes.push(r.clone());
        }
        sources.push(Source {
            cell,
            heading,
            routes: (first..routes.len()).collect(),
        });
    }
    Layout {
        height: commnet.height,
        width: commnet.width,
        blocks: Vec::new(),
        blocks_visible: false,
        sources,
        routes,
    }
}

/// IC3Net's one-hot classes of the map's cells, as its `_set_grid` numbers them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CellClasses {
    /// Class of every cell, row-major: the road cell's number, or [`CellClasses::outside`].
    pub class: Vec<u32>,
    /// IC3Net's `BASE`: the class of cells off the road and off the map.
    pub outside: u32,
    /// The car-count channel (`CAR_CLASS`), `outside + 2`.
    pub car: u32,
    /// Classes per window cell (`vocab_size`), `outside + 3`.
    pub n_classes: u32,
}

impl CellClasses {
    /// Roads are IC3Net's rectangles (`get_road_blocks`), numbered row-major one after the
    /// other, a later rectangle renumbering the junction cells it shares with an earlier one.
    /// `BASE` is computed from IC3Net's `dim` (6 for the 7x7 easy map, which it widens by one),
    /// so on the easy map two road numbers coincide with `BASE` and `BASE + 1`, as in its code.
    pub fn new(version: TrafficVersion, layout: &Layout) -> CellClasses {
        let n = layout.height;
        // (rows, columns), 0-based half-open, as IC3Net's numpy slices.
        let all = 0..n;
        let rects: Vec<(std::ops::Range<i32>, std::ops::Range<i32>)> = match version {
            TrafficVersion::Easy => vec![(n / 2..n / 2 + 1, all.clone()), (all, n / 2..n / 2 + 1)],
            TrafficVersion::Medium => vec![
                (n / 2 - 1..n / 2 + 1, all.clone()),
                (all, n / 2 - 1..n / 2 + 1),
            ],
            TrafficVersion::Hard => vec![
                (n / 3 - 2..n / 3, all.clone()),
                (2 * n / 3..2 * n / 3 + 2, all.clone()),
                (all.clone(), n / 3 - 2..n / 3),
                (all, 2 * n / 3..2 * n / 3 + 2),
            ],
        };
        let dim = match version {
            TrafficVersion::Easy => n - 1,
            _ => n,
        } as u32;
        let outside = match version {
            TrafficVersion::Easy => 2 * dim,
            TrafficVersion::Medium => 4 * dim,
            TrafficVersion::Hard => 8 * dim,
        };
        let mut class = vec![outside; (n * n) as usize];
        let mut next = 0;
        for (rows, cols) in rects {
            for y in rows {
                for x in cols.clone() {
                    class[layout.cell_index((y + 1, x + 1))] = next;
                    next += 1;
                }
            }
        }
        CellClasses {
            class,
            outside,
            car: outside + 2,
            n_classes: outside + 3,
        }
    }
}

/// The observation's layout: index 0 is the last action (present after a brake), 1..=n_routes
/// the route, then the (2v+1)^2 window cells of [`CellClasses::n_classes`] each.
pub fn input_dim(n_routes: usize, vision: usize, classes: &CellClasses) -> usize {
    let side = 2 * vision + 1;
    1 + n_routes + side * side * classes.n_classes as usize
}

/// The arrival probability at curriculum hardness `h`, by IC3Net's `curriculum`: starting from
/// `min`, once per epoch of its curriculum it adds (max - min) / [`CURRICULUM_ADDITIONS`] to an
/// exact rate (in double precision, so the sum drifts) and uses that rate floored to a multiple
/// of `increment` (Python's `//`). Before the first addition the rate is `min` itself; with
/// `max <= min` there is no curriculum.
pub fn arrival_rate(r: &CurriculumRange, h: f64) -> f64 {
    let h = if h.is_nan() { 0.0 } else { h.clamp(0.0, 1.0) };
    let k = (h * CURRICULUM_ADDITIONS as f64).round() as usize;
    if k == 0 || r.max <= r.min {
        return r.min;
    }
    let step = (r.max - r.min) / CURRICULUM_ADDITIONS as f64;
    let mut exact = r.min;
    for _ in 0..k {
        exact += step;
    }
    r.increment * py_floor_div(exact, r.increment)
}

/// Python's float `a // b` (CPython's `float_floor_div`): fmod first, then the quotient of the
/// remainder-free part, so `1.0 // 0.1` is 9.0 where `floor(1.0 / 0.1)` is 10.0.
fn py_floor_div(a: f64, b: f64) -> f64 {
    let m = a % b;
    let mut div = (a - m) / b;
    if m != 0.0 && ((b < 0.0) != (m < 0.0)) {
        div -= 1.0;
    }
    if div == 0.0 {
        return 0.0f64.copysign(a / b);
    }
    let f = div.floor();
    if div - f > 0.5 { f + 1.0 } else { f }
}

impl TrafficJunction {
    /// IC3Net's `step`: every active car, in slot order, ages by one and brakes or drives on
    /// (driving off its destination leaves the map, its wait reset); then cars arrive
    /// (`_add_cars`); then every car on the map sharing its cell with another is charged one
    /// crash. Rewards go to the cars on the map after the arrivals: -0.01 x wait - 10 per crash,
    /// so a car arriving on an occupied source is charged at once and a car that left gets 0
    /// (IC3Net's `_get_reward`, alive mask applied).
    pub(super) fn step_ic3net(&mut self, actions: &[usize], rewards: &mut [f32]) {
        for (slot, &a) in actions.iter().enumerate() {
            let s = self.slots[slot];
            if !s.active {
                continue;
            }
            debug_assert!(a < 2, "traffic action {a} is neither gas (0) nor brake (1)");
            self.slots[slot].age += 1;
            self.slots[slot].step_age = self.slots[slot].age;
            if a != ACTION_GAS {
                self.slots[slot].braked = true;
                self.slots[slot].last_brake = true;
                continue;
            }
            let old = self.cell_idx(&s);
            self.occupancy[old] -= 1;
            let len = self.stat.layout.routes[s.route].len();
            let st = &mut self.slots[slot];
            if st.pos + 1 == len {
                // The last action stays that of the car's previous step, as in IC3Net.
                st.active = false;
                st.passed = true;
                st.age = 0;
                self.stats.cars_passed += 1;
            } else {
                st.pos += 1;
                st.last_brake = false;
                let new = self.cell_idx(&self.slots[slot]);
                self.occupancy[new] += 1;
            }
        }
        self.stats.steps += 1;
        let slots = &self.slots;
        self.order.retain(|&s| slots[s].active);

        self.arrivals_ic3net();

        for k in 0..self.order.len() {
            let slot = self.order[k];
            let idx = self.cell_idx(&self.slots[slot]);
            if self.occupancy[idx] > 1 {
                self.slots[slot].collisions = 1.0;
                // Two cars sharing a cell for one step count 1, as on the CommNet junction.
                self.stats.collisions += 0.5;
            }
        }
        for (r, s) in rewards.iter_mut().zip(&self.slots) {
            *r = if s.active {
                (-R_CRASH * s.collisions - R_TIME * s.age as f64) as f32
            } else {
                0.0
            };
        }
    }

    /// IC3Net's `_add_cars`: sources in order; stop once every slot holds a car; draw the
    /// arrival coin (arrive when u <= p), then a uniformly random free slot, then the route.
    fn arrivals_ic3net(&mut self) {
        for src in 0..self.stat.layout.sources.len() {
            if self.order.len() >= self.max_agents {
                return;
            }
            if self.rng.random::<f64>() > self.p_arrive {
                continue;
            }
            let n_free = self.slots.len() - self.order.len();
            let k = self.rng.random_range(0..n_free);
            let slot = self
                .slots
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.active)
                .nth(k)
                .map(|(i, _)| i)
                .expect("n_free > 0 free slots");
            let routes = &self.stat.layout.sources[src].routes;
            let route = routes[self.rng.random_range(0..routes.len())];
            self.activate(slot, route, 0, 0);
            self.slots[slot].spawned = true;
            self.stats.cars_spawned += 1;
        }
    }

    /// IC3Net's observation of one car, as sorted indices with the car counts repeated (the
    /// encoder's embedding bag sums them, so a count of 2 is twice the column):
    ///
    /// - 0 if the slot's last action was brake (IC3Net's `car_last_act`, kept across the cars
    ///   of a slot);
    /// - 1 + the route (IC3Net feeds its number scaled to [0, 1]; decisions §9);
    /// - per window cell, its class ([`CellClasses`]; off the map: outside) and the count of
    ///   cars in it on the car channel. IC3Net parks every empty slot at its cell (0, 0), the
    ///   map's (1, 1), which therefore counts them, off the road.
    pub(super) fn observe_ic3net(&self, slot: usize, out: &mut Vec<u32>) {
        let Some(me) = self.slots.get(slot).filter(|s| s.active) else {
            return;
        };
        let st = &*self.stat;
        let cls = st
            .ic3net
            .as_ref()
            .expect("the IC3Net variant has its classes");
        if me.last_brake {
            out.push(0);
        }
        out.push(1 + me.route as u32);
        let base = 1 + st.layout.routes.len() as u32;
        let (cy, cx) = self.cell_of(me);
        let v = st.config.vision as i32;
        let side = 2 * v + 1;
        let parked = (self.slots.len() - self.order.len()) as u32;
        for wy in 0..side {
            for wx in 0..side {
                let cell = (cy + wy - v, cx + wx - v);
                let at = base + ((wy * side + wx) as u32) * cls.n_classes;
                let (class, mut cars) = if st.layout.contains(cell) {
                    let i = st.layout.cell_index(cell);
                    (cls.class[i], self.occupancy[i] as u32)
                } else {
                    (cls.outside, 0)
                };
                if cell == (1, 1) {
                    cars += parked;
                }
                out.push(at + class);
                out.extend(std::iter::repeat_n(at + cls.car, cars as usize));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_floor_division_is_mimicked() {
        assert_eq!(py_floor_div(1.0, 0.1), 9.0);
        assert_eq!((1.0f64 / 0.1).floor(), 10.0);
        assert_eq!(py_floor_div(0.29, 0.01), 28.0);
        assert_eq!(py_floor_div(0.050000000000000946, 0.01), 5.0);
        assert_eq!(py_floor_div(0.29999999999999877, 0.01), 29.0);
        assert_eq!(py_floor_div(0.0, 0.01), 0.0);
        assert_eq!(py_floor_div(7.0, 2.0), 3.0);
    }
}
