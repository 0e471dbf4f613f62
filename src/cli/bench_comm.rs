//! `commnet bench`'s communication-module rows: training throughput (environment, forward,
//! backward, update) of each module on the same task and trainer, on 2 threads, so a user sees
//! what attention and the gate cost beside CommNet's mean (docs/beyond-comm.md).

use anyhow::Result;
use commnet::train::{Trainer, presets};

/// Each task's CommNet preset, then its modules beyond the paper.
const ROWS: [(&str, [&str; 4]); 2] = [
    (
        "hard junction, RNN, h = 1",
        [
            "traffic-hard-commnet-rnn",
            "beyond-traffic-hard-tarmac-rnn",
            "beyond-traffic-hard-tarmac2-rnn",
            "beyond-traffic-hard-ic3net-rnn",
        ],
    ),
    (
        "combat m = 5, MLP",
        [
            "combat-commnet-mlp",
            "beyond-combat-tarmac-mlp",
            "beyond-combat-tarmac2-mlp",
            "beyond-combat-ic3net-mlp",
        ],
    ),
];

/// Print one line per module: episodes/s and agent-steps/s on 2 threads at the final
/// curriculum, over `updates` updates (after warm-up), and the ratio to CommNet's mean.
pub fn run(quick: bool) -> Result<()> {
    let updates = if quick { 2 } else { 6 };
    let threads = 2;
    println!(
        "== communication modules: training throughput on {threads} threads, same trainer (B = 288)"
    );
    for (task, names) in ROWS {
        let mut mean = None;
        for name in names {
            let mut tr = Trainer::new(presets::load(name)?, threads)?;
            tr.set_hardness(1.0);
            let m = super::bench::measure(&mut tr, updates)?;
            let base = *mean.get_or_insert(m.episodes_per_s);
            println!(
                "  {task:<26} {name:<32} {:>7.0} episodes/s  {:>9.0} agent-steps/s  ({:.2}x CommNet's)",
                m.episodes_per_s,
                m.agent_steps_per_s,
                m.episodes_per_s / base
            );
        }
    }
    Ok(())
}
