//! One step: a frame set and an initial pose in, the refined pose out.
//!
//! Everything a step touches is allocated in [`Localizer::new`]: decoders, resizers, the
//! trunk's input tensors, the local map, the head's inputs (the map encoder writes its
//! tensors there in place). The per-camera work
//! (decode, crop and resize, trunk) is split over two lanes, the second on a persistent helper
//! thread; in the head, the same helper runs the map branch while this thread runs the view
//! graph, the view fusion and the BEV branch (`bevloc_infer::HeadRunner`). The only heap
//! allocations of a steady-state step are tract's (every node's output, a constant count).

use std::time::Instant;

use bevloc_calib::{
    CalibError, Camera, IPM_MIN_DEPTH_M, IpmSpec, Rig, WarpSpec, WarpTables, ipm_tables,
    warp_tables,
};
use bevloc_capture::{CaptureError, Decoder, FrameSet, MAX_CAMS, StreamSpec};
use bevloc_core::ErrorKind;
use bevloc_infer::{
    Bundle, HeadRunner, HeadTables, InferError, Manifest, TValue, TrunkRunner, ViewKind,
};
use bevloc_map_core::encode::{DATA_SHAPE, ELEMENT_MASK_SHAPE, MAX_ELEMENTS, VECTOR_MASK_SHAPE};
use bevloc_map_core::{
    BevRange, CompiledMap, HdMap, LocalMap, MapTensorMut, QueryError, encode_into,
};
use bevloc_preprocess::Resizer;

use crate::pose::{
    CameraFault, CameraFaultAt, Latency, Pose2, PoseEstimate, Status, isometry, pose2, refine,
};
use bevloc_infer::Worker;

/// How a localizer runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalizerOptions {
    /// 1: everything on the calling thread; 2: the per-camera work on two lanes, and the
    /// head's map branch beside its BEV branch.
    pub threads: usize,
    /// Fewer map elements than this in range: the pose is unconstrained and passed through.
    /// Default 1: one element (a curb, a line) already constrains the lateral offset and yaw.
    pub min_elements: u32,
}

impl Default for LocalizerOptions {
    fn default() -> Self {
        LocalizerOptions {
            threads: 2,
            min_elements: 1,
        }
    }
}

