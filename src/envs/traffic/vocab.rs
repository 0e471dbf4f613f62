//! The observation vocabulary, built exactly like the authors' `g_init_vocab`
//! (`games/init.lua`, original-code §2).
//!
//! One global list, in this order, with words already present skipped:
//! `nil, agent, agent1..agent5, goal, [talk1..talkK], ay1x1..ay10x10` (row-major), then for
//! traffic `block, route1..route12, ay{y}x{x} for y, x in 1..=14, agent1..agent10, gas, brake`,
//! and for the hard version also `ay` up to 18x18, `route1..route56`, `agent1..agent20`.
//! That gives 224 words for easy and medium and 406 for hard (plus K with discrete
//! communication). Word ids here are 0-based (the Lua ids minus one), so `nil` is 0.
//!
//! The order matters beyond the size: it fixes which input column of the encoder each word
//! uses, so weights are laid out as in the original.

use std::collections::HashMap;

use super::config::TrafficVersion;

/// An ordered, duplicate-free word list with a reverse index.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Vocab {
    words: Vec<String>,
    index: HashMap<String, u32>,
}

impl Vocab {
    fn new() -> Vocab {
        Vocab {
            words: Vec::new(),
            index: HashMap::new(),
        }
    }

    /// The code's `vocab_add`: append `word` unless it is already there.
    fn add(&mut self, word: String) {
        if !self.index.contains_key(&word) {
            self.index.insert(word.clone(), self.words.len() as u32);
            self.words.push(word);
        }
    }

    fn add_ay(&mut self, n: i32) {
        for y in 1..=n {
            for x in 1..=n {
                self.add(format!("ay{y}x{x}"));
            }
        }
    }

    /// The traffic vocabulary of `version`; `talk_words` = K discrete-communication words
    /// (`--nactions_comm`), inserted after `goal` only when K > 1, as in the code.
    pub fn traffic(version: TrafficVersion, talk_words: usize) -> Vocab {
        let mut v = Vocab::new();
        v.add("nil".into());
        v.add("agent".into());
        for i in 1..=5 {
            v.add(format!("agent{i}"));
        }
        v.add("goal".into());
        if talk_words > 1 {
            for i in 1..=talk_words {
                v.add(format!("talk{i}"));
            }
        }
        v.add_ay(10);
        v.add("block".into());
        for i in 1..=12 {
            v.add(format!("route{i}"));
        }
        v.add_ay(14);
        for i in 1..=10 {
            v.add(format!("agent{i}"));
        }
        v.add("gas".into());
        v.add("brake".into());
        if version == TrafficVersion::Hard {
            v.add_ay(18);
            for i in 1..=7 * 8 {
                v.add(format!("route{i}"));
            }
            for i in 1..=20 {
                v.add(format!("agent{i}"));
            }
        }
        v
    }

    /// Number of words (`nwords`).
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Always false: every vocabulary holds at least `nil`.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The 0-based id of `word`, if present.
    pub fn index_of(&self, word: &str) -> Option<u32> {
        self.index.get(word).copied()
    }

    /// The word with 0-based id `id`, if any.
    pub fn word(&self, id: u32) -> Option<&str> {
        self.words.get(id as usize).map(String::as_str)
    }

    /// All words in id order.
    pub fn words(&self) -> &[String] {
        &self.words
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vocab_sizes_match_the_original_code() {
        assert_eq!(Vocab::traffic(TrafficVersion::Easy, 0).len(), 224);
        assert_eq!(Vocab::traffic(TrafficVersion::Medium, 0).len(), 224);
        assert_eq!(Vocab::traffic(TrafficVersion::Hard, 0).len(), 406);
        // Discrete communication with K = 10 adds 10 (original-code §2: 234).
        assert_eq!(Vocab::traffic(TrafficVersion::Medium, 10).len(), 234);
        // K = 1 means no discrete communication in the code (`nactions_comm > 1`).
        assert_eq!(Vocab::traffic(TrafficVersion::Medium, 1).len(), 224);
    }

    #[test]
    fn vocab_order_matches_the_code() {
        let v = Vocab::traffic(TrafficVersion::Medium, 0);
        let id = |w: &str| v.index_of(w).unwrap();
        assert_eq!(id("nil"), 0);
        assert_eq!(id("agent"), 1);
        assert_eq!(id("agent1"), 2);
        assert_eq!(id("agent5"), 6);
        assert_eq!(id("goal"), 7);
        assert_eq!(id("ay1x1"), 8);
        assert_eq!(id("ay1x10"), 17);
        assert_eq!(id("ay2x1"), 18);
        assert_eq!(id("ay10x10"), 107);
        assert_eq!(id("block"), 108);
        assert_eq!(id("route1"), 109);
        assert_eq!(id("route12"), 120);
        // New 14x14 cells in row-major order: 4 per row for rows 1..10, then whole rows.
        assert_eq!(id("ay1x11"), 121);
        assert_eq!(id("ay1x14"), 124);
        assert_eq!(id("ay2x11"), 125);
        assert_eq!(id("ay10x14"), 160);
        assert_eq!(id("ay11x1"), 161);
        assert_eq!(id("ay14x14"), 216);
        assert_eq!(id("agent6"), 217);
        assert_eq!(id("agent10"), 221);
        assert_eq!(id("gas"), 222);
        assert_eq!(id("brake"), 223);
        assert_eq!(v.word(223), Some("brake"));
        assert_eq!(v.index_of("route13"), None);
        assert_eq!(v.index_of("agent11"), None);

        let h = Vocab::traffic(TrafficVersion::Hard, 0);
        let id = |w: &str| h.index_of(w).unwrap();
        assert_eq!(id("brake"), 223);
        assert_eq!(id("ay1x15"), 224);
        assert_eq!(id("ay14x18"), 224 + 14 * 4 - 1);
        assert_eq!(id("ay15x1"), 224 + 56);
        assert_eq!(id("ay18x18"), 351);
        assert_eq!(id("route13"), 352);
        assert_eq!(id("route56"), 395);
        assert_eq!(id("agent11"), 396);
        assert_eq!(id("agent20"), 405);

        let t = Vocab::traffic(TrafficVersion::Medium, 10);
        assert_eq!(t.index_of("talk1"), Some(8));
        assert_eq!(t.index_of("talk10"), Some(17));
        assert_eq!(t.index_of("ay1x1"), Some(18));
    }
}
