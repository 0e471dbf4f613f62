//! IC3Net's junction through the trainer: its arrival probability per epoch is the one IC3Net's
//! code reaches, its presets load, and a short run on it learns (docs/ic3net-junction.md).

use commnet::envs::Env;
use commnet::envs::traffic::{TrafficConfig, TrafficJunction, TrafficVariant, TrafficVersion};
use commnet::train::config::Curriculum;
use commnet::train::{ExperimentConfig, TaskConfig, Trainer, presets};

/// The arrival probability per 1-based epoch under IC3Net's README schedule
/// (`--curr_start 250 --curr_end 1250`), as its code's `reset(epoch)` sets it: each entry is
/// the first epoch of a new rate.
const HARD: &[(usize, f64)] = &[(1, 0.02), (584, 0.03), (917, 0.04), (1250, 0.05)];
const EASY: &[(usize, f64)] = &[
    (1, 0.10),
    (300, 0.11),
    (350, 0.12),
    (400, 0.13),
    (450, 0.14),
    (500, 0.15),
    (550, 0.16),
    (600, 0.17),
    (650, 0.18),
    (700, 0.19),
    (750, 0.20),
    (800, 0.21),
    (850, 0.22),
    (900, 0.23),
    (950, 0.24),
    (1000, 0.25),
    (1050, 0.26),
    (1100, 0.27),
    (1150, 0.28),
    (1201, 0.29),
];

fn rate_at(table: &[(usize, f64)], epoch: usize) -> f64 {
    table.iter().rev().find(|(e, _)| *e <= epoch).unwrap().1
}

#[test]
fn the_arrival_probability_per_epoch_is_ic3nets() {
    let schedule = Curriculum {
        start_epoch: 250,
        end_epoch: 1250,
    };
    for (version, table) in [
        (TrafficVersion::Hard, HARD),
        (TrafficVersion::Easy, EASY),
        (TrafficVersion::Medium, &[(1, 0.05)][..]),
    ] {
        let mut env = TrafficJunction::new(TrafficConfig::ic3net(version)).unwrap();
        for epoch in 1..=2000 {
            env.set_curriculum(schedule.hardness(epoch));
            let want = rate_at(table, epoch);
            assert!(
                (env.p_arrive() - want).abs() < 1e-9,
                "{version:?} epoch {epoch}: p_arrive {} instead of IC3Net's {want}",
                env.p_arrive()
            );
        }
    }
}

