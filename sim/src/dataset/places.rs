//! Samples from many places: procedural towns of one split and/or real maps.
//!
//! Place `p` contributes the contiguous block of samples `p * per_place .. (p + 1) * per_place`
//! (wrapping around the place list when the dataset is longer). Sample `i` is made by its
//! place's [`SimSource`] from [`sample_rng`](super::sample_rng)`(seed, i)`, exactly as a
//! one-map dataset makes it, so its content depends only on (seed, i, the place list,
//! `per_place`), never on threads or on which other samples are made. A place's source (town
//! generation, scene, compiled map, lanes: about 50 ms) is built the first time one of its
//! samples is asked for and kept in a small cache, since a shard's samples come from a few
//! neighbouring places.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, OnceLock};

use bevloc_calib::Rig;
use bevloc_map::HdMap;
use serde::{Deserialize, Serialize};

use super::error::DatasetError;
use super::index::{DatasetMeta, InputFile};
use super::layout::SampleLayout;
use super::sample::Sample;
use super::shard::sha256_hex;
use super::source::{DatasetOptions, SimSource};
use super::writer::SampleSource;
use crate::places::TownSplit;
use crate::town::{CueMapping, TownOptions, generate_town};

/// Place sources kept at once: a shard of 256 samples at 50 per place spans 6 places.
const CACHE_PLACES: usize = 8;

/// One place of a dataset.
#[derive(Debug, Clone)]
pub enum Place {
    /// A procedural town, generated from its seed with the default [`TownOptions`] but for
    /// how it maps its cues.
    Town { seed: u64, cues: CueMapping },
    /// A loaded map and the file it came from.
    Map { map: Arc<HdMap>, file: InputFile },
}

impl Place {
    /// The towns `0..count` of a split.
    pub fn towns(split: TownSplit, count: u64, cues: CueMapping) -> Vec<Place> {
        (0..count)
            .map(|k| Place::Town {
                seed: split.seed(k),
                cues,
            })
            .collect()
    }

    /// How the index names it: `town:<seed>` (the default cue mapping, as every index before
    /// the option had it), `town:<seed>:<cues>`, or `map:<name>:<sha256>`.
    pub fn key(&self) -> String {
        match self {
            Place::Town {
                seed,
                cues: CueMapping::Towns,
            } => format!("town:{seed}"),
            Place::Town { seed, cues } => format!("town:{seed}:{}", cues.as_str()),
            Place::Map { file, .. } => format!("map:{}:{}", file.name, file.sha256),
        }
    }
}

/// What the index records of a multi-place dataset (in [`DatasetMeta::places`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacesMeta {
    /// Samples per place: sample `i` comes from place `(i / per_place) % places.len()`.
    pub per_place: u64,
    /// [`Place::key`] of each place, in order.
    pub places: Vec<String>,
    /// SHA-256 of the first town's OSM text (empty without towns): a change of the town
    /// generator changes every town, and with it this fingerprint, so old shards are not
    /// resumed as if they were the new towns.
    pub town_generator_probe: String,
}

type Slot = Arc<OnceLock<Result<Arc<SimSource>, String>>>;

/// A [`SampleSource`] over many places (see the module docs).
pub struct PlacesSource {
    places: Vec<Place>,
    per_place: u64,
    rig: Rig,
    rig_file: InputFile,
    options: DatasetOptions,
    layout: SampleLayout,
    meta: DatasetMeta,
    cache: Mutex<VecDeque<(usize, Slot)>>,
}

