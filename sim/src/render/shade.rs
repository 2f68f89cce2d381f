//! Colours of what a ray hits: ground (surface, paint, wear, shadows), upright primitives,
//! facades and sky, lit by the look's sun and haze.
//!
//! Texture detail finer than the output pixel's ground footprint is faded out (the footprint
//! is measured at the rendered camera's focal length, not the sample grid's), so that a
//! supersampled model-resolution render keeps the mean and contrast that area-resizing a
//! native render gives.

use crate::look::Look;
use crate::scene::ground::floor_fast;
use crate::scene::vertical::{Building, Material, Shape, Vertical};
use crate::scene::{GroundClass, GroundHit, NO_PAINT, Scene, hash64};

use super::texture::{NoiseTile, unit};
use super::vehicles::{PALETTE, PlacedVehicle};

/// Feature sizes of the world-space textures, in metres.
const FINE_GRAIN_M: f32 = 0.3;
const COARSE_GRAIN_M: f32 = 3.0;
const WEAR_GRAIN_M: f32 = 0.15;
/// Shadow blob cells, and how many per side are tabled around the camera.
const BLOB_CELL_M: f32 = 10.0;
const BLOB_TABLE: i64 = 40;

/// Everything per-look that shading needs, computed once per render.
pub(crate) struct Lighting<'a> {
    pub look: &'a Look,
    pub tile: &'a NoiseTile,
    /// Unit vector towards the sun (scene frame, z up).
    pub sun: [f32; 3],
    /// Light colour times exposure.
    pub gain: [f32; 3],
    /// Direct light on the ground (sun intensity times the sun's height).
    pub ground_direct: f32,
    /// Haze colour (the sky at the horizon).
    pub haze: [f32; 3],
    /// Texture offsets (lattice units) drawn from the seed.
    offsets: [[f32; 2]; 4],
    pub vehicles: &'a [PlacedVehicle],
    /// Shadow offsets of vehicles: where the sun throws a body's shadow centre.
    shadow_shift: [f32; 2],
    /// Shadow blobs of the cells around the camera: `(x, y, radius)`, radius 0 for none.
    blobs: Vec<[f32; 3]>,
    blob_cell0: [i64; 2],
    pub shadows: bool,
    pub textured: bool,
    pub worn: bool,
    pub fog: bool,
}

