//! The combat observation vocabulary: the authors' global word list (docs/combat.md,
//! "Observation"), extended with the `agent{k}` words a larger team needs.
//!
//! In order, duplicates skipped: `nil, agent, agent1..agent5, goal, ay1x1..ay10x10`, then the
//! combat words `agent6..agent10, marine, health-3..health10, shields0..2, mana0..2,
//! cooldown0..5, team1..team5`, then `ay{y}x{x}` up to the map side, and last `agent11..agent{2m}`
//! when the two teams hold more than ten units. For m <= 5 on the 15x15 map this is the code's
//! list of 270 words, in the code's order (so an encoder's columns line up with the original's);
//! the code itself stops at `agent10`, which is why its m = 10 game cannot start.

use std::collections::HashMap;

/// An ordered, duplicate-free word list with a reverse index.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CombatVocab {
    words: Vec<String>,
    index: HashMap<String, u32>,
}

impl CombatVocab {
    /// The vocabulary for `units` units (both teams) on a `size` x `size` map.
    pub fn new(units: usize, size: usize) -> CombatVocab {
        let mut v = CombatVocab {
            words: Vec::new(),
            index: HashMap::new(),
        };
        v.add("nil");
        v.add("agent");
        (1..=5).for_each(|i| v.add(&format!("agent{i}")));
        v.add("goal");
        v.add_ay(10);
        (6..=10).for_each(|i| v.add(&format!("agent{i}")));
        v.add("marine");
        (-3..=10).for_each(|h| v.add(&format!("health{h}")));
        (0..=2).for_each(|s| v.add(&format!("shields{s}")));
        (0..=2).for_each(|s| v.add(&format!("mana{s}")));
        (0..=5).for_each(|c| v.add(&format!("cooldown{c}")));
        (1..=5).for_each(|t| v.add(&format!("team{t}")));
        v.add_ay(size);
        (11..=units).for_each(|i| v.add(&format!("agent{i}")));
        v
    }

    fn add(&mut self, word: &str) {
        if !self.index.contains_key(word) {
            self.index.insert(word.to_string(), self.words.len() as u32);
            self.words.push(word.to_string());
        }
    }

    fn add_ay(&mut self, n: usize) {
        for y in 1..=n {
            for x in 1..=n {
                self.add(&format!("ay{y}x{x}"));
            }
        }
    }

    /// Number of words.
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_and_order_match_the_code() {
        let v = CombatVocab::new(10, 15);
        assert_eq!(v.len(), 270);
        let id = |w: &str| v.index_of(w).unwrap();
        assert_eq!(id("nil"), 0);
        assert_eq!(id("agent5"), 6);
        assert_eq!(id("goal"), 7);
        assert_eq!(id("ay10x10"), 107);
        assert_eq!(id("agent6"), 108);
        assert_eq!(id("agent10"), 112);
        assert_eq!(id("marine"), 113);
        assert_eq!(id("health-3"), 114);
        assert_eq!(id("health10"), 127);
        assert_eq!(id("shields0"), 128);
        assert_eq!(id("mana0"), 131);
        assert_eq!(id("cooldown0"), 134);
        assert_eq!(id("team1"), 140);
        assert_eq!(id("team5"), 144);
        assert_eq!(id("ay1x11"), 145);
        assert_eq!(id("ay15x15"), 269);
        assert_eq!(v.word(269), Some("ay15x15"));
        assert_eq!(v.index_of("agent11"), None);
        // Smaller teams use the same list; larger ones append their unit words.
        assert_eq!(CombatVocab::new(6, 15), v);
        let big = CombatVocab::new(40, 15);
        assert_eq!(big.len(), 300);
        assert_eq!(big.index_of("agent11"), Some(270));
        assert_eq!(big.index_of("agent40"), Some(299));
    }
}
