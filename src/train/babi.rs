//! Training the bAbI model (Appendix E, docs/babi.md): cross-entropy summed over minibatches of
//! 32 questions drawn with replacement, Adam per tensor with per-tensor gradient clipping, the
//! last 10 % of the training questions held out, and the best-validation parameters kept.
//!
//! A minibatch is cut into `train.shards` fixed parts, each a forward and backward pass on its
//! own tape (on the thread pool), and the parts' gradients are summed in order: the result
//! depends on the shard count, never on the thread count. Minibatch b of epoch e is drawn from
//! a stream derived from (seed, e, b), so a resumed run draws what an uninterrupted one would.

use super::config::ExperimentConfig;
use super::seeds;
use crate::babi::{BabiData, BabiDataConfig, BabiError, Batch, EncodedQuestion};
use crate::model::babi::{BabiModel, BabiModelConfig, BabiScratch, argmax_cols};
use crate::nn::kernel::wide_fn;
use crate::nn::{Mat, Params, Tape};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use thiserror::Error;

/// A bAbI experiment's own settings (the `task` of its [`ExperimentConfig`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BabiConfig {
    pub data: BabiDataConfig,
    pub model: BabiModelConfig,
    pub train: BabiTrainConfig,
}

/// The norm a gradient tensor is clipped by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipNorm {
    /// Matlab's `norm` (the code): the largest singular value of a matrix, the 2-norm of a
    /// vector.
    Spectral,
    /// The Frobenius norm (sqrt of the sum of squares).
    Frobenius,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BabiTrainConfig {
    pub batch_size: usize,
    pub epochs: usize,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    /// Added to sqrt(v) (the code's Adam, original-code §5.8).
    pub eps: f32,
    /// Per-tensor clipping threshold (40; 0 = off).
    pub clip: f32,
    pub clip_norm: ClipNorm,
    /// The code's shared-table quirk: the story table, read by the encoder and by every hop,
    /// takes one Adam step and then one momentum-only step (zero gradient) per further module
    /// that reads it, its step counter advancing each time (docs/babi.md). Off: one Adam step.
    pub shared_table_steps: bool,
    /// Fixed parts of a minibatch, one forward and backward each (the summation order).
    pub shards: usize,
}

impl Default for BabiTrainConfig {
    fn default() -> Self {
        Self {
            batch_size: 32,
            epochs: 100,
            lr: 0.003,
            beta1: 0.9,
            beta2: 0.99,
            eps: 1e-6,
            clip: 40.0,
            clip_norm: ClipNorm::Spectral,
            shared_table_steps: true,
            shards: 2,
        }
    }
}

#[derive(Debug, Error)]
pub enum BabiTrainError {
    #[error(transparent)]
    Data(#[from] BabiError),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("non-finite loss at epoch {epoch}, batch {batch}; the update was not applied")]
    NonFinite { epoch: usize, batch: usize },
    #[error("checkpoint does not fit this model: {0}")]
    Checkpoint(String),
    #[error("could not start {0} worker threads: {1}")]
    Threads(usize, String),
}

/// One line of a bAbI run's `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BabiMetrics {
    pub epoch: usize,
    pub batches: usize,
    /// Mean cross-entropy per training question, and the fraction answered wrong.
    pub train_loss: f64,
    pub train_error: f64,
    pub valid_loss: f64,
    pub valid_error: f64,
    /// Validation error of each task (keys are task numbers).
    pub valid_task_error: BTreeMap<String, f64>,
    pub best_epoch: usize,
    pub best_valid_error: f64,
    /// Training questions per second (forward, backward and update).
    pub questions_per_s: f64,
    pub epoch_s: f64,
    pub wall_s: f64,
}

/// Loss and errors over a set of questions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub loss: f64,
    pub errors: u64,
    pub count: u64,
    /// Per task: (errors, count).
    pub tasks: BTreeMap<usize, (u64, u64)>,
}

