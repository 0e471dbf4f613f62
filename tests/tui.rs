//! The workbench's screens, rendered into ratatui's TestBackend, and the App driven by keys.

mod common;
use commnet::session::Session;
use commnet::train::presets;
use commnet::tui::app::{App, Tab};
use common::*;
use ratatui::crossterm::event::KeyCode;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

#[test]
fn train_view_ready_screen() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let s = screen(&app, 120, 36);
    insta::assert_snapshot!("train_view_ready", s);
    assert!(s.contains("READY: press t to start training"));
    assert!(s.contains("Table 2 (left), CommNet, MLP"));
    assert!(
        std::fs::read_dir(dir.path()).is_err()
            || std::fs::read_dir(dir.path()).unwrap().next().is_none(),
        "no run folder before training starts"
    );
    app.quit();
}

#[test]
fn training_from_the_app_advances_and_quitting_saves_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "ready", |a| a.snapshot.is_some());
    key(&mut app, KeyCode::Char('t'));
    wait_for(&mut app, "two epochs", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.epoch >= 2)
    });
    let s = screen(&app, 120, 36);
    assert!(s.contains("TRAINING"), "{s}");
    assert!(
        s.contains("score "),
        "the curves have a title with the last score"
    );
    // Pause, then quit: the checkpoint holds the exact update reached.
    key(&mut app, KeyCode::Char('p'));
    wait_for(&mut app, "paused", |a| {
        matches!(
            a.worker_state(),
            Some(commnet::tui::worker::WorkerState::Paused)
        )
    });
    let updates = app.snapshot.as_ref().unwrap().updates;
    key(&mut app, KeyCode::Char('q'));
    assert!(!app.running);
    let run = commnet::runs::list_runs(dir.path()).remove(0);
    let rd = commnet::runs::RunDir::open(&run.path).unwrap();
    let (meta, _) = rd.load_checkpoint().unwrap();
    assert_eq!(meta["trainer"]["update"].as_u64(), Some(updates));
    assert!(rd.read_metrics::<serde_json::Value>().unwrap().len() >= 2);
}

#[test]
fn episode_view_steps_and_take_the_wheel_resimulates_from_there() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    assert_eq!(app.tab, Tab::Episode);
    // Find a step where some agent is alive.
    let p = app.player.as_ref().unwrap();
    let (t, sel) = p
        .record
        .frames
        .iter()
        .enumerate()
        .find_map(|(t, f)| {
            f.agents
                .iter()
                .position(|a| a.alive && a.action[0] == 0)
                .map(|i| (t, i))
        })
        .expect("an alive agent pressing gas");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    for _ in 0..sel {
        key(&mut app, KeyCode::Down);
    }
    let before = app.player.as_ref().unwrap().record.clone();
    let s = screen(&app, 120, 36);
    assert!(s.contains(&format!("step {t}/")), "{s}");
    assert!(s.contains("agents at step"));
    key(&mut app, KeyCode::Char('b'));
    let p = app.player.as_ref().unwrap();
    assert_eq!(p.overrides.len(), 1);
    let after = &p.record;
    for k in 0..=t {
        assert_eq!(
            before.frames[k].grid, after.frames[k].grid,
            "steps up to the forced one are unchanged"
        );
    }
    assert_ne!(
        before.frames[t + 1].grid,
        after.frames[t + 1].grid,
        "the braking car stays put"
    );
    assert_eq!(after.frames[t].agents[sel].action[0], 1);
    assert!(screen(&app, 120, 36).contains("forced: t"));
    app.quit();
}

