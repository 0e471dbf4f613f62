//! The bAbI model of Appendix E: one agent per sentence, CommNet hops, and one answer word.
//!
//! Defaults follow the authors' code (docs/babi.md, docs/original-code.md); the paper's text is
//! an option with its own key:
//!
//! * encoder `r`: the MemN2N position encoding of a sentence's words, `sum_j l_j * A w_j` with
//!   `l_kj = 1 + 4 (k - (d+1)/2)(j - (W+1)/2) / (d W)` (k the feature, j the word's 1-based
//!   position, W the longest sentence plus the time slot);
//! * `question = fused` (code): the question's encoding is added into every agent's encoder,
//!   `h^0_j = ReLU(E ReLU(r_q(q) + r_s(s_j)) + b)`, and the hops start from c = mean of h^0;
//!   `question = broadcast` (paper): `h^0_j = r_s(s_j)` and `c^0_j = r_q(q)`;
//! * each hop f^i is `h^{i+1}_j = ReLU(W_i ReLU(H^i h^i_j + C^i c^i_j + r_s(s_j)))` (biases
//!   included), the skip term being the sentence's own encoding through the story table;
//! * `c^{i+1}_j = 1/(n-1) sum_{j' != j} h^{i+1}_{j'}` over the question's n agents (Eq. 2);
//! * `y = Softmax(D sum_j h^K_j + b_D)` over the whole vocabulary; padded slots do not exist
//!   here (a question has exactly its agents), which is the code's exclusion of them;
//! * `comm = false`: the Independent baseline, c = 0 at every hop (the broadcast question of
//!   the paper's form stays, since without it no agent sees the question).

