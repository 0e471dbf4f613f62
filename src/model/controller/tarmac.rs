//! Targeted attention as CommNet's communication step (docs/beyond-comm.md): every agent
//! sends a key and a value made from its state, every receiver forms a query from its own and
//! reads the attention-weighted sum of the values of itself and the agents it hears.
//!
//! In the controller's terms the mean term `C mean_j(h_j)` of Eq. (2) becomes `C_a attend(q,
//! k, v)`, with `q = W_q h + b_q`, `k = W_k h + b_k`, `v = W_v h + b_v` and `C_a` mapping
//! the read back into the module's pre-activation; the rest of the step (encoder skip term,
//! W h, the cell) is the paper's.

use super::Controller;
use crate::model::StepBatch;
use crate::nn::{Graph, ParamId, Params, Var};

/// The controller's initialiser: `add(params, name, rows, cols, fan_in, lookup_table)`.
pub(super) type AddParam<'a> =
    dyn FnMut(&mut Params, &str, usize, usize, usize, bool) -> ParamId + 'a;

/// Parameter ids of one module's attention: the query, key and value layers (weight, bias)
/// and the read-out `C_a` (no bias: W's bias already sits in the pre-activation).
#[derive(Clone, Debug)]
pub(super) struct AttParams {
    q: (ParamId, ParamId),
    k: (ParamId, ParamId),
    v: (ParamId, ParamId),
    c: ParamId,
}

impl AttParams {
    /// Add module `k`'s attention parameters through the controller's initialiser `add`;
    /// `out` is the pre-activation's height (4 d for the LSTM).
    pub(super) fn new(
        p: &mut Params,
        add: &mut AddParam<'_>,
        k: usize,
        (d, out): (usize, usize),
        (key, value): (usize, usize),
    ) -> Self {
        Self {
            q: (
                add(p, &format!("att_q{k}"), key, d, d, false),
                add(p, &format!("att_q{k}_b"), key, 1, d, false),
            ),
            k: (
                add(p, &format!("att_k{k}"), key, d, d, false),
                add(p, &format!("att_k{k}_b"), key, 1, d, false),
            ),
            v: (
                add(p, &format!("att_v{k}"), value, d, d, false),
                add(p, &format!("att_v{k}_b"), value, 1, d, false),
            ),
            c: add(p, &format!("att_c{k}"), out, value, value, false),
        }
    }
}

impl AttParams {
    /// A recorded value v = W_v h + b_v without the bias every sender adds alike (`None` if
    /// `message` is not a value of this module).
    pub(super) fn value_without_bias(&self, params: &Params, message: &[f32]) -> Option<Vec<f32>> {
        let b = params.get(self.v.1);
        (message.len() == b.nrows()).then(|| {
            message
                .iter()
                .zip(b.as_slice())
                .map(|(m, b)| m - b)
                .collect()
        })
    }
}

impl Controller {
    /// `pre + C_a attend(W_q h + b_q, W_k h + b_k, W_v h + b_v)` over `b.graph` (the others
    /// this column hears, itself added by the op); the values are what the step records as its
    /// messages, the read (whose node holds the weights) goes to `reads`. `pre` is consumed.
    pub(super) fn hear_attention(
        &self,
        g: &mut Graph,
        att: &AttParams,
        h: Var,
        b: &StepBatch,
        (messages, reads): (&mut Vec<Var>, &mut Vec<Var>),
        pre: Var,
    ) -> Var {
        let layer = |g: &mut Graph, (w, wb): (ParamId, ParamId)| {
            let (w, wb) = (g.param(w), g.param(wb));
            g.linear(h, w, Some(wb))
        };
        let q = layer(g, att.q);
        let k = layer(g, att.k);
        let v = layer(g, att.v);
        messages.push(v);
        let read = g.attend(q, k, v, b.graph);
        reads.push(read);
        let c = g.param(att.c);
        g.linear_acc_into(read, c, None, pre)
    }
}
