//! The issue's "rollout, loss and update must not allocate per agent or per step in the hot
//! loop", measured: a counting global allocator (this test binary only) counts every heap
//! allocation of whole training updates once the buffers have grown to their working size.
//!
//! An update of the traffic presets runs 40 steps over hundreds of agents, so one allocation per
//! step would cost at least 40 per update, and one per agent thousands. What is left is per
//! update: the shard plans and statistics the trainer collects (3-6 measured at the time of
//! writing, 44-53 with one injected `Vec::with_capacity(1)` per step).

use commnet::train::{Trainer, presets};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is atomic.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations of each of `n` updates, after `warm` updates at the final curriculum.
fn allocations_per_update(preset: &str, threads: usize, warm: usize, n: usize) -> Vec<u64> {
    let cfg = presets::load(preset)
        .unwrap()
        .with_overrides(&["train.episodes_per_update=32".into(), "seed=5".into()])
        .unwrap();
    let mut tr = Trainer::new(cfg, threads).unwrap();
    tr.set_hardness(1.0);
    for _ in 0..warm {
        tr.update_once().unwrap();
    }
    (0..n)
        .map(|_| {
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            let s = tr.update_once().unwrap();
            let used = ALLOCATIONS.load(Ordering::Relaxed) - before;
            assert!(
                s.agent_steps > 32 * 40,
                "{preset}: too few agents to mean anything"
            );
            used
        })
        .collect()
}

#[test]
fn training_updates_do_not_allocate_per_step_or_per_agent() {
    // A buffer still growing (an update with more columns than any before) allocates once per
    // grown buffer, so the bound is on the quietest of several updates: a per-step or per-agent
    // allocation would show in every one of them.
    for preset in [
        "traffic-medium-commnet-mlp",
        "traffic-medium-commnet-lstm",
        "traffic-hard-commnet-rnn",
    ] {
        for threads in [1, 2] {
            let counts = allocations_per_update(preset, threads, 6, 6);
            let quietest = *counts.iter().min().unwrap();
            assert!(
                quietest <= 16,
                "{preset}, {threads} thread(s): allocations per update {counts:?}"
            );
        }
    }
}
