//! Presets: one serde file per paper experiment in `assets/presets/`, embedded in the binary so
//! it runs from any directory. Each names the paper table cell it reproduces.

use super::config::{ConfigError, ExperimentConfig};

/// (name, JSON) of every shipped preset.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "combat-commnet-lstm",
        include_str!("../../assets/presets/combat-commnet-lstm.json"),
    ),
    (
        "combat-commnet-mlp",
        include_str!("../../assets/presets/combat-commnet-mlp.json"),
    ),
    (
        "combat-commnet-rnn",
        include_str!("../../assets/presets/combat-commnet-rnn.json"),
    ),
    (
        "combat-discrete-lstm",
        include_str!("../../assets/presets/combat-discrete-lstm.json"),
    ),
    (
        "combat-discrete-mlp",
        include_str!("../../assets/presets/combat-discrete-mlp.json"),
    ),
    (
        "combat-discrete-rnn",
        include_str!("../../assets/presets/combat-discrete-rnn.json"),
    ),
    (
        "combat-fc-lstm",
        include_str!("../../assets/presets/combat-fc-lstm.json"),
    ),
    (
        "combat-fc-mlp",
        include_str!("../../assets/presets/combat-fc-mlp.json"),
    ),
    (
        "combat-fc-rnn",
        include_str!("../../assets/presets/combat-fc-rnn.json"),
    ),
    (
        "combat-independent-lstm",
        include_str!("../../assets/presets/combat-independent-lstm.json"),
    ),
    (
        "combat-independent-mlp",
        include_str!("../../assets/presets/combat-independent-mlp.json"),
    ),
    (
        "combat-independent-rnn",
        include_str!("../../assets/presets/combat-independent-rnn.json"),
    ),
    (
        "combat-m10-commnet-mlp",
        include_str!("../../assets/presets/combat-m10-commnet-mlp.json"),
    ),
    (
        "combat-m10-independent-mlp",
        include_str!("../../assets/presets/combat-m10-independent-mlp.json"),
    ),
    (
        "combat-m3-commnet-mlp",
        include_str!("../../assets/presets/combat-m3-commnet-mlp.json"),
    ),
    (
        "combat-m3-independent-mlp",
        include_str!("../../assets/presets/combat-m3-independent-mlp.json"),
    ),
    (
        "combat-vision2-commnet-mlp",
        include_str!("../../assets/presets/combat-vision2-commnet-mlp.json"),
    ),
    (
        "combat-vision2-independent-mlp",
        include_str!("../../assets/presets/combat-vision2-independent-mlp.json"),
    ),
    (
        "levers-commnet-reinforce",
        include_str!("../../assets/presets/levers-commnet-reinforce.json"),
    ),
    (
        "levers-commnet-supervised",
        include_str!("../../assets/presets/levers-commnet-supervised.json"),
    ),
    (
        "levers-independent-reinforce",
        include_str!("../../assets/presets/levers-independent-reinforce.json"),
    ),
    (
        "levers-independent-supervised",
        include_str!("../../assets/presets/levers-independent-supervised.json"),
    ),
    (
        "traffic-easy-commnet-mlp",
        include_str!("../../assets/presets/traffic-easy-commnet-mlp.json"),
    ),
    (
        "traffic-easy-discrete-mlp",
        include_str!("../../assets/presets/traffic-easy-discrete-mlp.json"),
    ),
    (
        "traffic-easy-independent-mlp",
        include_str!("../../assets/presets/traffic-easy-independent-mlp.json"),
    ),
    (
        "traffic-hard-commnet-rnn",
        include_str!("../../assets/presets/traffic-hard-commnet-rnn.json"),
    ),
    (
        "traffic-hard-commnet-rnn-local",
        include_str!("../../assets/presets/traffic-hard-commnet-rnn-local.json"),
    ),
    (
        "traffic-hard-discrete-rnn",
        include_str!("../../assets/presets/traffic-hard-discrete-rnn.json"),
    ),
    (
        "traffic-hard-independent-rnn",
        include_str!("../../assets/presets/traffic-hard-independent-rnn.json"),
    ),
    (
        "traffic-medium-commnet-lstm",
        include_str!("../../assets/presets/traffic-medium-commnet-lstm.json"),
    ),
    (
        "traffic-medium-commnet-mlp",
        include_str!("../../assets/presets/traffic-medium-commnet-mlp.json"),
    ),
    (
        "traffic-medium-commnet-mlp-vision0",
        include_str!("../../assets/presets/traffic-medium-commnet-mlp-vision0.json"),
    ),
    (
        "traffic-medium-commnet-mlp-vision2",
        include_str!("../../assets/presets/traffic-medium-commnet-mlp-vision2.json"),
    ),
    (
        "traffic-medium-commnet-rnn",
        include_str!("../../assets/presets/traffic-medium-commnet-rnn.json"),
    ),
    (
        "traffic-medium-discrete-lstm",
        include_str!("../../assets/presets/traffic-medium-discrete-lstm.json"),
    ),
    (
        "traffic-medium-discrete-mlp",
        include_str!("../../assets/presets/traffic-medium-discrete-mlp.json"),
    ),
    (
        "traffic-medium-discrete-rnn",
        include_str!("../../assets/presets/traffic-medium-discrete-rnn.json"),
    ),
    (
        "traffic-medium-fc-lstm",
        include_str!("../../assets/presets/traffic-medium-fc-lstm.json"),
    ),
    (
        "traffic-medium-fc-mlp",
        include_str!("../../assets/presets/traffic-medium-fc-mlp.json"),
    ),
    (
        "traffic-medium-fc-rnn",
        include_str!("../../assets/presets/traffic-medium-fc-rnn.json"),
    ),
    (
        "traffic-medium-independent-lstm",
        include_str!("../../assets/presets/traffic-medium-independent-lstm.json"),
    ),
    (
        "traffic-medium-independent-mlp",
        include_str!("../../assets/presets/traffic-medium-independent-mlp.json"),
    ),
    (
        "traffic-medium-independent-mlp-vision0",
        include_str!("../../assets/presets/traffic-medium-independent-mlp-vision0.json"),
    ),
    (
        "traffic-medium-independent-mlp-vision2",
        include_str!("../../assets/presets/traffic-medium-independent-mlp-vision2.json"),
    ),
    (
        "traffic-medium-independent-rnn",
        include_str!("../../assets/presets/traffic-medium-independent-rnn.json"),
    ),
];

/// The default experiment of `commnet` with no arguments.
pub const DEFAULT_PRESET: &str = "traffic-medium-commnet-mlp";

pub fn names() -> Vec<&'static str> {
    all().map(|(n, _)| *n).collect()
}

/// Every preset: the games', then bAbI's, then those beyond the paper.
fn all() -> impl Iterator<Item = &'static (&'static str, &'static str)> {
    PRESETS
        .iter()
        .chain(super::babi_presets::BABI_PRESETS)
        .chain(super::beyond_presets::BEYOND_PRESETS)
}

/// Load a preset by name.
pub fn load(name: &str) -> Result<ExperimentConfig, ConfigError> {
    let (_, json) = all()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| ConfigError::UnknownPreset {
            name: name.to_string(),
            available: names().join(", "),
        })?;
    serde_json::from_str(json).map_err(|e| ConfigError::Invalid(format!("preset {name}: {e}")))
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_preset_parses_and_is_named_after_its_file() {
        for (name, _) in super::all() {
            let c = super::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&c.name, name);
            assert!(c.paper_cell.is_some(), "{name} names its paper cell");
        }
        assert!(
            super::load("nope")
                .unwrap_err()
                .to_string()
                .contains("levers-commnet-reinforce")
        );
    }
}
