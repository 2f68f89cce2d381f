//! Writing a dataset folder: shards in parallel, resumable, deterministic.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::error::DatasetError;
use super::index::{DatasetIndex, DatasetMeta, INDEX_FILE};
use super::layout::SampleLayout;
use super::sample::Sample;
use super::shard::{ShardRecord, sha256_hex, shard_bytes, shard_file_name, sidecar_file_name};

/// Makes sample `i` of a dataset. Implementations must make the content depend on `index` and
/// their own fixed configuration only (see [`sample_rng`]), never on threads or call order.
pub trait SampleSource: Sync {
    /// Tensor sizes of every sample.
    fn layout(&self) -> SampleLayout;
    /// Everything that fixes sample content, for the index and the resume check.
    fn meta(&self) -> &DatasetMeta;
    /// Makes one sample.
    fn make(&self, index: u64) -> Result<Sample, DatasetError>;
}

/// The RNG of sample `index`: ChaCha8 seeded with `seed`, on stream `index`. Streams are
/// independent, so sample content does not depend on which samples are made or in what order.
pub fn sample_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// How many samples, in shards of what size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WritePlan {
    /// Samples (true poses) in the dataset.
    pub count: u64,
    /// Samples per shard.
    pub shard_size: usize,
}

impl WritePlan {
    /// Checks the plan's numbers.
    pub fn validate(&self) -> Result<(), DatasetError> {
        if self.count == 0 {
            return Err(DatasetError::BadOption {
                field: "count",
                value: "0".into(),
                expected: ">= 1",
            });
        }
        if self.shard_size == 0 {
            return Err(DatasetError::BadOption {
                field: "shard_size",
                value: "0".into(),
                expected: ">= 1",
            });
        }
        Ok(())
    }

    /// The number of shards.
    pub fn shard_count(&self) -> usize {
        self.count.div_ceil(self.shard_size as u64) as usize
    }

    /// Global index of the first sample of shard `k` and its sample count.
    pub fn shard_span(&self, k: usize) -> (u64, usize) {
        let first = k as u64 * self.shard_size as u64;
        let n = (self.count - first).min(self.shard_size as u64) as usize;
        (first, n)
    }
}

/// Receives progress while a dataset is written (a progress bar, a log). Must be cheap: it is
/// called from the worker threads once per sample.
pub trait Progress: Sync {
    /// Called once with the total number of samples.
    fn begin(&self, _total: u64) {}
    /// `n` samples were found complete on disk and skipped.
    fn skipped(&self, _n: u64) {}
    /// One more sample was made.
    fn sample_done(&self) {}
}

/// A [`Progress`] that ignores everything.
pub struct NoProgress;
impl Progress for NoProgress {}

/// What [`write_dataset`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteReport {
    /// The index as written to `index.json`.
    pub index: DatasetIndex,
    /// Shards written in this run.
    pub written_shards: usize,
    /// Shards found complete and kept.
    pub skipped_shards: usize,
    /// Samples made in this run (those of the written shards).
    pub written_samples: u64,
}

/// Writes (or completes) a dataset in `out`: one safetensors file and one sidecar per shard,
/// then `index.json`. Shards whose sidecar matches the plan and the source's fingerprint, and
/// whose bytes still hash to the recorded SHA-256, are kept; any other shard is rewritten
/// through a temporary file and a rename, so a crash never leaves a half shard under its name.
pub fn write_dataset(
    source: &dyn SampleSource,
    plan: WritePlan,
    out: &Path,
    progress: &dyn Progress,
) -> Result<WriteReport, DatasetError> {
    plan.validate()?;
    fs::create_dir_all(out).map_err(|e| DatasetError::CreateDir {
        path: out.to_path_buf(),
        source: e,
    })?;
    if !out.is_dir() {
        return Err(DatasetError::CreateDir {
            path: out.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a directory"),
        });
    }
    let layout = source.layout();
    let fingerprint = source.meta().fingerprint();
    progress.begin(plan.count);
    let mut records = Vec::with_capacity(plan.shard_count());
    let (mut written, mut skipped, mut written_samples) = (0, 0, 0);
    for k in 0..plan.shard_count() {
        let (first, n) = plan.shard_span(k);
        if let Some(record) = complete_shard(out, k, first, n, &fingerprint) {
            log::info!("shard {} complete on disk, skipped", record.file);
            progress.skipped(n as u64);
            records.push(record);
            skipped += 1;
            continue;
        }
        let samples: Vec<Sample> = (first..first + n as u64)
            .into_par_iter()
            .map(|i| {
                let s = source.make(i);
                progress.sample_done();
                s
            })
            .collect::<Result<_, _>>()?;
        let file = shard_file_name(k);
        let path = out.join(&file);
        let bytes = shard_bytes(&layout, k, &samples, &path)?;
        write_atomic(&path, &bytes)?;
        let record = ShardRecord {
            shard: k,
            file,
            first_sample: first,
            samples: n,
            cue_pairs: samples.iter().map(Sample::cue_count).sum(),
            bytes: bytes.len() as u64,
            sha256: sha256_hex(&bytes),
            fingerprint: fingerprint.clone(),
        };
        let sidecar = serde_json::to_vec_pretty(&record).unwrap_or_default();
        write_atomic(&out.join(sidecar_file_name(k)), &sidecar)?;
        log::debug!(
            "shard {} written ({} samples, {} bytes)",
            record.file,
            n,
            record.bytes
        );
        records.push(record);
        written += 1;
        written_samples += n as u64;
    }
    let index = DatasetIndex::new(source.meta().clone(), plan.count, plan.shard_size, &records);
    let mut json = serde_json::to_vec_pretty(&index).unwrap_or_default();
    json.push(b'\n');
    write_atomic(&out.join(INDEX_FILE), &json)?;
    Ok(WriteReport {
        index,
        written_shards: written,
        skipped_shards: skipped,
        written_samples,
    })
}

