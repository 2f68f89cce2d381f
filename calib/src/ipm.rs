//! IPM tables: each ego BEV cell's ground point projected into each camera, and the four
//! bilinear taps of the camera's feature map there (the `ipm` view of a bundle).
//!
//! The twin of the Python reference `bevloc_model.ipm.ipm_tables_numpy`, bit for bit on
//! pinhole cameras: binary64 in the written order (never a fused multiply-add), no
//! transcendental function, one rounding to binary32 at the end (`docs/formats/warp-tables.md`,
//! "IPM"). The output has the layout of [`WarpTables`], with the stacked top views replaced by
//! the stacked feature maps (`[cams * rows * cols, channels]`), so the runtime's fusion applies
//! it unchanged. A lens model ([`crate::Distortion`]) acts on the normalised coordinates, as
//! in [`Camera::project_camera`]; the Python reference knows pinhole cameras only.

#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "`!(a > b)` is meant: it also rejects NaN, exactly like the Python checks"
)]

use crate::warp::{TapTables, WarpSpec, WarpTables};
use crate::{CalibError, Camera};

/// A ground point must lie this far in front of the camera (m, along its optical axis) to be
/// read: closer, it is not imaged or so obliquely that the taps mean nothing.
pub const IPM_MIN_DEPTH_M: f64 = 0.5;

/// The BEV grid and the feature map the taps read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmSpec {
    /// The ego BEV grid (only its `bev_*` fields are used).
    pub grid: WarpSpec,
    /// Rows of each camera's feature map.
    pub feat_rows: usize,
    /// Columns of each camera's feature map.
    pub feat_cols: usize,
    /// Pixels per feature cell: cell `(i, j)` is centred on model-input pixel `(s i, s j)`.
    pub stride: u32,
}

