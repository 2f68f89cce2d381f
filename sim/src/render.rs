//! Ray-cast camera images of a [`Scene`], with a [`Look`].
//!
//! [`Renderer::render_camera`] casts one ray through every pixel centre, and `k x k` regular
//! sub-pixel rays ([`RenderOptions::supersample`]) through each pixel whose neighbourhood is
//! not uniform (an edge between classes, primitives, paint elements or buildings, a painted
//! line thinner than the pixel, a thin upright); their mean is the pixel. So a direct render
//! at the model's input resolution approximates a native render followed by an area resize at
//! a fraction of the cost (see `cheap_path_matches_native_render_and_resize` in the tests for
//! the measured agreement). Texture finer than a pixel is faded by the shading, as the area
//! average would; sensor noise and blur are applied after, scaled by the focal length (see
//! [`crate::look`]), so they are statistically the same at both resolutions.
//!
//! The class image holds what each pixel's centre ray hits ([`PixelClass`] codes): exactly the
//! ray of the camera model's pixel centre, at any `k`.
//!
//! Images depend only on the scene, camera, pose, look and camera index: the same inputs give
//! the same bytes on any thread count.

// `!(x > 0.0)` is deliberate throughout: it rejects NaN, which `x <= 0.0` would let through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod post;
mod rays;
mod shade;
mod texture;
mod trace;
mod vehicles;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevloc_calib::{Camera, Rig};
use bevloc_map::HdMap;
use nalgebra::Isometry2;
use rayon::prelude::*;

use crate::look::Look;
use crate::scene::{PixelClass, Scene};

use self::rays::{CameraRays, RayCache};
use self::shade::Lighting;
use self::texture::NoiseTile;
use self::trace::trace;

/// Largest supported supersampling factor (samples per pixel side).
pub const MAX_SUPERSAMPLE: u32 = 8;

/// How the renderer samples pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Rays per pixel side in the pixels that need more than their centre ray (`k x k` on a
    /// regular grid, averaged). 1: pixel centres only, as a camera's pixels sample the scene
    /// before an area resize (native renders). The default 3 is the training-sample path,
    /// standing in for "render native, then area-resize" within the 60 ms budget.
    pub supersample: u32,
}

impl Default for RenderOptions {
    fn default() -> RenderOptions {
        RenderOptions { supersample: 3 }
    }
}

/// What went wrong with a render request.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "camera {camera}: {buffer} buffer holds {got} bytes, {expected} needed for {width}x{height}"
    )]
    BufferSize {
        camera: String,
        buffer: &'static str,
        expected: usize,
        got: usize,
        width: u32,
        height: u32,
    },
    #[error("camera {camera}: {reason}")]
    BadCamera {
        camera: String,
        reason: &'static str,
    },
    #[error("pose {x}, {y}, yaw {yaw_rad}: not finite")]
    BadPose { x: f64, y: f64, yaw_rad: f64 },
    #[error("supersample {0}: must be 1..={MAX_SUPERSAMPLE}")]
    BadSupersample(u32),
    #[error("rig {rig}: {cameras} cameras but {outputs} output images")]
    OutputCount {
        rig: String,
        cameras: usize,
        outputs: usize,
    },
    #[error("{path}: {message}")]
    Png { path: PathBuf, message: String },
}

/// One rendered camera image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraImage {
    /// The camera's name.
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel.
    pub rgb8: Vec<u8>,
    /// Row-major [`PixelClass`] codes, if requested.
    pub class: Option<Vec<u8>>,
}

impl CameraImage {
    /// A zeroed image sized for `camera`.
    pub fn for_camera(camera: &Camera, with_class: bool) -> CameraImage {
        let n = camera.width as usize * camera.height as usize;
        CameraImage {
            name: camera.name.clone(),
            width: camera.width,
            height: camera.height,
            rgb8: vec![0; n * 3],
            class: with_class.then(|| vec![0; n]),
        }
    }

