//! The controller Phi: maps the observations of J agents to per-agent action distributions and
//! a scalar baseline per agent, with communication between them (paper section 2).
//!
//! One forward call is one environment step. Columns are agents; which columns a call holds
//! (only the alive agents, or every slot) is the caller's choice, told by
//! [`Controller::needs_all_slots`]: the feed-forward CommNet can skip dead agents entirely, while
//! recurrent modules keep evolving the state of inactive slots (original-code §4.3) and the
//! fully-connected baseline has a fixed slot order.

use super::config::{Comm, Init, MlpCell, ModelKind, ModelSpec, ModuleKind, Nonlin};
use crate::nn::{CommGraph, Graph, Mat, ParamId, Params, Var};
use rand::{Rng, RngExt};
use tarmac::AttParams;

mod tarmac;

/// One step's inputs for the columns of a forward call.
pub struct StepBatch<'a> {
    /// Sparse observations: column j's active input indices are `idx[offsets[j]..offsets[j+1]]`.
    pub offsets: &'a [u32],
    pub idx: &'a [u32],
    /// Slot index of each column (used by the fully-connected baseline's per-slot weights).
    pub slots: &'a [u32],
    /// Who hears whom. For MLP modules, this step's graph; for recurrent modules the previous
    /// step's (the message arrives one step late, original-code §4.2).
    pub graph: &'a CommGraph,
    /// Number of episodes; with every slot present the columns are `episodes x n_slots`.
    pub episodes: usize,
}

