//! The presets beyond the paper (`assets/presets/*-tarmac*.json`, `*-ic3net-*.json`): targeted
//! attention with one and two rounds and the IC3Net gate, on the hard junction and combat
//! m = 5, each beside its CommNet preset with the same trainer and seeds (docs/beyond-comm.md).

/// (name, JSON) of every preset beyond the paper.
pub const BEYOND_PRESETS: &[(&str, &str)] = &[
    (
        "combat-ic3net-mlp",
        include_str!("../../assets/presets/combat-ic3net-mlp.json"),
    ),
    (
        "combat-tarmac-mlp",
        include_str!("../../assets/presets/combat-tarmac-mlp.json"),
    ),
    (
        "combat-tarmac2-mlp",
        include_str!("../../assets/presets/combat-tarmac2-mlp.json"),
    ),
    (
        "traffic-hard-ic3net-rnn",
        include_str!("../../assets/presets/traffic-hard-ic3net-rnn.json"),
    ),
    (
        "traffic-hard-tarmac-rnn",
        include_str!("../../assets/presets/traffic-hard-tarmac-rnn.json"),
    ),
    (
        "traffic-hard-tarmac2-rnn",
        include_str!("../../assets/presets/traffic-hard-tarmac2-rnn.json"),
    ),
];
