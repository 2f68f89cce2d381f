//! The shapes of one sample and of a shard's tensors.

use serde::{Deserialize, Serialize};

/// Map elements per perturbation (the encoder's tensor slots).
pub const MAP_ELEMENTS: usize = bevloc_map::MAX_ELEMENTS;
/// Vectors per map element.
pub const MAP_VECTORS: usize = bevloc_map::MAX_VECTORS;
/// Attributes per vector (see `bevloc_map::encode`).
pub const MAP_ATTRS: usize = bevloc_map::ATTRS;
/// Side of a BEV-truth cell, metres.
pub const BEV_TRUTH_CELL_M: f64 = 0.5;
/// Columns of `lm_elements`: id, class, shape, dash, first_run, run_count.
pub const LM_ELEMENT_COLS: usize = 6;
/// Columns of `lm_runs`: first_point, point_count, start_is_real, end_is_real.
pub const LM_RUN_COLS: usize = 4;

/// The sizes that fix every tensor's shape in a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleLayout {
    /// Cameras per sample, in rig order.
    pub n_cams: usize,
    /// Model-input image height and width, pixels.
    pub image_h: usize,
    pub image_w: usize,
    /// Stored reference perturbations (Rust-encoded map tensors) per true pose: K, 0 for none.
    pub perturbations: usize,
    /// BEV-truth grid rows (along vehicle x) and columns (along vehicle y).
    pub bev_h: usize,
    pub bev_w: usize,
}

impl SampleLayout {
    /// Bytes of one camera's raw RGB image.
    pub fn camera_image_len(&self) -> usize {
        self.image_h * self.image_w * 3
    }

    /// Floats of one perturbation's map tensor.
    pub const MAP_LEN: usize = MAP_ELEMENTS * MAP_VECTORS * MAP_ATTRS;

    /// Cells of the BEV-truth grid.
    pub fn bev_len(&self) -> usize {
        self.bev_h * self.bev_w
    }
}
