//! Hand-built scenarios on IC3Net's junction, each checked by hand against the rules of its
//! code (docs/ic3net-junction.md). Cells are 1-based (row, column); IC3Net's 0-based
//! `(r, c)` is `(r + 1, c + 1)` here. Routes are IC3Net's `route_id`s.

use super::*;
use crate::envs::Env;

const G: usize = ACTION_GAS;
const B: usize = ACTION_BRAKE;

/// IC3Net's junction on `version`, vision `vision`, `n_max` slots, arrivals off.
fn quiet(version: TrafficVersion, vision: usize, n_max: usize) -> TrafficJunction {
    let mut c = TrafficConfig::ic3net(version);
    c.vision = vision;
    c.n_max = n_max;
    let mut e = TrafficJunction::new(c).unwrap();
    e.reset(1);
    e.set_p_arrive(0.0).unwrap();
    e
}

fn step(e: &mut TrafficJunction, actions: &[usize]) -> Vec<f32> {
    let mut a = vec![B; e.spec().n_slots];
    a[..actions.len()].copy_from_slice(actions);
    let mut r = vec![f32::NAN; a.len()];
    e.step(&a, &mut r);
    r
}

fn assert_rewards(got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!(
            (*g as f64 - w).abs() < 1e-5,
            "rewards {got:?}, expected {want:?}"
        );
    }
}

fn obs(e: &TrafficJunction, slot: usize) -> Vec<u32> {
    let mut v = Vec::new();
    e.observe(slot, &mut v);
    v
}

fn cell(e: &TrafficJunction, slot: usize) -> Option<Cell> {
    e.car(slot).map(|c| c.cell)
}

#[test]
fn the_routes_are_the_commnet_roads_in_ic3nets_order() {
    // Route lengths per source, as IC3Net's route finder lists them.
    let lens = |l: &Layout| -> Vec<Vec<usize>> {
        l.sources
            .iter()
            .map(|s| s.routes.iter().map(|&r| l.routes[r].len()).collect())
            .collect()
    };
    let easy = ic3net::layout(TrafficVersion::Easy);
    assert_eq!(lens(&easy), vec![vec![7], vec![7]]);
    assert_eq!(easy.routes[0], (1..=7).map(|y| (y, 4)).collect::<Vec<_>>());
    assert_eq!(easy.routes[1], (1..=7).map(|x| (4, x)).collect::<Vec<_>>());
    let medium = ic3net::layout(TrafficVersion::Medium);
    assert_eq!(lens(&medium), vec![vec![14, 13, 15]; 4]);
    let cells: Vec<Cell> = medium.sources.iter().map(|s| s.cell).collect();
    assert_eq!(cells, vec![(1, 7), (14, 8), (8, 1), (7, 14)]);
    let hard = ic3net::layout(TrafficVersion::Hard);
    let (a, b) = (
        vec![18, 17, 27, 9, 19, 26, 20],
        vec![18, 25, 19, 17, 16, 26, 11],
    );
    assert_eq!(
        lens(&hard),
        vec![
            a.clone(),
            b.clone(),
            b.clone(),
            a.clone(),
            b.clone(),
            a.clone(),
            a,
            b
        ]
    );
    // IC3Net's route 3 (the first right turn from the top-left source).
    assert_eq!(
        hard.routes[3],
        vec![
            (1, 5),
            (2, 5),
            (3, 5),
            (4, 5),
            (5, 5),
            (5, 4),
            (5, 3),
            (5, 2),
            (5, 1)
        ]
    );
    // Medium and hard: exactly the CommNet junction's routes, renumbered.
    for (v, l) in [
        (TrafficVersion::Medium, &medium),
        (TrafficVersion::Hard, &hard),
    ] {
        let mut mine = l.routes.clone();
        let mut theirs = Layout::for_version(v).routes;
        mine.sort();
        theirs.sort();
        assert_eq!(mine, theirs, "{v:?}");
    }
    assert!(!hard.blocks_visible && hard.blocks.is_empty());
}

