//! Hand-built scenarios for the traffic junction. Route numbers in comments are the code's
//! 1-based `r{n}` (original-code §3.3); the API takes the 0-based index n-1.

use super::*;
use crate::envs::Env;
use crate::envs::render::CellStyle;
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

const G: usize = ACTION_GAS;
const B: usize = ACTION_BRAKE;

/// An environment with arrivals switched off, for scripted scenarios.
fn quiet(config: TrafficConfig) -> TrafficJunction {
    let mut e = TrafficJunction::new(config).unwrap();
    e.reset(1);
    e.set_p_arrive(0.0).unwrap();
    e
}

fn medium_with(f: impl FnOnce(&mut TrafficConfig)) -> TrafficConfig {
    let mut c = TrafficConfig::medium();
    f(&mut c);
    c
}

/// Step with `actions` given for the first slots and brake for the rest.
fn step(e: &mut TrafficJunction, actions: &[usize]) -> (Vec<f32>, bool) {
    let n = e.spec().n_slots;
    let mut a = vec![B; n];
    a[..actions.len()].copy_from_slice(actions);
    let mut r = vec![f32::NAN; n];
    let done = e.step(&a, &mut r);
    (r, done)
}

fn assert_close(got: f32, want: f64) {
    assert!(
        (got as f64 - want).abs() < 1e-5,
        "reward {got}, expected {want}"
    );
}

fn obs(e: &TrafficJunction, slot: usize) -> Vec<u32> {
    let mut v = Vec::new();
    e.observe(slot, &mut v);
    v
}

