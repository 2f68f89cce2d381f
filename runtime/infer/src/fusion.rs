//! The View Fusion Module in Rust: the cameras' top views resampled into the ego BEV grid with
//! the rig's bilinear taps, and averaged over the cameras that cover each cell.
//!
//! In the graph this was 24 Gathers (one per camera and tap), 24 broadcast Muls and a chain of
//! Adds: a third of the head's time in tract (`bevloc profile`). Here the taps with a non-zero
//! weight are compacted at start into one list per BEV cell (most cells are seen by one or two
//! cameras, so 4 to 8 of the 24 taps remain), and a step gathers rows of C contiguous floats
//! from each camera's own top view (the cameras' view graphs run on two cores).
//! The sum runs camera by camera, tap by tap, as the model's exported form and
//! `model/bevloc_model/onnx_runner.fuse_views` do; no buffer is allocated after [`ViewFusion::new`].

use crate::error::InferError;

/// One bilinear tap: a camera, the offset of a row of its top view, and the weight.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tap {
    cam: u32,
    offset: u32,
    weight: f32,
}

/// The compacted warp tables of one rig, and the scratch of one fusion.
#[derive(Debug, Clone)]
pub struct ViewFusion {
    channels: usize,
    n_cams: usize,
    /// Rows of each camera's top view (T).
    rows_per_cam: usize,
    /// Taps of cell `n` are `taps[start[n]..start[n + 1]]`, in camera then corner order.
    start: Vec<u32>,
    taps: Vec<Tap>,
    coverage: Vec<f32>,
    /// Cell-major accumulator `[cells, C]`, transposed into the head's `[C, cells]` at the end.
    acc: Vec<f32>,
}

impl ViewFusion {
    /// From the warp tables (`index`, `weight` `[n_cams, corners, cells]`, `coverage`
    /// `[cells]`; an index counts rows of the cameras' top views stacked, `cam * T + t`), for
    /// `n_cams` top views of `rows_per_cam` (T) rows of `channels` floats.
    pub fn new(
        index: &[i64],
        weight: &[f32],
        coverage: &[f32],
        n_cams: usize,
        rows_per_cam: usize,
        channels: usize,
    ) -> Result<ViewFusion, InferError> {
        let rows_in = n_cams * rows_per_cam;
        let cells = coverage.len();
        if cells == 0 || index.len() != weight.len() || !index.len().is_multiple_of(cells) {
            return Err(InferError::InputLength {
                input: "warp_index",
                expected: weight.len(),
                actual: index.len(),
            });
        }
        let planes = index.len() / cells; // n_cams * corners, in that nesting
        let mut start = Vec::with_capacity(cells + 1);
        let mut taps = Vec::new();
        for n in 0..cells {
            start.push(taps.len() as u32);
            for p in 0..planes {
                let (i, w) = (index[p * cells + n], weight[p * cells + n]);
                // A zero weight adds 0 * x = +0 to the sum (top views are ReLU outputs, >= 0),
                // so leaving the tap out gives the same value.
                if w == 0.0 {
                    continue;
                }
                let row = u32::try_from(i)
                    .ok()
                    .filter(|&r| (r as usize) < rows_in)
                    .ok_or(InferError::Run {
                        graph: "view fusion",
                        reason: format!("warp index {i} outside the {rows_in} top-view rows"),
                    })?;
                let (cam, t) = (row as usize / rows_per_cam, row as usize % rows_per_cam);
                taps.push(Tap {
                    cam: cam as u32,
                    offset: (t * channels) as u32,
                    weight: w,
                });
            }
        }
        start.push(taps.len() as u32);
        if let Some(c) = coverage.iter().find(|c| !(c.is_finite() && **c > 0.0)) {
            return Err(InferError::Run {
                graph: "view fusion",
                reason: format!("coverage {c} is not a positive count"),
            });
        }
        Ok(ViewFusion {
            channels,
            n_cams,
            rows_per_cam,
            start,
            taps,
            coverage: coverage.to_vec(),
            acc: vec![0.0; cells * channels],
        })
    }

    /// Number of BEV cells.
    pub fn cells(&self) -> usize {
        self.coverage.len()
    }