impl PlacesSource {
    /// Checks the places and builds the first one (its layout and metadata are every place's:
    /// the rig and options are shared).
    pub fn new(
        places: Vec<Place>,
        per_place: u64,
        rig: &Rig,
        rig_file: InputFile,
        options: DatasetOptions,
    ) -> Result<PlacesSource, DatasetError> {
        if places.is_empty() {
            return Err(DatasetError::BadOption {
                field: "places",
                value: "0".into(),
                expected: "at least one town or map",
            });
        }
        if per_place == 0 {
            return Err(DatasetError::BadOption {
                field: "per_place",
                value: "0".into(),
                expected: ">= 1",
            });
        }
        let first = build_place(&places[0], rig, &rig_file, &options)?;
        let probe = places
            .iter()
            .find_map(|p| match p {
                Place::Town { seed, cues } => Some((*seed, *cues)),
                Place::Map { .. } => None,
            })
            .map(|(seed, cues)| {
                generate_town(seed, &town_options(cues))
                    .map(|t| sha256_hex(t.to_osm_string().as_bytes()))
                    .map_err(|e| place_error(&Place::Town { seed, cues }, e.to_string()))
            })
            .transpose()?
            .unwrap_or_default();
        let keys: Vec<String> = places.iter().map(Place::key).collect();
        let mut meta = first.meta().clone();
        meta.map = InputFile {
            name: format!("{} places", places.len()),
            path: String::new(),
            sha256: sha256_hex(keys.join("\n").as_bytes()),
        };
        meta.places = Some(PlacesMeta {
            per_place,
            places: keys,
            town_generator_probe: probe,
        });
        let layout = first.layout();
        let cache = VecDeque::from([(0, Arc::new(OnceLock::from(Ok(Arc::new(first)))))]);
        Ok(PlacesSource {
            places,
            per_place,
            rig: rig.clone(),
            rig_file,
            options,
            layout,
            meta,
            cache: Mutex::new(cache),
        })
    }

    /// The place of sample `index`.
    pub fn place_of(&self, index: u64) -> usize {
        ((index / self.per_place) % self.places.len() as u64) as usize
    }

    /// The source of place `p`, built once while it stays in the cache.
    fn source(&self, p: usize) -> Result<Arc<SimSource>, DatasetError> {
        let slot: Slot = {
            // A poisoned lock only means another thread panicked mid-update of this small
            // list; its entries are still whole.
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            match cache.iter().find(|(q, _)| *q == p) {
                Some((_, slot)) => slot.clone(),
                None => {
                    let slot: Slot = Arc::new(OnceLock::new());
                    if cache.len() >= CACHE_PLACES {
                        cache.pop_front();
                    }
                    cache.push_back((p, slot.clone()));
                    slot
                }
            }
        };
        // Built outside the lock: other places' samples go on meanwhile.
        slot.get_or_init(|| {
            build_place(&self.places[p], &self.rig, &self.rig_file, &self.options)
                .map(Arc::new)
                .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(|message| place_error(&self.places[p], message))
    }
}

fn place_error(place: &Place, message: String) -> DatasetError {
    DatasetError::Place {
        place: place.key(),
        message,
    }
}

/// A dataset town's options: the defaults, but for the cue mapping.
fn town_options(cues: CueMapping) -> TownOptions {
    TownOptions {
        cues,
        ..TownOptions::default()
    }
}

/// The one-map source of a place ([`SimSource::new`] builds its simulated world).
fn build_place(
    place: &Place,
    rig: &Rig,
    rig_file: &InputFile,
    options: &DatasetOptions,
) -> Result<SimSource, DatasetError> {
    let (map, file) = match place {
        Place::Town { seed, cues } => {
            let err = |m: String| place_error(place, m);
            let town =
                generate_town(*seed, &town_options(*cues)).map_err(|e| err(e.to_string()))?;
            let name = format!("town-{seed}");
            let map = town.load(&name).map_err(|e| err(e.to_string()))?;
            let file = InputFile {
                name,
                path: String::new(),
                sha256: sha256_hex(town.to_osm_string().as_bytes()),
            };
            (map, file)
        }
        Place::Map { map, file } => ((**map).clone(), file.clone()),
    };
    SimSource::new(&map, rig, file, rig_file.clone(), options.clone())
}

impl SampleSource for PlacesSource {
    fn layout(&self) -> SampleLayout {
        self.layout
    }

    fn meta(&self) -> &DatasetMeta {
        &self.meta
    }

    fn make(&self, index: u64) -> Result<Sample, DatasetError> {
        self.source(self.place_of(index))?.make(index)
    }
}

#[cfg(test)]
mod tests;