#[test]
fn runs_view_lists_broken_runs_and_deletes_after_confirmation() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = traffic_cfg();
    cfg.train.epochs = 1;
    let mut s = Session::create(dir.path(), cfg, 1).unwrap();
    s.train(&AtomicBool::new(false), |_, _| {}, |_, _, _| {})
        .unwrap();
    let broken = dir.path().join("broken-run");
    std::fs::create_dir(&broken).unwrap();
    std::fs::write(broken.join("config.json"), "{ not json").unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('3'));
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("traffic-medium-commnet-mlp-s1"), "{sc}");
    assert!(sc.contains("BROKEN"), "{sc}");
    // broken-run sorts first.
    assert_eq!(app.runs[app.run_sel].listing.id, "broken-run");
    key(&mut app, KeyCode::Enter);
    assert!(
        app.message.as_deref().unwrap_or("").contains("broken"),
        "opening a broken run explains itself"
    );
    key(&mut app, KeyCode::Char('d'));
    assert!(screen(&app, 120, 36).contains("delete broken-run? y / n"));
    key(&mut app, KeyCode::Char('n'));
    assert!(broken.exists());
    key(&mut app, KeyCode::Char('d'));
    key(&mut app, KeyCode::Char('y'));
    assert!(!broken.exists());
    assert_eq!(app.runs.len(), 1);
    // Open the good run in the episode view.
    key(&mut app, KeyCode::Enter);
    assert_eq!(app.tab, Tab::Episode);
    assert!(screen(&app, 120, 36).contains("@ epoch 1"));
    // Compare overlay.
    key(&mut app, KeyCode::Char('3'));
    key(&mut app, KeyCode::Char(' '));
    key(&mut app, KeyCode::Char('c'));
    assert!(screen(&app, 120, 36).contains("score per epoch (marked runs"));
    app.quit();
}

#[test]
fn small_terminal_and_help_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    let s = screen(&app, 60, 20);
    assert!(s.contains("needs at least 80x24"), "{s}");
    key(&mut app, KeyCode::Char('?'));
    let s = screen(&app, 120, 36);
    assert!(s.contains("take the wheel"), "{s}");
    key(&mut app, KeyCode::Char('x'));
    assert!(!app.help, "any key closes the help");
    app.quit();
}

/// A hand-made traffic analysis: three cars parked at fixed cells on a 6x6 cross, each always
/// sending its own message (one loud, two near-silent), so the clusters, their cells and the
/// maps are known.
fn synthetic_analysis() -> commnet::analysis::AnalysisFile {
    use commnet::analysis::cluster::ClusterChoice;
    use commnet::analysis::file::{AnalysisSettings, TrafficAnalysis};
    use commnet::analysis::record::{AgentFrame, EpisodeRecord, Frame};
    use commnet::analysis::study::{Fit, build_study};
    let cells = [(2, 3), (3, 5), (5, 4)];
    let msgs = [[6.0f32, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.2]];
    let mut recs = Vec::new();
    for e in 0..3 {
        let mut frames = Vec::new();
        for t in 0..8usize {
            let agents = (0..3)
                .map(|s| {
                    let wobble = 0.01 * ((e * 8 + t + s) % 5) as f32;
                    let m: Vec<f32> = msgs[s].iter().map(|x| x + wobble).collect();
                    AgentFrame {
                        slot: s,
                        alive: true,
                        pos: Some(cells[s]),
                        label: String::new(),
                        probs: vec![vec![0.5, 0.5]],
                        action: vec![(s == 2 && t % 2 == 0) as u32],
                        baseline: 0.0,
                        hidden: vec![s as f32 + wobble, t as f32 * 0.1, 1.0 - wobble],
                        messages: vec![m],
                        comm_norm: 0.0,
                        hears: (0..3).filter(|&o| o != s).collect(),
                        columns: Vec::new(),
                        attention: Vec::new(),
                        gate: None,
                    }
                })
                .collect();
            frames.push(Frame {
                t,
                grid: vec![],
                styles: vec![],
                colors: vec![],
                rewards: vec![],
                agents,
                trace: None,
            });
        }
        recs.push(EpisodeRecord {
            eval_seed: 0,
            index: e,
            success: true,
            total_reward: 0.0,
            frames,
        });
    }
    let id = |_: usize, m: &[f32]| Some(m.to_vec());
    let main = build_study(
        "main (N_max 3)",
        3,
        &recs,
        (6, 6),
        0,
        &id,
        Fit::New {
            clusters: ClusterChoice::Fixed { k: 3 },
            seed: 0,
        },
    )
    .unwrap();
    commnet::analysis::AnalysisFile {
        format_version: commnet::analysis::file::ANALYSIS_FORMAT_VERSION,
        run: "synthetic".into(),
        task: "traffic".into(),
        model: "hand-made".into(),
        created_unix: 0,
        settings: AnalysisSettings {
            episodes: 3,
            eval_seed: 0,
            hardness: 1.0,
            hop: 0,
            clusters: ClusterChoice::Fixed { k: 3 },
            probe_episodes: 0,
            seed: 0,
        },
        traffic: Some(TrafficAnalysis {
            layout: ["..##..", "..##..", "######", "######", "..##..", "..##.."]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            main,
            probe: None,
            probe_note: Some("skipped".into()),
        }),
        levers: None,
        combat: None,
        listening: None,
    }
}

