//! The simulator as a camera [`FrameSource`] (not the dataset's [`crate::dataset::SimSource`],
//! which writes training samples): native camera frames rendered along a route or at
//! random poses, with the true pose and a perturbed initial pose.
//!
//! Frames are rendered at the rig's native size (1600x900 for the default rig) with one ray
//! per pixel, so the runtime's own crop and resize make the model's input, as on the car. The
//! look (light, wear, occluders, noise) is drawn per frame from the seed, but without the
//! dataset's extrinsic jitter: the runtime's warp tables come from the rig file, so the rig
//! the images are rendered with is the calibration the runtime is given.

use bevloc_calib::Rig;
use bevloc_capture::{CaptureError, FrameSet, FrameSource, PixelFormat, Pose2, StreamSpec};
use bevloc_map::HdMap;
use nalgebra::Isometry2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{
    Look, Perturbation, RenderOptions, Renderer, RouteSpec, SamplePose, TrajectoryConfig,
    TrajectorySampler, sim_world,
};

/// The pose of an isometry (yaw in (-pi, pi]): the runtime's `pose2`, which this crate does
/// not link.
fn pose2(p: &Isometry2<f64>) -> Pose2 {
    Pose2::new(p.translation.x, p.translation.y, p.rotation.angle())
}

/// Where the simulated vehicle goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimPath {
    /// One continuous route of `frames` poses `spacing_m` apart (the demo).
    Route { frames: usize, spacing_m: f64 },
    /// `frames` independent poses on the map's lanelets (evaluation).
    Random { frames: usize },
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimFrameOptions {
    pub seed: u64,
    pub path: SimPath,
    /// Half-widths of the initial pose's error (the paper's ±2 m, ±1 m, ±2°).
    pub perturbation: Perturbation,
    /// Frame period, nanoseconds (stamps are `index * period`).
    pub period_ns: u64,
}

/// A failure while simulating, with the frame index.
#[derive(Debug, thiserror::Error)]
pub enum SimFrameError {
    #[error(transparent)]
    Trajectory(#[from] crate::TrajectoryError),
    #[error("frame {index}: render failed: {source}")]
    Render {
        index: usize,
        #[source]
        source: crate::RenderError,
    },
}

/// Renders frame sets on demand.
pub struct SimFrameSource {
    rig: Rig,
    renderer: Renderer,
    poses: Vec<SamplePose>,
    initial: Vec<Pose2>,
    streams: Vec<StreamSpec>,
    seed: u64,
    period_ns: u64,
    next: usize,
}

impl SimFrameSource {
    /// Draws every pose and perturbation up front from `options.seed` (so the same seed gives
    /// the same poses and perturbations whatever is rendered), and builds the scene of
    /// `crate::sim_world(map)`: the map a localizer fed from this source must be given
    /// (it holds the dashes the cameras see).
    pub fn new(
        map: &HdMap,
        rig: &Rig,
        options: SimFrameOptions,
    ) -> Result<SimFrameSource, SimFrameError> {
        let sampler = TrajectorySampler::new(map, TrajectoryConfig::default())?;
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        let poses = match options.path {
            SimPath::Route { frames, spacing_m } => sampler.route(
                &mut rng,
                RouteSpec {
                    count: frames,
                    spacing_m,
                },
            )?,
            SimPath::Random { frames } => (0..frames).map(|_| sampler.sample(&mut rng)).collect(),
        };
        let initial = poses
            .iter()
            .map(|p| {
                let d = options.perturbation.sample(&mut rng);
                pose2(&(p.world_from_vehicle_true * d))
            })
            .collect();
        // The simulated world (`crate::sim_world`): give the localizer the same map.
        let mut renderer = Renderer::new(&sim_world(map));
        // Ignoring the error is not possible here: supersample 1 is always valid.
        renderer
            .set_options(RenderOptions { supersample: 1 })
            .map_err(|e| SimFrameError::Render {
                index: 0,
                source: e,
            })?;
        let streams = rig
            .cameras
            .iter()
            .map(|c| StreamSpec {
                camera: c.name.clone(),
                width: c.width,
                height: c.height,
                format: PixelFormat::Rgb24,
            })
            .collect();
        Ok(SimFrameSource {
            rig: rig.clone(),
            renderer,
            poses,
            initial,
            streams,
            seed: options.seed,
            period_ns: options.period_ns,
            next: 0,
        })
    }

    /// Number of frame sets.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The true pose of set `i`.
    pub fn truth(&self, i: usize) -> Option<Isometry2<f64>> {
        self.poses.get(i).map(|p| p.world_from_vehicle_true)
    }

    /// The look of set `i`: drawn from (seed, i), without extrinsic jitter.
    pub fn look(&self, i: usize) -> Look {
        let mut look = Look::sample(self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i as u64);
        look.jitter_rotation_rad = 0.0;
        look.jitter_translation_m = 0.0;
        look
    }

    /// The renderer (for overlays).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }
}

impl FrameSource for SimFrameSource {
    fn streams(&self) -> &[StreamSpec] {
        &self.streams
    }

    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError> {
        let i = self.next;
        let Some(pose) = self.poses.get(i) else {
            return Ok(false);
        };
        self.next += 1;
        set.reset();
        let look = self.look(i);
        let stamp_ns = i as u64 * self.period_ns;
        for (c, (cam, slot)) in self
            .rig
            .cameras
            .iter()
            .zip(set.slots.iter_mut())
            .enumerate()
        {
            let len = cam.width as usize * cam.height as usize * 3;
            let buf = &mut slot.buffer_mut()[..len];
            self.renderer
                .render_camera(cam, &pose.world_from_vehicle_true, &look, c, buf, None)
                .map_err(|e| CaptureError::BadCamera {
                    camera: cam.name.clone(),
                    reason: format!("frame {i}: render failed: {e}"),
                })?;
            slot.commit(len, stamp_ns, i as u64)?;
        }
        set.stamp_ns = stamp_ns;
        set.truth = Some(pose2(&pose.world_from_vehicle_true));
        set.initial = Some(self.initial[i]);
        Ok(true)
    }
}

impl SimFrameError {
    /// The kind of the wrapped error.
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        match self {
            SimFrameError::Trajectory(e) => e.kind(),
            SimFrameError::Render { source, .. } => source.kind(),
        }
    }
}