impl<'a> Lighting<'a> {
    /// The lighting of one camera render; `centre` is the camera's scene-frame position (shadow
    /// blobs are tabled around it).
    pub fn new(
        look: &'a Look,
        tile: &'a NoiseTile,
        vehicles: &'a [PlacedVehicle],
        centre: [f32; 2],
    ) -> Lighting<'a> {
        let (ce, se) = (look.sun_elevation_rad.cos(), look.sun_elevation_rad.sin());
        let sun = [
            ce * look.sun_azimuth_rad.cos(),
            ce * look.sun_azimuth_rad.sin(),
            se,
        ];
        let wb = look.white_balance();
        let gain = wb.map(|c| c * look.exposure);
        let h = hash64(look.seed ^ 0x7E47);
        let off = |k: u32| {
            [
                ((h >> (8 * k)) & 0xFF) as f32,
                ((h >> (8 * k + 4)) & 0xFF) as f32 * 1.7,
            ]
        };
        let reach = (0.75 / se.max(0.2)).min(4.0);
        let blob_cell0 = [
            floor_fast(centre[0] / BLOB_CELL_M) as i64 - BLOB_TABLE / 2,
            floor_fast(centre[1] / BLOB_CELL_M) as i64 - BLOB_TABLE / 2,
        ];
        let mut blobs = Vec::new();
        if look.shadow_blob_share > 0.0 && look.shadow_strength > 0.0 {
            for j in 0..BLOB_TABLE {
                for i in 0..BLOB_TABLE {
                    blobs.push(blob(look, blob_cell0[0] + i, blob_cell0[1] + j));
                }
            }
        }
        Lighting {
            look,
            tile,
            sun,
            gain,
            ground_direct: look.sun_intensity * se.max(0.0),
            haze: [0.78 * gain[0], 0.83 * gain[1], 0.88 * gain[2]],
            offsets: [off(0), off(1), off(2), off(3)],
            vehicles,
            shadow_shift: [-sun[0] * reach, -sun[1] * reach],
            blobs,
            blob_cell0,
            shadows: look.shadow_strength > 0.0
                && (look.shadow_blob_share > 0.0 || !vehicles.is_empty()),
            textured: look.texture_contrast > 0.0,
            worn: look.paint_wear > 0.0,
            fog: look.fog_distance_m > 0.0,
        }
    }

    /// Colour of the ground at scene point `p`, seen from `dist_m` away with an output pixel
    /// footprint of `footprint_m` there.
    #[inline]
    pub fn ground(
        &self,
        scene: &Scene,
        hit: &GroundHit,
        p: [f32; 2],
        footprint_m: f32,
    ) -> [f32; 3] {
        let look = self.look;
        let tex = |grain: f32, o: [f32; 2]| self.tile.at(p[0] / grain + o[0], p[1] / grain + o[1]);
        let detail = if self.textured {
            let fine = fade(footprint_m, FINE_GRAIN_M) * tex(FINE_GRAIN_M, self.offsets[0]);
            let coarse = fade(footprint_m, COARSE_GRAIN_M) * tex(COARSE_GRAIN_M, self.offsets[1]);
            1.0 + look.texture_contrast * (0.8 * fine + 1.2 * coarse)
        } else {
            1.0
        };
        let mut base = surface_colour(hit.surface, look.asphalt_grey);
        if hit.paint_index != NO_PAINT && !look.paint_dropped(scene.paint_id(hit.paint_index)) {
            let paint = look.paint_brightness;
            let amount = if self.worn {
                // Worn where the wear noise falls below a threshold set by the wear share; the
                // edge softens with the footprint (partial coverage when seen from afar).
                let n = 0.6 * tex(WEAR_GRAIN_M, self.offsets[2]) + 0.4 * tex(1.2, self.offsets[3]);
                let threshold = -0.55 + 1.1 * look.paint_wear;
                let soft = 0.04 + 0.5 * (footprint_m / WEAR_GRAIN_M).min(4.0) * 0.25;
                smoothstep(threshold - soft, threshold + soft, n)
            } else {
                1.0
            };
            let pc = [paint * 0.97, paint * 0.97, paint * 0.93];
            base = [
                base[0] + (pc[0] - base[0]) * amount,
                base[1] + (pc[1] - base[1]) * amount,
                base[2] + (pc[2] - base[2]) * amount,
            ];
        }
        let shade = if self.shadows {
            1.0 - self.shadow(p)
        } else {
            1.0
        };
        let light = look.ambient + self.ground_direct * shade;
        let l = light * detail;
        [
            base[0] * l * self.gain[0],
            base[1] * l * self.gain[1],
            base[2] * l * self.gain[2],
        ]
    }

    /// Shadow darkening in `[0, 1]` at a ground point.
    fn shadow(&self, p: [f32; 2]) -> f32 {
        let look = self.look;
        let mut s = 0.0f32;
        if !self.blobs.is_empty() {
            let (cx, cy) = (
                floor_fast(p[0] / BLOB_CELL_M) as i64,
                floor_fast(p[1] / BLOB_CELL_M) as i64,
            );
            let (i, j) = (cx - self.blob_cell0[0], cy - self.blob_cell0[1]);
            let b = if (0..BLOB_TABLE).contains(&i) && (0..BLOB_TABLE).contains(&j) {
                self.blobs
                    .get((j * BLOB_TABLE + i) as usize)
                    .copied()
                    .unwrap_or([0.0; 3])
            } else {
                blob(look, cx, cy)
            };
            if b[2] > 0.0 {
                let d = ((p[0] - b[0]).powi(2) + (p[1] - b[1]).powi(2)).sqrt();
                s = s.max(smoothstep(b[2], 0.45 * b[2], d));
            }
        }
        for v in self.vehicles {
            if let Shape::Box { c, u, half, .. } = v.body.shape {
                let q = [
                    p[0] - c[0] - self.shadow_shift[0],
                    p[1] - c[1] - self.shadow_shift[1],
                ];
                if q[0].abs() > 4.0 || q[1].abs() > 4.0 {
                    continue;
                }
                let lx = (q[0] * u[0] + q[1] * u[1]).abs() - half[0];
                let ly = (-q[0] * u[1] + q[1] * u[0]).abs() - half[1];
                s = s.max(smoothstep(0.35, -0.25, lx.max(ly)));
            }
        }
        s * look.shadow_strength
    }

    /// Colour of an upright primitive at hit point `p` seen from `o`, with a pixel footprint
    /// of `footprint_m` there.
    pub fn upright(&self, v: &Vertical, p: [f32; 3], o: [f32; 3], footprint_m: f32) -> [f32; 3] {
        let (n, along) = v.normal_at(p, o);
        let base = match v.material {
            Material::PoleMetal => [0.55, 0.56, 0.58],
            Material::LightHead => [0.07, 0.07, 0.07],
            Material::SignPlate => match hash64(v.index as u64 ^ 0x516) % 3 {
                0 => [0.12, 0.28, 0.68],
                1 => [0.80, 0.78, 0.75],
                _ => [0.78, 0.62, 0.10],
            },
            Material::GuardRail => [0.70, 0.71, 0.73],
            Material::Fence => {
                // Slats every 0.12 m, a third of it dark; blended where the pixel is wider.
                let dark = if footprint_m > 0.06 {
                    0.3
                } else {
                    (frac(along / 0.12) < 0.3) as u8 as f32
                };
                let (a, b) = ([0.22, 0.24, 0.21], [0.38, 0.41, 0.36]);
                [
                    b[0] + (a[0] - b[0]) * dark,
                    b[1] + (a[1] - b[1]) * dark,
                    b[2] + (a[2] - b[2]) * dark,
                ]
            }
            Material::Wall => {
                let t = if self.textured {
                    1.0 + self.look.texture_contrast * self.tile.at(along / 0.8 + 17.0, p[2] / 0.8)
                } else {
                    1.0
                };
                [0.60 * t, 0.58 * t, 0.55 * t]
            }
            Material::VehicleBody => {
                let body = PALETTE.get(v.index as usize).copied().unwrap_or([0.5; 3]);
                match v.shape {
                    Shape::Box { z0, z1, .. } if n[2] == 0.0 && p[2] > z0 + 0.62 * (z1 - z0) => {
                        [0.10, 0.12, 0.14]
                    }
                    Shape::Box { z0, .. } if p[2] < z0 + 0.35 => [0.06, 0.06, 0.06],
                    _ => body,
                }
            }
        };
        self.lit(base, n)
    }

    /// Colour of the wall of constant coordinate `axis` of a block at hit point `p`, seen with a pixel footprint of `footprint_m` on
    /// it. Window edges are blended over the footprint (windows are facade texture: the
    /// renderer does not refine pixels for them).
    pub fn facade(
        &self,
        f: &Building,
        axis: u8,
        p: [f32; 3],
        o: [f32; 3],
        footprint_m: f32,
    ) -> [f32; 3] {
        let along = if axis == 0 { p[1] } else { p[0] };
        let style = f.style;
        let wall = FACADES[(style % FACADES.len() as u32) as usize];
        let floor_h = 3.0 + (style >> 8 & 3) as f32 * 0.2;
        let bay = 2.6 + (style >> 10 & 3) as f32 * 0.4;
        let floor = floor_fast(p[2] / floor_h);
        let fz = p[2] / floor_h - floor;
        let column = floor_fast(along / bay);
        let fa = along / bay - column;
        // Coverage of the window box [0.2, 0.8] x [0.3, 0.8] (in bay and floor units) by a
        // footprint of that size, and of the plinth and the top of the wall.
        let (sa, sz) = (footprint_m / bay, footprint_m / floor_h);
        let window_cover = ramp_box(fa, 0.2, 0.8, sa)
            * ramp_box(fz, 0.3, 0.8, sz)
            * ramp(f.height_m - 0.8 - p[2], footprint_m);
        let plinth = ramp(0.6 - p[2], footprint_m);
        let h = hash64(style as u64 ^ ((floor as i64 as u64) << 20) ^ (column as i64 as u64));
        let v = 0.12 + 0.18 * unit(h);
        let glass = [v * 0.9, v, v * 1.15];
        let mut base = [0.0f32; 3];
        for i in 0..3 {
            let w = wall[i] * (1.0 - 0.4 * plinth);
            base[i] = w + (glass[i] - w) * window_cover * (1.0 - plinth);
        }
        let mut n = [0.0f32; 3];
        let a = axis as usize & 1;
        n[a] = if o[a] < f.min[a] { -1.0 } else { 1.0 };
        self.lit(base, n)
    }

    fn lit(&self, base: [f32; 3], n: [f32; 3]) -> [f32; 3] {
        let lambert = (n[0] * self.sun[0] + n[1] * self.sun[1] + n[2] * self.sun[2]).max(0.0);
        let l = self.look.ambient + self.look.sun_intensity * lambert;
        [
            base[0] * l * self.gain[0],
            base[1] * l * self.gain[1],
            base[2] * l * self.gain[2],
        ]
    }

    /// Colour of the sky along unit direction `d`.
    pub fn sky(&self, d: [f32; 3]) -> [f32; 3] {
        let e = d[2].max(0.0).sqrt();
        let horizon = [0.78, 0.83, 0.88];
        let zenith = [0.36, 0.55, 0.84];
        let c = d[0] * self.sun[0] + d[1] * self.sun[1] + d[2] * self.sun[2];
        let glow = if c > 0.9 {
            ((c - 0.9) * 10.0).powi(8) * 0.5
        } else {
            0.0
        };
        let mut out = [0.0f32; 3];
        for i in 0..3 {
            out[i] = ((horizon[i] + (zenith[i] - horizon[i]) * e) + glow) * self.gain[i];
        }
        out
    }

    /// Blends a colour seen `dist_m` away towards the haze.
    #[inline]
    pub fn fogged(&self, c: [f32; 3], dist_m: f32) -> [f32; 3] {
        if !self.fog {
            return c;
        }
        let f = 1.0 - (-dist_m / self.look.fog_distance_m).exp();
        [
            c[0] + (self.haze[0] - c[0]) * f,
            c[1] + (self.haze[1] - c[1]) * f,
            c[2] + (self.haze[2] - c[2]) * f,
        ]
    }
}