#[test]
fn analysis_view_links_clusters_across_panels() {
    use commnet::tui::analysis_view::AnalysisView;
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    let file = synthetic_analysis();
    let loud = file.traffic.as_ref().unwrap().main.samples[0].cluster as usize;
    app.analysis = Some(AnalysisView::from_file("synthetic", Ok(file)));
    app.tab = Tab::Analysis;
    insta::assert_snapshot!("analysis_view_all", screen(&app, 120, 36));
    // Select the loud car's cluster: its row is highlighted and the map shows its one cell.
    for _ in 0..=loud {
        key(&mut app, KeyCode::Down);
    }
    assert_eq!(app.analysis.as_ref().unwrap().cluster, Some(loud));
    let s = screen(&app, 120, 36);
    insta::assert_snapshot!("analysis_view_loud_cluster", s);
    let letter = (b'A' + loud as u8) as char;
    assert!(s.contains(&format!(" {letter} emitted at ")), "{s}");
    key(&mut app, KeyCode::Char('p'));
    assert!(
        app.message
            .as_deref()
            .unwrap_or("")
            .contains("no two-car probe")
    );
    app.quit();
}

fn running(app: &App) -> commnet::tui::worker::Snapshot {
    let mut s = app.snapshot.clone().expect("a snapshot");
    s.state = commnet::tui::worker::WorkerState::Running;
    s.message = None;
    s
}

#[test]
fn the_live_episode_plays_to_its_end_before_the_newest_replaces_it() {
    use std::sync::Arc;
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let first = app.live.clone().expect("a live episode");
    let n = first.episodes[0].frames.len();
    assert!(n > 10, "a traffic episode has many steps");
    // At x1 a frame lasts 4 ticks.
    for _ in 0..5 * 4 {
        app.on_tick();
    }
    assert_eq!(app.anim_frame, 5);
    // A snapshot with a newer episode arrives mid-way: the one on screen keeps playing.
    let tr = commnet::train::Trainer::new(traffic_cfg(), 1).unwrap();
    let newer = Arc::new(commnet::analysis::record::record_episodes(
        &tr,
        1,
        777,
        1.0,
        &[],
    ));
    let mut s = running(&app);
    s.episode = Some(newer.clone());
    app.accept(s);
    assert_eq!(app.anim_frame, 5, "a snapshot does not restart the episode");
    assert!(Arc::ptr_eq(app.live.as_ref().unwrap(), &first));
    assert!(screen(&app, 120, 36).contains(&format!("step 5/{}", n - 1)));
    // It plays to its last step, holds it, then the newest episode starts.
    let mut seen_last = false;
    for _ in 0..(n + commnet::tui::app::END_HOLD as usize + 2) * 4 {
        app.on_tick();
        if Arc::ptr_eq(app.live.as_ref().unwrap(), &first) && app.anim_frame == n - 1 {
            seen_last = true;
        }
        if Arc::ptr_eq(app.live.as_ref().unwrap(), &newer) {
            break;
        }
    }
    assert!(seen_last, "the first episode reached its last step");
    assert!(Arc::ptr_eq(app.live.as_ref().unwrap(), &newer));
    assert_eq!(
        app.anim_frame, 0,
        "the next episode starts from its first step"
    );
    app.quit();
}

