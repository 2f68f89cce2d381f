//! Golden cases for the Python mirror of the re-frame and the encoder
//! (`model/bevloc_model/map_encode.py`, checked by `model/tests/test_map_encode.py`).
//!
//! For fixed (true pose, deviation) cases on both bundled maps, the file
//! `model/tests/data/map_encode_golden.safetensors` holds the margin map (`query_margin` at the
//! true pose, in the ragged layout), `init_from_true`, and what `reframe` + `encode` give.
//! `golden_file_matches_the_rust_code` (not ignored) fails when the Rust side no longer
//! produces the stored result, so a change of the encoder that the Python mirror would have to
//! follow is caught here too. After an intended change, regenerate and re-run the Python test:
//!
//! ```text
//! cargo test -p bevloc-map --test map_encode_golden -- --ignored write_golden
//! python3 -m pytest -q --noconftest model/tests/test_map_encode.py
//! ```
//!
//! Tensors (C = cases; E, R, P, V summed over cases, indices inside a case 0-based):
//! `case_map` i64 [C] (0 Karlsruhe, 1 Tokyo); `case_world_from_true` f64 [C, 4] and
//! `case_init_from_true` f64 [C, 4] as (x, y, cos, sin); `case_counts` i64 [C, 4] (elements,
//! runs, points, vectors of the case); `elements` i64 [E, 6], `runs` i64 [R, 4], `points` f32
//! [P, 2] (the margin maps); `element_mask` f32 [C, 32], `vector_count` i64 [C, 32] (vectors per
//! slot), `vectors` f32 [V, 8] (the written vectors, slot by slot), `has_cue` i64 [C],
//! `encode_stats` i64 [C, 10] (`EncodeStats` in declaration order, `range_invalid` left out).

use std::path::{Path, PathBuf};

use bevloc_map::{
    BevRange, CompiledMap, EncodeStats, HdMap, LaneletKind, LoadOptions, LocalMap, MAX_ELEMENTS,
    MapTensor, RaggedLocalMap, encode, load_map, margin_range,
};
use nalgebra::{Complex, Isometry2, Translation2, UnitComplex, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

const MAPS: [&str; 2] = [
    "karlsruhe_fzi/mapping_example.osm",
    "tokyo_tier4/lanelet2_map.osm",
];
/// Cases per map.
const CASES: usize = 6;

fn golden_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../model/tests/data/map_encode_golden.safetensors")
}

fn load(rel: &str) -> HdMap {
    load_map(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("maps").join(rel),
        &LoadOptions::default(),
    )
    .unwrap()
}

fn iso_xycs(v: [f64; 4]) -> Isometry2<f64> {
    Isometry2::from_parts(
        Translation2::new(v[0], v[1]),
        UnitComplex::new_unchecked(Complex::new(v[2], v[3])),
    )
}

fn xycs(iso: &Isometry2<f64>) -> [f64; 4] {
    let t = iso.translation.vector;
    [t.x, t.y, iso.rotation.re, iso.rotation.im]
}

/// The poses of the cases: on road lanelets, off their centre and turned a little, with a
/// deviation of up to ±2 m, ±1 m, ±2 deg.
fn case_poses(map: &HdMap, seed: u64, cases: usize) -> Vec<(Isometry2<f64>, Isometry2<f64>)> {
    let mut poses = Vec::new();
    for l in map.lanelets.iter().filter(|l| l.kind == LaneletKind::Road) {
        if l.left.len() >= 2 && l.right.len() >= 2 {
            let c = (l.left[0].coords + l.right[0].coords) * 0.5;
            let d = l.left[1] - l.left[0];
            poses.push(Isometry2::new(Vector2::new(c.x, c.y), d.y.atan2(d.x)));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..cases)
        .map(|_| {
            let base = poses[rng.random_range(0..poses.len())];
            let world_from_true = base
                * Isometry2::new(
                    Vector2::new(rng.random_range(-5.0..5.0), rng.random_range(-2.0..2.0)),
                    rng.random_range(-0.2..0.2),
                );
            let delta_init = Isometry2::new(
                Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0)),
                rng.random_range(-2f64..2.0).to_radians(),
            );
            (world_from_true, delta_init.inverse())
        })
        .collect()
}

