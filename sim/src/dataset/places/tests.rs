use bevloc_calib::Rig;

use super::*;
use crate::dataset::InputFile;

fn rig_file() -> InputFile {
    InputFile {
        name: "default_six".into(),
        path: String::new(),
        sha256: String::new(),
    }
}

fn val_towns(n: u64, per_place: u64) -> PlacesSource {
    PlacesSource::new(
        Place::towns(TownSplit::Val, n, CueMapping::Towns),
        per_place,
        &Rig::default_six(),
        rig_file(),
        DatasetOptions::default(),
    )
    .expect("validation towns make a source")
}

#[test]
fn samples_come_from_their_place_as_a_one_map_source_makes_them() {
    let src = val_towns(2, 2);
    assert_eq!(
        (0..6).map(|i| src.place_of(i)).collect::<Vec<_>>(),
        [0, 0, 1, 1, 0, 0],
        "contiguous blocks, wrapping around"
    );
    let s3 = src.make(3).unwrap();
    // The same sample from a source of place 1 alone: identical content.
    let town = generate_town(TownSplit::Val.seed(1), &TownOptions::default()).unwrap();
    let map = town.load("town").unwrap();
    let alone = SimSource::new(
        &map,
        &Rig::default_six(),
        rig_file(),
        rig_file(),
        DatasetOptions::default(),
    )
    .unwrap();
    assert_eq!(s3, alone.make(3).unwrap());
    // Another place gives another pose.
    assert_ne!(src.make(0).unwrap().true_pose, s3.true_pose);
}

#[test]
fn the_index_names_every_place_and_changes_with_them() {
    let a = val_towns(3, 5);
    let p = a.meta().places.as_ref().unwrap();
    assert_eq!(p.per_place, 5);
    assert_eq!(p.places[2], format!("town:{}", TownSplit::Val.seed(2)));
    assert_eq!(p.town_generator_probe.len(), 64);
    assert_ne!(a.meta().fingerprint(), val_towns(4, 5).meta().fingerprint());
    assert_ne!(a.meta().fingerprint(), val_towns(3, 6).meta().fingerprint());
    assert_eq!(a.meta().fingerprint(), val_towns(3, 5).meta().fingerprint());
}

#[test]
fn autoware_towns_name_their_mapping_and_change_the_fingerprint() {
    let towns = val_towns(2, 5);
    let autoware = PlacesSource::new(
        Place::towns(TownSplit::Val, 2, CueMapping::Autoware),
        5,
        &Rig::default_six(),
        rig_file(),
        DatasetOptions::default(),
    )
    .expect("autoware towns make a source");
    let (pt, pa) = (
        towns.meta().places.as_ref().unwrap(),
        autoware.meta().places.as_ref().unwrap(),
    );
    assert_eq!(
        pa.places[1],
        format!("town:{}:autoware", TownSplit::Val.seed(1))
    );
    assert_ne!(pt.town_generator_probe, pa.town_generator_probe);
    assert_ne!(towns.meta().fingerprint(), autoware.meta().fingerprint());
    assert_ne!(towns.make(0).unwrap(), autoware.make(0).unwrap());
}

#[test]
fn no_place_is_a_bad_option() {
    let err = PlacesSource::new(
        Vec::new(),
        1,
        &Rig::default_six(),
        rig_file(),
        DatasetOptions::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("places"), "{err}");
}
