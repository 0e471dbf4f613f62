//! The LSTM cell (original-code §4.1) as three nodes with one forward sweep and one backward sweep; the
//! elementwise loops themselves are in `lstm_cell`.

use super::Var;
use super::graph::{Graph, val};
use super::op::{Node, Op};
use super::sink::Sink;
use crate::nn::lstm_cell;
use crate::nn::tensor::Mat;

impl<'a> Graph<'a> {
    /// One LSTM cell (original-code §4.1) from the 4d x N pre-activation, blocks in the original code's
    /// order [forget, input, output, candidate], and the previous cell state: returns (h, c) with
    /// c = f * c_prev + i * g and h = tanh(c) * o, where f, i, o are sigmoids and g a tanh.
    ///
    /// It is three nodes (gate activations, c, h) built back to back, but one backward sweep
    /// (`lstm_cell::cell_backward`): the backward sweep skips h's node and c's node reads dh
    /// from it, adds h's share to dc and forms the whole pre-activation gradient, all four
    /// blocks, and dc_prev. That saves zeroing and re-reading the 4d x N gate gradient (about a
    /// fifth of an LSTM step) and re-reading each column's activations in three loops. The
    /// forward is one sweep as well (`lstm_cell::step_forward`: each column's gates, c and h
    /// while its gates are in L1), and when `pre` is a layer's output read by nothing else, the
    /// gates are written over it: `pre` is then consumed (reading it later panics, as for
    /// [`Self::linear_acc_into`]'s base). The gate node never receives a gradient, so it is not
    /// exposed.
    pub fn lstm(&mut self, pre: Var, c_prev: Var) -> (Var, Var) {
        let (r, n) = self.shape(pre);
        assert_eq!(r % 4, 0, "lstm: pre-activation rows must be 4d");
        let d = r / 4;
        assert_eq!(self.shape(c_prev), (d, n), "lstm: c_prev shape");
        // Three nodes (gates, c, h; h right after c, see `lstm_partner`), one forward sweep.
        let ng = self.needs(pre);
        let (gates, mut gv) = self.push(Op::LstmGates(pre), r, n, ng);
        // A pre-activation read by the gates alone, of an op whose backward does not read its
        // own value (as for `linear_acc_into`), is not needed once the gates are formed: they
        // are written over it, column by column, while it is in L1 (`pre` is then consumed).
        let t = &mut *self.tape;
        let in_place = t.uses[pre.index()] == 1
            && matches!(
                t.nodes[pre.index()].op,
                Op::Linear { .. } | Op::EmbedBag { .. } | Op::HearLinear(_)
            );
        if in_place {
            std::mem::swap(&mut gv, &mut t.values[pre.index()]);
            t.consumed[pre.index()] = true;
        }
        let (tanh, mut tv) = self.push(Op::LstmTanh, d, n, false);
        let ng = self.needs(gates) || self.needs(c_prev);
        let (c, mut cv) = self.push(
            Op::LstmCell {
                gates,
                c_prev,
                tanh,
            },
            d,
            n,
            ng,
        );
        let ng = self.needs(gates) || self.needs(c);
        let (h, mut hv) = self.push(Op::LstmHidden { gates, c }, d, n, ng);
        let (nodes, values, params) = self.vals();
        let (pv, cpv) = (
            if in_place {
                &[][..]
            } else {
                val(nodes, values, params, pre).as_slice()
            },
            val(nodes, values, params, c_prev).as_slice(),
        );
        lstm_cell::step_forward(
            d,
            pv,
            cpv,
            gv.as_mut_slice(),
            cv.as_mut_slice(),
            tv.as_mut_slice(),
            hv.as_mut_slice(),
        );
        self.finish(gates, gv);
        self.finish(tanh, tv);
        self.finish(c, cv);
        self.finish(h, hv);
        (h, c)
    }
}

/// The cell node whose backward also does this one's, when node `i` is an LSTM hidden state
/// (built right after its cell by [`Graph::lstm`]).
pub(super) fn lstm_partner(nodes: &[Node], i: usize) -> Option<usize> {
    match nodes.get(i)?.op {
        Op::LstmHidden { c, .. } if c.index() + 1 == i => Some(c.index()),
        _ => None,
    }
}

/// The whole step's backward (see [`Graph::lstm`]): `g` is the dc that later steps sent
/// (when any did: `init[me]`), the h node right after this one holds dh, untouched by its own
/// visit, and one sweep forms dc, the pre-activation's gradient (all four gate blocks) and
/// dc_prev. `tmp` is scratch.
#[inline(always)]
pub(super) fn cell_backward(
    sink: &mut Sink<'_>,
    g: &Mat,
    gates: Var,
    c_prev: Var,
    tanh: Var,
    tmp: &mut Vec<f32>,
) {
    let (node, rec, y, gs) = (sink.node(), sink.rec, sink.y(), g.as_slice());
    let d = node.rows;
    let Op::LstmGates(pre) = rec.nodes[gates.index()].op else {
        unreachable!("lstm cell without its gate node")
    };
    let gv = rec.val(gates).as_slice();
    let cv = rec.val(c_prev).as_slice();
    let me = sink.self_index;
    let dcn = if sink.init[me] { gs } else { &[][..] };
    let dh = if lstm_partner(rec.nodes, me + 1) == Some(me) && sink.init[me + 1] {
        Some(std::mem::take(&mut sink.grads[me + 1]))
    } else {
        None
    };
    let dhs = match &dh {
        Some(m) => m.as_slice(),
        None => {
            tmp.clear();
            tmp.resize(y.len(), 0.0);
            &tmp[..]
        }
    };
    // `get` lends one buffer at a time: the pre-activation's is moved out meanwhile.
    let mut quiet = std::mem::take(&mut sink.quiet.1);
    let mut dp = sink.take(pre);
    // (No pre-activation gradient wanted but one for c_prev: a throwaway buffer, never
    // the case in training, where both come from parameters.)
    let (mut no_dp, mut no_dcp) = (Vec::new(), [0f32; 0]);
    let (dps, first_dp) = match &mut dp {
        Some((m, first)) => (m.as_mut_slice(), *first),
        None => {
            no_dp.resize(4 * y.len(), 0.0);
            (&mut no_dp[..], true)
        }
    };
    let (dcp, first_dcp) = match sink.get(c_prev) {
        Some((m, first)) => (m.as_mut_slice(), first),
        None => (&mut no_dcp[..], false),
    };
    let ts = rec.val(tanh).as_slice();
    quiet.resize(node.cols, false);
    let q = &mut quiet[..];
    lstm_cell::cell_backward(d, gv, cv, ts, dcn, dhs, dps, first_dp, dcp, first_dcp, q);
    sink.quiet.1 = quiet;
    // Only a fresh gradient is exactly what this sweep wrote.
    sink.quiet.0 = if dp.is_some() && first_dp {
        pre.index() as u32
    } else {
        u32::MAX
    };
    if let Some((m, _)) = dp {
        sink.restore(pre, m);
    }
    if let Some(dh) = dh {
        sink.grads[me + 1] = dh;
    }
}