/// `observe` by its definition (original-code §2), from the cars' public state: every word of
/// every car and block in the window, then sorted and deduplicated.
fn observe_by_definition(e: &TrafficJunction, slot: usize) -> Vec<u32> {
    let Some(me) = e.car(slot) else {
        return Vec::new();
    };
    let (st, v) = (&*e.stat, e.config().vision as i32);
    let (side, n_words) = (2 * v + 1, e.vocab().len() as u32);
    let mut out = Vec::new();
    for wy in 0..side {
        for wx in 0..side {
            let cell = (me.cell.0 + wy - v, me.cell.1 + wx - v);
            let base = ((wy * side + wx) as u32) * n_words;
            for &s in e.active_slots() {
                let car = e.car(s).unwrap();
                if car.cell == cell {
                    let ay = st.words.ay[e.layout().cell_index(cell)];
                    let w = [
                        st.words.agent,
                        st.words.agent_slot[s],
                        st.words.route[car.route],
                        ay,
                    ];
                    out.extend(w.iter().map(|&w| base + w));
                }
            }
            if e.layout().blocks_visible
                && e.layout().contains(cell)
                && st.block[e.layout().cell_index(cell)]
            {
                out.push(base + st.words.block);
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

#[test]
fn input_dims_match_the_original_code() {
    let dim = |c: TrafficConfig| TrafficJunction::new(c).unwrap().spec().input_dim;
    assert_eq!(dim(TrafficConfig::medium()), 2016);
    assert_eq!(dim(TrafficConfig::hard()), 3654);
    assert_eq!(dim(TrafficConfig::easy()), 224);
    let mut easy_v1 = TrafficConfig::easy();
    easy_v1.vision = 1;
    assert_eq!(dim(easy_v1), 2016);
    assert_eq!(dim(medium_with(|c| c.vision = 0)), 224);
    assert_eq!(dim(medium_with(|c| c.discrete_comm_words = 10)), 9 * 234);
    let e = TrafficJunction::new(TrafficConfig::medium()).unwrap();
    assert_eq!(
        *e.spec(),
        EnvSpec {
            n_slots: 10,
            input_dim: 2016,
            action_heads: vec![2],
            max_steps: 40,
        }
    );
    assert_eq!(e.vocab().len(), 224);
    assert_eq!(
        TrafficJunction::new(TrafficConfig::hard())
            .unwrap()
            .vocab()
            .len(),
        406
    );
}

#[test]
fn new_rejects_an_invalid_config() {
    let err = TrafficJunction::new(medium_with(|c| c.n_max = 11)).unwrap_err();
    assert!(matches!(
        err,
        TrafficConfigError::Invalid { field: "n_max", .. }
    ));
}

#[test]
fn no_car_is_present_at_step_one() {
    for (config, expected_after) in [
        (TrafficConfig::easy(), 2), // 2 sources, cap N_total = 3
        (TrafficConfig::medium(), 4),
        (TrafficConfig::hard(), 8),
    ] {
        let mut e = TrafficJunction::new(config).unwrap();
        e.set_p_arrive(1.0).unwrap();
        e.reset(7);
        let n = e.spec().n_slots;
        for s in 0..n {
            assert!(!e.active(s));
            assert_eq!(e.position(s), None);
            assert!(obs(&e, s).is_empty());
        }
        let (r, done) = step(&mut e, &vec![G; n]);
        assert!(!done);
        assert!(r.iter().all(|&x| x == 0.0), "{r:?}");
        assert_eq!(e.stats().active_slot_steps, 0);
        // Cars arrive only at the end of the step: one per source with p = 1.
        assert_eq!(e.n_active(), expected_after);
        assert_eq!(e.stats().cars_spawned, expected_after);
        let mut cells: Vec<Cell> = e
            .active_slots()
            .iter()
            .map(|&s| e.position(s).unwrap())
            .collect();
        let mut sources: Vec<Cell> = e.layout().sources.iter().map(|s| s.cell).collect();
        cells.sort();
        sources.sort();
        assert_eq!(cells, sources);
        for &s in e.active_slots() {
            let car = e.car(s).unwrap();
            assert_eq!((car.age, car.route_pos, car.spawned), (0, 0, true));
        }
    }
}

#[test]
fn two_cars_entering_the_junction_together_collide_once() {
    let mut e = quiet(TrafficConfig::medium());
    e.place_car(0, 0, 5, 3).unwrap(); // r1 (southbound, column 7) at (6,7)
    e.place_car(1, 3, 6, 1).unwrap(); // r4 (westbound, row 7) at (7,8)
    assert_eq!(e.position(0), Some((6, 7)));
    assert_eq!(e.position(1), Some((7, 8)));
    let (r, _) = step(&mut e, &[G, G]);
    assert_eq!(e.position(0), Some((7, 7)));
    assert_eq!(e.position(1), Some((7, 7)));
    assert_close(r[0], -10.0 * 0.5 - 0.01 * 4.0);
    assert_close(r[1], -10.0 * 0.5 - 0.01 * 2.0);
    assert!(r[2..].iter().all(|&x| x == 0.0));
    assert_eq!(e.stats().collisions, 1.0);
    assert_eq!(e.car(0).unwrap().collisions, 0.5);
    assert!(!e.success());
    // They part: no further collision, only the time penalty.
    let (r, _) = step(&mut e, &[G, G]);
    assert_eq!(e.position(0), Some((8, 7)));
    assert_eq!(e.position(1), Some((7, 6)));
    assert_close(r[0], -0.05);
    assert_close(r[1], -0.03);
    assert_eq!(e.stats().collisions, 1.0);
}

#[test]
fn three_cars_in_one_cell_make_one_and_a_half_collisions() {
    let mut e = quiet(TrafficConfig::medium());
    e.place_car(0, 0, 5, 0).unwrap(); // r1 at (6,7)
    e.place_car(1, 3, 6, 0).unwrap(); // r4 at (7,8)
    e.place_car(2, 11, 7, 0).unwrap(); // r12 (north on 8, west on 7) at (7,8)
    assert_eq!(e.position(2), Some((7, 8)));
    let (r, _) = step(&mut e, &[G, G, G]);
    for (s, &reward) in r.iter().enumerate().take(3) {
        assert_eq!(e.position(s), Some((7, 7)));
        assert_close(reward, -5.01);
    }
    assert_eq!(e.stats().collisions, 1.5);
}

#[test]
fn braking_behind_a_car_avoids_the_collision() {
    let mut e = quiet(TrafficConfig::medium());
    e.place_car(0, 0, 3, 0).unwrap(); // r1 at (4,7)
    e.place_car(1, 0, 2, 0).unwrap(); // r1 at (3,7), right behind
    let (r, _) = step(&mut e, &[B, G]); // the follower drives into the braking car
    assert_eq!(e.position(1), Some((4, 7)));
    assert_close(r[0], -5.01);
    assert_close(r[1], -5.01);
    assert!(e.car(0).unwrap().braked);
    assert!(!e.car(1).unwrap().braked);
    let (r, _) = step(&mut e, &[G, B]);
    assert_close(r[0], -0.02);
    assert_close(r[1], -0.02);
    assert_eq!(e.stats().collisions, 1.0);
}

#[test]
fn a_car_on_its_last_cell_leaves_and_its_slot_is_reused_in_the_same_step() {
    for reuse in [ReuseReward::NewCarAge, ReuseReward::LeavingCarAge] {
        let mut e = TrafficJunction::new(medium_with(|c| {
            c.n_max = 1;
            c.reuse_reward = reuse;
        }))
        .unwrap();
        e.reset(3);
        e.set_p_arrive(1.0).unwrap();
        e.place_car(0, 0, 12, 5).unwrap(); // r1 at (13,7); the last cell is (14,7)
        let (r, _) = step(&mut e, &[G]);
        assert_eq!(e.stats().cars_passed, 1);
        // The freed slot was refilled at S1, the first source visited; the cap of one car
        // then stopped the other sources.
        assert_eq!(e.stats().cars_spawned, 1);
        assert!(e.active(0));
        assert_eq!(e.position(0), Some((1, 7)));
        let car = e.car(0).unwrap();
        assert_eq!((car.age, car.route_pos, car.spawned), (0, 0, true));
        assert!(e.layout().sources[0].routes.contains(&car.route));
        let step_info = e.slot_step(0).unwrap();
        assert!(step_info.was_active && step_info.passed && step_info.spawned);
        match reuse {
            // The code reads the slot's age after the refill: the new car's 0.
            ReuseReward::NewCarAge => assert_eq!(r[0], 0.0),
            // The paper: the leaving car's own age, 6.
            ReuseReward::LeavingCarAge => assert_close(r[0], -0.06),
        }
        assert!(e.success());
    }
}

#[test]
fn a_car_reaching_its_destination_leaves() {
    let mut e = quiet(TrafficConfig::medium());
    e.place_car(4, 0, 12, 5).unwrap();
    let (r, _) = step(&mut e, &[B, B, B, B, G]);
    assert_close(r[4], -0.06);
    assert!(!e.active(4));
    assert_eq!(e.position(4), None);
    assert!(obs(&e, 4).is_empty());
    assert_eq!(e.car(4), None);
    assert_eq!(e.n_active(), 0);
    assert_eq!(e.stats().cars_passed, 1);
    // Inactive from now on: zero reward, action ignored.
    let (r, _) = step(&mut e, &[G, G, G, G, G]);
    assert!(r.iter().all(|&x| x == 0.0));
}

#[test]
fn a_car_spawning_on_an_occupied_source_collides_at_the_next_check() {
    let mut e = TrafficJunction::new(medium_with(|c| c.n_max = 2)).unwrap();
    e.reset(5);
    e.set_p_arrive(1.0).unwrap();
    e.place_car(0, 0, 0, 0).unwrap(); // at S1 = (1,7)
    let (r, _) = step(&mut e, &[B, B]);
    assert_close(r[0], -0.01);
    assert_eq!(r[1], 0.0);
    // The new car landed on the braking car: no emptiness check, not charged yet.
    assert_eq!(e.position(1), Some((1, 7)));
    assert_eq!(e.stats().collisions, 0.0);
    let (row, col) = e.grid_origin((1, 7));
    assert_eq!(e.render().get(row, col).map(|c| c.ch), Some('X'));
    let (r, _) = step(&mut e, &[B, B]);
    assert_close(r[0], -5.02);
    assert_close(r[1], -5.01);
    assert_eq!(e.stats().collisions, 1.0);
    assert!(!e.success());
}

#[test]
fn arrivals_stop_at_the_cap() {
    // Easy starts with N_total = 3 and has 2 sources.
    let mut e = TrafficJunction::new(TrafficConfig::easy()).unwrap();
    assert_eq!(e.max_agents(), 3);
    e.set_p_arrive(1.0).unwrap();
    e.reset(11);
    step(&mut e, &[]);
    assert_eq!(e.n_active(), 2);
    step(&mut e, &[G; 5]); // both leave their sources; S1 refills, then the cap stops S2
    assert_eq!(e.n_active(), 3);
    assert_eq!(e.stats().cars_spawned, 3);
    let cells: Vec<Cell> = e
        .active_slots()
        .iter()
        .map(|&s| e.position(s).unwrap())
        .collect();
    assert_eq!(cells[2], (1, 4));
    step(&mut e, &[B; 5]);
    assert_eq!(e.n_active(), 3);
    assert_eq!(e.stats().cars_spawned, 3);
    e.set_max_agents(5).unwrap();
    step(&mut e, &[G; 5]);
    assert_eq!(e.n_active(), 5);
    assert!(e.set_max_agents(6).is_err());
}

#[test]
fn rewards_of_a_scripted_episode_sum_as_computed_by_hand() {
    let mut e = quiet(medium_with(|c| c.max_steps = 5));
    e.place_car(0, 0, 11, 0).unwrap(); // r1 at (12,7), two cells from its end (14,7)
    e.place_car(4, 9, 5, 2).unwrap(); // r10 (north on column 8) at (9,8), age 2
    e.place_car(7, 6, 6, 0).unwrap(); // r7 (east on row 8) at (8,7)
    // Actions for slots (0, 4, 7) per step, and the rewards worked out by hand:
    // 1: all gas. 0 -> (13,7). 4 and 7 both enter (8,8): 0.5 collisions each.
    //    r0 = -0.01, r4 = -5 - 0.03, r7 = -5 - 0.01
    // 2: 0 gas -> (14,7), its last cell: checked (age 2) then removed. 4 -> (7,8); 7 brakes.
    //    r0 = -0.02, r4 = -0.04, r7 = -0.02
    // 3: slot 0 is gone (its gas is ignored, reward 0). 4 brakes, 7 -> (8,9).
    //    r4 = -0.05, r7 = -0.03
    // 4: 4 -> (6,8), 7 -> (8,10).  r4 = -0.06, r7 = -0.04
    // 5: both brake.               r4 = -0.07, r7 = -0.05; the episode ends.
    let script: [[usize; 3]; 5] = [[G, G, G], [G, G, B], [G, B, G], [B, G, G], [B, B, B]];
    let expected: [[f64; 3]; 5] = [
        [-0.01, -5.03, -5.01],
        [-0.02, -0.04, -0.02],
        [0.0, -0.05, -0.03],
        [0.0, -0.06, -0.04],
        [0.0, -0.07, -0.05],
    ];
    let mut totals = [0.0f64; 3];
    for (t, (acts, want)) in script.iter().zip(&expected).enumerate() {
        let mut a = vec![B; 10];
        a[0] = acts[0];
        a[4] = acts[1];
        a[7] = acts[2];
        let mut r = vec![0.0f32; 10];
        let done = e.step(&a, &mut r);
        assert_eq!(done, t == 4, "step {}", t + 1);
        for (k, &slot) in [0, 4, 7].iter().enumerate() {
            assert_close(r[slot], want[k]);
            totals[k] += r[slot] as f64;
        }
        for slot in [1, 2, 3, 5, 6, 8, 9] {
            assert_eq!(r[slot], 0.0);
        }
    }
    assert!((totals[0] - -0.03).abs() < 1e-5);
    assert!((totals[1] - -5.25).abs() < 1e-5);
    assert!((totals[2] - -5.15).abs() < 1e-5);
    assert!((totals.iter().sum::<f64>() - -10.43).abs() < 1e-5);
    assert_eq!(e.position(4), Some((6, 8)));
    assert_eq!(e.position(7), Some((8, 10)));
    let s = *e.stats();
    assert_eq!(s.steps, 5);
    assert_eq!(s.collisions, 1.0);
    assert_eq!(s.cars_passed, 1);
    assert_eq!(s.cars_spawned, 0);
    assert_eq!(s.active_slot_steps, 3 + 3 + 2 + 2 + 2);
    assert!(!e.success());
}

#[test]
fn cars_sharing_a_destination_follow_the_codes_removal_order() {
    for order in [RemovalOrder::Sequential, RemovalOrder::Simultaneous] {
        let mut e = quiet(medium_with(|c| c.removal_order = order));
        e.place_car(1, 7, 11, 0).unwrap(); // r8 (east then south on column 7) at (13,7)
        e.place_car(0, 0, 12, 0).unwrap(); // r1 at (13,7), arriving after slot 1
        assert_eq!(e.active_slots(), &[1, 0]);
        let (r, _) = step(&mut e, &[G, G]);
        assert_eq!(e.stats().cars_passed, 2);
        assert!(!e.success());
        match order {
            // The earlier arrival is checked first, sees two cars, and leaves; the other then
            // finds itself alone.
            RemovalOrder::Sequential => {
                assert_close(r[1], -5.01);
                assert_close(r[0], -0.01);
                assert_eq!(e.stats().collisions, 0.5);
            }
            RemovalOrder::Simultaneous => {
                assert_close(r[1], -5.01);
                assert_close(r[0], -5.01);
                assert_eq!(e.stats().collisions, 1.0);
            }
        }
    }
}

/// Play a whole episode with pseudo-random actions; return every observation and reward.
fn trace(config: &TrafficConfig, seed: u64, h: f64) -> (Vec<Vec<u32>>, Vec<f32>, EpisodeStats) {
    let mut e = TrafficJunction::new(config.clone()).unwrap();
    e.set_curriculum(h);
    e.reset(seed);
    let n = e.spec().n_slots;
    let mut policy = SmallRng::seed_from_u64(99);
    let (mut observations, mut rewards) = (Vec::new(), Vec::new());
    let mut r = vec![0.0; n];
    loop {
        for s in 0..n {
            observations.push(obs(&e, s));
        }
        let a: Vec<usize> = (0..n)
            .map(|_| usize::from(policy.random::<f64>() < 0.3))
            .collect();
        let done = e.step(&a, &mut r);
        rewards.extend_from_slice(&r);
        if done {
            return (observations, rewards, *e.stats());
        }
    }
}

#[test]
fn same_seed_and_actions_give_the_same_episode() {
    for config in [
        TrafficConfig::easy(),
        TrafficConfig::medium(),
        TrafficConfig::hard(),
    ] {
        let a = trace(&config, 42, 1.0);
        let b = trace(&config, 42, 1.0);
        assert_eq!(a, b);
        assert!(a.2.cars_spawned > 0, "{:?}", config.version);
        let c = trace(&config, 43, 1.0);
        assert_ne!(
            a, c,
            "{:?}: another seed should change the episode",
            config.version
        );
    }
    // reset() restores everything: replaying on a used environment gives the same episode.
    let config = TrafficConfig::medium();
    let mut e = TrafficJunction::new(config.clone()).unwrap();
    e.set_curriculum(1.0);
    e.reset(1);
    let mut r = vec![0.0; 10];
    for _ in 0..17 {
        e.step(&[G; 10], &mut r);
    }
    let first = trace(&config, 5, 1.0);
    let clone = e.clone();
    e.reset(5);
    let mut again = clone;
    again.reset(5);
    for env in [&mut e, &mut again] {
        let mut policy = SmallRng::seed_from_u64(99);
        let mut obs_all = Vec::new();
        let mut rewards = Vec::new();
        loop {
            for s in 0..10 {
                obs_all.push(obs(env, s));
            }
            let a: Vec<usize> = (0..10)
                .map(|_| usize::from(policy.random::<f64>() < 0.3))
                .collect();
            let done = env.step(&a, &mut r);
            rewards.extend_from_slice(&r);
            if done {
                break;
            }
        }
        assert_eq!((obs_all, rewards, *env.stats()), first);
    }
}

#[test]
fn curriculum_values_at_zero_half_and_one() {
    let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
    let mut m = TrafficJunction::new(TrafficConfig::medium()).unwrap();
    assert!(close(m.p_arrive(), 0.05));
    for (h, p) in [(0.0, 0.05), (0.5, 0.13), (1.0, 0.20)] {
        m.set_curriculum(h);
        assert!(close(m.p_arrive(), p), "medium h={h}: {}", m.p_arrive());
        assert_eq!(m.max_agents(), 10);
    }
    let mut e = TrafficJunction::new(TrafficConfig::easy()).unwrap();
    assert!(close(e.p_arrive(), 0.1));
    assert_eq!(e.max_agents(), 3);
    for (h, p, n) in [(0.0, 0.1, 3), (0.5, 0.2, 4), (1.0, 0.3, 5)] {
        e.set_curriculum(h);
        assert!(close(e.p_arrive(), p), "easy h={h}: {}", e.p_arrive());
        assert_eq!(e.max_agents(), n, "easy h={h}");
    }
    let mut hd = TrafficJunction::new(TrafficConfig::hard()).unwrap();
    // 0.025 is rounded to 0.03 even before the curriculum starts.
    assert!(close(hd.p_arrive(), 0.03));
    for (h, p) in [(0.0, 0.03), (0.5, 0.06), (1.0, 0.10)] {
        hd.set_curriculum(h);
        assert!(close(hd.p_arrive(), p), "hard h={h}: {}", hd.p_arrive());
        assert_eq!(hd.max_agents(), 20);
    }
    // The curriculum survives reset; out-of-range h is clamped.
    hd.reset(9);
    assert!(close(hd.p_arrive(), 0.10));
    hd.set_curriculum(-3.0);
    assert!(close(hd.p_arrive(), 0.03));
    assert!(hd.set_p_arrive(1.5).is_err());
    assert!(hd.set_p_arrive(-0.1).is_err());
    hd.set_p_arrive(0.5).unwrap();
    assert_eq!(hd.p_arrive(), 0.5);
}

#[test]
fn observation_of_hand_placed_cars_has_exactly_the_expected_indices() {
    // Medium, v = 1, 224 words. Word ids (0-based): agent 1, agent1 2, agent4 5, agent6 217,
    // agent10 221, route1 109, route4 112, route5 113, route10 118,
    // ay{y}x{x} = 8 + 10 (y-1) + (x-1) for y, x <= 10.
    let mut e = quiet(TrafficConfig::medium());
    e.place_car(0, 0, 6, 0).unwrap(); // agent1, r1, at (7,7): window centre, cell 4
    e.place_car(3, 3, 6, 0).unwrap(); // agent4, r4, at (7,8): east, cell 5
    e.place_car(5, 4, 6, 0).unwrap(); // agent6, r5, also at (7,8)
    e.place_car(9, 9, 6, 0).unwrap(); // agent10, r10, at (8,8): south-east, cell 8
    e.place_car(1, 0, 0, 0).unwrap(); // agent2, r1, at (1,7): out of sight
    assert_eq!(e.position(5), Some((7, 8)));
    assert_eq!(e.position(9), Some((8, 8)));
    let cell = |p: u32, words: &[u32]| words.iter().map(|w| p * 224 + w).collect::<Vec<_>>();
    let mut expected = Vec::new();
    expected.extend(cell(4, &[1, 2, 109, 74])); // ay7x7 = 74
    // Both cars at (7,8) give `agent` and `ay7x8`: one bit each.
    expected.extend(cell(5, &[1, 5, 112, 75, 217, 113]));
    expected.extend(cell(8, &[1, 221, 118, 85])); // ay8x8 = 85
    expected.sort();
    assert_eq!(
        expected,
        vec![
            897, 898, 970, 1005, 1121, 1125, 1195, 1232, 1233, 1337, 1793, 1877, 1910, 2013
        ]
    );
    assert_eq!(obs(&e, 0), expected);
    // The car at the top edge: row above the map emits nothing, no neighbour in sight.
    assert_eq!(obs(&e, 1), cell(4, &[1, 3, 14, 109])); // agent2 3, ay1x7 14
    // observe appends to what the caller's buffer already holds.
    let mut out = vec![12345];
    e.observe(0, &mut out);
    assert_eq!(out[0], 12345);
    assert_eq!(out[1..], expected[..]);
    // Inactive slots append nothing.
    e.observe(2, &mut out);
    assert_eq!(out.len(), 1 + expected.len());
    e.observe(99, &mut out);
    assert_eq!(out.len(), 1 + expected.len());
}

#[test]
fn easy_observation_sees_the_visible_blocks() {
    let mut c = TrafficConfig::easy();
    c.vision = 1;
    let mut e = quiet(c);
    e.place_car(0, 0, 1, 0).unwrap(); // r1 at (2,4): blocks at columns 3 and 5 of rows 1..3
    assert_eq!(e.position(0), Some((2, 4)));
    // Own words in cell 4: agent 1, agent1 2, route1 109, ay2x4 21; `block` (108) in cells
    // 0, 2, 3, 5, 6, 8.
    let mut expected: Vec<u32> = [1, 2, 109, 21].iter().map(|w| 4 * 224 + w).collect();
    expected.extend([0, 2, 3, 5, 6, 8].iter().map(|p| p * 224 + 108));
    expected.sort();
    assert_eq!(obs(&e, 0), expected);
    // The README's easy setting, v = 0: only the own cell.
    let mut e = quiet(TrafficConfig::easy());
    e.place_car(0, 0, 1, 0).unwrap();
    assert_eq!(obs(&e, 0), vec![1, 2, 21, 109]);
}

#[test]
fn hard_observation_uses_the_hard_vocabulary() {
    let mut e = quiet(TrafficConfig::hard());
    e.place_car(0, 0, 0, 0).unwrap(); // agent1, r1, at A = (6,1): the west column is off-map
    e.place_car(19, 2, 1, 0).unwrap(); // agent20 (405), r3 (111), at (6,2): cell 5
    assert_eq!(e.position(0), Some((6, 1)));
    // ay6x1 = 58, ay6x2 = 59 (below 10x10, so at the front of the vocabulary).
    let mut expected: Vec<u32> = [1, 2, 58, 109].iter().map(|w| 4 * 406 + w).collect();
    expected.extend([1, 405, 111, 59].iter().map(|w| 5 * 406 + w));
    expected.sort();
    assert_eq!(obs(&e, 0), expected);
    assert_eq!(
        expected,
        vec![1625, 1626, 1682, 1733, 2031, 2089, 2141, 2435]
    );
}

#[test]
fn talk_words_sit_in_the_centre_cell() {
    let e = TrafficJunction::new(medium_with(|c| c.discrete_comm_words = 10)).unwrap();
    assert_eq!(e.spec().input_dim, 9 * 234);
    // talk1 is word 8, the centre cell is cell 4.
    assert_eq!(e.talk_index(0), Some(4 * 234 + 8));
    assert_eq!(e.talk_index(9), Some(4 * 234 + 17));
    assert_eq!(e.talk_index(10), None);
    let plain = TrafficJunction::new(TrafficConfig::medium()).unwrap();
    assert_eq!(plain.talk_index(0), None);
}

#[test]
fn place_car_rejects_bad_input() {
    let mut e = quiet(TrafficConfig::medium());
    assert_eq!(
        e.place_car(10, 0, 0, 0),
        Err(PlaceCarError::SlotOutOfRange {
            slot: 10,
            n_slots: 10
        })
    );
    assert_eq!(
        e.place_car(0, 12, 0, 0),
        Err(PlaceCarError::RouteOutOfRange {
            route: 12,
            n_routes: 12
        })
    );
    assert_eq!(
        e.place_car(0, 0, 13, 0),
        Err(PlaceCarError::PositionOutOfRange { pos: 13, len: 14 })
    );
    e.place_car(0, 0, 12, 0).unwrap();
    assert_eq!(
        e.place_car(0, 1, 0, 0),
        Err(PlaceCarError::SlotActive { slot: 0 })
    );
}

#[test]
fn arrivals_draw_routes_and_slots_uniformly() {
    let mut e = TrafficJunction::new(TrafficConfig::medium()).unwrap();
    e.set_p_arrive(1.0).unwrap();
    let mut route_counts = [0usize; 12];
    let mut slot_counts = [0usize; 10];
    let episodes = 3000;
    for seed in 0..episodes {
        e.reset(seed);
        step(&mut e, &[]);
        for &s in e.active_slots() {
            route_counts[e.car(s).unwrap().route] += 1;
            slot_counts[s] += 1;
        }
    }
    // Each source spawns every time; each of its 3 routes about 1000 times.
    for (r, &c) in route_counts.iter().enumerate() {
        assert!((850..1150).contains(&c), "route {}: {c}", r + 1);
    }
    // 4 cars per episode over 10 slots: about 1200 per slot.
    for (s, &c) in slot_counts.iter().enumerate() {
        assert!((1050..1350).contains(&c), "slot {s}: {c}");
    }
    // p = 0: nobody comes.
    e.set_p_arrive(0.0).unwrap();
    e.reset(1);
    for _ in 0..40 {
        step(&mut e, &[]);
    }
    assert_eq!(e.stats().cars_spawned, 0);
}

#[test]
fn random_rollouts_keep_the_invariants() {
    for config in [
        TrafficConfig::easy(),
        TrafficConfig::medium(),
        TrafficConfig::hard(),
    ] {
        let mut e = TrafficJunction::new(config).unwrap();
        e.set_curriculum(1.0);
        let n = e.spec().n_slots;
        let dim = e.spec().input_dim as u32;
        let mut policy = SmallRng::seed_from_u64(3);
        let mut r = vec![0.0; n];
        let mut buf = Vec::with_capacity(64);
        for seed in 0..30 {
            e.reset(seed);
            let mut reward_sum = 0.0f64;
            let mut collision_penalty = 0.0f64;
            loop {
                let a: Vec<usize> = (0..n).map(|_| policy.random_range(0..2)).collect();
                let done = e.step(&a, &mut r);
                reward_sum += r.iter().map(|&x| x as f64).sum::<f64>();
                collision_penalty += (0..n)
                    .filter_map(|s| e.slot_step(s))
                    .filter(|s| s.was_active)
                    .map(|s| 10.0 * s.collisions)
                    .sum::<f64>();
                assert!(e.n_active() <= e.max_agents());
                let mut listed: Vec<usize> = e.active_slots().to_vec();
                listed.sort();
                let active: Vec<usize> = (0..n).filter(|&s| e.active(s)).collect();
                assert_eq!(listed, active);
                for &s in &active {
                    let car = e.car(s).unwrap();
                    let route = &e.layout().routes[car.route];
                    assert!(
                        car.route_pos + 1 < route.len(),
                        "a car rests on its last cell"
                    );
                    assert_eq!(route[car.route_pos], car.cell);
                    buf.clear();
                    e.observe(s, &mut buf);
                    assert!(buf.windows(2).all(|w| w[0] < w[1]));
                    assert!(buf.iter().all(|&i| i < dim));
                    assert!(!buf.is_empty());
                    assert_eq!(buf, observe_by_definition(&e, s));
                }
                assert!(r.iter().all(|&x| x <= 0.0));
                if done {
                    break;
                }
            }
            let s = *e.stats();
            assert_eq!(s.steps, e.spec().max_steps);
            assert_eq!((s.collisions * 2.0).fract(), 0.0);
            assert_eq!(e.success(), s.collisions == 0.0);
            assert!((collision_penalty - 10.0 * s.collisions).abs() < 1e-9);
            assert!(reward_sum <= -10.0 * s.collisions + 1e-4);
            assert!(s.cars_passed <= s.cars_spawned);
        }
    }
}

#[test]
fn render_marks_roads_cars_braking_and_collisions() {
    let e = quiet(TrafficConfig::easy());
    let expected = [
        "      ### v ###      ",
        "      ### . ###      ",
        "######### . #########",
        " >  .  .  .  .  .  . ",
        "######### . #########",
        "      ### . ###      ",
        "      ### . ###      ",
    ]
    .join("\n");
    assert_eq!(e.render().to_plain_string(), expected);

    let mut e = quiet(TrafficConfig::medium());
    e.place_car(0, 0, 3, 0).unwrap(); // r1 at (4,7)
    e.place_car(9, 3, 2, 0).unwrap(); // r4 at (7,12)
    e.place_car(2, 6, 3, 0).unwrap(); // r7 at (8,4)
    e.place_car(3, 7, 3, 0).unwrap(); // r8 at (8,4) too
    let mut actions = vec![B; 10];
    actions[0] = G;
    actions[2] = B;
    actions[3] = B;
    let mut r = vec![0.0; 10];
    e.step(&actions, &mut r);
    let g = e.render();
    assert_eq!((g.width, g.height), (42, 14));
    let at = |cell: Cell| {
        let (row, col) = e.grid_origin(cell);
        let text: String = (0..3).map(|i| g.get(row, col + i).unwrap().ch).collect();
        (text, g.get(row, col).unwrap().style)
    };
    assert_eq!(
        at((5, 7)),
        ("@1 ".into(), CellStyle::Car { color_index: 0 })
    );
    assert_eq!(
        at((7, 12)),
        ("=10".into(), CellStyle::Braking { color_index: 9 })
    );
    assert_eq!(at((8, 4)), ("X3 ".into(), CellStyle::Collision));
    assert_eq!(at((1, 7)), (" v ".into(), CellStyle::Source));
    assert_eq!(at((14, 8)), (" ^ ".into(), CellStyle::Source));
    assert_eq!(at((2, 7)), (" . ".into(), CellStyle::Road));
    assert_eq!(at((1, 1)), ("   ".into(), CellStyle::Empty));
    // Medium's blocks are invisible and stay blank.
    assert_eq!(at((1, 6)), ("   ".into(), CellStyle::Empty));
    let text = g.to_plain_string();
    assert_eq!(text.lines().count(), 14);
    assert!(text.lines().all(|l| l.chars().count() == 42));
}

#[test]
fn the_scene_places_every_cell_where_render_draws_it() {
    for (config, side) in [
        (TrafficConfig::easy(), 7),
        (TrafficConfig::medium(), 14),
        (TrafficConfig::hard(), 18),
    ] {
        let e = quiet(config);
        let scene = e.view().scene();
        let map = scene.map.expect("traffic has a map");
        assert_eq!(
            (map.height, map.width, map.cell_chars),
            (side, side, CELL_CHARS)
        );
        assert_eq!(map.vision, e.config().vision as i32);
        assert_eq!(scene.action_names, ["gas", "brake"]);
        let g = e.render();
        assert_eq!(
            (g.width, g.height),
            (side as usize * CELL_CHARS, side as usize)
        );
        for y in 1..=side {
            for x in 1..=side {
                let (row, col) = e.grid_origin((y, x));
                assert_eq!(map.origin((y, x)), Some((row, col, CELL_CHARS)));
            }
        }
        assert_eq!(map.origin((side + 1, 1)), None);
    }
}
