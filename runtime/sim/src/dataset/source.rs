//! The synthetic world as a [`SampleSource`]: trajectory, look, render, map query and encoding.

use bevloc_calib::{Camera, Rig};
use bevloc_map::{BevRange, CompiledMap, HdMap, LocalMap, MapTensor, encode};
use bevloc_preprocess::{PreprocessSpec, Resizer};
use nalgebra::{Isometry2, Point2};
use rand::Rng;
use serde::Serialize;

use super::error::DatasetError;
use super::index::{DatasetMeta, InputFile};
use super::layout::{BEV_TRUTH_CELL_M, SampleLayout};
use super::sample::Sample;
use super::writer::{SampleSource, sample_rng};
use crate::look::Look;
use crate::render::{RenderOptions, Renderer};
use crate::scene::GroundClass;
use crate::trajectory::{
    Perturbation, PerturbedPose, Split, TrajectoryConfig, TrajectorySampler, pose_xyyaw,
};

/// The most perturbations per sample (K): the map tensors of one sample grow with K.
pub const MAX_PERTURBATIONS: usize = 64;

/// What a synthetic dataset is made of, besides the map and the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetOptions {
    /// Base seed: sample `i` uses [`sample_rng`]`(seed, i)`.
    pub seed: u64,
    /// Lanelets to draw true poses from.
    pub split: Split,
    /// Perturbed initial poses per true pose (K).
    pub perturbations: usize,
    /// Their half-widths.
    pub perturbation: Perturbation,
    /// Native camera to model input.
    pub preprocess: PreprocessSpec,
    /// The map query's and `bev_truth`'s range.
    pub range: BevRange,
    /// Render natively and run the runtime's [`Resizer`] (true), or render directly at the
    /// model-input camera (false: the cheap path, equal within the renderer's stated tolerance).
    pub native: bool,
    /// Half-width of the true poses' lateral offset from the centreline, metres.
    pub lateral_offset_m: f64,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            seed: 0,
            split: Split::All,
            perturbations: 1,
            perturbation: Perturbation::PAPER,
            preprocess: PreprocessSpec::EDGE_1600X900,
            range: BevRange::PAPER,
            native: false,
            lateral_offset_m: TrajectoryConfig::default().lateral_offset_m,
        }
    }
}

/// The model-input camera of a native camera under `spec`.
pub fn model_camera(camera: &Camera, spec: &PreprocessSpec) -> Camera {
    camera.cropped_resized(
        spec.crop_x,
        spec.crop_y,
        spec.crop_w,
        spec.crop_h,
        spec.out_w,
        spec.out_h,
    )
}

/// Makes samples from an HD map and a rig (see `model/README.md` for what a sample holds).
pub struct SimSource {
    options: DatasetOptions,
    rig: Rig,
    compiled: CompiledMap,
    sampler: TrajectorySampler,
    renderer: Renderer,
    /// One resizer per camera, for `native`.
    resizers: Vec<Resizer>,
    layout: SampleLayout,
    meta: DatasetMeta,
}

