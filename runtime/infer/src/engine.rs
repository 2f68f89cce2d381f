//! Running a bundle's graphs with tract, with every input tensor allocated once.
//!
//! Inputs are `Arc<Tensor>`s that the runners own. A run hands tract a clone of the `Arc`
//! (a reference count, no copy); after the run tract has dropped its references, so the next
//! frame is written into the same memory through `Arc::get_mut`. What tract allocates inside
//! a run (every node's output, per tract's design) is its own, and constant per run.

use std::sync::Arc;
use std::time::Instant;

use tract_onnx::prelude::*;

use crate::bundle::{
    Bundle, DecoderFeed, HEAD_BEV_INPUT, HEAD_MAP_INPUTS, HEAD_OUTPUT, HEAD_SIGMA_OUTPUT, MAX_CAMS,
    NativeDecoder, Plan,
};
use crate::correlation::Correlation;
use crate::error::{BundleError, InferError};
use crate::fusion::ViewFusion;
use crate::worker::Worker;

/// The state tract keeps between runs of one plan.
pub(crate) type State = TypedSimpleState;

/// How a runner hands its inputs to tract: a plain run, or one with a per-node hook
/// (`crate::profile`). The first argument names the graph.
pub(crate) type Exec<'e> =
    &'e mut dyn FnMut(&'static str, &mut State, TVec<TValue>) -> TractResult<TVec<TValue>>;

fn plain(_: &'static str, state: &mut State, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
    state.run(inputs)
}

fn tract_run_err(graph: &'static str) -> impl Fn(TractError) -> InferError {
    move |e| InferError::Run {
        graph,
        reason: format!("{e:#}"),
    }
}

fn spawn(plan: &Plan, path: &std::path::Path) -> Result<State, BundleError> {
    plan.spawn().map_err(|e| BundleError::Tract {
        path: path.to_path_buf(),
        stage: "start a session of",
        reason: format!("{e:#}"),
    })
}

/// The mutable view of an input tensor that tract has released.
fn refill<'a, T: Datum>(
    t: &'a mut Arc<Tensor>,
    graph: &'static str,
    input: &'static str,
) -> Result<&'a mut [T], InferError> {
    let tensor = Arc::get_mut(t).ok_or(InferError::InputHeld { graph, input })?;
    tensor
        .to_plain_array_view_mut::<T>()
        .map_err(tract_run_err(graph))?
        .into_slice()
        .ok_or(InferError::Run {
            graph,
            reason: format!("input `{input}` is not contiguous"),
        })
}

/// One camera's trunk: u8 `[1, H, W, 3]` image in, feature map out. One runner per thread;
/// the plan is shared.
pub struct TrunkRunner {
    state: State,
    image: Arc<Tensor>,
}

impl TrunkRunner {
    /// A session of the bundle's trunk with its input buffer.
    pub fn new(bundle: &Bundle) -> Result<TrunkRunner, BundleError> {
        let path = bundle.dir.join(&bundle.manifest.files.trunk.file);
        let state = spawn(&bundle.trunk, &path)?;
        let shape = &bundle.trunk_input().shape;
        let image = Arc::new(Tensor::zero::<u8>(shape).map_err(|e| BundleError::Tract {
            path,
            stage: "allocate the input of",
            reason: format!("{e:#}"),
        })?);
        Ok(TrunkRunner { state, image })
    }

    /// The image buffer (`H * W * 3` bytes, RGB, rows top to bottom) to fill before [`run`].
    ///
    /// [`run`]: TrunkRunner::run
    pub fn image_mut(&mut self) -> Result<&mut [u8], InferError> {
        refill::<u8>(&mut self.image, "trunk", "image")
    }

    /// Runs the trunk on the current image; returns its feature map as tract holds it, ready
    /// to feed the head without a copy.
    pub fn run(&mut self) -> Result<TValue, InferError> {
        self.run_with(&mut plain)
    }