use crate::babi::Batch;
use crate::nn::{CommGraph, Graph, Mat, ParamId, Params, Var};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How the question reaches the agents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuestionInput {
    /// Added into every agent's encoder input (the code, `babi/+comm/model.m`).
    Fused,
    /// The initial communication c^0 = r(q) (the paper's Appendix E).
    Broadcast,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BabiModelConfig {
    /// Hidden size d (100).
    pub hidden: usize,
    /// Communication hops f^i: 3 in the code (`config.nhops`), K = 2 in the paper.
    pub hops: usize,
    pub question: QuestionInput,
    /// Communication between agents (false: the Independent baseline).
    pub comm: bool,
    /// Position encoding (true) or a plain bag of words.
    pub position_encoding: bool,
    /// The skip term r_s(s_j) in every hop (the code's `input_persist`).
    pub skip: bool,
    /// Every parameter, biases included, from N(0, init_std^2).
    pub init_std: f32,
}

impl Default for BabiModelConfig {
    fn default() -> Self {
        Self {
            hidden: 100,
            hops: 3,
            question: QuestionInput::Fused,
            comm: true,
            position_encoding: true,
            skip: true,
            init_std: 0.2,
        }
    }
}

/// One hop's parameters.
#[derive(Clone, Debug)]
struct Hop {
    h: (ParamId, ParamId),
    c: Option<(ParamId, ParamId)>,
    w: (ParamId, ParamId),
}

/// The model and its parameters.
#[derive(Clone, Debug)]
pub struct BabiModel {
    pub cfg: BabiModelConfig,
    pub params: Params,
    /// Question and story embedding tables, d x V (column 0, nil, is kept at zero).
    pub lut_q: ParamId,
    pub lut_s: ParamId,
    enc: Option<(ParamId, ParamId)>,
    hops: Vec<Hop>,
    dec: (ParamId, ParamId),
    /// The position encoding, d x W: column j is l_{., j+1}.
    pe: Mat,
}

/// The code's position encoding `l_kj = 1 + 4 (k - (d+1)/2)(j - (W+1)/2) / (d W)`, 1-based k, j.
pub fn position_encoding(d: usize, w: usize) -> Mat {
    let (df, wf) = (d as f32, w as f32);
    Mat::from_fn(d, w, |k, j| {
        let (k, j) = (k as f32 + 1.0, j as f32 + 1.0);
        1.0 + 4.0 * (k - (df + 1.0) / 2.0) * (j - (wf + 1.0) / 2.0) / (df * wf)
    })
}

/// Per-pass workspace of the model (the communication graph and the sum matrix).
#[derive(Default)]
pub struct BabiScratch {
    graph: CommGraph,
    cols: Vec<f32>,
    /// The agents' states h^0 .. h^K of the last pass (d x agents each), for [`BabiModel::trace`].
    states: Vec<Var>,
}

/// One question's pass, owned: what the workbench's story view draws.
#[derive(Clone, Debug, PartialEq)]
pub struct QuestionTrace {
    /// h^0 .. h^K, each d x n (column j: agent j of the batch's only question).
    pub states: Vec<Mat>,
    /// Log-probabilities over the vocabulary.
    pub log_probs: Vec<f32>,
}

/// A forward pass's outputs.
pub struct BabiOutput {
    /// Summed cross-entropy of the batch, 1 x 1.
    pub loss: Var,
    /// Log-probabilities over the vocabulary, V x B.
    pub log_probs: Var,
}

impl BabiModel {
    /// Build and initialise: `vocab` words (time words included), `max_words` position slots.
    pub fn new(cfg: BabiModelConfig, vocab: usize, max_words: usize, rng: &mut impl Rng) -> Self {
        let d = cfg.hidden;
        let std = cfg.init_std;
        let mut p = Params::new();
        let mut add =
            |p: &mut Params, name: &str, r: usize, c: usize| p.add_normal(name, r, c, std, rng);
        let lut_q = add(&mut p, "lut_q", d, vocab);
        let lut_s = add(&mut p, "lut_s", d, vocab);
        let enc = (cfg.question == QuestionInput::Fused)
            .then(|| (add(&mut p, "enc_w", d, d), add(&mut p, "enc_b", d, 1)));
        let mut hops = Vec::new();
        for i in 0..cfg.hops {
            // The paper's first hop hears the question even without inter-agent communication.
            let has_c = cfg.comm || (i == 0 && cfg.question == QuestionInput::Broadcast);
            let c = has_c.then(|| {
                (
                    add(&mut p, &format!("hop{i}_c"), d, d),
                    add(&mut p, &format!("hop{i}_cb"), d, 1),
                )
            });
            let h = (
                add(&mut p, &format!("hop{i}_h"), d, d),
                add(&mut p, &format!("hop{i}_hb"), d, 1),
            );
            let w = (
                add(&mut p, &format!("hop{i}_w"), d, d),
                add(&mut p, &format!("hop{i}_wb"), d, 1),
            );
            hops.push(Hop { h, c, w });
        }
        let dec = (
            add(&mut p, "dec_w", vocab, d),
            add(&mut p, "dec_b", vocab, 1),
        );
        let pe = if cfg.position_encoding {
            position_encoding(d, max_words)
        } else {
            Mat::from_element(d, max_words, 1.0)
        };
        let mut m = Self {
            cfg,
            params: p,
            lut_q,
            lut_s,
            enc,
            hops,
            dec,
            pe,
        };
        m.zero_nil();
        m
    }

    /// Keep the nil word's embeddings at zero (the code resets them after every update).
    pub fn zero_nil(&mut self) {
        for t in [self.lut_q, self.lut_s] {
            self.params.get_mut(t).column_mut(0).fill(0.0);
        }
    }

    /// How many modules read the story table: the encoder and every hop's skip term. The code
    /// updates a shared table once per module that uses it (original-code §5.8's quirk, docs/babi.md).
    pub fn story_table_uses(&self) -> usize {
        1 + if self.cfg.skip { self.hops.len() } else { 0 }
    }

    /// The positioned embeddings `l_pos * A[:, word]` of a batch's distinct pairs, d x P.
    fn positioned(&self, g: &mut Graph, table: ParamId, pairs: &crate::babi::batch::Pairs) -> Var {
        let a = g.param(table);
        let cols = g.gather_cols(a, &pairs.word);
        let d = self.cfg.hidden;
        let pe = &self.pe;
        let l = g.input_with(d, pairs.word.len(), |m| {
            for (c, &p) in pairs.pos.iter().enumerate() {
                m.column_mut(c).copy_from(&pe.column(p as usize));
            }
        });
        g.mul(cols, l)
    }

    /// One forward pass over a batch: the summed cross-entropy of its answers.
    pub fn forward(&self, g: &mut Graph, batch: &Batch, scratch: &mut BabiScratch) -> BabiOutput {
        let (n, nq) = (batch.n_agents(), batch.n_questions());
        let s = &batch.sentences;
        let q = &batch.questions;
        let ps = self.positioned(g, self.lut_s, s);
        let pq = self.positioned(g, self.lut_q, q);
        let rq = g.embed_bag(pq, None, &q.offsets, &q.idx);
        // Eq. (2) over each question's agents; a lone agent hears nothing.
        let alive = vec![true; n];
        scratch.graph.broadcast(&batch.groups, &alive);
        let p = |g: &mut Graph, id: ParamId| g.param(id);
        let mut h;
        let mut first = 0;
        scratch.states.clear();
        match self.enc {
            Some((ew, eb)) => {
                // Code: h^0 = ReLU(E ReLU(r_q(q) + r_s(s_j)) + b).
                let rs = g.embed_bag(ps, None, &s.offsets, &s.idx);
                let rq_rows = g.gather_cols(rq, &batch.row_question);
                let x = g.add(rs, rq_rows);
                let x = g.relu(x);
                let (ew, eb) = (p(g, ew), p(g, eb));
                let e = g.linear(x, ew, Some(eb));
                h = g.relu(e);
                scratch.states.push(h);
            }
            None => {
                // Paper: h^0 = r_s(s_j), c^0 = r_q(q); the first hop hears the question.
                h = g.embed_bag(ps, None, &s.offsets, &s.idx);
                scratch.states.push(h);
                let hop = &self.hops[0];
                let (cw, cb) = hop.c.expect("the broadcast question has a C^0");
                let (cw, cb) = (p(g, cw), p(g, cb));
                let cq = g.linear(rq, cw, Some(cb));
                let cq_rows = g.gather_cols(cq, &batch.row_question);
                let base = self.skip_term(g, ps, s, hop.h.1, n);
                let base = g.add(base, cq_rows);
                let hw = p(g, hop.h.0);
                let pre = g.linear_acc(h, hw, None, base);
                h = self.hop_out(g, pre, hop);
                scratch.states.push(h);
                first = 1;
            }
        }
        for hop in &self.hops[first..] {
            let base = self.skip_term(g, ps, s, hop.h.1, n);
            let hw = p(g, hop.h.0);
            let pre = match hop.c {
                Some((cw, cb)) if self.cfg.comm => {
                    let (cw, cb) = (p(g, cw), p(g, cb));
                    let heard = g.comm(h, &scratch.graph);
                    let pre = g.linear_acc_into(h, hw, None, base);
                    g.linear_acc_into(heard, cw, Some(cb), pre)
                }
                _ => g.linear_acc_into(h, hw, None, base),
            };
            h = self.hop_out(g, pre, hop);
            scratch.states.push(h);
        }
        // sum_j h^K_j per question: h M with M the n x B membership matrix.
        scratch.cols.clear();
        scratch.cols.resize(n * nq, 0.0);
        for (b, grp) in batch.groups.iter().enumerate() {
            for r in grp.clone() {
                scratch.cols[b * n + r] = 1.0;
            }
        }
        let m = g.input_with(n, nq, |o| o.as_mut_slice().copy_from_slice(&scratch.cols));
        let sum = g.linear(m, h, None);
        let (dw, db) = (p(g, self.dec.0), p(g, self.dec.1));
        let logits = g.linear(sum, dw, Some(db));
        let log_probs = g.log_softmax(logits);
        let picked = g.gather(log_probs, &batch.answers);
        let total = g.sum(picked);
        let loss = g.scale(total, -1.0);
        BabiOutput { loss, log_probs }
    }

    /// The forward pass of a batch of one question, its states and answer distribution owned
    /// (the same pass as training's: [`BabiModel::forward`] on a fresh tape).
    pub fn trace(&self, batch: &Batch) -> QuestionTrace {
        assert_eq!(batch.n_questions(), 1, "a trace is of one question");
        let mut tape = crate::nn::Tape::new();
        let mut scratch = BabiScratch::default();
        let mut g = tape.graph(&self.params);
        let out = self.forward(&mut g, batch, &mut scratch);
        QuestionTrace {
            states: scratch.states.iter().map(|&v| g.value(v).clone()).collect(),
            log_probs: g.value(out.log_probs).as_slice().to_vec(),
        }
    }

    /// The decoder `D` (V x d) and its bias `b_D` (V x 1): `y = Softmax(D sum_j h^K_j + b_D)`.
    pub fn decoder(&self) -> (&Mat, &Mat) {
        (self.params.get(self.dec.0), self.params.get(self.dec.1))
    }

    /// `r_s(s_j) + b_H` (or just `b_H` without the skip term): a fresh node per hop, read
    /// only by that hop's pre-activation.
    fn skip_term(
        &self,
        g: &mut Graph,
        ps: Var,
        s: &crate::babi::batch::Pairs,
        hb: ParamId,
        n: usize,
    ) -> Var {
        let hb = g.param(hb);
        if self.cfg.skip {
            g.embed_bag(ps, Some(hb), &s.offsets, &s.idx)
        } else {
            let z = g.zeros(self.cfg.hidden, n);
            g.add_bias(z, hb)
        }
    }

    /// `ReLU(W ReLU(pre) + b_W)`: the second layer of f.
    fn hop_out(&self, g: &mut Graph, pre: Var, hop: &Hop) -> Var {
        let a = g.relu(pre);
        let (w, b) = (g.param(hop.w.0), g.param(hop.w.1));
        let o = g.linear(a, w, Some(b));
        g.relu(o)
    }
}

/// The most probable word of each column of `log_probs` (V x B), lowest index on ties.
pub fn argmax_cols(log_probs: &Mat) -> Vec<u32> {
    log_probs
        .column_iter()
        .map(|c| {
            let mut best = 0;
            for (i, &v) in c.iter().enumerate() {
                if v > c[best] {
                    best = i;
                }
            }
            best as u32
        })
        .collect()
}

#[cfg(test)]
#[path = "babi_tests.rs"]
mod tests;
