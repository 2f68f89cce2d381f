//! Procedural towns: they load unchanged through the project's loader with every element class,
//! are deterministic, differ between seeds, come in both handednesses, render, and a town file
//! edited into nonsense fails with the loader's typed error naming the file.

use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;

use bevloc_map::{DashPhase, ElementClass, LaneletKind, LoadOptions, MapError, load_map};
use bevloc_preprocess::PreprocessSpec;
use bevloc_sim::dataset::model_camera;
use bevloc_sim::town::{CueMapping, TownError, TownOptions, generate_town, write_town};
use bevloc_sim::{Look, PixelClass, Renderer, TrajectoryConfig, TrajectorySampler};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::Digest;

const SEEDS: std::ops::Range<u64> = 0..30;

#[test]
fn towns_load_unchanged_with_every_class() {
    let dir = tempfile::tempdir().unwrap();
    let mut left = 0;
    let mut mapped_dividers = 0;
    for seed in SEEDS {
        let t0 = Instant::now();
        let path = dir.path().join(format!("town_{seed}.osm"));
        let town = write_town(seed, &TownOptions::default(), &path).unwrap();
        // Loose: the debug build takes about 20 ms per town on the dev machine.
        assert!(
            t0.elapsed().as_secs_f64() < 1.0,
            "seed {seed}: {:?}",
            t0.elapsed()
        );
        let map = load_map(&path, &LoadOptions::default()).unwrap();
        let s = &town.summary;
        assert_eq!(map.left_hand_traffic, s.left_hand_traffic, "seed {seed}");
        left += usize::from(s.left_hand_traffic);
        for class in [
            ElementClass::Boundary,
            ElementClass::Divider,
            ElementClass::StopLine,
            ElementClass::Crossing,
            ElementClass::Pole,
        ] {
            assert!(
                map.elements.iter().any(|e| e.class == class),
                "seed {seed}: no {class:?}"
            );
        }
        let road = map
            .lanelets
            .iter()
            .filter(|l| l.kind == LaneletKind::Road)
            .count();
        let cross = map
            .lanelets
            .iter()
            .filter(|l| l.kind == LaneletKind::Crosswalk)
            .count();
        assert_eq!(road, s.road_lanelets + s.junction_lanelets, "seed {seed}");
        assert_eq!(cross, s.crosswalk_lanelets, "seed {seed}");
        assert!(cross > 0 && s.junctions > 0, "seed {seed}");
        // Every dashed divider has its dashes mapped; their count is the summary's.
        let dividers: Vec<_> = map
            .elements
            .iter()
            .filter(|e| e.class == ElementClass::Divider && e.dash != DashPhase::Solid)
            .collect();
        assert!(dividers.iter().all(|e| e.dash == DashPhase::Mapped));
        let dashes: usize = dividers.iter().map(|e| e.parts.len()).sum();
        assert_eq!(dashes, s.dashes, "seed {seed}");
        mapped_dividers += dividers.len();
        for e in &dividers {
            for part in &e.parts {
                let len: f64 = part.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                assert!((0.29..=9.01).contains(&len), "seed {seed}: dash of {len} m");
            }
        }
        let stops = map
            .elements
            .iter()
            .filter(|e| e.class == ElementClass::StopLine)
            .count();
        assert_eq!(stops, s.stop_lines, "seed {seed}");
        let poles = map
            .elements
            .iter()
            .filter(|e| e.class == ElementClass::Pole)
            .count();
        assert_eq!(poles, s.traffic_lights + s.traffic_signs, "seed {seed}");
        assert!(
            map.elements
                .iter()
                .filter(|e| e.class == ElementClass::Pole)
                .all(|e| (2.3..=6.5).contains(&e.height_m)),
            "seed {seed}: pole heights come from the ele tags"
        );
        assert!(s.lanes_km > 0.5, "seed {seed}: {} km", s.lanes_km);
    }
    let n = SEEDS.count();
    assert!(left > 0 && left < n, "{left} of {n} towns are left-hand");
    assert!(mapped_dividers > 0);
}

