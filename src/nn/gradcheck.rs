//! Every op's gradient against central finite differences.
//!
//! Each case builds a small graph whose inputs are all parameters (so the gradient with respect
//! to every operand is checked), reduces the op's output to a scalar with fixed random weights,
//! and compares the tape's gradient with (L(p + e) - L(p - e)) / 2e for every scalar of every
//! parameter.

use super::*;
use rand::SeedableRng;
use rand::rngs::SmallRng;

fn weights(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Reduce `out` to a scalar with fixed weights.
fn reduce(g: &mut Graph, out: Var) -> Var {
    let n = g.value(out).len();
    let w = weights(n, 99);
    g.weighted_sum(out, &w)
}

pub(in crate::nn) fn check(name: &str, mut params: Params, build: impl Fn(&mut Graph) -> Var) {
    let mut tape = Tape::new();
    let analytic: Vec<Mat> = {
        let mut g = tape.graph(&params);
        let out = build(&mut g);
        let loss = reduce(&mut g, out);
        g.backward(loss);
        tape.param_grads().to_vec()
    };
    let loss_at = |params: &Params, tape: &mut Tape| {
        let mut g = tape.graph(params);
        let out = build(&mut g);
        let l = reduce(&mut g, out);
        g.value(l)[(0, 0)] as f64
    };
    let eps = 1e-2f32;
    let mut worst = 0.0f64;
    for (p, grad) in analytic.iter().enumerate() {
        for k in 0..params.values()[p].len() {
            let orig = params.values()[p].as_slice()[k];
            params.values_mut()[p].as_mut_slice()[k] = orig + eps;
            let lp = loss_at(&params, &mut tape);
            params.values_mut()[p].as_mut_slice()[k] = orig - eps;
            let lm = loss_at(&params, &mut tape);
            params.values_mut()[p].as_mut_slice()[k] = orig;
            let numeric = (lp - lm) / (2.0 * eps as f64);
            let a = grad.as_slice()[k] as f64;
            let err = (a - numeric).abs() / (1.0 + a.abs().max(numeric.abs()));
            worst = worst.max(err);
            assert!(
                err < 5e-3,
                "{name}: param {} [{k}]: analytic {a} vs numeric {numeric}",
                params.names()[p]
            );
        }
    }
    assert!(worst.is_finite());
}

pub(in crate::nn) fn rand_params(shapes: &[(&str, usize, usize)], seed: u64) -> Params {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut p = Params::new();
    for &(n, r, c) in shapes {
        p.add_normal(n, r, c, 0.7, &mut rng);
    }
    p
}

#[test]
fn grad_linear() {
    let p = rand_params(&[("x", 4, 5), ("w", 3, 4), ("b", 3, 1)], 1);
    check("linear", p, |g| {
        let (x, w, b) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
        );
        g.linear(x, w, Some(b))
    });
}

/// `base + W x + b` in one node: the base gets the output gradient (its buffer is handed over,
/// so it runs last), including when the base is also the layer's input.
#[test]
fn grad_linear_acc() {
    let p = rand_params(&[("x", 4, 5), ("w", 3, 4), ("b", 3, 1), ("c", 3, 5)], 3);
    check("linear_acc", p, |g| {
        let (x, w, b, c) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
            g.param(ParamId(3)),
        );
        let base = g.tanh(c);
        let y = g.linear_acc(x, w, Some(b), base);
        g.mul(y, base)
    });
    let p = rand_params(&[("x", 3, 4), ("w", 3, 3)], 4);
    check("linear_acc-base-is-input", p, |g| {
        let (x, w) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let h = g.tanh(x);
        g.linear_acc(h, w, None, h)
    });
}

#[test]
fn grad_linear_without_bias_and_tiny_dims() {
    let p = rand_params(&[("x", 1, 2), ("w", 2, 1)], 2);
    check("linear-tiny", p, |g| {
        let (x, w) = (g.param(ParamId(0)), g.param(ParamId(1)));
        g.linear(x, w, None)
    });
}

