//! The ray cast of one camera: one ray through every pixel centre, then `k x k` rays in the
//! pixels that need them.
//!
//! Upright primitives are few per view but thin, so they are drawn by visiting only the pixels
//! inside each one's screen bounds and intersecting those rays exactly (a depth buffer keeps the
//! nearest); sub-pixel rays test the primitives binned to their screen tile. Every ray also
//! meets the ground plane `z = 0` (exact ground class from the scene grid), the facades found
//! for its column, or the sky.
//!
//! A pixel is refined (its colour becomes the mean of `k x k` regular sub-pixel rays) when its
//! 3x3 neighbourhood of centre rays does not all hit the same thing (class, primitive, paint
//! element, facade window), when a painted line passes closer than the pixel's footprint
//! without covering its centre, or when it lies in the screen bounds of an upright narrower
//! than a few pixels. Elsewhere the pixel is uniform and its centre ray stands for it (texture
//! finer than the pixel is faded by the shading, as area averaging would).

use crate::scene::buildings::Skyline;
use crate::scene::vertical::Vertical;
use crate::scene::{PixelClass, Scene};

use super::rays::CameraRays;
use super::shade::Lighting;
use super::vehicles::PlacedVehicle;

/// Upright primitives are looked for within this distance of the camera.
const UPRIGHT_RANGE_M: f32 = 160.0;
/// Side of the screen tiles that bin uprights for sub-pixel rays.
const TILE_PX: usize = 16;
/// Uprights at most this many pixels wide on screen refine every pixel they may cover.
const THIN_PX: usize = 4;

/// What one ray hit.
#[derive(Clone, Copy)]
struct Hit {
    colour: [f32; 3],
    class: PixelClass,
    /// Identity of what was hit (with the class): neighbours with equal keys are one surface.
    key: u32,
    /// A painted line passes within the pixel's footprint without covering this ray's point.
    near_paint: bool,
}

