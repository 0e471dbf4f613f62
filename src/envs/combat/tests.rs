//! Hand-built situations with their exact next state, and whole games.

use super::*;
use crate::envs::{Env, EnvView};

const A1: usize = 0;

/// A game of m a side with every unit placed by hand: `(cell, hp, cooldown)` per unit, the
/// model's first, and the initiative order fixed to `order`.
fn scene(cfg: CombatConfig, units: &[(Cell, i32, u32)], order: &[usize]) -> Combat {
    let mut g = Combat::new(cfg).unwrap();
    assert_eq!(units.len(), g.units().len());
    for (k, &(cell, hp, cd)) in units.iter().enumerate() {
        g.place_unit(k, cell, hp, cd).unwrap();
    }
    g.set_initiative(Some(order.to_vec())).unwrap();
    g
}

fn m(agents: usize) -> CombatConfig {
    CombatConfig {
        agents,
        ..CombatConfig::default()
    }
}

fn unit(cell: Cell, hp: i32, cooldown: u32) -> Unit {
    Unit {
        cell,
        hp,
        cooldown,
        killed: hp <= 0,
    }
}

fn shoot(k: usize) -> usize {
    ACTION_SHOOT + k
}

#[test]
fn an_out_of_range_shot_costs_the_cooldown() {
    let mut g = scene(m(1), &[((5, 5), 3, 0), ((5, 9), 3, 0)], &[0, 1]);
    assert!(!g.advance(&[shoot(1)]));
    assert_eq!(g.units(), &[unit((5, 5), 3, 1), unit((5, 9), 3, 0)]);
    // The bot's target is 4 cells away, out of its team's sight: it stays.
    assert_eq!(
        g.last_commands(),
        &[Some(Command::Shoot(1)), Some(Command::Stay)]
    );
}

