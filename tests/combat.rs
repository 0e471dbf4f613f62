//! The combat task through the trainer: presets, configuration errors, and a short run that
//! learns.

use commnet::train::{ExperimentConfig, Trainer, presets};

fn combat_presets() -> Vec<&'static str> {
    presets::names()
        .into_iter()
        .filter(|n| n.starts_with("combat-"))
        .collect()
}

#[test]
fn every_table_3_cell_has_a_preset() {
    let names = combat_presets();
    assert_eq!(names.len(), 18, "{names:?}");
    for kind in ["independent", "fc", "discrete", "commnet"] {
        for module in ["mlp", "rnn", "lstm"] {
            assert!(names.contains(&format!("combat-{kind}-{module}").as_str()));
        }
    }
    for variant in ["m3", "m10", "vision2"] {
        for kind in ["independent", "commnet"] {
            assert!(names.contains(&format!("combat-{variant}-{kind}-mlp").as_str()));
        }
    }
    for name in names {
        let c = presets::load(name).unwrap();
        let cell = c.paper_cell.clone().unwrap();
        assert!(
            cell.starts_with("Table 3") && cell.contains("win rate"),
            "{name}: {cell}"
        );
        assert_eq!(c.task.label(), "combat");
        assert_eq!(c.train.epochs * c.train.updates_per_epoch, 30_000, "{name}");
        assert_eq!(c.train.curriculum, None, "{name}");
    }
}

fn combat(sets: &[&str]) -> Result<Trainer, String> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let cfg = presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&sets)
        .map_err(|e| e.to_string())?;
    Trainer::new(cfg, 1).map_err(|e| e.to_string())
}

#[test]
fn bad_combat_settings_are_named() {
    let e = combat(&["task.agents=0"]).err().unwrap();
    assert!(e.contains("task.agents"), "{e}");
    let e = combat(&["task.vision=8"]).err().unwrap();
    assert!(e.contains("task.vision") && e.contains("17x17"), "{e}");
    let e = combat(&["task.fog=1"]).err().unwrap();
    assert!(e.contains("task.fog") && e.contains("bot_target"), "{e}");
    let e = combat(&["task.shoot_slots=teammates"]).err().unwrap();
    assert!(
        e.contains("task.shoot_slots") && e.contains("enemies"),
        "{e}"
    );
    // Twenty a side builds (the released code stops at ten).
    let t = combat(&["task.agents=20", "train.episodes_per_update=2"]).unwrap();
    assert_eq!(t.cfg.task.label(), "combat");
}

/// A small game where a short run visibly pays: 2 a side on a 5x5 map, starting close, with
/// 5x5 sight (so the marines see their targets) and 10 steps.
fn small(seed: u64) -> ExperimentConfig {
    presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "task.agents=2".into(),
            "task.size=5".into(),
            "task.vision=2".into(),
            "task.dispersion=1".into(),
            "task.max_steps=10".into(),
            "model.hidden=16".into(),
            "train.episodes_per_update=64".into(),
            "train.shard_episodes=64".into(),
            "train.optimizer.lr=0.01".into(),
            format!("seed={seed}"),
        ])
        .unwrap()
}

#[test]
fn a_short_run_learns_to_fight() {
    // Tuned on seed 1 (the team reward rose by about 0.3 in 150 updates); checked on seed 3.
    let mut t = Trainer::new(small(3), 1).unwrap();
    let before = t.evaluate(500, 9, 0.0);
    for _ in 0..150 {
        t.update_once().unwrap();
    }
    let after = t.evaluate(500, 9, 0.0);
    assert!(
        after.reward > before.reward + 0.12 && after.success > before.success,
        "reward {:.3} -> {:.3}, win rate {:.3} -> {:.3}",
        before.reward,
        after.reward,
        before.success,
        after.success
    );
}

#[test]
fn the_workbench_draws_a_combat_game() {
    use commnet::tui::app::App;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use std::time::{Duration, Instant};
    let cfg = presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&["train.episodes_per_update=4".into()])
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    let start = Instant::now();
    while app.snapshot.is_none() {
        assert!(start.elapsed() < Duration::from_secs(120), "no snapshot");
        std::thread::sleep(Duration::from_millis(10));
        app.poll_worker();
    }
    let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
    t.draw(|f| commnet::tui::ui::render(&app, f)).unwrap();
    let buf = t.backend().buffer();
    let screen: String = (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n");
    app.quit();
    assert!(screen.contains("Table 3 (left), CommNet, MLP"), "{screen}");
    // The live episode shows the map, both teams and the status row. (The train view clips
    // the map to 58 columns, so the rightmost three of the 15 cells may be hidden.)
    assert!(
        screen.contains("step 0/40  A: 5 up, hp 15  B: 5 up, hp 15  running"),
        "{screen}"
    );
    let shown = |team: char| (1..=5).any(|k| screen.contains(&format!("{team}{k}:3")));
    assert!(shown('A') && shown('B'), "{screen}");
}

