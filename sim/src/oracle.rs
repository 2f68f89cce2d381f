//! The brute-force oracle: how well could *any* method localize from what the cameras see?
//!
//! Before blaming the network, measure the data. For one true pose, the observation is the
//! renderer's ground truth (`Scene::ground_class`: paint and curb tops) on a fine grid of the BEV range in the true
//! vehicle frame, kept only where some camera resolves the ground at
//! [`MIN_PX_PER_M`] or better ([`Visibility`]). The oracle then slides the map over every
//! hypothesis of a (Δx, Δy, Δψ) grid spanning the initial-pose deviation and counts the painted
//! cells that disagree: observed paint where the shifted map has none (or another class), and
//! map paint that would be visible under the hypothesis where the observation has none. The
//! truth scores zero by construction (the world is painted from the map); a hypothesis that
//! also scores zero cannot be told from it by anything that looks at the ground.
//!
//! The figure reported per axis is whether **every** best hypothesis lies within the axis's
//! tolerance of the truth: a long solid line leaves every longitudinal shift tied at zero, and
//! the oracle then says "not determined" rather than picking one of the ties by luck.
//!
//! What it leaves out, so the figures are a ceiling, not a forecast: image noise, wear, dropped
//! paint, occlusion by vehicles and buildings (the plain look), poles and other uprights (they
//! are counted as cues in view, but only paint and curbs are matched), road edges without a
//! curb, and the network's own resolution.

pub mod cues;
pub mod survey;
pub mod visibility;

use nalgebra::{Isometry2, Point2, Vector2};
use serde::Serialize;

use crate::scene::{GroundClass, Scene};
pub use cues::{CuesInView, cues_in_view};
pub use survey::{MapSurvey, PoseRecord, SplitReport, WithinShares, survey_map};
pub use visibility::{MIN_PX_PER_M, Visibility};

/// The hypothesis grid and the observation grid of the oracle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OracleSearch {
    /// Half-widths of the search along vehicle x and y (metres) and in yaw (radians): the
    /// initial-pose deviation the network is trained on.
    pub half_x_m: f64,
    pub half_y_m: f64,
    pub half_yaw_rad: f64,
    /// Translation step of the hypotheses, metres. Also the observation cell: pure
    /// translations by whole steps then compare the ground at the very same world points.
    pub step_m: f64,
    /// Yaw step of the hypotheses, radians.
    pub step_yaw_rad: f64,
    /// The observed BEV box in the vehicle frame, metres: x forward, y left.
    pub x_range_m: [f64; 2],
    pub y_range_m: [f64; 2],
}

impl OracleSearch {
    /// ±2 m, ±1 m, ±2° in steps of 0.1 m and 0.25°, over the paper's 60 m x 30 m box.
    pub const PAPER: OracleSearch = OracleSearch {
        half_x_m: 2.0,
        half_y_m: 1.0,
        half_yaw_rad: 2.0 * std::f64::consts::PI / 180.0,
        step_m: 0.1,
        step_yaw_rad: 0.25 * std::f64::consts::PI / 180.0,
        x_range_m: [-30.0, 30.0],
        y_range_m: [-15.0, 15.0],
    };

    fn steps(half: f64, step: f64) -> Vec<f64> {
        let n = (half / step + 1e-9).floor() as i64;
        (-n..=n).map(|i| i as f64 * step).collect()
    }

    /// Every hypothesis `true_from_hypothesis` as (dx, dy, dyaw).
    pub fn hypotheses(&self) -> Vec<[f64; 3]> {
        let xs = Self::steps(self.half_x_m, self.step_m);
        let ys = Self::steps(self.half_y_m, self.step_m);
        let yaws = Self::steps(self.half_yaw_rad, self.step_yaw_rad);
        let mut out = Vec::with_capacity(xs.len() * ys.len() * yaws.len());
        for &yaw in &yaws {
            for &x in &xs {
                for &y in &ys {
                    out.push([x, y, yaw]);
                }
            }
        }
        out
    }
}

/// Tolerances of "within reach of the truth", per axis: the product's targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OracleTolerance {
    pub lateral_m: f64,
    pub longitudinal_m: f64,
    pub yaw_rad: f64,
}

impl OracleTolerance {
    /// 0.1 m lateral, 0.25 m longitudinal, 0.3° yaw.
    pub const TARGETS: OracleTolerance = OracleTolerance {
        lateral_m: 0.1,
        longitudinal_m: 0.25,
        yaw_rad: 0.3 * std::f64::consts::PI / 180.0,
    };
}