impl Tally {
    fn add(&mut self, o: &Tally) {
        self.loss += o.loss;
        self.errors += o.errors;
        self.count += o.count;
        for (t, (e, c)) in &o.tasks {
            let x = self.tasks.entry(*t).or_default();
            x.0 += e;
            x.1 += c;
        }
    }

    pub fn error(&self) -> f64 {
        self.errors as f64 / self.count.max(1) as f64
    }

    pub fn mean_loss(&self) -> f64 {
        self.loss / self.count.max(1) as f64
    }

    pub fn task_errors(&self) -> BTreeMap<usize, f64> {
        self.tasks
            .iter()
            .map(|(t, (e, c))| (*t, *e as f64 / (*c).max(1) as f64))
            .collect()
    }
}

/// Everything a checkpoint holds besides tensors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BabiState {
    pub epoch: usize,
    /// Minibatches done in the epoch in progress, and their tally.
    pub batch: usize,
    pub partial: Tally,
    pub partial_s: f64,
    pub best_epoch: usize,
    pub best_valid_error: f64,
    /// Adam's step count per parameter tensor.
    pub steps: Vec<u64>,
    pub wall_s: f64,
    /// Hash of each data file read (a resume must read the same data).
    pub data_hashes: Vec<u64>,
}

/// One shard's workspace.
#[derive(Default)]
struct Worker {
    tape: Tape,
    batch: Batch,
    scratch: BabiScratch,
}

/// A bAbI training run in memory.
pub struct BabiTrainer {
    pub cfg: ExperimentConfig,
    pub babi: BabiConfig,
    pub data: BabiData,
    pub model: BabiModel,
    /// The parameters of the best validation error so far.
    pub best: Params,
    m: Vec<Mat>,
    v: Vec<Mat>,
    grads: Vec<Mat>,
    workers: Vec<Worker>,
    pool: rayon::ThreadPool,
    pub state: BabiState,
}

/// Stream label of the minibatch draws.
const BATCHES: u64 = 21;

