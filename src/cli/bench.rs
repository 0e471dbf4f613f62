//! `commnet bench`: figures a reader can compare across machines and commits.
//!
//! 1. Model forward+backward of CommNet-MLP on the reference network's shapes (288 episodes
//!    x 10 agents, hidden 50, input 100, K = 2 exchanges; decisions §7.1), on 1 and 2 threads,
//!    as agent-rows per second and milliseconds per step, with the ratio to the hand-fused
//!    nalgebra step that chose the design (4.25 ms on 1 thread, 2.27 ms on 2, on the AVX-512
//!    Xeon; decisions §7.1).
//! 2. The plain product rate of the same shapes, ours against matrixmultiply's.
//! 3. End-to-end training throughput (environment, forward, backward, update) per preset.
//! 4. The same per communication module (`bench_comm`), on 2 threads.
//! 5. bAbI training questions per second, and the 20-task table's cost (`bench_babi.rs`).
//! 6. Combat training throughput and the protocol's projected wall time.

use super::BenchArgs;
use super::bench_reference::Reference;
use anyhow::Result;
use commnet::model::{Carry, Controller, ModelConfig, Scratch, StepBatch, TaskShape};
use commnet::nn::{CommGraph, Mat, Tape, gemm};
use commnet::train::config::Bptt;
use commnet::train::{Trainer, presets};
use rand::SeedableRng;
use rand::rngs::SmallRng;
use rayon::prelude::*;
use std::time::{Duration, Instant};

const B: usize = 288;
const J: usize = 10;
const D: usize = 50;
const INPUT: usize = 100;

/// Median of repeated timings of `f`, over at least `budget`.
fn median_time(budget: Duration, mut f: impl FnMut()) -> Duration {
    for _ in 0..3 {
        f();
    }
    let mut times = Vec::new();
    let start = Instant::now();
    while start.elapsed() < budget || times.len() < 5 {
        let t = Instant::now();
        f();
        times.push(t.elapsed());
    }
    times.sort();
    times[times.len() / 2]
}

/// Medians of `f` and `g` timed in alternation (each at least 5 times, over `budget` in all),
/// so slow drifts of this VM's speed affect both alike.
fn median_pair(budget: Duration, mut f: impl FnMut(), mut g: impl FnMut()) -> (Duration, Duration) {
    for _ in 0..3 {
        f();
        g();
    }
    let (mut tf, mut tg) = (Vec::new(), Vec::new());
    let start = Instant::now();
    while start.elapsed() < budget || tf.len() < 5 {
        let t = Instant::now();
        f();
        tf.push(t.elapsed());
        let t = Instant::now();
        g();
        tg.push(t.elapsed());
    }
    tf.sort();
    tg.sort();
    (tf[tf.len() / 2], tg[tg.len() / 2])
}

struct ShardInput {
    offsets: Vec<u32>,
    idx: Vec<u32>,
    slots: Vec<u32>,
    graph: CommGraph,
    episodes: usize,
    actions: Vec<u32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    wb: Vec<f32>,
}

fn shard_input(episodes: usize) -> ShardInput {
    let n = episodes * J;
    // Every one of the 100 input words active: the embedding bag then costs what the dense
    // 100-d input of the reference network costs.
    let mut offsets = vec![0u32];
    let mut idx = Vec::with_capacity(n * INPUT);
    for _ in 0..n {
        idx.extend(0..INPUT as u32);
        offsets.push(idx.len() as u32);
    }
    let groups: Vec<_> = (0..episodes).map(|e| e * J..(e + 1) * J).collect();
    let mut graph = CommGraph::default();
    graph.broadcast(&groups, &vec![true; n]);
    ShardInput {
        offsets,
        idx,
        slots: (0..n).map(|j| (j % J) as u32).collect(),
        graph,
        episodes,
        actions: (0..n).map(|j| (j % 2) as u32).collect(),
        adv: (0..n).map(|j| ((j % 7) as f32 - 3.0) * 0.01).collect(),
        ret: (0..n).map(|j| (j % 5) as f32 * 0.1).collect(),
        wb: vec![0.03 / B as f32; n],
    }
}

