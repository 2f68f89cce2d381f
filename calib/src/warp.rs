//! View Fusion warp tables: where each ego BEV cell lies in each camera's top-view grid.
//!
//! The runtime computes these once at start from the rig and feeds them to the exported head
//! as data, so a recalibrated car changes the tables, not the weights. They must equal the
//! Python reference `bevloc_model.warp.warp_tables_numpy` bit for bit; the formulas and their
//! exact order of operations are in `docs/formats/warp-tables.md`. Every step below is
//! binary64 in that order (Rust never fuses a multiply-add on its own), one correctly rounded
//! `sqrt`, no transcendental function, and one rounding to binary32 at the end.

#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "`!(a > b)` is meant: it also rejects NaN, exactly like the Python checks"
)]

use nalgebra::Isometry3;

use crate::{CalibError, Rig};

/// Bilinear taps per BEV cell and camera.
pub const CORNERS: usize = 4;

/// Below this the optical axis is (nearly) vertical and has no ground direction.
pub const MIN_GROUND_AXIS: f64 = 1e-6;

/// How far a grid extent may be from a whole number of cells (as in the Python config).
const WHOLE_CELLS_TOLERANCE: f64 = 1e-9;

/// The two grids that define the tables, with the Python config's field names and units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarpSpec {
    /// Ego BEV grid: rear edge, m (vehicle x).
    pub bev_x_min: f64,
    /// Ego BEV grid: front edge, m; row 0 is ahead.
    pub bev_x_max: f64,
    /// Ego BEV grid: right edge, m (vehicle y).
    pub bev_y_min: f64,
    /// Ego BEV grid: left edge, m; column 0 is left.
    pub bev_y_max: f64,
    /// Ego BEV cell size, m.
    pub bev_cell_m: f64,
    /// Top view: how far forward each camera's grid reaches, m; row 0 is far.
    pub topview_depth_m: f64,
    /// Top view: half the grid's width, m; column 0 is left.
    pub topview_half_width_m: f64,
    /// Top view cell size, m.
    pub topview_cell_m: f64,
    /// Covered wedge `|left| <= wedge_slope * forward`: tan of the half field of view, kept
    /// as a literal so every implementation parses the same double.
    pub topview_wedge_slope: f64,
}

impl WarpSpec {
    /// `model/configs/edge.toml` `[bev]` and `[topview]`: 120 x 60 BEV cells, 64 x 64 top view.
    pub const EDGE: WarpSpec = WarpSpec {
        bev_x_min: -30.0,
        bev_x_max: 30.0,
        bev_y_min: -15.0,
        bev_y_max: 15.0,
        bev_cell_m: 0.5,
        topview_depth_m: 32.0,
        topview_half_width_m: 16.0,
        topview_cell_m: 0.5,
        topview_wedge_slope: 0.8391,
    };

    /// BEV rows, `(x_max - x_min) / cell_m`.
    pub fn bev_rows(&self) -> Result<usize, CalibError> {
        cells(
            self.bev_x_max - self.bev_x_min,
            self.bev_cell_m,
            "bev.x range",
        )
    }

    /// BEV columns, `(y_max - y_min) / cell_m`.
    pub fn bev_cols(&self) -> Result<usize, CalibError> {
        cells(
            self.bev_y_max - self.bev_y_min,
            self.bev_cell_m,
            "bev.y range",
        )
    }

    /// Top-view rows, `depth_m / cell_m`.
    pub fn topview_rows(&self) -> Result<usize, CalibError> {
        cells(self.topview_depth_m, self.topview_cell_m, "topview.depth_m")
    }

    /// Top-view columns, `2 half_width_m / cell_m`.
    pub fn topview_cols(&self) -> Result<usize, CalibError> {
        cells(
            2.0 * self.topview_half_width_m,
            self.topview_cell_m,
            "topview.half_width_m",
        )
    }
}

/// Mirrors the Python config's `_cells`: the extent must be a positive whole number of cells.
fn cells(extent: f64, cell: f64, field: &'static str) -> Result<usize, CalibError> {
    let n = extent / cell;
    let bad = || CalibError::BadWarpSpec {
        field,
        reason: format!("extent {extent} m is not a positive whole number of {cell} m cells"),
    };
    if !(cell > 0.0) || !((n - n.round()).abs() <= WHOLE_CELLS_TOLERANCE) || !(n.round() > 0.0) {
        return Err(bad());
    }
    // Bounded so that the cast cannot saturate and every index fits an i64.
    if n.round() > f64::from(u32::MAX) {
        return Err(bad());
    }
    Ok(n.round() as usize)
}

