//! The matching head's correlation in Rust: every (phase, yaw, shift) hypothesis scored as the
//! dot product of the rotated BEV features with the map features shifted, without the unfold.
//!
//! The exported head scores the hypotheses with a constant Gather that unfolds the map features
//! into every whole-cell shift, in chunks of BEV cells, and one MatMul per chunk
//! (`model/bevloc_model/network/matching.py`, `MatchingHead.scores`). In tract each MatMul
//! packs its unfolded operand again and keeps the pack between steps: 44 MB of the process's
//! memory, and the decoder's 22 ms on one core (board/README.md, "Memory against step time").
//! The unfold only re-reads the map features at shifted offsets, so here the shift is an offset
//! into the map's rows instead: for BEV row `r` and shift `s` the map row segment starts at
//! `start[r * S + s]`, and each segment is one contiguous dot product with the BEV row. The
//! values are the graph's (the same products, summed in another order: f32 rounding apart).
//!
//! [`CorrelationSpec::from_gather`] derives the offsets from the graph's own Gather indices and
//! refuses indices that are not one offset per shift plus one per cell, contiguous along each
//! BEV row; the bundle then keeps tract's decoder. No buffer is allocated after
//! [`Correlation::new`].

/// f32 lanes of one accumulator: two AVX2 registers, four NEON ones. The BEV rows are padded
/// with zeros to a multiple of it.
const LANES: usize = 16;

/// The shape of one correlation and where each shift reads the map.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationSpec {
    /// Sub-cell phases (P): one map per phase.
    pub phases: usize,
    /// Yaw hypotheses (K): one rotated BEV per yaw.
    pub yaws: usize,
    /// Feature channels (D) on both sides.
    pub channels: usize,
    /// Whole-cell shifts (S) of one phase.
    pub shifts: usize,
    /// BEV rows and columns (N = rows * cols cells).
    pub rows: usize,
    pub cols: usize,
    /// Cells of one channel of the widened map grid.
    pub map_cells: usize,
    /// BEV cells of each chunk, in the graph's chunk order (they tile `0..N`).
    pub chunk_cells: Vec<usize>,
    /// `[rows, S]`: the map cell that BEV cell `(r, 0)` meets under shift `s`; cell `(r, c)`
    /// meets the one `c` further on.
    start: Vec<usize>,
}

impl CorrelationSpec {
    /// From the graph's Gather indices, one list per chunk (`index[c][nn * S + s]`: the flat map
    /// cell of the chunk's cell `nn` under shift `s`, the exporter's n-major unfold). `Err`
    /// names what does not fit the shifted-row form.
    #[allow(clippy::too_many_arguments)]
    pub fn from_gather(
        phases: usize,
        yaws: usize,
        channels: usize,
        shifts: usize,
        rows: usize,
        cols: usize,
        map_cells: usize,
        index: &[Vec<i64>],
    ) -> Result<CorrelationSpec, String> {
        let n = rows * cols;
        if [phases, yaws, channels, shifts, rows, cols, map_cells].contains(&0) {
            return Err("an empty dimension".into());
        }
        let mut chunk_cells = Vec::with_capacity(index.len());
        let mut flat = Vec::with_capacity(n * shifts);
        for (c, idx) in index.iter().enumerate() {
            if idx.is_empty() || idx.len() % shifts != 0 {
                return Err(format!(
                    "chunk {c}: {} indices, not a multiple of {shifts} shifts",
                    idx.len()
                ));
            }
            chunk_cells.push(idx.len() / shifts);
            flat.extend_from_slice(idx);
        }
        if flat.len() != n * shifts {
            return Err(format!(
                "the chunks hold {} cells, the BEV grid {n}",
                flat.len() / shifts
            ));
        }
        if let Some(bad) = flat.iter().find(|&&i| i < 0 || i as usize >= map_cells) {
            return Err(format!("index {bad} outside the map's {map_cells} cells"));
        }
        let at = |cell: usize, s: usize| flat[cell * shifts + s] as usize;
        let mut start = Vec::with_capacity(rows * shifts);
        for r in 0..rows {
            for s in 0..shifts {
                let first = at(r * cols, s);
                for c in 0..cols {
                    if at(r * cols + c, s) != first + c {
                        return Err(format!(
                            "cell ({r}, {c}) under shift {s} is not {c} cells after cell ({r}, 0)"
                        ));
                    }
                }
                start.push(first);
            }
        }
        Ok(CorrelationSpec {
            phases,
            yaws,
            channels,
            shifts,
            rows,
            cols,
            map_cells,
            chunk_cells,
            start,
        })
    }

    /// Floats of chunk `c`'s input (`[1, 1, K, D * cells]`).
    pub fn chunk_len(&self, c: usize) -> usize {
        self.yaws * self.channels * self.chunk_cells[c]
    }