#[test]
fn the_variant_presets_run_ic3nets_hard_junction_on_the_same_trainer() {
    let base = presets::load("traffic-hard-commnet-rnn").unwrap();
    for k in ["commnet", "ic3net", "tarmac", "tarmac2"] {
        let name = format!("beyond-traffic-hard-ic3net-variant-{k}-rnn");
        let cfg = presets::load(&name).unwrap();
        let TaskConfig::Traffic(t) = &cfg.task else {
            panic!("{name} is a traffic preset");
        };
        assert_eq!(*t, TrafficConfig::ic3net(TrafficVersion::Hard), "{name}");
        assert_eq!(
            cfg.train, base.train,
            "{name} trains as the paper's hard junction"
        );
        assert_eq!(cfg.seed, base.seed);
        let trainer = Trainer::new(cfg, 1).unwrap();
        // The curriculum of the presets (epochs 100 -> 200) walks IC3Net's 0.02 -> 0.05.
        let p = |epoch| {
            trainer
                .evaluate(1, 7, trainer.hardness(epoch))
                .curriculum_value
        };
        assert_eq!(p(1), Some(0.02));
        assert!((p(200).unwrap() - 0.05).abs() < 1e-9);
    }
    // Configurations saved before the variant existed read as the paper's junction.
    let old: TrafficConfig = serde_json::from_str(r#"{"version": "hard", "n_max": 20}"#).unwrap();
    assert_eq!(old.variant, TrafficVariant::CommNet);
}

/// IC3Net's easy junction at a fixed busy rate (0.3, no curriculum), CommNet-MLP.
fn busy_ic3net_easy(seed: u64) -> ExperimentConfig {
    let sets = [
        "train.episodes_per_update=64".to_string(),
        r#"task={"name":"traffic","version":"easy","variant":"ic3net","p_arrive":{"start":0.3,"min":0.3,"max":0.3,"increment":0.01}}"#.to_string(),
        format!("seed={seed}"),
    ];
    presets::load("traffic-easy-commnet-mlp")
        .unwrap()
        .with_overrides(&sets)
        .unwrap()
}

#[test]
fn a_short_run_on_the_variant_learns() {
    for seed in [41, 7] {
        learns_in_forty_updates(seed);
    }
}

fn learns_in_forty_updates(seed: u64) {
    let mut trainer = Trainer::new(busy_ic3net_easy(seed), 2).unwrap();
    let before = trainer.evaluate(400, 99, 1.0);
    for _ in 0..40 {
        trainer.update_once().unwrap();
    }
    let after = trainer.evaluate(400, 99, 1.0);
    // Seed 41: success 0.007 -> 0.285, mean episode reward -228.7 -> -23.8.
    eprintln!(
        "IC3Net easy junction, seed {seed}: success {:.3} -> {:.3}, reward {:.2} -> {:.2}",
        before.success, after.success, before.reward, after.reward
    );
    assert!(
        after.reward > before.reward + 5.0,
        "mean episode reward {:.2} -> {:.2} after 40 updates",
        before.reward,
        after.reward
    );
    assert!(
        after.success > before.success + 0.1,
        "success {:.3} -> {:.3} after 40 updates",
        before.success,
        after.success
    );
}

/// A recording of the variant has the paper junction's shape (the same 18 x 18 map of 3
/// characters per cell), IC3Net's vision, one frame per step plus the start, and reads back.
#[test]
fn recorded_episodes_of_the_variant_have_the_junctions_shape() {
    use commnet::analysis::record::{EpisodeFile, FORMAT_VERSION, record_episodes};
    use commnet::envs::MapGeometry;
    let cfg = presets::load("beyond-traffic-hard-ic3net-variant-commnet-rnn")
        .unwrap()
        .with_overrides(&["model.hidden=8".into()])
        .unwrap();
    let tr = Trainer::new(cfg, 1).unwrap();
    let rec = record_episodes(&tr, 2, 5, 1.0, &[]);
    let map = MapGeometry {
        height: 18,
        width: 18,
        cell_chars: 3,
        vision: 0,
    };
    assert_eq!(rec.scene.map, Some(map));
    assert_eq!(rec.scene.action_names, ["gas", "brake"]);
    let ep = &rec.episodes[0];
    let last = ep.frames.last().unwrap();
    assert_eq!(last.t, 80, "IC3Net's hard episodes last 80 steps");
    let grid = last.text_grid();
    assert_eq!((grid.width, grid.height), (18 * 3, 18));
    // Every car recorded on the map is drawn at its cell with its slot number.
    let mut seen = 0;
    for frame in &ep.frames {
        for a in frame.agents.iter().filter(|a| a.alive) {
            let (row, col, _) = map.origin(a.pos.unwrap()).unwrap();
            let drawn = &frame.grid[row][col..col + 3];
            assert!(drawn.starts_with(['@', '=', 'X']), "{drawn:?}");
            assert!(a.label.starts_with("route "));
            seen += 1;
        }
    }
    assert!(seen > 0, "cars arrive at p = 0.05");
    let file = EpisodeFile {
        format_version: FORMAT_VERSION,
        task: serde_json::to_value(&tr.cfg.task).unwrap(),
        model: serde_json::to_value(&tr.cfg.model).unwrap(),
        run: None,
        scene: rec.scene,
        episodes: rec.episodes,
    };
    let bytes = serde_json::to_vec(&file).unwrap();
    assert!(
        std::str::from_utf8(&bytes)
            .unwrap()
            .contains(r#""variant":"ic3net""#)
    );
    assert_eq!(EpisodeFile::from_json(&bytes).unwrap(), file);
}
