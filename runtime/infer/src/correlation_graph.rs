//! Finding the matching head's chunked correlation in the head graph, so that the runtime can
//! compute it in Rust ([`crate::correlation`]) and leave tract only the readout after it.
//!
//! The exporter writes the correlation as, for each chunk `c` of BEV cells:
//! `MatMul(chunk_c, Reshape(Gather(Reshape(map features), index_c, axis = 3)))`, the products
//! summed by a chain of Adds that starts from a constant zero. The chunks are BEV-branch
//! outputs and the map features a map-branch output (the manifest's `head_split`). This module
//! checks that exact pattern, by node types and tensor names in the ONNX graph and by shapes in
//! the typed one, and reads the Gather indices. Anything else (another head, another exporter)
//! is reported as not found and the decoder stays tract's: the pattern is an optimisation, not
//! a requirement of the bundle format.

use std::collections::HashMap;

use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::correlation::CorrelationSpec;

/// The correlation as the graph holds it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FoundCorrelation {
    /// The decoder inputs that are the rotated BEV features' chunks, in the sum's order.
    pub chunks: Vec<String>,
    /// The decoder input that is the map features `[P, D, rows, cols]` of the widened grid.
    pub map: String,
    /// The tensor the chain of Adds ends in: the scores `[1, P, K, S]`.
    pub scores: String,
    pub spec: CorrelationSpec,
}

/// The ONNX graph's nodes by the tensors they make and read.
struct Graph<'g> {
    producer: HashMap<&'g str, &'g pb::NodeProto>,
    consumers: HashMap<&'g str, Vec<&'g pb::NodeProto>>,
    initializers: HashMap<&'g str, &'g pb::TensorProto>,
}

impl<'g> Graph<'g> {
    fn new(g: &'g pb::GraphProto) -> Graph<'g> {
        let mut producer = HashMap::new();
        let mut consumers: HashMap<&str, Vec<&pb::NodeProto>> = HashMap::new();
        for node in &g.node {
            for o in &node.output {
                producer.insert(o.as_str(), node);
            }
            for i in &node.input {
                consumers.entry(i.as_str()).or_default().push(node);
            }
        }
        let initializers = g.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
        Graph {
            producer,
            consumers,
            initializers,
        }
    }

    /// The node of type `op` that makes `tensor`.
    fn made_by(&self, tensor: &str, op: &str) -> Result<&'g pb::NodeProto, String> {
        match self.producer.get(tensor) {
            Some(n) if n.op_type == op => Ok(n),
            Some(n) => Err(format!("{tensor:?} is made by a {}, not a {op}", n.op_type)),
            None => Err(format!("nothing in the graph makes {tensor:?}")),
        }
    }

    /// The one node that reads `tensor`, which must be of type `op`.
    fn only_reader(&self, tensor: &str, op: &str) -> Result<&'g pb::NodeProto, String> {
        match self.consumers.get(tensor).map(Vec::as_slice) {
            Some([n]) if n.op_type == op => Ok(n),
            Some([n]) => Err(format!("{tensor:?} is read by a {}, not a {op}", n.op_type)),
            _ => Err(format!("{tensor:?} is not read by exactly one node")),
        }
    }

    /// The value of a constant tensor (a Constant node's or an initializer), as integers or
    /// floats widened to f64.
    fn constant(&self, tensor: &str) -> Option<Vec<f64>> {
        let t = match self.producer.get(tensor) {
            Some(n) if n.op_type == "Constant" => n
                .attribute
                .iter()
                .find(|a| a.name == "value")
                .and_then(|a| a.t.as_ref())?,
            Some(_) => return None,
            None => *self.initializers.get(tensor)?,
        };
        tensor_values(t)
    }
}

