//! A query and an encode must not touch the heap once the output buffers exist: the runtime
//! calls them every frame on an embedded board. A counting global allocator proves it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use bevloc_map::{
    BevRange, BoundaryKind, CompiledMap, DashPhase, ElementClass, HdMap, LoadOptions, LocalMap,
    MapElement, MapTensor, Shape, encode, load_map,
};
use nalgebra::{Isometry2, Point2, Vector2};

/// Counts allocations made by threads that have switched counting on.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with allocation counting on for this thread and returns the count.
fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

fn element(id: i64, class: ElementClass, shape: Shape, parts: Vec<Vec<[f64; 2]>>) -> MapElement {
    MapElement {
        id,
        class,
        shape,
        parts: parts
            .into_iter()
            .map(|p| p.into_iter().map(|q| Point2::new(q[0], q[1])).collect())
            .collect(),
        ends_are_real: matches!(class, ElementClass::Divider | ElementClass::StopLine),
        dash: if class == ElementClass::Divider {
            DashPhase::Mapped
        } else {
            DashPhase::Solid
        },
        boundary: (class == ElementClass::Boundary).then_some(BoundaryKind::CurbLow),
        width_m: 0.15,
        height_m: 0.0,
    }
}

/// A 200 m street: curbs, dashed dividers, stop lines, a crossing and poles every 20 m.
fn street() -> HdMap {
    let mut elements = vec![
        element(
            1,
            ElementClass::Boundary,
            Shape::Polyline,
            vec![(0..=40).map(|i| [i as f64 * 5.0, -5.0]).collect()],
        ),
        element(
            2,
            ElementClass::Boundary,
            Shape::Polyline,
            vec![
                (0..=40)
                    .map(|i| [i as f64 * 5.0, 5.0 + (i as f64 * 0.3).sin()])
                    .collect(),
            ],
        ),
        element(
            3,
            ElementClass::Divider,
            Shape::Polyline,
            (0..33)
                .map(|i| vec![[i as f64 * 6.0, 0.0], [i as f64 * 6.0 + 3.0, 0.0]])
                .collect(),
        ),
        element(
            4,
            ElementClass::Crossing,
            Shape::Polygon,
            vec![vec![[98.0, -5.0], [102.0, -5.0], [102.0, 5.0], [98.0, 5.0]]],
        ),
    ];
    for i in 0..10 {
        elements.push(element(
            10 + i,
            ElementClass::Pole,
            Shape::Point,
            vec![vec![[i as f64 * 20.0, 7.0]]],
        ));
        elements.push(element(
            30 + i,
            ElementClass::StopLine,
            Shape::Polyline,
            vec![vec![
                [i as f64 * 20.0 + 5.0, -4.5],
                [i as f64 * 20.0 + 5.0, 0.0],
            ]],
        ));
    }
    HdMap::in_local_frame("street", elements, Vec::new())
}

#[test]
fn query_and_encode_do_not_allocate() {
    // The counter itself must see an allocation, or a zero below would prove nothing.
    assert_eq!(
        allocations_during(|| drop(std::hint::black_box(Vec::<u8>::with_capacity(8)))),
        1
    );
    let map = CompiledMap::from_map(&street()).unwrap();
    let mut local = LocalMap::new_boxed();
    let mut tensor = MapTensor::new_boxed();
    let poses: Vec<Isometry2<f64>> = (0..50)
        .map(|i| {
            Isometry2::new(
                Vector2::new(i as f64 * 4.0, (i % 3) as f64 - 1.0),
                (i as f64 * 0.7).sin() * 0.5,
            )
        })
        .collect();
    // Warm-up: anything lazily initialised happens here, outside the count.
    map.query(&poses[0], &BevRange::PAPER, &mut local).unwrap();
    encode(&local, &BevRange::PAPER, &mut tensor);

    let mut written = 0;
    let count = allocations_during(|| {
        for pose in &poses {
            let stats = map.query(pose, &BevRange::PAPER, &mut local).unwrap();
            written += encode(&local, &BevRange::PAPER, &mut tensor).elements_written;
            assert!(stats.elements > 0);
        }
        // The error paths must not allocate either.
        let off = Isometry2::new(Vector2::new(1.0e6, 0.0), 0.0);
        assert!(map.query(&off, &BevRange::PAPER, &mut local).is_err());
    });
    assert_eq!(count, 0, "query + encode allocated {count} times");
    assert!(
        written > 50 * 5,
        "the poses must see a busy street ({written} elements)"
    );
}

/// The same on the real Tokyo map (polygons, mapped dashes, poles), at every lanelet start.
#[test]
fn tokyo_query_and_encode_do_not_allocate() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/tokyo_tier4/lanelet2_map.osm");
    let hd = load_map(&path, &LoadOptions::default()).unwrap();
    let map = CompiledMap::from_map(&hd).unwrap();
    let poses: Vec<Isometry2<f64>> = hd
        .lanelets
        .iter()
        .filter(|l| l.left.len() >= 2)
        .map(|l| {
            let d = l.left[1] - l.left[0];
            Isometry2::new(l.left[0].coords, d.y.atan2(d.x))
        })
        .collect();
    let mut local = LocalMap::new_boxed();
    let mut tensor = MapTensor::new_boxed();
    map.query(&poses[0], &BevRange::PAPER, &mut local).unwrap();
    encode(&local, &BevRange::PAPER, &mut tensor);
    let mut vectors = 0;
    let count = allocations_during(|| {
        for pose in &poses {
            map.query(pose, &BevRange::PAPER, &mut local).unwrap();
            vectors += encode(&local, &BevRange::PAPER, &mut tensor).vectors_written;
        }
    });
    assert_eq!(count, 0, "query + encode allocated {count} times on Tokyo");
    assert!(vectors > 1000, "{vectors} vectors");
}
