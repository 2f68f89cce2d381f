//! Opening a model bundle folder: manifest, hashes, graph interfaces, then tract plans.
//!
//! Everything is checked before the first frame, in the order that gives the clearest
//! message: the manifest's own fields, then each file's size and SHA-256 (a changed file is
//! named before tract ever parses it), then the graph's inputs and outputs against the
//! manifest, and last tract's typing and optimization with the manifest's concrete shapes.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use sha2::{Digest, Sha256};
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

use crate::correlation::CorrelationSpec;
use crate::error::BundleError;
use crate::manifest::{FORMAT, GraphFile, HeadSplit, Manifest, TensorSpec, VERSION, ViewKind};

/// The manifest's name inside a bundle folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The trunk's input and output names.
pub const TRUNK_INPUT: &str = "image";
pub const TRUNK_OUTPUT: &str = "features";
/// The view graph's output (its inputs are `feat_k`).
pub const VIEW_OUTPUT: &str = "topviews";
/// The head's inputs, in the order the engine feeds them.
pub const HEAD_BEV_INPUT: &str = "bev";
pub const HEAD_MAP_INPUTS: [&str; 3] = ["map", "element_mask", "vector_mask"];
/// The head's pose offset output, float32 `[1, 3]` (dx m, dy m, dyaw rad).
pub const HEAD_OUTPUT: &str = "delta";
/// The head's optional second output, float32 `[1, 3]`: the network's per-axis one-sigma of
/// `delta` (x m, y m, yaw rad, in the vehicle frame of the initial pose), per frame. A head
/// declares either `[delta]` or `[delta, sigma]`.
pub const HEAD_SIGMA_OUTPUT: &str = "sigma";

/// Most cameras a bundle may declare (the engine keeps per-camera state in fixed arrays;
/// defined in `bevloc-core`).
pub use bevloc_core::MAX_CAMS;

/// The name of camera `k`'s feature input of the head.
pub fn feature_input(k: usize) -> String {
    format!("feat_{k}")
}

/// A runnable, optimized tract graph.
pub type Plan = Arc<TypedRunnableModel>;

/// The head graph cut at the manifest's `head_split` (see [`crate::split`]).
#[derive(Debug, Clone)]
pub struct HeadPlans {
    /// `map`, `element_mask`, `vector_mask` -> `head_split.map_outputs`.
    pub map: Plan,
    /// `bev` -> `head_split.bev_outputs`.
    pub bev: Plan,
    /// `head_split.decoder_inputs` -> `delta`, then `sigma` when the head has it (the
    /// manifest's `files.head.outputs`, in that order).
    pub decoder: Plan,
    /// Where each decoder input comes from, in the decoder's input order.
    pub decoder_feed: Vec<DecoderFeed>,
    /// The decoder with its correlation computed in Rust, when the head holds the matching
    /// head's chunked correlation ([`crate::correlation_graph`]); the engine runs it instead of
    /// `decoder`. `None` for other heads: tract's decoder then.
    pub native: Option<NativeDecoder>,
}

/// The decoder cut after the correlation: the correlation in Rust, the rest (softmax, readout,
/// sigma) in tract.
#[derive(Debug, Clone)]
pub struct NativeDecoder {
    pub correlation: CorrelationSpec,
    /// The BEV branch output of each chunk, in the sum's order.
    pub chunks: Vec<usize>,
    /// The map branch output that holds the map features.
    pub map: usize,
    /// The scores, then `readout_feed` -> the head's outputs.
    pub readout: Plan,
    /// Where each readout input after the scores comes from.
    pub readout_feed: Vec<DecoderFeed>,
}

/// The source of one decoder input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecoderFeed {
    /// Output `k` of the BEV branch.
    Bev(usize),
    /// Output `k` of the map branch.
    Map(usize),
    /// Map input `k` of the head (`HEAD_MAP_INPUTS[k]`).
    Input(usize),
}