/// A matched class as a small code, 0 for none: the paint and the curb tops, the ground classes
/// that are map elements the network is given (dividers, stop lines, crossings, curbstones).
/// The asphalt's edge without a curb (a `road_border`) is visible too but not matched: it would
/// put every road cell into the score.
fn paint_code(c: GroundClass) -> u8 {
    match c {
        GroundClass::LaneMarking => 1,
        GroundClass::StopLine => 2,
        GroundClass::Crossing => 3,
        GroundClass::Curb => 4,
        _ => 0,
    }
}

/// A row-major grid of paint codes in the true vehicle frame, cell centres at
/// `origin + (i + 0.5) * cell`.
struct PaintGrid {
    origin: [f64; 2],
    cell_m: f64,
    nx: usize,
    ny: usize,
    code: Vec<u8>,
}

impl PaintGrid {
    fn sample(
        scene: &Scene,
        world_from_true: &Isometry2<f64>,
        x: [f64; 2],
        y: [f64; 2],
        cell_m: f64,
    ) -> PaintGrid {
        let nx = ((x[1] - x[0]) / cell_m).round() as usize;
        let ny = ((y[1] - y[0]) / cell_m).round() as usize;
        let mut code = vec![0u8; nx * ny];
        for i in 0..nx {
            for j in 0..ny {
                let v = Point2::new(
                    x[0] + (i as f64 + 0.5) * cell_m,
                    y[0] + (j as f64 + 0.5) * cell_m,
                );
                code[i * ny + j] = paint_code(scene.ground_class(world_from_true * v));
            }
        }
        PaintGrid {
            origin: [x[0], y[0]],
            cell_m,
            nx,
            ny,
            code,
        }
    }

    /// The cell holding `p`, if inside.
    fn index(&self, p: &Point2<f64>) -> Option<usize> {
        let fi = (p.x - self.origin[0]) / self.cell_m;
        let fj = (p.y - self.origin[1]) / self.cell_m;
        if fi < 0.0 || fj < 0.0 {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        (i < self.nx && j < self.ny).then_some(i * self.ny + j)
    }

    fn centre(&self, idx: usize) -> Point2<f64> {
        let (i, j) = (idx / self.ny, idx % self.ny);
        Point2::new(
            self.origin[0] + (i as f64 + 0.5) * self.cell_m,
            self.origin[1] + (j as f64 + 0.5) * self.cell_m,
        )
    }
}

/// What the oracle found at one true pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OracleResult {
    /// Observed (visible) painted cells.
    pub observed_paint_cells: usize,
    /// Hypotheses tied at the best score (the truth among them).
    pub ties: usize,
    /// The largest |error| over the tied best hypotheses, per axis: lateral and longitudinal
    /// in metres, yaw in radians.
    pub worst_lateral_m: f64,
    pub worst_longitudinal_m: f64,
    pub worst_yaw_rad: f64,
    /// The best score (mismatching cells); 0 whenever the world is painted from the map.
    pub best_mismatch: u32,
}

impl OracleResult {
    /// Per axis: is every best hypothesis within `tol` of the truth?
    pub fn within(&self, tol: &OracleTolerance) -> [bool; 3] {
        [
            self.worst_lateral_m <= tol.lateral_m + 1e-9,
            self.worst_longitudinal_m <= tol.longitudinal_m + 1e-9,
            self.worst_yaw_rad <= tol.yaw_rad + 1e-12,
        ]
    }
}

/// The oracle for one rig and search: the visible cells and the hypotheses, computed once.
pub struct Oracle {
    search: OracleSearch,
    /// Per observation cell (row-major x then y, as [`PaintGrid`]): resolved by some camera.
    visible: Vec<bool>,
    /// Hypotheses nearest the truth first, so that once the truth scores zero every other
    /// hypothesis stops at its first mismatch.
    hypotheses: Vec<[f64; 3]>,
}