/// Our CommNet-MLP controller (3 passes) on the reference network's shapes, seeded.
fn bench_controller() -> Result<Controller> {
    let cfg = ModelConfig {
        hidden: D,
        hops: 3,
        ..ModelConfig::default()
    };
    let task = TaskShape {
        input_dim: INPUT,
        action_heads: vec![2],
        n_slots: J,
    };
    Ok(Controller::new(
        cfg.validate(&task)?,
        &mut SmallRng::seed_from_u64(1),
    ))
}

fn fwd_bwd(model: &Controller, tape: &mut Tape, scratch: &mut Scratch, s: &ShardInput) {
    commnet::nn::tensor::flush_denormals();
    tape.zero_param_grads();
    let mut g = tape.graph(&model.params);
    let b = StepBatch {
        offsets: &s.offsets,
        idx: &s.idx,
        slots: &s.slots,
        graph: &s.graph,
        episodes: s.episodes,
    };
    let out = model.step(&mut g, &b, Carry::default(), None, scratch, &mut |_, _| 0);
    let lp = g.gather(out.log_probs[0], &s.actions);
    let pg = g.weighted_sum(lp, &s.adv);
    let bl = g.sq_err(out.baseline, &s.ret, &s.wb);
    g.backward_from(&[pg, bl], 0);
}

/// The reference network (decisions §7.1) written on the tape:
/// h0 = tanh(E x + b), then K = 2 times h = tanh(H_k h + C_k mean_others(h) + b_k), a 2-action
/// head and a value head, REINFORCE-style loss. Dense 100-d input, like the hand-fused code.
struct ReferenceNet {
    params: commnet::nn::Params,
    x: Mat,
}

impl ReferenceNet {
    fn new(n: usize) -> ReferenceNet {
        let mut rng = SmallRng::seed_from_u64(3);
        let mut p = commnet::nn::Params::new();
        p.add_normal("e", D, INPUT, 0.1, &mut rng);
        p.add_normal("be", D, 1, 0.1, &mut rng);
        for k in 0..2 {
            p.add_normal(&format!("h{k}"), D, D, 0.1, &mut rng);
            p.add_normal(&format!("c{k}"), D, D, 0.1, &mut rng);
            p.add_normal(&format!("b{k}"), D, 1, 0.1, &mut rng);
        }
        p.add_normal("wa", 2, D, 0.1, &mut rng);
        p.add_normal("ba", 2, 1, 0.1, &mut rng);
        p.add_normal("wv", 1, D, 0.1, &mut rng);
        p.add_normal("bv", 1, 1, 0.1, &mut rng);
        ReferenceNet {
            params: p,
            x: Mat::from_fn(INPUT, n, |i, j| ((i * 7 + j * 13) % 11) as f32 * 0.1 - 0.5),
        }
    }

    fn fwd_bwd(&self, tape: &mut Tape, s: &ShardInput) {
        use commnet::nn::ParamId;
        commnet::nn::tensor::flush_denormals();
        tape.zero_param_grads();
        let mut g = tape.graph(&self.params);
        let x = g.input(&self.x);
        let (e, be) = (g.param(ParamId(0)), g.param(ParamId(1)));
        let pre = g.linear(x, e, Some(be));
        let mut h = g.tanh(pre);
        for k in 0..2 {
            let (hw, cw, b) = (
                g.param(ParamId(2 + 3 * k)),
                g.param(ParamId(3 + 3 * k)),
                g.param(ParamId(4 + 3 * k)),
            );
            let c = g.comm(h, &s.graph);
            let hh = g.linear(h, hw, Some(b));
            let cc = g.linear(c, cw, None);
            let pre = g.add(hh, cc);
            h = g.tanh(pre);
        }
        let (wa, ba, wv, bv) = (
            g.param(ParamId(8)),
            g.param(ParamId(9)),
            g.param(ParamId(10)),
            g.param(ParamId(11)),
        );
        let logits = g.linear(h, wa, Some(ba));
        let lp = g.log_softmax(logits);
        let chosen = g.gather(lp, &s.actions);
        let pg = g.weighted_sum(chosen, &s.adv);
        let v = g.linear(h, wv, Some(bv));
        let bl = g.sq_err(v, &s.ret, &s.wb);
        g.backward_from(&[pg, bl], 0);
    }
}

/// The hand-fused reference on the same data and weights as [`ReferenceNet`] over `episodes`.
fn reference_net(episodes: usize) -> Reference {
    let net = ReferenceNet::new(episodes * J);
    let s = shard_input(episodes);
    Reference::new(
        net.x.transpose(),
        J,
        net.params.values(),
        s.actions,
        s.adv,
        s.ret,
        s.wb,
    )
}

