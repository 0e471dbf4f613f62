//! Presets: one serde file per paper experiment in `assets/presets/`, embedded in the binary so
//! it runs from any directory. Each names the paper table cell it reproduces.

use super::config::{ConfigError, ExperimentConfig};

/// (name, JSON) of every shipped preset.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "levers-commnet-supervised",
        include_str!("../../assets/presets/levers-commnet-supervised.json"),
    ),
    (
        "levers-commnet-reinforce",
        include_str!("../../assets/presets/levers-commnet-reinforce.json"),
    ),
    (
        "levers-independent-supervised",
        include_str!("../../assets/presets/levers-independent-supervised.json"),
    ),
    (
        "levers-independent-reinforce",
        include_str!("../../assets/presets/levers-independent-reinforce.json"),
    ),
    (
        "traffic-medium-commnet-mlp",
        include_str!("../../assets/presets/traffic-medium-commnet-mlp.json"),
    ),
];

/// The default experiment of `commnet` with no arguments.
pub const DEFAULT_PRESET: &str = "traffic-medium-commnet-mlp";

pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|(n, _)| *n).collect()
}

/// Load a preset by name.
pub fn load(name: &str) -> Result<ExperimentConfig, ConfigError> {
    let (_, json) =
        PRESETS
            .iter()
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
        for (name, _) in super::PRESETS {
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
