//! The fixed capacities of the product, each defined once. The map tensor's layout is also
//! written in every bundle's manifest (`map_tensor`), which the Python side reads.

/// Most cameras in a rig, a frame set and a bundle (per-camera state lives in fixed arrays).
pub const MAX_CAMS: usize = 8;

/// Elements (polylines) in the map tensor, as in the paper.
pub const MAP_ELEMENTS: usize = 32;
/// Vectors per element of the map tensor, as in the paper.
pub const MAP_VECTORS: usize = 128;
/// Attributes per vector of the map tensor (docs/formats/map-tensor.md).
pub const MAP_ATTRS: usize = 8;

/// The map tensor's shape, `[elements, vectors, attributes]`.
pub const MAP_TENSOR_SHAPE: [usize; 3] = [MAP_ELEMENTS, MAP_VECTORS, MAP_ATTRS];

/// The attributes of one map vector, by index (docs/formats/map-tensor.md); the encoder in
/// `bevloc-map` writes them in this order and every bundle's manifest names them.
pub const MAP_ATTRIBUTE_NAMES: [&str; MAP_ATTRS] = [
    "x_start",
    "y_start",
    "x_end",
    "y_end",
    "shape",
    "class",
    "start_is_real",
    "end_is_real",
];