    pub(crate) fn run_with(&mut self, exec: Exec<'_>) -> Result<TValue, InferError> {
        let mut out = exec(
            "trunk",
            &mut self.state,
            tvec![TValue::from_const(self.image.clone())],
        )
        .map_err(tract_run_err("trunk"))?;
        out.pop().ok_or(InferError::Run {
            graph: "trunk",
            reason: "no output".into(),
        })
    }
}

/// The rig-dependent head inputs, computed once at start (`bevloc_calib::warp_tables`).
pub struct HeadTables<'a> {
    /// `[n_cams, 4, cells]`.
    pub index: &'a [i64],
    /// `[n_cams, 4, cells]`.
    pub weight: &'a [f32],
    /// `[cells]`.
    pub coverage: &'a [f32],
}

/// The map inputs of the head, to be filled for each frame.
pub struct MapInputs<'a> {
    /// `[1, 32, 128, 8]`.
    pub map: &'a mut [f32],
    /// `[1, 32]`.
    pub element_mask: &'a mut [f32],
    /// `[1, 32, 128]`.
    pub vector_mask: &'a mut [f32],
}

/// The head: all cameras' feature maps and the map tensor in, the pose offset
/// `init_from_true` (dx m, dy m, dyaw rad) out, and, when the bundle's head has it, the
/// network's per-axis sigma of that offset ([`HeadRunner::sigma`]). It runs the view graph
/// (the six View Relation maps), the view fusion in Rust ([`ViewFusion`], with the rig's
/// tables), then the head's two branches and its decoder ([`crate::bundle::HeadPlans`]).
/// With a [`Worker`], the map branch runs on the second core while this thread runs the view
/// graph, the fusion and the BEV branch; without one, all of it runs here. Either way each graph computes the same
/// values: the result does not depend on the schedule.
pub struct HeadRunner {
    front: Front,
    map: MapBranch,
    decoder: Decoder,
    n_cams: usize,
    stages: HeadStages,
    /// Whether the decoder has the sigma output (its second).
    has_sigma: bool,
    /// The last successful run's sigma; `None` without a sigma output or after a failed run.
    sigma: Option<[f32; 3]>,
}

/// The head's last stage, on both branches' outputs.
enum Decoder {
    /// tract's decoder graph, fed in `feed`'s order.
    Graph {
        state: State,
        feed: Vec<DecoderFeed>,
    },
    /// The correlation in Rust, then tract's readout ([`NativeDecoder`]).
    Native(Box<NativeRun>),
}

struct NativeRun {
    correlation: Correlation,
    /// The BEV branch output of each chunk, the map branch output of the map features.
    chunks: Vec<usize>,
    map: usize,
    /// `[1, P, K, S]`, the readout's first input, refilled in place each frame.
    scores: Arc<Tensor>,
    readout: State,
    readout_feed: Vec<DecoderFeed>,
}

impl NativeRun {
    fn new(native: &NativeDecoder, path: &std::path::Path) -> Result<NativeRun, BundleError> {
        let sp = &native.correlation;
        let scores = Tensor::zero::<f32>(&[1, sp.phases, sp.yaws, sp.shifts]).map_err(|e| {
            BundleError::Tract {
                path: path.to_path_buf(),
                stage: "allocate the correlation scores of",
                reason: format!("{e:#}"),
            }
        })?;
        Ok(NativeRun {
            correlation: Correlation::new(sp.clone()),
            chunks: native.chunks.clone(),
            map: native.map,
            scores: Arc::new(scores),
            readout: spawn(&native.readout, path)?,
            readout_feed: native.readout_feed.clone(),
        })
    }