#[test]
fn grad_embed_bag() {
    let p = rand_params(&[("table", 3, 6), ("bias", 3, 1)], 3);
    check("embed_bag", p, |g| {
        let (t, b) = (g.param(ParamId(0)), g.param(ParamId(1)));
        // Four agents: words {0, 2}, {}, {5, 5, 1} (a repeated index counts twice), {3}.
        g.embed_bag(t, Some(b), &[0, 2, 2, 5, 6], &[0, 2, 5, 5, 1, 3])
    });
}

#[test]
fn grad_elementwise() {
    let p = rand_params(&[("a", 3, 4), ("b", 3, 4), ("bias", 3, 1)], 4);
    check("add/mul/scale/bias", p, |g| {
        let (a, b, bias) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
        );
        let s = g.add(a, b);
        let m = g.mul(s, a);
        let sq = g.mul(b, b);
        let m = g.add(m, sq);
        let m = g.scale(m, 0.7);
        g.add_bias(m, bias)
    });
}

#[test]
fn grad_activations() {
    let p = rand_params(&[("a", 4, 5)], 5);
    check("tanh", p.clone(), |g| {
        let a = g.param(ParamId(0));
        g.tanh(a)
    });
    check("sigmoid", p.clone(), |g| {
        let a = g.param(ParamId(0));
        g.sigmoid(a)
    });
    // Keep ReLU's inputs away from its kink, where finite differences are meaningless.
    let mut p = p;
    p.values_mut()[0]
        .iter_mut()
        .for_each(|v| *v = v.signum() * (v.abs() + 0.1));
    check("relu", p, |g| {
        let a = g.param(ParamId(0));
        g.relu(a)
    });
}

#[test]
fn grad_concat_slice_reshape() {
    let p = rand_params(&[("a", 2, 3), ("b", 3, 3)], 6);
    check("concat/slice/reshape", p, |g| {
        let (a, b) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let c = g.concat(&[a, b, a]);
        let s = g.slice_rows(c, 1, 3);
        let t = g.tanh(s);
        let r = g.reshape(t, 9, 1);
        let r2 = g.reshape(c, 21, 1);
        let r3 = g.slice_rows(r2, 5, 9);
        g.add(r, r3)
    });
}

#[test]
fn grad_comm_mean_broadcast_and_local() {
    let p = rand_params(&[("h", 3, 7)], 7);
    // Two episodes: columns 0..4 and 4..7; agent 2 is dead.
    let alive = [true, true, false, true, true, true, true];
    let mut graph = CommGraph::default();
    graph.broadcast(&[0..4, 4..7], &alive);
    check("comm broadcast", p.clone(), |g| {
        let h = g.param(ParamId(0));
        g.comm(h, &graph)
    });
    let mut local = CommGraph::default();
    local.clear();
    for r in 0..7 {
        for s in 0..7 {
            if s != r && (s as i32 - r as i32).abs() <= 2 {
                local.push_sender(s, 0.0);
            }
        }
        local.finish_receiver(true);
    }
    check("comm local", p, |g| {
        let h = g.param(ParamId(0));
        g.comm(h, &local)
    });
}