    /// The class of pixel `(x, y)`, if the image has classes and the pixel exists.
    pub fn class_at(&self, x: u32, y: u32) -> Option<PixelClass> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let c = self
            .class
            .as_ref()?
            .get(y as usize * self.width as usize + x as usize)?;
        PixelClass::from_code(*c)
    }

    /// Writes the RGB image as a PNG file.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let png_err = |message: String| RenderError::Png {
            path: path.to_path_buf(),
            message,
        };
        let img = image::RgbImage::from_raw(self.width, self.height, self.rgb8.clone())
            .ok_or_else(|| png_err("buffer does not match the image size".into()))?;
        img.save(path).map_err(|e| png_err(e.to_string()))
    }
}

/// The renderer of one map: owns its [`Scene`]. Clones share the scene, so a clone with other
/// options is cheap.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: Arc<Scene>,
    options: RenderOptions,
    tile: Arc<NoiseTile>,
    cache: Arc<RayCache>,
    /// Refine every pixel (uniform `k x k` supersampling), for comparing with the adaptive
    /// default in tests.
    pub(crate) refine_all: bool,
}

impl Renderer {
    /// Builds the scene of `map`, with default options.
    pub fn new(map: &HdMap) -> Renderer {
        Renderer::from_scene(Scene::new(map))
    }

    /// A renderer of an already built scene, with default options.
    pub fn from_scene(scene: Scene) -> Renderer {
        Renderer {
            scene: Arc::new(scene),
            options: RenderOptions::default(),
            tile: Arc::new(NoiseTile::new()),
            cache: Arc::new(RayCache::default()),
            refine_all: false,
        }
    }

    /// Builds the scene of `map` with `options`.
    pub fn with_options(map: &HdMap, options: RenderOptions) -> Result<Renderer, RenderError> {
        let mut r = Renderer::new(map);
        r.set_options(options)?;
        Ok(r)
    }

    /// Changes the sampling options.
    pub fn set_options(&mut self, options: RenderOptions) -> Result<(), RenderError> {
        if !(1..=MAX_SUPERSAMPLE).contains(&options.supersample) {
            return Err(RenderError::BadSupersample(options.supersample));
        }
        self.options = options;
        Ok(())
    }

    pub fn options(&self) -> RenderOptions {
        self.options
    }

    /// The scene being rendered.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Renders one camera of the vehicle at `world_from_vehicle` into `out_rgb8` (RGB, row
    /// major, `3 * width * height` bytes) and, if given, its class image into `out_class`
    /// (`width * height` [`PixelClass`] codes). `camera_index` seeds the camera's sensor noise.
    /// The camera is used as given: apply [`Look::jitter_rig`] beforehand to jitter it.
    pub fn render_camera(
        &self,
        camera: &Camera,
        world_from_vehicle: &Isometry2<f64>,
        look: &Look,
        camera_index: usize,
        out_rgb8: &mut [u8],
        out_class: Option<&mut [u8]>,
    ) -> Result<(), RenderError> {
        check_camera(camera)?;
        check_pose(world_from_vehicle)?;
        let (w, h) = (camera.width as usize, camera.height as usize);
        let size_err = |buffer, expected, got| RenderError::BufferSize {
            camera: camera.name.clone(),
            buffer,
            expected,
            got,
            width: camera.width,
            height: camera.height,
        };
        if out_rgb8.len() != w * h * 3 {
            return Err(size_err("rgb", w * h * 3, out_rgb8.len()));
        }
        if let Some(c) = &out_class
            && c.len() != w * h
        {
            return Err(size_err("class", w * h, c.len()));
        }
        let k = self.options.supersample as usize;
        let focal_px = camera.intrinsics.fx.sqrt() as f32 * camera.intrinsics.fy.sqrt() as f32;
        let vehicles = vehicles::place(&self.scene, look, world_from_vehicle);
        let rays = CameraRays::new(
            camera,
            1,
            world_from_vehicle,
            self.scene.origin(),
            &self.cache,
        );
        let lighting = Lighting::new(
            look,
            &self.tile,
            &vehicles,
            [rays.origin[0], rays.origin[1]],
        );
        let mut colour = vec![0.0f32; w * h * 3];
        trace(
            &self.scene,
            &rays,
            &vehicles,
            focal_px,
            Some(&lighting),
            k,
            self.refine_all,
            Some(&mut colour),
            out_class,
        );
        post::finish(&mut colour, w, h, focal_px, look, camera_index, out_rgb8);
        Ok(())
    }