impl BabiTrainer {
    /// Load the data, and build the model from the run seed.
    pub fn new(
        cfg: ExperimentConfig,
        babi: BabiConfig,
        threads: usize,
    ) -> Result<Self, BabiTrainError> {
        let t = &babi.train;
        if t.batch_size == 0 || t.shards == 0 || t.shards > t.batch_size {
            return Err(BabiTrainError::Config(
                "task.train.batch_size must be >= task.train.shards >= 1".into(),
            ));
        }
        if babi.model.hidden == 0 || babi.model.hops == 0 {
            return Err(BabiTrainError::Config(
                "task.model.hidden and task.model.hops must be at least 1".into(),
            ));
        }
        let data = BabiData::load(&babi.data)?;
        if data.train.is_empty() || data.valid.is_empty() {
            return Err(BabiTrainError::Config(
                "the training files hold too few questions for a validation split".into(),
            ));
        }
        let mut rng = SmallRng::seed_from_u64(seeds::derive(cfg.seed, seeds::INIT, 0, 0));
        let model = BabiModel::new(
            babi.model.clone(),
            data.vocab.len(),
            data.max_words,
            &mut rng,
        );
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| BabiTrainError::Threads(threads, e.to_string()))?;
        let state = BabiState {
            best_valid_error: f64::INFINITY,
            steps: vec![0; model.params.len()],
            data_hashes: data.files.iter().map(|f| f.hash).collect(),
            ..BabiState::default()
        };
        Ok(Self {
            m: model.params.zeros_like(),
            v: model.params.zeros_like(),
            grads: model.params.zeros_like(),
            best: model.params.clone(),
            workers: (0..babi.train.shards).map(|_| Worker::default()).collect(),
            cfg,
            babi,
            data,
            model,
            pool,
            state,
        })
    }

    /// Minibatches per epoch: floor(#train / batch), as the code's loop.
    pub fn batches_per_epoch(&self) -> usize {
        (self.data.train.len() / self.babi.train.batch_size).max(1)
    }

    /// The training questions of minibatch `b` of epoch `epoch` (1-based), drawn with
    /// replacement.
    pub fn draw(&self, epoch: usize, b: usize) -> Vec<u32> {
        let mut rng = SmallRng::seed_from_u64(seeds::derive(
            self.cfg.seed,
            BATCHES,
            epoch as u64,
            b as u64,
        ));
        let n = self.data.train.len() as u32;
        (0..self.babi.train.batch_size)
            .map(|_| rng.random_range(0..n))
            .collect()
    }

    /// One minibatch: forward and backward per shard, summed gradients, clipping, Adam.
    fn step(&mut self, idx: &[u32]) -> Result<Tally, BabiTrainError> {
        let s = self.workers.len();
        let (data, model) = (&self.data, &self.model);
        let tallies: Vec<Tally> = self.pool.install(|| {
            self.workers
                .par_iter_mut()
                .enumerate()
                .map(|(k, w)| {
                    let part = &idx[k * idx.len() / s..(k + 1) * idx.len() / s];
                    let qs = part.iter().map(|&i| &data.train[i as usize]);
                    pass(model, data, w, qs, true)
                })
                .collect()
        });
        let mut tally = Tally::default();
        for t in &tallies {
            tally.add(t);
        }
        if !tally.loss.is_finite() {
            return Err(BabiTrainError::NonFinite {
                epoch: self.state.epoch + 1,
                batch: self.state.batch,
            });
        }
        for (p, g) in self.grads.iter_mut().enumerate() {
            let gs = g.as_mut_slice();
            gs.copy_from_slice(self.workers[0].tape.param_grads()[p].as_slice());
            for w in &self.workers[1..] {
                for (o, &x) in gs.iter_mut().zip(w.tape.param_grads()[p].as_slice()) {
                    *o += x;
                }
            }
        }
        let t = self.babi.train.clone();
        let lut_s = self.model.lut_s.0;
        let extra = if t.shared_table_steps {
            self.model.story_table_uses() - 1
        } else {
            0
        };
        for p in 0..self.grads.len() {
            if t.clip > 0.0 {
                // The Frobenius norm bounds the spectral one: below the threshold, no clip.
                let f = frobenius(&self.grads[p]);
                let n = match t.clip_norm {
                    ClipNorm::Spectral if f > t.clip as f64 => spectral_norm(&self.grads[p]),
                    _ => f,
                };
                if n > t.clip as f64 {
                    let s = (t.clip as f64 / n) as f32;
                    self.grads[p]
                        .as_mut_slice()
                        .iter_mut()
                        .for_each(|x| *x *= s);
                }
            }
            let reps = 1 + if p == lut_s { extra } else { 0 };
            for r in 0..reps {
                if r == 1 {
                    self.grads[p].fill(0.0);
                }
                self.state.steps[p] += 1;
                adam(
                    &t,
                    self.state.steps[p],
                    &mut self.model.params.values_mut()[p],
                    &self.grads[p],
                    &mut self.m[p],
                    &mut self.v[p],
                );
            }
        }
        self.model.zero_nil();
        Ok(tally)
    }

    /// The epoch's next minibatch: drawn, stepped, and counted into the epoch's tally. Past the
    /// epoch's last minibatch it keeps drawing from the same epoch's stream (for `commnet bench`,
    /// which times steps and not epochs).
    pub fn train_batch(&mut self) -> Result<Tally, BabiTrainError> {
        let idx = self.draw(self.state.epoch + 1, self.state.batch);
        let t = self.step(&idx)?;
        self.state.partial.add(&t);
        self.state.batch += 1;
        Ok(t)
    }

    /// Loss and errors of `params` on questions (forward only, in fixed chunks).
    pub fn evaluate(&mut self, which: Split, best: bool) -> Tally {
        let (data, workers) = (&self.data, &mut self.workers);
        let qs: &[EncodedQuestion] = match which {
            Split::Valid => &data.valid,
            Split::Test => &data.test,
            Split::Train => &data.train,
        };
        let model = if best {
            let mut m = self.model.clone();
            m.params = self.best.clone();
            std::borrow::Cow::Owned(m)
        } else {
            std::borrow::Cow::Borrowed(&self.model)
        };
        let s = workers.len();
        let chunk = self.babi.train.batch_size;
        let tallies: Vec<Tally> = self.pool.install(|| {
            workers
                .par_iter_mut()
                .enumerate()
                .map(|(k, w)| {
                    let part = &qs[k * qs.len() / s..(k + 1) * qs.len() / s];
                    let mut t = Tally::default();
                    for c in part.chunks(chunk) {
                        t.add(&pass(&model, data, w, c.iter(), false));
                    }
                    t
                })
                .collect()
        });
        let mut t = Tally::default();
        tallies.iter().for_each(|x| t.add(x));
        t
    }

    /// Run (the rest of) one epoch. `Ok(None)` when `stop` was raised: the state then holds the
    /// exact point reached, and a resume finishes the epoch as an uninterrupted run would.
    pub fn run_epoch(&mut self, stop: &AtomicBool) -> Result<Option<BabiMetrics>, BabiTrainError> {
        let epoch = self.state.epoch + 1;
        let nb = self.batches_per_epoch();
        let start = Instant::now();
        let base_s = self.state.partial_s;
        while self.state.batch < nb {
            if stop.load(Ordering::Relaxed) {
                let elapsed = start.elapsed().as_secs_f64();
                self.state.partial_s = base_s + elapsed;
                self.state.wall_s += elapsed;
                return Ok(None);
            }
            self.train_batch()?;
        }
        let train_s = base_s + start.elapsed().as_secs_f64();
        let valid = self.evaluate(Split::Valid, false);
        let ve = valid.error();
        if ve < self.state.best_valid_error {
            self.state.best_valid_error = ve;
            self.state.best_epoch = epoch;
            self.best.clone_from(&self.model.params);
        }
        let epoch_s = base_s + start.elapsed().as_secs_f64();
        self.state.wall_s += start.elapsed().as_secs_f64();
        let tr = std::mem::take(&mut self.state.partial);
        let m = BabiMetrics {
            epoch,
            batches: nb,
            train_loss: tr.mean_loss(),
            train_error: tr.error(),
            valid_loss: valid.mean_loss(),
            valid_error: ve,
            valid_task_error: valid
                .task_errors()
                .into_iter()
                .map(|(t, e)| (t.to_string(), e))
                .collect(),
            best_epoch: self.state.best_epoch,
            best_valid_error: self.state.best_valid_error,
            questions_per_s: tr.count as f64 / train_s.max(1e-9),
            epoch_s,
            wall_s: self.state.wall_s,
        };
        self.state.epoch = epoch;
        self.state.batch = 0;
        self.state.partial_s = 0.0;
        Ok(Some(m))
    }

    /// Adam's first and second moments, in parameter order.
    pub fn moments(&self) -> (&[Mat], &[Mat]) {
        (&self.m, &self.v)
    }

    /// Put back a checkpoint's state: tensors by name (`param/`, `best/`, `m/`, `v/`).
    pub fn restore(
        &mut self,
        state: BabiState,
        tensors: Vec<(String, Mat)>,
    ) -> Result<(), BabiTrainError> {
        if state.data_hashes != self.state.data_hashes {
            return Err(BabiTrainError::Checkpoint(
                "the bAbI files differ from the ones this run was trained on".into(),
            ));
        }
        if state.steps.len() != self.model.params.len() {
            return Err(BabiTrainError::Checkpoint("parameter count differs".into()));
        }
        let mut seen = 0;
        let mut moments = 0;
        for (name, m) in tensors {
            let (kind, pname) = name
                .split_once('/')
                .ok_or_else(|| BabiTrainError::Checkpoint(format!("bad tensor name {name}")))?;
            let id = self
                .model
                .params
                .find(pname)
                .ok_or_else(|| BabiTrainError::Checkpoint(format!("unknown tensor {name}")))?;
            if m.shape() != self.model.params.get(id).shape() {
                return Err(BabiTrainError::Checkpoint(format!("{name}: shape differs")));
            }
            match kind {
                "param" => *self.model.params.get_mut(id) = m,
                "best" => *self.best.get_mut(id) = m,
                "m" => {
                    self.m[id.0] = m;
                    moments += 1;
                }
                "v" => {
                    self.v[id.0] = m;
                    moments += 1;
                }
                _ => return Err(BabiTrainError::Checkpoint(format!("unknown tensor {name}"))),
            }
            seen += 1;
        }
        // A finished record's checkpoint keeps no Adam moments (`reproduce` strips them): the
        // current and best parameters are enough to test, and a finished run trains no further.
        let n = self.model.params.len();
        if seen != 4 * n && !(moments == 0 && seen == 2 * n) {
            return Err(BabiTrainError::Checkpoint("tensors missing".into()));
        }
        self.state = state;
        Ok(())
    }
}