#[test]
fn grad_lstm_cell() {
    let p = rand_params(&[("pre", 8, 3), ("c_prev", 2, 3)], 8);
    check("lstm", p.clone(), |g| {
        let (pre, c0) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let (h, c) = g.lstm(pre, c0);
        g.concat(&[h, c])
    });
    // Only c used: the h node gets no gradient and the cell must do without it.
    check("lstm, c only", p.clone(), |g| {
        let (pre, c0) = (g.param(ParamId(0)), g.param(ParamId(1)));
        g.lstm(pre, c0).1
    });
    check("lstm, h only", p.clone(), |g| {
        let (pre, c0) = (g.param(ParamId(0)), g.param(ParamId(1)));
        g.lstm(pre, c0).0
    });
    // The pre-activation a constant: only c_prev takes a gradient (the cell's throwaway path).
    let pre_fixed = rand_params(&[("pre", 8, 3)], 81).get(ParamId(0)).clone();
    check("lstm, c_prev only", p.clone(), |g| {
        let (pre, c0) = (g.input(&pre_fixed), g.param(ParamId(1)));
        let (h, c) = g.lstm(pre, c0);
        g.concat(&[h, c])
    });
    // Two steps: c_1 gets gradient from step 2's cell and from its own h.
    let p2 = rand_params(&[("pre", 8, 3), ("c_prev", 2, 3), ("pre2", 8, 3)], 18);
    check("lstm, two steps", p2, |g| {
        let (pre, c0, pre2) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
        );
        let (h1, c1) = g.lstm(pre, c0);
        let mix = g.concat(&[h1, h1, c1, h1]);
        let pre2 = g.add(pre2, mix);
        let (h2, c2) = g.lstm(pre2, c1);
        g.concat(&[h1, h2, c2])
    });
}

#[test]
fn grad_log_softmax_gather_losses() {
    let p = rand_params(&[("logits", 3, 4), ("v", 1, 4)], 9);
    check("log_softmax", p.clone(), |g| {
        let l = g.param(ParamId(0));
        g.log_softmax(l)
    });
    check("gather + sq_err + sum", p, |g| {
        let (l, v) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let lp = g.log_softmax(l);
        let a = g.gather(lp, &[2, 0, 1, 1]);
        let pg = g.weighted_sum(a, &[0.5, -1.0, 2.0, 0.1]);
        let be = g.sq_err(v, &[1.0, -0.5, 0.2, 0.0], &[1.0, 1.0, 0.0, 0.3]);
        let s = g.sum(v);
        let t = g.add(pg, be);
        g.add(t, s)
    });
}

#[test]
fn backward_from_a_mark_stops_there() {
    // x -> tanh -> (mark) -> scale: a backward from the mark leaves x's gradient untouched.
    let params = rand_params(&[("x", 2, 2)], 10);
    let mut tape = Tape::new();
    let mut g = tape.graph(&params);
    let x = g.param(ParamId(0));
    let t = g.tanh(x);
    let mark = g.mark();
    let s = g.sum(t);
    g.backward_from(&[s], mark);
    assert!(tape.param_grads()[0].iter().all(|&v| v == 0.0));
    let mut g = tape.graph(&params);
    let x = g.param(ParamId(0));
    let t = g.tanh(x);
    let s = g.sum(t);
    g.backward(s);
    assert!(tape.param_grads()[0].iter().all(|&v| v != 0.0));
}

#[test]
fn reused_tape_gives_identical_results_and_grads_accumulate() {
    let params = rand_params(&[("x", 3, 3), ("w", 3, 3)], 11);
    let mut tape = Tape::new();
    let run = |tape: &mut Tape| {
        let mut g = tape.graph(&params);
        let (x, w) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let y = g.linear(x, w, None);
        let y = g.tanh(y);
        let l = g.sum(y);
        g.backward(l);
        g.value(l)[(0, 0)]
    };
    let a = run(&mut tape);
    let g1 = tape.param_grads().to_vec();
    let b = run(&mut tape);
    assert_eq!(a, b);
    for (x, y) in tape.param_grads().iter().zip(&g1) {
        assert!(
            (x - y * 2.0).abs().max() < 1e-6,
            "second backward adds to the first"
        );
    }
    tape.zero_param_grads();
    run(&mut tape);
    assert_eq!(tape.param_grads(), &g1[..]);
}