/// Casts the rays of `rays` (a pixel-centre grid) into the scene. `colour` (RGB per pixel)
/// gets colours if `lighting` is given; `class` gets each centre ray's [`PixelClass`]. With
/// `k > 1` (and `lighting`), pixels that need it are refined to `k x k` rays; `refine_all`
/// refines every pixel (uniform supersampling).
// Several per-pixel buffers share one index: a range loop reads clearer than zipped iterators.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(crate) fn trace(
    scene: &Scene,
    rays: &CameraRays,
    vehicles: &[PlacedVehicle],
    focal_px: f32,
    lighting: Option<&Lighting<'_>>,
    k: usize,
    refine_all: bool,
    mut colour: Option<&mut [f32]>,
    mut class: Option<&mut [u8]>,
) {
    let (w, h) = (rays.width, rays.height);
    let o = rays.origin;

    // Upright primitives: nearest hit per pixel centre, tiles for sub-pixel rays, and the
    // pixels that thin ones may cover.
    let mut uprights: Vec<Vertical> = Vec::new();
    let mut near = Vec::new();
    scene.verticals_near([o[0], o[1]], UPRIGHT_RANGE_M, &mut near);
    uprights.extend(near.iter().filter_map(|&i| scene.vertical(i).copied()));
    uprights.extend(vehicles.iter().map(|v| v.body));
    let (tw, th) = (w.div_ceil(TILE_PX), h.div_ceil(TILE_PX));
    let refining = k > 1 && lighting.is_some();
    let mut tiles: Vec<Vec<u32>> = if refining {
        vec![Vec::new(); tw * th]
    } else {
        Vec::new()
    };
    let mut refine = vec![refine_all && refining; if refining { w * h } else { 0 }];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut hit_id = vec![u32::MAX; w * h];
    for (j, v) in uprights.iter().enumerate() {
        let Some((x0, y0, x1, y1)) = rays.screen_bounds(&v.hull()) else {
            continue;
        };
        for sy in y0..=y1 {
            let row = sy * w;
            for sx in x0..=x1 {
                if let Some(t) = v.intersect(o, rays.dir(sx, sy))
                    && let Some(dz) = depth.get_mut(row + sx)
                    && t < *dz
                {
                    *dz = t;
                    hit_id[row + sx] = j as u32;
                }
            }
        }
        if refining {
            for ty in y0 / TILE_PX..=y1 / TILE_PX {
                for tx in x0 / TILE_PX..=x1 / TILE_PX {
                    if let Some(t) = tiles.get_mut(ty * tw + tx) {
                        t.push(j as u32);
                    }
                }
            }
            if x1 - x0 < THIN_PX || y1 - y0 < THIN_PX {
                for sy in y0..=y1 {
                    for r in refine
                        .get_mut(sy * w + x0..=sy * w + x1)
                        .into_iter()
                        .flatten()
                    {
                        *r = true;
                    }
                }
            }
        }
    }

    // Facades per pixel column, found along the column's middle ray.
    let skylines: Vec<Skyline> = (0..w)
        .map(|sx| {
            let d = rays.dir(sx, h / 2);
            let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
            if n > 1e-6 {
                scene
                    .buildings()
                    .skyline([o[0], o[1]], [d[0] / n, d[1] / n], o[2])
            } else {
                Skyline::default()
            }
        })
        .collect();

    // Pass 1: pixel centres.
    let mut keys = vec![0u32; if refining { w * h } else { 0 }];
    for sy in 0..h {
        for sx in 0..w {
            let i = sy * w + sx;
            let hit = cast(
                scene,
                o,
                rays.dir(sx, sy),
                (depth[i], hit_id[i]),
                &uprights,
                &skylines[sx],
                focal_px,
                lighting,
                refining,
            );
            if let Some(c) = colour
                .as_deref_mut()
                .and_then(|c| c.get_mut(i * 3..i * 3 + 3))
            {
                c.copy_from_slice(&hit.colour);
            }
            if let Some(c) = class.as_deref_mut().and_then(|c| c.get_mut(i)) {
                *c = hit.class as u8;
            }
            if refining {
                keys[i] = hit.key;
                if hit.near_paint {
                    refine[i] = true;
                }
            }
        }
    }
    let (Some(lighting), Some(colour)) = (lighting, colour) else {
        return;
    };
    if !refining {
        return;
    }

    // Pass 2: refine where the neighbourhood is not uniform.
    let odd = k % 2 == 1;
    let inv = 1.0 / (k * k) as f32;
    for sy in 0..h {
        for sx in 0..w {
            let i = sy * w + sx;
            let edge = refine[i] || {
                let key = keys[i];
                let (x0, x1, y0, y1) = (
                    sx.saturating_sub(1),
                    (sx + 1).min(w - 1),
                    sy.saturating_sub(1),
                    (sy + 1).min(h - 1),
                );
                (y0..=y1).any(|y| keys[y * w + x0..=y * w + x1].iter().any(|&k2| k2 != key))
            };
            if !edge {
                continue;
            }
            let tile = tiles
                .get((sy / TILE_PX) * tw + sx / TILE_PX)
                .map(Vec::as_slice)
                .unwrap_or(&[]);
            let mut sum = [0.0f32; 3];
            for j in 0..k {
                for i2 in 0..k {
                    if odd && i2 == k / 2 && j == k / 2 {
                        // The centre ray is the pass-1 ray.
                        let c = &colour[i * 3..i * 3 + 3];
                        sum = [sum[0] + c[0], sum[1] + c[1], sum[2] + c[2]];
                        continue;
                    }
                    let u = sx as f32 + (i2 as f32 + 0.5) / k as f32 - 0.5;
                    let v = sy as f32 + (j as f32 + 0.5) / k as f32 - 0.5;
                    let d = rays.dir_at(u, v);
                    let mut best = (f32::INFINITY, u32::MAX);
                    for &id in tile {
                        if let Some(t) = uprights.get(id as usize).and_then(|up| up.intersect(o, d))
                            && t < best.0
                        {
                            best = (t, id);
                        }
                    }
                    let hit = cast(
                        scene,
                        o,
                        d,
                        best,
                        &uprights,
                        &skylines[sx],
                        focal_px,
                        Some(lighting),
                        false,
                    );
                    sum = [
                        sum[0] + hit.colour[0],
                        sum[1] + hit.colour[1],
                        sum[2] + hit.colour[2],
                    ];
                }
            }
            if let Some(c) = colour.get_mut(i * 3..i * 3 + 3) {
                c.copy_from_slice(&[sum[0] * inv, sum[1] * inv, sum[2] * inv]);
            }
        }
    }
}