    /// Taps kept after dropping the zero-weight ones (for reports).
    pub fn taps(&self) -> usize {
        self.taps.len()
    }

    /// Fuses the cameras' top views (each `[T, C]`, rig order) into `bev` `[C, cells]`
    /// (channel-major, the head's `[1, C, rows, cols]`).
    pub fn run(&mut self, topviews: &[&[f32]], bev: &mut [f32]) -> Result<(), InferError> {
        let (c, cells) = (self.channels, self.cells());
        if topviews.len() != self.n_cams {
            return Err(InferError::InputLength {
                input: "topviews",
                expected: self.n_cams,
                actual: topviews.len(),
            });
        }
        if let Some(v) = topviews.iter().find(|v| v.len() != self.rows_per_cam * c) {
            return Err(InferError::InputLength {
                input: "topview",
                expected: self.rows_per_cam * c,
                actual: v.len(),
            });
        }
        if bev.len() != cells * c {
            return Err(InferError::InputLength {
                input: "bev",
                expected: cells * c,
                actual: bev.len(),
            });
        }
        for (n, acc) in self.acc.chunks_exact_mut(c).enumerate() {
            acc.fill(0.0);
            let taps = &self.taps[self.start[n] as usize..self.start[n + 1] as usize];
            for tap in taps {
                let r = tap.offset as usize;
                let view = topviews[tap.cam as usize];
                for (a, v) in acc.iter_mut().zip(&view[r..r + c]) {
                    *a += *v * tap.weight;
                }
            }
        }
        // Transpose to channel-major and divide by the coverage, a block of cells at a time so
        // that the reads of `acc` stay in cache.
        const BLOCK: usize = 64;
        for n0 in (0..cells).step_by(BLOCK) {
            let n1 = (n0 + BLOCK).min(cells);
            for ch in 0..c {
                let out = &mut bev[ch * cells + n0..ch * cells + n1];
                for (k, o) in out.iter_mut().enumerate() {
                    let n = n0 + k;
                    *o = self.acc[n * c + ch] / self.coverage[n];
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cameras of 2 rows each, 3 cells, 2 corners, 2 channels; by hand.
    #[test]
    fn weighted_taps_over_coverage() {
        // planes: cam0 corner0, cam0 corner1, cam1 corner0, cam1 corner1; 3 cells each
        let index = [0, 1, 0, 1, 1, 0, 2, 3, 2, 3, 3, 2];
        let weight = [0.5, 1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 0.25, 0.0, 0.0, 0.75, 0.0];
        let coverage = [2.0, 1.0, 1.0];
        let tv = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0]; // rows [ch0, ch1]
        let mut f = ViewFusion::new(&index, &weight, &coverage, 2, 2, 2).unwrap();
        assert_eq!(f.taps(), 6);
        let mut bev = [0.0; 6];
        f.run(&[&tv[..4], &tv[4..]], &mut bev).unwrap();
        // cell 0: 0.5*row0 + 0.5*row1 + 1.0*row2 = (1.5 + 3, 15 + 30) / 2
        // cell 1: 1.0*row1 + 0.25*row3 + 0.75*row3 = (2 + 4, 20 + 40)
        // cell 2: nothing
        assert_eq!(bev, [2.25, 6.0, 0.0, 22.5, 60.0, 0.0]);
    }

    #[test]
    fn bad_tables_and_buffers_are_errors() {
        assert!(ViewFusion::new(&[9], &[1.0], &[1.0], 2, 2, 2).is_err());
        assert!(ViewFusion::new(&[0], &[1.0], &[0.0], 2, 2, 2).is_err());
        let mut f = ViewFusion::new(&[0], &[1.0], &[1.0], 2, 2, 2).unwrap();
        let v = [0.0; 4];
        assert!(f.run(&[&v], &mut [0.0; 2]).is_err());
        assert!(f.run(&[&v, &v[..3]], &mut [0.0; 2]).is_err());
        assert!(f.run(&[&v, &v], &mut [0.0; 3]).is_err());
        assert!(f.run(&[&v, &v], &mut [0.0; 2]).is_ok());
    }
}