/// Deferred parameter gradients equal the immediate ones: a recurrent chain with an embedding
/// bag and linear layers, backpropagated in overlapping truncated windows (as truncated BPTT
/// does), with and without deferral. The step is the LSTM's `E x + W h + C m` chain of
/// `linear_acc` nodes (where a node's deferred sum rides on its base's), plus an embedding read
/// twice (where it must not), and one window starts inside a step, below a ridden node but
/// above its base.
#[test]
fn deferred_param_grads_equal_immediate_ones() {
    let p = rand_params(
        &[
            ("table", 3, 6),
            ("w", 3, 3),
            ("b", 3, 1),
            ("head", 2, 3),
            ("c", 3, 3),
            ("table2", 3, 6),
        ],
        9,
    );
    let run = |defer: bool| {
        let mut tape = Tape::new();
        let mut g = tape.graph(&p);
        let (table, w, b, head, c, table2) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
            g.param(ParamId(3)),
            g.param(ParamId(4)),
            g.param(ParamId(5)),
        );
        let mut h = g.constant(3, 2, 0.1);
        let mut marks = Vec::new();
        let mut losses = Vec::new();
        for t in 0..6u32 {
            marks.push(g.mark());
            let offsets = [0u32, 2, 3];
            let idx = [t % 6, (t + 2) % 6, (t * 5 + 1) % 6];
            let ex = g.embed_bag(table, None, &offsets, &idx);
            let pre = g.linear_acc(h, w, Some(b), ex);
            let heard = g.scale(h, 0.5);
            let pre = g.linear_acc_into(heard, c, None, pre);
            // An embedding read twice, first by a node the backward pass reaches after the
            // linear_acc on it: that linear_acc may not ride.
            let ex2 = g.embed_bag(table2, None, &offsets, &idx);
            let early = g.scale(ex2, 0.3);
            let pre2 = g.linear_acc(h, c, None, ex2);
            let side = g.mul(early, pre2);
            h = g.tanh(pre);
            let h2 = g.add(h, side);
            let y = g.linear(h2, head, None);
            losses.push(reduce(&mut g, y));
        }
        g.set_defer_param_grads(defer);
        // Chunks of 2 steps from the end, each reaching 3 steps back; the last window starts
        // just above step 1's first embedding bag.
        for end in [6usize, 4, 2] {
            let lowest = if end == 4 {
                marks[1] + 1
            } else {
                marks[end.saturating_sub(3)]
            };
            g.backward_from(&losses[end - 2..end], lowest);
        }
        g.flush_param_grads();
        g.set_defer_param_grads(false);
        tape.param_grads().to_vec()
    };
    let (a, b) = (run(false), run(true));
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(x.amax() > 0.0, "param {i}: zero gradient");
        assert!(
            (x - y).amax() <= 1e-6 * (1.0 + x.amax()),
            "param {i}: {x} vs {y}"
        );
    }
}

/// `linear_acc_into` (the product written into the base's buffer) gives the same values and
/// gradients as `linear_acc`, bit for bit, on an embedding-bag base and a chained linear base;
/// a base that is not a linear layer or an embedding bag is copied, not taken.
#[test]
fn linear_acc_into_matches_linear_acc() {
    let p = rand_params(
        &[
            ("table", 3, 6),
            ("x", 4, 3),
            ("w", 3, 4),
            ("b", 3, 1),
            ("c", 3, 3),
        ],
        4,
    );
    let run = |into: bool| {
        let mut tape = Tape::new();
        let mut g = tape.graph(&p);
        let (table, x, w, b, c) = (
            g.param(ParamId(0)),
            g.param(ParamId(1)),
            g.param(ParamId(2)),
            g.param(ParamId(3)),
            g.param(ParamId(4)),
        );
        let ex = g.embed_bag(table, None, &[0, 2, 3, 5], &[0, 4, 1, 2, 5]);
        let acc = |g: &mut Graph, x, w, b, base| {
            if into {
                g.linear_acc_into(x, w, b, base)
            } else {
                g.linear_acc(x, w, b, base)
            }
        };
        let pre = acc(&mut g, x, w, Some(b), ex);
        let t = g.tanh(pre);
        let pre2 = acc(&mut g, t, c, None, pre);
        // A tanh base is copied: its backward reads its own value.
        let out = acc(&mut g, t, c, None, t);
        let both = g.mul(out, pre2);
        let values = (g.value(pre2).clone(), g.value(both).clone());
        let loss = reduce(&mut g, both);
        g.backward(loss);
        (values, tape.param_grads().to_vec())
    };
    assert_eq!(run(true), run(false));
}

