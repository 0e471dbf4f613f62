//! The lever model's hidden states (paper Appendix B, Fig. 4): "for each agent, we concatenate
//! its hidden layer activations during game playing", project them on three principal axes and
//! colour them by agent ID; a smooth ordering by ID says the agents communicate their IDs.
//! We quantify "smooth" by the Spearman rank correlation between each principal coordinate and
//! the ID (and the ID's rank within its game, which is the supervised target).

use super::pca::{Points, Projection, pca};
use super::record::EpisodeRecord;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeverSample {
    pub game: u32,
    pub slot: u16,
    pub id: u32,
    /// Rank of the ID among the game's agents (0 = smallest).
    pub rank: u16,
    /// The lever pulled.
    pub action: u32,
    pub coords: [f32; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeverStudy {
    pub games: usize,
    /// Length of the concatenated hidden vector (all hops).
    pub dims: usize,
    pub pca: Projection,
    /// Spearman correlation of principal coordinates 1..3 with the ID.
    pub spearman_id: Vec<f64>,
    /// Spearman correlation of principal coordinates 1..3 with the in-game rank.
    pub spearman_rank: Vec<f64>,
    /// Share of games with every lever distinct.
    pub success_rate: f64,
    pub samples: Vec<LeverSample>,
}

/// Ranks with ties averaged (1-based), as Spearman's rho needs.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (Pearson on the tie-averaged ranks); 0 when either side is flat.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

fn parse_id(label: &str) -> Option<u32> {
    label.strip_prefix("id ")?.trim().parse().ok()
}

/// Analyse recorded lever games (one step each).
pub fn build_lever_study(records: &[EpisodeRecord]) -> Result<LeverStudy, String> {
    let mut rows: Vec<Vec<f32>> = Vec::new();
    let mut samples = Vec::new();
    let mut wins = 0usize;
    for (gi, rec) in records.iter().enumerate() {
        wins += rec.success as usize;
        let Some(f) = rec.frames.iter().find(|f| !f.agents.is_empty()) else {
            continue;
        };
        let ids: Vec<Option<u32>> = f.agents.iter().map(|a| parse_id(&a.label)).collect();
        for (a, id) in f.agents.iter().zip(&ids) {
            let Some(id) = *id else {
                return Err(format!(
                    "game {gi}: agent label `{}` carries no ID",
                    a.label
                ));
            };
            let mut v: Vec<f32> = a.messages.iter().flatten().copied().collect();
            v.extend_from_slice(&a.hidden);
            rows.push(v);
            let rank = ids.iter().flatten().filter(|&&o| o < id).count() as u16;
            samples.push(LeverSample {
                game: gi as u32,
                slot: a.slot as u16,
                id,
                rank,
                action: a.action.first().copied().unwrap_or(0),
                coords: [0.0; 3],
            });
        }
    }
    if rows.is_empty() {
        return Err("no lever games recorded".into());
    }
    let d = rows[0].len();
    if rows.iter().any(|r| r.len() != d) {
        return Err("hidden vectors change size between agents".into());
    }
    let points = Points::from_rows(&rows);
    let pr = pca(&points, 3);
    for (s, r) in samples.iter_mut().zip(&rows) {
        s.coords = pr.project(r);
    }
    let ids: Vec<f64> = samples.iter().map(|s| s.id as f64).collect();
    let rk: Vec<f64> = samples.iter().map(|s| s.rank as f64).collect();
    let coord = |c: usize| {
        samples
            .iter()
            .map(|s| s.coords[c] as f64)
            .collect::<Vec<_>>()
    };
    let spearman_id = (0..pr.axes.len())
        .map(|c| spearman(&coord(c), &ids))
        .collect();
    let spearman_rank = (0..pr.axes.len())
        .map(|c| spearman(&coord(c), &rk))
        .collect();
    Ok(LeverStudy {
        games: records.len(),
        dims: d,
        pca: pr,
        spearman_id,
        spearman_rank,
        success_rate: wins as f64 / records.len().max(1) as f64,
        samples,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_by_hand() {
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 30.0, 40.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Monotone but not linear: still 1.
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0], &[1.0, 8.0, 27.0, 64.0]) - 1.0).abs() < 1e-12);
        // Ties: ranks [1.5, 1.5, 3] against [1, 2, 3]: rho = 0.8660254.
        assert!((spearman(&[5.0, 5.0, 7.0], &[1.0, 2.0, 3.0]) - 0.75f64.sqrt()).abs() < 1e-9);
        assert_eq!(spearman(&[1.0, 1.0], &[1.0, 2.0]), 0.0);
        assert_eq!(ranks(&[3.0, 1.0, 2.0]), vec![3.0, 1.0, 2.0]);
    }
}