/// The head's View Fusion inputs, C order, same dtypes as Python's `WarpTablesNp`.
#[derive(Debug, Clone, PartialEq)]
pub struct WarpTables {
    /// Cameras (rig order).
    pub n_cams: usize,
    /// BEV cells, rows * cols, row-major (`n = r * cols + c`).
    pub n_cells: usize,
    /// `[n_cams, CORNERS, n_cells]`: flat index into the concatenated row-major top views.
    pub index: Vec<i64>,
    /// `[n_cams, CORNERS, n_cells]`: bilinear weights, 0 where the camera does not cover.
    pub weight: Vec<f32>,
    /// `[n_cells]`: number of covering cameras, at least 1 (the divisor of the fusion mean).
    pub coverage: Vec<f32>,
}

impl WarpTables {
    /// Shape of `index` and `weight`: `[n_cams, CORNERS, n_cells]`.
    pub fn shape(&self) -> [usize; 3] {
        [self.n_cams, CORNERS, self.n_cells]
    }

    /// Flat position of (camera, corner, cell) in `index` and `weight`.
    pub fn offset(&self, camera: usize, corner: usize, cell: usize) -> usize {
        (camera * CORNERS + corner) * self.n_cells + cell
    }
}

/// The tables for a rig's cameras, in rig order.
pub fn warp_tables(rig: &Rig, spec: &WarpSpec) -> Result<WarpTables, CalibError> {
    let poses: Vec<(&str, Isometry3<f64>)> = rig
        .cameras
        .iter()
        .map(|c| (c.name.as_str(), c.vehicle_from_camera))
        .collect();
    warp_tables_from_poses(&poses, spec)
}

/// The tables for named `vehicle_from_camera` poses; the name only labels errors. The
/// quaternion is used as stored (not renormalized), exactly like the Python rows.
pub fn warp_tables_from_poses(
    poses: &[(&str, Isometry3<f64>)],
    spec: &WarpSpec,
) -> Result<WarpTables, CalibError> {
    let (rows, cols) = (spec.bev_rows()?, spec.bev_cols()?);
    let (tv_rows, tv_cols) = (spec.topview_rows()?, spec.topview_cols()?);
    let axes = poses
        .iter()
        .enumerate()
        .map(|(k, (name, pose))| ground_axis(k, name, pose))
        .collect::<Result<Vec<_>, _>>()?;

    let n_cells = rows * cols;
    let n_cams = poses.len();
    let mut taps = TapTables::new(n_cams, n_cells);
    // Bounded by `cells`, so these conversions are exact.
    let (tv_rows_i, tv_cols_i) = (tv_rows as i64, tv_cols as i64);
    let (rho_max, kap_max) = ((tv_rows - 1) as f64, (tv_cols - 1) as f64);
    let (d, l, t, s) = (
        spec.topview_depth_m,
        spec.topview_half_width_m,
        spec.topview_cell_m,
        spec.topview_wedge_slope,
    );

    for (k, ((_, pose), (ct, st))) in poses.iter().zip(&axes).enumerate() {
        let (tx, ty) = (pose.translation.vector.x, pose.translation.vector.y);
        let base = k as i64 * (tv_rows_i * tv_cols_i);
        for r in 0..rows {
            let x = spec.bev_x_max - (r as f64 + 0.5) * spec.bev_cell_m;
            for c in 0..cols {
                let y = spec.bev_y_max - (c as f64 + 0.5) * spec.bev_cell_m;
                let n = r * cols + c;
                let dx = x - tx;
                let dy = y - ty;
                let f = ct * dx + st * dy;
                let lft = ct * dy - st * dx;
                let rho = (d - f) / t - 0.5;
                let kap = (l - lft) / t - 0.5;
                let sf = s * f;
                let inside = f > 0.0
                    && lft <= sf
                    && -lft <= sf
                    && rho >= 0.0
                    && rho < rho_max
                    && kap >= 0.0
                    && kap < kap_max;
                if !inside {
                    continue;
                }
                taps.put(k, n, base, tv_cols_i, rho, kap);
            }
        }
    }
    Ok(taps.finish())
}