impl SimSource {
    /// Builds everything that is shared by all samples: the compiled map, the lanes of the
    /// split, the renderer's scene and (for `native`) one resizer per camera. `map_file` and
    /// `rig_file` identify the inputs in the index.
    pub fn new(
        map: &HdMap,
        rig: &Rig,
        map_file: InputFile,
        rig_file: InputFile,
        options: DatasetOptions,
    ) -> Result<SimSource, DatasetError> {
        if options.perturbations == 0 || options.perturbations > MAX_PERTURBATIONS {
            return Err(DatasetError::BadOption {
                field: "perturbations",
                value: options.perturbations.to_string(),
                expected: "1..=64",
            });
        }
        if !options.range.is_valid() {
            return Err(DatasetError::BadOption {
                field: "range",
                value: format!("{:?}", options.range),
                expected: "finite, min < max",
            });
        }
        let p = options.perturbation;
        let perturbation_ok = [p.longitudinal_m, p.lateral_m, p.yaw_rad]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0);
        if !perturbation_ok {
            return Err(DatasetError::BadOption {
                field: "perturbation",
                value: format!("{p:?}"),
                expected: "finite, >= 0",
            });
        }
        if rig.cameras.is_empty() {
            return Err(DatasetError::BadOption {
                field: "rig",
                value: rig.name.clone(),
                expected: "at least one camera",
            });
        }
        let mut resizers = Vec::with_capacity(rig.cameras.len());
        for cam in &rig.cameras {
            let r = Resizer::new(options.preprocess, cam.width, cam.height).map_err(|e| {
                DatasetError::Preprocess {
                    camera: cam.name.clone(),
                    source: e,
                }
            })?;
            if options.native {
                resizers.push(r);
            }
        }
        let trajectory = TrajectoryConfig {
            split: options.split,
            lateral_offset_m: options.lateral_offset_m,
            ..TrajectoryConfig::default()
        };
        let sampler = TrajectorySampler::new(map, trajectory)?;
        // Cameras and the network see one world: crate::sim_world, with every painted dash mapped.
        let world = crate::sim_world(map);
        let compiled = CompiledMap::from_map(&world)?;
        let mut renderer = Renderer::new(&world);
        if options.native {
            // A native frame is sampled at pixel centres like a camera's pixels; the resizer's
            // area average then does what supersampling does on the cheap path.
            renderer
                .set_options(RenderOptions { supersample: 1 })
                .map_err(|e| DatasetError::Render {
                    index: 0,
                    source: e,
                })?;
        }
        let range = options.range;
        let layout = SampleLayout {
            n_cams: rig.cameras.len(),
            image_h: options.preprocess.out_h as usize,
            image_w: options.preprocess.out_w as usize,
            perturbations: options.perturbations,
            bev_h: ((range.x_max_m - range.x_min_m) / BEV_TRUTH_CELL_M).round() as usize,
            bev_w: ((range.y_max_m - range.y_min_m) / BEV_TRUTH_CELL_M).round() as usize,
        };
        let model_cams: Vec<Camera> = rig
            .cameras
            .iter()
            .map(|c| model_camera(c, &options.preprocess))
            .collect();
        let meta = DatasetMeta {
            bevloc_version: env!("CARGO_PKG_VERSION").to_string(),
            seed: options.seed,
            split: options.split,
            map: map_file,
            rig: rig_file,
            cameras: to_json(&model_cams),
            preprocess: to_json(&options.preprocess),
            bev_range: to_json(&range),
            bev_truth_classes: GroundClass::ALL
                .iter()
                .map(|c| c.key().to_string())
                .collect(),
            bev_truth_cell_m: BEV_TRUTH_CELL_M,
            perturbation: options.perturbation,
            lateral_offset_m: options.lateral_offset_m,
            native: options.native,
            layout,
        };
        Ok(SimSource {
            options,
            rig: rig.clone(),
            compiled,
            sampler,
            renderer,
            resizers,
            layout,
            meta,
        })
    }

    /// The images of one sample at `world_from_vehicle` with `look`, into `out`
    /// (`[n_cams, H, W, 3]`), made with the jittered `rig`.
    fn render_images(
        &self,
        index: u64,
        rig: &Rig,
        world_from_vehicle: &Isometry2<f64>,
        look: &Look,
        out: &mut [u8],
    ) -> Result<(), DatasetError> {
        let per_cam = self.layout.image_h * self.layout.image_w * 3;
        let render_err = |e| DatasetError::Render { index, source: e };
        let mut native = Vec::new();
        for (c, (cam, dst)) in rig
            .cameras
            .iter()
            .zip(out.chunks_exact_mut(per_cam))
            .enumerate()
        {
            if let Some(resizer) = self.resizers.get(c) {
                native.resize(cam.width as usize * cam.height as usize * 3, 0);
                self.renderer
                    .render_camera(cam, world_from_vehicle, look, c, &mut native, None)
                    .map_err(render_err)?;
                resizer
                    .run(&native, dst)
                    .map_err(|e| DatasetError::Resize {
                        index,
                        camera: cam.name.clone(),
                        source: e,
                    })?;
            } else {
                let model_cam = model_camera(cam, &self.options.preprocess);
                self.renderer
                    .render_camera(&model_cam, world_from_vehicle, look, c, dst, None)
                    .map_err(render_err)?;
            }
        }
        Ok(())
    }

    /// The ground class at the centre of every BEV cell around the true pose.
    fn bev_truth(&self, world_from_true: &Isometry2<f64>, out: &mut [u8]) {
        let r = &self.options.range;
        let w = self.layout.bev_w;
        for (i, cell) in out.iter_mut().enumerate() {
            let (row, col) = (i / w, i % w);
            let x = r.x_max_m - (row as f64 + 0.5) * BEV_TRUTH_CELL_M;
            let y = r.y_max_m - (col as f64 + 0.5) * BEV_TRUTH_CELL_M;
            let p = world_from_true * Point2::new(x, y);
            *cell = self.renderer.scene().ground_class(p) as u8;
        }
    }
}

impl SampleSource for SimSource {
    fn layout(&self) -> SampleLayout {
        self.layout
    }

    fn meta(&self) -> &DatasetMeta {
        &self.meta
    }