#[test]
fn the_clock_ticks_between_snapshots_and_the_eta_is_smoothed() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let mut s = running(&app);
    s.epochs = 50;
    s.updates_per_epoch = 2;
    s.elapsed_s = 0.0;
    app.accept(s.clone());
    app.now = app.snapshot_at + Duration::from_secs(7);
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("elapsed 0:00:07"), "{sc}");
    assert!(sc.contains("remaining estimating"), "{sc}");
    // One update (1 % of the run) every 2 s, arriving with a +-0.5 s jitter.
    for i in 1..=40usize {
        s.epoch = i / 2;
        s.update_in_epoch = i % 2;
        s.elapsed_s = 2.0 * i as f64 + if i % 2 == 1 { 0.5 } else { -0.5 };
        app.accept(s.clone());
        let (rem, guess) = app
            .remaining_s()
            .expect("an estimate from the first update");
        let truth = (100 - i) as f64 * 2.0;
        assert!(
            i < 8 || (rem - truth).abs() < 0.12 * truth,
            "update {i}: remaining {rem:.0} s, expected about {truth:.0} s"
        );
        assert_eq!(guess, s.elapsed_s < 20.0, "update {i}");
        let sc = screen(&app, 120, 36);
        assert_eq!(sc.contains("(estimating)"), guess, "{sc}");
    }
    app.quit();
}

#[test]
fn the_episode_view_follows_the_run_being_trained() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    assert!(screen_of_tab(&mut app, '2').contains("(untrained)"));
    key(&mut app, KeyCode::Char('1'));
    wait_for(&mut app, "ready", |a| a.snapshot.is_some());
    key(&mut app, KeyCode::Char('t'));
    wait_for(&mut app, "two epochs", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.epoch >= 2)
    });
    let sc = screen_of_tab(&mut app, '2');
    assert!(!sc.contains("(untrained)"), "{sc}");
    let epoch = app.player_epoch;
    assert!(epoch >= 2);
    assert!(sc.contains(&format!("@ epoch {epoch}")), "{sc}");
    app.quit();
}

fn screen_of_tab(app: &mut App, tab: char) -> String {
    key(app, KeyCode::Char(tab));
    screen(app, 120, 36)
}

#[test]
fn agents_are_numbered_as_the_grid_draws_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('2'));
    let p = app.player.as_ref().unwrap();
    let (t, i) = p
        .record
        .frames
        .iter()
        .enumerate()
        .find_map(|(t, f)| {
            f.agents
                .iter()
                .position(|a| a.alive && a.slot >= 2)
                .map(|i| (t, i))
        })
        .expect("an alive car in slot 2 or above");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    let p = app.player.as_mut().unwrap();
    p.selected = i;
    let slot = p.record.frames[t].agents[i].slot;
    let sc = screen(&app, 120, 36);
    let row = format!("│{:<5}", slot + 1);
    assert!(
        sc.contains(&row),
        "the agent table numbers it {}: {sc}",
        slot + 1
    );
    insta::assert_snapshot!("episode_view_numbering", sc);
    let n = slot + 1;
    assert!(
        sc.contains(&format!("@{n}")) || sc.contains(&format!("={n}")),
        "the grid draws car {n}: {sc}"
    );
    assert!(sc.contains(&format!("for agent {n} here")), "{sc}");
    app.quit();
}