impl StepBatch<'_> {
    pub fn n(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

/// State carried across time steps by recurrent modules (and the discrete words in flight).
#[derive(Clone, Copy, Debug, Default)]
pub struct Carry {
    pub h: Option<Var>,
    pub c: Option<Var>,
}

/// A discrete-communication choice at one hop: its log-probabilities and the sampled words.
#[derive(Clone, Debug)]
pub struct WordChoice {
    pub log_probs: Var,
    pub words: Vec<u32>,
}

/// Outputs of one step.
#[derive(Clone, Debug)]
pub struct StepOutput {
    /// Log-probabilities per action head, each n_actions x N.
    pub log_probs: Vec<Var>,
    /// Baseline b(s), 1 x N.
    pub baseline: Var,
    /// Final hidden state h^K, d x N.
    pub hidden: Var,
    /// The outgoing communication vector of each hop that sends one, d x N (C h + b_C for the
    /// linear cell, raw h for LSTM and the deep cell): what the interpretation analysis records.
    pub messages: Vec<Var>,
    /// Discrete words sampled at each hop (discrete baseline only).
    pub words: Vec<WordChoice>,
    /// State for the next step (recurrent modules).
    pub carry: Carry,
    /// Log-probabilities of the communication gate, 2 x N (row 1: open), for models with one:
    /// the action decides whether the agent's state enters the next exchange.
    pub gate: Option<Var>,
    /// The attention read of each round (recurrent modules) or hop (MLP) that attends, in
    /// order, for models with targeted attention: its node holds the weights a_ij
    /// ([`Graph::attention_weights`]) a viewer shows. Empty for the mean.
    pub attention: Vec<Var>,
}

/// Parameter ids of one module f^i.
#[derive(Clone, Debug)]
struct HopParams {
    /// Hidden-to-hidden W (linear cell / RNN / LSTM).
    w: Option<(ParamId, ParamId)>,
    /// Message matrix C and its bias (CommNet).
    c: Option<(ParamId, ParamId)>,
    /// Fully-connected baseline's T over the whole episode state.
    t: Option<ParamId>,
    /// Layers of the deep cell.
    deep: Vec<(ParamId, ParamId)>,
    /// Targeted attention in place of the mean's C (`model.comm = tarmac`).
    att: Option<AttParams>,
}

/// The controller: a validated spec and its parameters.
#[derive(Clone, Debug)]
pub struct Controller {
    pub spec: ModelSpec,
    pub params: Params,
    enc: (ParamId, Option<ParamId>),
    hops: Vec<HopParams>,
    heads: Vec<(ParamId, ParamId)>,
    baseline: (ParamId, ParamId),
    talk: Option<(ParamId, ParamId, ParamId)>,
    /// The communication gate's head (weight, bias), 2 x d.
    gate: Option<(ParamId, ParamId)>,
}

impl Controller {
    /// Build and initialise every parameter from N(0, init_std^2) (original-code §4.5).
    pub fn new(spec: ModelSpec, rng: &mut impl Rng) -> Self {
        let cfg = &spec.cfg;
        let task = &spec.task;
        let d = cfg.hidden;
        let std = cfg.init_std;
        let lstm = cfg.module == ModuleKind::Lstm;
        let gate = if lstm { 4 } else { 1 };
        let fc = cfg.kind == ModelKind::FullyConnected;
        let deep = matches!(cfg.mlp_cell, MlpCell::Deep { .. }) && cfg.module == ModuleKind::Mlp;
        let mut p = Params::new();
        let init_kind = cfg.init;
        // Weights (out x in) and biases (out x 1): fan_in = the weight's column count.
        let mut add = |p: &mut Params,
                       name: &str,
                       rows: usize,
                       cols: usize,
                       fan_in: usize,
                       lut: bool|
         -> ParamId {
            match init_kind {
                Init::Normal => p.add_normal(name, rows, cols, std, rng),
                Init::TorchDefault if lut => p.add_normal(name, rows, cols, 1.0, rng),
                Init::TorchDefault => {
                    let a = 1.0 / (fan_in.max(1) as f32).sqrt();
                    let m = Mat::from_fn(rows, cols, |_, _| rng.random_range(-a..a));
                    p.add(name, m)
                }
            }
        };
        // The fully-connected baseline gives each slot its own encoder by offsetting word indices.
        let enc_vocab = if fc {
            task.input_dim * task.n_slots
        } else {
            task.input_dim
        };
        let enc_out = if deep { d } else { gate * d };
        let enc = add(&mut p, "enc", enc_out, enc_vocab, enc_vocab, deep);
        let enc_b = if deep {
            None
        } else {
            Some(add(&mut p, "enc_b", enc_out, 1, enc_vocab, false))
        };
        let n_modules = match cfg.module {
            ModuleKind::Mlp if cfg.share_hops && !deep => 1,
            ModuleKind::Mlp => cfg.hops,
            _ => 1,
        };
        let mut hops = Vec::new();
        for k in 0..n_modules {
            let mut hp = HopParams {
                w: None,
                c: None,
                t: None,
                deep: Vec::new(),
                att: None,
            };
            if let MlpCell::Deep { depth } = cfg.mlp_cell
                && deep
            {
                for l in 0..depth {
                    let out = if l + 1 == depth { d } else { 3 * d };
                    hp.deep.push((
                        add(&mut p, &format!("f{k}_l{l}"), out, 3 * d, 3 * d, false),
                        add(&mut p, &format!("f{k}_l{l}_b"), out, 1, 3 * d, false),
                    ));
                }
            } else {
                hp.w = Some((
                    add(&mut p, &format!("w{k}"), gate * d, d, d, false),
                    add(&mut p, &format!("w{k}_b"), gate * d, 1, d, false),
                ));
                match cfg.kind {
                    ModelKind::CommNet if !cfg.comm.is_mean() => {
                        let Comm::Tarmac { key, value } = cfg.comm else {
                            unreachable!("the only other communication")
                        };
                        hp.att = Some(AttParams::new(
                            &mut p,
                            &mut add,
                            k,
                            (d, gate * d),
                            (key, value),
                        ));
                    }
                    ModelKind::CommNet => {
                        hp.c = Some((
                            add(&mut p, &format!("c{k}"), gate * d, d, d, false),
                            add(&mut p, &format!("c{k}_b"), gate * d, 1, d, false),
                        ));
                    }
                    ModelKind::FullyConnected => {
                        let jd = task.n_slots * d;
                        hp.t = Some(add(&mut p, &format!("t{k}"), gate * jd, jd, jd, false));
                    }
                    _ => {}
                }
            }
            hops.push(hp);
        }
        let mut heads = Vec::new();
        for (i, &n) in task.action_heads.iter().enumerate() {
            heads.push((
                add(&mut p, &format!("head{i}"), n, d, d, false),
                add(&mut p, &format!("head{i}_b"), n, 1, d, false),
            ));
        }
        let baseline = (
            add(&mut p, "baseline", 1, d, d, false),
            add(&mut p, "baseline_b", 1, 1, d, false),
        );
        let talk = if cfg.kind == ModelKind::Discrete {
            Some((
                add(
                    &mut p,
                    "talk_in",
                    gate * d,
                    cfg.comm_words,
                    cfg.comm_words,
                    false,
                ),
                add(&mut p, "talk_out", cfg.comm_words, d, d, false),
                add(&mut p, "talk_out_b", cfg.comm_words, 1, d, false),
            ))
        } else {
            None
        };
        let gate_head = cfg.gate.map(|_| {
            (
                add(&mut p, "gate", 2, d, d, false),
                add(&mut p, "gate_b", 2, 1, d, false),
            )
        });
        Self {
            spec,
            params: p,
            enc: (enc, enc_b),
            hops,
            heads,
            baseline,
            talk,
            gate: gate_head,
        }
    }

    /// Whether a forward call must hold every slot of every episode, in slot order.
    pub fn needs_all_slots(&self) -> bool {
        self.spec.cfg.module != ModuleKind::Mlp || self.spec.cfg.kind == ModelKind::FullyConnected
    }

    /// Whether the communication of step t uses the graph of step t - 1 (recurrent modules).
    pub fn comm_is_delayed(&self) -> bool {
        self.spec.cfg.module != ModuleKind::Mlp
    }

    pub fn hidden(&self) -> usize {
        self.spec.cfg.hidden
    }

    /// The communication vector c~ = C h that message `index` of [`StepOutput::messages`]
    /// contributes to the other agents (paper Section 4.3.1: c~^{i+1}_j = C^{i+1} h^i_j), without
    /// the bias, which every sender adds alike and would hide silence from a norm.
    /// Message `index` of the linear-cell MLP is sent by hop `index + 1` (hop 0 sends nothing);
    /// the recurrent modules send one per step. The linear cell and the RNN record C h + b_C, so
    /// the bias is taken off; the LSTM records the raw h (C sits on the receiver side there), so
    /// C is applied; the lever code's deep cell averages the raw h, so c~ = h.
    /// With attention the message is the value v = W_v h + b_v every receiver reads a share
    /// of, so c~ = W_v h (one per round for recurrent modules).
    /// `None` when the model sends no such message.
    pub fn communication_vector(&self, index: usize, message: &[f32]) -> Option<Vec<f32>> {
        let cfg = &self.spec.cfg;
        if cfg.module == ModuleKind::Mlp && matches!(cfg.mlp_cell, MlpCell::Deep { .. }) {
            return (cfg.kind == ModelKind::CommNet).then(|| message.to_vec());
        }
        let hop = if cfg.module == ModuleKind::Mlp {
            index + 1
        } else {
            0
        };
        if let Some(att) = &self.module(hop).att {
            return att.value_without_bias(&self.params, message);
        }
        let (c, cb) = self.module(hop).c?;
        let (c, cb) = (self.params.get(c), self.params.get(cb));
        if cfg.module == ModuleKind::Lstm {
            if message.len() != c.ncols() {
                return None;
            }
            let h = Mat::from_column_slice(message.len(), 1, message);
            return Some((c * h).as_slice().to_vec());
        }
        if message.len() != cb.nrows() {
            return None;
        }
        Some(
            message
                .iter()
                .zip(cb.as_slice())
                .map(|(m, b)| m - b)
                .collect(),
        )
    }

    fn act(&self, g: &mut Graph, x: Var) -> Var {
        match self.spec.cfg.nonlin {
            Nonlin::Tanh => g.tanh(x),
            Nonlin::Relu => g.relu(x),
        }
    }

    fn module(&self, hop: usize) -> &HopParams {
        &self.hops[hop.min(self.hops.len() - 1)]
    }

    /// Encoder term E x + b_E as an embedding bag (the fully-connected baseline offsets each
    /// slot's words into its own block of the table).
    fn encode(&self, g: &mut Graph, b: &StepBatch, idx_buf: &mut Vec<u32>) -> Var {
        let enc = g.param(self.enc.0);
        let enc_b = self.enc.1.map(|p| g.param(p));
        if self.spec.cfg.kind == ModelKind::FullyConnected {
            let v = self.spec.task.input_dim as u32;
            idx_buf.clear();
            for j in 0..b.n() {
                let off = b.slots[j] * v;
                idx_buf.extend(
                    b.idx[b.offsets[j] as usize..b.offsets[j + 1] as usize]
                        .iter()
                        .map(|&k| k + off),
                );
            }
            g.embed_bag(enc, enc_b, b.offsets, idx_buf)
        } else {
            g.embed_bag(enc, enc_b, b.offsets, b.idx)
        }
    }

    /// The fully-connected baseline's T h over each episode's concatenated slots.
    fn full_t(&self, g: &mut Graph, t: ParamId, h: Var, episodes: usize) -> Var {
        let (d, n) = g.value(h).shape();
        let jd = d * self.spec.task.n_slots;
        assert_eq!(
            n,
            episodes * self.spec.task.n_slots,
            "fully-connected: every slot must be present"
        );
        let hh = g.reshape(h, jd, episodes);
        let tp = g.param(t);
        let th = g.linear(hh, tp, None);
        let rows = g.value(th).nrows() / self.spec.task.n_slots;
        g.reshape(th, rows, n)
    }

    /// What an agent hears from the others, as a term of its pre-activation (None for models
    /// without continuous communication). CommNet: the mean over its neighbours in `b.graph` of
    /// the message C h + b_C, formed on the sender side (MLP/RNN: the bias vanishes without
    /// neighbours); the LSTM's C mean(h) + b_C, formed after the mean (the bias is always
    /// there, original-code §4.2), is [`Graph::hear_linear`] in `step`. Fully-connected: T applied to
    /// the episode's concatenated state.
    /// `pre` plus what this hop hears from the others' `h` (nothing for the independent model).
    /// `pre` may be consumed (its buffer reused): the caller reads only the result.
    #[allow(clippy::too_many_arguments)]
    fn hear(
        &self,
        g: &mut Graph,
        m: &HopParams,
        h: Var,
        b: &StepBatch,
        messages: &mut Vec<Var>,
        reads: &mut Vec<Var>,
        pre: Var,
    ) -> Var {
        if let Some(att) = &m.att {
            return self.hear_attention(g, att, h, b, (messages, reads), pre);
        }
        if let Some((c, cb)) = m.c {
            let (c, cb) = (g.param(c), g.param(cb));
            debug_assert!(
                self.spec.cfg.module != ModuleKind::Lstm,
                "the LSTM hears in `step`"
            );
            let msg = g.linear(h, c, Some(cb));
            messages.push(msg);
            let heard = g.comm(msg, b.graph);
            return g.add(pre, heard);
        }
        match m.t {
            Some(t) => {
                let heard = self.full_t(g, t, h, b.episodes);
                g.add(pre, heard)
            }
            None => pre,
        }
    }

    /// Bag of the distinct words heard by each receiver (the OR of Eq. 5).
    fn heard_words(graph: &CommGraph, words: &[u32], offsets: &mut Vec<u32>, idx: &mut Vec<u32>) {
        offsets.clear();
        idx.clear();
        offsets.push(0);
        for r in 0..graph.n_receivers() {
            let start = idx.len();
            for e in graph.offsets()[r] as usize..graph.offsets()[r + 1] as usize {
                let w = words[graph.senders()[e] as usize];
                if !idx[start..].contains(&w) {
                    idx.push(w);
                }
            }
            offsets.push(idx.len() as u32);
        }
    }

    fn sample_words(
        &self,
        g: &mut Graph,
        h: Var,
        scratch: &mut Scratch,
        sample: &mut dyn FnMut(usize, &[f32]) -> u32,
    ) -> WordChoice {
        let (_, out_w, out_b) = self.talk.expect("discrete model has talk parameters");
        let (w, b) = (g.param(out_w), g.param(out_b));
        let logits = g.linear(h, w, Some(b));
        let lp = g.log_softmax(logits);
        let m = g.value(lp);
        let k = m.nrows();
        let mut words = scratch.word_vecs.pop().unwrap_or_default();
        words.clear();
        words.extend((0..m.ncols()).map(|j| sample(j, &m.as_slice()[j * k..(j + 1) * k])));
        WordChoice {
            log_probs: lp,
            words,
        }
    }

    fn talk_term(
        &self,
        g: &mut Graph,
        graph: &CommGraph,
        words: &[u32],
        scratch: &mut Scratch,
    ) -> Var {
        let (inp, _, _) = self.talk.expect("discrete model has talk parameters");
        Self::heard_words(
            graph,
            words,
            &mut scratch.word_offsets,
            &mut scratch.word_idx,
        );
        let t = g.param(inp);
        g.embed_bag(t, None, &scratch.word_offsets, &scratch.word_idx)
    }

    /// One environment step. `carry` is the previous step's state (recurrent modules), `prev_words`
    /// the words sent at the previous step (recurrent discrete baseline). `sample(column, log_probs)`
    /// draws a discrete word for a column; it is only called by the discrete baseline.
    pub fn step(
        &self,
        g: &mut Graph,
        b: &StepBatch,
        carry: Carry,
        prev_words: Option<&[u32]>,
        scratch: &mut Scratch,
        sample: &mut dyn FnMut(usize, &[f32]) -> u32,
    ) -> StepOutput {
        let cfg = &self.spec.cfg;
        let n = b.n();
        let d = cfg.hidden;
        // Output vectors come from the scratch pool (handed back by `Scratch::recycle`), so a
        // step allocates nothing once the pool is warm.
        let mut messages = std::mem::take(&mut scratch.messages);
        messages.clear();
        let mut words = std::mem::take(&mut scratch.words);
        words.clear();
        let mut reads = std::mem::take(&mut scratch.reads);
        reads.clear();
        let mut out_carry = Carry::default();
        let h = match (cfg.module, cfg.mlp_cell) {
            (ModuleKind::Mlp, MlpCell::Deep { .. }) => {
                self.deep_forward(g, b, &mut messages, scratch)
            }
            (ModuleKind::Mlp, MlpCell::Linear) => {
                let ex = self.encode(g, b, &mut scratch.idx);
                let mut h: Option<Var> = None;
                for hop in 0..cfg.hops {
                    let m = self.module(hop);
                    let (w, wb) = m.w.expect("linear cell has W");
                    let wb = g.param(wb);
                    let mut pre = match h {
                        // The first pass sees h = 0 and no communication: sigma(E x + b_E + b_W).
                        None => g.add_bias(ex, wb),
                        Some(h) => {
                            let w = g.param(w);
                            // E x + W h + b_W in one node (the add fused into the product).
                            let mut pre = g.linear_acc(h, w, Some(wb), ex);
                            pre = self.hear(g, m, h, b, &mut messages, &mut reads, pre);
                            if let Some(prev) = words.last() {
                                let prev: &WordChoice = prev;
                                let ws = prev.words.clone();
                                let heard = self.talk_term(g, b.graph, &ws, scratch);
                                pre = g.add(pre, heard);
                            }
                            pre
                        }
                    };
                    pre = self.act(g, pre);
                    h = Some(pre);
                    if self.talk.is_some() && hop + 1 < cfg.hops {
                        words.push(self.sample_words(g, pre, scratch, sample));
                    }
                }
                h.expect("hops >= 1")
            }
            (ModuleKind::Rnn, _) | (ModuleKind::Lstm, _) => {
                let lstm = cfg.module == ModuleKind::Lstm;
                let ex = self.encode(g, b, &mut scratch.idx);
                let mut h = carry.h.unwrap_or_else(|| g.constant(d, n, cfg.init_hidden));
                let mut c_state = carry.c;
                let m = self.module(0);
                let (w, wb) = m.w.expect("recurrent cell has W");
                let (w, wb) = (g.param(w), g.param(wb));
                // Each round hears the others' current state and passes the cell once more
                // (one round: the paper's step).
                for round in 0..cfg.comm_rounds {
                    // ex is read by the last round only, so that round's products go into its
                    // buffer.
                    let last = round + 1 == cfg.comm_rounds;
                    let mut pre = match m.c {
                        // The LSTM's C acts after the mean (original-code §4.2): E x + W h + C
                        // mean(h) in one op, one product per column on the broadcast graph.
                        Some((c, cb)) if lstm => {
                            messages.push(h);
                            let (c, cb) = (g.param(c), g.param(cb));
                            g.hear_linear(h, w, c, Some(wb), Some(cb), ex, b.graph)
                        }
                        _ => {
                            let pre = if last {
                                g.linear_acc_into(h, w, Some(wb), ex)
                            } else {
                                g.linear_acc(h, w, Some(wb), ex)
                            };
                            self.hear(g, m, h, b, &mut messages, &mut reads, pre)
                        }
                    };
                    if let Some(pw) = prev_words {
                        let heard = self.talk_term(g, b.graph, pw, scratch);
                        pre = g.add(pre, heard);
                    }
                    h = if lstm {
                        let c_prev = c_state.unwrap_or_else(|| g.constant(d, n, cfg.init_hidden));
                        // The LSTM's own nonlinearity: h = sigma(c) * o with sigma = tanh.
                        let (h, c) = g.lstm(pre, c_prev);
                        c_state = Some(c);
                        h
                    } else {
                        self.act(g, pre)
                    };
                }
                out_carry.h = Some(h);
                out_carry.c = c_state.filter(|_| lstm);
                if self.talk.is_some() {
                    words.push(self.sample_words(g, h, scratch, sample));
                }
                h
            }
        };
        let mut log_probs = std::mem::take(&mut scratch.log_probs);
        log_probs.clear();
        for &(w, bb) in &self.heads {
            let (w, bb) = (g.param(w), g.param(bb));
            let logits = g.linear(h, w, Some(bb));
            log_probs.push(g.log_softmax(logits));
        }
        let (bw, bb) = (g.param(self.baseline.0), g.param(self.baseline.1));
        let baseline = g.linear(h, bw, Some(bb));
        // The gate's two actions (closed, open), drawn by the caller like an action head.
        let gate = self.gate.map(|(gw, gb)| {
            let (gw, gb) = (g.param(gw), g.param(gb));
            let z = g.linear(h, gw, Some(gb));
            g.log_softmax(z)
        });
        StepOutput {
            log_probs,
            baseline,
            hidden: h,
            messages,
            words,
            carry: out_carry,
            gate,
            attention: reads,
        }
    }

    /// The lever model's deep cell (original-code §4.6): state [h0, h, c] with h = c = 0 at the start,
    /// f^i a ReLU net on the concatenation, c the raw mean of the others' h between passes.
    fn deep_forward(
        &self,
        g: &mut Graph,
        b: &StepBatch,
        messages: &mut Vec<Var>,
        scratch: &mut Scratch,
    ) -> Var {
        let cfg = &self.spec.cfg;
        let n = b.n();
        let d = cfg.hidden;
        let h0 = self.encode(g, b, &mut scratch.idx);
        let mut h = g.zeros(d, n);
        let mut c = h;
        for hop in 0..cfg.hops {
            let m = self.module(hop);
            let mut x = g.concat(&[h0, h, c]);
            for (l, &(w, bb)) in m.deep.iter().enumerate() {
                let (w, bb) = (g.param(w), g.param(bb));
                x = g.linear(x, w, Some(bb));
                if l + 1 < m.deep.len() {
                    x = g.relu(x);
                }
            }
            h = x;
            if hop + 1 < cfg.hops && cfg.kind == ModelKind::CommNet {
                messages.push(h);
                c = g.comm(h, b.graph);
            }
        }
        h
    }
}

/// Reusable buffers of a forward pass (one per thread).
#[derive(Default)]
pub struct Scratch {
    idx: Vec<u32>,
    word_offsets: Vec<u32>,
    word_idx: Vec<u32>,
    log_probs: Vec<Var>,
    messages: Vec<Var>,
    reads: Vec<Var>,
    words: Vec<WordChoice>,
    word_vecs: Vec<Vec<u32>>,
}

impl Scratch {
    /// Hand a step's output vectors back for reuse by the next step.
    pub fn recycle(&mut self, out: StepOutput) {
        self.log_probs = out.log_probs;
        self.messages = out.messages;
        self.reads = out.attention;
        let mut words = out.words;
        for w in words.drain(..) {
            self.word_vecs.push(w.words);
        }
        self.words = words;
    }
}

/// Copy a matrix column (one agent's vector) out of a value, for recording.
pub fn column(m: &Mat, j: usize) -> &[f32] {
    let r = m.nrows();
    &m.as_slice()[j * r..(j + 1) * r]
}