/// A checked bundle with its plans.
#[derive(Debug, Clone)]
pub struct Bundle {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub trunk: Plan,
    /// The view graph cut per camera: plan `k` takes `feat_k` and gives camera k's top view
    /// `[1, T, C]` ([`crate::split::per_camera_views`]).
    pub views: Vec<Plan>,
    pub head: HeadPlans,
    /// View graph input positions, in the engine's feed order (`feat_0..`).
    pub view_order: Vec<usize>,
    /// Head input positions, in the engine's feed order (`bev`, then the map inputs).
    pub head_order: Vec<usize>,
    /// Wall time of [`Bundle::open`], milliseconds (hashing, parsing, optimizing).
    pub load_ms: f64,
}

impl Bundle {
    /// Opens and checks the bundle in `dir` (a folder holding `manifest.json`).
    pub fn open(dir: &Path) -> Result<Bundle, BundleError> {
        let started = Instant::now();
        let manifest_path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&manifest_path).map_err(|source| BundleError::Io {
            path: manifest_path.clone(),
            source,
        })?;
        let manifest = parse_manifest(&text, &manifest_path)?;
        let files = &manifest.files;
        let trunk_path = dir.join(&files.trunk.file);
        let view_path = dir.join(&files.view.file);
        let head_path = dir.join(&files.head.file);
        check_file(&trunk_path, &files.trunk, "files.trunk")?;
        check_file(&view_path, &files.view, "files.view")?;
        check_file(&head_path, &files.head, "files.head")?;
        let (trunk, _) = load_graph(&trunk_path, &files.trunk, "files.trunk")?;
        let (view, view_inputs, _) = load_typed(&view_path, &files.view, "files.view")?;
        // The head's ONNX graph is kept beside its typed form, for the node patterns the typed
        // graph no longer names (the correlation's Gathers and Adds).
        let (head, head_inputs, head_proto) = load_typed(&head_path, &files.head, "files.head")?;
        let view_wanted: Vec<String> = (0..manifest.n_cams).map(feature_input).collect();
        let view_order = feed_order(&view_path, "files.view.inputs", &view_inputs, &view_wanted)?;
        let channels = files.view.outputs[0].shape[2];
        let views = crate::split::per_camera_views(&view, manifest.n_cams, channels)
            .map_err(|e| BundleError::GraphInterface {
                path: view_path.clone(),
                what: "outputs",
                field: "files.view.outputs".into(),
                expected: "the cameras' top views joined along T".into(),
                actual: format!("{e:#}"),
            })?
            .into_iter()
            .map(|m| optimize(m, &view_path))
            .collect::<Result<Vec<_>, _>>()?;
        let head_wanted: Vec<String> = std::iter::once(HEAD_BEV_INPUT)
            .chain(HEAD_MAP_INPUTS)
            .map(str::to_string)
            .collect();
        let head_order = feed_order(&head_path, "files.head.inputs", &head_inputs, &head_wanted)?;
        let head_outputs: Vec<&str> = files.head.outputs.iter().map(|t| t.name.as_str()).collect();
        let head = split_head(
            &head,
            &head_proto,
            (manifest.bev_grid.rows, manifest.bev_grid.cols),
            &manifest.head_split,
            &head_outputs,
            &head_path,
            &manifest_path,
        )?;
        let load_ms = started.elapsed().as_secs_f64() * 1e3;
        log::info!(
            "model {} ({}) from {}: loaded and checked in {load_ms:.0} ms",
            manifest.model,
            manifest.variant,
            dir.display()
        );
        Ok(Bundle {
            dir: dir.to_path_buf(),
            manifest,
            trunk,
            views,
            head,
            view_order,
            head_order,
            load_ms,
        })
    }

    /// The trunk's input spec (`[1, H, W, 3]` u8).
    pub fn trunk_input(&self) -> &TensorSpec {
        &self.manifest.files.trunk.inputs[0]
    }

    /// The trunk's output spec (one camera's feature map).
    pub fn feature_spec(&self) -> &TensorSpec {
        &self.manifest.files.trunk.outputs[0]
    }

    /// Whether the head gives the network's per-axis sigma of the pose offset
    /// ([`HEAD_SIGMA_OUTPUT`]) besides the offset itself.
    pub fn head_has_sigma(&self) -> bool {
        // Checked by `check_manifest`: when present it is the second output, after `delta`.
        self.manifest
            .files
            .head
            .outputs
            .iter()
            .any(|t| t.name == HEAD_SIGMA_OUTPUT)
    }

    /// The spec of a head input by name (checked to exist by [`Bundle::open`]).
    pub fn head_input(&self, name: &str) -> Option<&TensorSpec> {
        self.manifest
            .files
            .head
            .inputs
            .iter()
            .find(|t| t.name == name)
    }
}

