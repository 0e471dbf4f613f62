//! A task's data as word indices: the vocabulary, the stories, and the train / validation / test
//! questions (Appendix E's `{s_1, ..., s_J, q, y*}`).

use super::loader::{BabiError, TaskFile, find_task, read_task_file};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::PathBuf;

/// Which data, and how a story becomes agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BabiDataConfig {
    /// The bAbI folder (`--babi-dir` or `COMMNET_BABI_DIR` fill it when a run is created).
    pub dir: Option<PathBuf>,
    /// Subfolder of a v1.2 tarball's root to read (`en-10k`: the paper's 10K results).
    pub set: String,
    /// Subfolder to take a training file from when `set` lacks it (`en`: some copies of v1.2's
    /// `en-10k/` have no task-3 training file; its `en/` file is the first 1,000 questions).
    pub fallback_set: Option<String>,
    /// Tasks 1-20: one task (the paper) or several trained jointly.
    pub tasks: Vec<usize>,
    /// The last fraction of each task's training questions held out for validation.
    pub valid_fraction: f64,
    /// One agent per sentence, the last `max_sentences` of the story at most (50, original-code §4.7).
    pub max_sentences: usize,
    /// Append the time word "t = J - j + 1" to sentence j (Appendix E; the code's `enable_time`).
    pub time_words: bool,
}

impl Default for BabiDataConfig {
    fn default() -> Self {
        Self {
            dir: None,
            set: "en-10k".into(),
            fallback_set: None,
            tasks: vec![1],
            valid_fraction: 0.1,
            max_sentences: 50,
            time_words: true,
        }
    }
}

impl BabiDataConfig {
    pub fn validate(&self) -> Result<(), BabiError> {
        let bad = |m: String| Err(BabiError::Invalid(m));
        if self.tasks.is_empty() {
            return bad("task.data.tasks: name at least one task (1-20)".into());
        }
        if let Some(t) = self.tasks.iter().find(|&&t| !(1..=20).contains(&t)) {
            return bad(format!("task.data.tasks: {t} is not a bAbI task (1-20)"));
        }
        if !(0.0..1.0).contains(&self.valid_fraction) {
            return bad("task.data.valid_fraction must be in [0, 1)".into());
        }
        if self.max_sentences == 0 {
            return bad("task.data.max_sentences must be at least 1".into());
        }
        Ok(())
    }
}

/// Word 0 of every vocabulary: padding, whose embedding is kept at zero.
pub const NIL: u32 = 0;

/// Words in order of first appearance (training files, then test files), `nil` first, then the
/// time words `t=1 .. t=n_time`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Vocab {
    pub words: Vec<String>,
    index: HashMap<String, u32>,
    /// Number of ordinary words (nil included); time word t is `n_words + t - 1`.
    pub n_words: usize,
    pub n_time: usize,
}

impl Vocab {
    fn new() -> Self {
        let mut v = Self::default();
        v.add("nil");
        v
    }

    fn add(&mut self, w: &str) -> u32 {
        if let Some(&i) = self.index.get(w) {
            return i;
        }
        let i = self.words.len() as u32;
        self.words.push(w.to_string());
        self.index.insert(w.to_string(), i);
        i
    }

    pub fn get(&self, w: &str) -> Option<u32> {
        self.index.get(w).copied()
    }

    /// Every index, time words included: the embedding tables' and the decoder's size.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The index of time word t (1 = the last sentence before the question).
    pub fn time_word(&self, t: usize) -> u32 {
        debug_assert!((1..=self.n_time).contains(&t));
        (self.n_words + t - 1) as u32
    }
}

/// One question, as indices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedQuestion {
    pub task: usize,
    /// Index into [`BabiData::stories`].
    pub story: u32,
    /// Statements of the story before the question.
    pub context: u32,
    pub words: Vec<u32>,
    pub answer: u32,
    /// Supporting facts (statement indices in the story).
    pub supporting: Vec<u32>,
}

impl EncodedQuestion {
    /// The statements this question's agents read: the last `max_sentences` of its context.
    pub fn agents(&self, max_sentences: usize) -> std::ops::Range<usize> {
        let n = self.context as usize;
        n.saturating_sub(max_sentences)..n
    }
}

/// A file that was read, for the run's record.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileInfo {
    pub task: usize,
    pub path: PathBuf,
    pub questions: usize,
    pub hash: u64,
}