    /// Floats of the map features (`[P, D, map cells]`).
    pub fn map_len(&self) -> usize {
        self.phases * self.channels * self.map_cells
    }

    /// Floats of the scores (`[1, P, K, S]`).
    pub fn scores_len(&self) -> usize {
        self.phases * self.yaws * self.shifts
    }

    /// Multiply-adds of one run (without the padding).
    pub fn macs(&self) -> usize {
        self.scores_len() * self.channels * self.rows * self.cols
    }

    fn cols_padded(&self) -> usize {
        self.cols.div_ceil(LANES) * LANES
    }
}

/// One correlation's padded copies of its inputs and its accumulators.
#[derive(Debug, Clone)]
pub struct Correlation {
    spec: CorrelationSpec,
    /// `[K, D, rows, cols padded]`: the rotated BEV features, zero past `cols`.
    bev: Vec<f32>,
    /// `[P, D, map cells + cols padded]`: the map features, zero past each channel's cells, so
    /// a padded row segment never reads past its channel (what it reads there meets zeros).
    map: Vec<f32>,
    /// `[S, K, LANES]` partial sums of one phase.
    acc: Vec<f32>,
}

impl Correlation {
    pub fn new(spec: CorrelationSpec) -> Correlation {
        let cp = spec.cols_padded();
        Correlation {
            bev: vec![0.0; spec.yaws * spec.channels * spec.rows * cp],
            map: vec![0.0; spec.phases * spec.channels * (spec.map_cells + cp)],
            acc: vec![0.0; spec.shifts * spec.yaws * LANES],
            spec,
        }
    }

    pub fn spec(&self) -> &CorrelationSpec {
        &self.spec
    }

    /// `scores[(p * K + k) * S + s] = sum over d, n of chunks(k, d, n) * map(p, d, n + shift s)`,
    /// from the chunks of the rotated BEV features (`[1, 1, K, D * cells]` each, the graph's
    /// decoder inputs) and the map features `[P, D, map cells]`: [`set_chunk`] for each chunk,
    /// [`set_map`], then [`scores`] (what the engine does, with no slice list to allocate).
    ///
    /// [`set_chunk`]: Correlation::set_chunk
    /// [`set_map`]: Correlation::set_map
    /// [`scores`]: Correlation::scores
    pub fn run(
        &mut self,
        chunks: &[&[f32]],
        map: &[f32],
        scores: &mut [f32],
    ) -> Result<(), String> {
        if chunks.len() != self.spec.chunk_cells.len() {
            return Err(format!(
                "{} BEV chunks, expected {}",
                chunks.len(),
                self.spec.chunk_cells.len()
            ));
        }
        for (c, chunk) in chunks.iter().enumerate() {
            self.set_chunk(c, chunk)?;
        }
        self.set_map(map)?;
        self.scores(scores)
    }

    /// Copies chunk `c` of the rotated BEV features into the padded layout (the padding
    /// stays zero from `new`).
    pub fn set_chunk(&mut self, c: usize, chunk: &[f32]) -> Result<(), String> {
        let sp = &self.spec;
        let Some(&len) = sp.chunk_cells.get(c) else {
            return Err(format!("BEV chunk {c} of {}", sp.chunk_cells.len()));
        };
        if chunk.len() != sp.chunk_len(c) {
            return Err(format!(
                "BEV chunk {c} has {} values, expected {}",
                chunk.len(),
                sp.chunk_len(c)
            ));
        }
        let (cp, d) = (sp.cols_padded(), sp.channels);
        let n0: usize = sp.chunk_cells[..c].iter().sum();
        for k in 0..sp.yaws {
            for ch in 0..d {
                let src = &chunk[(k * d + ch) * len..][..len];
                for (nn, &v) in src.iter().enumerate() {
                    let (r, col) = ((n0 + nn) / sp.cols, (n0 + nn) % sp.cols);
                    self.bev[((k * d + ch) * sp.rows + r) * cp + col] = v;
                }
            }
        }
        Ok(())
    }

    /// Copies the map features `[P, D, map cells]` into the padded layout.
    pub fn set_map(&mut self, map: &[f32]) -> Result<(), String> {
        let sp = &self.spec;
        if map.len() != sp.map_len() {
            return Err(format!(
                "the map features have {} values, expected {}",
                map.len(),
                sp.map_len()
            ));
        }
        let stride = sp.map_cells + sp.cols_padded();
        for (pd, src) in map.chunks_exact(sp.map_cells).enumerate() {
            self.map[pd * stride..][..sp.map_cells].copy_from_slice(src);
        }
        Ok(())
    }