impl Oracle {
    /// Precomputes what `visibility` resolves on the observation grid of `search`.
    pub fn new(visibility: &Visibility, search: OracleSearch) -> Oracle {
        let cell = search.step_m;
        let nx = ((search.x_range_m[1] - search.x_range_m[0]) / cell).round() as usize;
        let ny = ((search.y_range_m[1] - search.y_range_m[0]) / cell).round() as usize;
        let mut visible = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            for j in 0..ny {
                visible.push(visibility.resolves(&Point2::new(
                    search.x_range_m[0] + (i as f64 + 0.5) * cell,
                    search.y_range_m[0] + (j as f64 + 0.5) * cell,
                )));
            }
        }
        let mut hypotheses = search.hypotheses();
        let norm = |h: &[f64; 3]| {
            (h[0] / search.half_x_m.max(1e-9)).powi(2)
                + (h[1] / search.half_y_m.max(1e-9)).powi(2)
                + (h[2] / search.half_yaw_rad.max(1e-12)).powi(2)
        };
        hypotheses.sort_by(|a, b| norm(a).total_cmp(&norm(b)));
        Oracle {
            search,
            visible,
            hypotheses,
        }
    }

    /// The search it runs.
    pub fn search(&self) -> &OracleSearch {
        &self.search
    }

    /// True if the vehicle-frame ground point `v` lies in a visible observation cell.
    pub fn sees(&self, v: &Point2<f64>) -> bool {
        let s = &self.search;
        let fi = (v.x - s.x_range_m[0]) / s.step_m;
        let fj = (v.y - s.y_range_m[0]) / s.step_m;
        let ny = ((s.y_range_m[1] - s.y_range_m[0]) / s.step_m).round() as usize;
        if fi < 0.0 || fj < 0.0 || fj as usize >= ny {
            return false;
        }
        self.visible
            .get(fi as usize * ny + fj as usize)
            .copied()
            .unwrap_or(false)
    }

    /// The brute-force search at one true pose (see the module docs).
    pub fn at(&self, scene: &Scene, world_from_true: &Isometry2<f64>) -> OracleResult {
        let search = &self.search;
        let cell = search.step_m;
        // The observation: paint at cell centres of the BEV box, visible cells only.
        let obs = PaintGrid::sample(
            scene,
            world_from_true,
            search.x_range_m,
            search.y_range_m,
            cell,
        );
        let visible = &self.visible;
        // The map around the truth, wide enough for every hypothesis to look up its box.
        let far_x = search.x_range_m[0].abs().max(search.x_range_m[1].abs());
        let far_y = search.y_range_m[0].abs().max(search.y_range_m[1].abs());
        let reach = search.half_x_m.max(search.half_y_m)
            + (far_x + far_y) * search.half_yaw_rad.sin()
            + cell;
        let n = (reach / cell).ceil();
        let margin = |r: [f64; 2]| [r[0] - n * cell, r[1] + n * cell];
        let map = PaintGrid::sample(
            scene,
            world_from_true,
            margin(search.x_range_m),
            margin(search.y_range_m),
            cell,
        );
        let obs_paint: Vec<(Point2<f64>, u8)> = (0..obs.code.len())
            .filter(|&i| visible[i] && obs.code[i] != 0)
            .map(|i| (obs.centre(i), obs.code[i]))
            .collect();
        let map_paint: Vec<(Point2<f64>, u8)> = (0..map.code.len())
            .filter(|&i| map.code[i] != 0)
            .map(|i| (map.centre(i), map.code[i]))
            .collect();

        let mut best = u32::MAX;
        let mut tied: Vec<[f64; 3]> = Vec::new();
        for h in &self.hypotheses {
            // true_from_hypothesis: a point v of the hypothesis' vehicle frame lies at h * v in
            // the true frame, where the map is looked up.
            let true_from_h = Isometry2::new(Vector2::new(h[0], h[1]), h[2]);
            let h_from_true = true_from_h.inverse();
            let mut mismatch = 0u32;
            for (v, c) in &obs_paint {
                let m = map.index(&(true_from_h * v)).map_or(0, |i| map.code[i]);
                mismatch += u32::from(m != *c);
                if mismatch > best {
                    break;
                }
            }
            if mismatch > best {
                continue;
            }
            for (m, c) in &map_paint {
                let v = h_from_true * m;
                if let Some(i) = obs.index(&v)
                    && visible[i]
                    && obs.code[i] != *c
                {
                    mismatch += 1;
                    if mismatch > best {
                        break;
                    }
                }
            }
            if mismatch < best {
                best = mismatch;
                tied.clear();
            }
            if mismatch == best {
                tied.push(*h);
            }
        }
        let worst = |axis: usize| tied.iter().map(|h| h[axis].abs()).fold(0.0, f64::max);
        OracleResult {
            observed_paint_cells: obs_paint.len(),
            ties: tied.len(),
            worst_longitudinal_m: worst(0),
            worst_lateral_m: worst(1),
            worst_yaw_rad: worst(2),
            best_mismatch: best,
        }
    }
}

#[cfg(test)]
mod tests;
