//! One bAbI question seen as its agents (paper section 4.4, Appendix E): for each sentence
//! agent its words and time word, how far each hop moved its state, and its part in the answer;
//! the answer distribution; and the same with some agents hidden, so a user can find the
//! sentences the model relies on (the workbench's story view draws it).
//!
//! Measures, both exact readings of the model's own pass ([`BabiModel::trace`]):
//! * moved: `||h^k_j - h^{k-1}_j||` for hop k = 1..K (h^0 the encoder's output, docs/babi.md);
//! * contribution: the answer is `Softmax(D sum_j h^K_j + b_D)`, so the logit of word a is
//!   `b_D[a] + sum_j (D h^K_j)[a]`, a sum with one term per agent. Agent j's contribution to
//!   the model's answer a is its term `(D h^K_j)[a]`, and its share that term over the sum of
//!   all the shown agents' terms (the shares add up to 1; the bias is no agent's).
//!
//! Hiding an agent removes it as padding is removed (docs/babi.md, "Output"): it is neither
//! heard by the others nor summed into the answer, and the other agents keep their time words.

use crate::babi::{BabiData, Batch, EncodedQuestion};
use crate::model::babi::BabiModel;

/// One sentence agent of a question.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentRow {
    /// The statement's index in its story (0-based) and its words.
    pub statement: usize,
    pub words: String,
    /// The time word t = n - j + 1 (1: the last statement before the question).
    pub time: usize,
    /// A supporting fact of the question (the data names them).
    pub supporting: bool,
    pub hidden: bool,
    /// `||h^k_j - h^{k-1}_j||` for k = 1..K; empty when hidden.
    pub moved: Vec<f32>,
    /// `(D h^K_j)[a]`, a the model's answer (0 when hidden).
    pub contribution: f32,
    /// The contribution over the sum of the shown agents' contributions (0 when hidden).
    pub share: f32,
}

/// One question's pass through the model, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct StoryTrace {
    pub task: usize,
    pub question: String,
    /// The true answer (the data's).
    pub answer: u32,
    pub agents: Vec<AgentRow>,
    /// The answer distribution over the vocabulary.
    pub probs: Vec<f32>,
    /// Every word by decreasing probability (lowest index first on ties).
    pub ranked: Vec<u32>,
    /// The model's answer (the most probable word), its logit, and the part of it that is the
    /// decoder's bias: `logit = bias + sum_j contribution_j`.
    pub predicted: u32,
    pub logit: f32,
    pub bias: f32,
}

impl StoryTrace {
    /// The 1-based rank of word `w` in the answer distribution.
    pub fn rank(&self, w: u32) -> usize {
        self.ranked
            .iter()
            .position(|&x| x == w)
            .map_or(0, |i| i + 1)
    }

    /// Number of agents hidden.
    pub fn n_hidden(&self) -> usize {
        self.agents.iter().filter(|a| a.hidden).count()
    }
}