/// Which questions to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Valid,
    Test,
}

/// Forward (and with `learn`, backward into the worker's tape) over some questions.
fn pass<'a>(
    model: &BabiModel,
    data: &BabiData,
    w: &mut Worker,
    qs: impl Iterator<Item = &'a EncodedQuestion>,
    learn: bool,
) -> Tally {
    crate::nn::tensor::flush_denormals();
    w.batch.fill(data, qs);
    if learn {
        w.tape.zero_param_grads();
    }
    let mut g = w.tape.graph(&model.params);
    let out = model.forward(&mut g, &w.batch, &mut w.scratch);
    let loss = g.value(out.loss)[(0, 0)] as f64;
    let pred = argmax_cols(g.value(out.log_probs));
    if learn {
        g.backward(out.loss);
    }
    let mut t = Tally {
        loss,
        count: pred.len() as u64,
        ..Tally::default()
    };
    for ((&p, &a), &task) in pred.iter().zip(&w.batch.answers).zip(&w.batch.tasks) {
        let e = t.tasks.entry(task as usize).or_default();
        e.1 += 1;
        if p != a {
            t.errors += 1;
            e.0 += 1;
        }
    }
    t
}

/// The code's Adam step (original-code §5.8): `p -= lr sqrt(1 - b2^t) / (1 - b1^t) m / (sqrt(v) + eps)`.
fn adam(t: &BabiTrainConfig, step: u64, p: &mut Mat, g: &Mat, m: &mut Mat, v: &mut Mat) {
    let (b1, b2) = (t.beta1, t.beta2);
    let c1 = 1.0 - b1.powi(step as i32);
    let c2 = 1.0 - b2.powi(step as i32);
    let rate = t.lr * c2.sqrt() / c1;
    let s = [b1, b2, rate, t.eps];
    adam_loop(
        p.as_mut_slice(),
        g.as_slice(),
        m.as_mut_slice(),
        v.as_mut_slice(),
        s,
    );
}