/// Tables being filled: the four bilinear taps of a (camera, cell) at continuous (row, col)
/// of camera grids `cols` wide, and the coverage count. Shared by the top-view warp and the
/// IPM (`crate::ipm`), so both do the same operations in the order of the Python reference's
/// `bilinear_taps_numpy`.
pub(crate) struct TapTables {
    n_cams: usize,
    n_cells: usize,
    index: Vec<i64>,
    weight: Vec<f32>,
    count: Vec<u32>,
}

impl TapTables {
    pub(crate) fn new(n_cams: usize, n_cells: usize) -> TapTables {
        TapTables {
            n_cams,
            n_cells,
            index: vec![0_i64; n_cams * CORNERS * n_cells],
            weight: vec![0_f32; n_cams * CORNERS * n_cells],
            count: vec![0_u32; n_cells],
        }
    }

    /// Camera `k` covers cell `n` at (`rho`, `kap`), with `0 <= rho < rows - 1` and
    /// `0 <= kap < cols - 1`; `base` is the camera's first row in the stacked grids.
    pub(crate) fn put(&mut self, k: usize, n: usize, base: i64, cols: i64, rho: f64, kap: f64) {
        let (i0f, j0f) = (rho.floor(), kap.floor());
        let a = rho - i0f;
        let b = kap - j0f;
        // Inside the grid (the caller's check), so the casts are exact.
        let (i0, j0) = (i0f as i64, j0f as i64);
        let i0w = i0 * cols;
        let one_a = 1.0 - a;
        let one_b = 1.0 - b;
        let taps = [
            (base + i0w + j0, one_a * one_b),
            (base + i0w + (j0 + 1), one_a * b),
            (base + (i0w + cols) + j0, a * one_b),
            (base + (i0w + cols) + (j0 + 1), a * b),
        ];
        for (corner, (idx, w)) in taps.into_iter().enumerate() {
            let o = (k * CORNERS + corner) * self.n_cells + n;
            self.index[o] = idx;
            self.weight[o] = w as f32;
        }
        self.count[n] += 1;
    }

    pub(crate) fn finish(self) -> WarpTables {
        let coverage = self.count.iter().map(|&m| (m as f32).max(1.0)).collect();
        WarpTables {
            n_cams: self.n_cams,
            n_cells: self.n_cells,
            index: self.index,
            weight: self.weight,
            coverage,
        }
    }
}