/// A TensorProto's values (f32, i32 or i64; inline or raw little-endian), widened to f64.
fn tensor_values(t: &pb::TensorProto) -> Option<Vec<f64>> {
    use pb::tensor_proto::DataType;
    let raw = &t.raw_data;
    match DataType::try_from(t.data_type).ok()? {
        DataType::Float if raw.is_empty() => Some(t.float_data.iter().map(|&v| v as f64).collect()),
        DataType::Float => Some(
            raw.chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")) as f64)
                .collect(),
        ),
        DataType::Int32 if raw.is_empty() => Some(t.int32_data.iter().map(|&v| v as f64).collect()),
        DataType::Int32 => Some(
            raw.chunks_exact(4)
                .map(|b| i32::from_le_bytes(b.try_into().expect("4 bytes")) as f64)
                .collect(),
        ),
        DataType::Int64 if raw.is_empty() => Some(t.int64_data.iter().map(|&v| v as f64).collect()),
        DataType::Int64 => Some(
            raw.chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64)
                .collect(),
        ),
        _ => None,
    }
}

/// The concrete shape of a named tensor of the typed graph.
fn shape(typed: &TypedModel, tensor: &str) -> Result<Vec<usize>, String> {
    let outlet = typed
        .find_outlet_label(tensor)
        .ok_or_else(|| format!("the typed graph has no tensor {tensor:?}"))?;
    let fact = typed.outlet_fact(outlet).map_err(|e| format!("{e:#}"))?;
    fact.shape
        .as_concrete()
        .map(<[usize]>::to_vec)
        .ok_or_else(|| format!("{tensor:?} has no concrete shape"))
}

fn expect_shape(typed: &TypedModel, tensor: &str, want: &[usize]) -> Result<(), String> {
    let got = shape(typed, tensor)?;
    if got != want {
        return Err(format!("{tensor:?} has shape {got:?}, expected {want:?}"));
    }
    Ok(())
}