wide_fn! {
    /// [`adam`]'s elementwise loop, 8 lanes wide on AVX2 (the same operations in the same
    /// order: the same bits). `s` is (beta1, beta2, rate, eps).
    fn adam_loop(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: [f32; 4]) {
        let [b1, b2, rate, eps] = s;
        let it = p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut());
        for (((p, &g), m), v) in it {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= rate * *m / (v.sqrt() + eps);
        }
    }
}

pub fn frobenius(g: &Mat) -> f64 {
    dot_f32(g.as_slice(), g.as_slice()).sqrt()
}

wide_fn! {
    /// `sum_i a_i b_i` in f64, in four interleaved partial sums (lanes i mod 4), so that the
    /// loop vectorises: a fixed order, the same on every machine.
    fn dot_f32_into(a: &[f32], b: &[f32], out: &mut f64) {
        let mut acc = [0.0f64; 4];
        let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for k in 0..4 {
                acc[k] += x[k] as f64 * y[k] as f64;
            }
        }
        for (k, (&x, &y)) in ra.iter().zip(rb).enumerate() {
            acc[k] += x as f64 * y as f64;
        }
        *out = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    }
}

fn dot_f32(a: &[f32], b: &[f32]) -> f64 {
    let mut out = 0.0;
    dot_f32_into(a, b, &mut out);
    out
}

