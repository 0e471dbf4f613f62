//! The communication modules beyond the paper learn through the same trainer: a short run of
//! targeted attention on the busy easy junction beats its untrained policy, and the IC3Net gate
//! is drawn by every alive agent, logged as an open rate, and moved by training.

use commnet::train::{ExperimentConfig, Trainer, presets};
use std::sync::atomic::AtomicBool;

/// The easy junction at a fixed, busy arrival rate (p_arrive = 0.3, no curriculum), so the
/// untrained policy collides often and learning to brake pays at once.
fn busy_junction(model: &[&str], seed: u64) -> ExperimentConfig {
    let mut sets: Vec<String> = vec![
        "train.episodes_per_update=64".into(),
        r#"task.p_arrive={"start":0.3,"min":0.3,"max":0.3,"increment":0.01}"#.into(),
        format!("seed={seed}"),
    ];
    sets.extend(model.iter().map(|s| s.to_string()));
    presets::load("traffic-easy-commnet-mlp")
        .unwrap()
        .with_overrides(&sets)
        .unwrap()
}

#[test]
fn targeted_attention_learns_the_busy_junction() {
    let cfg = busy_junction(&[r#"model.comm={"type":"tarmac","key":16,"value":32}"#], 31);
    let mut trainer = Trainer::new(cfg, 2).unwrap();
    assert!(trainer.model.params.find("att_q0").is_some());
    let before = trainer.evaluate(400, 99, 1.0);
    for _ in 0..40 {
        trainer.update_once().unwrap();
    }
    let after = trainer.evaluate(400, 99, 1.0);
    eprintln!(
        "tarmac: failure {:.3} -> {:.3}, reward {:.2} -> {:.2}",
        before.failure, after.failure, before.reward, after.reward
    );
    assert!(
        after.reward > before.reward + 2.0,
        "mean episode reward {:.2} -> {:.2} after 40 updates",
        before.reward,
        after.reward
    );
    assert!(
        after.failure < before.failure - 0.05,
        "failure rate {:.3} -> {:.3} after 40 updates",
        before.failure,
        after.failure
    );
}

#[test]
fn the_gate_is_drawn_by_every_alive_agent_logged_and_moved_by_training() {
    let cfg = busy_junction(&["model.gate=speak", "train.updates_per_epoch=10"], 32);
    let mut trainer = Trainer::new(cfg.clone(), 2).unwrap();
    // Every alive agent-step draws a gate; the same seed draws the same gates.
    let s1 = trainer.update_once().unwrap();
    assert_eq!(s1.gate_steps, s1.agent_steps);
    assert!(s1.gate_open > 0 && s1.gate_open < s1.gate_steps, "{s1:?}");
    let mut again = Trainer::new(cfg, 2).unwrap();
    assert_eq!(again.update_once().unwrap(), s1);
    let stop = AtomicBool::new(false);
    // The untrained policy's open rate, then each epoch's.
    let mut rates = vec![s1.gate_open as f64 / s1.gate_steps as f64];
    for _ in 0..4 {
        let m = trainer.run_epoch(&stop, |_, _, _| {}).unwrap().unwrap();
        let rate = m.gate_open.expect("a gated model logs its open rate");
        assert!((0.0..=1.0).contains(&rate));
        // The open rate is what the metrics line carries.
        let line = serde_json::to_string(&m).unwrap();
        assert!(line.contains("\"gate_open\""), "{line}");
        rates.push(rate);
    }
    eprintln!("gate open rate, untrained then per epoch: {rates:?}");
    // Forty updates move the open rate well away from the untrained one (on this seed it
    // rises from about 0.63 to 0.97).
    assert!(
        (rates[4] - rates[0]).abs() > 0.1,
        "training moves the gate: open rates {rates:?}"
    );
    // A model without a gate logs none.
    let mut plain = Trainer::new(busy_junction(&["train.updates_per_epoch=1"], 32), 2).unwrap();
    let m = plain.run_epoch(&stop, |_, _, _| {}).unwrap().unwrap();
    assert_eq!(m.gate_open, None);
    assert!(!serde_json::to_string(&m).unwrap().contains("gate_open"));
}