/// The record of shard `k` if it is complete and belongs to this plan and fingerprint.
fn complete_shard(
    out: &Path,
    k: usize,
    first: u64,
    n: usize,
    fingerprint: &str,
) -> Option<ShardRecord> {
    let sidecar = out.join(sidecar_file_name(k));
    let text = fs::read(&sidecar).ok()?;
    let record: ShardRecord = match serde_json::from_slice(&text) {
        Ok(r) => r,
        Err(e) => {
            log::warn!(
                "{}: unreadable sidecar ({e}); the shard will be rewritten",
                sidecar.display()
            );
            return None;
        }
    };
    let matches = record.shard == k
        && record.file == shard_file_name(k)
        && record.first_sample == first
        && record.samples == n
        && record.fingerprint == fingerprint;
    if !matches {
        log::info!(
            "{}: made with other settings; the shard will be rewritten",
            sidecar.display()
        );
        return None;
    }
    let bytes = fs::read(out.join(&record.file)).ok()?;
    if bytes.len() as u64 != record.bytes || sha256_hex(&bytes) != record.sha256 {
        log::warn!(
            "{}: does not match its sidecar; it will be rewritten",
            record.file
        );
        return None;
    }
    Some(record)
}

/// Writes `bytes` to `path` through `path.tmp` and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let write = |p: &Path| -> std::io::Result<()> {
        let mut f = fs::File::create(p)?;
        f.write_all(bytes)?;
        f.sync_all()
    };
    write(&tmp).map_err(|e| DatasetError::Write {
        path: tmp.clone(),
        source: e,
    })?;
    fs::rename(&tmp, path).map_err(|e| DatasetError::Write {
        path: path.to_path_buf(),
        source: e,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::index::InputFile;
    use crate::trajectory::{Perturbation, Split};
    use rand::Rng;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A source whose content is a pure function of (seed, index), counting its calls.
    struct Fake {
        meta: DatasetMeta,
        calls: AtomicUsize,
    }

    impl Fake {
        fn new(seed: u64) -> Self {
            let file = InputFile {
                name: "m".into(),
                path: "m.osm".into(),
                sha256: "00".into(),
            };
            let layout = SampleLayout {
                n_cams: 1,
                image_h: 2,
                image_w: 2,
                perturbations: 2,
                bev_h: 2,
                bev_w: 1,
            };
            let meta = DatasetMeta {
                bevloc_version: "test".into(),
                seed,
                split: Split::All,
                map: file.clone(),
                rig: file,
                cameras: serde_json::Value::Null,
                preprocess: serde_json::Value::Null,
                bev_range: serde_json::Value::Null,
                bev_truth_classes: vec![],
                bev_truth_cell_m: 0.5,
                perturbation: Perturbation::PAPER,
                lateral_offset_m: 0.3,
                native: false,
                layout,
            };
            Fake {
                meta,
                calls: AtomicUsize::new(0),
            }
        }
    }

    impl SampleSource for Fake {
        fn layout(&self) -> SampleLayout {
            self.meta.layout
        }
        fn meta(&self) -> &DatasetMeta {
            &self.meta
        }
        fn make(&self, index: u64) -> Result<Sample, DatasetError> {
            self.calls.fetch_add(1, Ordering::Relaxed);
            let mut rng = sample_rng(self.meta.seed, index);
            let mut s = Sample::zeroed(&self.meta.layout, index);
            s.images.iter_mut().for_each(|p| *p = rng.random());
            s.has_cue = vec![rng.random_range(0..2), 1];
            if index == 99 {
                return Err(DatasetError::Sample {
                    index,
                    message: "pose off the map".into(),
                });
            }
            Ok(s)
        }
    }

    fn read_all(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut files: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    fs::read(&p).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    }

    #[test]
    fn content_does_not_depend_on_shard_size_and_resume_skips_complete_shards() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let src = Fake::new(42);
        let plan = WritePlan {
            count: 7,
            shard_size: 3,
        };
        let r = write_dataset(&src, plan, a.path(), &NoProgress).unwrap();
        assert_eq!((r.written_shards, r.skipped_shards), (3, 0));
        assert_eq!(
            r.index.shards.iter().map(|s| s.samples).collect::<Vec<_>>(),
            vec![3, 3, 1]
        );
        assert_eq!(r.index.pairs, 14);
        assert!(
            r.index.cue_pairs >= 7
                && (r.index.cue_fraction - r.index.cue_pairs as f64 / 14.0).abs() < 1e-12
        );
        let first = read_all(a.path());

        // Resume: nothing is remade, bytes are identical.
        let src2 = Fake::new(42);
        let r = write_dataset(&src2, plan, a.path(), &NoProgress).unwrap();
        assert_eq!(
            (
                r.written_shards,
                r.skipped_shards,
                src2.calls.load(Ordering::Relaxed)
            ),
            (0, 3, 0)
        );
        assert_eq!(read_all(a.path()), first);

        // A corrupted shard is rewritten, to the same bytes.
        fs::write(a.path().join(shard_file_name(1)), b"junk").unwrap();
        let r = write_dataset(&Fake::new(42), plan, a.path(), &NoProgress).unwrap();
        assert_eq!((r.written_shards, r.skipped_shards), (1, 2));
        assert_eq!(read_all(a.path()), first);

        // Another seed rewrites everything.
        let r = write_dataset(&Fake::new(43), plan, b.path(), &NoProgress).unwrap();
        assert_eq!(r.written_shards, 3);
        let r = write_dataset(&Fake::new(42), plan, b.path(), &NoProgress).unwrap();
        assert_eq!(r.written_shards, 3);
        assert_eq!(read_all(b.path()), first);

        // One shard of 7 holds the same samples as three shards.
        let c = tempfile::tempdir().unwrap();
        write_dataset(
            &Fake::new(42),
            WritePlan {
                count: 7,
                shard_size: 7,
            },
            c.path(),
            &NoProgress,
        )
        .unwrap();
        let one = fs::read(c.path().join(shard_file_name(0))).unwrap();
        let st = safetensors::SafeTensors::deserialize(&one).unwrap();
        let three = fs::read(a.path().join(shard_file_name(2))).unwrap();
        let st3 = safetensors::SafeTensors::deserialize(&three).unwrap();
        let img = |s: &safetensors::SafeTensors, i: usize| {
            s.tensor("images").unwrap().data()[i * 12..(i + 1) * 12].to_vec()
        };
        assert_eq!(img(&st, 6), img(&st3, 0));
    }

    #[test]
    fn unwritable_output_folder_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain");
        fs::write(&file, b"x").unwrap();
        let out = file.join("data");
        let err = write_dataset(
            &Fake::new(1),
            WritePlan {
                count: 1,
                shard_size: 1,
            },
            &out,
            &NoProgress,
        )
        .unwrap_err();
        assert!(matches!(err, DatasetError::CreateDir { .. }));
        assert!(
            err.to_string().contains(&out.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn a_failing_sample_stops_the_run_with_its_index() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_dataset(
            &Fake::new(1),
            WritePlan {
                count: 120,
                shard_size: 50,
            },
            dir.path(),
            &NoProgress,
        )
        .unwrap_err();
        assert!(err.to_string().contains("sample 99"), "{err}");
        // The two shards before the failure are complete and would be kept.
        assert!(dir.path().join(sidecar_file_name(0)).exists());
        assert!(!dir.path().join(sidecar_file_name(1)).exists());
        assert!(
            WritePlan {
                count: 0,
                shard_size: 1
            }
            .validate()
            .is_err()
        );
    }
}
