//! The tape's pool of node-gradient buffers.

use crate::nn::tensor::Mat;

/// A pool of released gradient buffers, most recently released last. Why: a backward pass
/// writes each node's gradient once and reads it once, one node later or a few; taking the
/// buffer just read (still in cache) for the next gradient, instead of the node's own buffer
/// last touched a whole pass ago, turns cold writes into warm ones, and the pool holds only
/// the gradients in flight rather than one per node of the tape. Small gradients (a loss, a
/// log-probability row) stay with their node: they gain nothing, and mixing them in would
/// make the search miss.
#[derive(Default)]
pub(super) struct Spare(std::collections::VecDeque<Mat>);

impl Spare {
    /// Gradients of fewer elements keep their node's buffer.
    const MIN: usize = 1024;
    /// Most buffers kept (far more than are ever in flight); beyond, the coldest is freed.
    const CAP: usize = 1024;

    fn capacity(m: &Mat) -> usize {
        m.data.as_vec().capacity()
    }

    /// Whether a gradient of `len` elements goes through the pool.
    fn pooled(len: usize) -> bool {
        len >= Self::MIN
    }

    /// A buffer for `need` elements: the most recently released whose capacity covers `need`
    /// without being more than twice it (nothing grows, and a large buffer is not spent on a
    /// small gradient).
    fn take(&mut self, need: usize) -> Option<Mat> {
        let k = self.0.iter().rposition(|m| {
            let c = Self::capacity(m);
            c >= need && c <= 2 * need + 64
        })?;
        self.0.remove(k)
    }

    /// Release a buffer just read (warm: taken first).
    fn put_warm(&mut self, m: Mat) {
        if self.0.len() >= Self::CAP {
            self.0.pop_front();
        }
        self.0.push_back(m);
    }

    /// Release a buffer not touched for a while (cold: taken last).
    pub(super) fn put_cold(&mut self, m: Mat) {
        if Self::capacity(&m) > 0 && self.0.len() < Self::CAP {
            self.0.push_front(m);
        }
    }

    /// Give `slot` a buffer of at least `need` elements for a gradient about to be written:
    /// a warm one from the pool if one fits (the slot's old buffer goes to the cold end).
    pub(super) fn refill(&mut self, slot: &mut Mat, need: usize) {
        if !Self::pooled(need) {
            return;
        }
        if let Some(m) = self.take(need) {
            let old = std::mem::replace(slot, m);
            self.put_cold(old);
        } else if Self::capacity(slot) < need {
            // A new buffer, with room for a few more columns than this step has: the column
            // count moves from step to step, and an exact fit would be outgrown, and a new
            // buffer made, over and over before the pool settled.
            let mut v: Vec<f32> = std::mem::take(slot).data.into();
            v.clear();
            v.reserve_exact(need + need / 4);
            *slot = Mat::from_vec(0, 0, v);
        }
    }

    /// Hand a node's gradient back after its last read: into the pool when it is large, else
    /// back to its node's slot.
    pub(super) fn release(&mut self, slot: &mut Mat, g: Mat) {
        if Self::pooled(g.len()) {
            self.put_warm(g);
        } else {
            *slot = g;
        }
    }
}