#[test]
fn cell_classes_number_the_roads_as_ic3net_does() {
    let m = ic3net::CellClasses::new(
        TrafficVersion::Medium,
        &ic3net::layout(TrafficVersion::Medium),
    );
    let l = Layout::medium();
    let at = |c: Cell| m.class[l.cell_index(c)];
    assert_eq!((m.outside, m.car, m.n_classes), (56, 58, 59));
    // The horizontal road first (row 7 then row 8), then the vertical one, which renumbers
    // the four junction cells.
    assert_eq!(
        [at((7, 1)), at((7, 6)), at((7, 9)), at((8, 1))],
        [0, 5, 8, 14]
    );
    assert_eq!(
        [at((1, 7)), at((1, 8)), at((7, 7)), at((8, 8))],
        [28, 29, 40, 43]
    );
    assert_eq!([at((14, 8)), at((1, 1)), at((6, 6))], [55, 56, 56]);
    let e = ic3net::CellClasses::new(TrafficVersion::Easy, &ic3net::layout(TrafficVersion::Easy));
    let l = Layout::easy();
    // IC3Net's easy map counts its base from dim 6 though the map is 7 wide: the road cells
    // numbered 12 and 13 share their classes with "outside" and the unused road class.
    assert_eq!((e.outside, e.car, e.n_classes), (12, 14, 15));
    assert_eq!(e.class[l.cell_index((4, 4))], 10);
    assert_eq!(e.class[l.cell_index((6, 4))], 12);
    assert_eq!(e.class[l.cell_index((7, 4))], 13);
    let h = ic3net::CellClasses::new(TrafficVersion::Hard, &ic3net::layout(TrafficVersion::Hard));
    assert_eq!((h.outside, h.car, h.n_classes), (144, 146, 147));
    let mut roads: Vec<u32> = h.class.iter().copied().filter(|&c| c < 144).collect();
    roads.sort();
    roads.dedup();
    // 144 numbers handed out, 16 of them overwritten at the four junctions.
    assert_eq!(roads.len(), 128);
}

#[test]
fn observation_layout_and_size() {
    let dim = |v: TrafficVersion, vision: usize| {
        let mut c = TrafficConfig::ic3net(v);
        c.vision = vision;
        TrafficJunction::new(c).unwrap().spec().input_dim
    };
    // 1 (last action) + routes + (2v+1)^2 window cells x classes.
    assert_eq!(dim(TrafficVersion::Easy, 0), 1 + 2 + 15);
    assert_eq!(dim(TrafficVersion::Medium, 0), 1 + 12 + 59);
    assert_eq!(dim(TrafficVersion::Hard, 0), 1 + 56 + 147);
    assert_eq!(dim(TrafficVersion::Hard, 1), 1 + 56 + 9 * 147);

    // Vision 1 at the top source of the medium map: off-map and off-road cells are "outside".
    let mut e = quiet(TrafficVersion::Medium, 1, 10);
    e.place_car(0, 0, 0, 0).unwrap();
    let base = 13;
    let w = |k: u32, class: u32| base + k * 59 + class;
    assert_eq!(
        obs(&e, 0),
        vec![
            1,
            w(0, 56),
            w(1, 56),
            w(2, 56),
            w(3, 56),
            w(4, 28),
            w(4, 58),
            w(5, 29),
            w(6, 56),
            w(7, 30),
            w(8, 31)
        ]
    );
    assert_eq!(obs(&e, 1), Vec::<u32>::new(), "an empty slot sees nothing");
    assert!(
        obs(&e, 0)
            .iter()
            .all(|&i| (i as usize) < e.spec().input_dim)
    );

    // IC3Net parks every empty slot at its cell (0, 0): a window reaching (1, 1) counts them.
    let mut e = quiet(TrafficVersion::Hard, 5, 20);
    e.place_car(4, 0, 4, 0).unwrap(); // (5, 5), its window starts at (0, 0)
    assert_eq!(cell(&e, 4), Some((5, 5)));
    let o = obs(&e, 4);
    let base = 1 + 56;
    let at_1_1 = base + (11 + 1) * 147;
    assert_eq!(o.iter().filter(|&&i| i == at_1_1 + 146).count(), 19);
    assert!(o.contains(&(at_1_1 + 144)));
    let centre = base + (5 * 11 + 5) * 147;
    assert_eq!(o.iter().filter(|&&i| i == centre + 146).count(), 1);
    assert_eq!(o.len(), 1 + 121 + 19 + 1);
}