/// Colour (if `lighting` is given), class and key of one ray `o + t d`; `up` the nearest
/// upright hit `(t, index)`. `want_near` asks whether paint passes within the footprint.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cast(
    scene: &Scene,
    o: [f32; 3],
    d: [f32; 3],
    up: (f32, u32),
    uprights: &[Vertical],
    skyline: &Skyline,
    focal_px: f32,
    lighting: Option<&Lighting<'_>>,
    want_near: bool,
) -> Hit {
    let (t_up, up_id) = up;
    let t_ground = if d[2] < 0.0 && o[2] > 0.0 {
        -o[2] / d[2]
    } else {
        f32::INFINITY
    };
    let mut t = t_up.min(t_ground);
    let mut facade = None;
    for b in skyline.blocks() {
        if let Some((tf, axis)) = b.intersect(o, d) {
            if tf < t {
                t = tf;
                facade = Some((b, axis));
            }
            break;
        }
    }
    let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let dist = t * norm;
    if let Some((f, axis)) = facade {
        let incidence = (d[axis as usize & 1].abs() / norm).max(0.2);
        let colour = lighting
            .map(|l| l.fogged(l.facade(f, axis, p, o, dist / (focal_px * incidence)), dist))
            .unwrap_or_default();
        return Hit {
            colour,
            class: PixelClass::Building,
            key: key(PixelClass::Building, f.style),
            near_paint: false,
        };
    }
    if t_up <= t_ground
        && t_up.is_finite()
        && let Some(v) = uprights.get(up_id as usize)
    {
        let colour = lighting
            .map(|l| l.fogged(l.upright(v, p, o, dist / focal_px), dist))
            .unwrap_or_default();
        return Hit {
            colour,
            class: v.class,
            key: key(v.class, up_id),
            near_paint: false,
        };
    }
    if t_ground.is_finite() {
        let q = [p[0], p[1]];
        let grazing = (-d[2] / norm).max(0.02);
        // Pixel footprint on the ground: across the ray, and along it (stretched by the
        // grazing angle); shading fades texture by their geometric mean.
        let across = dist / focal_px;
        let along = across / grazing;
        let (hit, near_paint) = scene.ground_near(
            q,
            if want_near {
                0.5 * along.max(across)
            } else {
                0.0
            },
        );
        let colour = match lighting {
            Some(l) => l.fogged(l.ground(scene, &hit, q, across / grazing.sqrt()), dist),
            None => [0.0; 3],
        };
        let id = if hit.paint_index != crate::scene::NO_PAINT {
            hit.paint_index
        } else {
            hit.surface as u32
        };
        return Hit {
            colour,
            class: PixelClass::from(hit.class),
            key: key(PixelClass::from(hit.class), id),
            near_paint,
        };
    }
    let colour = lighting
        .map(|l| l.sky([d[0] / norm, d[1] / norm, d[2] / norm]))
        .unwrap_or_default();
    Hit {
        colour,
        class: PixelClass::Sky,
        key: key(PixelClass::Sky, 0),
        near_paint: false,
    }
}

#[inline(always)]
fn key(class: PixelClass, id: u32) -> u32 {
    ((class as u32) << 27) ^ (id & 0x07FF_FFFF)
}