    /// The correlation of the branches' outputs into `scores`.
    fn correlate(
        &mut self,
        bev_out: &TVec<TValue>,
        map_out: &TVec<TValue>,
    ) -> Result<(), InferError> {
        let corr_err = |reason: String| InferError::Run {
            graph: "decoder",
            reason: format!("correlation: {reason}"),
        };
        for (c, &k) in self.chunks.iter().enumerate() {
            let chunk = f32_slice(bev_out.get(k), "bev", k)?;
            self.correlation.set_chunk(c, chunk).map_err(corr_err)?;
        }
        self.correlation
            .set_map(f32_slice(map_out.get(self.map), "map", self.map)?)
            .map_err(corr_err)?;
        let scores = refill::<f32>(&mut self.scores, "decoder", "scores")?;
        self.correlation.scores(scores).map_err(corr_err)
    }
}

/// Output `k` of a branch as contiguous f32 values.
fn f32_slice<'t>(
    t: Option<&'t TValue>,
    graph: &'static str,
    k: usize,
) -> Result<&'t [f32], InferError> {
    t.and_then(|t| t.to_plain_array_view::<f32>().ok())
        .and_then(|v| v.to_slice())
        .ok_or_else(|| InferError::Run {
            graph,
            reason: format!("output {k} for the decoder is missing or not contiguous f32"),
        })
}

/// The cameras' view graphs, the view fusion and the BEV branch: features in, the BEV
/// branch's outputs out.
struct Front {
    /// One session per camera's view graph (rig order).
    views: Vec<State>,
    /// Each camera's last top view `[1, T, C]`, kept between the two halves of a step.
    topviews: Vec<Option<TValue>>,
    bev: State,
    fusion: ViewFusion,
    /// The fused BEV grid, the BEV branch's input, refilled in place each frame.
    grid: Arc<Tensor>,
}

/// Runs the view graphs of `cams` (sessions and output slots of those cameras only).
fn run_views(
    first_cam: usize,
    features: &[TValue],
    states: &mut [State],
    slots: &mut [Option<TValue>],
    exec: Exec<'_>,
) -> Result<(), InferError> {
    for (k, (state, slot)) in states.iter_mut().zip(slots.iter_mut()).enumerate() {
        let f = features[first_cam + k].clone();
        let mut out = exec("view", state, tvec![f]).map_err(tract_run_err("view"))?;
        *slot = Some(out.pop().ok_or(InferError::Run {
            graph: "view",
            reason: "no output".into(),
        })?);
    }
    Ok(())
}

impl Front {
    /// The fusion of the top views the view graphs left, then the BEV branch. Returns its
    /// outputs and the (fusion, BEV branch) milliseconds.
    fn fuse_and_encode(&mut self, exec: Exec<'_>) -> Result<(TVec<TValue>, [f64; 2]), InferError> {
        let t_fusion = Instant::now();
        {
            let mut slices: [&[f32]; MAX_CAMS] = [&[]; MAX_CAMS];
            for (slice, top) in slices.iter_mut().zip(&self.topviews) {
                *slice = top
                    .as_ref()
                    .and_then(|t| t.to_plain_array_view::<f32>().ok())
                    .and_then(|v| v.to_slice())
                    .ok_or(InferError::Run {
                        graph: "view",
                        reason: "a top view is missing or not f32".into(),
                    })?;
            }
            let grid = refill::<f32>(&mut self.grid, "head", "bev")?;
            self.fusion.run(&slices[..self.topviews.len()], grid)?;
        }
        for top in &mut self.topviews {
            *top = None;
        }
        let fusion_ms = ms_since(t_fusion);
        let t_bev = Instant::now();
        let out = exec(
            "bev",
            &mut self.bev,
            tvec![TValue::from_const(self.grid.clone())],
        )
        .map_err(tract_run_err("bev"))?;
        Ok((out, [fusion_ms, ms_since(t_bev)]))
    }
}

/// The map branch: the map inputs in, the queries and their positional code out.
struct MapBranch {
    state: State,
    /// `[map, element_mask, vector_mask]`, refilled in place each frame.
    inputs: [Arc<Tensor>; 3],
}

