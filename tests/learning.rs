//! Training must learn, not only run the same way twice: a short run of a small task clearly
//! improves on the untrained policy, measured on fresh evaluation episodes that training never
//! plays. A sign error in the REINFORCE advantage, the baseline, the supervised loss or the
//! optimiser step turns these improvements into regressions, so these tests fail on it.

use commnet::train::{ExperimentConfig, Trainer, presets};

fn config(preset: &str, overrides: &[&str], seed: u64) -> ExperimentConfig {
    let mut all: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    all.push(format!("seed={seed}"));
    presets::load(preset).unwrap().with_overrides(&all).unwrap()
}

/// The easy junction at a fixed, busy arrival rate (p_arrive = 0.3, no curriculum), so the
/// untrained policy collides often and learning to brake pays at once.
fn busy_junction(seed: u64) -> ExperimentConfig {
    config(
        "traffic-easy-commnet-mlp",
        &[
            "train.episodes_per_update=64",
            r#"task.p_arrive={"start":0.3,"min":0.3,"max":0.3,"increment":0.01}"#,
        ],
        seed,
    )
}

#[test]
fn reinforce_lowers_the_junction_failure_rate_and_raises_its_reward() {
    // Two training seeds, neither chosen for the margin: each must improve on its own.
    for seed in [11, 12] {
        let mut trainer = Trainer::new(busy_junction(seed), 2).unwrap();
        let before = trainer.evaluate(400, 99, 1.0);
        // The learned baseline's loss: the mean (R - b)^2 over alive agent-steps of an update.
        let baseline_loss =
            |s: &commnet::train::rollout::ShardStats| s.baseline_sq / s.agent_steps as f64;
        let mut first = Vec::new();
        let mut last = 0.0;
        for u in 0..60 {
            let stats = trainer.update_once().unwrap();
            if u < 5 {
                first.push(baseline_loss(&stats));
            }
            last = baseline_loss(&stats);
        }
        eprintln!("seed {seed}: baseline loss {first:?} -> {last}");
        // The baseline regresses the returns it is trained on: its loss must fall well below the
        // first update's, although the returns themselves move as the policy learns.
        assert!(
            last < 0.4 * first[0],
            "seed {seed}: baseline loss {:.2} -> {last:.2}",
            first[0]
        );
        let after = trainer.evaluate(400, 99, 1.0);
        eprintln!(
            "seed {seed}: failure {:.3} -> {:.3}, reward {:.2} -> {:.2}",
            before.failure, after.failure, before.reward, after.reward
        );
        assert!(
            after.reward > before.reward + 2.0,
            "seed {seed}: mean episode reward {:.2} -> {:.2} after 60 updates",
            before.reward,
            after.reward
        );
        assert!(
            after.failure < before.failure - 0.05,
            "seed {seed}: failure rate {:.3} -> {:.3} after 60 updates",
            before.failure,
            after.failure
        );
    }
}

#[test]
fn supervised_lever_training_beats_chance() {
    // Five agents from a pool of 500 choosing among five levers: a uniform policy scores
    // (E[distinct] - 1) / 4 = 0.59 on the code's score; the supervised targets (ID ranks) give 1.
    for seed in [21, 22] {
        let cfg = config(
            "levers-commnet-supervised",
            &[
                "model.hidden=16",
                "train.episodes_per_update=64",
                "train.optimizer.lr=0.01",
                "train.lr_final=0.01",
            ],
            seed,
        );
        let mut trainer = Trainer::new(cfg, 2).unwrap();
        let before = trainer.evaluate(400, 99, 1.0);
        for _ in 0..300 {
            trainer.update_once().unwrap();
        }
        let after = trainer.evaluate(400, 99, 1.0);
        eprintln!(
            "seed {seed}: score {:.3} -> {:.3}",
            before.score, after.score
        );
        assert!(
            before.score < 0.7,
            "seed {seed}: untrained score {:.3}",
            before.score
        );
        assert!(
            after.score > before.score + 0.1,
            "seed {seed}: score {:.3} -> {:.3} after 300 updates",
            before.score,
            after.score
        );
    }
}
