//! Behavioural tests of the communication modules beside CommNet's mean: targeted attention
//! (equivariance, rounds, masking, a hand computation, the whole step's gradient against
//! finite differences) and the gate head; and their configuration.

use super::*;
use crate::nn::{CommGraph, Mat, Params, Tape, tensor::fast_tanh};
use rand::SeedableRng;
use rand::rngs::SmallRng;

const V: usize = 6;

fn tarmac(module: ModuleKind, rounds: usize, seed: u64) -> Controller {
    let cfg = ModelConfig {
        module,
        hidden: 4,
        hops: if module == ModuleKind::Mlp { 3 } else { 1 },
        comm: Comm::Tarmac { key: 3, value: 5 },
        comm_rounds: rounds,
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: V,
        action_heads: vec![3],
        n_slots: 4,
    };
    Controller::new(
        cfg.validate(&task).expect("valid"),
        &mut SmallRng::seed_from_u64(seed),
    )
}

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

fn batch<'a>(o: &'a Obs, graph: &'a CommGraph) -> StepBatch<'a> {
    StepBatch {
        offsets: &o.offsets,
        idx: &o.idx,
        slots: &o.slots,
        graph,
        episodes: 1,
    }
}

/// Head 0's log-probabilities of one forward step.
fn forward(c: &Controller, o: &Obs, graph: &CommGraph) -> Mat {
    let mut tape = Tape::new();
    let mut scratch = Scratch::default();
    let mut g = tape.graph(&c.params);
    let out = c.step(
        &mut g,
        &batch(o, graph),
        Carry::default(),
        None,
        &mut scratch,
        &mut no_sample,
    );
    g.value(out.log_probs[0]).clone()
}

fn all_alive(n: usize) -> CommGraph {
    let mut gr = CommGraph::default();
    gr.broadcast(std::slice::from_ref(&(0..n)), &vec![true; n]);
    gr
}

#[test]
fn tarmac_is_permutation_equivariant_and_its_rounds_carry_the_others_views() {
    let words: [&[u32]; 4] = [&[0, 3], &[1], &[2, 5], &[4]];
    let perm = [2usize, 0, 3, 1];
    let permuted: Vec<&[u32]> = perm.iter().map(|&p| words[p]).collect();
    let mut other = words;
    other[3] = &[0];
    for (module, rounds) in [
        (ModuleKind::Mlp, 1),
        (ModuleKind::Rnn, 1),
        (ModuleKind::Rnn, 2),
        (ModuleKind::Lstm, 1),
        (ModuleKind::Lstm, 3),
    ] {
        let c = tarmac(module, rounds, 1);
        let a = forward(&c, &obs(&words), &all_alive(4));
        let b = forward(&c, &obs(&permuted), &all_alive(4));
        for (j, &p) in perm.iter().enumerate() {
            assert!(
                (a.column(p) - b.column(j)).abs().max() < 1e-6,
                "{module:?} x{rounds}: agent {p} changed under permutation"
            );
        }
        // At an episode's first step a recurrent module's one round reads the initial states
        // only, all equal; a second round (or a second MLP hop) reads states made from the
        // observations, so agent 0 then hears agent 3's view.
        let a2 = forward(&c, &obs(&other), &all_alive(4));
        let diff = (a.column(0) - a2.column(0)).abs().max();
        let hears = module == ModuleKind::Mlp || rounds > 1;
        assert_eq!(
            diff > 1e-6,
            hears,
            "{module:?} x{rounds}: agent 0 hearing agent 3 (diff {diff})"
        );
    }
}

