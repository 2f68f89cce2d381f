//! Running a bundle's graphs with tract, with every input tensor allocated once.
//!
//! Inputs are `Arc<Tensor>`s that the runners own. A run hands tract a clone of the `Arc`
//! (a reference count, no copy); after the run tract has dropped its references, so the next
//! frame is written into the same memory through `Arc::get_mut`. What tract allocates inside
//! a run (every node's output, per tract's design) is its own, and constant per run.

use std::sync::Arc;
use std::time::Instant;

use tract_linalg::multithread::{Executor, multithread_tract_scope};
use tract_onnx::prelude::*;

use crate::bundle::{Bundle, HEAD_BEV_INPUT, HEAD_MAP_INPUTS, Plan};
use crate::error::{BundleError, InferError};
use crate::fusion::ViewFusion;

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
/// `init_from_true` (dx m, dy m, dyaw rad) out. It runs the view graph (the six View Relation
/// maps), the view fusion in Rust ([`ViewFusion`], with the rig's tables) and the head graph.
pub struct HeadRunner {
    view: State,
    head: State,
    n_cams: usize,
    /// View graph input position -> camera.
    view_feed: Vec<usize>,
    /// Head graph input position -> feed position (bev, then the map inputs).
    head_feed: Vec<usize>,
    fusion: ViewFusion,
    /// `[bev, map, element_mask, vector_mask]`, refilled in place each frame.
    inputs: [Arc<Tensor>; 4],
    /// tract's pool for the matrix products; `None` runs on the calling thread.
    executor: Option<Executor>,
    stages: HeadStages,
}

/// Wall time of the last [`HeadRunner::run`], by stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HeadStages {
    pub view_ms: f64,
    pub fusion_ms: f64,
    pub head_ms: f64,
}

fn input_order(order: &[usize]) -> Vec<usize> {
    let mut feed_of_input = vec![0; order.len()];
    for (feed, &input) in order.iter().enumerate() {
        feed_of_input[input] = feed;
    }
    feed_of_input
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl HeadRunner {
    /// Sessions of the bundle's view and head graphs, the view fusion of the rig's tables,
    /// and zeroed inputs. `threads` above 1 gives tract a pool of that many threads for the
    /// matrix products.
    pub fn new(
        bundle: &Bundle,
        tables: &HeadTables<'_>,
        threads: usize,
    ) -> Result<HeadRunner, InferError> {
        let session = |plan: &crate::bundle::Plan, file: &str| {
            spawn(plan, &bundle.dir.join(file)).map_err(|e| InferError::Run {
                graph: "head",
                reason: e.to_string(),
            })
        };
        let files = &bundle.manifest.files;
        let view = session(&bundle.view, &files.view.file)?;
        let head = session(&bundle.head, &files.head.file)?;
        let rows_in = files.view.outputs[0].shape[1];
        let channels = files.view.outputs[0].shape[2];
        let fusion = ViewFusion::new(
            tables.index,
            tables.weight,
            tables.coverage,
            rows_in,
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
        let inputs = [
            zeros(HEAD_BEV_INPUT)?,
            zeros(HEAD_MAP_INPUTS[0])?,
            zeros(HEAD_MAP_INPUTS[1])?,
            zeros(HEAD_MAP_INPUTS[2])?,
        ];
        if inputs[0].len() != fusion.cells() * channels {
            return Err(InferError::InputLength {
                input: "bev",
                expected: fusion.cells() * channels,
                actual: inputs[0].len(),
            });
        }
        Ok(HeadRunner {
            view,
            head,
            n_cams: bundle.manifest.n_cams,
            view_feed: input_order(&bundle.view_order),
            head_feed: input_order(&bundle.head_order),
            fusion,
            inputs,
            executor: (threads > 1).then(|| Executor::multithread(threads)),
            stages: HeadStages::default(),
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

    /// The map input buffers to fill before [`run`](HeadRunner::run).
    pub fn map_inputs_mut(&mut self) -> Result<MapInputs<'_>, InferError> {
        let [_, m, em, vm] = &mut self.inputs;
        Ok(MapInputs {
            map: refill::<f32>(m, "head", "map")?,
            element_mask: refill::<f32>(em, "head", "element_mask")?,
            vector_mask: refill::<f32>(vm, "head", "vector_mask")?,
        })
    }

    /// The BEV grid of the last run (`[C, rows, cols]`), for parity checks.
    pub fn bev(&self) -> Result<&[f32], InferError> {
        self.inputs[0]
            .to_plain_array_view::<f32>()
            .map_err(tract_run_err("head"))?
            .to_slice()
            .ok_or(InferError::Run {
                graph: "head",
                reason: "bev is not contiguous".into(),
            })
    }

    /// Runs the head on one feature map per camera (rig order) and the current map inputs.
    pub fn run(&mut self, features: &[TValue]) -> Result<[f32; 3], InferError> {
        self.run_with(features, &mut plain)
    }

    pub(crate) fn run_with(
        &mut self,
        features: &[TValue],
        exec: Exec<'_>,
    ) -> Result<[f32; 3], InferError> {
        if features.len() != self.n_cams {
            return Err(InferError::InputLength {
                input: "features",
                expected: self.n_cams,
                actual: features.len(),
            });
        }
        let t_view = Instant::now();
        let view_inputs: TVec<TValue> = self
            .view_feed
            .iter()
            .map(|&cam| features[cam].clone())
            .collect();
        let (view, head, pool) = (&mut self.view, &mut self.head, &self.executor);
        let mut run = |graph: &'static str, state: &mut State, inputs: TVec<TValue>| match pool {
            Some(pool) => multithread_tract_scope(pool.clone(), || exec(graph, state, inputs)),
            None => exec(graph, state, inputs),
        };
        let topviews = run("view", view, view_inputs).map_err(tract_run_err("view"))?;
        let view_ms = ms_since(t_view);
        let t_fusion = Instant::now();
        {
            let stacked = topviews
                .first()
                .and_then(|t| t.to_plain_array_view::<f32>().ok())
                .and_then(|v| v.to_slice())
                .ok_or(InferError::Run {
                    graph: "view",
                    reason: "output is not f32".into(),
                })?;
            let bev = refill::<f32>(&mut self.inputs[0], "head", "bev")?;
            self.fusion.run(stacked, bev)?;
        }
        drop(topviews);
        let fusion_ms = ms_since(t_fusion);
        let t_head = Instant::now();
        let head_inputs: TVec<TValue> = self
            .head_feed
            .iter()
            .map(|&feed| TValue::from_const(self.inputs[feed].clone()))
            .collect();
        let out = run("head", head, head_inputs).map_err(tract_run_err("head"))?;
        let view = out
            .first()
            .and_then(|t| t.to_plain_array_view::<f32>().ok())
            .filter(|v| v.len() == 3)
            .ok_or(InferError::Run {
                graph: "head",
                reason: "output is not 3 f32".into(),
            })?;
        let mut delta = [0f32; 3];
        for (d, v) in delta.iter_mut().zip(view.iter()) {
            *d = *v;
        }
        drop(out);
        self.stages = HeadStages {
            view_ms,
            fusion_ms,
            head_ms: ms_since(t_head),
        };
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(InferError::NonFinite { delta });
        }
        Ok(delta)
    }
}
