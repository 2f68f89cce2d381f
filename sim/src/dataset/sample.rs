//! One training sample, flat, in the layout of its shard tensors.

use bevloc_map::LocalMap;

use super::error::DatasetError;
use super::layout::{LM_ELEMENT_COLS, LM_RUN_COLS, MAP_ELEMENTS, MAP_VECTORS, SampleLayout};

/// The map around the true pose, in the true vehicle frame, as the rows of the shard's ragged
/// `lm_*` tensors (see `docs/formats/shard.md`. Indices are relative to this
/// sample: `first_run` counts from its first run, `first_point` from its first point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MarginMap {
    /// (id, class, shape, dash, first_run, run_count) per element, in query order.
    pub elements: Vec<[i64; LM_ELEMENT_COLS]>,
    /// (first_point, point_count, start_is_real, end_is_real) per run.
    pub runs: Vec<[i64; LM_RUN_COLS]>,
    /// Vehicle-frame (x forward, y left) points, metres.
    pub points: Vec<[f32; 2]>,
    /// True if the query left elements out for lack of capacity.
    pub truncated: bool,
}

impl MarginMap {
    /// A query result in the ragged layout (`LocalMap::to_ragged`: the map crate owns the
    /// codes and the order), indices relative to this sample.
    pub fn from_local(local: &LocalMap) -> MarginMap {
        let r = local.to_ragged();
        MarginMap {
            elements: r.elements,
            runs: r.runs,
            points: r.points,
            truncated: local.truncated(),
        }
    }
}

/// Where one sample's CPU time went, seconds on its worker thread. Not content: two samples
/// with equal tensors are equal whatever their timings.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// Rendering the cameras (and, for `native`, resizing).
    pub render_s: f64,
    /// Compressing the images.
    pub images_s: f64,
    /// The ground-class grid at the true pose.
    pub bev_truth_s: f64,
    /// The margin map query and its flattening, and the cue query at the true pose.
    pub margin_map_s: f64,
    /// The K stored reference perturbations (query and encode at each initial pose).
    pub perturbations_s: f64,
}

impl PartialEq for StageTimes {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl StageTimes {
    /// The sum of the stages.
    pub fn total_s(&self) -> f64 {
        self.render_s + self.images_s + self.bev_truth_s + self.margin_map_s + self.perturbations_s
    }

    /// Adds another sample's times.
    pub fn add(&mut self, o: &StageTimes) {
        self.render_s += o.render_s;
        self.images_s += o.images_s;
        self.bev_truth_s += o.bev_truth_s;
        self.margin_map_s += o.margin_map_s;
        self.perturbations_s += o.perturbations_s;
    }
}

/// Everything a shard stores for one true pose (see the crate README, "Datasets", and
/// `model/README.md` for each tensor's meaning). Vectors are row-major in the shard's shape
/// without the leading sample axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The global sample index (fixes the sample's RNG stream).
    pub index: u64,
    /// The lanelet the true pose lies on.
    pub lanelet_id: i64,
    /// One compressed model-input RGB image per camera, rig order.
    pub images: Vec<Vec<u8>>,
    /// The map around the true pose with the perturbation's margin, true vehicle frame.
    pub margin_map: MarginMap,
    /// f32 `[K, 32, 128, 8]`: the map encoded in each stored perturbed (initial) frame.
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
    /// 1 if a longitudinal cue lies in the BEV range of the true frame.
    pub has_cue_true: u8,
    /// u8 `[Hb, Wb]`: ground class at the true pose.
    pub bev_truth: Vec<u8>,
    /// f64 `[n_cams, 7]`: the jittered `vehicle_from_camera` as (tx, ty, tz, qx, qy, qz, qw).
    pub vehicle_from_camera: Vec<f64>,
    /// f64 `[n_cams, 4]`: the model-input camera's (fx, fy, cx, cy), pixels.
    pub intrinsics: Vec<f64>,
    /// Where the time went (not content).
    pub timing: StageTimes,
}

impl Sample {
    /// A sample of the right sizes, all zero (images empty), for tests and as a fill target.
    pub fn zeroed(layout: &SampleLayout, index: u64) -> Self {
        let k = layout.perturbations;
        Sample {
            index,
            lanelet_id: 0,
            images: vec![Vec::new(); layout.n_cams],
            margin_map: MarginMap::default(),
            map: vec![0.0; k * SampleLayout::MAP_LEN],
            element_mask: vec![0.0; k * MAP_ELEMENTS],
            vector_mask: vec![0.0; k * MAP_ELEMENTS * MAP_VECTORS],
            target: vec![0.0; k * 3],
            init_pose: vec![0.0; k * 3],
            true_pose: [0.0; 3],
            has_cue: vec![0; k],
            has_cue_true: 0,
            bev_truth: vec![0; layout.bev_len()],
            vehicle_from_camera: vec![0.0; layout.n_cams * 7],
            intrinsics: vec![0.0; layout.n_cams * 4],
            timing: StageTimes::default(),
        }
    }

    /// Checks every field's length against the layout, and the margin map's rows against each
    /// other, so that a shard is never written with misaligned rows.
    pub fn check(&self, layout: &SampleLayout) -> Result<(), DatasetError> {
        let k = layout.perturbations;
        let expected = [
            ("images", self.images.len(), layout.n_cams),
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
        let m = &self.margin_map;
        let runs_ok = m
            .elements
            .iter()
            .all(|e| e[4] >= 0 && e[5] >= 0 && (e[4] + e[5]) as usize <= m.runs.len());
        let points_ok = m
            .runs
            .iter()
            .all(|r| r[0] >= 0 && r[1] >= 0 && (r[0] + r[1]) as usize <= m.points.len());
        if !(runs_ok && points_ok) {
            return Err(DatasetError::Sample {
                index: self.index,
                message: "margin map rows point outside their pools".into(),
            });
        }
        Ok(())
    }

    /// The number of this sample's stored perturbations with a longitudinal cue.
    pub fn cue_count(&self) -> usize {
        self.has_cue.iter().filter(|&&c| c != 0).count()
    }
}
