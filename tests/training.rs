//! Whole-system behaviour: determinism of episodes and weights, exact resume, and errors that
//! name the broken file.

use commnet::session::{Session, TrainOutcome};
use commnet::train::{ExperimentConfig, Trainer, presets};
use std::sync::atomic::{AtomicBool, Ordering};

/// A small lever experiment that trains in a fraction of a second.
fn tiny(method: &str, seed: u64) -> ExperimentConfig {
    presets::load(&format!("levers-commnet-{method}"))
        .unwrap()
        .with_overrides(&[
            "model.hidden=8".into(),
            "train.episodes_per_update=16".into(),
            "train.updates_per_epoch=3".into(),
            "train.epochs=4".into(),
            format!("seed={seed}"),
        ])
        .unwrap()
}

fn weights(t: &Trainer) -> Vec<Vec<f32>> {
    t.model
        .params
        .values()
        .iter()
        .map(|m| m.as_slice().to_vec())
        .collect()
}

#[test]
fn same_seed_and_threads_give_the_same_weights_and_episodes() {
    for method in ["reinforce", "supervised"] {
        for threads in [1, 2] {
            let mut a = Trainer::new(tiny(method, 7), threads).unwrap();
            let mut b = Trainer::new(tiny(method, 7), threads).unwrap();
            assert_eq!(weights(&a), weights(&b), "initialisation");
            for _ in 0..5 {
                let sa = a.update_once().unwrap();
                let sb = b.update_once().unwrap();
                assert_eq!(sa, sb, "{method}/{threads}: episode statistics differ");
            }
            assert_eq!(
                weights(&a),
                weights(&b),
                "{method}/{threads}: weights after 5 updates"
            );
            let mut c = Trainer::new(tiny(method, 8), threads).unwrap();
            c.update_once().unwrap();
            assert_ne!(weights(&a), weights(&c), "another seed gives another run");
        }
    }
}

#[test]
fn episodes_do_not_depend_on_the_thread_count() {
    // Episode seeds are derived from (seed, update, episode index), not from the shard, so the
    // games played and the scores are identical on 1 and 2 threads before any update.
    let a = Trainer::new(tiny("reinforce", 3), 1).unwrap();
    let b = Trainer::new(tiny("reinforce", 3), 2).unwrap();
    let (ra, rb) = (a.evaluate(40, 5, 1.0), b.evaluate(40, 5, 1.0));
    assert_eq!(ra.episodes, rb.episodes);
    assert_eq!(ra.success, rb.success);
    // Scores are summed per shard, so only their float rounding may differ.
    assert!((ra.score - rb.score).abs() < 1e-12 && (ra.paper_score - rb.paper_score).abs() < 1e-12);
    assert!((ra.reward - rb.reward).abs() < 1e-9);
}

/// Metrics lines without their timing fields.
fn metrics(run: &commnet::runs::RunDir) -> Vec<serde_json::Value> {
    run.read_metrics::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .map(|mut v| {
            for k in ["episodes_per_s", "agent_steps_per_s", "epoch_s", "wall_s"] {
                v.as_object_mut().unwrap().remove(k);
            }
            v
        })
        .collect()
}

