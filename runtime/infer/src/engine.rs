//! Running a bundle's graphs with tract, with every input tensor allocated once.
//!
//! Inputs are `Arc<Tensor>`s that the runners own. A run hands tract a clone of the `Arc`
//! (a reference count, no copy); after the run tract has dropped its references, so the next
//! frame is written into the same memory through `Arc::get_mut`. What tract allocates inside
//! a run (every node's output, per tract's design) is its own, and constant per run.

use std::sync::Arc;

use tract_linalg::multithread::{Executor, multithread_tract_scope};
use tract_onnx::prelude::*;

use crate::bundle::{Bundle, Plan};
use crate::error::{BundleError, InferError};

/// The state tract keeps between runs of one plan.
pub(crate) type State = TypedSimpleState;

/// How a runner hands its inputs to tract: a plain run, or one with a per-node hook
/// (`crate::profile`).
pub(crate) type Exec<'e> = &'e mut dyn FnMut(&mut State, TVec<TValue>) -> TractResult<TVec<TValue>>;

fn plain(state: &mut State, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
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

/// The head: all cameras' features, the warp tables and the map tensor in; the pose offset
/// `init_from_true` (dx m, dy m, dyaw rad) out.
pub struct HeadRunner {
    state: State,
    n_cams: usize,
    /// Graph input position -> feed position (features, tables, map inputs).
    feed_of_input: Vec<usize>,
    tables: [Arc<Tensor>; 3],
    map: [Arc<Tensor>; 3],
    /// tract's pool for the head's matrix products; `None` runs on the calling thread.
    executor: Option<Executor>,
}

fn tensor_from<T: Datum + Copy>(
    data: &[T],
    shape: &[usize],
    input: &'static str,
) -> Result<Arc<Tensor>, InferError> {
    let expected: usize = shape.iter().product();
    if data.len() != expected {
        return Err(InferError::InputLength {
            input,
            expected,
            actual: data.len(),
        });
    }
    Tensor::from_shape(shape, data)
        .map(Arc::new)
        .map_err(tract_run_err("head"))
}

impl HeadRunner {
    /// A session of the bundle's head with the rig's tables and zeroed map inputs. `threads`
    /// above 1 gives tract a pool of that many threads for the head's matrix products.
    pub fn new(
        bundle: &Bundle,
        tables: &HeadTables<'_>,
        threads: usize,
    ) -> Result<HeadRunner, InferError> {
        let path = bundle.dir.join(&bundle.manifest.files.head.file);
        let state = spawn(&bundle.head, &path).map_err(|e| InferError::Run {
            graph: "head",
            reason: e.to_string(),
        })?;
        let spec = |name: &str| {
            bundle
                .head_input(name)
                .map(|s| s.shape.clone())
                .ok_or(InferError::Run {
                    graph: "head",
                    reason: format!("no input {name}"),
                })
        };
        let tables = [
            tensor_from(tables.index, &spec("warp_index")?, "warp_index")?,
            tensor_from(tables.weight, &spec("warp_weight")?, "warp_weight")?,
            tensor_from(tables.coverage, &spec("coverage")?, "coverage")?,
        ];
        let zeros = |name: &str| -> Result<Arc<Tensor>, InferError> {
            Tensor::zero::<f32>(&spec(name)?)
                .map(Arc::new)
                .map_err(tract_run_err("head"))
        };
        let map = [zeros("map")?, zeros("element_mask")?, zeros("vector_mask")?];
        let mut feed_of_input = vec![0; bundle.head_order.len()];
        for (feed, &input) in bundle.head_order.iter().enumerate() {
            feed_of_input[input] = feed;
        }
        let executor = (threads > 1).then(|| Executor::multithread(threads));
        Ok(HeadRunner {
            state,
            n_cams: bundle.manifest.n_cams,
            feed_of_input,
            tables,
            map,
            executor,
        })
    }

    /// Number of cameras (feature inputs).
    pub fn n_cams(&self) -> usize {
        self.n_cams
    }

    /// The map input buffers to fill before [`run`](HeadRunner::run).
    pub fn map_inputs_mut(&mut self) -> Result<MapInputs<'_>, InferError> {
        let [m, em, vm] = &mut self.map;
        Ok(MapInputs {
            map: refill::<f32>(m, "head", "map")?,
            element_mask: refill::<f32>(em, "head", "element_mask")?,
            vector_mask: refill::<f32>(vm, "head", "vector_mask")?,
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
        let n = self.n_cams;
        let inputs: TVec<TValue> = self
            .feed_of_input
            .iter()
            .map(|&feed| {
                if feed < n {
                    features[feed].clone()
                } else if feed < n + 3 {
                    TValue::from_const(self.tables[feed - n].clone())
                } else {
                    TValue::from_const(self.map[feed - n - 3].clone())
                }
            })
            .collect();
        let state = &mut self.state;
        let out = match &self.executor {
            Some(pool) => multithread_tract_scope(pool.clone(), || exec(state, inputs)),
            None => exec(state, inputs),
        }
        .map_err(tract_run_err("head"))?;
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
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(InferError::NonFinite { delta });
        }
        Ok(delta)
    }
}