#[test]
fn any_action_can_be_forced_with_the_picker() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = presets::load("levers-commnet-reinforce").unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    key(&mut app, KeyCode::Char('2'));
    assert_eq!(app.tab, Tab::Episode);
    let n = app.player.as_ref().unwrap().n_actions();
    assert!(n > 3, "levers has more than three levers");
    for _ in 0..3 {
        key(&mut app, KeyCode::Char(']'));
    }
    assert!(screen(&app, 120, 36).contains(" L3 "));
    key(&mut app, KeyCode::Enter);
    let p = app.player.as_ref().unwrap();
    let slot = p.record.frames[0].agents[p.selected].slot;
    assert_eq!(p.overrides, vec![(0, 0, slot, 3)]);
    assert_eq!(p.record.frames[0].agents[p.selected].action[0], 3);
    assert!(app.message.as_deref().unwrap().contains("L3 forced"));
    // Wrapping backwards from the first action reaches the last one.
    for _ in 0..4 {
        key(&mut app, KeyCode::Char('['));
    }
    assert_eq!(app.player.as_ref().unwrap().pick, n - 1);
    // Number keys still switch views.
    key(&mut app, KeyCode::Char('1'));
    assert_eq!(app.tab, Tab::Train);
    key(&mut app, KeyCode::Char('?'));
    assert!(screen(&app, 120, 36).contains("[ / ], Enter"));
    app.quit();
}

#[test]
fn the_runs_list_scrolls_with_the_selection() {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..40 {
        let d = dir.path().join(format!("run-{i:02}"));
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("config.json"), "{ not json").unwrap();
    }
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    key(&mut app, KeyCode::Char('3'));
    assert_eq!(app.runs.len(), 40);
    assert!(!screen(&app, 120, 36).contains("run-39"));
    key(&mut app, KeyCode::Up);
    assert_eq!(app.runs[app.run_sel].listing.id, "run-39");
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("run-39"), "the selected run is on screen: {sc}");
    for _ in 0..20 {
        key(&mut app, KeyCode::Down);
    }
    assert_eq!(app.runs[app.run_sel].listing.id, "run-19");
    let sc = screen(&app, 80, 24);
    assert!(sc.contains("run-19"), "{sc}");
    app.quit();
}

#[test]
fn a_finished_run_opens_as_finished_and_explains_a_missing_analysis() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = traffic_cfg();
    cfg.train.epochs = 1;
    let mut s = Session::create(dir.path(), cfg, 1).unwrap();
    s.train(&AtomicBool::new(false), |_, _| {}, |_, _, _| {})
        .unwrap();
    let id = s.run.id().to_string();
    drop(s);
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), Some(id.clone()));
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    key(&mut app, KeyCode::Char('1'));
    let sc = screen(&app, 120, 36);
    assert!(sc.contains("FINISHED"), "{sc}");
    assert!(!sc.contains("PAUSED"), "{sc}");
    // No analysis saved: a short line saying how to make one, not a path error.
    key(&mut app, KeyCode::Char('3'));
    key(&mut app, KeyCode::Char('a'));
    assert_eq!(
        app.message.as_deref(),
        Some(format!("no analysis yet: run `commnet analyze {id}`").as_str())
    );
    let sc = screen(&app, 80, 24);
    assert!(sc.contains(&format!("commnet analyze {id}")), "{sc}");
    assert!(!sc.contains("analysis.json"), "{sc}");
    app.quit();
}

fn metric(
    epoch: usize,
    failure: f64,
    curriculum: f64,
    baseline_loss: f64,
) -> commnet::train::EpochMetrics {
    serde_json::from_value(serde_json::json!({
        "epoch": epoch, "updates": epoch as u64 * 2, "success": 1.0 - failure, "failure": failure,
        "reward": -1.0 - failure, "baseline_loss": baseline_loss, "alive": 3.0,
        "score": 1.0 - failure, "paper_score": 1.0 - failure, "xent": 0.0, "hardness": 1.0,
        "curriculum_value": curriculum, "episodes_per_s": 10.0, "agent_steps_per_s": 100.0,
        "epoch_s": 1.0, "wall_s": epoch as f64
    }))
    .unwrap()
}