/// `--autodiff-only N` / `--controller-only N`: N single-threaded steps and nothing else, a
/// small stable workload for `valgrind --tool=callgrind` (instruction counts do not depend on
/// the machine's load, unlike wall-clock time).
fn run_only(a: &BenchArgs) -> Result<bool> {
    if a.comm_only {
        super::bench_comm::run(a.quick)?;
        return Ok(true);
    }
    if let Some(n) = a.autodiff_only {
        let input = shard_input(B);
        let net = ReferenceNet::new(B * J);
        let mut tape = Tape::new();
        net.fwd_bwd(&mut tape, &input);
        let (t, cpu0) = (Instant::now(), cpu_seconds());
        for _ in 0..n {
            net.fwd_bwd(&mut tape, &input);
        }
        report_only("autodiff-only", n, t.elapsed(), cpu0, tape.param_grads());
        return Ok(true);
    }
    if let Some(n) = a.controller_only {
        let model = bench_controller()?;
        let input = shard_input(B);
        let (mut tape, mut sc) = (Tape::new(), Scratch::default());
        fwd_bwd(&model, &mut tape, &mut sc, &input);
        let (t, cpu0) = (Instant::now(), cpu_seconds());
        for _ in 0..n {
            fwd_bwd(&model, &mut tape, &mut sc, &input);
        }
        report_only("controller-only", n, t.elapsed(), cpu0, tape.param_grads());
        return Ok(true);
    }
    if let Some(n) = a.reference_only {
        let mut r = reference_net(B);
        r.step();
        let (t, cpu0) = (Instant::now(), cpu_seconds());
        for _ in 0..n {
            r.step();
        }
        report_only("reference-only", n, t.elapsed(), cpu0, &r.g);
        return Ok(true);
    }
    if let Some(n) = a.babi_only {
        super::bench_babi::only(a.babi_dir.as_deref(), a.babi_task, a.threads, n)?;
        return Ok(true);
    }
    if let Some(n) = a.train_only {
        let cfg = load_preset(&a.preset, a.full_bptt)?.with_overrides(&a.sets)?;
        let mut tr = Trainer::new(cfg, a.threads)?;
        tr.set_hardness(a.hardness);
        let m = measure(&mut tr, n)?;
        println!(
            "train-only: {}{} h = {:.1}, {} thread(s): {:.0} episodes/s, {:.0} agent-steps/s, {:.1} ms/update, columns {:.0} % of slots",
            a.preset,
            if a.full_bptt { " (full BPTT)" } else { "" },
            a.hardness,
            a.threads,
            m.episodes_per_s,
            m.agent_steps_per_s,
            m.seconds_per_update * 1e3,
            m.columns * 100.0
        );
        return Ok(true);
    }
    Ok(false)
}

/// CPU seconds used by this process so far (user + system, from /proc/self/stat, Linux only;
/// 10 ms resolution). Unlike wall-clock time it hardly depends on other processes' load.
pub(super) fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn report_only(what: &str, n: usize, wall: Duration, cpu0: Option<f64>, grads: &[Mat]) {
    let n = n.max(1) as f64;
    let ms = wall.as_secs_f64() * 1e3 / n;
    let cpu = match (cpu0, cpu_seconds()) {
        (Some(a), Some(b)) => format!("{:.2}", (b - a) * 1e3 / n),
        _ => "?".into(),
    };
    let g: f32 = grads.iter().map(|m| m.sum()).sum();
    println!("{what}: {n} steps, {ms:.2} ms/step wall, {cpu} ms/step CPU, grad sum {g:.6e}");
}

/// What the figures were measured on: the CPU model (Linux's /proc/cpuinfo), the cores this
/// process may use and the product kernel chosen, so that figures from different machine kinds
/// (an AVX-512 Xeon and an AVX2 EPYC in docs/results.md) are not compared blind.
fn machine_line() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "machine: {model}, {cores} core{} available, product kernel {:?}",
        if cores == 1 { "" } else { "s" },
        commnet::nn::kernel::kernel()
    )
}