#[test]
fn same_seed_same_bytes_and_seeds_differ() {
    let opts = TownOptions::default();
    let mut texts = BTreeSet::new();
    for seed in SEEDS {
        let a = generate_town(seed, &opts).unwrap();
        let b = generate_town(seed, &opts).unwrap();
        assert_eq!(a.to_osm_string(), b.to_osm_string(), "seed {seed}");
        assert_eq!(a.summary, b.summary);
        texts.insert(a.to_osm_string().to_string());
    }
    assert_eq!(texts.len(), SEEDS.count());
}

/// Counts of one mapping over `SEEDS_CUES`: stop lines, poles (and of them pedestrian
/// lights), boundary elements, and the longest stop line (m).
fn cue_counts(cues: CueMapping) -> (usize, usize, usize, usize, f64) {
    let opts = TownOptions {
        cues,
        ..TownOptions::default()
    };
    let (mut stops, mut poles, mut walk_lights, mut bounds, mut longest) = (0, 0, 0, 0, 0.0f64);
    for seed in SEEDS_CUES {
        let town = generate_town(seed, &opts).unwrap(); // checked through the loader
        let map = town.load("t").unwrap();
        let s = &town.summary;
        let of = |c: ElementClass| map.elements.iter().filter(move |e| e.class == c);
        assert_eq!(
            of(ElementClass::StopLine).count(),
            s.stop_lines,
            "seed {seed}"
        );
        assert_eq!(
            of(ElementClass::Pole).count(),
            s.traffic_lights + s.traffic_signs,
            "seed {seed}"
        );
        for e in of(ElementClass::StopLine) {
            assert!(e.ends_are_real, "seed {seed}: a stop line's ends are cues");
            let len: f64 = e.parts[0].windows(2).map(|w| (w[1] - w[0]).norm()).sum();
            longest = longest.max(len);
        }
        stops += s.stop_lines;
        poles += s.traffic_lights + s.traffic_signs;
        walk_lights += town.to_osm_string().matches(r#"v="red_green""#).count();
        bounds += of(ElementClass::Boundary).count();
    }
    (stops, poles, walk_lights, bounds, longest)
}

const SEEDS_CUES: std::ops::Range<u64> = 0..12;

#[test]
fn autoware_cues_cut_stop_lines_per_lane_and_add_lights() {
    let (stops_t, poles_t, walk_t, bounds_t, longest_t) = cue_counts(CueMapping::Towns);
    let (stops_a, poles_a, walk_a, bounds_a, longest_a) = cue_counts(CueMapping::Autoware);
    eprintln!(
        "towns {stops_t} stop lines (longest {longest_t:.1} m), {poles_t} poles ({walk_t} pedestrian lights), \
         {bounds_t} boundaries; autoware {stops_a} (longest {longest_a:.1} m), {poles_a} ({walk_a}), {bounds_a}"
    );
    assert_eq!(walk_t, 0, "the towns have no pedestrian lights");
    assert!(
        walk_a > 0,
        "no signalled crossing in {SEEDS_CUES:?} got its pedestrian lights"
    );
    // One lane is at most 3.9 m wide; the towns' lines span every incoming lane.
    assert!(
        longest_a <= 3.95,
        "an autoware stop line of {longest_a} m spans more than a lane"
    );
    assert!(
        longest_t > 5.0,
        "towns' stop lines span the approach ({longest_t} m)"
    );
    assert!(
        stops_a as f64 > 1.3 * stops_t as f64,
        "{stops_a} against {stops_t}"
    );
    assert!(
        poles_a as f64 > 1.3 * poles_t as f64,
        "{poles_a} against {poles_t}"
    );
    assert!(bounds_a > bounds_t, "{bounds_a} against {bounds_t}");
}

/// The default mapping is the towns every earlier dataset was made from, byte for byte
/// (SHA-256 of the text, from `bevloc-host town --seed N --out F` before the option existed).
#[test]
fn the_default_mapping_keeps_the_towns_text() {
    for (seed, want) in TOWN_TEXT_SHA256 {
        let town = generate_town(seed, &TownOptions::default()).unwrap();
        let got = format!(
            "{:x}",
            sha2::Sha256::digest(town.to_osm_string().as_bytes())
        );
        assert_eq!(got, want, "seed {seed}");
    }
}

const TOWN_TEXT_SHA256: [(u64, &str); 2] = [
    (
        0,
        "d9da573c9896dde6aeeb262741db72aa0c34b33516d72af6f199dacb90e17eb9",
    ),
    (
        7,
        "735c4e8fea3bcfa74833a6f9940ffe850e1114861c8ea355add672a1cc25cb94",
    ),
];

#[test]
fn forced_handedness_and_bad_options() {
    for left in [false, true] {
        let opts = TownOptions {
            left_hand: Some(left),
            ..TownOptions::default()
        };
        let town = generate_town(3, &opts).unwrap();
        assert_eq!(town.summary.left_hand_traffic, left);
        assert_eq!(town.load("t").unwrap().left_hand_traffic, left);
    }
    for size_m in [0.0, 50.0, f64::NAN, 5000.0] {
        let err = generate_town(
            1,
            &TownOptions {
                size_m,
                ..TownOptions::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                TownError::BadOptions {
                    field: "size_m",
                    ..
                }
            ),
            "{err}"
        );
    }
    let io = write_town(
        1,
        &TownOptions::default(),
        Path::new("/nonexistent-dir/town.osm"),
    )
    .unwrap_err();
    assert!(
        matches!(&io, TownError::Io { path, .. } if path.ends_with("town.osm")),
        "{io}"
    );
}

#[test]
fn a_town_renders() {
    let town = generate_town(5, &TownOptions::default()).unwrap();
    let map = town.load("town_5").unwrap();
    let rig = bevloc_calib::Rig::load(&bevloc_calib::rig::default_rig_path()).unwrap();
    let front = rig
        .cameras
        .iter()
        .position(|c| c.name == "CAM_FRONT")
        .unwrap();
    let cam = model_camera(&rig.cameras[front], &PreprocessSpec::EDGE_1600X900);
    let sampler = TrajectorySampler::new(
        &map,
        TrajectoryConfig {
            lateral_offset_m: 0.0,
            ..TrajectoryConfig::default()
        },
    )
    .unwrap();
    let pose = sampler.sample(&mut ChaCha8Rng::seed_from_u64(1));
    let renderer = Renderer::new(&map);
    let n = (cam.width * cam.height) as usize;
    let mut rgb = vec![0u8; n * 3];
    let mut class = vec![0u8; n];
    renderer
        .render_camera(
            &cam,
            &pose.world_from_vehicle_true,
            &Look::plain(),
            front,
            &mut rgb,
            Some(&mut class),
        )
        .unwrap();
    // The lower half of the front camera looks at the road the car stands on.
    let lower = &class[n / 2..];
    let road = lower
        .iter()
        .filter(|&&c| c == PixelClass::Road as u8 || c == PixelClass::LaneMarking as u8)
        .count();
    let mut hist = [0usize; 16];
    for &c in &class {
        hist[(c as usize).min(15)] += 1;
    }
    assert!(
        road * 4 > lower.len(),
        "classes {hist:?} cam {} pose {:?}: {road} of {} lower pixels are road",
        rig.cameras[front].name,
        pose.world_from_vehicle_true,
        lower.len()
    );
}

#[test]
fn town_files_edited_into_nonsense_fail_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let town = generate_town(2, &TownOptions::default()).unwrap();
    let text = town.to_osm_string();

    let truncated = dir.path().join("truncated.osm");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    let err = load_map(&truncated, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, MapError::Xml { .. }), "{err}");
    assert!(err.to_string().contains("truncated.osm"), "{err}");

    // A lanelet's left bound points at a way that is not there.
    let at = text.find("role=\"left\"").unwrap();
    let start = text[..at].rfind("ref=\"").unwrap() + 5;
    let end = start + text[start..].find('"').unwrap();
    let mut edited = text.to_string();
    edited.replace_range(start..end, "999999999");
    let missing = dir.path().join("missing_way.osm");
    std::fs::write(&missing, edited).unwrap();
    let err = load_map(&missing, &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            MapError::MissingWay {
                way: 999_999_999,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("missing_way.osm"), "{err}");

    // A node whose local_x is not a number.
    let edited = text.replacen("k=\"local_x\" v=\"", "k=\"local_x\" v=\"x", 1);
    let bad = dir.path().join("bad_tag.osm");
    std::fs::write(&bad, edited).unwrap();
    let err = load_map(&bad, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, MapError::BadTag { .. }), "{err}");
    assert!(err.to_string().contains("bad_tag.osm"), "{err}");
}