#[test]
fn resume_continues_exactly_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let mut whole = Session::create(dir.path(), tiny("reinforce", 11), 2).unwrap();
    let never = AtomicBool::new(false);
    assert_eq!(
        whole.train(&never, |_, _| {}, |_, _, _| {}).unwrap(),
        TrainOutcome::Finished
    );

    let mut cfg = tiny("reinforce", 11);
    cfg.name = "interrupted".into();
    let mut part = Session::create(dir.path(), cfg, 2).unwrap();
    let stop = AtomicBool::new(false);
    // Stop in the middle of epoch 3: epochs 1-2 are saved, the partial epoch is discarded.
    let out = part
        .train(
            &stop,
            |_, _| {},
            |_, _, _| {
                if part_epoch_hint() {
                    stop.store(true, Ordering::SeqCst)
                }
            },
        )
        .unwrap();
    assert_eq!(out, TrainOutcome::Stopped);
    let id = part.run.id().to_string();
    let stopped_at = part.trainer.epoch;
    // The checkpoint holds the exact point reached, mid-epoch progress included.
    let (meta, _) = part.run.load_checkpoint().unwrap();
    assert_eq!(
        meta["trainer"]["update"].as_u64(),
        Some(part.trainer.update)
    );
    assert_eq!(
        meta["trainer"]["progress"]["updates"].as_u64(),
        Some(2),
        "updates 7 and 8 of epoch 3"
    );
    assert!(stopped_at < 4);
    drop(part);
    let mut resumed = Session::resume(dir.path(), &id, 2).unwrap();
    assert_eq!(resumed.trainer.epoch, stopped_at);
    assert_eq!(
        resumed.train(&never, |_, _| {}, |_, _, _| {}).unwrap(),
        TrainOutcome::Finished
    );
    assert_eq!(metrics(&resumed.run), metrics(&whole.run));
    assert_eq!(weights(&resumed.trainer), weights(&whole.trainer));
}

/// Raise the stop flag on the 8th update callback (inside epoch 3 with 3 updates per epoch).
fn part_epoch_hint() -> bool {
    use std::sync::atomic::AtomicUsize;
    static N: AtomicUsize = AtomicUsize::new(0);
    N.fetch_add(1, Ordering::SeqCst) + 1 == 8
}

#[test]
fn a_crash_between_metrics_and_checkpoint_is_replayed() {
    // Simulate the crash window: one metrics line more than the checkpoint knows.
    let dir = tempfile::tempdir().unwrap();
    let mut s = Session::create(dir.path(), tiny("supervised", 2), 1).unwrap();
    let never = AtomicBool::new(false);
    s.train(&never, |_, _| {}, |_, _, _| {}).unwrap();
    let reference = metrics(&s.run);
    // Same configuration (the lr schedule depends on train.epochs), stopped after epoch 2.
    let mut cfg = tiny("supervised", 2);
    cfg.name = "crashy".into();
    let mut c = Session::create(dir.path(), cfg, 1).unwrap();
    let stop = AtomicBool::new(false);
    let out = c
        .train(
            &stop,
            |m, _| {
                if m.epoch == 2 {
                    stop.store(true, Ordering::SeqCst)
                }
            },
            |_, _, _| {},
        )
        .unwrap();
    assert_eq!(out, TrainOutcome::Stopped);
    assert_eq!(c.trainer.epoch, 2);
    // Append a bogus "epoch 3" line as if the process died before the checkpoint.
    c.run
        .append_metric(&serde_json::json!({"epoch": 3, "bogus": true}))
        .unwrap();
    let id = c.run.id().to_string();
    drop(c);
    let mut r = Session::resume(dir.path(), &id, 1).unwrap();
    assert_eq!(
        r.run.read_metrics::<serde_json::Value>().unwrap().len(),
        2,
        "the orphan line is dropped"
    );
    r.train(&never, |_, _| {}, |_, _, _| {}).unwrap();
    assert_eq!(metrics(&r.run), reference);
}