/// The tables for cameras as the model sees them (after the crop and resize: their intrinsics
/// are in model-input pixels), in rig order.
pub fn ipm_tables(cameras: &[Camera], spec: &IpmSpec) -> Result<WarpTables, CalibError> {
    let g = &spec.grid;
    let (rows, cols) = (g.bev_rows()?, g.bev_cols()?);
    let (fr, fc) = (spec.feat_rows, spec.feat_cols);
    if fr < 2 || fc < 2 || spec.stride == 0 || fr.saturating_mul(fc) > u32::MAX as usize {
        return Err(CalibError::BadWarpSpec {
            field: "ipm",
            reason: format!(
                "a {fr} x {fc} feature map at stride {} cannot be read with bilinear taps",
                spec.stride
            ),
        });
    }
    let n_cells = rows * cols;
    let n_cams = cameras.len();
    let mut taps = TapTables::new(n_cams, n_cells);
    let (fr_i, fc_i) = (fr as i64, fc as i64);
    let (rho_max, kap_max) = ((fr - 1) as f64, (fc - 1) as f64);
    let s = f64::from(spec.stride);
    for (k, cam) in cameras.iter().enumerate() {
        let q = cam.vehicle_from_camera.rotation.quaternion();
        let (qx, qy, qz, qw) = (q.i, q.j, q.k, q.w);
        let t = cam.vehicle_from_camera.translation.vector;
        // The rotation's columns are the camera axes in the vehicle frame; camera = R^T (p - t).
        let r00 = 1.0 - 2.0 * (qy * qy + qz * qz);
        let r10 = 2.0 * (qx * qy + qw * qz);
        let r20 = 2.0 * (qx * qz - qw * qy);
        let r01 = 2.0 * (qx * qy - qw * qz);
        let r11 = 1.0 - 2.0 * (qx * qx + qz * qz);
        let r21 = 2.0 * (qy * qz + qw * qx);
        let r02 = 2.0 * (qx * qz + qw * qy);
        let r12 = 2.0 * (qy * qz - qw * qx);
        let r22 = 1.0 - 2.0 * (qx * qx + qy * qy);
        let dz = 0.0 - t.z;
        let base = k as i64 * (fr_i * fc_i);
        let kk = &cam.intrinsics;
        for r in 0..rows {
            let x = g.bev_x_max - (r as f64 + 0.5) * g.bev_cell_m;
            for c in 0..cols {
                let y = g.bev_y_max - (c as f64 + 0.5) * g.bev_cell_m;
                let n = r * cols + c;
                let dx = x - t.x;
                let dy = y - t.y;
                let xc = r00 * dx + r10 * dy + r20 * dz;
                let yc = r01 * dx + r11 * dy + r21 * dz;
                let zc = r02 * dx + r12 * dy + r22 * dz;
                if !(zc > IPM_MIN_DEPTH_M) {
                    continue;
                }
                let (xd, yd) = cam.distortion.distort(xc / zc, yc / zc);
                let u = kk.fx * xd + kk.cx;
                let v = kk.fy * yd + kk.cy;
                let rho = v / s;
                let kap = u / s;
                let inside = rho >= 0.0 && rho < rho_max && kap >= 0.0 && kap < kap_max;
                if !inside {
                    continue;
                }
                taps.put(k, n, base, fc_i, rho, kap);
            }
        }
    }
    Ok(taps.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::CORNERS;
    use crate::{Distortion, Intrinsics};
    use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

    /// A camera at (1.7, 0, 1.5) looking along vehicle x (camera z = x, x = -y, y = -z).
    fn forward(distortion: Distortion) -> Camera {
        Camera {
            name: "CAM_FRONT".into(),
            width: 320,
            height: 128,
            intrinsics: Intrinsics {
                fx: 100.0,
                fy: 100.0,
                cx: 160.0,
                cy: 64.0,
            },
            distortion,
            vehicle_from_camera: Isometry3::from_parts(
                Translation3::new(1.7, 0.0, 1.5),
                UnitQuaternion::new_unchecked(Quaternion::new(0.5, -0.5, 0.5, -0.5)),
            ),
        }
    }

    const SPEC: IpmSpec = IpmSpec {
        grid: WarpSpec::EDGE,
        feat_rows: 16,
        feat_cols: 40,
        stride: 8,
    };

    fn cell(x: f64, y: f64) -> usize {
        let (r, c) = ((30.0 - x) / 0.5, (15.0 - y) / 0.5);
        r as usize * 60 + c as usize
    }

    #[test]
    fn a_ground_point_ahead_is_read_where_the_pinhole_projects_it() {
        let t = ipm_tables(&[forward(Distortion::None)], &SPEC).unwrap();
        let n = cell(10.25, 0.25);
        // 8.55 m ahead, 0.25 m left, 1.5 m below: u = 160 - 25/8.55, v = 64 + 150/8.55.
        let (u, v): (f64, f64) = (160.0 - 25.0 / 8.55, 64.0 + 150.0 / 8.55);
        let (rho, kap) = (v / 8.0, u / 8.0);
        let (i0, j0) = (rho.floor() as i64, kap.floor() as i64);
        assert_eq!(t.index[t.offset(0, 0, n)], i0 * 40 + j0);
        assert_eq!(t.index[t.offset(0, 3, n)], (i0 + 1) * 40 + j0 + 1);
        let w: f64 = (0..CORNERS)
            .map(|q| f64::from(t.weight[t.offset(0, q, n)]))
            .sum();
        assert!((w - 1.0).abs() < 1e-6);
        let (a, b) = (rho - rho.floor(), kap - kap.floor());
        assert!((f64::from(t.weight[t.offset(0, 3, n)]) - a * b).abs() < 1e-6);
    }

    #[test]
    fn behind_and_beside_the_camera_nothing_is_read() {
        let t = ipm_tables(&[forward(Distortion::None)], &SPEC).unwrap();
        for (x, y) in [(-5.25, 0.25), (2.25, 0.25), (4.25, 14.75)] {
            let n = cell(x, y);
            assert!(
                (0..CORNERS).all(|q| t.weight[t.offset(0, q, n)] == 0.0),
                "({x}, {y})"
            );
            assert_eq!(t.coverage[n], 1.0);
        }
    }

    #[test]
    fn a_lens_model_moves_the_taps_like_the_camera_projects() {
        let d = Distortion::RadTan {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.001,
            k3: 0.0,
        };
        let cam = forward(d);
        let t = ipm_tables(std::slice::from_ref(&cam), &SPEC).unwrap();
        let (x, y) = (12.25, -3.75);
        let px = cam.project_vehicle(&Point3::new(x, y, 0.0)).unwrap();
        let (rho, kap) = (px.y / 8.0, px.x / 8.0);
        let n = cell(x, y);
        assert_eq!(
            t.index[t.offset(0, 0, n)],
            rho.floor() as i64 * 40 + kap.floor() as i64
        );
        let (a, b) = (rho - rho.floor(), kap - kap.floor());
        assert!((f64::from(t.weight[t.offset(0, 3, n)]) - a * b).abs() < 1e-6);
    }

    #[test]
    fn a_feature_map_without_a_bilinear_neighbourhood_is_refused() {
        let spec = IpmSpec {
            feat_rows: 1,
            ..SPEC
        };
        assert!(matches!(
            ipm_tables(&[forward(Distortion::None)], &spec),
            Err(CalibError::BadWarpSpec { field: "ipm", .. })
        ));
    }
}