/// Two cars meet in the medium junction: positions, charges and rewards step by step.
#[test]
fn an_exact_short_episode() {
    let mut e = quiet(TrafficVersion::Medium, 0, 10);
    // Slot 0 southbound on route 0 at (6, 7); slot 1 eastbound on route 6 at (8, 6).
    e.place_car(0, 0, 5, 0).unwrap();
    e.place_car(1, 6, 5, 0).unwrap();
    assert_eq!((cell(&e, 0), cell(&e, 1)), (Some((6, 7)), Some((8, 6))));
    // base 13: [route, its cell's class (6,7) = 38, one car]; [route 6, (8,6) = 19, one car].
    assert_eq!(obs(&e, 0), vec![1, 13 + 38, 13 + 58]);
    assert_eq!(obs(&e, 1), vec![7, 13 + 19, 13 + 58]);

    // Step 1: both drive on, into the junction, in different cells: -0.01 x wait 1.
    assert_rewards(
        &step(&mut e, &[G, G]),
        &[-0.01, -0.01, 0., 0., 0., 0., 0., 0., 0., 0.],
    );
    assert_eq!((cell(&e, 0), cell(&e, 1)), (Some((7, 7)), Some((8, 7))));
    assert_eq!(e.stats().collisions, 0.0);

    // Step 2: slot 0 drives into (8, 7), where slot 1 brakes: each is charged 10.
    let r = step(&mut e, &[G, B]);
    assert_rewards(&r[..2], &[-10.02, -10.02]);
    assert_eq!((cell(&e, 0), cell(&e, 1)), (Some((8, 7)), Some((8, 7))));
    assert_eq!(e.car(0).unwrap().collisions, 1.0);
    assert_eq!(e.stats().collisions, 1.0);
    assert!(!e.success());
    // Both see their cell with two cars; slot 1 also its brake.
    assert_eq!(obs(&e, 0), vec![1, 13 + 42, 13 + 58, 13 + 58]);
    assert_eq!(obs(&e, 1), vec![0, 7, 13 + 42, 13 + 58, 13 + 58]);

    // Step 3: they part; the episode's failure stays.
    assert_rewards(&step(&mut e, &[G, G])[..2], &[-0.03, -0.03]);
    assert_eq!((cell(&e, 0), cell(&e, 1)), (Some((9, 7)), Some((8, 8))));
    assert_eq!(e.stats().collisions, 1.0);
    assert_eq!(obs(&e, 1), vec![7, 13 + 43, 13 + 58]);
    assert_eq!(e.steps_done(), 3);
}