/// One case's stored inputs and Rust result.
struct Case {
    map: i64,
    world_from_true: [f64; 4],
    init_from_true: [f64; 4],
    margin: RaggedLocalMap,
    tensor: Box<MapTensor>,
    has_cue: bool,
    stats: EncodeStats,
}

/// Re-frames and encodes one stored margin map.
fn run_case(
    margin: &RaggedLocalMap,
    init_from_true: [f64; 4],
) -> (Box<MapTensor>, bool, EncodeStats) {
    let stored = LocalMap::from_ragged(margin).unwrap();
    let mut framed = LocalMap::new_boxed();
    stored
        .reframe(&iso_xycs(init_from_true), &BevRange::PAPER, &mut framed)
        .unwrap();
    let mut tensor = MapTensor::new_boxed();
    let stats = encode(&framed, &BevRange::PAPER, &mut tensor);
    (tensor, framed.has_longitudinal_cue(), stats)
}

fn build_cases(per_map: usize) -> Vec<Case> {
    let margin_box = margin_range(&BevRange::PAPER, 2.0, 1.0, 2f64.to_radians());
    let mut cases = Vec::new();
    for (m, rel) in MAPS.iter().enumerate() {
        let compiled = CompiledMap::from_map(&load(rel)).unwrap();
        let mut stored = LocalMap::new_boxed();
        for (world_from_true, init_from_true) in case_poses(&load(rel), 40 + m as u64, per_map) {
            compiled
                .query_margin(&world_from_true, &margin_box, &mut stored)
                .unwrap();
            let margin = stored.to_ragged();
            let init = xycs(&init_from_true);
            let (tensor, has_cue, stats) = run_case(&margin, init);
            cases.push(Case {
                map: m as i64,
                world_from_true: xycs(&world_from_true),
                init_from_true: init,
                margin,
                tensor,
                has_cue,
                stats,
            });
        }
    }
    cases
}

fn stats_row(s: &EncodeStats) -> [i64; 10] {
    [
        s.elements_in,
        s.elements_written,
        s.elements_dropped,
        s.elements_split,
        s.elements_partial,
        s.slots_used,
        s.vectors_written,
        s.vectors_dropped,
        s.cue_elements_in,
        s.cue_elements_written,
    ]
    .map(i64::from)
}

fn bytes<T: Copy, const N: usize>(rows: &[[T; N]]) -> Vec<u8>
where
    T: ToLe,
{
    rows.iter().flatten().flat_map(|v| v.to_le()).collect()
}

trait ToLe {
    fn to_le(&self) -> Vec<u8>;
}
impl ToLe for i64 {
    fn to_le(&self) -> Vec<u8> {
        self.to_le_bytes().to_vec()
    }
}
impl ToLe for f64 {
    fn to_le(&self) -> Vec<u8> {
        self.to_le_bytes().to_vec()
    }
}
impl ToLe for f32 {
    fn to_le(&self) -> Vec<u8> {
        self.to_le_bytes().to_vec()
    }
}