/// `dst`'s column i = `src`'s column `cols[i]` (the copy matrixmultiply needs before a
/// per-class product).
fn gather_cols(dst: &mut Mat, src: &Mat, cols: &[u32]) {
    for (i, &j) in cols.iter().enumerate() {
        dst.column_mut(i).copy_from(&src.column(j as usize));
    }
}

/// One line of the per-class products: `mults` multiply-adds in `ours` and in `theirs`.
fn class_line(label: &str, mults: usize, ours: Duration, theirs: Duration) {
    let gf = |t: Duration| 2.0 * mults as f64 / t.as_secs_f64() / 1e9;
    println!(
        "  {label:<38} {:6.1} GFLOP/s   gathered + matrixmultiply {:6.1} GFLOP/s",
        gf(ours),
        gf(theirs)
    );
}

pub fn run(a: &BenchArgs) -> Result<()> {
    if a.combat_only {
        return combat_throughput(a.quick);
    }
    if run_only(a)? {
        return Ok(());
    }
    let budget = if a.quick {
        Duration::from_millis(300)
    } else {
        Duration::from_secs(2)
    };
    // The hand-fused reference's published times, 1 and 2 threads (decisions §7.1).
    let published = [4.25f64, 2.27];
    println!("{}", machine_line());
    println!(
        "== autodiff forward+backward of the reference network (decisions §7.1) (dense input {INPUT}, hidden {D}, K = 2, {B} episodes x {J} agents),"
    );
    println!(
        "   timed in alternation with that network's hand-fused code re-implemented here (bench_reference.rs: agents as rows,"
    );
    println!("   hand-written backward, matrixmultiply), so both see the same machine state");
    for (ti, &threads) in [1usize, 2].iter().enumerate() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let inputs: Vec<ShardInput> = (0..threads).map(|_| shard_input(B / threads)).collect();
        let nets: Vec<ReferenceNet> = (0..threads)
            .map(|_| ReferenceNet::new(B / threads * J))
            .collect();
        let mut tapes: Vec<Tape> = (0..threads).map(|_| Tape::new()).collect();
        let mut refs: Vec<Reference> = (0..threads).map(|_| reference_net(B / threads)).collect();
        let (t, r) = median_pair(
            budget,
            || {
                pool.install(|| {
                    tapes
                        .par_iter_mut()
                        .zip(inputs.par_iter())
                        .zip(nets.par_iter())
                        .for_each(|((tape, inp), net)| net.fwd_bwd(tape, inp))
                })
            },
            || {
                pool.install(|| {
                    refs.par_iter_mut().for_each(|r| {
                        commnet::nn::tensor::flush_denormals();
                        r.step();
                    })
                })
            },
        );
        let (ms, rms) = (t.as_secs_f64() * 1e3, r.as_secs_f64() * 1e3);
        println!(
            "  {threads} thread{}: autodiff {ms:6.2} ms/step ({:>7.0} agent-rows/s), hand-fused here {rms:6.2} ms: ratio {:.2}x; \
             to its published {:.2} ms: {:.2}x (target <= 1.5x)",
            if threads == 1 { " " } else { "s" },
            (B * J) as f64 / t.as_secs_f64(),
            ms / rms,
            published[ti],
            ms / published[ti]
        );
    }
    println!(
        "== our Controller (CommNet-MLP, 3 passes), same shapes, the input as an embedding bag of all 100 words per agent"
    );
    let model = bench_controller()?;
    for &threads in &[1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let inputs: Vec<ShardInput> = (0..threads).map(|_| shard_input(B / threads)).collect();
        let mut work: Vec<(Tape, Scratch)> = (0..threads)
            .map(|_| (Tape::new(), Scratch::default()))
            .collect();
        let t = median_time(budget, || {
            pool.install(|| {
                work.par_iter_mut()
                    .zip(inputs.par_iter())
                    .for_each(|((tape, sc), inp)| fwd_bwd(&model, tape, sc, inp))
            })
        });
        println!(
            "  {threads} thread{}: {:6.2} ms/step  {:>10.0} agent-rows/s",
            if threads == 1 { " " } else { "s" },
            t.as_secs_f64() * 1e3,
            (B * J) as f64 / t.as_secs_f64()
        );
    }
    println!(
        "== plain products on these shapes (1 thread): the crate's gemm ({:?} kernel) against matrixmultiply::sgemm, timed in alternation",
        commnet::nn::kernel::kernel()
    );
    let n = B * J;
    // (label, rows of C, inner, columns of C, A transposed, B transposed)
    let shapes: [(&str, usize, usize, usize, bool, bool); 8] = [
        ("W(50x50) H(50xN), a hop", D, D, n, false, false),
        (
            "E(50x100) X(100xN), dense encoder",
            D,
            INPUT,
            n,
            false,
            false,
        ),
        ("W(200x50) H(50xN), LSTM gates", 4 * D, D, n, false, false),
        ("W(2x50) H(50xN), action head", 2, D, n, false, false),
        ("dY(50xN) H^T, weight gradient", D, n, D, false, true),
        (
            "dY(2xN) H^T, action head weight gradient",
            2,
            n,
            D,
            false,
            true,
        ),
        (
            "dZ(200xN) H^T, LSTM weight gradient",
            4 * D,
            n,
            D,
            false,
            true,
        ),
        ("W^T(50x50) dY(50xN), input gradient", D, D, n, true, false),
    ];
    for (label, m, k, nn, ta, tb) in shapes {
        let a = if ta {
            Mat::from_fn(k, m, |i, j| ((i + 2 * j) % 7) as f32 * 0.01)
        } else {
            Mat::from_fn(m, k, |i, j| ((i + 2 * j) % 7) as f32 * 0.01)
        };
        let bm = if tb {
            Mat::from_fn(nn, k, |i, j| ((i * 3 + j) % 5) as f32 * 0.01)
        } else {
            Mat::from_fn(k, nn, |i, j| ((i * 3 + j) % 5) as f32 * 0.01)
        };
        let (mut c1, mut c2) = (Mat::zeros(m, nn), Mat::zeros(m, nn));
        let (t1, t2) = median_pair(
            budget,
            || gemm(&mut c1, 1.0, &a, ta, &bm, tb, 0.0),
            || super::bench_reference::mm(&mut c2, &a, ta, &bm, tb, false),
        );
        let gf = |t: Duration| 2.0 * (m * k * nn) as f64 / t.as_secs_f64() / 1e9;
        println!(
            "  {label:<38} {:6.1} GFLOP/s   matrixmultiply {:6.1} GFLOP/s",
            gf(t1),
            gf(t2)
        );
    }

    // The LSTM's per-class products (`Graph::hear_linear`): half the batch's columns, scattered,
    // read and written in place by the kernel; matrixmultiply needs them gathered first and the
    // result scattered back, and that copy is timed with it.
    let cols: Vec<u32> = (0..n as u32).filter(|j| j % 2 == 1).collect();
    for (label, m, k) in [
        ("W(200x50) H[:, class], LSTM class gates", 4 * D, D),
        ("W^T(50x200) dZ[:, class], its backward", D, 4 * D),
    ] {
        let a = Mat::from_fn(m, k, |i, j| ((i + 2 * j) % 7) as f32 * 0.01);
        let bm = Mat::from_fn(k, n, |i, j| ((i * 3 + j) % 5) as f32 * 0.01);
        let (mut c1, mut c2) = (Mat::zeros(m, n), Mat::zeros(m, n));
        let (mut bg, mut cg) = (Mat::zeros(k, cols.len()), Mat::zeros(m, cols.len()));
        let (t1, t2) = median_pair(
            budget,
            || commnet::nn::tensor::gemm_cols(&mut c1, 1.0, &a, &bm, &cols, 0.0),
            || {
                gather_cols(&mut bg, &bm, &cols);
                super::bench_reference::mm(&mut cg, &a, false, &bg, false, false);
                for (i, &j) in cols.iter().enumerate() {
                    c2.column_mut(j as usize).copy_from(&cg.column(i));
                }
            },
        );
        class_line(label, m * k * cols.len(), t1, t2);
    }

    {
        // The class's weight gradient, h[:, class] dZ[:, class]^T (50 x 200, inner over the class).
        let (m, nn) = (D, 4 * D);
        let a = Mat::from_fn(m, n, |i, j| ((i + 2 * j) % 7) as f32 * 0.01);
        let bm = Mat::from_fn(nn, n, |i, j| ((i * 3 + j) % 5) as f32 * 0.01);
        let (mut c1, mut c2) = (Mat::zeros(m, nn), Mat::zeros(m, nn));
        let (mut ag, mut bg) = (Mat::zeros(m, cols.len()), Mat::zeros(nn, cols.len()));
        let (t1, t2) = median_pair(
            budget,
            || commnet::nn::tensor::gemm_inner_cols(&mut c1, 1.0, &a, &bm, &cols, 0.0),
            || {
                gather_cols(&mut ag, &a, &cols);
                gather_cols(&mut bg, &bm, &cols);
                super::bench_reference::mm(&mut c2, &ag, false, &bg, true, false);
            },
        );
        let label = "h[:, class] dZ[:, class]^T, its weights";
        class_line(label, m * nn * cols.len(), t1, t2);
    }

    println!("== training throughput (environment + forward + backward + update), levers");
    let updates = if a.quick { 3 } else { 20 };
    for name in ["levers-commnet-reinforce", "levers-commnet-supervised"] {
        for threads in [1usize, 2] {
            let cfg = presets::load(name)?;
            let mut tr = Trainer::new(cfg, threads)?;
            let m = measure(&mut tr, updates)?;
            println!(
                "  {name:<28} {threads} thread{}: {:>9.0} episodes/s  {:>10.0} agent-steps/s  ({:.1} ms/update of {} episodes)",
                if threads == 1 { " " } else { "s" },
                m.episodes_per_s,
                m.agent_steps_per_s,
                m.seconds_per_update * 1e3,
                tr.cfg.train.episodes_per_update
            );
        }
    }
    println!(
        "== training throughput, traffic junction, B = 288 (alive agents only in agent-steps; columns: those the network evaluated, per slot)"
    );
    let updates = if a.quick { 2 } else { 10 };
    // The LSTM twice: with the code's truncated BPTT (the preset, original-code §5.3: each step crossed
    // by 2-3 backward passes) and with full BPTT (the paper's text, one pass per episode), so a
    // reader can set either against re-implementations that use one or the other.
    for (preset, full_bptt) in [
        ("traffic-medium-commnet-mlp", false),
        ("traffic-medium-commnet-lstm", false),
        ("traffic-medium-commnet-lstm", true),
        ("traffic-hard-commnet-rnn", false),
    ] {
        let label = format!("{preset}{}", if full_bptt { " full BPTT" } else { "" });
        for threads in [1usize, 2] {
            let mut per_h = Vec::new();
            for h in [0.0f64, 0.5, 1.0] {
                let mut tr = Trainer::new(load_preset(preset, full_bptt)?, threads)?;
                tr.set_hardness(h);
                let m = measure(&mut tr, updates)?;
                per_h.push(m.episodes_per_s);
                println!(
                    "  {label:<37} {threads} thread{} curriculum h = {h:.1}: {:>7.0} episodes/s  {:>9.0} agent-steps/s  ({:.0} ms/update, columns {:.0} %)",
                    if threads == 1 { " " } else { "s" },
                    m.episodes_per_s,
                    m.agent_steps_per_s,
                    m.seconds_per_update * 1e3,
                    m.columns * 100.0
                );
            }
            // The paper's protocol: 100 epochs at h = 0, 100 rising (about h = 0.5 on average), 100 at
            // h = 1; 100 updates of 288 episodes each.
            let secs: f64 = per_h.iter().map(|e| 100.0 * 100.0 * 288.0 / e).sum();
            println!(
                "  {label:<37} {threads} thread{}: full protocol (300 x 100 x 288 = 8.64M episodes) about {:.0} min, {:.0} episodes/s over it",
                if threads == 1 { " " } else { "s" },
                secs / 60.0,
                300.0 * 100.0 * 288.0 / secs
            );
        }
    }
    super::bench_comm::run(a.quick)?;
    super::bench_babi::rows(a.babi_dir.as_deref(), a.quick)?;
    combat_throughput(a.quick)
}

