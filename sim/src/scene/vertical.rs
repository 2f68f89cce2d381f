//! Upright 3-D primitives (posts, barrier panels, boxes) and their exact ray tests.
//!
//! Rays are `o + t * d` with `d` not necessarily unit length; every test returns the same `t`
//! parameter, so hits of one ray compare directly.

use super::PixelClass;
use super::ground::{V2, floor_fast};

/// Surface look of an upright primitive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Material {
    PoleMetal,
    /// The dark housing of a traffic light.
    LightHead,
    /// A sign plate; colour chosen by the element id.
    SignPlate,
    /// A guard rail: a band at the top with posts below (the rest is open).
    GuardRail,
    Fence,
    Wall,
    /// A vehicle body; colour chosen by `Vertical::index`.
    VehicleBody,
}

/// The shape of an upright primitive, in the scene frame.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
    /// A vertical cylinder (no caps: posts are seen from the side).
    Cylinder { c: V2, r: f32, z0: f32, z1: f32 },
    /// A vertical panel from `a` to `b`.
    Panel { a: V2, b: V2, z0: f32, z1: f32 },
    /// A box with vertical sides, rotated by the unit axis `u` (its length direction).
    Box {
        c: V2,
        u: V2,
        half: [f32; 2],
        z0: f32,
        z1: f32,
    },
}

/// One upright primitive.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Vertical {
    pub shape: Shape,
    pub class: PixelClass,
    pub material: Material,
    /// Map element index (map primitives) or palette index (vehicles).
    pub index: u32,
}

/// Open fraction of guard rails: the rail band height and the post spacing and width.
const GUARD_RAIL_BAND_M: f32 = 0.35;
const GUARD_RAIL_POST_SPACING_M: f32 = 2.0;
const GUARD_RAIL_POST_WIDTH_M: f32 = 0.12;

