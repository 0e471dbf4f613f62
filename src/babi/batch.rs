//! A minibatch of questions as the model reads it: one column per agent (sentence), the agents
//! of a question adjacent, and every word as a (position, word) pair.
//!
//! Why pairs: the position encoding weighs word `w` at position `j` by the column `l_j`
//! (docs/babi.md), so a sentence's encoding is an embedding bag over "positioned words". The
//! batch lists the distinct pairs it uses; the model forms their weighted embeddings once per
//! pass (a few hundred columns) and every sentence's encoding is then a plain bag over them.

use super::data::{BabiData, EncodedQuestion};

/// The distinct (position, word) pairs of a batch, for one embedding table.
#[derive(Clone, Debug, Default)]
pub struct Pairs {
    /// Word and 0-based position of each pair.
    pub word: Vec<u32>,
    pub pos: Vec<u32>,
    /// Bag j is `idx[offsets[j]..offsets[j + 1]]`, indices into the pairs.
    pub offsets: Vec<u32>,
    pub idx: Vec<u32>,
    /// `map[pos * vocab + word]`: the pair's index, or `u32::MAX`.
    map: Vec<u32>,
    vocab: usize,
}

impl Pairs {
    fn clear(&mut self, vocab: usize, max_words: usize) {
        if self.vocab != vocab || self.map.len() != vocab * max_words {
            self.vocab = vocab;
            self.map.clear();
            self.map.resize(vocab * max_words, u32::MAX);
        } else {
            for (&w, &p) in self.word.iter().zip(&self.pos) {
                self.map[p as usize * vocab + w as usize] = u32::MAX;
            }
        }
        self.word.clear();
        self.pos.clear();
        self.offsets.clear();
        self.offsets.push(0);
        self.idx.clear();
    }

    fn push_word(&mut self, pos: usize, word: u32) {
        let slot = &mut self.map[pos * self.vocab + word as usize];
        if *slot == u32::MAX {
            *slot = self.word.len() as u32;
            self.word.push(word);
            self.pos.push(pos as u32);
        }
        self.idx.push(*slot);
    }

    fn end_bag(&mut self) {
        self.offsets.push(self.idx.len() as u32);
    }

    /// Number of bags.
    pub fn n_bags(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

/// One minibatch. Built in place and reused (allocations are kept).
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// The agents (columns) of question b are `groups[b]`.
    pub groups: Vec<std::ops::Range<usize>>,
    /// The question of each agent.
    pub row_question: Vec<u32>,
    /// Sentences, one bag per agent (words at their positions, the time word in the last slot).
    pub sentences: Pairs,
    /// Questions, one bag per question.
    pub questions: Pairs,
    pub answers: Vec<u32>,
    /// Task of each question.
    pub tasks: Vec<u32>,
}

impl Batch {
    pub fn n_questions(&self) -> usize {
        self.answers.len()
    }

    pub fn n_agents(&self) -> usize {
        self.row_question.len()
    }

    /// Fill with `questions` of `data`.
    pub fn fill<'a>(
        &mut self,
        data: &BabiData,
        questions: impl IntoIterator<Item = &'a EncodedQuestion>,
    ) {
        self.clear(data);
        for (b, q) in questions.into_iter().enumerate() {
            self.push(data, b, q, &[]);
        }
    }

    /// Fill with the one question `q`, without the agents `hidden` marks (indexed as
    /// [`EncodedQuestion::agents`]): a hidden agent is absent as padding is, neither heard nor
    /// summed into the answer, and the others keep their time words.
    pub fn fill_masked(&mut self, data: &BabiData, q: &EncodedQuestion, hidden: &[bool]) {
        self.clear(data);
        self.push(data, 0, q, hidden);
    }

    fn clear(&mut self, data: &BabiData) {
        let v = data.vocab.len();
        let w = data.max_words;
        self.sentences.clear(v, w);
        self.questions.clear(v, w);
        self.groups.clear();
        self.row_question.clear();
        self.answers.clear();
        self.tasks.clear();
    }

    /// Question `q` as question `b` of the batch, its agents but the `hidden` ones.
    fn push(&mut self, data: &BabiData, b: usize, q: &EncodedQuestion, hidden: &[bool]) {
        let w = data.max_words;
        let agents = q.agents(data.max_sentences);
        let n = agents.len();
        let first = self.row_question.len();
        for (i, k) in agents.enumerate() {
            if hidden.get(i).copied().unwrap_or(false) {
                continue;
            }
            for (pos, &word) in data.sentence(q.story, k).iter().enumerate() {
                self.sentences.push_word(pos, word);
            }
            if data.time_words {
                self.sentences.push_word(w - 1, data.vocab.time_word(n - i));
            }
            self.sentences.end_bag();
            self.row_question.push(b as u32);
        }
        self.groups.push(first..self.row_question.len());
        for (pos, &word) in q.words.iter().enumerate() {
            self.questions.push_word(pos, word);
        }
        self.questions.end_bag();
        self.answers.push(q.answer);
        self.tasks.push(q.task as u32);
    }
}