/// (cos, sin) of camera `k`'s optical axis projected onto the ground.
fn ground_axis(k: usize, name: &str, pose: &Isometry3<f64>) -> Result<(f64, f64), CalibError> {
    let q = pose.rotation.quaternion();
    let (qx, qy, qz, qw) = (q.i, q.j, q.k, q.w);
    let ax = 2.0 * (qx * qz + qw * qy); // R[0][2]: camera z (optical axis) in vehicle x
    let ay = 2.0 * (qy * qz - qw * qx); // R[1][2]
    let n = (ax * ax + ay * ay).sqrt();
    if !(n > MIN_GROUND_AXIS) {
        return Err(CalibError::VerticalOpticalAxis {
            camera: name.to_string(),
            index: k,
            ground_norm: n,
        });
    }
    Ok((ax / n, ay / n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, Translation3, UnitQuaternion};

    /// Camera looking along vehicle +x, level: camera z -> vehicle x, camera x -> -y, y -> -z.
    fn front_pose(tx: f64, ty: f64) -> Isometry3<f64> {
        // The nuscenes_like CAM_FRONT-style quaternion for a level forward camera.
        let q = Quaternion::new(0.5, -0.5, 0.5, -0.5);
        Isometry3::from_parts(
            Translation3::new(tx, ty, 1.5),
            UnitQuaternion::new_unchecked(q),
        )
    }

    #[test]
    fn edge_spec_has_the_readme_grid_sizes() {
        let s = WarpSpec::EDGE;
        assert_eq!((s.bev_rows().unwrap(), s.bev_cols().unwrap()), (120, 60));
        assert_eq!(
            (s.topview_rows().unwrap(), s.topview_cols().unwrap()),
            (64, 64)
        );
    }

    #[test]
    fn weights_sum_to_one_where_covered_and_coverage_counts_cameras() {
        let rig = Rig::default_six();
        let t = warp_tables(&rig, &WarpSpec::EDGE).unwrap();
        assert_eq!(t.shape(), [6, CORNERS, 7200]);
        let mut covered = 0;
        for n in 0..t.n_cells {
            let mut cams = 0;
            for k in 0..t.n_cams {
                let sum: f64 = (0..CORNERS)
                    .map(|q| f64::from(t.weight[t.offset(k, q, n)]))
                    .sum();
                if sum > 0.0 {
                    cams += 1;
                    assert!((sum - 1.0).abs() < 1e-6, "cell {n} camera {k}: sum {sum}");
                } else {
                    assert!((0..CORNERS).all(|q| t.index[t.offset(k, q, n)] == 0));
                }
            }
            covered += usize::from(cams > 0);
            assert_eq!(t.coverage[n], cams.max(1) as f32, "cell {n}");
        }
        assert!(covered > t.n_cells / 2, "only {covered} cells covered");
    }

    #[test]
    fn cell_straight_ahead_of_a_front_camera_maps_to_the_expected_taps() {
        // Camera at x = 2, y = 0.25 (a BEV column boundary is at y = 0, cell centres at +-0.25).
        let t =
            warp_tables_from_poses(&[("FRONT", front_pose(2.0, 0.25))], &WarpSpec::EDGE).unwrap();
        // BEV row 39: x = 30 - 39.5 * 0.5 = 10.25; column 29: y = 15 - 29.5 * 0.5 = 0.25.
        let n = 39 * 60 + 29;
        // f = 8.25, l = 0: rho = (32 - 8.25) / 0.5 - 0.5 = 47, kap = 16 / 0.5 - 0.5 = 31.5.
        let idx: Vec<i64> = (0..CORNERS).map(|q| t.index[t.offset(0, q, n)]).collect();
        let w: Vec<f32> = (0..CORNERS).map(|q| t.weight[t.offset(0, q, n)]).collect();
        assert_eq!(
            idx,
            vec![47 * 64 + 31, 47 * 64 + 32, 48 * 64 + 31, 48 * 64 + 32]
        );
        assert_eq!(w, vec![0.5, 0.5, 0.0, 0.0]);
        assert_eq!(t.coverage[n], 1.0);
        // Behind the camera (row 119, x = -29.75) nothing is covered.
        let behind = 119 * 60 + 29;
        assert!((0..CORNERS).all(|q| t.weight[t.offset(0, q, behind)] == 0.0));
    }

    #[test]
    fn vertical_camera_is_an_error_naming_it() {
        let down = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 2.0),
            UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0)),
        );
        let poses = [("CAM_FRONT", front_pose(1.0, 0.0)), ("CAM_DOWN", down)];
        let err = warp_tables_from_poses(&poses, &WarpSpec::EDGE).unwrap_err();
        assert!(
            matches!(&err, CalibError::VerticalOpticalAxis { camera, index: 1, .. } if camera == "CAM_DOWN")
        );
        assert!(err.to_string().contains("CAM_DOWN"), "{err}");
        let nan = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 2.0),
            UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
        );
        let err = warp_tables_from_poses(&[("CAM_NAN", nan)], &WarpSpec::EDGE).unwrap_err();
        assert!(
            matches!(&err, CalibError::VerticalOpticalAxis { camera, .. } if camera == "CAM_NAN")
        );
    }

    #[test]
    fn grid_that_is_not_whole_cells_is_an_error_naming_the_field() {
        let spec = WarpSpec {
            topview_depth_m: 32.2,
            ..WarpSpec::EDGE
        };
        let err = warp_tables_from_poses(&[("F", front_pose(1.0, 0.0))], &spec).unwrap_err();
        assert!(matches!(
            err,
            CalibError::BadWarpSpec {
                field: "topview.depth_m",
                ..
            }
        ));
        let spec = WarpSpec {
            bev_cell_m: 0.0,
            ..WarpSpec::EDGE
        };
        let err = warp_tables_from_poses(&[("F", front_pose(1.0, 0.0))], &spec).unwrap_err();
        assert!(err.to_string().contains("bev.x range"), "{err}");
    }
}