/// Reading a base after `linear_acc_into` took its buffer is caught when the reader is recorded.
#[test]
#[should_panic(expected = "read after linear_acc_into")]
fn reading_a_consumed_base_panics() {
    let p = rand_params(&[("table", 3, 6), ("x", 4, 2), ("w", 3, 4)], 5);
    let mut tape = Tape::new();
    let mut g = tape.graph(&p);
    let (table, x, w) = (
        g.param(ParamId(0)),
        g.param(ParamId(1)),
        g.param(ParamId(2)),
    );
    let ex = g.embed_bag(table, None, &[0, 1, 3], &[0, 4, 1]);
    let _pre = g.linear_acc_into(x, w, None, ex);
    g.tanh(ex);
}

/// A graph with three clique weights and both kinds of column without a clique: an episode of
/// four slots with one dead (weight 1/2), one of four alive (1/3), a lone alive agent, and an
/// episode of two (weight 1).
fn mixed_broadcast() -> CommGraph {
    let alive = [
        true, true, false, true, true, true, true, true, true, true, true,
    ];
    let mut graph = CommGraph::default();
    graph.broadcast(&[0..4, 4..8, 8..9, 9..11], &alive);
    graph
}

#[test]
fn grad_hear_linear_clique_and_local() {
    let p = rand_params(
        &[
            ("x", 3, 11),
            ("w", 5, 3),
            ("c", 5, 3),
            ("bw", 5, 1),
            ("bc", 5, 1),
            ("table", 5, 4),
            ("table_b", 5, 1),
        ],
        21,
    );
    let offsets: Vec<u32> = (0..=11).collect();
    let idx: Vec<u32> = (0..11).map(|j| j % 4).collect();
    let graph = mixed_broadcast();
    let mut local = CommGraph::default();
    local.clear();
    for r in 0..11 {
        for s in 0..11 {
            if s != r && (s as i32 - r as i32).abs() <= 2 {
                local.push_sender(s, 0.0);
            }
        }
        local.finish_receiver(true);
    }
    for (name, gr) in [
        ("hear_linear broadcast", &graph),
        ("hear_linear local", &local),
    ] {
        check(name, p.clone(), |g| {
            let v: Vec<Var> = (0..7).map(|i| g.param(ParamId(i))).collect();
            let ex = g.embed_bag(v[5], Some(v[6]), &offsets, &idx);
            g.hear_linear(v[0], v[1], v[2], Some(v[3]), Some(v[4]), ex, gr)
        });
    }
}

/// The parameters of a CommNet-LSTM-like step (original-code §4.2) of hidden size `d`: W, C, their
/// biases, a 5-word embedding table, a 2-row head and the table's bias (in that order).
fn lstm_hear_params(d: usize, seed: u64) -> Params {
    rand_params(
        &[
            ("w", 4 * d, d),
            ("c", 4 * d, d),
            ("bw", 4 * d, 1),
            ("bc", 4 * d, 1),
            ("table", 4 * d, 5),
            ("head", 2, d),
            ("table_b", 4 * d, 1),
        ],
        seed,
    )
}

