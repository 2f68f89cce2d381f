//! The allocation bound, measured with a counting global allocator: after warm-up a step
//! allocates the same number of times every frame (all of it tract's: every node's output),
//! and the runtime's own stages allocate nothing.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use bevloc_capture::Decoder;
use bevloc_preprocess::{PreprocessSpec, Resizer};
use bevloc_runtime::worker::Worker;
use common::*;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = ALLOCS.load(Ordering::SeqCst);
    let r = f();
    (r, ALLOCS.load(Ordering::SeqCst) - before)
}

/// One test function: the counter is global, so nothing else may run beside it.
#[test]
fn steady_state_allocations_are_constant_and_all_in_tract() {
    let (map, rig, b) = (map(), rig(), bundle("f32"));
    let (src, sets) = sets(&map, &rig, 2);

    // The runtime's own per-frame work allocates nothing: decode, crop and resize, the
    // second-core hand-off. (The map query and encoder have their own test in bevloc-map.)
    let slot = &sets[0].slots[0];
    let mut dec = Decoder::new(&slot.spec).unwrap();
    let resizer = Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap();
    let mut out = vec![0u8; resizer.dst_len()];
    let worker = Worker::start("alloc-test").unwrap();
    let mut flag = 0u32;
    let _ = dec.decode(slot).unwrap();
    worker.join(&mut || flag += 1, || ()).unwrap();
    let ((), n) = count(|| {
        for _ in 0..3 {
            let rgb = dec.decode(slot).unwrap();
            resizer.run(rgb, &mut out).unwrap();
            worker.join(&mut || flag += 1, || ()).unwrap();
        }
    });
    assert_eq!(n, 0, "decode + resize + hand-off allocated {n} times");

    for threads in [1, 2] {
        let mut loc = localizer(&b, &rig, &map, &src, threads);
        let mut per_step = Vec::new();
        for k in 0..8 {
            let set = &sets[k % 2];
            let init = set.initial.unwrap();
            let (est, n) = count(|| loc.step(set, init).unwrap());
            assert_eq!(est.status, bevloc_runtime::Status::Ok);
            per_step.push(n);
        }
        let steady = &per_step[2..];
        eprintln!("threads {threads}: allocations per step {per_step:?}");
        let (lo, hi) = (steady.iter().min().unwrap(), steady.iter().max().unwrap());
        // Exactly constant on one thread and on two: the second core's share (a lane, half the
        // view graphs, the map branch) runs on bevloc's own worker, which hands over a
        // borrowed closure without allocating (tract's rayon pool, no longer used, allocated
        // a queue block every 63 jobs).
        assert_eq!(lo, hi, "threads {threads}: {per_step:?}");
    }
}
