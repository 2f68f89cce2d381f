//! The head's heap across runs, measured with a live-bytes global allocator: after warm-up a
//! run gives back everything it took (the footprint is flat, not growing), and the figures
//! the footprint work needs are printed (`cargo test -p bevloc-infer --test heap --
//! --nocapture`): what the bundle, the golden sample and the runner hold, each run's peak
//! above its start, and what tract keeps between runs.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicI64, Ordering};

use bevloc_infer::{Bundle, Golden, HeadRunner, HeadTables, TValue, TrunkRunner, Worker};

struct LiveBytes;

static LIVE: AtomicI64 = AtomicI64::new(0);
static PEAK: AtomicI64 = AtomicI64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counters only
// follow the sizes.
unsafe impl GlobalAlloc for LiveBytes {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size() as i64, Ordering::SeqCst) + l.size() as i64;
        PEAK.fetch_max(now, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as i64, Ordering::SeqCst);
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: LiveBytes = LiveBytes;

fn live() -> i64 {
    LIVE.load(Ordering::SeqCst)
}

fn mb(bytes: i64) -> f64 {
    bytes as f64 / 1e6
}

/// One test function: the counters are global, so nothing else may run beside it.
#[test]
fn the_heads_heap_is_flat_after_warm_up() {
    let t0 = live();
    let bundle = Bundle::open(&common::shipped()).unwrap();
    let t_bundle = live();
    let golden = Golden::open(&bundle).unwrap();
    let t_golden = live();
    let n = bundle.manifest.n_cams;
    let mut trunk = TrunkRunner::new(&bundle).unwrap();
    let mut features: Vec<TValue> = Vec::with_capacity(n);
    for c in 0..n {
        trunk
            .image_mut()
            .unwrap()
            .copy_from_slice(golden.image(c, n));
        features.push(trunk.run().unwrap());
    }
    let tables = HeadTables {
        index: &golden.warp_index,
        weight: &golden.warp_weight,
        coverage: &golden.coverage,
    };
    let t_head_new = live();
    let mut head = HeadRunner::new(&bundle, &tables).unwrap();
    {
        let m = head.map_inputs_mut().unwrap();
        m.map.copy_from_slice(&golden.map);
        m.element_mask.copy_from_slice(&golden.element_mask);
        m.vector_mask.copy_from_slice(&golden.vector_mask);
    }
    let worker = Worker::start("heap-test").unwrap();
    let base = live();
    eprintln!(
        "bundle {:.2} MB, golden sample {:.2} MB, head runner {:.2} MB",
        mb(t_bundle - t0),
        mb(t_golden - t_bundle),
        mb(base - t_head_new)
    );
    // Three runs on this thread alone, then five with the second core's share.
    let mut kept = Vec::new();
    for k in 0..8 {
        let start = live();
        PEAK.store(start, Ordering::SeqCst);
        let on_two = k >= 3;
        head.run(&features, on_two.then_some(&worker)).unwrap();
        let peak = PEAK.load(Ordering::SeqCst) - start;
        kept.push(live() - base);
        eprintln!(
            "run {k} ({} thread{}): peak {:.2} MB above its start, {:.2} MB kept since the runner was made",
            if on_two { 2 } else { 1 },
            if on_two { "s" } else { "" },
            mb(peak),
            mb(*kept.last().unwrap())
        );
    }
    // Measured here (f32 bundle): the first run gives everything back, the second keeps 59.5
    // MB (43.5 of it after the decoder: its correlation chunks' packed operands) and the
    // second two-thread run 12.2 MB more, until the runner is dropped. That is tract's kept
    // packs: each pack node keeps its last packed operand to refill in place, up to
    // TRACT_KEPT_PACK_BYTES (64 MiB) per session; with it at 0 nothing is kept. From the
    // sixth run the footprint must not grow.
    let settled = kept[5];
    for (k, &v) in kept.iter().enumerate().skip(5) {
        assert!(
            (v - settled).abs() <= 64 * 1024,
            "run {k} kept {:.3} MB against {:.3} MB after run 5: the head's heap grows",
            mb(v),
            mb(settled)
        );
    }
    drop(head);
    eprintln!(
        "after the runner is dropped: {:.2} MB kept",
        mb(live() - base)
    );
}