/// What stops a localizer from being built; names the camera, file or field.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("rig {rig} and model {model} disagree: {reason}")]
    RigMismatch {
        rig: String,
        model: String,
        reason: String,
    },
    #[error("camera {camera}: {reason}")]
    Stream { camera: String, reason: String },
    #[error("camera {camera}: {source}")]
    Capture {
        camera: String,
        #[source]
        source: CaptureError,
    },
    #[error(transparent)]
    Calib(#[from] bevloc_calib::CalibError),
    #[error(transparent)]
    Map(#[from] bevloc_map_core::CompileError),
    #[error(transparent)]
    Bundle(#[from] bevloc_infer::BundleError),
    #[error(transparent)]
    Infer(#[from] InferError),
    #[error("model {model}: {reason}")]
    Model { model: String, reason: String },
    #[error("cannot start the second-core thread: {0}")]
    Thread(std::io::Error),
}

/// What stops one step; the frame set is reported, never dropped silently.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// NaN or infinite initial pose, or one off the map (from the map query).
    #[error("initial pose: {0}")]
    InitialPose(#[from] QueryError),
    /// The set does not have the cameras the localizer was built for.
    #[error("frame set: {0}")]
    Frames(String),
    /// No camera gave a usable frame.
    #[error("no usable camera frame in the set")]
    NoCameras,
    #[error(transparent)]
    Infer(#[from] InferError),
    #[error(transparent)]
    Worker(#[from] bevloc_infer::WorkerPanicked),
}

impl SetupError {
    /// The kind of failure: a rig, stream, map or model that does not fit is the caller's
    /// input; a thread that cannot start is the system's; wrapped errors say their own.
    pub fn kind(&self) -> ErrorKind {
        match self {
            SetupError::RigMismatch { .. }
            | SetupError::Stream { .. }
            | SetupError::Model { .. } => ErrorKind::Input,
            SetupError::Capture { source, .. } => source.kind(),
            SetupError::Calib(e) => e.kind(),
            SetupError::Map(e) => e.kind(),
            SetupError::Bundle(e) => e.kind(),
            SetupError::Infer(e) => e.kind(),
            SetupError::Thread(_) => ErrorKind::System,
        }
    }
}

impl StepError {
    /// The kind of failure: a bad initial pose or a frame set without the localizer's cameras
    /// is the caller's input; a set in which no camera gave a usable frame is the system's
    /// (the cameras); inference failures are internal.
    pub fn kind(&self) -> ErrorKind {
        match self {
            StepError::InitialPose(e) => e.kind(),
            StepError::Frames(_) => ErrorKind::Input,
            StepError::NoCameras => ErrorKind::System,
            StepError::Infer(e) => e.kind(),
            StepError::Worker(e) => e.kind(),
        }
    }
}

/// The cameras one thread handles.
struct Lane {
    trunk: TrunkRunner,
    /// (rig index, decoder, resizer) per camera of this lane.
    cams: Vec<(usize, Decoder, Resizer)>,
    /// Per rig camera, the last step's outcome: its features, or why it gave none (reported
    /// in the estimate, not only logged). `None`: not this lane's camera.
    outcomes: [Option<Result<TValue, CameraFault>>; MAX_CAMS],
    preprocess_ms: f64,
    trunk_ms: f64,
}

impl Lane {
    fn run(&mut self, set: &FrameSet) {
        let (mut pre, mut trunk) = (0.0, 0.0);
        for (cam, dec, resizer) in &mut self.cams {
            let cam = *cam;
            // The last step's features go before this step's trunk runs.
            self.outcomes[cam] = None;
            let slot = &set.slots[cam];
            if !slot.present {
                self.outcomes[cam] = Some(Err(CameraFault::NoFrame));
                continue;
            }
            let t0 = Instant::now();
            let rgb = match dec.decode(slot) {
                Ok(rgb) => rgb,
                Err(e) => {
                    log::warn!("{e}: camera left out of this set");
                    self.outcomes[cam] = Some(Err(CameraFault::Decode));
                    continue;
                }
            };
            let image = match self.trunk.image_mut() {
                Ok(i) => i,
                Err(e) => {
                    log::error!("{e}");
                    self.outcomes[cam] = Some(Err(CameraFault::Inference));
                    continue;
                }
            };
            if let Err(e) = resizer.run(rgb, image) {
                log::warn!(
                    "camera {}: {e}: camera left out of this set",
                    slot.spec.camera
                );
                self.outcomes[cam] = Some(Err(CameraFault::Resize));
                continue;
            }
            let t1 = Instant::now();
            self.outcomes[cam] = Some(self.trunk.run().map_err(|e| {
                log::warn!("camera {}: {e}", slot.spec.camera);
                CameraFault::Inference
            }));
            pre += (t1 - t0).as_secs_f64();
            trunk += t1.elapsed().as_secs_f64();
        }
        self.preprocess_ms = pre * 1e3;
        self.trunk_ms = trunk * 1e3;
    }
}

/// The runtime's pipeline for one rig, map and model bundle.
pub struct Localizer {
    streams: Vec<StreamSpec>,
    lanes: [Lane; 2],
    worker: Option<Worker>,
    head: HeadRunner,
    zero_feature: TValue,
    map: CompiledMap,
    range: BevRange,
    local: Box<LocalMap>,
    options: LocalizerOptions,
    variant: String,
    /// The most map vectors the head reads (`map_tensor.splat_vectors`); a frame whose map
    /// writes more is refined on the first ones and reported degraded.
    splat_vectors: Option<u32>,
}

/// The warp grids of a bundle's manifest, as `bevloc-calib` takes them.
pub fn warp_spec(m: &Manifest) -> WarpSpec {
    let (g, t) = (&m.bev_grid, &m.warp.topview);
    WarpSpec {
        bev_x_min: g.x_min,
        bev_x_max: g.x_max,
        bev_y_min: g.y_min,
        bev_y_max: g.y_max,
        bev_cell_m: g.cell_m,
        topview_depth_m: t.depth_m,
        topview_half_width_m: t.half_width_m,
        topview_cell_m: t.cell_m,
        topview_wedge_slope: t.wedge_slope,
    }
}

/// The view fusion's tables for a rig, as the bundle's view module needs them: from the
/// extrinsics (`linear`), or from the extrinsics and the cameras as the model sees them,
/// cropped and resized by the manifest's `normalization.preprocess` (`ipm`).
pub fn view_tables(rig: &Rig, m: &Manifest) -> Result<WarpTables, CalibError> {
    let grid = warp_spec(m);
    if m.warp.view == ViewKind::Linear {
        return warp_tables(rig, &grid);
    }
    let ipm = m.warp.ipm.ok_or_else(|| CalibError::BadWarpSpec {
        field: "warp.ipm",
        reason: "view is ipm but the manifest gives no feature map".into(),
    })?;
    if ipm.min_depth_m != IPM_MIN_DEPTH_M {
        return Err(CalibError::BadWarpSpec {
            field: "warp.ipm.min_depth_m",
            reason: format!(
                "the model was trained reading ground from {} m, this runtime reads from {IPM_MIN_DEPTH_M} m",
                ipm.min_depth_m
            ),
        });
    }
    let p = &m.normalization.preprocess;
    let cameras: Vec<Camera> = rig
        .cameras
        .iter()
        .map(|c| c.cropped_resized(p.crop_x, p.crop_y, p.crop_w, p.crop_h, p.out_w, p.out_h))
        .collect();
    let spec = IpmSpec {
        grid,
        feat_rows: ipm.feat_rows,
        feat_cols: ipm.feat_cols,
        stride: ipm.stride,
    };
    ipm_tables(&cameras, &spec)
}

/// The map query's range: the model's BEV grid.
pub fn bev_range(b: &Bundle) -> BevRange {
    let g = &b.manifest.bev_grid;
    BevRange {
        x_min_m: g.x_min,
        x_max_m: g.x_max,
        y_min_m: g.y_min,
        y_max_m: g.y_max,
    }
}

impl Localizer {
    /// Compiles `map`, then [`Localizer::with_compiled_map`].
    pub fn new(
        bundle: &Bundle,
        rig: &Rig,
        map: &HdMap,
        streams: &[StreamSpec],
        options: LocalizerOptions,
    ) -> Result<Localizer, SetupError> {
        let map = CompiledMap::from_map(map)?;
        Localizer::with_compiled_map(bundle, rig, map, streams, options)
    }

    /// Checks that rig, streams and model agree, then allocates everything a step needs. The
    /// map is the compiled form (a `.bevmap` file the ECU loads, or one compiled at start).
    pub fn with_compiled_map(
        bundle: &Bundle,
        rig: &Rig,
        map: CompiledMap,
        streams: &[StreamSpec],
        options: LocalizerOptions,
    ) -> Result<Localizer, SetupError> {
        let m = &bundle.manifest;
        let mismatch = |reason: String| SetupError::RigMismatch {
            rig: rig.name.clone(),
            model: format!("{} ({})", m.model, m.variant),
            reason,
        };
        if rig.cameras.len() != m.n_cams {
            return Err(mismatch(format!(
                "{} cameras in the rig, {} in the model",
                rig.cameras.len(),
                m.n_cams
            )));
        }
        for (k, (cam, want)) in rig.cameras.iter().zip(&m.rig.cameras).enumerate() {
            if cam.name != want.name {
                return Err(mismatch(format!(
                    "camera {k} is {} in the rig, {} in the model (feat_{k})",
                    cam.name, want.name
                )));
            }
        }
        if streams.len() != m.n_cams {
            return Err(mismatch(format!(
                "{} camera streams for {} cameras",
                streams.len(),
                m.n_cams
            )));
        }
        let spec = m.normalization.preprocess;
        let [h, w] = m.normalization.image_hw;
        if (spec.out_w, spec.out_h) != (w, h) {
            return Err(SetupError::Model {
                model: m.model.clone(),
                reason: format!(
                    "normalization.preprocess gives {}x{}, the trunk takes {w}x{h}",
                    spec.out_w, spec.out_h
                ),
            });
        }
        let mut lane_cams: [Vec<(usize, Decoder, Resizer)>; 2] = [Vec::new(), Vec::new()];
        let lanes = if options.threads > 1 { 2 } else { 1 };
        for (k, (s, cam)) in streams.iter().zip(&rig.cameras).enumerate() {
            let stream_err = |reason: String| SetupError::Stream {
                camera: s.camera.clone(),
                reason,
            };
            if s.camera != cam.name {
                return Err(stream_err(format!(
                    "stream {k} is for {}, the rig's camera {k} is {}",
                    s.camera, cam.name
                )));
            }
            if (s.width, s.height) != (cam.width, cam.height) {
                return Err(stream_err(format!(
                    "delivers {}x{}, the rig calibrates {}x{}",
                    s.width, s.height, cam.width, cam.height
                )));
            }
            let dec = Decoder::new(s).map_err(|e| SetupError::Capture {
                camera: s.camera.clone(),
                source: e,
            })?;
            let resizer =
                Resizer::new(spec, s.width, s.height).map_err(|e| stream_err(e.to_string()))?;
            // Alternate cameras between lanes: left and right views land on different cores.
            lane_cams[k % lanes].push((k, dec, resizer));
        }
        let tables = view_tables(rig, &bundle.manifest)?;
        let head = HeadRunner::new(
            bundle,
            &HeadTables {
                index: &tables.index,
                weight: &tables.weight,
                coverage: &tables.coverage,
            },
        )?;
        // The encoder writes the head's map inputs in place (encode_into), so their sizes must
        // be the encoder's layout.
        let want = [
            ("map", DATA_SHAPE.iter().product::<usize>()),
            ("element_mask", ELEMENT_MASK_SHAPE.iter().product()),
            ("vector_mask", VECTOR_MASK_SHAPE.iter().product()),
        ];
        for (name, len) in want {
            let got = bundle.head_input(name).map_or(0, |t| t.len());
            if got != len {
                return Err(SetupError::Model {
                    model: m.model.clone(),
                    reason: format!(
                        "head input {name} has {got} values, the map encoder writes {len}"
                    ),
                });
            }
        }
        let zero_feature = TValue::from_const(std::sync::Arc::new(zero_features(
            &bundle.feature_spec().shape,
        )?));
        let [c0, c1] = lane_cams;
        let lanes = [
            Lane {
                trunk: TrunkRunner::new(bundle)?,
                cams: c0,
                outcomes: Default::default(),
                preprocess_ms: 0.0,
                trunk_ms: 0.0,
            },
            Lane {
                trunk: TrunkRunner::new(bundle)?,
                cams: c1,
                outcomes: Default::default(),
                preprocess_ms: 0.0,
                trunk_ms: 0.0,
            },
        ];
        let worker = if options.threads > 1 {
            Some(Worker::start("bevloc-lane1").map_err(SetupError::Thread)?)
        } else {
            None
        };
        Ok(Localizer {
            streams: streams.to_vec(),
            lanes,
            worker,
            head,
            zero_feature,
            map,
            range: bev_range(bundle),
            local: LocalMap::new_boxed(),
            options,
            variant: m.variant.clone(),
            splat_vectors: m.map_tensor.as_ref().and_then(|t| t.splat_vectors),
        })
    }

    /// The model variant (`f32`, `int8-qop`).
    pub fn variant(&self) -> &str {
        &self.variant
    }

    /// The camera streams the localizer takes, in rig order.
    pub fn streams(&self) -> &[StreamSpec] {
        &self.streams
    }

    /// Refines `world_from_vehicle_initial` with the frames of `set`.
    pub fn step(
        &mut self,
        set: &FrameSet,
        world_from_vehicle_initial: Pose2,
    ) -> Result<PoseEstimate, StepError> {
        let initial = &isometry(world_from_vehicle_initial);
        let t_start = Instant::now();
        if set.slots.len() != self.streams.len() {
            return Err(StepError::Frames(format!(
                "{} frames for {} cameras",
                set.slots.len(),
                self.streams.len()
            )));
        }
        for (slot, want) in set.slots.iter().zip(&self.streams) {
            if slot.spec != *want {
                return Err(StepError::Frames(format!(
                    "camera {}: set up for {} {}x{}, the set holds {} {} {}x{}",
                    want.camera,
                    want.format,
                    want.width,
                    want.height,
                    slot.spec.camera,
                    slot.spec.format,
                    slot.spec.width,
                    slot.spec.height
                )));
            }
        }
        // Map first: a NaN or off-map initial pose is refused before any inference.
        let t_map = Instant::now();
        self.map.query(initial, &self.range, &mut self.local)?;
        let encoded = {
            let inputs = self.head.map_inputs_mut()?;
            // Sizes checked in new(): a mismatch here is a bug, not input.
            let view = MapTensorMut::from_flat(inputs.map, inputs.element_mask, inputs.vector_mask)
                .ok_or_else(|| InferError::Run {
                    graph: "head",
                    reason: "the map inputs are not the encoder's layout".into(),
                })?;
            encode_into(&self.local, &self.range, view)
        };
        let map_elements = self.local.len() as u32;
        // The head splats the first `splat_vectors` written vectors (cue elements first): a
        // denser map is refined on those, and the frame says it did not see the whole map.
        let map_unread = self
            .splat_vectors
            .map_or(0, |cap| encoded.vectors_written.saturating_sub(cap));
        if map_unread > 0 {
            log::warn!(
                "map: {} vectors in range, the model reads the first {}: frame degraded",
                encoded.vectors_written,
                encoded.vectors_written - map_unread
            );
        }
        // The encoder's fixed capacity (MAX_ELEMENTS slots of MAX_VECTORS) keeps the
        // longitudinal cues first and then the nearest elements: a dense city often has a
        // few far boundaries or dividers more than the slots (the paper's cap), which the frame
        // does not need. A cue left out is evidence lost: the frame says so.
        let cues_lost = encoded
            .cue_elements_in
            .saturating_sub(encoded.cue_elements_written);
        if cues_lost > 0 {
            log::warn!(
                "map: {} of {} longitudinal-cue elements in range left out by the encoder's {} slots: frame degraded",
                cues_lost,
                encoded.cue_elements_in,
                MAX_ELEMENTS
            );
        } else if encoded.elements_dropped > 0 || encoded.vectors_dropped > 0 {
            log::debug!(
                "map: {} elements in range, the {} farthest left out and {} vectors cut by the encoder's slots",
                encoded.elements_in,
                encoded.elements_dropped,
                encoded.vectors_dropped
            );
        }
        let map_ms = t_map.elapsed().as_secs_f64() * 1e3;
        let p0 = pose2(initial);
        let mut latency = Latency {
            map_ms,
            ..Latency::default()
        };
        if map_elements < self.options.min_elements {
            latency.total_ms = t_start.elapsed().as_secs_f64() * 1e3;
            return Ok(PoseEstimate {
                stamp_ns: set.stamp_ns,
                world_from_vehicle: p0,
                delta: [0.0; 3],
                sigma: None,
                status: Status::Unconstrained,
                missing_cameras: heapless::Vec::new(),
                camera_faults: heapless::Vec::new(),
                map_elements,
                latency,
            });
        }
        let [l0, l1] = &mut self.lanes;
        match &self.worker {
            Some(w) => w.join(&mut || l1.run(set), || l0.run(set))?,
            None => {
                l0.run(set);
                l1.run(set);
            }
        }
        latency.preprocess_ms = l0.preprocess_ms.max(l1.preprocess_ms);
        latency.trunk_ms = l0.trunk_ms.max(l1.trunk_ms);
        let mut features: heapless::Vec<TValue, MAX_CAMS> = heapless::Vec::new();
        let mut missing: heapless::Vec<u8, MAX_CAMS> = heapless::Vec::new();
        let mut faults: heapless::Vec<CameraFaultAt, MAX_CAMS> = heapless::Vec::new();
        for cam in 0..self.streams.len() {
            // Each camera belongs to one lane; the other lane's slot is `None`.
            let outcome = l0.outcomes[cam].as_ref().or(l1.outcomes[cam].as_ref());
            let f = match outcome {
                Some(Ok(f)) => f.clone(),
                other => {
                    // Capacity MAX_CAMS >= the camera count, checked at setup.
                    let _ = missing.push(cam as u8);
                    // `None` would be a camera of no lane (setup gives each one a lane).
                    let fault = match other {
                        Some(Err(fault)) => *fault,
                        _ => CameraFault::NoFrame,
                    };
                    let _ = faults.push(CameraFaultAt {
                        camera: cam as u8,
                        fault,
                    });
                    self.zero_feature.clone()
                }
            };
            let _ = features.push(f);
        }
        if missing.len() == self.streams.len() {
            return Err(StepError::NoCameras);
        }
        let t_head = Instant::now();
        let d = self.head.run(&features, self.worker.as_ref())?;
        latency.head_ms = t_head.elapsed().as_secs_f64() * 1e3;
        let stages = self.head.stages();
        latency.view_ms = stages.view_ms;
        latency.fusion_ms = stages.fusion_ms;
        let delta = d.map(f64::from);
        let sigma = self.head.sigma().map(|s| s.map(f64::from));
        let refined = pose2(&refine(initial, delta));
        let status =
            if missing.is_empty() && !set.unsynchronized && map_unread == 0 && cues_lost == 0 {
                Status::Ok
            } else {
                Status::Degraded
            };
        latency.total_ms = t_start.elapsed().as_secs_f64() * 1e3;
        Ok(PoseEstimate {
            stamp_ns: set.stamp_ns,
            world_from_vehicle: refined,
            delta,
            sigma,
            status,
            missing_cameras: missing,
            camera_faults: faults,
            map_elements,
            latency,
        })
    }
}

/// A zero tensor of a feature map's shape: the features of a camera that gave no frame
/// (no evidence, rather than the trunk's response to a black image).
fn zero_features(shape: &[usize]) -> Result<bevloc_infer::Tensor, SetupError> {
    bevloc_infer::Tensor::zero::<f32>(shape).map_err(|e| SetupError::Model {
        model: "feature map".into(),
        reason: format!("{e:#}"),
    })
}