#[test]
fn a_dead_target_can_still_be_shot() {
    // The second bot is down on the marine's right; the shot spends the cooldown and takes its
    // health below zero. The first bot, far away, keeps the game going.
    let mut g = scene(
        m(2),
        &[
            ((5, 5), 3, 0),
            ((1, 1), 3, 0),
            ((15, 15), 3, 0),
            ((5, 6), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    assert!(!g.advance(&[shoot(3), ACTION_STAY]));
    assert_eq!(g.units()[0], unit((5, 5), 3, 1));
    assert_eq!(g.units()[3], unit((5, 6), -1, 0));
    assert_eq!(
        g.health(Team::Bots),
        3,
        "a dead bot's health does not count"
    );
}

#[test]
fn no_shot_during_the_cooldown_and_one_the_step_after() {
    let mut g = scene(m(1), &[((5, 5), 3, 0), ((5, 6), 3, 0)], &[0, 1]);
    // Step 1: both fire (the marine first), both are hit.
    g.advance(&[shoot(1)]);
    assert_eq!(g.units(), &[unit((5, 5), 2, 1), unit((5, 6), 2, 1)]);
    // Step 2: both cool down; the marine's shot does nothing, the bot steps left into the
    // marine's cell and is blocked.
    g.advance(&[shoot(1)]);
    assert_eq!(g.units(), &[unit((5, 5), 2, 0), unit((5, 6), 2, 0)]);
    assert_eq!(g.last_commands()[1], Some(Command::Move(Move::Left)));
    // Step 3: both fire again.
    g.advance(&[shoot(1)]);
    assert_eq!(g.units(), &[unit((5, 5), 1, 1), unit((5, 6), 1, 1)]);
    assert_eq!(g.outcome(), Outcome::Running);
}

#[test]
fn shooting_ones_own_team_is_a_no_op_without_cooldown() {
    let mut g = scene(
        m(2),
        &[
            ((5, 5), 3, 0),
            ((5, 6), 3, 0),
            ((12, 12), 3, 0),
            ((12, 13), 3, 0),
        ],
        &[0, 1, 2, 3],
    );
    g.advance(&[shoot(0), shoot(0)]);
    assert_eq!(g.units()[..2], [unit((5, 5), 3, 0), unit((5, 6), 3, 0)]);
    // The paper's m slots name the enemies only: slot 0 is the first bot.
    let mut p = scene(
        CombatConfig {
            shoot_slots: ShootSlots::Enemies,
            ..m(2)
        },
        &[
            ((5, 5), 3, 0),
            ((1, 1), 3, 0),
            ((5, 6), 3, 0),
            ((15, 15), 3, 0),
        ],
        &[0, 1, 2, 3],
    );
    assert_eq!(p.env_spec().action_heads, vec![7]);
    assert_eq!(p.command(shoot(0)), Command::Shoot(2));
    p.advance(&[shoot(0), ACTION_STAY]);
    assert_eq!(p.units()[2].hp, 2);
}

#[test]
fn a_living_unit_blocks_a_move_a_dead_one_does_not() {
    let mut g = scene(
        m(2),
        &[
            ((5, 5), 3, 0),
            ((10, 5), 3, 0),
            ((5, 6), 3, 0),
            ((10, 6), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    assert!(!g.advance(&[ACTION_RIGHT, ACTION_RIGHT]));
    assert_eq!(
        g.units(),
        &[
            unit((5, 5), 2, 0),
            unit((10, 6), 3, 0),
            unit((5, 6), 3, 1),
            unit((10, 6), 0, 0),
        ]
    );
    assert_eq!(g.last_commands()[3], None, "the dead bot does not act");
    // The map edge blocks too.
    let mut e = scene(m(1), &[((1, 1), 3, 0), ((15, 15), 3, 0)], &[0, 1]);
    e.advance(&[ACTION_UP]);
    assert_eq!(e.units()[0].cell, (1, 1));
    e.advance(&[ACTION_LEFT]);
    assert_eq!(e.units()[0].cell, (1, 1));
    e.advance(&[ACTION_DOWN]);
    assert_eq!(e.units()[0].cell, (2, 1));
}

/// The first bot's nearest enemy is the marine 5 rows above it; the second bot, out of play,
/// stands beside that marine (`near`) or in a far corner.
fn sight_scene(dead_bot_near: bool) -> Combat {
    let dead_bot = if dead_bot_near { (4, 3) } else { (15, 1) };
    scene(
        m(2),
        &[
            ((3, 3), 3, 0),
            ((15, 15), 3, 0),
            ((8, 3), 3, 0),
            (dead_bot, 0, 0),
        ],
        &[0, 1, 2, 3],
    )
}

#[test]
fn a_bot_that_sees_no_enemy_stays() {
    let mut g = sight_scene(false);
    g.advance(&[ACTION_STAY, ACTION_STAY]);
    assert_eq!(g.units()[2], unit((8, 3), 3, 0));
    assert_eq!(g.last_commands()[2], Some(Command::Stay));
}

#[test]
fn a_dead_bots_sight_still_counts_for_its_team() {
    let mut g = sight_scene(true);
    assert!(g.visible_to_bots(A1));
    g.advance(&[ACTION_STAY, ACTION_STAY]);
    // Straight up (dx = 0, so vertical with probability 1).
    assert_eq!(g.units()[2], unit((7, 3), 3, 0));
    assert_eq!(g.units()[0], unit((3, 3), 3, 0));
}

#[test]
fn the_paper_option_walks_to_the_nearest_visible_enemy() {
    // The nearest marine (3 columns right) is unseen; the other (4 left) is seen by the dead bot.
    let units = [
        ((8, 11), 3, 0),
        ((8, 4), 3, 0),
        ((8, 8), 3, 0),
        ((8, 3), 0, 0),
    ];
    let mut code = scene(m(2), &units, &[0, 1, 2, 3]);
    code.advance(&[ACTION_STAY, ACTION_STAY]);
    assert_eq!(code.units()[2].cell, (8, 8));
    let paper = CombatConfig {
        bot_target: BotTarget::NearestVisible,
        ..m(2)
    };
    let mut p = scene(paper, &units, &[0, 1, 2, 3]);
    p.advance(&[ACTION_STAY, ACTION_STAY]);
    assert_eq!(p.units()[2].cell, (8, 7));
}

#[test]
fn a_bot_on_its_targets_cell_while_cooling_down_moves_left() {
    let mut g = scene(m(1), &[((5, 5), 3, 0), ((5, 5), 3, 1)], &[0, 1]);
    g.advance(&[ACTION_STAY]);
    assert_eq!(g.units(), &[unit((5, 5), 3, 0), unit((5, 4), 3, 0)]);
}

#[test]
fn a_unit_killed_earlier_in_the_step_does_not_act() {
    // The bot goes first and takes the marine's last point; the marine's shot never happens.
    let mut g = scene(m(1), &[((5, 5), 1, 0), ((5, 6), 3, 0)], &[1, 0]);
    assert!(g.advance(&[shoot(1)]));
    assert_eq!(g.units(), &[unit((5, 5), 0, 0), unit((5, 6), 3, 1)]);
    assert_eq!(g.last_commands(), &[None, Some(Command::Shoot(0))]);
    assert_eq!(g.outcome(), Outcome::Loss);
    assert!(!g.is_active(A1));
    let mut r = [0.0f32];
    g.terminal_rewards(&mut r);
    assert!((r[0] - (-0.1 * 3.0 - 1.0)).abs() < 1e-6, "{r:?}");
}

#[test]
fn the_game_ends_on_the_step_the_last_enemy_dies() {
    let mut g = scene(
        m(2),
        &[
            ((5, 5), 3, 0),
            ((4, 6), 3, 0),
            ((5, 6), 2, 0),
            ((12, 12), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    // Step 1: the first marine hits the bot, which answers on the nearest marine (a tie at
    // distance 1 goes to the lower index).
    assert!(!g.advance(&[shoot(2), ACTION_STAY]));
    assert_eq!(
        g.units()[..3],
        [unit((5, 5), 2, 1), unit((4, 6), 3, 0), unit((5, 6), 1, 1)]
    );
    // Step 2: the first marine is cooling down; the second's shot is the last one.
    assert!(g.advance(&[shoot(2), shoot(2)]));
    assert_eq!(
        g.units()[..3],
        [unit((5, 5), 2, 0), unit((4, 6), 3, 1), unit((5, 6), 0, 1)]
    );
    assert_eq!(g.last_commands()[2], None);
    assert_eq!((g.outcome(), g.steps_done()), (Outcome::Win, 2));
    assert!(!g.is_active(0) && !g.is_active(1));
    let mut r = [1.0f32; 2];
    g.terminal_rewards(&mut r);
    assert_eq!(r, [0.0, 0.0], "a win costs nothing");
    // A finished game does not move.
    assert!(g.advance(&[ACTION_UP, ACTION_UP]));
    assert_eq!(g.steps_done(), 2);
}

#[test]
fn terminal_rewards_of_a_time_out_and_a_draw() {
    let cfg = CombatConfig {
        max_steps: 2,
        ..m(2)
    };
    let units = [
        ((1, 1), 3, 0),
        ((1, 15), 3, 0),
        ((15, 1), 2, 0),
        ((15, 15), 3, 0),
    ];
    let mut g = scene(cfg.clone(), &units, &[0, 1, 2, 3]);
    let mut r = [0.0f32; 2];
    assert!(!g.step(&[ACTION_STAY; 2], &mut r));
    assert_eq!(r, [0.0, 0.0], "the code pays nothing before the end");
    assert!(g.step(&[ACTION_STAY; 2], &mut r));
    assert_eq!(g.outcome(), Outcome::TimeOut);
    g.terminal_rewards(&mut r);
    assert!(
        r.iter().all(|&x| (x - (-0.1 * 5.0 - 1.0)).abs() < 1e-6),
        "{r:?}"
    );
    // With the health cost paid every step, the end pays the -1 alone.
    let every = CombatConfig {
        health_penalty: HealthPenalty::EveryStep,
        ..cfg.clone()
    };
    let mut p = scene(every, &units, &[0, 1, 2, 3]);
    p.step(&[ACTION_STAY; 2], &mut r);
    assert!(r.iter().all(|&x| (x + 0.5).abs() < 1e-6), "{r:?}");
    p.step(&[ACTION_STAY; 2], &mut r);
    p.terminal_rewards(&mut r);
    assert_eq!(r, [-1.0, -1.0]);
    // Nobody left standing: a draw, -1 and no health.
    let mut d = scene(
        cfg,
        &[
            ((1, 1), 0, 0),
            ((1, 15), 0, 0),
            ((15, 1), 0, 0),
            ((15, 15), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    assert!(d.advance(&[ACTION_STAY; 2]));
    assert_eq!(d.outcome(), Outcome::Draw);
    d.terminal_rewards(&mut r);
    assert_eq!(r, [-1.0, -1.0]);
}

#[test]
fn an_observation_is_the_window_of_visible_units_words() {
    let mut g = scene(
        m(2),
        &[
            ((1, 5), 2, 1),
            ((9, 9), 3, 0),
            ((2, 6), 3, 0),
            ((1, 4), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    let v = g.vocab().clone();
    let n = v.len() as u32;
    let mut out = Vec::new();
    g.observe(A1, &mut out);
    let at = |win: u32, words: &[&str]| -> Vec<u32> {
        words
            .iter()
            .map(|w| win * n + v.index_of(w).unwrap())
            .collect()
    };
    // Itself in the centre (window cell 4), the bot below-right (cell 8); the dead bot to the
    // left and the off-map row above give nothing.
    let mut want = at(
        4,
        &[
            "marine",
            "agent1",
            "health2",
            "cooldown1",
            "team1",
            "ay1x5",
            "mana0",
            "shields0",
        ],
    );
    want.extend(at(
        8,
        &[
            "marine",
            "agent3",
            "health3",
            "cooldown0",
            "team2",
            "ay2x6",
            "mana0",
            "shields0",
        ],
    ));
    want.sort_unstable();
    assert_eq!(out, want);
    assert_eq!(g.env_spec().input_dim, 9 * 270);
    // Slots out of play observe nothing and are inactive.
    g.place_unit(A1, (1, 5), 0, 0).unwrap();
    out.clear();
    g.observe(A1, &mut out);
    assert!(out.is_empty() && !g.active(A1) && g.position(A1).is_none());
}

#[test]
fn the_map_is_drawn_with_both_teams_and_their_health() {
    let cfg = CombatConfig { size: 5, ..m(2) };
    let g = scene(
        cfg,
        &[
            ((1, 1), 3, 0),
            ((3, 3), 2, 1),
            ((3, 3), 1, 0),
            ((5, 5), 0, 0),
        ],
        &[0, 1, 2, 3],
    );
    let text = g.render().to_plain_string();
    let rows: Vec<&str> = text.lines().map(str::trim_end).collect();
    assert_eq!(rows[0], " A1:3  .    .    .    .");
    assert_eq!(rows[2], "  .    .   a2+2  .    .");
    assert_eq!(rows[4], "  .    .    .    .    .");
    assert_eq!(rows[5], "step 0/40  A: 2 up, hp 5  B: 1 up, hp 1  running");
    let map = g.scene().map.expect("combat has a map");
    assert_eq!(map.origin((3, 3)), Some((2, 10, CELL_CHARS)));
    assert_eq!(map.origin((6, 1)), None);
    assert_eq!(g.describe(1), "A2 hp 2 cd 1 at (3, 3)");
    assert_eq!(g.describe(3), "B2 down");
    assert_eq!(
        g.scene().action_names,
        [
            "up", "down", "left", "right", "stay", "shoot A1", "shoot A2", "shoot B1", "shoot B2"
        ]
    );
}

/// Play a game to its end with actions drawn from `seed`; returns every step's units.
fn play(g: &mut Combat, seed: u64, actions_seed: u64) -> Vec<Vec<Unit>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::SmallRng::seed_from_u64(actions_seed);
    g.reset(seed);
    let n_act = g.env_spec().action_heads[0];
    let mut frames = vec![g.units().to_vec()];
    let mut r = vec![0.0; g.agents()];
    let mut obs = Vec::new();
    for _ in 0..g.env_spec().max_steps {
        for j in 0..g.agents() {
            obs.clear();
            g.observe(j, &mut obs);
            assert!(obs.iter().all(|&i| (i as usize) < g.env_spec().input_dim));
            assert_eq!(obs.is_empty(), !g.active(j));
        }
        let a: Vec<usize> = (0..g.agents())
            .map(|_| rng.random_range(0..n_act))
            .collect();
        let over = g.step(&a, &mut r);
        frames.push(g.units().to_vec());
        if over {
            break;
        }
    }
    assert_ne!(g.outcome(), Outcome::Running);
    frames
}

#[test]
fn the_same_seed_and_actions_give_the_same_game() {
    let mut a = Combat::new(CombatConfig::default()).unwrap();
    let mut b = Combat::new(CombatConfig::default()).unwrap();
    let fa = play(&mut a, 11, 5);
    let fb = play(&mut b, 11, 5);
    assert_eq!(fa, fb);
    assert_eq!(a.outcome(), b.outcome());
    let fc = play(&mut b, 12, 5);
    assert_ne!(fa[0], fc[0], "another seed, another start");
}

#[test]
fn ten_and_twenty_a_side_run() {
    for (agents, words) in [(10, 280), (20, 300)] {
        let mut g = Combat::new(m(agents)).unwrap();
        assert_eq!(g.vocab().len(), words);
        assert_eq!(g.env_spec().input_dim, 9 * words);
        assert_eq!(g.env_spec().action_heads, vec![5 + 2 * agents]);
        let (mut marines_hit, mut bots_hit) = (false, false);
        for seed in 0..20 {
            let frames = play(&mut g, seed, seed + 100);
            assert!(frames.len() <= 41);
            let last = frames.last().unwrap();
            let alive = |r: std::ops::Range<usize>| last[r].iter().any(|u| !u.killed);
            let expect = match (alive(0..agents), alive(agents..2 * agents)) {
                (true, true) => Outcome::TimeOut,
                (true, false) => Outcome::Win,
                (false, true) => Outcome::Loss,
                (false, false) => Outcome::Draw,
            };
            assert_eq!(g.outcome(), expect);
            let hp = |r: std::ops::Range<usize>| last[r].iter().map(|u| u.hp).sum::<i32>();
            marines_hit |= hp(0..agents) < HEALTH * agents as i32;
            bots_hit |= hp(agents..2 * agents) < HEALTH * agents as i32;
        }
        // Both sides land shots: the bots close in, random marines hit now and then.
        assert!(marines_hit && bots_hit, "{agents}");
        // The highest unit's word is in use: a bot seen by a marine shows it.
        let top = g.vocab().index_of(&format!("agent{}", 2 * agents)).unwrap();
        let n = g.vocab().len() as u32;
        let mut seen = false;
        'games: for seed in 0..200 {
            g.reset(seed);
            for j in 0..agents {
                let mut obs = Vec::new();
                g.observe(j, &mut obs);
                if obs.iter().any(|&i| i % n == top) {
                    seen = true;
                    break 'games;
                }
            }
        }
        assert!(seen, "{agents}: agent{} never observed", 2 * agents);
    }
}

#[test]
fn placement_spreads_by_the_dispersion() {
    let spread = |dispersion: usize| {
        let mut g = Combat::new(CombatConfig {
            dispersion,
            ..CombatConfig::default()
        })
        .unwrap();
        let mut widest = 0;
        for seed in 0..300 {
            g.reset(seed);
            for team in [0..5, 5..10] {
                let cells: Vec<Cell> = g.units()[team].iter().map(|u| u.cell).collect();
                for a in &cells {
                    for b in &cells {
                        widest = widest.max(chebyshev(*a, *b));
                    }
                }
            }
            assert!(g.units().iter().all(|u| u.hp == HEALTH && u.cooldown == 0));
        }
        widest
    };
    assert_eq!(spread(2), 4, "the paper's 5x5 square");
    assert_eq!(spread(5), 10, "the code's 11x11 square");
}

#[test]
fn the_initiative_order_is_fresh_every_step() {
    let mut g = Combat::new(m(5)).unwrap();
    g.reset(3);
    let mut orders = Vec::new();
    let mut r = vec![0.0; 5];
    for _ in 0..5 {
        g.step(&[ACTION_STAY; 5], &mut r);
        let mut o = g.last_order().to_vec();
        orders.push(o.clone());
        o.sort_unstable();
        assert_eq!(o, (0..10).collect::<Vec<_>>());
    }
    orders.dedup();
    assert!(orders.len() > 1, "{orders:?}");
    assert!(g.set_initiative(Some(vec![0, 1, 2])).is_err());
    assert!(g.set_initiative(Some(vec![0; 10])).is_err());
}

#[test]
fn marines_playing_the_bots_policy_win_a_share_of_games() {
    // The marines decide at the start of the step, the bots at their own turn, so the bots keep
    // an edge, and with 3x3 sight most games end with both sides unaware of each other; the game
    // must still be winnable. The paper's enemy-only slots give the same games.
    let mut results = Vec::new();
    for shoot_slots in [ShootSlots::AllUnits, ShootSlots::Enemies] {
        let mut g = Combat::new(CombatConfig {
            shoot_slots,
            ..CombatConfig::default()
        })
        .unwrap();
        let (mut won, mut lost, mut timed_out) = (0, 0, 0);
        for seed in 0..400 {
            g.reset(seed);
            while g.outcome() == Outcome::Running {
                let a: Vec<usize> = (0..5)
                    .map(|j| {
                        let c = g.bot_command(j);
                        g.action_for(c).unwrap()
                    })
                    .collect();
                g.advance(&a);
            }
            match g.outcome() {
                Outcome::Win => won += 1,
                Outcome::Loss => lost += 1,
                _ => timed_out += 1,
            }
        }
        assert!(
            won >= 5 && lost > won && timed_out > lost,
            "{won} {lost} {timed_out}"
        );
        results.push((won, lost, timed_out));
    }
    assert_eq!(results[0], results[1]);
}

#[test]
fn the_map_names_who_shot_whom_and_who_fell() {
    // A1 and A2 both hit B1 (2 health): it falls to A2's shot; B2 hits A1 back.
    let mut g = scene(
        m(2),
        &[
            ((5, 5), 3, 0),
            ((6, 4), 3, 0),
            ((5, 4), 2, 0),
            ((4, 5), 3, 0),
        ],
        &[0, 1, 2, 3],
    );
    assert_eq!(g.shots_line(), "");
    g.advance(&[shoot(2), shoot(2)]);
    assert_eq!(g.last_hits(), [(0, 2), (1, 2), (3, 0)]);
    assert_eq!(g.shots_line(), "hits A1>B1 A2>B1 B2>A1  down B1");
    let rows = g.render().to_plain_string();
    assert_eq!(
        rows.lines().nth(17).map(str::trim_end),
        Some("hits A1>B1 A2>B1 B2>A1  down B1")
    );
    let cols = g.columns(0);
    assert_eq!(
        cols,
        [
            ("hp", "2".to_string()),
            ("cd", "1".to_string()),
            ("target", "B2@1".to_string())
        ]
    );
    assert!(g.columns(2).is_empty(), "a unit out of play has no columns");
    // The trace of the step: order, no draws (nobody walked), the commands, the hits.
    let tr = g.step_trace();
    assert_eq!((tr.steps, tr.order.as_slice()), (1, &[0, 1, 2, 3][..]));
    assert!(tr.draws.is_empty());
    assert_eq!(tr.commands, [Some(7), Some(7), None, Some(5)]);
    assert_eq!(tr.hits, [(0, 2), (1, 2), (3, 0)]);
    assert!(!tr.units[2].alive && tr.units[0].alive);
}