#[test]
fn tarmac_absent_agents_send_nothing_and_get_no_gradient() {
    for (module, rounds) in [
        (ModuleKind::Mlp, 1),
        (ModuleKind::Rnn, 2),
        (ModuleKind::Lstm, 2),
    ] {
        let c = tarmac(module, rounds, 4);
        let alive = [true, false, true];
        let mut gr = CommGraph::default();
        gr.broadcast(std::slice::from_ref(&(0..3)), &alive);
        let a = forward(&c, &obs(&[&[0], &[5], &[2]]), &gr);
        let b = forward(&c, &obs(&[&[0], &[3], &[2]]), &gr);
        for j in [0, 2] {
            assert!(
                (a.column(j) - b.column(j)).abs().max() < 1e-7,
                "{module:?}: alive agent {j} heard the absent one"
            );
        }
        let o = obs(&[&[0], &[5], &[2]]);
        let mut tape = Tape::new();
        let mut scratch = Scratch::default();
        let mut g = tape.graph(&c.params);
        let out = c.step(
            &mut g,
            &batch(&o, &gr),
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

fn bcast(m: &Mat, b: &Mat) -> Mat {
    let mut out = m.clone();
    for mut col in out.column_iter_mut() {
        col += b.column(0);
    }
    out
}

#[test]
fn tarmac_mlp_forward_matches_hand_computation() {
    let cfg = ModelConfig {
        hidden: 4,
        hops: 2,
        comm: Comm::Tarmac { key: 3, value: 2 },
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: V,
        action_heads: vec![3],
        n_slots: 3,
    };
    let c = Controller::new(
        cfg.validate(&task).unwrap(),
        &mut SmallRng::seed_from_u64(5),
    );
    let words: [&[u32]; 3] = [&[0, 4], &[1], &[2, 3, 5]];
    let x = Mat::from_fn(V, 3, |i, j| {
        if words[j].contains(&(i as u32)) {
            1.0
        } else {
            0.0
        }
    });
    let ex = bcast(&(p(&c, "enc") * &x), &p(&c, "enc_b"));
    // Hop 0: h = tanh(E x + b_E + b_W). Hop 1: tanh(E x + W h + b_W + C_a read), where agent
    // r reads sum_s softmax_s(q_r . k_s / sqrt 3) v_s over s in {0, 1, 2}.
    let h = bcast(&ex, &p(&c, "w0_b")).map(fast_tanh);
    let h_first = h.clone();
    let q = bcast(&(p(&c, "att_q0") * &h), &p(&c, "att_q0_b"));
    let k = bcast(&(p(&c, "att_k0") * &h), &p(&c, "att_k0_b"));
    let v = bcast(&(p(&c, "att_v0") * &h), &p(&c, "att_v0_b"));
    let mut read = Mat::zeros(2, 3);
    for r in 0..3 {
        let s: Vec<f32> = (0..3)
            .map(|s| (q.column(r).dot(&k.column(s)) / 3f32.sqrt()).exp())
            .collect();
        let z: f32 = s.iter().sum();
        for (j, sj) in s.iter().enumerate() {
            read.column_mut(r).axpy(sj / z, &v.column(j), 1.0);
        }
    }
    let pre = bcast(&(&ex + p(&c, "w0") * &h), &p(&c, "w0_b")) + p(&c, "att_c0") * &read;
    let h = pre.map(fast_tanh);
    let mut want = bcast(&(p(&c, "head0") * &h), &p(&c, "head0_b"));
    for mut col in want.column_iter_mut() {
        let lse = col.iter().map(|x| x.exp()).sum::<f32>().ln();
        col.iter_mut().for_each(|x| *x -= lse);
    }
    let got = forward(&c, &obs(&words), &all_alive(3));
    assert!((got - want).abs().max() < 1e-5);
    // What the analysis reads as agent 1's communication vector: its value without the bias.
    let msg: Vec<f32> = v.column(1).iter().copied().collect();
    let cv = c
        .communication_vector(0, &msg)
        .expect("attention sends a value");
    let want = p(&c, "att_v0") * h_first.column(1);
    assert!(
        cv.iter()
            .zip(want.iter())
            .all(|(a, b)| (a - b).abs() < 1e-5)
    );
}

/// The whole step's gradient (two steps of a two-round attention LSTM with a gate head, on a
/// local graph) against central finite differences, for every scalar of every parameter.
#[test]
fn tarmac_lstm_step_gradient_matches_finite_differences() {
    let cfg = ModelConfig {
        module: ModuleKind::Lstm,
        hidden: 3,
        hops: 1,
        comm: Comm::Tarmac { key: 2, value: 2 },
        comm_rounds: 2,
        gate: Some(GateMode::Speak),
        init_std: 0.5,
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: 4,
        action_heads: vec![2],
        n_slots: 3,
    };
    let c = Controller::new(
        cfg.validate(&task).unwrap(),
        &mut SmallRng::seed_from_u64(9),
    );
    let o = obs(&[&[0], &[1, 3], &[2]]);
    let mut gr = CommGraph::default();
    gr.clear();
    for senders in [&[1usize][..], &[0, 2], &[1]] {
        for &s in senders {
            gr.push_sender(s, 0.0);
        }
        gr.finish_receiver(true);
    }
    let w = [0.7f32, -1.1, 0.4, 0.9, -0.3, 1.3];
    let loss_of = |params: &Params, tape: &mut Tape, grad: bool| -> f64 {
        let mut g = tape.graph(params);
        let mut scratch = Scratch::default();
        let b = batch(&o, &gr);
        let out1 = c.step(
            &mut g,
            &b,
            Carry::default(),
            None,
            &mut scratch,
            &mut no_sample,
        );
        let carry = out1.carry;
        let out = c.step(&mut g, &b, carry, None, &mut scratch, &mut no_sample);
        let gate = out.gate.expect("a gate head");
        let a = g.gather(out.log_probs[0], &[0, 1, 1]);
        let l1 = g.weighted_sum(a, &w[..3]);
        let b2 = g.gather(gate, &[1, 0, 1]);
        let l2 = g.weighted_sum(b2, &w[3..]);
        let loss = g.add(l1, l2);
        let v = g.value(loss)[(0, 0)] as f64;
        if grad {
            g.backward(loss);
        }
        v
    };
    let mut tape = Tape::new();
    loss_of(&c.params, &mut tape, true);
    let analytic: Vec<Mat> = tape.param_grads().to_vec();
    let mut params = c.params.clone();
    let eps = 1e-2f32;
    for (pi, grad) in analytic.iter().enumerate() {
        for k in 0..grad.len() {
            let orig = params.values()[pi].as_slice()[k];
            params.values_mut()[pi].as_mut_slice()[k] = orig + eps;
            let lp = loss_of(&params, &mut Tape::new(), false);
            params.values_mut()[pi].as_mut_slice()[k] = orig - eps;
            let lm = loss_of(&params, &mut Tape::new(), false);
            params.values_mut()[pi].as_mut_slice()[k] = orig;
            let numeric = (lp - lm) / (2.0 * eps as f64);
            let a = grad.as_slice()[k] as f64;
            let err = (a - numeric).abs() / (1.0 + a.abs().max(numeric.abs()));
            assert!(
                err < 5e-3,
                "{} [{k}]: analytic {a} vs numeric {numeric}",
                params.names()[pi]
            );
        }
    }
    // The attention's parameters take part.
    let q = c.params.find("att_q0").unwrap();
    assert!(analytic[q.0].iter().any(|&x| x != 0.0));
}

#[test]
fn the_gate_head_gives_two_log_probabilities_per_agent() {
    let cfg = ModelConfig {
        hidden: 4,
        gate: Some(GateMode::Silent),
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: V,
        action_heads: vec![3],
        n_slots: 3,
    };
    let c = Controller::new(
        cfg.validate(&task).unwrap(),
        &mut SmallRng::seed_from_u64(2),
    );
    let o = obs(&[&[0], &[1], &[2]]);
    let gr = all_alive(3);
    let mut tape = Tape::new();
    let mut scratch = Scratch::default();
    let mut g = tape.graph(&c.params);
    let out = c.step(
        &mut g,
        &batch(&o, &gr),
        Carry::default(),
        None,
        &mut scratch,
        &mut no_sample,
    );
    let lp = g.value(out.gate.expect("gate")).clone();
    assert_eq!(lp.shape(), (2, 3));
    for j in 0..3 {
        let s: f32 = lp.column(j).iter().map(|x| x.exp()).sum();
        assert!((s - 1.0).abs() < 1e-5);
    }
    // Without a gate, no head and no parameters for it.
    let plain = ModelConfig {
        hidden: 4,
        ..ModelConfig::default()
    };
    let c = Controller::new(
        plain.validate(&task).unwrap(),
        &mut SmallRng::seed_from_u64(2),
    );
    assert!(c.params.find("gate").is_none());
}

#[test]
fn communication_options_are_validated_and_configs_saved_without_them_read_as_the_paper() {
    let task = TaskShape {
        input_dim: 4,
        action_heads: vec![2],
        n_slots: 2,
    };
    let err = |cfg: ModelConfig| cfg.validate(&task).unwrap_err();
    let t = Comm::Tarmac { key: 16, value: 32 };
    assert_eq!(
        err(ModelConfig {
            kind: ModelKind::Independent,
            comm: t,
            ..ModelConfig::default()
        }),
        ModelConfigError::CommKind
    );
    assert_eq!(
        err(ModelConfig {
            kind: ModelKind::Discrete,
            gate: Some(GateMode::Speak),
            ..ModelConfig::default()
        }),
        ModelConfigError::CommKind
    );
    assert_eq!(
        err(ModelConfig {
            comm: Comm::Tarmac { key: 0, value: 32 },
            ..ModelConfig::default()
        }),
        ModelConfigError::Tarmac
    );
    assert_eq!(
        err(ModelConfig {
            comm: t,
            comm_rounds: 2,
            ..ModelConfig::default()
        }),
        ModelConfigError::Rounds,
        "MLP modules count their rounds in hops"
    );
    assert_eq!(
        err(ModelConfig {
            module: ModuleKind::Rnn,
            hops: 1,
            comm_rounds: 2,
            ..ModelConfig::default()
        }),
        ModelConfigError::Rounds,
        "rounds are the attention's"
    );
    // A configuration saved without these keys reads as the paper's (mean, one round, no
    // gate), and the keys are written, so `--set model.comm=...` finds them.
    let old: ModelConfig = serde_json::from_str(r#"{"kind": "comm_net", "hidden": 50}"#).unwrap();
    assert_eq!(old, ModelConfig::default());
    let json = serde_json::to_string(&ModelConfig::default()).unwrap();
    assert!(json.contains(r#""comm":{"type":"mean"}"#), "{json}");
    assert!(json.contains(r#""comm_rounds":1"#) && json.contains(r#""gate":null"#));
    // A preset names the attention by type, with the published widths by default.
    let cfg: ModelConfig =
        serde_json::from_str(r#"{"comm": {"type": "tarmac"}, "gate": "silent"}"#).unwrap();
    assert_eq!(cfg.comm, Comm::Tarmac { key: 16, value: 32 });
    assert_eq!(cfg.gate, Some(GateMode::Silent));
}