/// A car waits on its destination until it drives off; its slot keeps its last action.
#[test]
fn a_car_leaves_by_driving_off_its_destination() {
    let mut e = quiet(TrafficVersion::Medium, 0, 1);
    e.place_car(0, 0, 12, 0).unwrap(); // (13, 7), one cell before the destination
    assert_rewards(&step(&mut e, &[G]), &[-0.01]);
    assert_eq!(
        cell(&e, 0),
        Some((14, 7)),
        "on the destination, still on the map"
    );
    assert_rewards(&step(&mut e, &[B]), &[-0.02]);
    assert_eq!(obs(&e, 0), vec![0, 1, 13 + 54, 13 + 58]);
    // Driving off: the car leaves with no reward; a new car takes the slot at once (p = 1,
    // the first source) and starts with the brake its slot last recorded.
    e.set_p_arrive(1.0).unwrap();
    assert_rewards(&step(&mut e, &[G]), &[0.0]);
    let s = e.slot_step(0).unwrap();
    assert!(s.was_active && s.passed && s.spawned);
    assert_eq!(e.stats().cars_passed, 1);
    let car = e.car(0).unwrap();
    assert_eq!((car.cell, car.age), ((1, 7), 0));
    assert_eq!(obs(&e, 0)[0], 0);
    assert!(e.success());
}

/// A car arriving on an occupied source is charged in the same step, in its own slot.
#[test]
fn arriving_on_an_occupied_source_is_charged_at_once() {
    let mut e = quiet(TrafficVersion::Medium, 0, 2);
    e.place_car(0, 0, 0, 0).unwrap(); // on the first source, (1, 7)
    e.set_p_arrive(1.0).unwrap();
    let r = step(&mut e, &[B]);
    // The sitting car: -0.01 x 1 - 10; the newcomer: wait 0, - 10. Both slots now full, so
    // no other source is visited.
    assert_rewards(&r, &[-10.01, -10.0]);
    assert_eq!(cell(&e, 1), Some((1, 7)));
    assert_eq!(e.car(1).unwrap().collisions, 1.0);
    assert_eq!(e.n_active(), 2);
    assert!(!e.success());
}

#[test]
fn arrivals_visit_the_sources_in_order_until_the_slots_are_full() {
    let mut c = TrafficConfig::ic3net(TrafficVersion::Hard);
    c.n_max = 3;
    let mut e = TrafficJunction::new(c).unwrap();
    e.set_p_arrive(1.0).unwrap();
    for seed in 0..20 {
        e.reset(seed);
        step(&mut e, &[]);
        let mut sources: Vec<usize> = (0..3)
            .map(|s| {
                let r = e.car(s).unwrap().route;
                e.layout()
                    .sources
                    .iter()
                    .position(|so| so.routes.contains(&r))
                    .unwrap()
            })
            .collect();
        sources.sort();
        assert_eq!(sources, vec![0, 1, 2], "seed {seed}");
    }
}

#[test]
fn the_curriculum_follows_ic3nets_sum_and_floor() {
    let h = TrafficConfig::ic3net(TrafficVersion::Hard);
    let at = |c: &TrafficConfig, h: f64| ic3net::arrival_rate(&c.p_arrive, h);
    assert_eq!(at(&h, 0.0), 0.02);
    // 333 additions of 3e-5 stay below 0.03; the 334th reaches it.
    assert!((at(&h, 0.333) - 0.02).abs() < 1e-12);
    assert!((at(&h, 0.334) - 0.03).abs() < 1e-12);
    assert!((at(&h, 1.0) - 0.05).abs() < 1e-12);
    // Easy: the sum of 1000 additions falls short of 0.3, so IC3Net's easy junction ends at 0.29.
    let e = TrafficConfig::ic3net(TrafficVersion::Easy);
    assert!((at(&e, 1.0) - 0.29).abs() < 1e-12);
    assert!((at(&e, 0.049) - 0.10).abs() < 1e-12);
    assert!((at(&e, 0.05) - 0.11).abs() < 1e-12);
    // Medium: no curriculum.
    let m = TrafficConfig::ic3net(TrafficVersion::Medium);
    assert_eq!(at(&m, 0.7), 0.05);
    // The environment applies it.
    let mut env = TrafficJunction::new(h).unwrap();
    assert_eq!(env.p_arrive(), 0.02);
    env.set_curriculum(1.0);
    assert!((env.p_arrive() - 0.05).abs() < 1e-12);
    assert_eq!(env.curriculum_value(), Some(env.p_arrive()));
}