    fn make(&self, index: u64) -> Result<Sample, DatasetError> {
        // The draw order is part of the format: pose, look seed, then K perturbations.
        let mut rng = sample_rng(self.options.seed, index);
        let pose = self.sampler.sample(&mut rng);
        let look_seed: u64 = rng.random();
        let deltas: Vec<Isometry2<f64>> = (0..self.options.perturbations)
            .map(|_| self.options.perturbation.sample(&mut rng))
            .collect();

        let world_from_true = pose.world_from_vehicle_true;
        let mut s = Sample::zeroed(&self.layout, index);
        s.lanelet_id = pose.lanelet_id;
        s.true_pose = pose_xyyaw(&world_from_true);

        let look = Look::sample(look_seed);
        let rig = look.jitter_rig(&self.rig);
        for (c, cam) in rig.cameras.iter().enumerate() {
            let v = cam.vehicle_from_camera;
            let q = v.rotation.coords; // [i, j, k, w]
            let t = v.translation.vector;
            s.vehicle_from_camera[c * 7..c * 7 + 7]
                .copy_from_slice(&[t.x, t.y, t.z, q[0], q[1], q[2], q[3]]);
            let k = model_camera(cam, &self.options.preprocess).intrinsics;
            s.intrinsics[c * 4..c * 4 + 4].copy_from_slice(&[k.fx, k.fy, k.cx, k.cy]);
        }
        self.render_images(index, &rig, &world_from_true, &look, &mut s.images)?;
        self.bev_truth(&world_from_true, &mut s.bev_truth);

        let mut local = LocalMap::new_boxed();
        let mut tensor = MapTensor::new_boxed();
        let map_len = SampleLayout::MAP_LEN;
        let (ne, nv) = (
            bevloc_map::MAX_ELEMENTS,
            bevloc_map::MAX_ELEMENTS * bevloc_map::MAX_VECTORS,
        );
        for (k, delta) in deltas.iter().enumerate() {
            let p = PerturbedPose::new(world_from_true, *delta);
            self.compiled
                .query(&p.world_from_init, &self.options.range, &mut local)
                .map_err(|e| DatasetError::Query { index, source: e })?;
            encode(&local, &self.options.range, &mut tensor);
            let flat = tensor.as_flat();
            s.map[k * map_len..(k + 1) * map_len].copy_from_slice(flat.data);
            s.element_mask[k * ne..(k + 1) * ne].copy_from_slice(flat.element_mask);
            s.vector_mask[k * nv..(k + 1) * nv].copy_from_slice(flat.vector_mask);
            let target = p.target();
            for (j, v) in target.iter().enumerate() {
                s.target[k * 3 + j] = *v as f32;
            }
            s.init_pose[k * 3..k * 3 + 3].copy_from_slice(&pose_xyyaw(&p.world_from_init));
            s.has_cue[k] = u8::from(local.has_longitudinal_cue());
        }
        Ok(s)
    }
}

fn to_json<T: Serialize>(value: &T) -> serde_json::Value {
    // Plain data with string keys: serialisation cannot fail.
    serde_json::to_value(value).unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> (HdMap, Rig, InputFile, InputFile) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../map/maps/tokyo_tier4/lanelet2_map.osm");
        let map = bevloc_map::load_map(&path, &bevloc_map::LoadOptions::default()).unwrap();
        let file = InputFile {
            name: "t".into(),
            path: "t".into(),
            sha256: "00".into(),
        };
        (map, Rig::default_six(), file.clone(), file)
    }

    #[test]
    fn bad_options_and_a_rig_the_crop_does_not_fit_are_named() {
        let (map, rig, m, r) = inputs();
        let opts = DatasetOptions {
            perturbations: 0,
            ..DatasetOptions::default()
        };
        let err = SimSource::new(&map, &rig, m.clone(), r.clone(), opts)
            .err()
            .unwrap();
        assert!(
            matches!(
                err,
                DatasetError::BadOption {
                    field: "perturbations",
                    ..
                }
            ),
            "{err}"
        );
        let mut small = rig.clone();
        small.cameras[2].height = 480;
        let err = SimSource::new(&map, &small, m, r, DatasetOptions::default())
            .err()
            .unwrap();
        assert!(matches!(err, DatasetError::Preprocess { .. }), "{err}");
        assert!(err.to_string().contains("CAM_FRONT_RIGHT"), "{err}");
    }

    #[test]
    fn a_sample_is_a_pure_function_of_seed_and_index() {
        let (map, rig, m, r) = inputs();
        let opts = DatasetOptions {
            seed: 5,
            perturbations: 3,
            ..DatasetOptions::default()
        };
        let src = SimSource::new(&map, &rig, m, r, opts).unwrap();
        let a = src.make(17).unwrap();
        assert_eq!(a, src.make(17).unwrap());
        assert_ne!(a.true_pose, src.make(18).unwrap().true_pose);
        let layout = src.layout();
        a.check(&layout).unwrap();
        assert_eq!(
            (layout.bev_h, layout.bev_w, layout.image_h, layout.image_w),
            (120, 60, 128, 320)
        );
        // The K initial poses differ from each other and from the truth, and compose back.
        for k in 0..3 {
            let init = crate::trajectory::pose_from_xyyaw([
                a.init_pose[3 * k],
                a.init_pose[3 * k + 1],
                a.init_pose[3 * k + 2],
            ]);
            let t = [
                a.target[3 * k] as f64,
                a.target[3 * k + 1] as f64,
                a.target[3 * k + 2] as f64,
            ];
            let back = pose_xyyaw(&(init * crate::trajectory::pose_from_xyyaw(t)));
            assert!(
                (back[0] - a.true_pose[0]).abs() < 1e-5 && (back[1] - a.true_pose[1]).abs() < 1e-5
            );
        }
        assert_ne!(a.init_pose[0..3], a.init_pose[3..6]);
        // Road dominates the BEV truth at a pose on a road lanelet.
        let road = a
            .bev_truth
            .iter()
            .filter(|&&c| c == GroundClass::Road as u8)
            .count();
        assert!(road > a.bev_truth.len() / 10, "{road} road cells");
    }
}
