//! `Resizer::run` must not allocate: the runtime calls it six times per frame on a budget.
//! A counting global allocator proves it. It counts the test thread's allocations only:
//! libtest's main thread may still be allocating (its bookkeeping after spawning the test)
//! while the test runs, which made a process-wide count fail about one run in six under load.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use bevloc_preprocess::{PreprocessSpec, Resizer};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // const-initialized, no destructor: reading it from the allocator does not allocate.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn run_does_not_allocate() {
    let resizers = [
        Resizer::new(PreprocessSpec::EDGE_1600X900, 1600, 900).unwrap(),
        Resizer::new(
            PreprocessSpec {
                crop_x: 3,
                crop_y: 5,
                crop_w: 1590,
                crop_h: 700,
                out_w: 333,
                out_h: 150,
            },
            1600,
            900,
        )
        .unwrap(),
    ];
    let src = vec![77u8; 1600 * 900 * 3];
    let mut dst: Vec<Vec<u8>> = resizers.iter().map(|r| vec![0u8; r.dst_len()]).collect();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    for (r, d) in resizers.iter().zip(dst.iter_mut()) {
        r.run(&src, d).unwrap();
        // Errors are values too: reporting one must not allocate either.
        let _ = r.run(&src[1..], d).unwrap_err();
    }
    COUNTING.with(|c| c.set(false));
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0);
    assert!(dst.iter().all(|d| d.iter().all(|&v| v == 77)));
}