/// Wall time of the last [`HeadRunner::run`], by stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HeadStages {
    pub view_ms: f64,
    pub fusion_ms: f64,
    /// The BEV branch (reduction CNN, transformer encoder).
    pub bev_ms: f64,
    /// The map branch (map encoder, the queries' positional code): on the second core when
    /// there is one, overlapped with the view graph, the fusion and the BEV branch.
    pub map_ms: f64,
    pub decoder_ms: f64,
    /// Of `decoder_ms`, the correlation in Rust (0 when tract runs the whole decoder).
    pub correlation_ms: f64,
    /// The whole head, view graph to pose offset.
    pub head_ms: f64,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Output `k` of the decoder (`name`), which must hold three f32 values.
fn decoder_output3(out: &TVec<TValue>, k: usize, name: &str) -> Result<[f32; 3], InferError> {
    let values = out
        .get(k)
        .and_then(|t| t.to_plain_array_view::<f32>().ok())
        .and_then(|v| v.to_slice())
        .ok_or_else(|| InferError::Run {
            graph: "decoder",
            reason: format!("output {k} ({name}) is missing or not f32"),
        })?;
    values.try_into().map_err(|_| InferError::Run {
        graph: "decoder",
        reason: format!("{name} has {} values, expected 3", values.len()),
    })
}

impl MapBranch {
    /// Returns the map branch's outputs and the milliseconds.
    fn run(&mut self, exec: Exec<'_>) -> Result<(TVec<TValue>, f64), InferError> {
        let t = Instant::now();
        let feed: TVec<TValue> = self
            .inputs
            .iter()
            .map(|t| TValue::from_const(t.clone()))
            .collect();
        let out = exec("map", &mut self.state, feed).map_err(tract_run_err("map"))?;
        Ok((out, ms_since(t)))
    }
}

impl HeadRunner {
    /// Sessions of the bundle's view graph and head plans, the view fusion of the rig's
    /// tables, and zeroed inputs.
    pub fn new(bundle: &Bundle, tables: &HeadTables<'_>) -> Result<HeadRunner, InferError> {
        let session = |plan: &crate::bundle::Plan, file: &str| {
            spawn(plan, &bundle.dir.join(file)).map_err(|e| InferError::Run {
                graph: "head",
                reason: e.to_string(),
            })
        };
        let files = &bundle.manifest.files;
        let n_cams = bundle.manifest.n_cams;
        let rows_per_cam = files.view.outputs[0].shape[1] / n_cams.max(1);
        let channels = files.view.outputs[0].shape[2];
        let fusion = ViewFusion::new(
            tables.index,
            tables.weight,
            tables.coverage,
            n_cams,
            rows_per_cam,
            channels,
        )?;
        let zeros = |name: &str| -> Result<Arc<Tensor>, InferError> {
            let shape =
                bundle
                    .head_input(name)
                    .map(|s| s.shape.clone())
                    .ok_or(InferError::Run {
                        graph: "head",
                        reason: format!("no input {name}"),
                    })?;
            Tensor::zero::<f32>(&shape)
                .map(Arc::new)
                .map_err(tract_run_err("head"))
        };
        let grid = zeros(HEAD_BEV_INPUT)?;
        if grid.len() != fusion.cells() * channels {
            return Err(InferError::InputLength {
                input: "bev",
                expected: fusion.cells() * channels,
                actual: grid.len(),
            });
        }
        let n = bundle.manifest.n_cams;
        let front = Front {
            views: bundle
                .views
                .iter()
                .map(|p| session(p, &files.view.file))
                .collect::<Result<Vec<_>, _>>()?,
            topviews: vec![None; n],
            bev: session(&bundle.head.bev, &files.head.file)?,
            fusion,
            grid,
        };
        let map = MapBranch {
            state: session(&bundle.head.map, &files.head.file)?,
            inputs: [
                zeros(HEAD_MAP_INPUTS[0])?,
                zeros(HEAD_MAP_INPUTS[1])?,
                zeros(HEAD_MAP_INPUTS[2])?,
            ],
        };
        let head_path = bundle.dir.join(&files.head.file);
        let decoder = match &bundle.head.native {
            Some(native) => Decoder::Native(Box::new(NativeRun::new(native, &head_path).map_err(
                |e| InferError::Run {
                    graph: "head",
                    reason: e.to_string(),
                },
            )?)),
            None => Decoder::Graph {
                state: session(&bundle.head.decoder, &files.head.file)?,
                feed: bundle.head.decoder_feed.clone(),
            },
        };
        Ok(HeadRunner {
            front,
            map,
            decoder,
            n_cams: bundle.manifest.n_cams,
            stages: HeadStages::default(),
            has_sigma: bundle.head_has_sigma(),
            sigma: None,
        })
    }