    /// The scores `[1, P, K, S]` of the chunks and map set last.
    pub fn scores(&mut self, scores: &mut [f32]) -> Result<(), String> {
        if scores.len() != self.spec.scores_len() {
            return Err(format!(
                "the scores have {} values, expected {}",
                scores.len(),
                self.spec.scores_len()
            ));
        }
        run_kernel(&self.spec, &self.bev, &self.map, &mut self.acc, scores);
        Ok(())
    }
}

/// The kernel for this CPU: on x86-64 with AVX2 and FMA where it has them, checked per call
/// (std caches the CPUID; an AVX-512F build of the same kernel was no faster on the AMD EPYC
/// with AVX-512 that measured it, and valgrind, which the instruction gate runs under, has no
/// AVX-512); fused multiply-adds on aarch64 (NEON has them); plain multiplies and adds
/// otherwise.
fn run_kernel(sp: &CorrelationSpec, bev: &[f32], map: &[f32], acc: &mut [f32], scores: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked just above), all this function needs.
            unsafe { kernel_avx2_fma(sp, bev, map, acc, scores) };
            return;
        }
        kernel::<false>(sp, bev, map, acc, scores);
    }
    #[cfg(target_arch = "aarch64")]
    kernel::<true>(sp, bev, map, acc, scores);
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    kernel::<false>(sp, bev, map, acc, scores);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel_avx2_fma(
    sp: &CorrelationSpec,
    bev: &[f32],
    map: &[f32],
    acc: &mut [f32],
    scores: &mut [f32],
) {
    kernel::<true>(sp, bev, map, acc, scores);
}