/// One step t of that recurrence over `n` columns: the embedding bag of word (j + t) % 5 per
/// column, the pre-activation (by `hear_linear`, or by the two-product form it replaces when
/// not `fused`), the LSTM, and a masked loss on the head (columns where `quiet(j)` get none).
/// Returns the pre-activation's value (read before the LSTM consumes it), h, c and the loss.
#[allow(clippy::too_many_arguments)]
fn lstm_hear_step(
    g: &mut Graph,
    v: &[Var],
    graph: &CommGraph,
    n: usize,
    t: u32,
    (h, c): (Var, Var),
    fused: bool,
    quiet: impl Fn(usize) -> bool,
) -> (Mat, Var, Var, Var) {
    let offsets: Vec<u32> = (0..=n as u32).collect();
    let idx: Vec<u32> = (0..n as u32).map(|j| (j + t) % 5).collect();
    let ex = g.embed_bag(v[4], Some(v[6]), &offsets, &idx);
    let pre = if fused {
        g.hear_linear(h, v[0], v[1], Some(v[2]), Some(v[3]), ex, graph)
    } else {
        let pre = g.linear_acc_into(h, v[0], Some(v[2]), ex);
        let heard = g.comm(h, graph);
        g.linear_acc_into(heard, v[1], Some(v[3]), pre)
    };
    let value = g.value(pre).clone();
    let (h, c) = g.lstm(pre, c);
    let y = g.linear(h, v[5], None);
    let mask = g.input(&Mat::from_fn(2, n, |_, j| if quiet(j) { 0.0 } else { 1.0 }));
    let y = g.mul(y, mask);
    let loss = reduce(g, y);
    (value, h, c, loss)
}

/// `hear_linear` against the two-product form it replaces (`linear_acc_into`, `comm`,
/// `linear_acc_into`), in an LSTM-like recurrence with truncated, overlapping backward passes
/// and deferred weight gradients (original-code §5.3): the same values and gradients up to float
/// rounding, the same with deferral as without.
#[test]
fn hear_linear_matches_the_two_product_form() {
    let d = 3;
    let p = lstm_hear_params(d, 5);
    let graph = mixed_broadcast();
    let n = 11;
    let run = |fused: bool, defer: bool| {
        let mut tape = Tape::new();
        let mut g = tape.graph(&p);
        let v: Vec<Var> = (0..7).map(|i| g.param(ParamId(i))).collect();
        let (mut h, mut c) = (g.constant(d, n, 0.1), g.constant(d, n, 0.1));
        let (mut marks, mut losses, mut values) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..6u32 {
            marks.push(g.mark());
            // The dead column 2 and the lone column 8 carry no loss from step 2 on, like parked
            // slots: whole stretches of their columns get no gradient in some passes.
            let quiet = |j: usize| t >= 2 && (j == 2 || j == 8);
            let (value, loss);
            (value, h, c, loss) = lstm_hear_step(&mut g, &v, &graph, n, t, (h, c), fused, quiet);
            values.push(value);
            losses.push(loss);
        }
        g.set_defer_param_grads(defer);
        for end in [6usize, 4, 2] {
            g.backward_from(&losses[end - 2..end], marks[end.saturating_sub(3)]);
        }
        g.flush_param_grads();
        g.set_defer_param_grads(false);
        (values, tape.param_grads().to_vec())
    };
    let (want_v, want_g) = run(false, false);
    for (fused, defer) in [(true, false), (true, true), (false, true)] {
        let (got_v, got_g) = run(fused, defer);
        for (a, b) in want_v.iter().zip(&got_v) {
            assert!(
                (a - b).amax() <= 1e-5 * (1.0 + a.amax()),
                "values {a} vs {b}"
            );
        }
        for (i, (a, b)) in want_g.iter().zip(&got_g).enumerate() {
            assert!(a.amax() > 0.0, "param {i}: zero gradient");
            assert!(
                (a - b).amax() <= 1e-5 * (1.0 + a.amax()),
                "fused {fused} defer {defer}, param {i}: {a} vs {b}"
            );
        }
    }
}