impl Vertical {
    /// Axis-aligned 3-D bounds `(min, max)`.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        match self.shape {
            Shape::Cylinder { c, r, z0, z1 } => {
                ([c[0] - r, c[1] - r, z0], [c[0] + r, c[1] + r, z1])
            }
            Shape::Panel { a, b, z0, z1 } => (
                [a[0].min(b[0]), a[1].min(b[1]), z0],
                [a[0].max(b[0]), a[1].max(b[1]), z1],
            ),
            Shape::Box { c, u, half, z0, z1 } => {
                let ex = (u[0] * half[0]).abs() + (u[1] * half[1]).abs();
                let ey = (u[1] * half[0]).abs() + (u[0] * half[1]).abs();
                ([c[0] - ex, c[1] - ey, z0], [c[0] + ex, c[1] + ey, z1])
            }
        }
    }

    /// The corners of a convex hull of the primitive (8 for boxes and cylinders, 4 for panels;
    /// unused slots repeat the first corner), for screen-space bounds.
    pub fn hull(&self) -> [[f32; 3]; 8] {
        match self.shape {
            Shape::Panel { a, b, z0, z1 } => {
                let p = [
                    [a[0], a[1], z0],
                    [b[0], b[1], z0],
                    [b[0], b[1], z1],
                    [a[0], a[1], z1],
                ];
                [p[0], p[1], p[2], p[3], p[0], p[0], p[0], p[0]]
            }
            Shape::Cylinder { c, r, z0, z1 } => box_corners(c, [1.0, 0.0], [r, r], z0, z1),
            Shape::Box { c, u, half, z0, z1 } => box_corners(c, u, half, z0, z1),
        }
    }

    /// The ray parameter of the first hit in front of the origin, if any.
    #[inline(always)]
    pub fn intersect(&self, o: [f32; 3], d: [f32; 3]) -> Option<f32> {
        match self.shape {
            Shape::Cylinder { c, r, z0, z1 } => {
                let (fx, fy) = (o[0] - c[0], o[1] - c[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                if !(a > 1e-12) {
                    return None;
                }
                let b = fx * d[0] + fy * d[1];
                let cc = fx * fx + fy * fy - r * r;
                let disc = b * b - a * cc;
                if !(disc >= 0.0) || cc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                let z = o[2] + t * d[2];
                (t > 0.0 && z >= z0 && z <= z1).then_some(t)
            }
            Shape::Panel { a, b, z0, z1 } => {
                let e = [b[0] - a[0], b[1] - a[1]];
                let denom = d[0] * e[1] - d[1] * e[0];
                if !(denom.abs() > 1e-12) {
                    return None;
                }
                let w = [a[0] - o[0], a[1] - o[1]];
                let t = (w[0] * e[1] - w[1] * e[0]) / denom;
                let s = (w[0] * d[1] - w[1] * d[0]) / denom;
                let z = o[2] + t * d[2];
                if !(t > 0.0 && (0.0..=1.0).contains(&s) && z >= z0 && z <= z1) {
                    return None;
                }
                if self.material == Material::GuardRail && z < z1 - GUARD_RAIL_BAND_M {
                    let along = s * (e[0] * e[0] + e[1] * e[1]).sqrt();
                    if along
                        - floor_fast(along / GUARD_RAIL_POST_SPACING_M) * GUARD_RAIL_POST_SPACING_M
                        > GUARD_RAIL_POST_WIDTH_M
                    {
                        return None;
                    }
                }
                Some(t)
            }
            Shape::Box { c, u, half, z0, z1 } => {
                let f = [o[0] - c[0], o[1] - c[1]];
                let lo = [f[0] * u[0] + f[1] * u[1], -f[0] * u[1] + f[1] * u[0], o[2]];
                let ld = [d[0] * u[0] + d[1] * u[1], -d[0] * u[1] + d[1] * u[0], d[2]];
                let (mn, mx) = ([-half[0], -half[1], z0], [half[0], half[1], z1]);
                let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
                for k in 0..3 {
                    if ld[k].abs() < 1e-12 {
                        if lo[k] < mn[k] || lo[k] > mx[k] {
                            return None;
                        }
                    } else {
                        let inv = 1.0 / ld[k];
                        let (mut ta, mut tb) = ((mn[k] - lo[k]) * inv, (mx[k] - lo[k]) * inv);
                        if ta > tb {
                            std::mem::swap(&mut ta, &mut tb);
                        }
                        t0 = t0.max(ta);
                        t1 = t1.min(tb);
                    }
                }
                (t0 > 0.0 && t0 <= t1).then_some(t0)
            }
        }
    }

    /// The outward unit normal at a hit point `p`, and the coordinate along the surface
    /// (metres; for patterns).
    pub fn normal_at(&self, p: [f32; 3], o: [f32; 3]) -> ([f32; 3], f32) {
        match self.shape {
            Shape::Cylinder { c, .. } => {
                let (nx, ny) = (p[0] - c[0], p[1] - c[1]);
                let l = (nx * nx + ny * ny).sqrt().max(1e-6);
                ([nx / l, ny / l, 0.0], ny.atan2(nx))
            }
            Shape::Panel { a, b, .. } => {
                let e = [b[0] - a[0], b[1] - a[1]];
                let l = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-6);
                let mut n = [-e[1] / l, e[0] / l, 0.0];
                // Panels are two-sided: face the viewer.
                if n[0] * (o[0] - p[0]) + n[1] * (o[1] - p[1]) < 0.0 {
                    n = [-n[0], -n[1], 0.0];
                }
                let along = ((p[0] - a[0]) * e[0] + (p[1] - a[1]) * e[1]) / l;
                (n, along)
            }
            Shape::Box { c, u, half, z0, z1 } => {
                let f = [p[0] - c[0], p[1] - c[1]];
                let lx = f[0] * u[0] + f[1] * u[1];
                let ly = -f[0] * u[1] + f[1] * u[0];
                let rx = (lx.abs() - half[0]).abs();
                let ry = (ly.abs() - half[1]).abs();
                let rz_top = (p[2] - z1).abs();
                let rz_bot = (p[2] - z0).abs();
                let m = rx.min(ry).min(rz_top).min(rz_bot);
                if m == rz_top {
                    ([0.0, 0.0, 1.0], lx)
                } else if m == rz_bot {
                    ([0.0, 0.0, -1.0], lx)
                } else if m == rx {
                    let s = lx.signum();
                    ([u[0] * s, u[1] * s, 0.0], ly)
                } else {
                    let s = ly.signum();
                    ([-u[1] * s, u[0] * s, 0.0], lx)
                }
            }
        }
    }
}

fn box_corners(c: V2, u: V2, half: [f32; 2], z0: f32, z1: f32) -> [[f32; 3]; 8] {
    let v = [-u[1], u[0]];
    let mut out = [[0.0f32; 3]; 8];
    let mut i = 0;
    for &z in &[z0, z1] {
        for &(sx, sy) in &[(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            out[i] = [
                c[0] + u[0] * half[0] * sx + v[0] * half[1] * sy,
                c[1] + u[1] * half[0] * sx + v[1] * half[1] * sy,
                z,
            ];
            i += 1;
        }
    }
    out
}

/// A procedural building: an axis-aligned block standing back from every road.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Building {
    pub min: V2,
    pub max: V2,
    pub height_m: f32,
    /// Hash of the block's cell: picks colour and window layout.
    pub style: u32,
}

