//! Recorded-episode files: the header carries the drawing geometry, a file reads back as
//! written, a version-1 file (no geometry) still loads with the geometry rebuilt from its task,
//! and a file of a newer format is refused with its version named.

use commnet::analysis::record::{
    EpisodeFile, FORMAT_VERSION, Recording, RecordingError, record_episodes,
};
use commnet::envs::MapGeometry;
use commnet::train::{Trainer, presets};

fn trainer(preset: &str) -> Trainer {
    let cfg = presets::load(preset)
        .unwrap()
        .with_overrides(&["model.hidden=8".into()])
        .unwrap();
    Trainer::new(cfg, 1).unwrap()
}

fn file_of(tr: &Trainer, rec: Recording) -> EpisodeFile {
    EpisodeFile {
        format_version: FORMAT_VERSION,
        task: serde_json::to_value(&tr.cfg.task).unwrap(),
        model: serde_json::to_value(&tr.cfg.model).unwrap(),
        run: Some("a-run".into()),
        scene: rec.scene,
        episodes: rec.episodes,
    }
}

/// The medium map: 14 x 14 cells of 3 characters, vision 1.
const MEDIUM: Option<MapGeometry> = Some(MapGeometry {
    height: 14,
    width: 14,
    cell_chars: 3,
    vision: 1,
});

#[test]
fn a_recording_carries_its_geometry_and_reads_back_as_written() {
    let tr = trainer("traffic-medium-commnet-mlp");
    let rec = record_episodes(&tr, 2, 5, 1.0, &[]);
    assert_eq!(rec.scene.map, MEDIUM);
    assert_eq!(rec.scene.action_names, ["gas", "brake"]);
    // The geometry covers the recorded grid exactly.
    let grid = rec.episodes[0].frames[0].text_grid();
    assert_eq!((grid.width, grid.height), (14 * 3, 14));
    let file = file_of(&tr, rec);
    let bytes = serde_json::to_vec(&file).unwrap();
    let text = std::str::from_utf8(&bytes).unwrap();
    assert!(
        text.starts_with(r#"{"format_version":2,"task":{"#),
        "{}",
        &text[..40]
    );
    assert!(text.contains(
        r#""scene":{"map":{"height":14,"width":14,"cell_chars":3,"vision":1},"action_names":["gas","brake"]},"episodes":["#
    ));
    assert_eq!(EpisodeFile::from_json(&bytes).unwrap(), file);

    let tr = trainer("levers-commnet-reinforce");
    let rec = record_episodes(&tr, 1, 5, 1.0, &[]);
    assert_eq!(rec.scene.map, None);
    assert_eq!(rec.scene.action_names, ["L0", "L1", "L2", "L3", "L4"]);
    let file = file_of(&tr, rec);
    let bytes = serde_json::to_vec(&file).unwrap();
    assert_eq!(EpisodeFile::from_json(&bytes).unwrap(), file);
}

/// `tests/fixtures/episodes-v1-traffic.json` was written by `commnet play --out` in format 1
/// (a medium traffic run, trimmed to two frames and two numbers per vector).
#[test]
fn a_version_1_recording_loads_with_the_geometry_of_its_task() {
    let bytes = include_bytes!("fixtures/episodes-v1-traffic.json");
    let raw: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    assert_eq!(raw["format_version"], 1);
    assert!(raw.get("scene").is_none());
    let file = EpisodeFile::from_json(bytes).unwrap();
    assert_eq!(file.format_version, FORMAT_VERSION);
    assert_eq!(file.scene.map, MEDIUM);
    assert_eq!(file.scene.action_names, ["gas", "brake"]);
    assert_eq!(file.run.as_deref(), Some("traffic-medium-commnet-mlp-s7"));
    let ep = &file.episodes[0];
    assert_eq!(ep.frames.len(), 2);
    let car = &ep.frames[1].agents[1];
    assert_eq!(
        (car.slot, car.alive, car.pos, car.label.as_str()),
        (7, true, Some((1, 7)), "route 1")
    );
    // Cell (1, 7) is where the car is drawn.
    let (row, col, _) = file.scene.map.unwrap().origin((1, 7)).unwrap();
    assert_eq!(&ep.frames[1].grid[row][col..col + 3], "@8 ");

    // The same episodes as version 2 read back identically.
    let again = serde_json::to_vec(&file).unwrap();
    assert_eq!(EpisodeFile::from_json(&again).unwrap(), file);

    // A version-1 file whose task cannot be rebuilt says so.
    let mut bad = raw.clone();
    bad["task"]["vision"] = serde_json::json!(-1);
    let err = EpisodeFile::from_json(&serde_json::to_vec(&bad).unwrap()).unwrap_err();
    assert!(matches!(err, RecordingError::OldTask(_)), "{err}");
    assert!(err.to_string().contains("format version 1"), "{err}");
}

#[test]
fn a_newer_or_unversioned_recording_is_refused_by_name() {
    let bytes = include_bytes!("fixtures/episodes-v1-traffic.json");
    let mut doc: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    doc["format_version"] = serde_json::json!(FORMAT_VERSION + 1);
    let err = EpisodeFile::from_json(&serde_json::to_vec(&doc).unwrap()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "recorded episodes of a newer format (version 3); this build reads versions 1 to 2"
    );
    doc.as_object_mut().unwrap().remove("format_version");
    let err = EpisodeFile::from_json(&serde_json::to_vec(&doc).unwrap()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "not a recorded-episode file: no `format_version`"
    );
    let err = EpisodeFile::from_json(b"{\"format_version\": 2, \"ta").unwrap_err();
    assert!(matches!(err, RecordingError::Corrupt(_)), "{err}");
}
