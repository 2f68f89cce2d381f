//! The golden sample that `model/` exports with each bundle (`golden.safetensors`): one
//! frame's inputs and onnxruntime's outputs. The parity test replays it, and `bevloc
//! profile` times the graphs on it, so both run on the exact tensors the bundle was checked
//! with.

use std::path::PathBuf;

use safetensors::SafeTensors;
use sha2::{Digest, Sha256};

use crate::bundle::{Bundle, check_digest};
use crate::error::BundleError;

/// One golden frame, flattened in the graphs' layouts (camera-major where per camera).
#[derive(Debug, Clone)]
pub struct Golden {
    /// `[n_cams, H, W, 3]` u8 RGB, the trunk's input per camera.
    pub images: Vec<u8>,
    /// `[n_cams, C, h, w]`: onnxruntime's trunk output per camera.
    pub features: Vec<f32>,
    pub warp_index: Vec<i64>,
    pub warp_weight: Vec<f32>,
    pub coverage: Vec<f32>,
    pub map: Vec<f32>,
    pub element_mask: Vec<f32>,
    pub vector_mask: Vec<f32>,
    /// `[C, rows, cols]`: onnxruntime's view graph output fused (`model/`'s numpy fusion).
    pub bev: Vec<f32>,
    /// onnxruntime's head output (dx m, dy m, dyaw rad).
    pub delta: [f32; 3],
}

impl Golden {
    /// Reads the bundle's golden file, after checking it against the manifest's hash.
    pub fn open(bundle: &Bundle) -> Result<Golden, BundleError> {
        let entry = bundle
            .manifest
            .golden
            .as_ref()
            .ok_or_else(|| BundleError::ManifestField {
                path: bundle.dir.join(crate::MANIFEST_FILE),
                field: "golden".into(),
                reason: "the bundle ships no golden sample".into(),
            })?;
        let path = bundle.dir.join(&entry.file);
        let bytes = std::fs::read(&path).map_err(|source| BundleError::Io {
            path: path.clone(),
            source,
        })?;
        let mut hasher = Sha256::new();
        hasher.update(&bytes);
        check_digest(&path, "golden.sha256", &entry.sha256, hasher)?;
        let syntax = |reason: String| BundleError::Golden {
            path: path.clone(),
            reason,
        };
        let st = SafeTensors::deserialize(&bytes).map_err(|e| syntax(e.to_string()))?;
        let reader = Reader {
            st: &st,
            path: &path,
        };
        let delta_v = reader.f32s("delta")?;
        let delta: [f32; 3] = delta_v
            .as_slice()
            .try_into()
            .map_err(|_| syntax(format!("`delta` has {} values, not 3", delta_v.len())))?;
        Ok(Golden {
            images: reader.bytes("images", 1)?.to_vec(),
            features: reader.f32s("features")?,
            warp_index: reader.i64s("warp_index")?,
            warp_weight: reader.f32s("warp_weight")?,
            coverage: reader.f32s("coverage")?,
            map: reader.f32s("map")?,
            element_mask: reader.f32s("element_mask")?,
            vector_mask: reader.f32s("vector_mask")?,
            bev: reader.f32s("bev")?,
            delta,
        })
    }

    /// Camera `k`'s image (`H * W * 3` bytes), for `n_cams` cameras.
    pub fn image(&self, k: usize, n_cams: usize) -> &[u8] {
        let per = self.images.len() / n_cams.max(1);
        &self.images[k * per..(k + 1) * per]
    }

    /// Camera `k`'s onnxruntime feature map.
    pub fn feature(&self, k: usize, n_cams: usize) -> &[f32] {
        let per = self.features.len() / n_cams.max(1);
        &self.features[k * per..(k + 1) * per]
    }
}

struct Reader<'a> {
    st: &'a SafeTensors<'a>,
    path: &'a PathBuf,
}

impl Reader<'_> {
    fn bytes(&self, name: &str, elem: usize) -> Result<&[u8], BundleError> {
        let t = self.st.tensor(name).map_err(|e| BundleError::Golden {
            path: self.path.clone(),
            reason: format!("tensor `{name}`: {e}"),
        })?;
        let data = t.data();
        if data.len() % elem != 0 {
            return Err(BundleError::Golden {
                path: self.path.clone(),
                reason: format!(
                    "tensor `{name}`: {} bytes, not a multiple of {elem}",
                    data.len()
                ),
            });
        }
        Ok(data)
    }

    fn f32s(&self, name: &str) -> Result<Vec<f32>, BundleError> {
        Ok(self
            .bytes(name, 4)?
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    fn i64s(&self, name: &str) -> Result<Vec<i64>, BundleError> {
        Ok(self
            .bytes(name, 8)?
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect())
    }
}