impl Building {
    /// Where the ray `o + t d` enters the block through a wall: the ray parameter and the
    /// wall's axis (0: a wall of constant x, 1: of constant y). Rays passing over the roof or
    /// starting inside miss.
    #[inline(always)]
    pub fn intersect(&self, o: [f32; 3], d: [f32; 3]) -> Option<(f32, u8)> {
        let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
        let mut axis = 0u8;
        for k in 0..2 {
            if d[k].abs() < 1e-12 {
                if o[k] < self.min[k] || o[k] > self.max[k] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d[k];
            let (ta, tb) = ((self.min[k] - o[k]) * inv, (self.max[k] - o[k]) * inv);
            let (near, far) = if ta < tb { (ta, tb) } else { (tb, ta) };
            if near > t0 {
                t0 = near;
                axis = k as u8;
            }
            t1 = t1.min(far);
        }
        if !(t0 > 0.0 && t0 <= t1) {
            return None;
        }
        let z = o[2] + t0 * d[2];
        (z >= 0.0 && z <= self.height_m).then_some((t0, axis))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(shape: Shape, material: Material) -> Vertical {
        Vertical {
            shape,
            class: PixelClass::Pole,
            material,
            index: 0,
        }
    }

    #[test]
    fn cylinder_hit_distance_and_height_limits() {
        let c = v(
            Shape::Cylinder {
                c: [10.0, 0.0],
                r: 0.1,
                z0: 0.0,
                z1: 3.0,
            },
            Material::PoleMetal,
        );
        let t = c.intersect([0.0, 0.0, 1.5], [1.0, 0.0, 0.0]).unwrap();
        assert!((t - 9.9).abs() < 1e-4);
        // Twice as long a direction vector halves t.
        let t2 = c.intersect([0.0, 0.0, 1.5], [2.0, 0.0, 0.0]).unwrap();
        assert!((t2 - 4.95).abs() < 1e-4);
        assert!(
            c.intersect([0.0, 0.0, 1.5], [1.0, 0.0, 0.2]).is_none(),
            "passes above the top"
        );
        assert!(
            c.intersect([0.0, 0.0, 1.5], [-1.0, 0.0, 0.0]).is_none(),
            "behind"
        );
        assert!(
            c.intersect([0.0, 0.5, 1.5], [1.0, 0.0, 0.0]).is_none(),
            "beside"
        );
    }

    #[test]
    fn panel_and_guard_rail_openings() {
        let wall = v(
            Shape::Panel {
                a: [5.0, -1.0],
                b: [5.0, 1.0],
                z0: 0.0,
                z1: 2.0,
            },
            Material::Wall,
        );
        assert!((wall.intersect([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]).unwrap() - 5.0).abs() < 1e-5);
        assert!(wall.intersect([0.0, 0.0, 1.0], [1.0, 0.5, 0.0]).is_none());
        let (n, _) = wall.normal_at([5.0, 0.0, 1.0], [0.0, 0.0, 1.0]);
        assert_eq!(n, [-1.0, 0.0, 0.0]);
        let rail = v(
            Shape::Panel {
                a: [5.0, -1.0],
                b: [5.0, 9.0],
                z0: 0.0,
                z1: 0.75,
            },
            Material::GuardRail,
        );
        assert!(
            rail.intersect([0.0, 0.0, 0.6], [1.0, 0.0, 0.0]).is_some(),
            "rail band"
        );
        assert!(
            rail.intersect([0.0, 0.0, 0.2], [1.0, 0.0, 0.0]).is_none(),
            "between posts"
        );
        assert!(
            rail.intersect([0.0, -0.95, 0.2], [1.0, 0.0, 0.0]).is_some(),
            "post"
        );
    }

    #[test]
    fn rotated_box_hit_and_normal() {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let b = v(
            Shape::Box {
                c: [10.0, 0.0],
                u: [s, s],
                half: [1.0, 1.0],
                z0: 0.0,
                z1: 1.5,
            },
            Material::VehicleBody,
        );
        let t = b.intersect([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]).unwrap();
        assert!((t - (10.0 - 2.0f32.sqrt())).abs() < 1e-4);
        assert!(b.intersect([0.0, 0.0, 2.0], [1.0, 0.0, 0.0]).is_none());
        let (n, _) = b.normal_at([9.0, 0.0, 1.4999], [0.0, 0.0, 1.0]);
        assert_eq!(n, [0.0, 0.0, 1.0]);
        let (min, max) = b.bounds();
        assert!(
            (min[0] - (10.0 - 2.0f32.sqrt())).abs() < 1e-4 && (max[1] - 2.0f32.sqrt()).abs() < 1e-4
        );
    }

    #[test]
    fn building_walls_corners_and_roof() {
        let b = Building {
            min: [20.0, -5.0],
            max: [30.0, 5.0],
            height_m: 10.0,
            style: 0,
        };
        assert_eq!(
            b.intersect([0.0, 0.0, 1.5], [1.0, 0.0, 0.0]),
            Some((20.0, 0))
        );
        // Through the corner region onto the side wall y = -5.
        let (t, axis) = b.intersect([0.0, -10.0, 1.5], [1.0, 0.2, 0.0]).unwrap();
        assert_eq!(axis, 1);
        assert!((t - 25.0).abs() < 1e-4);
        assert!(
            b.intersect([0.0, 0.0, 1.5], [1.0, 0.5, 0.0]).is_none(),
            "beside"
        );
        assert!(
            b.intersect([0.0, 0.0, 1.5], [1.0, 0.0, 0.5]).is_none(),
            "over the roof"
        );
        assert!(
            b.intersect([25.0, 0.0, 1.5], [1.0, 0.0, 0.0]).is_none(),
            "from inside"
        );
    }
}
