//! Behavioural tests of the controllers: equivariance, variable agent counts, masking of absent
//! agents, and forward passes against hand computations.

use super::*;
use crate::nn::{CommGraph, Mat, Tape, tensor::fast_tanh};
use rand::SeedableRng;
use rand::rngs::SmallRng;

const V: usize = 6;

fn build(kind: ModelKind, module: ModuleKind, slots: usize, seed: u64) -> Controller {
    let cfg = ModelConfig {
        kind,
        module,
        hidden: 4,
        hops: if module == ModuleKind::Mlp { 3 } else { 1 },
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: V,
        action_heads: vec![3],
        n_slots: slots,
    };
    let spec = cfg.validate(&task).expect("valid");
    Controller::new(spec, &mut SmallRng::seed_from_u64(seed))
}

/// Observations: agent j of an episode sees words `obs[j]`.
struct Obs {
    offsets: Vec<u32>,
    idx: Vec<u32>,
    slots: Vec<u32>,
}

fn obs(words: &[&[u32]]) -> Obs {
    let mut o = Obs {
        offsets: vec![0],
        idx: vec![],
        slots: vec![],
    };
    for (j, w) in words.iter().enumerate() {
        o.idx.extend_from_slice(w);
        o.offsets.push(o.idx.len() as u32);
        o.slots.push(j as u32);
    }
    o
}

fn no_sample(_: usize, _: &[f32]) -> u32 {
    0
}

/// Log-probabilities of head 0 for each column (one forward step).
fn forward(c: &Controller, o: &Obs, graph: &CommGraph) -> Mat {
    let mut tape = Tape::new();
    let mut scratch = Scratch::default();
    let mut g = tape.graph(&c.params);
    let b = StepBatch {
        offsets: &o.offsets,
        idx: &o.idx,
        slots: &o.slots,
        graph,
        episodes: 1,
    };
    let out = c.step(
        &mut g,
        &b,
        Carry::default(),
        None,
        &mut scratch,
        &mut no_sample,
    );
    g.value(out.log_probs[0]).clone()
}

fn all_alive_graph(n: usize) -> CommGraph {
    let mut gr = CommGraph::default();
    gr.broadcast(std::slice::from_ref(&(0..n)), &vec![true; n]);
    gr
}

#[test]
fn commnet_is_permutation_equivariant_and_fully_connected_is_not() {
    let words: [&[u32]; 4] = [&[0, 3], &[1], &[2, 5], &[4]];
    let perm = [2usize, 0, 3, 1];
    let permuted: Vec<&[u32]> = perm.iter().map(|&p| words[p]).collect();
    for module in [ModuleKind::Mlp, ModuleKind::Rnn, ModuleKind::Lstm] {
        let c = build(ModelKind::CommNet, module, 4, 1);
        let a = forward(&c, &obs(&words), &all_alive_graph(4));
        let b = forward(&c, &obs(&permuted), &all_alive_graph(4));
        for (j, &p) in perm.iter().enumerate() {
            assert!(
                (a.column(p) - b.column(j)).abs().max() < 1e-6,
                "{module:?}: agent {p} changed under permutation"
            );
        }
        // Communication matters: changing one agent's view changes the others' outputs.
        let mut other = words;
        other[3] = &[0];
        let a2 = forward(&c, &obs(&other), &all_alive_graph(4));
        if module == ModuleKind::Mlp {
            assert!(
                (a.column(0) - a2.column(0)).abs().max() > 1e-6,
                "agent 0 must hear agent 3"
            );
        }
    }
    let fc = build(ModelKind::FullyConnected, ModuleKind::Mlp, 4, 1);
    let a = forward(&fc, &obs(&words), &all_alive_graph(4));
    let b = forward(&fc, &obs(&permuted), &all_alive_graph(4));
    let max_diff = perm
        .iter()
        .enumerate()
        .map(|(j, &p)| (a.column(p) - b.column(j)).abs().max())
        .fold(0.0f32, f32::max);
    assert!(
        max_diff > 1e-4,
        "the fully-connected baseline depends on slot order"
    );
}

#[test]
fn independent_agents_do_not_hear_each_other() {
    let c = build(ModelKind::Independent, ModuleKind::Mlp, 3, 2);
    let a = forward(&c, &obs(&[&[0], &[1], &[2]]), &all_alive_graph(3));
    let b = forward(&c, &obs(&[&[0], &[4], &[5]]), &all_alive_graph(3));
    assert!((a.column(0) - b.column(0)).abs().max() < 1e-7);
}

#[test]
fn the_agent_count_can_change_between_calls() {
    let c = build(ModelKind::CommNet, ModuleKind::Mlp, 10, 3);
    for n in [1usize, 2, 5, 9] {
        let words: Vec<Vec<u32>> = (0..n).map(|j| vec![(j % V) as u32]).collect();
        let refs: Vec<&[u32]> = words.iter().map(|w| w.as_slice()).collect();
        let lp = forward(&c, &obs(&refs), &all_alive_graph(n));
        assert_eq!(lp.ncols(), n);
        for j in 0..n {
            let s: f32 = lp.column(j).iter().map(|x| x.exp()).sum();
            assert!((s - 1.0).abs() < 1e-5);
        }
    }
}

