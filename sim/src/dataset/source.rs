//! The synthetic world as a [`SampleSource`]: trajectory, look, render, map query and encoding.

use std::time::Instant;

use bevloc_calib::{Camera, Rig};
use bevloc_map::{BevRange, CompiledMap, ElementClass, HdMap, LocalMap, MapTensor, encode};
use bevloc_preprocess::{PreprocessSpec, Resizer};
use nalgebra::{Isometry2, Matrix3, Point2, Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::Serialize;

use super::error::DatasetError;
use super::images::ImageCodec;
use super::index::{DatasetMeta, InputFile, MirrorCheck};
use super::layout::{BEV_TRUTH_CELL_M, SampleLayout};
use super::sample::{MarginMap, Sample};
use super::writer::{SampleSource, sample_rng};
use crate::look::Look;
use crate::render::{RenderOptions, Renderer};
use crate::scene::GroundClass;
use crate::trajectory::{
    Perturbation, PerturbedPose, Split, TrajectoryConfig, TrajectorySampler, pose_xyyaw,
};

/// The most stored perturbations per sample (K): the map tensors of one sample grow with K
/// (128 KiB each).
pub const MAX_PERTURBATIONS: usize = 64;

/// What a synthetic dataset is made of, besides the map and the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetOptions {
    /// Base seed: sample `i` uses [`sample_rng`]`(seed, i)`.
    pub seed: u64,
    /// Lanelets to draw true poses from.
    pub split: Split,
    /// Stored reference perturbations per true pose (K, 0 for none): the map tensors encoded
    /// in Rust at K fixed initial poses, for the loader's golden check and fixed-delta
    /// validation. Training draws fresh deviations from the margin map instead.
    pub perturbations: usize,
    /// The half-widths of every deviation (stored or drawn by the loader); they fix the
    /// margin of the stored map.
    pub perturbation: Perturbation,
    /// How camera images are compressed.
    pub images: ImageCodec,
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
            perturbations: 0,
            perturbation: Perturbation::PAPER,
            images: ImageCodec::DEFAULT,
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
    /// The box of the stored margin map (true frame).
    margin: BevRange,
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
        if options.perturbations > MAX_PERTURBATIONS {
            return Err(DatasetError::BadOption {
                field: "perturbations",
                value: options.perturbations.to_string(),
                expected: "0..=64",
            });
        }
        if !options.images.is_valid() {
            return Err(DatasetError::BadOption {
                field: "images",
                value: format!("{:?}", options.images),
                expected: "JPEG quality 1..=100",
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
            .all(|v| v.is_finite() && *v >= 0.0)
            && p.yaw_rad <= std::f64::consts::FRAC_PI_2;
        if !perturbation_ok {
            return Err(DatasetError::BadOption {
                field: "perturbation",
                value: format!("{p:?}"),
                expected: "finite, >= 0, yaw <= pi/2",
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
        // Every initial frame's BEV box, in the true frame, with the map crate's pad: a crop in
        // any frame within the perturbation is complete.
        let margin = bevloc_map::margin_range(&range, p.longitudinal_m, p.lateral_m, p.yaw_rad);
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
            margin_range: to_json(&margin),
            lm_classes: ElementClass::ALL
                .iter()
                .map(|c| c.key().to_string())
                .collect(),
            lm_shapes: ["point", "polyline", "polygon"].map(String::from).to_vec(),
            lm_dashes: ["solid", "mapped", "unmapped"].map(String::from).to_vec(),
            images: options.images,
            mirror: mirror_check(&model_cams),
            lateral_offset_m: options.lateral_offset_m,
            native: options.native,
            layout,
            places: None,
        };
        Ok(SimSource {
            options,
            margin,
            rig: rig.clone(),
            compiled,
            sampler,
            renderer,
            resizers,
            layout,
            meta,
        })
    }

    /// The raw images of one sample at `world_from_vehicle` with `look`, into `out`
    /// (`[n_cams, H, W, 3]`), made with the jittered `rig`.
    fn render_images(
        &self,
        index: u64,
        rig: &Rig,
        world_from_vehicle: &Isometry2<f64>,
        look: &Look,
        out: &mut [u8],
    ) -> Result<(), DatasetError> {
        let per_cam = self.layout.camera_image_len();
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

    /// Compresses each camera's raw image of `raw` (`[n_cams, H, W, 3]`).
    fn encode_images(&self, index: u64, raw: &[u8]) -> Result<Vec<Vec<u8>>, DatasetError> {
        let (w, h) = (self.layout.image_w as u32, self.layout.image_h as u32);
        raw.chunks_exact(self.layout.camera_image_len())
            .zip(&self.rig.cameras)
            .map(|(rgb, cam)| {
                self.options
                    .images
                    .encode(rgb, w, h)
                    .map_err(|e| DatasetError::Sample {
                        index,
                        message: format!("camera {}: image compression failed: {e}", cam.name),
                    })
            })
            .collect()
    }

    /// The box of the stored margin map, true vehicle frame.
    pub fn margin_range(&self) -> BevRange {
        self.margin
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

        let clock = Instant::now();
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
        let mut raw = vec![0u8; self.layout.n_cams * self.layout.camera_image_len()];
        self.render_images(index, &rig, &world_from_true, &look, &mut raw)?;
        s.timing.render_s = lap(&clock);
        let clock = Instant::now();
        s.images = self.encode_images(index, &raw)?;
        s.timing.images_s = lap(&clock);

        let clock = Instant::now();
        self.bev_truth(&world_from_true, &mut s.bev_truth);
        s.timing.bev_truth_s = lap(&clock);

        let clock = Instant::now();
        let query_err = |e| DatasetError::Query { index, source: e };
        let mut local = LocalMap::new_boxed();
        // Polygons whole (query_margin), so a re-frame walks each ring as a query would.
        self.compiled
            .query_margin(&world_from_true, &self.margin, &mut local)
            .map_err(query_err)?;
        s.margin_map = MarginMap::from_local(&local);
        if s.margin_map.truncated {
            log::warn!("sample {index}: the margin map query left elements out (capacity)");
        }
        self.compiled
            .query(&world_from_true, &self.options.range, &mut local)
            .map_err(query_err)?;
        s.has_cue_true = u8::from(local.has_longitudinal_cue());
        s.timing.margin_map_s = lap(&clock);

        let clock = Instant::now();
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
                .map_err(query_err)?;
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
        s.timing.perturbations_s = lap(&clock);
        Ok(s)
    }
}

fn lap(clock: &Instant) -> f64 {
    clock.elapsed().as_secs_f64()
}

/// Tolerances of [`mirror_check`].
const MIRROR_TOL_PX: f64 = 1.0;
const MIRROR_TOL_M: f64 = 0.02;
const MIRROR_TOL_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// The camera a left-right mirror puts in place of `name`: LEFT and RIGHT swapped in the name
/// (a name with neither is its own partner).
fn mirror_name(name: &str) -> String {
    if name.contains("LEFT") {
        name.replace("LEFT", "RIGHT")
    } else if name.contains("RIGHT") {
        name.replace("RIGHT", "LEFT")
    } else {
        name.to_string()
    }
}

/// Whether the model-input cameras `cams` allow mirror augmentation (see [`MirrorCheck`]).
/// The mirror of camera pose (R, t) is (M R F, M t), M = diag(1, -1, 1) negating vehicle y and
/// F = diag(-1, 1, 1) flipping the image's x: a flipped image of the mirrored world is what
/// that camera sees. Its intrinsics are (fx, fy, W - 1 - cx, cy).
pub fn mirror_check(cams: &[Camera]) -> MirrorCheck {
    let mut pairs = Vec::new();
    let mut reasons = Vec::new();
    let m = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    let f = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    for cam in cams {
        let partner_name = mirror_name(&cam.name);
        let Some(partner) = cams.iter().find(|c| c.name == partner_name) else {
            reasons.push(format!("{} has no partner {partner_name}", cam.name));
            continue;
        };
        if cams.iter().position(|c| c.name == cam.name)
            <= cams.iter().position(|c| c.name == partner_name)
        {
            pairs.push([cam.name.clone(), partner_name.clone()]);
        }
        let (k, kp) = (&cam.intrinsics, &partner.intrinsics);
        let mirrored_cx = cam.width as f64 - 1.0 - k.cx;
        let intrinsics_ok = cam.width == partner.width
            && cam.height == partner.height
            && (k.fx - kp.fx).abs() <= MIRROR_TOL_PX
            && (k.fy - kp.fy).abs() <= MIRROR_TOL_PX
            && (k.cy - kp.cy).abs() <= MIRROR_TOL_PX
            && (mirrored_cx - kp.cx).abs() <= MIRROR_TOL_PX;
        if !intrinsics_ok {
            reasons.push(format!(
                "{}: flipped cx {mirrored_cx:.2} px vs {}'s {:.2} px (or fx, fy, cy, size differ)",
                cam.name, partner.name, kp.cx
            ));
        }
        let v = &cam.vehicle_from_camera;
        let r = m * v.rotation.to_rotation_matrix().into_inner() * f;
        let mirrored = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let t = m * v.translation.vector;
        let pv = &partner.vehicle_from_camera;
        let dt = (t - pv.translation.vector).norm();
        let dr = mirrored.angle_to(&pv.rotation);
        if dt > MIRROR_TOL_M || dr > MIRROR_TOL_RAD {
            reasons.push(format!(
                "{}: mirrored pose is {dt:.3} m / {:.2} deg from {}'s",
                cam.name,
                dr.to_degrees(),
                partner.name
            ));
        }
    }
    MirrorCheck {
        allowed: reasons.is_empty(),
        pairs,
        reason: reasons.join("; "),
        tol_px: MIRROR_TOL_PX,
        tol_m: MIRROR_TOL_M,
        tol_rad: MIRROR_TOL_RAD,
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
            .join("../runtime/map/maps/tokyo_tier4/lanelet2_map.osm");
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
            perturbations: MAX_PERTURBATIONS + 1,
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

    #[test]
    fn the_margin_holds_the_bev_box_of_every_perturbed_frame() {
        let (map, rig, mf, rf) = inputs();
        let src = SimSource::new(&map, &rig, mf, rf, DatasetOptions::default()).unwrap();
        let m = src.margin_range();
        let round = |v: f64| (v * 1000.0).round() / 1000.0;
        assert_eq!(
            [m.x_min_m, m.x_max_m, m.y_min_m, m.y_max_m].map(round),
            [-33.005, 33.005, -17.538, 17.538]
        );
        let mut rng = sample_rng(1, 2);
        let r = BevRange::PAPER;
        let p = Perturbation::PAPER;
        // The extreme deltas (corners of the perturbation box) and random ones.
        let mut deltas: Vec<Isometry2<f64>> = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sa in [-1.0, 1.0] {
                    deltas.push(Isometry2::new(
                        nalgebra::Vector2::new(sx * p.longitudinal_m, sy * p.lateral_m),
                        sa * p.yaw_rad,
                    ));
                }
            }
        }
        deltas.extend((0..200).map(|_| p.sample(&mut rng)));
        for d in deltas {
            for (x, y) in [
                (r.x_min_m, r.y_min_m),
                (r.x_max_m, r.y_min_m),
                (r.x_min_m, r.y_max_m),
                (r.x_max_m, r.y_max_m),
            ] {
                let q = d * Point2::new(x, y);
                assert!(m.contains(q.x, q.y), "{q:?} outside the margin box");
            }
        }
    }

    #[test]
    fn the_margin_map_is_in_the_true_frame_and_covers_each_stored_crop() {
        let (map, rig, m, r) = inputs();
        let opts = DatasetOptions {
            seed: 2,
            perturbations: 2,
            ..DatasetOptions::default()
        };
        let src = SimSource::new(&map, &rig, m, r, opts).unwrap();
        let margin = src.margin_range();
        let compiled = CompiledMap::from_map(&crate::sim_world(&map)).unwrap();
        let mut local = LocalMap::new_boxed();
        for i in 0..4 {
            let s = src.make(i).unwrap();
            let mm = &s.margin_map;
            assert!(!mm.elements.is_empty() && !mm.truncated);
            // Points and lines are clipped to the margin box; polygons are stored whole.
            for e in mm.elements.iter().filter(|e| e[2] != 2) {
                for run in &mm.runs[e[4] as usize..(e[4] + e[5]) as usize] {
                    let pts = &mm.points[run[0] as usize..(run[0] + run[1]) as usize];
                    // Clipping points lie on the box's edge, up to the cast to f32.
                    let inside = |p: &[f32; 2]| {
                        (margin.x_min_m - 1e-4..=margin.x_max_m + 1e-4).contains(&(p[0] as f64))
                            && (margin.y_min_m - 1e-4..=margin.y_max_m + 1e-4)
                                .contains(&(p[1] as f64))
                    };
                    assert!(pts.iter().all(inside), "sample {i}: {pts:?}");
                }
            }
            // The same query, flattened: true frame, query order, relative indices.
            let truth = crate::trajectory::pose_from_xyyaw(s.true_pose);
            compiled.query_margin(&truth, &margin, &mut local).unwrap();
            assert_eq!(*mm, MarginMap::from_local(&local));
            let ids: Vec<i64> = mm.elements.iter().map(|e| e[0]).collect();
            for k in 0..2 {
                let init = crate::trajectory::pose_from_xyyaw([
                    s.init_pose[3 * k],
                    s.init_pose[3 * k + 1],
                    s.init_pose[3 * k + 2],
                ]);
                compiled.query(&init, &BevRange::PAPER, &mut local).unwrap();
                for e in local.elements() {
                    assert!(
                        ids.contains(&e.id),
                        "sample {i}: element {} not in the margin",
                        e.id
                    );
                }
            }
            // Every camera image is a JPEG of the model-input size.
            for img in &s.images {
                let (w, h, _) = crate::dataset::images::decode_rgb(img).unwrap();
                assert_eq!((w, h), (320, 128));
            }
        }
    }

    #[test]
    fn mirror_needs_partner_cameras_with_mirrored_poses_and_a_centred_cx() {
        let spec = PreprocessSpec::EDGE_1600X900;
        let cams: Vec<Camera> = Rig::default_six()
            .cameras
            .iter()
            .map(|c| model_camera(c, &spec))
            .collect();
        let check = mirror_check(&cams);
        assert!(!check.allowed);
        assert!(check.reason.contains("cx"), "{}", check.reason);
        assert_eq!(check.pairs.len(), 4, "{:?}", check.pairs);
        assert!(
            check
                .pairs
                .contains(&["CAM_FRONT_LEFT".into(), "CAM_FRONT_RIGHT".into()])
        );

        // A symmetric rig made from one side camera and its mirror image, plus a centre one.
        let mut left = cams[0].clone();
        left.intrinsics.cx = (left.width as f64 - 1.0) / 2.0 + 0.3;
        let mut right = left.clone();
        right.name = "CAM_FRONT_RIGHT".into();
        right.intrinsics.cx = left.width as f64 - 1.0 - left.intrinsics.cx;
        let m = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        let f = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
        let r = m
            * left
                .vehicle_from_camera
                .rotation
                .to_rotation_matrix()
                .into_inner()
            * f;
        right.vehicle_from_camera.rotation =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        right.vehicle_from_camera.translation.vector =
            m * left.vehicle_from_camera.translation.vector;
        let mut front = cams[1].clone();
        front.intrinsics.cx = (front.width as f64 - 1.0) / 2.0;
        front.vehicle_from_camera.translation.vector.y = 0.0;
        let ok = mirror_check(&[left.clone(), front.clone(), right.clone()]);
        assert!(ok.allowed, "{}", ok.reason);
        // Moving one camera by 5 cm breaks it, and names the camera.
        right.vehicle_from_camera.translation.vector.x += 0.05;
        let bad = mirror_check(&[left, front, right]);
        assert!(
            !bad.allowed && bad.reason.contains("CAM_FRONT_RIGHT"),
            "{}",
            bad.reason
        );
    }

    /// The figures behind the default codec (sim/README.md, "Datasets"): bytes per
    /// sample, mean absolute difference to the raw render in grey levels, and encode time, for
    /// JPEG at a few qualities and PNG, over 16 samples of each bundled map. Run with
    /// `cargo test -p bevloc-sim --release --lib measure_image_codecs -- --ignored --nocapture`.
    #[test]
    #[ignore = "a measurement, not a check"]
    fn measure_image_codecs() {
        let maps = [
            "../runtime/map/maps/karlsruhe_fzi/mapping_example.osm",
            "../runtime/map/maps/tokyo_tier4/lanelet2_map.osm",
        ];
        let codecs = [
            ImageCodec::Jpeg { quality: 90 },
            ImageCodec::Jpeg { quality: 92 },
            ImageCodec::Jpeg { quality: 95 },
            ImageCodec::Png,
        ];
        for rel in maps {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
            let map = bevloc_map::load_map(&path, &bevloc_map::LoadOptions::default()).unwrap();
            let file = InputFile {
                name: "m".into(),
                path: "m".into(),
                sha256: "00".into(),
            };
            let src = SimSource::new(
                &map,
                &Rig::default_six(),
                file.clone(),
                file,
                DatasetOptions::default(),
            )
            .unwrap();
            let rig = Rig::default_six();
            let l = src.layout();
            let (w, h) = (l.image_w as u32, l.image_h as u32);
            let n = 16u64;
            let raws: Vec<Vec<u8>> = (0..n)
                .map(|i| {
                    let mut rng = sample_rng(1, i);
                    let pose = src.sampler.sample(&mut rng);
                    let look = Look::sample(rng.random());
                    let jittered = look.jitter_rig(&rig);
                    let mut raw = vec![0u8; l.n_cams * l.camera_image_len()];
                    src.render_images(i, &jittered, &pose.world_from_vehicle_true, &look, &mut raw)
                        .unwrap();
                    raw
                })
                .collect();
            for codec in codecs {
                let (mut bytes, mut abs, mut secs, mut dec) = (0usize, 0f64, 0f64, 0f64);
                for raw in &raws {
                    for rgb in raw.chunks_exact(l.camera_image_len()) {
                        let t = Instant::now();
                        let enc = codec.encode(rgb, w, h).unwrap();
                        secs += lap(&t);
                        bytes += enc.len();
                        let t = Instant::now();
                        let (_, _, back) = crate::dataset::images::decode_rgb(&enc).unwrap();
                        dec += lap(&t);
                        abs += back
                            .iter()
                            .zip(rgb)
                            .map(|(a, b)| (*a as f64 - *b as f64).abs())
                            .sum::<f64>();
                    }
                }
                let values = (n as usize * l.n_cams * l.camera_image_len()) as f64;
                println!(
                    "{rel}: {codec:?}: {:.0} bytes/sample (raw {}), mean |diff| {:.3} grey levels, \
                     encode {:.2} ms/sample, decode (Rust) {:.2} ms/sample",
                    bytes as f64 / n as f64,
                    l.n_cams * l.camera_image_len(),
                    abs / values,
                    secs * 1e3 / n as f64,
                    dec * 1e3 / n as f64
                );
            }
        }
    }
}