#[test]
fn broken_files_give_errors_that_name_them_and_nothing_is_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Session::create(dir.path(), tiny("supervised", 4), 1).unwrap();
    let never = AtomicBool::new(false);
    s.train(&never, |_, _| {}, |_, _, _| {}).unwrap();
    let id = s.run.id().to_string();
    let ckpt = s.run.path().join("checkpoint.bin");
    let cfg_path = s.run.path().join("config.json");
    drop(s);
    // Truncated checkpoint.
    let bytes = std::fs::read(&ckpt).unwrap();
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).unwrap();
    let e = Session::resume(dir.path(), &id, 1)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("checkpoint.bin"), "{e}");
    assert_eq!(
        std::fs::read(&ckpt).unwrap().len(),
        bytes.len() / 2,
        "the broken file is left for the user"
    );
    std::fs::write(&ckpt, &bytes).unwrap();
    // A config from a newer format.
    let text = std::fs::read_to_string(&cfg_path).unwrap();
    std::fs::write(
        &cfg_path,
        text.replacen("\"format_version\": 1", "\"format_version\": 9", 1),
    )
    .unwrap();
    let e = Session::open(dir.path(), &id, 1).err().unwrap().to_string();
    assert!(e.contains("config.json") && e.contains("newer"), "{e}");
    // A config with an unknown key.
    std::fs::write(&cfg_path, text.replacen("\"epochs\"", "\"epochz\"", 1)).unwrap();
    let e = Session::open(dir.path(), &id, 1).err().unwrap().to_string();
    assert!(e.contains("config.json") && e.contains("epochz"), "{e}");
    // A missing run.
    let e = Session::open(dir.path(), "no-such-run", 1)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no-such-run"), "{e}");
}

#[test]
fn every_preset_builds_and_takes_a_training_step() {
    for name in presets::names() {
        let cfg = presets::load(name)
            .unwrap()
            .with_overrides(&[
                "train.episodes_per_update=4".into(),
                "train.updates_per_epoch=1".into(),
            ])
            .unwrap();
        if matches!(cfg.task, commnet::train::TaskConfig::Babi(_)) {
            // bAbI has no environment: its own trainer (`train::babi`) is tested in tests/babi.rs.
            continue;
        }
        let mut t = Trainer::new(cfg, 2).unwrap_or_else(|e| panic!("{name}: {e}"));
        let before = weights(&t);
        let s = t.update_once().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.loss.is_finite(), "{name}");
        assert_eq!(s.episodes, 4);
        assert_ne!(before, weights(&t), "{name}: the update moved the weights");
    }
}

/// Untouched recurrent slots share one column per episode (`train::rollout`): the episodes, the
/// loss and the gradient must be those of the all-slot layout, for broadcast and local
/// communication, LSTM and RNN, with and without communication.
#[test]
fn pristine_slots_sharing_a_column_change_nothing_but_the_work() {
    for preset in [
        "traffic-medium-commnet-lstm",
        "traffic-hard-commnet-rnn-local",
        "traffic-medium-independent-rnn",
    ] {
        let cfg = presets::load(preset)
            .unwrap()
            .with_overrides(&[
                "train.episodes_per_update=24".into(),
                "model.hidden=12".into(),
                "seed=5".into(),
            ])
            .unwrap();
        let mut shared = Trainer::new(cfg.clone(), 1).unwrap();
        let mut full = Trainer::new(cfg, 1).unwrap();
        full.set_share_pristine(false);
        for update in 0..2 {
            let a = shared.update_once().unwrap();
            let b = full.update_once().unwrap();
            let what = format!("{preset}, update {update}");
            assert_eq!(a.successes, b.successes, "{what}: successes");
            assert_eq!(a.reward, b.reward, "{what}: rewards");
            assert_eq!(a.agent_steps, b.agent_steps, "{what}: agent-steps");
            assert!(
                (a.loss - b.loss).abs() <= 1e-5 * b.loss.abs().max(1.0),
                "{what}: loss {} vs {}",
                a.loss,
                b.loss
            );
            assert!(
                (a.baseline_sq - b.baseline_sq).abs() <= 1e-5 * b.baseline_sq.max(1.0),
                "{what}: baseline error"
            );
            // Early in the curriculum most slots have never held a car.
            assert!(
                (a.columns as f64) < 0.75 * b.columns as f64,
                "{what}: {} columns shared against {} in full",
                a.columns,
                b.columns
            );
            for (k, (ga, gb)) in shared
                .last_gradients()
                .iter()
                .zip(full.last_gradients())
                .enumerate()
            {
                let scale = gb.as_slice().iter().fold(0f32, |m, x| m.max(x.abs()));
                let diff = ga
                    .as_slice()
                    .iter()
                    .zip(gb.as_slice())
                    .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
                assert!(
                    diff <= 1e-4 * scale + 1e-7,
                    "{what}: parameter {k} gradient differs by {diff} (scale {scale})"
                );
            }
        }
    }
}