/// The position of each wanted input among the graph's inputs.
fn feed_order(
    path: &Path,
    field: &str,
    inputs: &[String],
    wanted: &[String],
) -> Result<Vec<usize>, BundleError> {
    wanted
        .iter()
        .map(|w| {
            inputs
                .iter()
                .position(|n| n == w)
                .ok_or_else(|| BundleError::GraphInterface {
                    path: path.to_path_buf(),
                    what: "inputs",
                    field: field.into(),
                    expected: format!("an input named {w}"),
                    actual: format!("{inputs:?}"),
                })
        })
        .collect()
}

/// With the IPM view the "top views" are the feature maps: the grid the tables index must be
/// the trunk's output, `[1, C, feat_rows, feat_cols]`.
fn check_ipm(path: &Path, m: &Manifest, features: &[usize]) -> Result<(), BundleError> {
    if m.warp.view != ViewKind::Ipm {
        return Ok(());
    }
    let Some(ipm) = m.warp.ipm else {
        return Err(field_err(
            path,
            "warp.ipm",
            "view is ipm but the feature map the tables read is not given".into(),
        ));
    };
    if (m.warp.topview_rows, m.warp.topview_cols) != (ipm.feat_rows, ipm.feat_cols) {
        return Err(field_err(
            path,
            "warp.topview_rows",
            format!(
                "{} x {} top-view cells, but the IPM reads a {} x {} feature map",
                m.warp.topview_rows, m.warp.topview_cols, ipm.feat_rows, ipm.feat_cols
            ),
        ));
    }
    if features.len() != 4 || features[2..] != [ipm.feat_rows, ipm.feat_cols] {
        return Err(field_err(
            path,
            "warp.ipm",
            format!(
                "the IPM reads a {} x {} feature map, the trunk returns {features:?}",
                ipm.feat_rows, ipm.feat_cols
            ),
        ));
    }
    Ok(())
}

fn field_err(path: &Path, field: &str, reason: String) -> BundleError {
    BundleError::ManifestField {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason,
    }
}

