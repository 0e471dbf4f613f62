//! `commnet analyze`: play episodes with a trained policy, record them, and build the
//! [`AnalysisFile`] (traffic: main study and two-car probe; levers: the Fig. 4 study; combat:
//! the study with combat's labels and its tables; with attention or a gate, the listening maps).

use super::cluster::ClusterChoice;
use super::combat::{COMBAT_LABELS, CombatAnalysis};
use super::file::{
    ANALYSIS_FORMAT_VERSION, AnalysisError, AnalysisFile, AnalysisSettings, TrafficAnalysis,
};
use super::levers::build_lever_study;
use super::listening::listening_maps;
use super::record::{EpisodeRecord, record_episodes};
use super::study::{Fit, Study, build_study, build_study_with};
use crate::envs::Scene;
use crate::train::Trainer;
use crate::train::config::TaskConfig;
use crate::train::trainer::validate_task;

/// What to analyse; the defaults are the CLI's.
#[derive(Clone, Debug)]
pub struct AnalyzeOptions {
    /// Episodes (traffic) or games (levers); `None`: 100 episodes or 500 games.
    pub episodes: Option<usize>,
    /// Cars N_max of the main traffic study; `None`: the run's own.
    pub agents: Option<usize>,
    pub clusters: ClusterChoice,
    /// Message index c~ is taken from; `None`: the last one sent.
    pub hop: Option<usize>,
    /// Episodes of the two-car probe (0 skips it).
    pub probe_episodes: usize,
    /// Evaluation seed stream of the played episodes (kept apart from training's).
    pub eval_seed: u64,
    /// Curriculum hardness (1 = the final curriculum).
    pub hardness: f64,
    /// Seed of the k-means restarts.
    pub seed: u64,
    pub threads: usize,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        AnalyzeOptions {
            episodes: None,
            agents: None,
            clusters: ClusterChoice::Auto { min: 2, max: 8 },
            hop: None,
            probe_episodes: 200,
            eval_seed: 7,
            hardness: 1.0,
            seed: 0,
            threads: 1,
        }
    }
}

/// A trainer for `task` carrying `src`'s parameters (the model's weights do not depend on the
/// number of slots for CommNet, so a run can be played with fewer or more cars).
fn with_task(src: &Trainer, task: TaskConfig, threads: usize) -> Result<Trainer, String> {
    validate_task(&task).map_err(|e| e.to_string())?;
    let mut cfg = src.cfg.clone();
    cfg.task = task;
    let mut t = Trainer::new(cfg, threads).map_err(|e| e.to_string())?;
    let (a, b) = (&src.model.params, &t.model.params);
    if a.names() != b.names()
        || a.values()
            .iter()
            .zip(b.values())
            .any(|(x, y)| x.shape() != y.shape())
    {
        return Err("this model's weights depend on the number of agents (fully-connected)".into());
    }
    t.model.params = src.model.params.clone();
    Ok(t)
}

/// The road map of a traffic episode, one character per cell, from its first frame (no cars yet
/// on step 1), and its (rows, columns), from the recording's geometry.
fn layout(scene: &Scene, rec: &EpisodeRecord) -> (Vec<String>, (usize, usize)) {
    let (Some(f), Some(m)) = (rec.frames.first(), scene.map) else {
        return (Vec::new(), (0, 0));
    };
    let w = m.cell_chars;
    let (rows, cols) = (m.height as usize, m.width as usize);
    let map = f
        .styles
        .iter()
        .map(|r| {
            r.chars()
                .step_by(w)
                .map(|c| match c {
                    'r' | 'c' | 'k' | 'x' | 'h' => '#',
                    's' => 's',
                    'b' => 'b',
                    _ => '.',
                })
                .collect()
        })
        .collect();
    (map, (rows, cols))
}

fn describe_model(tr: &Trainer) -> String {
    let c = &tr.cfg.model;
    let name = |v: serde_json::Value| v.as_str().map(str::to_string).unwrap_or_default();
    format!(
        "{} {}, hidden {}, {} hops{}",
        name(serde_json::to_value(c.kind).unwrap_or_default()),
        name(serde_json::to_value(c.module).unwrap_or_default()),
        c.hidden,
        c.hops,
        c.comm_range
            .map(|r| format!(", range {r}"))
            .unwrap_or_default()
    )
}

/// The message c~ is taken from: `--hop`, or the last one the model sends; an error when it
/// sends none or fewer.
fn pick_hop(recs: &[EpisodeRecord], hop: Option<usize>, model: &str) -> Result<usize, String> {
    let sent = recs
        .iter()
        .flat_map(|r| &r.frames)
        .flat_map(|f| &f.agents)
        .map(|a| a.messages.len())
        .max()
        .unwrap_or(0);
    if sent == 0 {
        return Err(format!(
            "this model ({model}) sends no communication vectors to analyse"
        ));
    }
    let hop = hop.unwrap_or(sent - 1);
    if hop >= sent {
        return Err(format!(
            "--hop {hop}: the model sends {sent} message(s) per step (hops 0..={})",
            sent - 1
        ));
    }
    Ok(hop)
}