#[test]
fn an_absent_agent_sends_and_receives_nothing_and_gets_zero_gradient() {
    // Recurrent modules hold every slot; slot 1 is absent (dead) in the graph.
    for module in [ModuleKind::Mlp, ModuleKind::Rnn, ModuleKind::Lstm] {
        let c = build(ModelKind::CommNet, module, 3, 4);
        let alive = [true, false, true];
        let mut gr = CommGraph::default();
        gr.broadcast(std::slice::from_ref(&(0..3)), &alive);
        // The absent slot "sees" a unique word 5 (it should see nothing; make it matter if leaked).
        let a = forward(&c, &obs(&[&[0], &[5], &[2]]), &gr);
        let b = forward(&c, &obs(&[&[0], &[3], &[2]]), &gr);
        for j in [0, 2] {
            assert!(
                (a.column(j) - b.column(j)).abs().max() < 1e-7,
                "{module:?}: alive agent {j} heard the absent one"
            );
        }
        // Loss over alive agents only: the encoder column of word 5 (seen only by the absent
        // agent) gets exactly zero gradient.
        let o = obs(&[&[0], &[5], &[2]]);
        let mut tape = Tape::new();
        let mut scratch = Scratch::default();
        let mut g = tape.graph(&c.params);
        let batch = StepBatch {
            offsets: &o.offsets,
            idx: &o.idx,
            slots: &o.slots,
            graph: &gr,
            episodes: 1,
        };
        let out = c.step(
            &mut g,
            &batch,
            Carry::default(),
            None,
            &mut scratch,
            &mut no_sample,
        );
        let lp = g.gather(out.log_probs[0], &[0, 1, 2]);
        let loss = g.weighted_sum(lp, &[1.0, 0.0, 1.0]);
        g.backward(loss);
        let enc = c.params.find("enc").expect("enc");
        let ge = &tape.param_grads()[enc.0];
        assert!(
            ge.column(5).iter().all(|&x| x == 0.0),
            "{module:?}: absent agent got gradient"
        );
        assert!(ge.column(0).iter().any(|&x| x != 0.0));
    }
}

fn p(c: &Controller, name: &str) -> Mat {
    c.params
        .get(
            c.params
                .find(name)
                .unwrap_or_else(|| panic!("no param {name}")),
        )
        .clone()
}

fn tanh_m(m: &Mat) -> Mat {
    m.map(fast_tanh)
}

fn log_softmax_col(m: &Mat) -> Mat {
    let mut out = m.clone();
    for mut col in out.column_iter_mut() {
        let lse = col.iter().map(|x| x.exp()).sum::<f32>().ln();
        col.iter_mut().for_each(|x| *x -= lse);
    }
    out
}

fn onehot(words: &[&[u32]]) -> Mat {
    Mat::from_fn(V, words.len(), |i, j| {
        if words[j].contains(&(i as u32)) {
            1.0
        } else {
            0.0
        }
    })
}

fn bcast(m: &Mat, b: &Mat) -> Mat {
    let mut out = m.clone();
    for mut col in out.column_iter_mut() {
        col += b.column(0);
    }
    out
}

/// mean over the other agents (all alive), by hand.
fn others_mean(h: &Mat) -> Mat {
    let n = h.ncols();
    let sum: nalgebra::DVector<f32> = h.column_sum();
    Mat::from_fn(h.nrows(), n, |i, j| (sum[i] - h[(i, j)]) / (n as f32 - 1.0))
}

#[test]
fn commnet_mlp_forward_matches_hand_computation() {
    let c = build(ModelKind::CommNet, ModuleKind::Mlp, 3, 5);
    let words: [&[u32]; 3] = [&[0, 4], &[1], &[2, 3, 5]];
    let x = onehot(&words);
    let ex = bcast(&(p(&c, "enc") * &x), &p(&c, "enc_b"));
    // hop 0: tanh(E x + b_E + b_W); hops 1, 2: tanh(E x + W h + b_W + mean_others(C h + b_C)).
    let mut h = tanh_m(&bcast(&ex, &p(&c, "w0_b")));
    for _ in 1..3 {
        let msg = bcast(&(p(&c, "c0") * &h), &p(&c, "c0_b"));
        h = tanh_m(&(bcast(&(&ex + p(&c, "w0") * &h), &p(&c, "w0_b")) + others_mean(&msg)));
    }
    let want = log_softmax_col(&bcast(&(p(&c, "head0") * &h), &p(&c, "head0_b")));
    let got = forward(&c, &obs(&words), &all_alive_graph(3));
    assert!((got - want).abs().max() < 1e-5);
}