/// Parses `manifest.json` (read from `path`, named in every error) and checks its own
/// consistency, before any graph is read: what [`Bundle::open`] does first, and what the
/// manifest fuzz target drives.
pub fn parse_manifest(text: &str, path: &Path) -> Result<Manifest, BundleError> {
    let manifest: Manifest =
        serde_json::from_str(text).map_err(|e| BundleError::ManifestSyntax {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    check_manifest(&manifest, path)?;
    Ok(manifest)
}

/// The manifest's own consistency: format, version, camera count, the trunk and head
/// interfaces the engine relies on.
fn check_manifest(m: &Manifest, path: &Path) -> Result<(), BundleError> {
    if m.format != FORMAT {
        return Err(field_err(
            path,
            "format",
            format!("expected {FORMAT:?}, found {:?}", m.format),
        ));
    }
    if m.version != VERSION {
        return Err(field_err(
            path,
            "version",
            format!("this runtime reads version {VERSION}, found {}", m.version),
        ));
    }
    if m.n_cams == 0 || m.n_cams > MAX_CAMS {
        return Err(field_err(
            path,
            "n_cams",
            format!("expected 1..={MAX_CAMS}, found {}", m.n_cams),
        ));
    }
    if m.rig.cameras.len() != m.n_cams {
        return Err(field_err(
            path,
            "rig.cameras",
            format!(
                "{} cameras, but n_cams is {}",
                m.rig.cameras.len(),
                m.n_cams
            ),
        ));
    }
    if let Some(t) = &m.map_tensor {
        let names = bevloc_core::limits::MAP_ATTRIBUTE_NAMES;
        if t.input != "map"
            || t.shape != bevloc_core::limits::MAP_TENSOR_SHAPE
            || t.attributes != names
        {
            return Err(field_err(
                path,
                "map_tensor",
                format!(
                    "this runtime's encoder writes input \"map\" of {:?} with attributes {names:?}, \
                     the bundle expects input {:?} of {:?} with {:?}",
                    bevloc_core::limits::MAP_TENSOR_SHAPE,
                    t.input,
                    t.shape,
                    t.attributes
                ),
            ));
        }
    }
    if m.normalization.layout != "u8_nhwc" {
        return Err(field_err(
            path,
            "normalization.layout",
            format!(
                "this runtime feeds u8_nhwc, found {:?}",
                m.normalization.layout
            ),
        ));
    }
    let trunk = &m.files.trunk;
    let [h, w] = m.normalization.image_hw.map(|v| v as usize);
    expect_io(
        path,
        "files.trunk.inputs",
        &trunk.inputs,
        &[(TRUNK_INPUT, "uint8", vec![1, h, w, 3])],
    )?;
    let Some(features) = trunk.outputs.first().filter(|_| trunk.outputs.len() == 1) else {
        return Err(field_err(
            path,
            "files.trunk.outputs",
            "expected one output".into(),
        ));
    };
    if features.name != TRUNK_OUTPUT || features.dtype != "float32" {
        return Err(field_err(
            path,
            "files.trunk.outputs[0]",
            format!(
                "expected {TRUNK_OUTPUT} float32, found {} {}",
                features.name, features.dtype
            ),
        ));
    }
    check_ipm(path, m, &features.shape)?;
    let view = &m.files.view;
    let view_wanted: Vec<(String, &str, Vec<usize>)> = (0..m.n_cams)
        .map(|k| (feature_input(k), "float32", features.shape.clone()))
        .collect();
    expect_named(path, "files.view.inputs", &view.inputs, &view_wanted)?;
    let channels = features.shape.get(1).copied().unwrap_or(0);
    // Checked: the sizes are the file's, and a product past usize is a bad field, not a panic.
    let view_cells = m
        .warp
        .topview_rows
        .checked_mul(m.warp.topview_cols)
        .and_then(|t| t.checked_mul(m.n_cams))
        .ok_or_else(|| {
            field_err(
                path,
                "warp.topview_rows",
                format!(
                    "{} x {} cells per view for {} cameras is not a size",
                    m.warp.topview_rows, m.warp.topview_cols, m.n_cams
                ),
            )
        })?;
    expect_io(
        path,
        "files.view.outputs",
        &view.outputs,
        &[(VIEW_OUTPUT, "float32", vec![1, view_cells, channels])],
    )?;
    let head = &m.files.head;
    let mut head_wanted: Vec<(String, &str, Vec<usize>)> = vec![(
        HEAD_BEV_INPUT.into(),
        "float32",
        vec![1, channels, m.bev_grid.rows, m.bev_grid.cols],
    )];
    for name in HEAD_MAP_INPUTS {
        let shape = head
            .inputs
            .iter()
            .find(|t| t.name == name)
            .map(|t| t.shape.clone())
            .unwrap_or_default();
        head_wanted.push((name.into(), "float32", shape));
    }
    expect_named(path, "files.head.inputs", &head.inputs, &head_wanted)?;
    // The decoder is cut to these names in this order, and the engine reads the sigma as the
    // decoder's second output: any other list is refused here, before tract is involved.
    let outputs_are = |names: &[&str]| {
        head.outputs.len() == names.len()
            && head
                .outputs
                .iter()
                .zip(names)
                .all(|(t, n)| t.name == *n && t.dtype == "float32" && t.shape == [1, 3])
    };
    if !outputs_are(&[HEAD_OUTPUT]) && !outputs_are(&[HEAD_OUTPUT, HEAD_SIGMA_OUTPUT]) {
        return Err(field_err(
            path,
            "files.head.outputs",
            format!(
                "expected [{HEAD_OUTPUT}] or [{HEAD_OUTPUT}, {HEAD_SIGMA_OUTPUT}], each float32 \
                 [1, 3], found {:?}",
                head.outputs
            ),
        ));
    }
    Ok(())
}

/// `found` holds exactly the `wanted` tensors, in any order (the engine feeds by name).
fn expect_named(
    path: &Path,
    field: &str,
    found: &[TensorSpec],
    wanted: &[(String, &str, Vec<usize>)],
) -> Result<(), BundleError> {
    for (name, dtype, shape) in wanted {
        match found.iter().find(|t| &t.name == name) {
            Some(t) if t.dtype == *dtype && t.shape == *shape => {}
            Some(t) => {
                return Err(field_err(
                    path,
                    &format!("{field}.{name}"),
                    format!(
                        "expected {dtype} {shape:?}, found {} {:?}",
                        t.dtype, t.shape
                    ),
                ));
            }
            None => return Err(field_err(path, field, format!("no input named {name}"))),
        }
    }
    if found.len() != wanted.len() {
        return Err(field_err(
            path,
            field,
            format!("expected {} inputs, found {}", wanted.len(), found.len()),
        ));
    }
    Ok(())
}

fn expect_io(
    path: &Path,
    field: &str,
    found: &[TensorSpec],
    wanted: &[(&str, &str, Vec<usize>)],
) -> Result<(), BundleError> {
    let ok = found.len() == wanted.len()
        && found
            .iter()
            .zip(wanted)
            .all(|(t, (n, d, s))| t.name == *n && t.dtype == *d && t.shape == *s);
    if ok {
        Ok(())
    } else {
        Err(field_err(
            path,
            field,
            format!("expected {wanted:?}, found {found:?}"),
        ))
    }
}

/// Size and SHA-256 of a graph file against its manifest entry.
fn check_file(path: &Path, entry: &GraphFile, field: &str) -> Result<(), BundleError> {
    let io = |source| BundleError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let bytes = file.metadata().map_err(io)?.len();
    if bytes != entry.bytes {
        return Err(BundleError::Mismatch {
            path: path.to_path_buf(),
            field: format!("{field}.bytes"),
            expected: entry.bytes.to_string(),
            actual: bytes.to_string(),
        });
    }
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    check_digest(path, &format!("{field}.sha256"), &entry.sha256, hasher)
}

/// A finished SHA-256 against the manifest's hex digest (any case); a difference is a
/// [`BundleError::Mismatch`] naming `field`.
pub(crate) fn check_digest(
    path: &Path,
    field: &str,
    expected: &str,
    hasher: Sha256,
) -> Result<(), BundleError> {
    let actual: String = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    if actual != expected.to_ascii_lowercase() {
        return Err(BundleError::Mismatch {
            path: path.to_path_buf(),
            field: field.to_string(),
            expected: expected.to_string(),
            actual,
        });
    }
    Ok(())
}

fn datum_type(dtype: &str) -> Option<DatumType> {
    match dtype {
        "uint8" => Some(DatumType::U8),
        "int64" => Some(DatumType::I64),
        "float32" => Some(DatumType::F32),
        _ => None,
    }
}

fn describe_fact(fact: &InferenceFact) -> String {
    format!("{fact:?}")
}

fn tract_err(path: &Path, stage: &'static str) -> impl Fn(TractError) -> BundleError {
    move |e: TractError| BundleError::Tract {
        path: path.to_path_buf(),
        stage,
        reason: format!("{e:#}"),
    }
}

/// Loads, checks and optimizes an ONNX graph ([`load_typed`], then tract's optimizer).
fn load_graph(
    path: &Path,
    entry: &GraphFile,
    field: &str,
) -> Result<(Plan, Vec<String>), BundleError> {
    let (typed, inputs, _) = load_typed(path, entry, field)?;
    Ok((optimize(typed, path)?, inputs))
}

fn optimize(typed: TypedModel, path: &Path) -> Result<Plan, BundleError> {
    typed
        .into_optimized()
        .map_err(tract_err(path, "optimize"))?
        .into_runnable()
        .map_err(tract_err(path, "plan"))
}

/// The head's three plans: the map branch, the BEV branch and the decoder, cut from the
/// typed head at the manifest's tensor names; the decoder ends at `outputs` (the head's
/// outputs, checked by [`check_manifest`]). A name the graph lacks, or a decoder input that
/// is neither a branch output nor a head input, is an error naming `head_split`.
fn split_head(
    head: &TypedModel,
    head_proto: &tract_onnx::pb::ModelProto,
    (rows, cols): (usize, usize),
    split: &HeadSplit,
    outputs: &[&str],
    path: &Path,
    manifest_path: &Path,
) -> Result<HeadPlans, BundleError> {
    let field_err = |field: &str, reason: String| BundleError::ManifestField {
        path: manifest_path.to_path_buf(),
        field: format!("head_split.{field}"),
        reason,
    };
    fn names(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let (bev_out, map_out, dec_in) = (
        names(&split.bev_outputs),
        names(&split.map_outputs),
        names(&split.decoder_inputs),
    );
    if bev_out.is_empty() || map_out.is_empty() {
        return Err(field_err(
            "bev_outputs",
            "both branches need at least one output".into(),
        ));
    }
    let decoder_feed = dec_in
        .iter()
        .map(|name| {
            let at = |v: &[&str]| v.iter().position(|n| n == name);
            at(&bev_out)
                .map(DecoderFeed::Bev)
                .or_else(|| at(&map_out).map(DecoderFeed::Map))
                .or_else(|| at(&HEAD_MAP_INPUTS).map(DecoderFeed::Input))
                .ok_or_else(|| {
                    field_err(
                        "decoder_inputs",
                        format!("{name:?} is neither a branch output nor a map input of the head"),
                    )
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let cut = |field: &str, inputs: &[&str], outputs: &[&str]| {
        crate::split::cut(head, inputs, outputs)
            .map_err(|e| field_err(field, format!("cannot cut {} there: {e:#}", path.display())))
    };
    let map = cut("map_outputs", &HEAD_MAP_INPUTS, &map_out)?;
    let bev = cut("bev_outputs", &[HEAD_BEV_INPUT], &bev_out)?;
    let decoder = cut("decoder_inputs", &dec_in, outputs)?;
    let native = native_decoder(
        head,
        head_proto,
        (rows, cols),
        &dec_in,
        &decoder_feed,
        outputs,
        path,
    )?;
    Ok(HeadPlans {
        map: optimize(map, path)?,
        bev: optimize(bev, path)?,
        decoder: optimize(decoder, path)?,
        decoder_feed,
        native,
    })
}

/// The decoder with the correlation in Rust, if the head has the matching head's chunked
/// correlation; `None` (logged) if not. The chunks must be BEV-branch outputs and the map
/// features a map-branch output; the readout reads the scores and the decoder's other inputs.
fn native_decoder(
    head: &TypedModel,
    head_proto: &tract_onnx::pb::ModelProto,
    (rows, cols): (usize, usize),
    dec_in: &[&str],
    decoder_feed: &[DecoderFeed],
    outputs: &[&str],
    path: &Path,
) -> Result<Option<NativeDecoder>, BundleError> {
    // The decoder inputs that one branch gives, with the branch output's index.
    let from = |branch: fn(DecoderFeed) -> Option<usize>| -> Vec<(&str, usize)> {
        dec_in
            .iter()
            .zip(decoder_feed)
            .filter_map(|(name, feed)| branch(*feed).map(|k| (*name, k)))
            .collect()
    };
    let bev_inputs = from(|f| match f {
        DecoderFeed::Bev(k) => Some(k),
        _ => None,
    });
    let map_inputs = from(|f| match f {
        DecoderFeed::Map(k) => Some(k),
        _ => None,
    });
    let bev_names: Vec<&str> = bev_inputs.iter().map(|b| b.0).collect();
    let map_names: Vec<&str> = map_inputs.iter().map(|m| m.0).collect();
    let found = match crate::correlation_graph::find(
        head_proto, head, &bev_names, &map_names, rows, cols,
    ) {
        Ok(found) => found,
        Err(why) => {
            log::info!(
                "{}: decoder runs in tract (no chunked correlation: {why})",
                path.display()
            );
            return Ok(None);
        }
    };
    // The readout's inputs: the scores, then every decoder input the correlation does not read.
    let mut readout_in = vec![found.scores.as_str()];
    let mut readout_feed = Vec::new();
    for (name, feed) in dec_in.iter().zip(decoder_feed) {
        if *name != found.map && !found.chunks.iter().any(|c| c == name) {
            readout_in.push(name);
            readout_feed.push(*feed);
        }
    }
    let readout =
        crate::split::cut(head, &readout_in, outputs).map_err(|e| BundleError::Tract {
            path: path.to_path_buf(),
            stage: "cut the readout after the correlation of",
            reason: format!("{e:#}"),
        })?;
    let by_name =
        |name: &str, list: &[(&str, usize)]| list.iter().find(|(n, _)| *n == name).map(|(_, k)| *k);
    let chunks = found
        .chunks
        .iter()
        .map(|c| by_name(c, &bev_inputs).expect("found among the BEV inputs"))
        .collect();
    let map = by_name(&found.map, &map_inputs).expect("found among the map inputs");
    log::info!(
        "{}: correlation in Rust ({} chunks, {} hypotheses, {:.1} M multiply-adds), readout in tract",
        path.display(),
        found.spec.chunk_cells.len(),
        found.spec.scores_len(),
        found.spec.macs() as f64 / 1e6
    );
    Ok(Some(NativeDecoder {
        correlation: found.spec,
        chunks,
        map,
        readout: optimize(readout, path)?,
        readout_feed,
    }))
}

/// Loads an ONNX graph, checks its declared interface against the manifest entry, fixes the
/// input shapes to the manifest's and types it. Returns the typed graph, its input names in
/// graph order and the decoded ONNX graph.
fn load_typed(
    path: &Path,
    entry: &GraphFile,
    field: &str,
) -> Result<(TypedModel, Vec<String>, tract_onnx::pb::ModelProto), BundleError> {
    let tract_err = |stage: &'static str| tract_err(path, stage);
    // Decoded once, then translated: the same as tract's `model_for_path` for a graph without
    // external data (a bundle's graphs are single files, hashed by the manifest).
    let onnx = tract_onnx::onnx();
    let proto = onnx
        .proto_model_for_path(path)
        .map_err(tract_err("parse"))?;
    let mut model = onnx
        .model_for_proto_model(&proto)
        .map_err(tract_err("parse"))?;
    let input_names: Vec<String> = model
        .input_outlets()
        .map_err(tract_err("read the inputs of"))?
        .iter()
        .map(|o| model.node(o.node).name.clone())
        .collect();
    let interface =
        |what: &'static str, expected: String, actual: String| BundleError::GraphInterface {
            path: path.to_path_buf(),
            what,
            field: format!("{field}.{what}"),
            expected,
            actual,
        };
    let manifest_inputs: Vec<&str> = entry.inputs.iter().map(|t| t.name.as_str()).collect();
    if input_names != manifest_inputs {
        return Err(interface(
            "inputs",
            format!("{manifest_inputs:?}"),
            format!("{input_names:?}"),
        ));
    }
    for (i, spec) in entry.inputs.iter().enumerate() {
        let dt = datum_type(&spec.dtype).ok_or_else(|| BundleError::ManifestField {
            path: path.to_path_buf(),
            field: format!("{field}.inputs[{i}].dtype"),
            reason: format!("unsupported dtype {:?}", spec.dtype),
        })?;
        let declared = model
            .input_fact(i)
            .map_err(tract_err("read the inputs of"))?
            .clone();
        let wanted = InferenceFact::dt_shape(dt, spec.shape.clone());
        // The graph's declared type must agree with the manifest wherever the graph says
        // anything; unify fails on a differing dtype or a differing concrete dimension.
        let mut merged = declared.clone();
        if merged.unify_with(&wanted).is_err() {
            return Err(interface(
                "inputs",
                format!("{} {} {:?}", spec.name, spec.dtype, spec.shape),
                describe_fact(&declared),
            ));
        }
        model
            .set_input_fact(i, wanted)
            .map_err(tract_err("type the inputs of"))?;
    }
    let output_names: Vec<String> = model
        .output_outlets()
        .map_err(tract_err("read the outputs of"))?
        .iter()
        .map(|o| {
            model
                .outlet_label(*o)
                .map(str::to_string)
                .unwrap_or_else(|| model.node(o.node).name.clone())
        })
        .collect();
    let manifest_outputs: Vec<&str> = entry.outputs.iter().map(|t| t.name.as_str()).collect();
    if output_names != manifest_outputs {
        return Err(interface(
            "outputs",
            format!("{manifest_outputs:?}"),
            format!("{output_names:?}"),
        ));
    }
    let typed = model.into_typed().map_err(tract_err("type"))?;
    for (o, spec) in typed
        .output_outlets()
        .map_err(tract_err("read the outputs of"))?
        .to_vec()
        .iter()
        .zip(&entry.outputs)
    {
        let fact = typed.outlet_fact(*o).map_err(tract_err("type"))?;
        let shape: Option<Vec<usize>> = fact.shape.as_concrete().map(|s| s.to_vec());
        let dt_ok = datum_type(&spec.dtype) == Some(fact.datum_type);
        if !dt_ok || shape.as_deref() != Some(spec.shape.as_slice()) {
            return Err(interface(
                "outputs",
                format!("{} {} {:?}", spec.name, spec.dtype, spec.shape),
                format!("{:?} {:?}", fact.datum_type, shape),
            ));
        }
    }
    Ok((typed, input_names, proto))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped f32 manifest with its head outputs replaced by `outputs` (name, shape).
    fn with_head_outputs(outputs: &[(&str, &str)]) -> Manifest {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../model/artifacts/edge/f32")
            .join(MANIFEST_FILE);
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        v["files"]["head"]["outputs"] = outputs
            .iter()
            .map(|(name, dtype)| serde_json::json!({"name": name, "dtype": dtype, "shape": [1, 3]}))
            .collect();
        serde_json::from_value(v).unwrap()
    }

    fn check(outputs: &[(&str, &str)]) -> Result<(), BundleError> {
        check_manifest(&with_head_outputs(outputs), Path::new(MANIFEST_FILE))
    }

    #[test]
    fn a_head_may_give_delta_alone_or_delta_then_sigma() {
        check(&[("delta", "float32")]).unwrap();
        check(&[("delta", "float32"), ("sigma", "float32")]).unwrap();
    }

    #[test]
    fn other_head_outputs_are_refused_naming_the_field() {
        for outputs in [
            &[("sigma", "float32")][..],
            &[("delta", "float32"), ("other", "float32")],
            &[("sigma", "float32"), ("delta", "float32")],
            &[("delta", "float32"), ("sigma", "float16")],
            &[
                ("delta", "float32"),
                ("sigma", "float32"),
                ("sigma", "float32"),
            ],
            &[],
        ] {
            let err = check(outputs).unwrap_err();
            let msg = err.to_string();
            assert!(
                matches!(err, BundleError::ManifestField { .. })
                    && msg.contains("`files.head.outputs`"),
                "{outputs:?}: {msg}"
            );
        }
    }

    #[test]
    fn view_sizes_past_usize_are_a_field_error_not_a_panic() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../model/artifacts/edge/f32")
            .join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).unwrap();
        parse_manifest(&text, &path).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["warp"]["topview_rows"] = serde_json::json!(usize::MAX / 2);
        let err = parse_manifest(&v.to_string(), &path).unwrap_err();
        assert!(
            matches!(&err, BundleError::ManifestField { field, .. } if field == "warp.topview_rows"),
            "{err}"
        );
        let err = parse_manifest("{\"format\": 1}", &path).unwrap_err();
        assert!(matches!(err, BundleError::ManifestSyntax { .. }), "{err}");
    }
}