/// Combat training throughput (Table 3's protocol: 300 epochs of 100 updates of 288 games, no
/// curriculum) for CommNet-MLP and -LSTM, and the protocol's projected wall time. The machine
/// may be shared, so the rate per CPU-second is shown too, and the protocol's time on two idle
/// cores derived from it.
fn combat_throughput(quick: bool) -> Result<()> {
    println!(
        "== training throughput, combat 5 v 5, B = 288 (agent-steps: marines in play; per CPU-second: all threads' CPU time)"
    );
    let updates = if quick { 2 } else { 10 };
    const PROTOCOL: f64 = 300.0 * 100.0 * 288.0;
    for preset in ["combat-commnet-mlp", "combat-commnet-lstm"] {
        for threads in [1usize, 2] {
            let mut tr = Trainer::new(presets::load(preset)?, threads)?;
            let m = measure(&mut tr, updates)?;
            let cpu = m
                .episodes_per_cpu_s
                .map(|e| {
                    format!(
                        "{e:>6.0} episodes/CPU-s (protocol on {threads} idle core{}: {:.0} min)",
                        if threads == 1 { "" } else { "s" },
                        PROTOCOL / (e * threads as f64) / 60.0
                    )
                })
                .unwrap_or_default();
            println!(
                "  {preset:<20} {threads} thread{}: {:>6.0} episodes/s  {:>8.0} agent-steps/s  ({:.0} ms/update); 8.64M-game protocol about {:.0} min; {cpu}",
                if threads == 1 { " " } else { "s" },
                m.episodes_per_s,
                m.agent_steps_per_s,
                m.seconds_per_update * 1e3,
                PROTOCOL / m.episodes_per_s / 60.0,
            );
        }
    }
    Ok(())
}