#[test]
fn metrics_and_evaluations_carry_win_draw_loss_and_enemy_health() {
    use std::sync::atomic::AtomicBool;
    let mut cfg = small(5);
    cfg.train.updates_per_epoch = 2;
    let mut t = Trainer::new(cfg, 1).unwrap();
    let m = t
        .run_epoch(&AtomicBool::new(false), |_, _, _| {})
        .unwrap()
        .unwrap();
    let o = &m.outcomes;
    let keys: Vec<&str> = o.keys().map(|k| k.as_str()).collect();
    assert_eq!(keys, ["draw", "enemy_health", "loss", "win"]);
    assert!(
        (o["win"] + o["draw"] + o["loss"] - 1.0).abs() < 1e-12,
        "{o:?}"
    );
    assert!((o["win"] - m.success).abs() < 1e-12, "{o:?}");
    // Two bots of 3 health each: between none and all of it left.
    assert!((0.0..=6.0).contains(&o["enemy_health"]), "{o:?}");
    // A win leaves the bots no health, so the code's reward is -1 per slot for every game not
    // won, less 0.1 per bot health point: the mean team reward (2 slots) follows exactly.
    let expected = -2.0 * (1.0 - o["win"]) - 2.0 * 0.1 * o["enemy_health"];
    assert!(
        (m.reward - expected).abs() < 1e-5,
        "{} vs {expected}",
        m.reward
    );
    let line = serde_json::to_value(&m).unwrap();
    assert!(line["outcomes"]["loss"].is_number(), "{line}");

    let r = t.evaluate(300, 4, 1.0);
    let o = &r.outcomes;
    assert!(
        (o["win"] - r.success).abs() < 1e-12 && o["loss"] > 0.0,
        "{o:?}"
    );
    assert!(
        (o["win"] + o["draw"] + o["loss"] - 1.0).abs() < 1e-12,
        "{o:?}"
    );
}

#[test]
fn tasks_without_outcomes_write_none_and_old_metrics_load() {
    let mut cfg = presets::load("traffic-easy-commnet-mlp").unwrap();
    cfg.train.episodes_per_update = 4;
    let t = Trainer::new(cfg, 1).unwrap();
    let r = t.evaluate(8, 1, 1.0);
    assert!(r.outcomes.is_empty());
    let v = serde_json::to_value(&r).unwrap();
    assert!(v.get("outcomes").is_none(), "{v}");
    let old: commnet::train::EvalReport = serde_json::from_value(serde_json::json!({
        "episodes": 8, "success": 0.5, "failure": 0.5, "failure_ci95": [0.2, 0.8],
        "reward": -1.0, "score": 0.5, "paper_score": 0.5, "hardness": 1.0,
        "curriculum_value": null
    }))
    .unwrap();
    assert!(old.outcomes.is_empty());
}