#[test]
fn commnet_rnn_and_lstm_first_step_match_hand_computation() {
    let words: [&[u32]; 2] = [&[0], &[3, 4]];
    let x = onehot(&words);
    let h0 = Mat::from_element(4, 2, 0.1);
    // RNN: h = tanh(E x + b_E + W h0 + b_W + mean_others(C h0 + b_C)).
    let c = build(ModelKind::CommNet, ModuleKind::Rnn, 2, 6);
    let ex = bcast(&(p(&c, "enc") * &x), &p(&c, "enc_b"));
    let msg = bcast(&(p(&c, "c0") * &h0), &p(&c, "c0_b"));
    let h = tanh_m(&(bcast(&(&ex + p(&c, "w0") * &h0), &p(&c, "w0_b")) + others_mean(&msg)));
    let want = log_softmax_col(&bcast(&(p(&c, "head0") * &h), &p(&c, "head0_b")));
    assert!(
        (forward(&c, &obs(&words), &all_alive_graph(2)) - want)
            .abs()
            .max()
            < 1e-5
    );
    // LSTM: pre = E x + b_E + W h0 + b_W + C mean_others(h0) + b_C, blocks [f, i, o, g].
    let c = build(ModelKind::CommNet, ModuleKind::Lstm, 2, 7);
    let ex = bcast(&(p(&c, "enc") * &x), &p(&c, "enc_b"));
    let pre = bcast(&(&ex + p(&c, "w0") * &h0), &p(&c, "w0_b"))
        + bcast(&(p(&c, "c0") * others_mean(&h0)), &p(&c, "c0_b"));
    let sig = |v: f32| 1.0 / (1.0 + (-v).exp());
    let mut h = Mat::zeros(4, 2);
    for j in 0..2 {
        for k in 0..4 {
            let (f, i, o, g) = (
                sig(pre[(k, j)]),
                sig(pre[(4 + k, j)]),
                sig(pre[(8 + k, j)]),
                pre[(12 + k, j)].tanh(),
            );
            let cc = f * 0.1 + i * g;
            h[(k, j)] = cc.tanh() * o;
        }
    }
    let want = log_softmax_col(&bcast(&(p(&c, "head0") * &h), &p(&c, "head0_b")));
    assert!(
        (forward(&c, &obs(&words), &all_alive_graph(2)) - want)
            .abs()
            .max()
            < 1e-5
    );
}

#[test]
fn deep_cell_forward_matches_hand_computation() {
    let cfg = ModelConfig {
        hidden: 3,
        hops: 3,
        share_hops: false,
        nonlin: Nonlin::Relu,
        mlp_cell: MlpCell::Deep { depth: 3 },
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: V,
        action_heads: vec![3],
        n_slots: 3,
    };
    let c = Controller::new(
        cfg.validate(&task).expect("valid"),
        &mut SmallRng::seed_from_u64(8),
    );
    let words: [&[u32]; 3] = [&[1], &[4], &[2]];
    let h0 = p(&c, "enc") * onehot(&words);
    let mut h = Mat::zeros(3, 3);
    let mut cm = Mat::zeros(3, 3);
    for k in 0..3 {
        let mut x = Mat::zeros(9, 3);
        x.rows_mut(0, 3).copy_from(&h0);
        x.rows_mut(3, 3).copy_from(&h);
        x.rows_mut(6, 3).copy_from(&cm);
        for l in 0..3 {
            x = bcast(
                &(p(&c, &format!("f{k}_l{l}")) * &x),
                &p(&c, &format!("f{k}_l{l}_b")),
            );
            if l < 2 {
                x = x.map(|v| v.max(0.0));
            }
        }
        h = x;
        cm = others_mean(&h);
    }
    let want = log_softmax_col(&bcast(&(p(&c, "head0") * &h), &p(&c, "head0_b")));
    assert!(
        (forward(&c, &obs(&words), &all_alive_graph(3)) - want)
            .abs()
            .max()
            < 1e-5
    );
}

#[test]
fn discrete_words_change_what_others_see() {
    let c = build(ModelKind::Discrete, ModuleKind::Mlp, 3, 9);
    let o = obs(&[&[0], &[1], &[2]]);
    let gr = all_alive_graph(3);
    let run = |word: u32| {
        let mut tape = Tape::new();
        let mut scratch = Scratch::default();
        let mut g = tape.graph(&c.params);
        let b = StepBatch {
            offsets: &o.offsets,
            idx: &o.idx,
            slots: &o.slots,
            graph: &gr,
            episodes: 1,
        };
        let mut s = |_: usize, _: &[f32]| word;
        let out = c.step(&mut g, &b, Carry::default(), None, &mut scratch, &mut s);
        assert_eq!(out.words.len(), 2, "a word per hop before the last");
        g.value(out.log_probs[0]).clone()
    };
    assert!((run(0) - run(7)).abs().max() > 1e-6);
}

#[test]
fn invalid_configs_are_rejected_with_the_key() {
    let task = TaskShape {
        input_dim: 4,
        action_heads: vec![2],
        n_slots: 2,
    };
    let bad = ModelConfig {
        module: ModuleKind::Lstm,
        hops: 3,
        ..ModelConfig::default()
    };
    let e = bad.validate(&task).unwrap_err();
    assert!(e.to_string().contains("model.hops"));
    let bad = ModelConfig {
        kind: ModelKind::Independent,
        comm_range: Some(2),
        ..ModelConfig::default()
    };
    assert!(
        bad.validate(&task)
            .unwrap_err()
            .to_string()
            .contains("comm_range")
    );
}