wide_fn! {
    /// One power-iteration step `x <- G^T (G x)` (G r x c column-major, `y` the r-vector in
    /// between), each dot product in four interleaved partial sums as in [`dot_f32_into`].
    fn gram_step(gs: &[f32], r: usize, x: &mut [f64], y: &mut [f64]) {
        y.iter_mut().for_each(|a| *a = 0.0);
        for (col, &xj) in gs.chunks_exact(r).zip(x.iter()) {
            for (o, &v) in y.iter_mut().zip(col) {
                *o += v as f64 * xj;
            }
        }
        for (col, xj) in gs.chunks_exact(r).zip(x.iter_mut()) {
            let mut acc = [0.0f64; 4];
            let (cc, cy) = (col.chunks_exact(4), y.chunks_exact(4));
            let (rc, ry) = (cc.remainder(), cy.remainder());
            for (a, b) in cc.zip(cy) {
                for k in 0..4 {
                    acc[k] += a[k] as f64 * b[k];
                }
            }
            for (k, (&a, &b)) in rc.iter().zip(ry).enumerate() {
                acc[k] += a as f64 * b;
            }
            *xj = (acc[0] + acc[1]) + (acc[2] + acc[3]);
        }
    }
}

/// The largest singular value (power iteration on G^T G from a fixed start; a vector's 2-norm).
/// Only needed above the threshold: the Frobenius norm bounds it, so callers may skip it.
pub fn spectral_norm(g: &Mat) -> f64 {
    let f = frobenius(g);
    let (r, c) = g.shape();
    if r <= 1 || c <= 1 || f == 0.0 {
        return f;
    }
    let gs = g.as_slice();
    let mut x: Vec<f64> = (0..c)
        .map(|i| 1.0 + ((i * 7919) % 13) as f64 / 13.0)
        .collect();
    let mut y = vec![0.0f64; r];
    let mut sigma = 0.0;
    for _ in 0..200 {
        let nx = x.iter().map(|a| a * a).sum::<f64>().sqrt();
        x.iter_mut().for_each(|a| *a /= nx);
        gram_step(gs, r, &mut x, &mut y);
        let s = x.iter().map(|a| a * a).sum::<f64>().sqrt().sqrt();
        if (s - sigma).abs() <= 1e-9 * s {
            return s;
        }
        sigma = s;
    }
    sigma
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_norm_is_the_largest_singular_value() {
        // [[3, 0], [4, 5]]: singular values sqrt(45) and sqrt(5).
        let g = Mat::from_row_slice(2, 2, &[3.0, 0.0, 4.0, 5.0]);
        assert!((spectral_norm(&g) - 45f64.sqrt()).abs() < 1e-6);
        assert!((frobenius(&g) - 50f64.sqrt()).abs() < 1e-9);
        let v = Mat::from_column_slice(3, 1, &[1.0, 2.0, 2.0]);
        assert_eq!(spectral_norm(&v), 3.0);
    }

    #[test]
    fn adam_is_the_codes_bias_corrected_step() {
        let t = BabiTrainConfig::default();
        let mut p = Mat::from_element(1, 1, 1.0);
        let (mut m, mut v) = (Mat::zeros(1, 1), Mat::zeros(1, 1));
        adam(&t, 1, &mut p, &Mat::from_element(1, 1, 2.0), &mut m, &mut v);
        // m = 0.2, v = 0.04; step = 0.003 sqrt(0.01) / 0.1 * 0.2 / (0.2 + 1e-6).
        let want = 1.0 - 0.003 * 0.1 / 0.1 * 0.2 / (0.2 + 1e-6);
        assert!((p[(0, 0)] - want as f32).abs() < 1e-7, "{}", p[(0, 0)]);
    }
}