fn serialize(cases: &[Case]) -> Vec<u8> {
    let mut t: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let c = cases.len();
    let (mut el, mut ru, mut pt) = (Vec::new(), Vec::new(), Vec::new());
    let (mut counts, mut vcount, mut vectors) = (Vec::new(), Vec::new(), Vec::new());
    for case in cases {
        el.extend_from_slice(&case.margin.elements);
        ru.extend_from_slice(&case.margin.runs);
        pt.extend_from_slice(&case.margin.points);
        let mut per_slot = [0i64; MAX_ELEMENTS];
        for (s, n) in per_slot.iter_mut().enumerate() {
            *n = case.tensor.vector_count(s) as i64;
            vectors.extend_from_slice(case.tensor.vectors(s));
        }
        vcount.push(per_slot);
        counts.push([
            case.margin.elements.len() as i64,
            case.margin.runs.len() as i64,
            case.margin.points.len() as i64,
            per_slot.iter().sum::<i64>(),
        ]);
    }
    t.push((
        "case_map",
        Dtype::I64,
        vec![c],
        bytes(&cases.iter().map(|x| [x.map]).collect::<Vec<_>>()),
    ));
    t.push((
        "case_world_from_true",
        Dtype::F64,
        vec![c, 4],
        bytes(&cases.iter().map(|x| x.world_from_true).collect::<Vec<_>>()),
    ));
    t.push((
        "case_init_from_true",
        Dtype::F64,
        vec![c, 4],
        bytes(&cases.iter().map(|x| x.init_from_true).collect::<Vec<_>>()),
    ));
    t.push(("case_counts", Dtype::I64, vec![c, 4], bytes(&counts)));
    t.push(("elements", Dtype::I64, vec![el.len(), 6], bytes(&el)));
    t.push(("runs", Dtype::I64, vec![ru.len(), 4], bytes(&ru)));
    t.push(("points", Dtype::F32, vec![pt.len(), 2], bytes(&pt)));
    t.push((
        "element_mask",
        Dtype::F32,
        vec![c, MAX_ELEMENTS],
        bytes(
            &cases
                .iter()
                .map(|x| x.tensor.element_mask)
                .collect::<Vec<_>>(),
        ),
    ));
    t.push((
        "vector_count",
        Dtype::I64,
        vec![c, MAX_ELEMENTS],
        bytes(&vcount),
    ));
    t.push((
        "vectors",
        Dtype::F32,
        vec![vectors.len(), 8],
        bytes(&vectors),
    ));
    t.push((
        "has_cue",
        Dtype::I64,
        vec![c],
        bytes(
            &cases
                .iter()
                .map(|x| [i64::from(x.has_cue)])
                .collect::<Vec<_>>(),
        ),
    ));
    t.push((
        "encode_stats",
        Dtype::I64,
        vec![c, 10],
        bytes(
            &cases
                .iter()
                .map(|x| stats_row(&x.stats))
                .collect::<Vec<_>>(),
        ),
    ));
    let views: Vec<(&str, TensorView<'_>)> = t
        .iter()
        .map(|(name, dtype, shape, data)| {
            (*name, TensorView::new(*dtype, shape.clone(), data).unwrap())
        })
        .collect();
    safetensors::serialize(views, None).unwrap()
}

/// Writes the golden file (run after an intended change of the query or the encoder).
#[test]
#[ignore]
fn write_golden() {
    let cases = build_cases(CASES);
    let blob = serialize(&cases);
    std::fs::create_dir_all(golden_path().parent().unwrap()).unwrap();
    std::fs::write(golden_path(), &blob).unwrap();
    let cues = cases.iter().filter(|c| c.has_cue).count();
    let split = cases
        .iter()
        .filter(|c| c.stats.elements_dropped > 0)
        .count();
    eprintln!(
        "wrote {} ({} bytes): {} cases, {cues} with a cue, {split} with more than 32 elements",
        golden_path().display(),
        blob.len(),
        cases.len()
    );
}

/// Many more cases, for a wider check of the Python mirror by hand (not committed):
/// `BEVLOC_GOLDEN_OUT=/tmp/many.safetensors cargo test -p bevloc-map --test map_encode_golden
/// -- --ignored write_many`, then `BEVLOC_GOLDEN=/tmp/many.safetensors python3 -m pytest -q
/// --noconftest model/tests/test_map_encode.py -k golden`.
#[test]
#[ignore]
fn write_many() {
    let out = std::env::var("BEVLOC_GOLDEN_OUT").expect("BEVLOC_GOLDEN_OUT");
    let cases = build_cases(500);
    std::fs::write(&out, serialize(&cases)).unwrap();
    eprintln!("wrote {out}: {} cases", cases.len());
}

fn read<T: Copy>(st: &SafeTensors<'_>, name: &str, conv: fn(&[u8]) -> T, size: usize) -> Vec<T> {
    let v = st
        .tensor(name)
        .unwrap_or_else(|e| panic!("golden: tensor {name}: {e}"));
    v.data().chunks_exact(size).map(conv).collect()
}

/// The committed golden file is what the Rust code gives today: the margin maps are the
/// query's (structure exact, points to 1e-5 m), and re-frame + encode of the stored margin
/// maps give the stored tensors (masks, codes, flags, stats exactly; coordinates to 1e-6).
#[test]
fn golden_file_matches_the_rust_code() {
    let blob =
        std::fs::read(golden_path()).expect("model/tests/data/map_encode_golden.safetensors");
    let st = SafeTensors::deserialize(&blob).unwrap();
    let i64s = |name| read(&st, name, |b| i64::from_le_bytes(b.try_into().unwrap()), 8);
    let f64s = |name| read(&st, name, |b| f64::from_le_bytes(b.try_into().unwrap()), 8);
    let f32s = |name| read(&st, name, |b| f32::from_le_bytes(b.try_into().unwrap()), 4);
    let (case_map, counts, vcount) = (i64s("case_map"), i64s("case_counts"), i64s("vector_count"));
    let (wft, ift) = (f64s("case_world_from_true"), f64s("case_init_from_true"));
    let (el, ru, pt) = (i64s("elements"), i64s("runs"), f32s("points"));
    let (emask, vectors, has_cue, stats) = (
        f32s("element_mask"),
        f32s("vectors"),
        i64s("has_cue"),
        i64s("encode_stats"),
    );
    let compiled: Vec<CompiledMap> = MAPS
        .iter()
        .map(|rel| CompiledMap::from_map(&load(rel)).unwrap())
        .collect();
    let margin_box = margin_range(&BevRange::PAPER, 2.0, 1.0, 2f64.to_radians());
    assert_eq!(case_map.len(), MAPS.len() * CASES);
    let (mut oe, mut or, mut op, mut ov) = (0usize, 0usize, 0usize, 0usize);
    for c in 0..case_map.len() {
        let n = &counts[c * 4..c * 4 + 4];
        let (ne, nr, np, nv) = (n[0] as usize, n[1] as usize, n[2] as usize, n[3] as usize);
        let margin = RaggedLocalMap {
            elements: (0..ne)
                .map(|i| el[(oe + i) * 6..(oe + i) * 6 + 6].try_into().unwrap())
                .collect(),
            runs: (0..nr)
                .map(|i| ru[(or + i) * 4..(or + i) * 4 + 4].try_into().unwrap())
                .collect(),
            points: (0..np)
                .map(|i| [pt[(op + i) * 2], pt[(op + i) * 2 + 1]])
                .collect(),
        };
        (oe, or, op) = (oe + ne, or + nr, op + np);

        // The stored margin map is today's query_margin at the stored true pose.
        let mut now = LocalMap::new_boxed();
        let world_from_true = iso_xycs(wft[c * 4..c * 4 + 4].try_into().unwrap());
        compiled[case_map[c] as usize]
            .query_margin(&world_from_true, &margin_box, &mut now)
            .unwrap();
        let now = now.to_ragged();
        assert_eq!(now.elements, margin.elements, "case {c}: margin elements");
        assert_eq!(now.runs, margin.runs, "case {c}: margin runs");
        for (p, q) in now.points.iter().zip(&margin.points) {
            assert!(
                (p[0] - q[0]).abs() < 1e-5 && (p[1] - q[1]).abs() < 1e-5,
                "case {c}: {p:?} {q:?}"
            );
        }

        let (tensor, cue, s) = run_case(&margin, ift[c * 4..c * 4 + 4].try_into().unwrap());
        assert_eq!(i64::from(cue), has_cue[c], "case {c}: has_cue");
        assert_eq!(
            stats_row(&s).as_slice(),
            &stats[c * 10..c * 10 + 10],
            "case {c}: stats"
        );
        assert_eq!(
            tensor.element_mask.as_slice(),
            &emask[c * 32..c * 32 + 32],
            "case {c}: element mask"
        );
        let mut v = ov;
        for slot in 0..MAX_ELEMENTS {
            let want = vcount[c * 32 + slot] as usize;
            assert_eq!(
                tensor.vector_count(slot),
                want,
                "case {c} slot {slot}: vector count"
            );
            for (k, got) in tensor.vectors(slot).iter().enumerate() {
                let exp = &vectors[(v + k) * 8..(v + k) * 8 + 8];
                for a in 0..8 {
                    let ok = if a < 4 {
                        (got[a] - exp[a]).abs() <= 1e-6
                    } else {
                        got[a] == exp[a]
                    };
                    assert!(ok, "case {c} slot {slot} vector {k}: {got:?} != {exp:?}");
                }
            }
            v += want;
        }
        assert_eq!(v - ov, nv, "case {c}: vectors");
        ov = v;
    }
    assert_eq!(ov * 8, vectors.len());
}