#[test]
fn bad_variant_configs_are_refused_by_name() {
    let err = |json: &str| {
        serde_json::from_str::<TrafficConfig>(json)
            .unwrap_err()
            .to_string()
    };
    let e = err(r#"{"version": "hard", "variant": "ic3"}"#);
    assert!(e.contains("ic3net") && e.contains("commnet"), "{e}");
    let e = err(r#"{"variant": "ic3net", "discrete_comm_words": 10}"#);
    assert!(e.contains("`discrete_comm_words`"), "{e}");
    let e = err(r#"{"version": "easy", "variant": "ic3net", "vision": 3}"#);
    assert!(e.contains("`vision`"), "{e}");
    let e = err(
        r#"{"variant": "ic3net", "p_arrive": {"start": 0.03, "min": 0.02, "max": 0.05, "increment": 0.01}}"#,
    );
    assert!(e.contains("`p_arrive.start`"), "{e}");
    let e = err(
        r#"{"variant": "ic3net", "n_total": {"start": 3, "min": 3, "max": 5, "increment": 1}}"#,
    );
    assert!(e.contains("`n_total`"), "{e}");
    let e = err(r#"{"variant": "ic3net", "removal_order": "simultaneous"}"#);
    assert!(e.contains("`removal_order`"), "{e}");
    let e = err(r#"{"variant": "ic3net", "n_max": 0}"#);
    assert!(e.contains("`n_max`"), "{e}");
    // The variant's own defaults fill what is left out; the paper's junction stays the default.
    let c: TrafficConfig =
        serde_json::from_str(r#"{"version": "hard", "variant": "ic3net"}"#).unwrap();
    assert_eq!(c, TrafficConfig::ic3net(TrafficVersion::Hard));
    assert_eq!((c.n_max, c.max_steps, c.vision), (20, 80, 0));
    let c: TrafficConfig = serde_json::from_str(r#"{"version": "hard"}"#).unwrap();
    assert_eq!(c.variant, TrafficVariant::CommNet);
    let back: TrafficConfig = serde_json::from_str(
        &serde_json::to_string(&TrafficConfig::ic3net(TrafficVersion::Easy)).unwrap(),
    )
    .unwrap();
    assert_eq!(back, TrafficConfig::ic3net(TrafficVersion::Easy));
}

#[test]
fn random_episodes_keep_the_variants_invariants() {
    use rand::rngs::SmallRng;
    use rand::{RngExt, SeedableRng};
    let mut c = TrafficConfig::ic3net(TrafficVersion::Hard);
    c.vision = 1;
    let mut e = TrafficJunction::new(c).unwrap();
    e.set_curriculum(1.0);
    let mut rng = SmallRng::seed_from_u64(5);
    for seed in 0..5 {
        e.reset(seed);
        let mut done = false;
        let mut crashes = 0.0;
        while !done {
            let a: Vec<usize> = (0..20).map(|_| rng.random_range(0..2)).collect();
            let mut r = vec![0.0; 20];
            done = e.step(&a, &mut r);
            for (s, &got) in r.iter().enumerate() {
                match e.car(s) {
                    // -0.01 x wait, minus 10 for a crash.
                    Some(car) => {
                        let want = -0.01 * car.age as f64 - 10.0 * car.collisions;
                        assert!((got as f64 - want).abs() < 1e-4);
                        crashes += car.collisions;
                        let o = obs(&e, s);
                        assert!(o.windows(2).all(|p| p[0] <= p[1]));
                        assert!(o.iter().all(|&i| (i as usize) < e.spec().input_dim));
                    }
                    None => assert_eq!(got, 0.0),
                }
            }
        }
        assert_eq!(e.steps_done(), 80);
        assert_eq!(e.stats().collisions, crashes / 2.0);
        assert_eq!(e.success(), crashes == 0.0);
    }
}