    /// Renders every camera of `rig` (in parallel on the current rayon pool; the bytes do not
    /// depend on the pool's size). Camera `i` gets camera index `i`.
    pub fn render_rig(
        &self,
        rig: &Rig,
        world_from_vehicle: &Isometry2<f64>,
        look: &Look,
        with_class: bool,
    ) -> Result<Vec<CameraImage>, RenderError> {
        let mut out: Vec<CameraImage> = rig
            .cameras
            .iter()
            .map(|c| CameraImage::for_camera(c, with_class))
            .collect();
        self.render_rig_into(rig, world_from_vehicle, look, &mut out)?;
        Ok(out)
    }

    /// Like [`Renderer::render_rig`], into images made by [`CameraImage::for_camera`] (reused
    /// between samples); an image without a class buffer gets no class image.
    pub fn render_rig_into(
        &self,
        rig: &Rig,
        world_from_vehicle: &Isometry2<f64>,
        look: &Look,
        out: &mut [CameraImage],
    ) -> Result<(), RenderError> {
        if out.len() != rig.cameras.len() {
            return Err(RenderError::OutputCount {
                rig: rig.name.clone(),
                cameras: rig.cameras.len(),
                outputs: out.len(),
            });
        }
        let results: Vec<Result<(), RenderError>> = out
            .par_iter_mut()
            .zip(rig.cameras.par_iter())
            .enumerate()
            .map(|(i, (img, cam))| {
                img.name.clone_from(&cam.name);
                self.render_camera(
                    cam,
                    world_from_vehicle,
                    look,
                    i,
                    &mut img.rgb8,
                    img.class.as_deref_mut(),
                )
            })
            .collect();
        results.into_iter().collect()
    }
}

fn check_camera(camera: &Camera) -> Result<(), RenderError> {
    let bad = |reason| {
        Err(RenderError::BadCamera {
            camera: camera.name.clone(),
            reason,
        })
    };
    let k = &camera.intrinsics;
    if camera.width == 0 || camera.height == 0 {
        return bad("zero image size");
    }
    if camera.width > 16_384 || camera.height > 16_384 {
        return bad("image larger than 16384 pixels on a side");
    }
    if !(k.fx > 0.0
        && k.fy > 0.0
        && k.fx.is_finite()
        && k.fy.is_finite()
        && k.cx.is_finite()
        && k.cy.is_finite())
    {
        return bad("intrinsics not positive and finite");
    }
    let t = camera.vehicle_from_camera.translation.vector;
    let q = camera.vehicle_from_camera.rotation.coords;
    if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
        return bad("extrinsics not finite");
    }
    Ok(())
}

fn check_pose(p: &Isometry2<f64>) -> Result<(), RenderError> {
    let (x, y, yaw_rad) = (p.translation.x, p.translation.y, p.rotation.angle());
    if x.is_finite() && y.is_finite() && yaw_rad.is_finite() {
        Ok(())
    } else {
        Err(RenderError::BadPose { x, y, yaw_rad })
    }
}

#[cfg(test)]
mod tests;

impl RenderError {
    /// The kind of failure: a camera or pose the renderer cannot use, or a supersampling
    /// factor out of range, is input; buffers of the wrong size are the calling code's defect
    /// (internal); an image that cannot be written is the system's.
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        match self {
            RenderError::BadCamera { .. }
            | RenderError::BadPose { .. }
            | RenderError::BadSupersample(_) => bevloc_core::ErrorKind::Input,
            RenderError::BufferSize { .. } | RenderError::OutputCount { .. } => {
                bevloc_core::ErrorKind::Internal
            }
            RenderError::Png { .. } => bevloc_core::ErrorKind::System,
        }
    }
}
