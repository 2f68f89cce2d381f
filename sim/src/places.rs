//! Which places each split is made of, so that validation means transfer.
//!
//! - Training: procedural towns with seeds `0, 1, 2, ...` and the bundled Karlsruhe map (all of
//!   its lanelets).
//! - Validation (checkpoint selection): towns with seeds from [`VAL_TOWN_SEED_BASE`] on. No
//!   seed is shared, so no validation place was seen in training.
//! - Test: the bundled Tokyo map, never used for training or model selection.

use serde::{Deserialize, Serialize};

/// The first validation town's seed: far above any training town count.
pub const VAL_TOWN_SEED_BASE: u64 = 1 << 40;

/// A split of the procedural towns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TownSplit {
    Train,
    Val,
}

impl TownSplit {
    /// The seed of the `k`-th town of this split.
    pub fn seed(self, k: u64) -> u64 {
        match self {
            TownSplit::Train => k,
            TownSplit::Val => VAL_TOWN_SEED_BASE + k,
        }
    }

    /// The split a town seed belongs to.
    pub fn of_seed(seed: u64) -> TownSplit {
        if seed >= VAL_TOWN_SEED_BASE {
            TownSplit::Val
        } else {
            TownSplit::Train
        }
    }

    /// Its name in reports and file names.
    pub fn key(self) -> &'static str {
        match self {
            TownSplit::Train => "train",
            TownSplit::Val => "val",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn town_splits_are_disjoint_by_seed() {
        for k in [0u64, 1, 999, 1_000_000] {
            assert_eq!(
                TownSplit::of_seed(TownSplit::Train.seed(k)),
                TownSplit::Train
            );
            assert_eq!(TownSplit::of_seed(TownSplit::Val.seed(k)), TownSplit::Val);
            assert_ne!(TownSplit::Train.seed(k), TownSplit::Val.seed(k));
        }
    }
}