/// A preset, with full BPTT (the paper's text) in place of its truncation if asked.
fn load_preset(name: &str, full_bptt: bool) -> Result<commnet::train::ExperimentConfig> {
    let mut cfg = presets::load(name)?;
    if full_bptt {
        cfg.train.bptt = Bptt::Full;
    }
    Ok(cfg)
}

/// What [`measure`] reports.
pub(super) struct Throughput {
    pub(super) episodes_per_s: f64,
    /// Alive agents only.
    pub(super) agent_steps_per_s: f64,
    seconds_per_update: f64,
    /// Columns the network evaluated per step, as a share of all slots (below 1 for recurrent
    /// models because untouched slots share a column; the alive share for feed-forward ones).
    columns: f64,
    /// Episodes per CPU-second of the whole process (every thread), where it can be read.
    episodes_per_cpu_s: Option<f64>,
}

/// Run `updates` updates after three warm-up ones.
pub(super) fn measure(tr: &mut Trainer, updates: usize) -> Result<Throughput> {
    // Warm-up: the tape's buffers grow to their working size over the first updates (page
    // faults measured: the same count after 2 updates as after 10), which a long training run
    // pays once; 3 updates leave the LSTM 15 % faster per update than 1 did.
    for _ in 0..3 {
        tr.update_once()?;
    }
    let start = Instant::now();
    let cpu0 = cpu_seconds();
    let mut eps = 0usize;
    let (mut agent_steps, mut columns, mut slot_steps) = (0u64, 0u64, 0u64);
    let n_slots = tr.model.spec.task.n_slots as u64;
    for _ in 0..updates {
        let s = tr.update_once()?;
        eps += s.episodes;
        agent_steps += s.agent_steps;
        columns += s.columns;
        slot_steps += s.episode_steps * n_slots;
    }
    let dt = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    Ok(Throughput {
        episodes_per_cpu_s: cpu.filter(|&c| c > 0.0).map(|c| eps as f64 / c),
        episodes_per_s: eps as f64 / dt,
        agent_steps_per_s: agent_steps as f64 / dt,
        seconds_per_update: dt / updates as f64,
        columns: columns as f64 / slot_steps.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference computes the same function as the tape version of the reference network:
    /// equal loss and gradients (to f32 summation order), so timing one against the other
    /// compares like with like. Small batch: 6 episodes x 10 agents.
    #[test]
    fn reference_gradients_match_the_tape() {
        let episodes = 6;
        let net = ReferenceNet::new(episodes * J);
        let input = shard_input(episodes);
        let mut tape = Tape::new();
        net.fwd_bwd(&mut tape, &input);
        let mut r = reference_net(episodes);
        r.step();
        for (i, (tg, rg)) in tape.param_grads().iter().zip(&r.g).enumerate() {
            let rg = rg.transpose();
            assert_eq!(tg.shape(), rg.shape(), "param {i}");
            let scale = tg.amax().max(1e-6);
            let diff = (tg - &rg).amax();
            assert!(
                diff <= 1e-4 * scale,
                "param {i}: max diff {diff} (scale {scale})"
            );
            assert!(
                tg.amax() > 0.0,
                "param {i}: zero gradient, the test would be vacuous"
            );
        }
    }
}