#[test]
fn charts_keep_their_legend_and_a_loss_axis_never_goes_below_zero() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let mut s = running(&app);
    s.metrics = (1..=6)
        .map(|e| metric(e, 0.1 - 0.01 * e as f64, 0.05 * e as f64, 0.001 / e as f64))
        .collect();
    app.accept(s);
    let sc = screen(&app, 120, 36);
    assert!(
        sc.matches("curriculum").count() >= 2,
        "the title and the legend name the curriculum line: {sc}"
    );
    assert!(sc.contains("failure"), "{sc}");
    assert!(!sc.contains("-0.0"), "no negative loss on the axis: {sc}");
    app.quit();
}

#[test]
fn at_80x24_the_clock_fits_and_the_help_scrolls_to_its_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    app.accept(running(&app));
    let sc = screen(&app, 80, 24);
    assert!(sc.contains("elapsed 0:00:00  remaining estimating"), "{sc}");
    app.term_height = 24;
    key(&mut app, KeyCode::Char('?'));
    let last = "two-car probe";
    assert!(!screen(&app, 80, 24).contains(last));
    for _ in 0..60 {
        key(&mut app, KeyCode::Char('j'));
    }
    assert!(app.help, "scrolling keeps the help open");
    let sc = screen(&app, 80, 24);
    assert!(sc.contains(last), "{sc}");
    key(&mut app, KeyCode::Up);
    assert!(
        !screen(&app, 80, 24).contains(last),
        "one line up hides it again"
    );
    key(&mut app, KeyCode::Esc);
    assert!(!app.help);
    app.quit();
}

#[test]
fn the_agent_table_scrolls_with_the_selection() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = presets::load("traffic-hard-commnet-rnn").unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, cfg, None);
    key(&mut app, KeyCode::Char('2'));
    let p = app.player.as_ref().unwrap();
    let (t, n) = p
        .record
        .frames
        .iter()
        .map(|f| f.agents.len())
        .enumerate()
        .max_by_key(|&(_, n)| n)
        .unwrap();
    assert!(n > 14, "more agents than rows at 80x24 ({n})");
    for _ in 0..t {
        key(&mut app, KeyCode::Right);
    }
    key(&mut app, KeyCode::Up);
    let p = app.player.as_ref().unwrap();
    assert_eq!(p.selected, n - 1);
    let slot = p.record.frames[t].agents[n - 1].slot;
    let sc = screen(&app, 80, 24);
    assert!(sc.contains(&format!("│{:<5}", slot + 1)), "{sc}");
    app.quit();
}

#[test]
fn charts_draw_each_update_of_the_first_epoch_before_it_ends() {
    use commnet::tui::worker::UpdatePoint;
    let dir = tempfile::tempdir().unwrap();
    let mut app = App::new(dir.path().to_path_buf(), 1, traffic_cfg(), None);
    wait_for(&mut app, "the first snapshot", |a| a.snapshot.is_some());
    let braille = |sc: &str| {
        sc.chars()
            .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
            .count()
    };
    let mut s = running(&app);
    s.metrics.clear();
    s.partial.clear();
    app.accept(s.clone());
    let empty = screen(&app, 120, 36);
    assert_eq!(braille(&empty), 0, "nothing to draw yet: {empty}");
    let upe = s.updates_per_epoch.max(1) as f64;
    s.partial = (1..=30)
        .map(|u| UpdatePoint {
            x: u as f64 / upe,
            score: 0.1 + 0.01 * u as f64,
            failure: 0.9 - 0.01 * u as f64,
            reward: -5.0 + 0.1 * u as f64,
            baseline_loss: 1.0 / u as f64,
            xent: 0.0,
            ..Default::default()
        })
        .collect();
    app.accept(s);
    let sc = screen(&app, 120, 36);
    assert!(
        braille(&sc) > 30,
        "score, failure, reward and baseline curves are drawn from the updates: {sc}"
    );
    app.quit();
}