/// The correlation of a head whose decoder reads `bev_chunks` (BEV-branch outputs, in the
/// decoder's input order) and `map_outputs` (map-branch outputs), on a BEV grid of `rows` x
/// `cols` cells. `Err` says why the graph is not the pattern.
pub(crate) fn find(
    onnx: &pb::ModelProto,
    typed: &TypedModel,
    bev_chunks: &[&str],
    map_outputs: &[&str],
    rows: usize,
    cols: usize,
) -> Result<FoundCorrelation, String> {
    let g = Graph::new(onnx.graph.as_ref().ok_or("the ONNX model has no graph")?);
    if bev_chunks.is_empty() {
        return Err("no BEV chunks".into());
    }
    let mut map: Option<&str> = None;
    let mut index = Vec::with_capacity(bev_chunks.len());
    let mut sum: Option<&str> = None;
    let mut products = Vec::with_capacity(bev_chunks.len());
    for (c, &chunk) in bev_chunks.iter().enumerate() {
        let mm = g.only_reader(chunk, "MatMul")?;
        if mm.input.first().map(String::as_str) != Some(chunk) || mm.input.len() != 2 {
            return Err(format!(
                "chunk {chunk:?} is not the left operand of its MatMul"
            ));
        }
        let unfolded = g.made_by(&mm.input[1], "Reshape")?;
        g.only_reader(&unfolded.output[0], "MatMul")?;
        let gather = g.made_by(&unfolded.input[0], "Gather")?;
        g.only_reader(&gather.output[0], "Reshape")?;
        let axis = gather
            .attribute
            .iter()
            .find(|a| a.name == "axis")
            .map_or(0, |a| a.i);
        if axis != 3 && axis != -1 {
            return Err(format!(
                "{:?} gathers along axis {axis}, not 3",
                gather.name
            ));
        }
        let flat = g.made_by(&gather.input[0], "Reshape")?;
        let source = flat.input[0].as_str();
        if !map_outputs.contains(&source) {
            return Err(format!(
                "{:?} does not reshape a map-branch output",
                flat.name
            ));
        }
        if *map.get_or_insert(source) != source {
            return Err("the chunks gather from different map features".into());
        }
        let idx = g
            .constant(&gather.input[1])
            .ok_or_else(|| format!("{:?}'s indices are not a constant", gather.name))?;
        index.push(idx.iter().map(|&v| v as i64).collect::<Vec<i64>>());
        // The sum: Add(zero, product_0), then Add(previous, product_c).
        let add = g.only_reader(&mm.output[0], "Add")?;
        let other = add
            .input
            .iter()
            .find(|i| **i != mm.output[0])
            .ok_or_else(|| format!("{:?} adds its product to itself", add.name))?;
        match sum {
            None => {
                let zero = g
                    .constant(other)
                    .is_some_and(|v| v.iter().all(|&x| x == 0.0));
                if !zero {
                    return Err(format!("{:?} does not start the sum from zero", add.name));
                }
            }
            Some(prev) if prev == other => {}
            Some(_) => return Err(format!("{:?} does not continue the sum", add.name)),
        }
        if c + 1 < bev_chunks.len() {
            g.only_reader(&add.output[0], "Add")?;
        }
        sum = Some(add.output[0].as_str());
        products.push((
            chunk,
            unfolded.output[0].as_str(),
            gather.output[0].as_str(),
            flat,
        ));
    }
    let (map, scores) = (
        map.expect("one chunk at least"),
        sum.expect("one chunk at least"),
    );
    // The map features and their flattened form feed nothing but the correlation's Gathers, so
    // the readout after it needs neither.
    let flat_nodes: Vec<&str> = products.iter().map(|p| p.3.name.as_str()).collect();
    let gathers: Vec<&str> = products.iter().map(|p| p.2).collect();
    for reader in g.consumers.get(map).into_iter().flatten() {
        if !flat_nodes.contains(&reader.name.as_str()) {
            return Err(format!(
                "{map:?} is read by {:?}, outside the correlation",
                reader.name
            ));
        }
    }
    for (_, _, _, flat) in &products {
        for reader in g
            .consumers
            .get(flat.output[0].as_str())
            .into_iter()
            .flatten()
        {
            if reader.op_type != "Gather" || !gathers.contains(&reader.output[0].as_str()) {
                return Err(format!(
                    "{:?} is read by {:?}, outside the correlation",
                    flat.output[0], reader.name
                ));
            }
        }
    }
    let ms = shape(typed, map)?;
    let sc = shape(typed, scores)?;
    let [p, d, h, w] = ms[..] else {
        return Err(format!(
            "the map features have shape {ms:?}, expected 4 axes"
        ));
    };
    let [1, p2, k, s] = sc[..] else {
        return Err(format!(
            "the scores have shape {sc:?}, expected [1, P, K, S]"
        ));
    };
    if p2 != p {
        return Err(format!("{p} map phases, {p2} in the scores"));
    }
    for (chunk, unfolded, gathered, flat) in &products {
        expect_shape(typed, &flat.output[0], &[1, p, d, h * w])?;
        let cs = shape(typed, chunk)?;
        let [1, 1, k2, dl] = cs[..] else {
            return Err(format!(
                "chunk {chunk:?} has shape {cs:?}, expected [1, 1, K, D * cells]"
            ));
        };
        if k2 != k || dl % d != 0 {
            return Err(format!(
                "chunk {chunk:?} has shape {cs:?}, not [1, 1, {k}, {d} * cells]"
            ));
        }
        expect_shape(typed, gathered, &[1, p, d, dl / d * s])?;
        expect_shape(typed, unfolded, &[1, p, dl, s])?;
    }
    let spec = CorrelationSpec::from_gather(p, k, d, s, rows, cols, h * w, &index)?;
    Ok(FoundCorrelation {
        chunks: bev_chunks.iter().map(|c| c.to_string()).collect(),
        map: map.to_string(),
        scores: scores.to_string(),
        spec,
    })
}
