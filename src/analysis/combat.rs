//! What combat marines say: the shared study of c~ and h ([`super::study`]) read with combat's
//! labels, and its tables by what the emitter did and by its health.
//!
//! Every marine in play at every step gives one sample (as a car does in traffic). Its
//! braking fields count shots instead (`b`: the emitter chose a shot, `ob`: another marine did,
//! `lb`: listeners that did), and each sample carries the kind of its emitter's action (`a`:
//! move, stay or shoot, the action chosen, whether or not the shot could fire) and the
//! emitter's health (`h`, 1 to 3). [`CombatAnalysis`] tables the samples by each label: how many,
//! their mean |c~| and |h|, where they sit on the first two principal axes, and how they spread
//! over the k-means clusters of c~.

use super::record::AgentFrame;
use super::study::{Labels, Sample, Study};
use crate::envs::combat::{ACTION_SHOOT, ACTION_STAY};
use serde::{Deserialize, Serialize};

/// The kinds of action a marine's choice falls in, in label order.
pub const ACTS: [&str; 3] = ["move", "stay", "shoot"];

/// The kind of a combat action: 0 move (actions 0-3), 1 stay, 2 shoot (any shoot slot).
pub fn act_of(action: u32) -> u8 {
    match action as usize {
        a if a >= ACTION_SHOOT => 2,
        ACTION_STAY => 1,
        _ => 0,
    }
}

fn is_shot(action: u32) -> bool {
    act_of(action) == 2
}

/// A recorded marine's kind of action and health (its `hp` column; 0 when absent).
fn emitter(a: &AgentFrame) -> (u8, i8) {
    let act = a.action.first().map_or(1, |&x| act_of(x));
    let hp = a
        .columns
        .iter()
        .find(|(k, _)| k == "hp")
        .and_then(|(_, v)| v.parse::<i8>().ok())
        .unwrap_or(0);
    (act, hp)
}

/// Combat's reading of the recorded agents for [`super::study::build_study_with`].
pub const COMBAT_LABELS: Labels = Labels {
    marked: is_shot,
    emitter: Some(emitter),
    acts: &ACTS,
};

/// One row of a table: the samples sharing a label.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupRow {
    /// `move`, `stay`, `shoot`, or `hp 3`, `hp 2`, ...
    pub group: String,
    pub samples: usize,
    /// Share of all samples.
    pub share: f32,
    pub mean_comm_norm: f32,
    pub mean_hidden_norm: f32,
    /// Mean position on the first two principal axes of c~ and of h.
    pub comm_centre: [f32; 2],
    pub hidden_centre: [f32; 2],
    /// Share of the group whose emitter chose a shot.
    pub shoot_rate: f32,
    /// Samples of the group in each c~ cluster.
    pub per_cluster: Vec<u32>,
}

/// The combat analysis: the study and its two tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CombatAnalysis {
    pub main: Study,
    /// By what the emitter did: move, stay, shoot.
    pub by_act: Vec<GroupRow>,
    /// By the emitter's health, highest first.
    pub by_health: Vec<GroupRow>,
}

fn row(group: String, members: &[&Sample], total: usize, k: usize) -> GroupRow {
    let n = members.len();
    let mean = |f: &dyn Fn(&Sample) -> f32| {
        if n == 0 {
            0.0
        } else {
            (members.iter().map(|s| f(s) as f64).sum::<f64>() / n as f64) as f32
        }
    };
    let mut per_cluster = vec![0u32; k];
    for s in members {
        if let Some(c) = per_cluster.get_mut(s.cluster as usize) {
            *c += 1;
        }
    }
    GroupRow {
        group,
        samples: n,
        share: n as f32 / total.max(1) as f32,
        mean_comm_norm: mean(&|s| s.comm_norm),
        mean_hidden_norm: mean(&|s| s.hidden_norm),
        comm_centre: [mean(&|s| s.comm[0]), mean(&|s| s.comm[1])],
        hidden_centre: [mean(&|s| s.hidden[0]), mean(&|s| s.hidden[1])],
        shoot_rate: mean(&|s| s.braked as u8 as f32),
        per_cluster,
    }
}

impl CombatAnalysis {
    /// Table a study built with [`COMBAT_LABELS`] by action kind and by health.
    pub fn new(main: Study) -> CombatAnalysis {
        let (n, k) = (main.samples.len(), main.clustering.k);
        let by_act = ACTS
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let m: Vec<&Sample> = main
                    .samples
                    .iter()
                    .filter(|s| s.act == Some(i as u8))
                    .collect();
                row(name.to_string(), &m, n, k)
            })
            .collect();
        let mut levels: Vec<i8> = main.samples.iter().filter_map(|s| s.health).collect();
        levels.sort_unstable_by(|a, b| b.cmp(a));
        levels.dedup();
        let by_health = levels
            .into_iter()
            .map(|h| {
                let m: Vec<&Sample> = main
                    .samples
                    .iter()
                    .filter(|s| s.health == Some(h))
                    .collect();
                row(format!("hp {h}"), &m, n, k)
            })
            .collect();
        CombatAnalysis {
            main,
            by_act,
            by_health,
        }
    }
}
