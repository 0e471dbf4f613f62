//! The presets beyond the paper (`assets/presets/beyond-*.json`): targeted
//! attention with one and two rounds and the IC3Net gate, on the hard junction and combat
//! m = 5, each beside its CommNet preset with the same trainer and seeds (docs/beyond-comm.md),
//! and all four on IC3Net's hard junction (docs/ic3net-junction.md).

/// (name, JSON) of every preset beyond the paper.
pub const BEYOND_PRESETS: &[(&str, &str)] = &[
    (
        "beyond-combat-ic3net-mlp",
        include_str!("../../assets/presets/beyond-combat-ic3net-mlp.json"),
    ),
    (
        "beyond-combat-tarmac-mlp",
        include_str!("../../assets/presets/beyond-combat-tarmac-mlp.json"),
    ),
    (
        "beyond-combat-tarmac2-mlp",
        include_str!("../../assets/presets/beyond-combat-tarmac2-mlp.json"),
    ),
    (
        "beyond-traffic-hard-ic3net-variant-commnet-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-ic3net-variant-commnet-rnn.json"),
    ),
    (
        "beyond-traffic-hard-ic3net-variant-ic3net-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-ic3net-variant-ic3net-rnn.json"),
    ),
    (
        "beyond-traffic-hard-ic3net-variant-tarmac-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-ic3net-variant-tarmac-rnn.json"),
    ),
    (
        "beyond-traffic-hard-ic3net-variant-tarmac2-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-ic3net-variant-tarmac2-rnn.json"),
    ),
    (
        "beyond-traffic-hard-ic3net-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-ic3net-rnn.json"),
    ),
    (
        "beyond-traffic-hard-tarmac-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-tarmac-rnn.json"),
    ),
    (
        "beyond-traffic-hard-tarmac2-rnn",
        include_str!("../../assets/presets/beyond-traffic-hard-tarmac2-rnn.json"),
    ),
];