/// `backward_passes` (every truncated-BPTT pass in one sweep down the tape, each with its own
/// gradients) against the same passes run one after another by `backward_from`: the same
/// parameter gradients, bit for bit with deferred weights (as truncated BPTT runs), up to
/// rounding without (immediate sums are reordered), over windows where up to
/// four passes overlap, and again on a reused tape (its pooled gradient buffers hold the last
/// update's gradients, which unit tests poison on first write anyway).
#[test]
fn backward_passes_equal_one_pass_after_another() {
    let d = 3;
    let p = lstm_hear_params(d, 12);
    let graph = mixed_broadcast();
    let n = 11;
    let steps = 9usize;
    let run = |tape: &mut Tape, sweep: bool, defer: bool, chunk: usize, window: usize| {
        tape.zero_param_grads();
        let mut g = tape.graph(&p);
        let v: Vec<Var> = (0..7).map(|i| g.param(ParamId(i))).collect();
        let (mut h, mut c) = (g.constant(d, n, 0.1), g.constant(d, n, 0.1));
        let (mut marks, mut losses) = (Vec::new(), Vec::new());
        for t in 0..steps as u32 {
            marks.push(g.mark());
            // The dead column 2 loses its loss from step 3 on, the lone column 8 has none
            // before step 5: overlapping passes then disagree on which columns are quiet, both
            // ways round.
            let quiet = |j: usize| (j == 2 && t >= 3) || (j == 8 && t < 5);
            let loss;
            (_, h, c, loss) = lstm_hear_step(&mut g, &v, &graph, n, t, (h, c), true, quiet);
            losses.push(loss);
        }
        g.set_defer_param_grads(defer);
        let mut passes = Vec::new();
        let mut end = steps;
        while end > 0 {
            let start = end.saturating_sub(chunk);
            passes.push((start..end, marks[end.saturating_sub(window + 1)]));
            end = start;
        }
        if sweep {
            g.backward_passes(&losses, &passes);
        } else {
            for (r, lowest) in &passes {
                g.backward_from(&losses[r.clone()], *lowest);
            }
        }
        g.flush_param_grads();
        g.set_defer_param_grads(false);
        tape.param_grads().to_vec()
    };
    let bits = |m: &[Mat]| -> Vec<u32> {
        m.iter()
            .flat_map(|x| x.iter().map(|v| v.to_bits()))
            .collect()
    };
    for (chunk, window) in [(2, 3), (1, 3), (3, 4)] {
        for defer in [false, true] {
            let want = run(&mut Tape::new(), false, defer, chunk, window);
            assert!(want.iter().all(|x| x.amax() > 0.0));
            let mut reused = Tape::new();
            for round in 0..2 {
                let got = run(&mut reused, true, defer, chunk, window);
                if defer {
                    assert_eq!(
                        bits(&want),
                        bits(&got),
                        "chunk {chunk} window {window} round {round}"
                    );
                } else {
                    // Immediate weight gradients are summed node by node, so interleaving the
                    // passes reorders those sums: equal up to rounding.
                    for (a, b) in want.iter().zip(&got) {
                        assert!(
                            (a - b).amax() <= 1e-5 * (1.0 + a.amax()),
                            "chunk {chunk} window {window} round {round}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }
}

/// Finite differences through an LSTM recurrence over `hear_linear` where some columns get no
/// gradient at the later steps (a dead and a lone column whose losses stop, as a parked slot's
/// do): the cell's backward and the weight-0 class skip those columns, and must give exactly
/// what the full computation gives.
#[test]
fn grad_lstm_with_quiet_columns() {
    let d = 2;
    let p = rand_params(
        &[
            ("w", 4 * d, d),
            ("c", 4 * d, d),
            ("bw", 4 * d, 1),
            ("table", 4 * d, 5),
            ("head", 2, d),
        ],
        23,
    );
    let graph = mixed_broadcast();
    let n = 11;
    let build_with = |g: &mut Graph, masked: bool| {
        let v: Vec<Var> = (0..5).map(|i| g.param(ParamId(i))).collect();
        let (mut h, mut c) = (g.constant(d, n, 0.1), g.constant(d, n, 0.1));
        let mut outs = Vec::new();
        for t in 0..4u32 {
            let offsets: Vec<u32> = (0..=n as u32).collect();
            let idx: Vec<u32> = (0..n as u32).map(|j| (j + t) % 5).collect();
            let ex = g.embed_bag(v[3], None, &offsets, &idx);
            let pre = g.hear_linear(h, v[0], v[1], Some(v[2]), None, ex, &graph);
            (h, c) = g.lstm(pre, c);
            let y = g.linear(h, v[4], None);
            let quiet = |j: usize| masked && ((t >= 1 && j == 2) || (t >= 2 && j == 8));
            let mask = g.input(&Mat::from_fn(2, n, |_, j| if quiet(j) { 0.0 } else { 1.0 }));
            outs.push(g.mul(y, mask));
        }
        g.concat(&outs)
    };
    check("lstm, quiet columns", p.clone(), |g| build_with(g, true));
    // Skipped columns must be written as zeros, not left holding an earlier pass's values: a
    // tape reused after an unmasked pass with other parameters gives the fresh tape's bits.
    let grads = |tape: &mut Tape, params: &Params, masked: bool| {
        let mut g = tape.graph(params);
        let out = build_with(&mut g, masked);
        let loss = reduce(&mut g, out);
        g.backward(loss);
        tape.param_grads().to_vec()
    };
    let mut other = p.clone();
    for m in other.values_mut() {
        m.iter_mut().for_each(|x| *x = -2.0 * *x + 0.3);
    }
    let fresh = grads(&mut Tape::new(), &p, true);
    let mut reused = Tape::new();
    grads(&mut reused, &other, false);
    reused.zero_param_grads();
    assert_eq!(grads(&mut reused, &p, true), fresh);
}

/// Column gathers: a map with repeats and drops, and the identity map (whose backward hands the
/// gradient over whole), alone and with x read a second time.
#[test]
fn grad_gather_cols() {
    let p = rand_params(&[("x", 3, 5)], 17);
    check("gather_cols repeats", p.clone(), |g| {
        let x = g.param(ParamId(0));
        g.gather_cols(x, &[4, 0, 0, 2])
    });
    check("gather_cols identity", p.clone(), |g| {
        let x = g.param(ParamId(0));
        let t = g.tanh(x);
        g.gather_cols(t, &[0, 1, 2, 3, 4])
    });
    check("gather_cols identity, x read twice", p, |g| {
        let x = g.param(ParamId(0));
        let t = g.tanh(x);
        let y = g.gather_cols(t, &[0, 1, 2, 3, 4]);
        g.mul(y, t)
    });
}

/// `CommGraph::broadcast` builds, edge for edge and weight for weight, what the general
/// builder gives for "each alive agent hears the other alive agents of its group, by the
/// mean", including a group of more than 64 alive agents (built edge by edge).
#[test]
fn broadcast_equals_the_edge_by_edge_graph() {
    let mut s = 12345u64;
    let mut bit = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        !s.is_multiple_of(3)
    };
    let sizes = [10usize, 1, 3, 20, 70, 2, 10];
    let mut groups = Vec::new();
    let mut at = 0;
    for &n in &sizes {
        groups.push(at..at + n);
        at += n;
    }
    let mut alive: Vec<bool> = (0..at).map(|_| bit()).collect();
    alive[sizes[..4].iter().sum::<usize>()..][..70].fill(true);
    let mut want = CommGraph::default();
    want.clear();
    for g in &groups {
        for r in g.clone() {
            if alive[r] {
                for s in g.clone() {
                    if s != r && alive[s] {
                        want.push_sender(s, 0.0);
                    }
                }
            }
            want.finish_receiver(true);
        }
    }
    let mut got = CommGraph::default();
    got.broadcast(&groups, &alive);
    assert!(got.is_broadcast());
    assert_eq!(got.offsets(), want.offsets());
    assert_eq!(got.senders(), want.senders());
    let bits = |g: &CommGraph| g.weights().iter().map(|w| w.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&got), bits(&want));
}