    /// Number of cameras (feature inputs).
    pub fn n_cams(&self) -> usize {
        self.n_cams
    }

    /// The stage times of the last run.
    pub fn stages(&self) -> HeadStages {
        self.stages
    }

    /// The network's per-axis one-sigma of the last run's pose offset (x m, y m, yaw rad, in
    /// the vehicle frame of the initial pose): finite and non-negative. `None` when the
    /// bundle's head has no sigma output, or when the last run failed.
    pub fn sigma(&self) -> Option<[f32; 3]> {
        self.sigma
    }

    /// The map input buffers to fill before [`run`](HeadRunner::run).
    pub fn map_inputs_mut(&mut self) -> Result<MapInputs<'_>, InferError> {
        let [m, em, vm] = &mut self.map.inputs;
        Ok(MapInputs {
            map: refill::<f32>(m, "head", "map")?,
            element_mask: refill::<f32>(em, "head", "element_mask")?,
            vector_mask: refill::<f32>(vm, "head", "vector_mask")?,
        })
    }

    /// The BEV grid of the last run (`[C, rows, cols]`), for parity checks.
    pub fn bev(&self) -> Result<&[f32], InferError> {
        self.front
            .grid
            .to_plain_array_view::<f32>()
            .map_err(tract_run_err("head"))?
            .to_slice()
            .ok_or(InferError::Run {
                graph: "head",
                reason: "bev is not contiguous".into(),
            })
    }

    /// Runs the head on one feature map per camera (rig order) and the current map inputs.
    /// With `worker`: the first half of the cameras' view graphs there, the other half here;
    /// then the map branch there, the fusion and the BEV branch here; then the decoder.
    pub fn run(
        &mut self,
        features: &[TValue],
        worker: Option<&Worker>,
    ) -> Result<[f32; 3], InferError> {
        // A failed run, bad features included, must not leave the previous frame's sigma behind.
        self.sigma = None;
        self.check_features(features)?;
        let Some(w) = worker else {
            return self.run_with(features, &mut plain);
        };
        let t_head = Instant::now();
        let panicked = |graph: &'static str| {
            move |_| InferError::Run {
                graph,
                reason: "the second core's job panicked".into(),
            }
        };
        let front = &mut self.front;
        let half = front.views.len() / 2;
        let (states_a, states_b) = front.views.split_at_mut(half);
        let (slots_a, slots_b) = front.topviews.split_at_mut(half);
        let mut views_a = Ok(());
        let views_b = w
            .join(
                &mut || views_a = run_views(0, features, states_a, slots_a, &mut plain),
                || run_views(half, features, states_b, slots_b, &mut plain),
            )
            .map_err(panicked("view"))?;
        views_a?;
        views_b?;
        let view_ms = ms_since(t_head);
        let map = &mut self.map;
        let mut map_out = None;
        let front_out = w
            .join(&mut || map_out = Some(map.run(&mut plain)), || {
                front.fuse_and_encode(&mut plain)
            })
            .map_err(panicked("map"))?;
        let map_out = map_out.ok_or(InferError::Run {
            graph: "map",
            reason: "the second core did not run the map branch".into(),
        })??;
        self.finish(t_head, view_ms, front_out?, map_out, &mut plain)
    }

    /// [`run`](HeadRunner::run) on this thread alone, each graph through `exec`
    /// (`crate::profile`'s per-node clock, or a plain run).
    pub(crate) fn run_with(
        &mut self,
        features: &[TValue],
        exec: Exec<'_>,
    ) -> Result<[f32; 3], InferError> {
        self.sigma = None;
        self.check_features(features)?;
        let t_head = Instant::now();
        let front = &mut self.front;
        run_views(0, features, &mut front.views, &mut front.topviews, exec)?;
        let view_ms = ms_since(t_head);
        let map_out = self.map.run(exec)?;
        let front_out = self.front.fuse_and_encode(exec)?;
        self.finish(t_head, view_ms, front_out, map_out, exec)
    }

    fn check_features(&self, features: &[TValue]) -> Result<(), InferError> {
        if features.len() != self.n_cams {
            return Err(InferError::InputLength {
                input: "features",
                expected: self.n_cams,
                actual: features.len(),
            });
        }
        Ok(())
    }

    /// The decoder on both branches' outputs; records the stage times.
    fn finish(
        &mut self,
        t_head: Instant,
        view_ms: f64,
        (bev_out, [fusion_ms, bev_ms]): (TVec<TValue>, [f64; 2]),
        (map_out, map_ms): (TVec<TValue>, f64),
        exec: Exec<'_>,
    ) -> Result<[f32; 3], InferError> {
        let t_decoder = Instant::now();
        let missing = |graph: &'static str, k: usize| InferError::Run {
            graph,
            reason: format!("no output {k} for the decoder"),
        };
        let inputs = &self.map.inputs;
        let source = |src: DecoderFeed| -> Result<TValue, InferError> {
            Ok(match src {
                DecoderFeed::Bev(k) => bev_out.get(k).cloned().ok_or_else(|| missing("bev", k))?,
                DecoderFeed::Map(k) => map_out.get(k).cloned().ok_or_else(|| missing("map", k))?,
                DecoderFeed::Input(k) => {
                    TValue::from_const(inputs.get(k).ok_or_else(|| missing("head", k))?.clone())
                }
            })
        };
        let mut correlation_ms = 0.0;
        let out = match &mut self.decoder {
            Decoder::Graph { state, feed: order } => {
                let feed = order
                    .iter()
                    .map(|&src| source(src))
                    .collect::<Result<TVec<_>, _>>()?;
                drop((bev_out, map_out));
                exec("decoder", state, feed).map_err(tract_run_err("decoder"))?
            }
            Decoder::Native(run) => {
                run.correlate(&bev_out, &map_out)?;
                correlation_ms = ms_since(t_decoder);
                let mut feed: TVec<TValue> = tvec![TValue::from_const(run.scores.clone())];
                for &src in &run.readout_feed {
                    feed.push(source(src)?);
                }
                drop((bev_out, map_out));
                exec("decoder", &mut run.readout, feed).map_err(tract_run_err("decoder"))?
            }
        };
        // Copied out into fixed arrays, so the sigma costs no heap allocation per frame.
        let delta = decoder_output3(&out, 0, HEAD_OUTPUT)?;
        let sigma = if self.has_sigma {
            Some(decoder_output3(&out, 1, HEAD_SIGMA_OUTPUT)?)
        } else {
            None
        };
        drop(out);
        self.stages = HeadStages {
            view_ms,
            fusion_ms,
            bev_ms,
            map_ms,
            decoder_ms: ms_since(t_decoder),
            correlation_ms,
            head_ms: ms_since(t_head),
        };
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(InferError::NonFinite { delta });
        }
        if let Some(sigma) = sigma
            && !sigma.iter().all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(InferError::BadSigma { sigma });
        }
        self.sigma = sigma;
        Ok(delta)
    }
}
