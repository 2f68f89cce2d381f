//! `manifest.json` of a model bundle: the fields the runtime relies on.
//!
//! The exporter (`model/bevloc_model/manifest.py`) writes more than this (training config,
//! metrics, MACs); those are kept as raw JSON in [`Manifest::metrics`] or ignored, so that a
//! newer exporter adding fields does not break an older runtime. Every field below is checked
//! against the graphs or used to build the runtime's tables.

use bevloc_preprocess::PreprocessSpec;
use serde::Deserialize;

/// The `format` string of every bevloc manifest.
pub const FORMAT: &str = "bevloc-model-manifest";
/// The manifest version this runtime reads. Version 2 has the view graph, and the head starts
/// at the fused BEV grid (the view fusion is the runtime's, `crate::fusion`).
pub const VERSION: u32 = 2;

/// One tensor of a graph's interface.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    /// numpy's dtype name: `uint8`, `int64`, `float32`.
    pub dtype: String,
    pub shape: Vec<usize>,
}

impl TensorSpec {
    /// Number of elements of the shape.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// True for a shape with a zero dimension.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One ONNX file of the bundle.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct GraphFile {
    /// File name, relative to the bundle folder.
    pub file: String,
    /// Lower-case hex SHA-256 of the file.
    pub sha256: String,
    pub bytes: u64,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

/// The three graphs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Files {
    /// Per camera: u8 image in, feature map out.
    pub trunk: GraphFile,
    /// All cameras' feature maps in; their View Relation top views out, stacked
    /// `[1, n_cams * T, C]` (rows of C contiguous floats).
    pub view: GraphFile,
    /// The fused BEV grid `[1, C, rows, cols]` and the map in; the pose offset `delta` out,
    /// then, in a head that has it, its per-axis one-sigma `sigma`.
    pub head: GraphFile,
}

/// Where the head graph divides, as `model/bevloc_model/manifest.py` found it from the data
/// flow (tensors named as the ONNX graph names them). The BEV branch (`bev` to
/// `bev_outputs`) and the map branch (the map inputs to `map_outputs`) are independent; the
/// decoder takes `decoder_inputs`, each one of the branches' outputs or a head input.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct HeadSplit {
    pub bev_outputs: Vec<String>,
    pub map_outputs: Vec<String>,
    pub decoder_inputs: Vec<String>,
}

/// A file referenced by hash (the golden vectors).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct FileRef {
    pub file: String,
    pub sha256: String,
}

/// How images enter the trunk.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Normalization {
    /// `u8_nhwc`: the trunk takes raw RGB bytes and normalizes inside the graph.
    pub layout: String,
    pub mean: [f64; 3],
    pub std: [f64; 3],
    /// Model input (height, width).
    pub image_hw: [u32; 2],
    /// The crop and resize that made the model's input from a native camera frame.
    pub preprocess: PreprocessSpec,
}

/// The ego BEV grid of the head (the rows and columns of the warp tables).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct BevGrid {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    pub cell_m: f64,
    pub rows: usize,
    pub cols: usize,
}

/// Each camera's top-view grid.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct Topview {
    pub depth_m: f64,
    pub half_width_m: f64,
    pub cell_m: f64,
    pub wedge_slope: f64,
}

/// The warp tables the head expects.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Warp {
    pub topview: Topview,
    /// Rows and columns of each camera's top view (T = rows * cols cells); with the IPM view,
    /// of its feature map.
    pub topview_rows: usize,
    pub topview_cols: usize,
    /// Which view module made the top views, so which tables the fusion takes. Bundles from
    /// before the IPM have no field: `linear`.
    #[serde(default)]
    pub view: ViewKind,
    /// The feature map the IPM reads (with `view = "ipm"`).
    #[serde(default)]
    pub ipm: Option<IpmGrid>,
}

/// The view module of a bundle (`model_config.view`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ViewKind {
    /// The View Relation Module: one Linear per camera to a top view in its ground frame;
    /// tables from the extrinsics (`bevloc_calib::warp_tables`).
    #[default]
    Linear,
    /// Inverse perspective mapping: the feature maps read at each BEV cell's ground point;
    /// tables from the extrinsics and the model-input intrinsics (`bevloc_calib::ipm_tables`).
    Ipm,
}

/// The IPM's feature map: rows, columns and stride (model-input pixels per cell).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct IpmGrid {
    pub feat_rows: usize,
    pub feat_cols: usize,
    pub stride: u32,
    /// The nearest ground point read, m in front of the camera; must be the runtime's
    /// `bevloc_calib::IPM_MIN_DEPTH_M` (the tables are the training's only then).
    pub min_depth_m: f64,
}

/// The rig the model was trained with (its cameras in the order of `feat_k`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RigRef {
    pub name: String,
    pub cameras: Vec<RigCamera>,
}

/// One camera of [`RigRef`]; only its name is checked (the order of the head's inputs).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RigCamera {
    pub name: String,
}

/// The head's output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Output {
    pub name: String,
    pub shape: Vec<usize>,
}

/// `map_tensor`: the map input's layout, checked against `bevloc-core` at load.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct MapTensorLayout {
    /// The head input it feeds (`map`).
    pub input: String,
    /// `[elements, vectors, attributes]` per frame.
    pub shape: Vec<usize>,
    /// The attributes of one vector, by index.
    pub attributes: Vec<String>,
    /// The most written vectors the head reads (its splat gathers the first this many in
    /// the encoder's order); `None`: every slot (bundles exported before the packed splat).
    #[serde(default)]
    pub splat_vectors: Option<u32>,
}

/// The manifest fields the runtime uses.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    /// `f32`, `int8-qop`, ...
    pub variant: String,
    pub model: String,
    pub n_cams: usize,
    pub files: Files,
    pub golden: Option<FileRef>,
    pub normalization: Normalization,
    pub bev_grid: BevGrid,
    pub warp: Warp,
    pub output: Output,
    /// The head's map input as the encoder must write it; bundles exported before it was
    /// recorded lack it (their head's input shapes are still checked).
    #[serde(default)]
    pub map_tensor: Option<MapTensorLayout>,
    pub rig: RigRef,
    /// Where the runtime cuts the head into its two branches and the decoder.
    pub head_split: HeadSplit,
    /// Measured accuracy, as the exporter wrote it (reported, not interpreted).
    #[serde(default)]
    pub metrics: serde_json::Value,
}