#[test]
fn the_analysis_tables_c_and_h_by_what_the_marine_did_and_its_health() {
    use commnet::analysis::cluster::ClusterChoice;
    use commnet::analysis::combat::{ACTS, act_of};
    use commnet::analysis::record::record_episodes;
    use commnet::analysis::{AnalyzeOptions, analyze};
    let t = Trainer::new(small(2), 1).unwrap();
    let opts = AnalyzeOptions {
        episodes: Some(12),
        clusters: ClusterChoice::Fixed { k: 3 },
        probe_episodes: 0,
        ..AnalyzeOptions::default()
    };
    let file = analyze(&t, "r", &opts).unwrap();
    assert!(file.traffic.is_none() && file.levers.is_none());
    let c = file.combat.as_ref().unwrap();
    let st = &c.main;
    // Every marine in play at every step is one sample, labelled as recorded.
    let recs = record_episodes(&t, 12, opts.eval_seed, 1.0, &[]).episodes;
    let mut n = 0;
    for s in &st.samples {
        let f = &recs[s.episode as usize].frames[s.t as usize];
        let a = f.agents.iter().find(|a| a.slot == s.slot as usize).unwrap();
        assert!(a.alive);
        assert_eq!(s.act, Some(act_of(a.action[0])));
        let hp = &a.columns.iter().find(|(k, _)| k == "hp").unwrap().1;
        assert_eq!(
            s.health.map(|h| h.to_string()).as_deref(),
            Some(hp.as_str())
        );
        assert_eq!(
            s.braked,
            a.action[0] >= 5,
            "the shots are the marked action"
        );
        n += 1;
    }
    let alive: usize = recs
        .iter()
        .flat_map(|r| &r.frames)
        .flat_map(|f| &f.agents)
        .filter(|a| a.alive)
        .count();
    assert_eq!(n, alive);
    // The tables partition the samples, and only the shoot row shoots.
    let names: Vec<&str> = c.by_act.iter().map(|r| r.group.as_str()).collect();
    assert_eq!(names, ACTS);
    assert_eq!(c.by_act.iter().map(|r| r.samples).sum::<usize>(), n);
    assert_eq!(c.by_health.iter().map(|r| r.samples).sum::<usize>(), n);
    assert_eq!((c.by_act[0].shoot_rate, c.by_act[1].shoot_rate), (0.0, 0.0));
    assert_eq!(c.by_act[2].shoot_rate, 1.0);
    for r in c.by_act.iter().chain(&c.by_health) {
        assert_eq!(r.per_cluster.iter().sum::<u32>() as usize, r.samples);
    }
    assert!(
        c.by_health
            .iter()
            .all(|r| ["hp 3", "hp 2", "hp 1"].contains(&r.group.as_str()))
    );
    // Saved and read back, with combat's CSV tables beside it.
    let dir = tempfile::tempdir().unwrap();
    let path = file.save(dir.path()).unwrap();
    let back = commnet::analysis::AnalysisFile::load(&path).unwrap();
    let b = back.combat.as_ref().unwrap();
    assert_eq!((&b.by_act, &b.by_health), (&c.by_act, &c.by_health));
    assert_eq!(b.main.samples, st.samples);
    assert!(dir.path().join("combat_groups.csv").exists());
    let text = commnet::analysis::summary::summary(&file);
    assert!(
        text.contains("by action:") && text.contains("by health:"),
        "{text}"
    );
}

#[test]
fn a_recorded_game_re_derives_step_by_step_from_its_first_state() {
    use commnet::analysis::record::record_episodes;
    use commnet::envs::combat::Combat;
    use commnet::train::TaskConfig;
    // Teams placed close (offsets of 2), so that bots walk, draw and shoot.
    let cfg = presets::load("combat-commnet-mlp")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=4".into(),
            "task.dispersion=2".into(),
            "task.vision=2".into(),
        ])
        .unwrap();
    let TaskConfig::Combat(cc) = &cfg.task else {
        unreachable!("a combat preset")
    };
    let t = Trainer::new(cfg.clone(), 1).unwrap();
    let rec = record_episodes(&t, 8, 3, 1.0, &[]);
    let mut g = Combat::new(cc.clone()).unwrap();
    let (mut steps, mut draws, mut hits) = (0, 0, 0);
    for ep in &rec.episodes {
        let first = ep.frames[0].trace.as_ref().unwrap();
        assert_eq!((first.steps, first.order.len()), (0, 0));
        for w in ep.frames.windows(2) {
            let (a, b) = (w[0].trace.as_ref().unwrap(), w[1].trace.as_ref().unwrap());
            if b.steps == a.steps {
                continue; // the game was over: the frame repeats
            }
            // From the state before, the marines' recorded actions and the step's recorded
            // order and draws, the env code gives exactly the state after, bots' moves included.
            g.restore(a).unwrap();
            let mut actions = vec![4; cc.agents];
            for ag in w[0].agents.iter().filter(|ag| ag.alive) {
                actions[ag.slot] = ag.action[0] as usize;
            }
            let d: Vec<f64> = b.draws.iter().map(|x| x.1).collect();
            g.advance_scripted(&actions, &b.order, &d).unwrap();
            assert_eq!(&g.step_trace(), b, "episode {} step {}", ep.index, a.steps);
            let mut sorted = b.order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..2 * cc.agents).collect::<Vec<_>>());
            steps += 1;
            draws += d.len();
            hits += b.hits.len();
        }
    }
    assert!(
        steps > 50 && draws > 20 && hits > 5,
        "{steps} steps, {draws} draws, {hits} hits"
    );
}

#[test]
fn bad_input_names_its_key_and_says_what_is_accepted() {
    let e = combat(&["task.agents=0"]).err().unwrap();
    assert!(e.contains("task.agents") && e.contains("1 to"), "{e}");
    let e = combat(&["task.bot_vision=8"]).err().unwrap();
    assert!(
        e.contains("task.bot_vision") && e.contains("larger than the 15x15 map"),
        "{e}"
    );
    let e = combat(&["task.size=5", "task.vision=3"]).err().unwrap();
    assert!(e.contains("task.vision") && e.contains("7x7"), "{e}");
    let e = combat(&["task.bot_target=farthest"]).err().unwrap();
    assert!(
        e.contains("task.bot_target") && e.contains("nearest_visible"),
        "{e}"
    );
}