/// The same for a recurrent traffic model, whose columns move between steps (pristine slots
/// share one): same seed and thread count, same episodes and weights.
#[test]
fn recurrent_traffic_training_is_deterministic() {
    let cfg = |seed: u64| {
        presets::load("traffic-medium-commnet-lstm")
            .unwrap()
            .with_overrides(&[
                "train.episodes_per_update=24".into(),
                "model.hidden=12".into(),
                format!("seed={seed}"),
            ])
            .unwrap()
    };
    for threads in [1, 2] {
        let mut a = Trainer::new(cfg(3), threads).unwrap();
        let mut b = Trainer::new(cfg(3), threads).unwrap();
        for _ in 0..3 {
            assert_eq!(
                a.update_once().unwrap(),
                b.update_once().unwrap(),
                "{threads} threads"
            );
        }
        assert_eq!(
            weights(&a),
            weights(&b),
            "{threads} threads: weights after 3 updates"
        );
        let mut c = Trainer::new(cfg(4), threads).unwrap();
        for _ in 0..3 {
            c.update_once().unwrap();
        }
        assert_ne!(weights(&a), weights(&c), "another seed gives another run");
    }
}

/// Shards, not threads, fix the gradient's summation order: while there are at least as many
/// shards as threads, 1, 2 and 3 threads train to the same bits, on the lever task and on a
/// recurrent traffic model; with more threads than shards, each thread gets its own shard.
#[test]
fn weights_do_not_depend_on_the_thread_count() {
    let lstm = presets::load("traffic-medium-commnet-lstm")
        .unwrap()
        .with_overrides(&[
            "train.episodes_per_update=24".into(),
            "train.shard_episodes=6".into(),
            "model.hidden=12".into(),
            "seed=5".into(),
        ])
        .unwrap();
    let levers = tiny("reinforce", 5)
        .with_overrides(&["train.shard_episodes=5".into()])
        .unwrap();
    for cfg in [lstm, levers] {
        // The first update's gradient, then the weights after three.
        let run = |threads: usize| {
            let mut t = Trainer::new(cfg.clone(), threads).unwrap();
            let mut stats = vec![t.update_once().unwrap()];
            let grad: Vec<f32> = t
                .last_gradients()
                .iter()
                .flat_map(|g| g.as_slice().to_vec())
                .collect();
            stats.extend((0..2).map(|_| t.update_once().unwrap()));
            (stats, grad, weights(&t))
        };
        let (s1, g1, w1) = run(1);
        for threads in [2, 3] {
            let (s, _, w) = run(threads);
            assert_eq!(s1, s, "{}: statistics on {threads} threads", cfg.name);
            assert_eq!(w1, w, "{}: weights on {threads} threads", cfg.name);
        }
        // 24 episodes in shards of 6 (or 16 in shards of 5): 4 shards, so 5 threads cut 5,
        // which sums in another order but is the same mean gradient (each shard scales by
        // the update's episodes, not its own): other bits, the same gradient up to rounding.
        let (_, g5, w5) = run(5);
        assert_ne!(w1, w5, "{}: 5 threads sum 5 shards", cfg.name);
        let scale = g1.iter().fold(0f32, |m, g| m.max(g.abs()));
        let diff = g1
            .iter()
            .zip(&g5)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            scale > 0.0 && diff <= 1e-5 * scale,
            "{}: 5 shards' gradient differs by {diff} (scale {scale})",
            cfg.name
        );
    }
}