/// Everything a bAbI run reads.
#[derive(Clone, Debug, PartialEq)]
pub struct BabiData {
    pub vocab: Vocab,
    /// Longest sentence or question in words, plus one slot for the time word: the `W` of the
    /// position encoding (the time word sits in the last slot, as in the code).
    pub max_words: usize,
    pub max_sentences: usize,
    pub time_words: bool,
    pub stories: Vec<Vec<Vec<u32>>>,
    pub train: Vec<EncodedQuestion>,
    pub valid: Vec<EncodedQuestion>,
    pub test: Vec<EncodedQuestion>,
    pub files: Vec<FileInfo>,
    pub tasks: Vec<usize>,
}

impl BabiData {
    /// Find, read and encode the configured tasks.
    pub fn load(cfg: &BabiDataConfig) -> Result<Self, BabiError> {
        cfg.validate()?;
        let dir = cfg.dir.as_deref().ok_or(BabiError::NoDir)?;
        let mut train = Vec::new();
        let mut test = Vec::new();
        for &t in &cfg.tasks {
            let p = find_task(dir, &cfg.set, cfg.fallback_set.as_deref(), t)?;
            train.push((t, read_task_file(&p.train)?));
            test.push((t, read_task_file(&p.test)?));
        }
        Ok(Self::from_files(cfg, &train, &test))
    }

    /// Encode parsed files (`(task, file)` pairs): the vocabulary follows the training files,
    /// then the test files; the last `valid_fraction` of each task's training questions (in
    /// file order) are the validation set.
    pub fn from_files(
        cfg: &BabiDataConfig,
        train_files: &[(usize, TaskFile)],
        test_files: &[(usize, TaskFile)],
    ) -> Self {
        let mut vocab = Vocab::new();
        let mut stories = Vec::new();
        let mut files = Vec::new();
        let mut max_words = 0;
        let mut max_context = 0;
        let mut encode = |task: usize, f: &TaskFile, out: &mut Vec<EncodedQuestion>| {
            for s in &f.stories {
                let sid = stories.len() as u32;
                let mut sents = Vec::with_capacity(s.sentences.len());
                let mut q_iter = s.questions.iter().peekable();
                // Words enter the vocabulary in file order, as the authors' parser adds them.
                for (k, sent) in s.sentences.iter().enumerate() {
                    while let Some(q) = q_iter.next_if(|q| q.context == k) {
                        out.push(encode_q(&mut vocab, task, sid, q));
                    }
                    max_words = max_words.max(sent.len());
                    sents.push(sent.iter().map(|w| vocab.add(w)).collect());
                }
                for q in q_iter {
                    out.push(encode_q(&mut vocab, task, sid, q));
                }
                for q in &s.questions {
                    max_words = max_words.max(q.words.len());
                    max_context = max_context.max(q.context);
                }
                stories.push(sents);
            }
            files.push(FileInfo {
                task,
                path: f.path.clone(),
                questions: f.n_questions(),
                hash: f.hash,
            });
        };
        let mut train_all = Vec::new();
        let mut valid = Vec::new();
        for (task, f) in train_files {
            let mut qs = Vec::new();
            encode(*task, f, &mut qs);
            let n_train = ((1.0 - cfg.valid_fraction) * qs.len() as f64).floor() as usize;
            valid.extend(qs.drain(n_train..));
            train_all.extend(qs);
        }
        let mut test = Vec::new();
        for (task, f) in test_files {
            encode(*task, f, &mut test);
        }
        vocab.n_words = vocab.words.len();
        if cfg.time_words {
            vocab.n_time = cfg.max_sentences.min(max_context).max(1);
            for t in 1..=vocab.n_time {
                vocab.add(&format!("t={t}"));
            }
        }
        let mut tasks = cfg.tasks.clone();
        tasks.sort_unstable();
        tasks.dedup();
        Self {
            vocab,
            max_words: max_words.max(1) + cfg.time_words as usize,
            max_sentences: cfg.max_sentences,
            time_words: cfg.time_words,
            stories,
            train: train_all,
            valid,
            test,
            files,
            tasks,
        }
    }

    /// The words of statement `k` of story `s`.
    pub fn sentence(&self, s: u32, k: usize) -> &[u32] {
        &self.stories[s as usize][k]
    }
}

fn encode_q(
    vocab: &mut Vocab,
    task: usize,
    story: u32,
    q: &super::loader::Question,
) -> EncodedQuestion {
    let words = q.words.iter().map(|w| vocab.add(w)).collect();
    EncodedQuestion {
        task,
        story,
        context: q.context as u32,
        words,
        answer: vocab.add(&q.answer),
        supporting: q.supporting.iter().map(|&k| k as u32).collect(),
    }
}