/// Phase by phase: for each channel and BEV row, each shift's map segment against each yaw's
/// BEV row, into one accumulator of `LANES` partial sums per (shift, yaw); the sums are
/// reduced once per phase. The BEV row of every yaw and the map rows one row of shifts reads
/// stay in L1 while all shifts and yaws use them.
#[inline(always)]
fn kernel<const FMA: bool>(
    sp: &CorrelationSpec,
    bev: &[f32],
    map: &[f32],
    acc: &mut [f32],
    scores: &mut [f32],
) {
    let (k_n, d_n, s_n, rows) = (sp.yaws, sp.channels, sp.shifts, sp.rows);
    let cp = sp.cols_padded();
    let stride = sp.map_cells + cp;
    for p in 0..sp.phases {
        acc.fill(0.0);
        for d in 0..d_n {
            let map_pd = &map[(p * d_n + d) * stride..][..stride];
            for r in 0..rows {
                let starts = &sp.start[r * s_n..][..s_n];
                for (s, &st) in starts.iter().enumerate() {
                    let seg = &map_pd[st..][..cp];
                    for k in 0..k_n {
                        let row = &bev[((k * d_n + d) * rows + r) * cp..][..cp];
                        let a: &mut [f32; LANES] = (&mut acc[(s * k_n + k) * LANES..][..LANES])
                            .try_into()
                            .expect("LANES floats");
                        for (x, y) in row.chunks_exact(LANES).zip(seg.chunks_exact(LANES)) {
                            for l in 0..LANES {
                                a[l] = if FMA {
                                    x[l].mul_add(y[l], a[l])
                                } else {
                                    x[l] * y[l] + a[l]
                                };
                            }
                        }
                    }
                }
            }
        }
        for s in 0..s_n {
            for k in 0..k_n {
                let lanes = &acc[(s * k_n + k) * LANES..][..LANES];
                scores[(p * k_n + k) * s_n + s] = lanes.iter().sum();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unfold as the exporter builds it (`unfold_index` in matching.py): BEV cell (r, c)
    /// under shift (i, j) reads map cell (r + sr - i, c + sc - j) of the widened grid.
    fn unfold(rows: usize, cols: usize, sr: usize, sc: usize) -> (Vec<i64>, usize, usize) {
        let cols_ext = cols + 2 * sc;
        let mut idx = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                for i in -(sr as i64)..=sr as i64 {
                    for j in -(sc as i64)..=sc as i64 {
                        let rr = r as i64 + sr as i64 - i;
                        let cc = c as i64 + sc as i64 - j;
                        idx.push(rr * cols_ext as i64 + cc);
                    }
                }
            }
        }
        let shifts = (2 * sr + 1) * (2 * sc + 1);
        (idx, shifts, (rows + 2 * sr) * cols_ext)
    }

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    /// The graph's computation, literally: per chunk, the gathered map times the chunk, summed
    /// over chunks in order.
    fn reference(
        sp: &CorrelationSpec,
        index: &[Vec<i64>],
        chunks: &[Vec<f32>],
        map: &[f32],
    ) -> Vec<f64> {
        let (k_n, d_n, s_n) = (sp.yaws, sp.channels, sp.shifts);
        let mut out = vec![0f64; sp.scores_len()];
        for (idx, chunk) in index.iter().zip(chunks) {
            let len = idx.len() / s_n;
            for p in 0..sp.phases {
                for k in 0..k_n {
                    for s in 0..s_n {
                        let mut sum = 0f64;
                        for d in 0..d_n {
                            for nn in 0..len {
                                let a = chunk[(k * d_n + d) * len + nn] as f64;
                                let m = map
                                    [(p * d_n + d) * sp.map_cells + idx[nn * s_n + s] as usize]
                                    as f64;
                                sum += a * m;
                            }
                        }
                        out[(p * k_n + k) * s_n + s] += sum;
                    }
                }
            }
        }
        out
    }

    fn split(idx: &[i64], shifts: usize, cells: &[usize]) -> Vec<Vec<i64>> {
        let mut out = Vec::new();
        let mut at = 0;
        for &n in cells {
            out.push(idx[at * shifts..(at + n) * shifts].to_vec());
            at += n;
        }
        out
    }

    #[test]
    fn matches_the_unfold_and_matmul_of_the_graph() {
        // Odd sizes: a row that is not a multiple of LANES, chunks that end mid-row.
        let (rows, cols, sr, sc, phases, yaws, d) = (7, 19, 2, 1, 3, 4, 5);
        let (idx, shifts, map_cells) = unfold(rows, cols, sr, sc);
        let cells = [40, 33, 60];
        assert_eq!(cells.iter().sum::<usize>(), rows * cols);
        let index = split(&idx, shifts, &cells);
        let sp =
            CorrelationSpec::from_gather(phases, yaws, d, shifts, rows, cols, map_cells, &index)
                .unwrap();
        let mut seed = 7;
        let chunks: Vec<Vec<f32>> = (0..cells.len())
            .map(|c| (0..sp.chunk_len(c)).map(|_| lcg(&mut seed)).collect())
            .collect();
        let map: Vec<f32> = (0..sp.map_len()).map(|_| lcg(&mut seed)).collect();
        let want = reference(&sp, &index, &chunks, &map);
        let mut corr = Correlation::new(sp.clone());
        let mut got = vec![0f32; sp.scores_len()];
        let refs: Vec<&[f32]> = chunks.iter().map(Vec::as_slice).collect();
        corr.run(&refs, &map, &mut got).unwrap();
        let worst = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (*g as f64 - w).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "worst |diff| {worst}");
        // A second run on the same buffers gives the same bits (nothing left over from the first).
        let mut again = vec![0f32; sp.scores_len()];
        corr.run(&refs, &map, &mut again).unwrap();
        assert_eq!(
            got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            again.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn refuses_indices_that_are_not_shifted_rows() {
        let (rows, cols, sr, sc) = (4, 6, 1, 1);
        let (mut idx, shifts, map_cells) = unfold(rows, cols, sr, sc);
        let ok =
            CorrelationSpec::from_gather(1, 1, 1, shifts, rows, cols, map_cells, &[idx.clone()]);
        assert!(ok.is_ok());
        idx[5 * shifts + 2] += 1;
        let err =
            CorrelationSpec::from_gather(1, 1, 1, shifts, rows, cols, map_cells, &[idx.clone()])
                .unwrap_err();
        assert!(err.contains("under shift 2"), "{err}");
        let err = CorrelationSpec::from_gather(
            1,
            1,
            1,
            shifts,
            rows,
            cols,
            map_cells,
            &[idx[..shifts].to_vec()],
        )
        .unwrap_err();
        assert!(err.contains("the BEV grid"), "{err}");
        idx[0] = map_cells as i64;
        let err = CorrelationSpec::from_gather(1, 1, 1, shifts, rows, cols, map_cells, &[idx])
            .unwrap_err();
        assert!(err.contains("outside"), "{err}");
    }

    #[test]
    fn refuses_inputs_of_the_wrong_size() {
        let (idx, shifts, map_cells) = unfold(3, 4, 1, 1);
        let sp = CorrelationSpec::from_gather(2, 2, 2, shifts, 3, 4, map_cells, &[idx]).unwrap();
        let mut corr = Correlation::new(sp.clone());
        let chunk = vec![0f32; sp.chunk_len(0)];
        let map = vec![0f32; sp.map_len()];
        let mut scores = vec![0f32; sp.scores_len()];
        assert!(
            corr.run(&[&chunk[1..]], &map, &mut scores)
                .unwrap_err()
                .contains("chunk 0")
        );
        assert!(
            corr.run(&[&chunk], &map[1..], &mut scores)
                .unwrap_err()
                .contains("map")
        );
        assert!(
            corr.run(&[&chunk, &chunk], &map, &mut scores)
                .unwrap_err()
                .contains("chunks")
        );
        assert!(
            corr.run(&[&chunk], &map, &mut scores[1..])
                .unwrap_err()
                .contains("scores")
        );
    }
}
