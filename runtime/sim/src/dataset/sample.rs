//! One training sample, flat, in the layout of its shard tensors.

use super::error::DatasetError;
use super::layout::{MAP_ELEMENTS, MAP_VECTORS, SampleLayout};

/// Everything a shard stores for one true pose (see the crate README, "Datasets", and
/// `model/README.md` for each tensor's meaning). Vectors are row-major in the shard's shape
/// without the leading sample axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The global sample index (fixes the sample's RNG stream).
    pub index: u64,
    /// The lanelet the true pose lies on.
    pub lanelet_id: i64,
    /// u8 `[n_cams, H, W, 3]`: model-input RGB pixels.
    pub images: Vec<u8>,
    /// f32 `[K, 32, 128, 8]`: the map encoded in each perturbed (initial) frame.
    pub map: Vec<f32>,
    /// f32 `[K, 32]`.
    pub element_mask: Vec<f32>,
    /// f32 `[K, 32, 128]`.
    pub vector_mask: Vec<f32>,
    /// f32 `[K, 3]`: `init_from_true` as (x m, y m, yaw rad).
    pub target: Vec<f32>,
    /// f64 `[K, 3]`: `world_from_init` as (x m, y m, yaw rad) in the map frame.
    pub init_pose: Vec<f64>,
    /// f64 `[3]`: `world_from_true` as (x m, y m, yaw rad) in the map frame.
    pub true_pose: [f64; 3],
    /// u8 `[K]`: 1 if a longitudinal cue lies in range of the initial frame.
    pub has_cue: Vec<u8>,
    /// u8 `[Hb, Wb]`: ground class at the true pose.
    pub bev_truth: Vec<u8>,
    /// f64 `[n_cams, 7]`: the jittered `vehicle_from_camera` as (tx, ty, tz, qx, qy, qz, qw).
    pub vehicle_from_camera: Vec<f64>,
    /// f64 `[n_cams, 4]`: the model-input camera's (fx, fy, cx, cy), pixels.
    pub intrinsics: Vec<f64>,
}

impl Sample {
    /// A sample of the right sizes, all zero, for tests and as a fill target.
    pub fn zeroed(layout: &SampleLayout, index: u64) -> Self {
        let k = layout.perturbations;
        Sample {
            index,
            lanelet_id: 0,
            images: vec![0; layout.image_len()],
            map: vec![0.0; k * SampleLayout::MAP_LEN],
            element_mask: vec![0.0; k * MAP_ELEMENTS],
            vector_mask: vec![0.0; k * MAP_ELEMENTS * MAP_VECTORS],
            target: vec![0.0; k * 3],
            init_pose: vec![0.0; k * 3],
            true_pose: [0.0; 3],
            has_cue: vec![0; k],
            bev_truth: vec![0; layout.bev_len()],
            vehicle_from_camera: vec![0.0; layout.n_cams * 7],
            intrinsics: vec![0.0; layout.n_cams * 4],
        }
    }

    /// Checks every field's length against the layout, so that a shard is never written with
    /// misaligned rows.
    pub fn check(&self, layout: &SampleLayout) -> Result<(), DatasetError> {
        let k = layout.perturbations;
        let expected = [
            ("images", self.images.len(), layout.image_len()),
            ("map", self.map.len(), k * SampleLayout::MAP_LEN),
            ("element_mask", self.element_mask.len(), k * MAP_ELEMENTS),
            (
                "vector_mask",
                self.vector_mask.len(),
                k * MAP_ELEMENTS * MAP_VECTORS,
            ),
            ("target", self.target.len(), k * 3),
            ("init_pose", self.init_pose.len(), k * 3),
            ("has_cue", self.has_cue.len(), k),
            ("bev_truth", self.bev_truth.len(), layout.bev_len()),
            (
                "vehicle_from_camera",
                self.vehicle_from_camera.len(),
                layout.n_cams * 7,
            ),
            ("intrinsics", self.intrinsics.len(), layout.n_cams * 4),
        ];
        for (tensor, got, want) in expected {
            if got != want {
                return Err(DatasetError::SampleShape {
                    index: self.index,
                    tensor,
                    got,
                    want,
                });
            }
        }
        Ok(())
    }

    /// The number of this sample's perturbations with a longitudinal cue.
    pub fn cue_count(&self) -> usize {
        self.has_cue.iter().filter(|&&c| c != 0).count()
    }
}