/// Question `q` of `data` through `model`, its agents marked in `hidden` (indexed as
/// [`EncodedQuestion::agents`]) left out. `None` when every agent would be hidden: a question
/// needs at least one sentence to be answered from.
pub fn trace_question(
    model: &BabiModel,
    data: &BabiData,
    q: &EncodedQuestion,
    hidden: &[bool],
) -> Option<StoryTrace> {
    let agents = q.agents(data.max_sentences);
    let n = agents.len();
    let is_hidden = |i: usize| hidden.get(i).copied().unwrap_or(false);
    if (0..n).all(is_hidden) {
        return None;
    }
    let mut batch = Batch::default();
    batch.fill_masked(data, q, hidden);
    let t = model.trace(&batch);
    let probs: Vec<f32> = t.log_probs.iter().map(|l| l.exp()).collect();
    let predicted = crate::model::babi::argmax_cols(&crate::nn::Mat::from_column_slice(
        t.log_probs.len(),
        1,
        &t.log_probs,
    ))[0];
    let mut ranked: Vec<u32> = (0..probs.len() as u32).collect();
    ranked.sort_by(|&a, &b| {
        probs[b as usize]
            .total_cmp(&probs[a as usize])
            .then(a.cmp(&b))
    });
    let (d, db) = model.decoder();
    let a = predicted as usize;
    let last = t.states.last().expect("at least the encoder's state");
    // Column c of the states is the c-th shown agent.
    let mut col = 0;
    let mut rows = Vec::with_capacity(n);
    for (i, k) in agents.enumerate() {
        let words = data
            .sentence(q.story, k)
            .iter()
            .map(|&w| data.vocab.words[w as usize].as_str())
            .collect::<Vec<_>>()
            .join(" ");
        let mut row = AgentRow {
            statement: k,
            words,
            time: n - i,
            supporting: q.supporting.contains(&(k as u32)),
            hidden: is_hidden(i),
            moved: Vec::new(),
            contribution: 0.0,
            share: 0.0,
        };
        if !row.hidden {
            row.moved = t
                .states
                .windows(2)
                .map(|w| (w[1].column(col) - w[0].column(col)).norm())
                .collect();
            row.contribution = d.row(a).dot(&last.column(col).transpose());
            col += 1;
        }
        rows.push(row);
    }
    let total: f32 = rows.iter().map(|r| r.contribution).sum();
    for r in rows.iter_mut().filter(|r| !r.hidden) {
        r.share = if total != 0.0 {
            r.contribution / total
        } else {
            0.0
        };
    }
    let bias = db[(a, 0)];
    Some(StoryTrace {
        task: q.task,
        question: q
            .words
            .iter()
            .map(|&w| data.vocab.words[w as usize].as_str())
            .collect::<Vec<_>>()
            .join(" "),
        answer: q.answer,
        agents: rows,
        logit: bias + total,
        bias,
        probs,
        ranked,
        predicted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::babi::data::BabiDataConfig;
    use crate::babi::loader::{TaskFile, parse};
    use crate::model::babi::BabiModelConfig;
    use rand::SeedableRng;
    use rand::rngs::SmallRng;

    const STORY: &str = "1 Mary moved to the bathroom.\n2 John went to the hallway.\n\
3 Daniel went back to the garden.\n4 Where is Mary?\tbathroom\t1\n";

    fn setup(cfg: BabiModelConfig) -> (BabiModel, BabiData) {
        let f = TaskFile {
            path: "mem".into(),
            stories: parse(STORY).expect("valid story"),
            hash: 0,
        };
        let dc = BabiDataConfig {
            valid_fraction: 0.0,
            ..BabiDataConfig::default()
        };
        let data = BabiData::from_files(&dc, &[(1, f.clone())], &[(1, f)]);
        let mut rng = SmallRng::seed_from_u64(3);
        let m = BabiModel::new(cfg, data.vocab.len(), data.max_words, &mut rng);
        (m, data)
    }

    #[test]
    fn the_trace_is_the_training_pass_and_its_contributions_add_up_to_the_logit() {
        for question in [
            crate::model::babi::QuestionInput::Fused,
            crate::model::babi::QuestionInput::Broadcast,
        ] {
            let cfg = BabiModelConfig {
                hidden: 12,
                question,
                ..BabiModelConfig::default()
            };
            let (m, data) = setup(cfg);
            let q = &data.test[0];
            let t = trace_question(&m, &data, q, &[]).unwrap();
            // The same distribution as a training batch's pass.
            let mut b = Batch::default();
            b.fill(&data, [q]);
            let mut tape = crate::nn::Tape::new();
            let mut s = crate::model::babi::BabiScratch::default();
            let mut g = tape.graph(&m.params);
            let out = m.forward(&mut g, &b, &mut s);
            let lp = g.value(out.log_probs);
            for (i, p) in t.probs.iter().enumerate() {
                assert_eq!(*p, lp[(i, 0)].exp());
            }
            assert_eq!(t.agents.len(), 3);
            assert_eq!(
                t.agents.iter().map(|a| a.time).collect::<Vec<_>>(),
                [3, 2, 1]
            );
            assert!(t.agents[0].supporting && !t.agents[1].supporting);
            assert_eq!(t.agents[0].words, "mary moved to the bathroom");
            assert_eq!(t.agents[0].moved.len(), 3, "one per hop");
            // logit = bias + sum of the agents' terms, and it is the pass's logit: the
            // log-probabilities differ from the logits by one constant.
            let p = t.predicted as usize;
            let sum: f32 = t.agents.iter().map(|a| a.contribution).sum();
            assert!((t.logit - (t.bias + sum)).abs() < 1e-5);
            let shares: f32 = t.agents.iter().map(|a| a.share).sum();
            assert!((shares - 1.0).abs() < 1e-4, "{shares}");
            assert_eq!(t.ranked[0], t.predicted);
            assert!(t.probs[p] >= t.probs[t.ranked[1] as usize]);
        }
    }

    #[test]
    fn a_hidden_agent_is_left_out_and_the_others_keep_their_time_words() {
        let (m, data) = setup(BabiModelConfig {
            hidden: 12,
            ..BabiModelConfig::default()
        });
        let q = &data.test[0];
        let full = trace_question(&m, &data, q, &[]).unwrap();
        let hid = trace_question(&m, &data, q, &[false, true]).unwrap();
        assert!(hid.agents[1].hidden && hid.agents[1].moved.is_empty());
        assert_eq!(hid.agents[1].contribution, 0.0);
        assert_eq!(hid.agents[2].time, 1);
        assert_ne!(full.probs, hid.probs, "the answer is re-computed");
        assert_eq!(hid.n_hidden(), 1);
        assert!(trace_question(&m, &data, q, &[true, true, true]).is_none());
    }
}
