//! A reverse-mode autodiff tape of coarse, fused ops.
//!
//! Model code is written once as a forward pass on a [`Graph`]; every op runs eagerly and records
//! itself, and [`Graph::backward`] walks the record in reverse. The ops are deliberately coarse
//! (a whole linear layer, an embedding bag, the masked communication mean, the LSTM's
//! communication product [`Graph::hear_linear`], an LSTM cell) so that a CommNet step is a few
//! dozen nodes, not thousands.
//!
//! Speed rules (decisions §7.1): a [`Tape`] is a workspace reused from step to step: node
//! values, gradients and the small index arenas keep their allocations, so after the first
//! forward nothing is allocated; every product goes through [`gemm`](super::gemm); gradients are
//! written with `beta = 0` on their first contribution instead of zeroing buffers; `tanh` is the
//! rational one.
//!
//! Layout: one column per agent (see [`super::tensor`]).
//!
//! The files: the record (`op`: the op enum and the backward's dispatch), the workspace and
//! the forward's bookkeeping (`graph`), the backward sweep (`backward`), what an op's backward
//! reads and writes (`sink`), the gradient buffer pool (`pool`); then one file per op family,
//! each op's forward next to its backward: `dense` (linear layers, embedding bags, biases),
//! `elementwise`, `layout` (concatenation, slices, reshapes, column gathers), `comm` (the
//! communication graph and its mean), `hear` (the LSTM's fused communication product), `attention` (targeted communication's
//! softmax read), `lstm`
//! (the cell) and `losses` (log-softmax, gathers and the scalar losses). Adding an op means a
//! variant in `op` and its forward and backward in its family's file.

mod attention;
mod backward;
mod comm;
mod dense;
mod elementwise;
mod graph;
mod hear;
mod layout;
mod losses;
mod lstm;
mod op;
mod pool;
mod sink;

pub use attention::AttentionWeights;
pub use comm::CommGraph;
pub use graph::{Graph, Tape};

/// A node of the tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(u32);

impl Var {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// A range in one of the tape's arenas.
#[derive(Clone, Copy, Debug)]
struct Span {
    start: u32,
    len: u32,
}

impl Span {
    fn range(self) -> std::ops::Range<usize> {
        self.start as usize..(self.start + self.len) as usize
    }
}
