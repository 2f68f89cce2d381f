//! The View Fusion Module in Rust: the cameras' top views resampled into the ego BEV grid with
//! the rig's bilinear taps, and averaged over the cameras that cover each cell.
//!
//! In the graph this was 24 Gathers (one per camera and tap), 24 broadcast Muls and a chain of
//! Adds: a third of the head's time in tract (`bevloc profile`). Here the taps with a non-zero
//! weight are compacted at start into one list per BEV cell (most cells are seen by one or two
//! cameras, so 4 to 8 of the 24 taps remain), and a step gathers rows of C contiguous floats.
//! The sum runs camera by camera, tap by tap, as the model's exported form and
//! `model/bevloc_model/onnx_runner.fuse_views` do; no buffer is allocated after [`ViewFusion::new`].

use crate::error::InferError;

/// One bilinear tap: a row of the stacked top views and its weight.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tap {
    row: u32,
    weight: f32,
}

/// The compacted warp tables of one rig, and the scratch of one fusion.
#[derive(Debug, Clone)]
pub struct ViewFusion {
    channels: usize,
    /// Rows of the stacked top views (`n_cams * T`).
    rows_in: usize,
    /// Taps of cell `n` are `taps[start[n]..start[n + 1]]`, in camera then corner order.
    start: Vec<u32>,
    taps: Vec<Tap>,
    coverage: Vec<f32>,
    /// Cell-major accumulator `[cells, C]`, transposed into the head's `[C, cells]` at the end.
    acc: Vec<f32>,
}

impl ViewFusion {
    /// From the warp tables (`index`, `weight` `[n_cams, corners, cells]`, `coverage`
    /// `[cells]`), for top views of `rows_in` rows of `channels` floats.
    pub fn new(
        index: &[i64],
        weight: &[f32],
        coverage: &[f32],
        rows_in: usize,
        channels: usize,
    ) -> Result<ViewFusion, InferError> {
        let cells = coverage.len();
        if cells == 0 || index.len() != weight.len() || index.len() % cells != 0 {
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
                taps.push(Tap { row, weight: w });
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
            rows_in,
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

    /// Fuses the stacked top views `[rows_in, C]` into `bev` `[C, cells]` (channel-major, the
    /// head's `[1, C, rows, cols]`).
    pub fn run(&mut self, topviews: &[f32], bev: &mut [f32]) -> Result<(), InferError> {
        let (c, cells) = (self.channels, self.cells());
        if topviews.len() != self.rows_in * c {
            return Err(InferError::InputLength {
                input: "topviews",
                expected: self.rows_in * c,
                actual: topviews.len(),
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
                let r = tap.row as usize * c;
                for (a, v) in acc.iter_mut().zip(&topviews[r..r + c]) {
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
        let mut f = ViewFusion::new(&index, &weight, &coverage, 4, 2).unwrap();
        assert_eq!(f.taps(), 6);
        let mut bev = [0.0; 6];
        f.run(&tv, &mut bev).unwrap();
        // cell 0: 0.5*row0 + 0.5*row1 + 1.0*row2 = (1.5 + 3, 15 + 30) / 2
        // cell 1: 1.0*row1 + 0.25*row3 + 0.75*row3 = (2 + 4, 20 + 40)
        // cell 2: nothing
        assert_eq!(bev, [2.25, 6.0, 0.0, 22.5, 60.0, 0.0]);
    }

    #[test]
    fn bad_tables_and_buffers_are_errors() {
        assert!(ViewFusion::new(&[9], &[1.0], &[1.0], 4, 2).is_err());
        assert!(ViewFusion::new(&[0], &[1.0], &[0.0], 4, 2).is_err());
        let mut f = ViewFusion::new(&[0], &[1.0], &[1.0], 4, 2).unwrap();
        assert!(f.run(&[0.0; 7], &mut [0.0; 2]).is_err());
        assert!(f.run(&[0.0; 8], &mut [0.0; 3]).is_err());
    }
}