/// The shadow blob of ground cell `(cx, cy)`: centre and radius (0: none). Blobs lie inside
/// their cell, so a point needs only its own cell's.
fn blob(look: &Look, cx: i64, cy: i64) -> [f32; 3] {
    let h = hash64(look.seed ^ hash64(((cx as u64) << 32) ^ (cy as u64 & 0xFFFF_FFFF)));
    if unit(h) >= look.shadow_blob_share {
        return [0.0; 3];
    }
    let r = 1.5 + 2.5 * ((h & 0xFF) as f32 / 255.0);
    let span = BLOB_CELL_M - 2.0 * r;
    [
        cx as f32 * BLOB_CELL_M + r + span * ((h >> 8) & 0xFF) as f32 / 255.0,
        cy as f32 * BLOB_CELL_M + r + span * ((h >> 16) & 0xFF) as f32 / 255.0,
        r,
    ]
}

/// Facade wall colours.
const FACADES: [[f32; 3]; 6] = [
    [0.72, 0.68, 0.62],
    [0.60, 0.55, 0.50],
    [0.78, 0.76, 0.72],
    [0.55, 0.38, 0.30],
    [0.66, 0.66, 0.68],
    [0.80, 0.72, 0.58],
];

/// Base colour of a ground surface.
pub(crate) fn surface_colour(c: GroundClass, asphalt: f32) -> [f32; 3] {
    match c {
        GroundClass::Road
        | GroundClass::LaneMarking
        | GroundClass::StopLine
        | GroundClass::Crossing => [asphalt * 0.98, asphalt, asphalt * 1.03],
        GroundClass::Sidewalk => [0.60, 0.58, 0.55],
        GroundClass::Curb => [0.78, 0.78, 0.76],
        GroundClass::Offroad => [0.26, 0.36, 0.17],
    }
}

/// How much of a texture with features `grain_m` across survives averaging over a footprint
/// of `footprint_m`.
#[inline(always)]
fn fade(footprint_m: f32, grain_m: f32) -> f32 {
    let r = footprint_m / grain_m;
    1.0 / (1.0 + r * r).sqrt()
}

/// Share of a footprint of width `s` centred at `x` that lies on the positive side of 0
/// (a box filter of the step at 0).
#[inline(always)]
fn ramp(x: f32, s: f32) -> f32 {
    if s > 1e-6 {
        (x / s + 0.5).clamp(0.0, 1.0)
    } else if x > 0.0 {
        1.0
    } else {
        0.0
    }
}

/// Share of a footprint of width `s` centred at `x` that lies inside `[lo, hi]`.
#[inline(always)]
fn ramp_box(x: f32, lo: f32, hi: f32, s: f32) -> f32 {
    ramp(x - lo, s).min(ramp(hi - x, s))
}

#[inline(always)]
fn frac(x: f32) -> f32 {
    x - floor_fast(x)
}

#[inline(always)]
pub(crate) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}