/// Analyse the trainer's current policy.
pub fn analyze(
    tr: &Trainer,
    run: &str,
    opts: &AnalyzeOptions,
) -> Result<AnalysisFile, AnalysisError> {
    let err = AnalysisError::Compute;
    let mut file = AnalysisFile {
        format_version: ANALYSIS_FORMAT_VERSION,
        run: run.into(),
        task: tr.cfg.task.label().into(),
        model: describe_model(tr),
        created_unix: crate::runs::unix_now(),
        settings: AnalysisSettings {
            episodes: 0,
            eval_seed: opts.eval_seed,
            hardness: opts.hardness,
            hop: 0,
            clusters: opts.clusters,
            probe_episodes: 0,
            seed: opts.seed,
        },
        traffic: None,
        levers: None,
        combat: None,
        listening: None,
    };
    match &tr.cfg.task {
        TaskConfig::Combat(cc) => {
            if opts.agents.is_some() {
                return Err(err("--agents applies to the traffic junction only".into()));
            }
            let n = opts.episodes.unwrap_or(100);
            file.settings.episodes = n;
            let recs = record_episodes(tr, n, opts.eval_seed, opts.hardness, &[]).episodes;
            let hop = pick_hop(&recs, opts.hop, &file.model).map_err(err)?;
            file.settings.hop = hop;
            let model = &tr.model;
            let cv = |i: usize, m: &[f32]| model.communication_vector(i, m);
            let main = build_study_with(
                COMBAT_LABELS,
                &format!("combat ({} a side)", cc.agents),
                cc.agents,
                &recs,
                (cc.size, cc.size),
                hop,
                &cv,
                Fit::New {
                    clusters: opts.clusters,
                    seed: opts.seed,
                },
            )
            .map_err(err)?;
            file.combat = Some(CombatAnalysis::new(main));
            file.listening = listening_maps(&recs, (cc.size, cc.size));
        }
        TaskConfig::Levers(_) => {
            if opts.agents.is_some() {
                return Err(err("--agents applies to the traffic junction only".into()));
            }
            let n = opts.episodes.unwrap_or(500);
            file.settings.episodes = n;
            let recs = record_episodes(tr, n, opts.eval_seed, opts.hardness, &[]).episodes;
            file.levers = Some(build_lever_study(&recs).map_err(err)?);
        }
        TaskConfig::Babi(_) => {
            return Err(err(
                "the analysis studies the games; a bAbI run has none".into()
            ));
        }
        TaskConfig::Traffic(tc) => {
            let n = opts.episodes.unwrap_or(100);
            file.settings.episodes = n;
            let main_tr;
            let (player, n_max) = match opts.agents {
                Some(k) if k != tc.n_max => {
                    let mut t = tc.clone();
                    t.n_max = k;
                    main_tr = with_task(tr, TaskConfig::Traffic(t), opts.threads).map_err(err)?;
                    (&main_tr, k)
                }
                _ => (tr, tc.n_max),
            };
            let rec = record_episodes(player, n, opts.eval_seed, opts.hardness, &[]);
            let recs = rec.episodes;
            let hop = pick_hop(&recs, opts.hop, &file.model).map_err(err)?;
            file.settings.hop = hop;
            let (map, dims) = layout(&rec.scene, &recs[0]);
            let model = &tr.model;
            let cv = |i: usize, m: &[f32]| model.communication_vector(i, m);
            let main = build_study(
                &format!("main (N_max {n_max})"),
                n_max,
                &recs,
                dims,
                hop,
                &cv,
                Fit::New {
                    clusters: opts.clusters,
                    seed: opts.seed,
                },
            )
            .map_err(err)?;
            file.listening = listening_maps(&recs, dims);
            let (probe, probe_note) = if opts.probe_episodes == 0 {
                (None, Some("skipped (--probe-episodes 0)".to_string()))
            } else {
                match probe(tr, tc, &main, dims, hop, opts) {
                    Ok(p) => {
                        file.settings.probe_episodes = opts.probe_episodes;
                        (Some(p), None)
                    }
                    Err(e) => (None, Some(e)),
                }
            };
            file.traffic = Some(TrafficAnalysis {
                layout: map,
                main,
                probe,
                probe_note,
            });
        }
    }
    Ok(file)
}

/// The paper's probe: "we ran the simulation with only two cars and recorded their
/// communication vectors and locations whenever one of them braked". Read on the main study's
/// axes and clusters, so a probe sample's cluster is one of Fig. 3's.
fn probe(
    tr: &Trainer,
    tc: &crate::envs::traffic::TrafficConfig,
    main: &Study,
    dims: (usize, usize),
    hop: usize,
    opts: &AnalyzeOptions,
) -> Result<Study, String> {
    let mut t = tc.clone();
    t.n_max = 2;
    let two = with_task(tr, TaskConfig::Traffic(t), opts.threads)?;
    let mut recs = record_episodes(
        &two,
        opts.probe_episodes,
        opts.eval_seed + 1,
        opts.hardness,
        &[],
    )
    .episodes;
    // Keep only the steps where one of the two braked.
    for r in &mut recs {
        for f in &mut r.frames {
            let braked = f
                .agents
                .iter()
                .any(|a| a.alive && a.action.first() == Some(&super::study::BRAKE));
            if !braked {
                f.agents.clear();
            }
        }
    }
    let cv = |i: usize, m: &[f32]| two.model.communication_vector(i, m);
    build_study(
        "probe (2 cars, braking steps)",
        2,
        &recs,
        dims,
        hop,
        &cv,
        Fit::Reuse(main),
    )
}
