//! Writing a dataset folder: shards in parallel, resumable, deterministic.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::error::DatasetError;
use super::index::{DatasetIndex, DatasetMeta, INDEX_FILE, RunFigures, StageSeconds};
use super::layout::SampleLayout;
use super::sample::{Sample, StageTimes};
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
    /// Shards found on disk but not kept, each with the file and why (missing, truncated,
    /// altered, made with other settings): they were rewritten.
    pub redone: Vec<String>,
}

/// Process CPU time so far (user + system, all threads), seconds, from `/proc/self/stat`;
/// `None` where that file is not there or not as expected.
pub fn process_cpu_s() -> Option<f64> {
    let stat = fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) may hold spaces; the fields after its ')' are plain.
    let rest = stat.get(stat.rfind(')')? + 1..)?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the whole line, 12 and 13 after the name, in
    // clock ticks of USER_HZ, which Linux fixes at 100 on every architecture it runs on.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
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
    let codec = source.meta().images;
    let fingerprint = source.meta().fingerprint();
    let (wall, cpu0) = (Instant::now(), process_cpu_s());
    let mut stages = StageTimes::default();
    progress.begin(plan.count);
    let mut records = Vec::with_capacity(plan.shard_count());
    let (mut written, mut skipped, mut written_samples) = (0, 0, 0);
    let mut redone = Vec::new();
    for k in 0..plan.shard_count() {
        let (first, n) = plan.shard_span(k);
        match complete_shard(out, k, first, n, &fingerprint)? {
            ShardState::Complete(record) => {
                log::info!("shard {} complete on disk, skipped", record.file);
                progress.skipped(n as u64);
                records.push(record);
                skipped += 1;
                continue;
            }
            ShardState::Absent => {}
            ShardState::Redo(why) => {
                log::warn!("{why}; it will be rewritten");
                redone.push(why);
            }
        }
        let samples: Vec<Sample> = (first..first + n as u64)
            .into_par_iter()
            .map(|i| {
                let s = source.make(i);
                progress.sample_done();
                s
            })
            .collect::<Result<_, _>>()?;
        samples.iter().for_each(|s| stages.add(&s.timing));
        let file = shard_file_name(k);
        let path = out.join(&file);
        let bytes = shard_bytes(&layout, codec, k, &samples, &path)?;
        write_atomic(&path, &bytes)?;
        let record = ShardRecord {
            shard: k,
            file,
            first_sample: first,
            samples: n,
            cue_pairs: samples.iter().map(Sample::cue_count).sum(),
            cue_samples: samples.iter().filter(|s| s.has_cue_true != 0).count(),
            margin_truncated: samples.iter().filter(|s| s.margin_map.truncated).count(),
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
    let wall_s = wall.elapsed().as_secs_f64();
    let cpu_s = cpu0.zip(process_cpu_s()).map(|(a, b)| b - a);
    let per = |v: f64| {
        if written_samples > 0 {
            v / written_samples as f64
        } else {
            0.0
        }
    };
    let total_bytes: u64 = records.iter().map(|r| r.bytes).sum();
    let run = RunFigures {
        threads: rayon::current_num_threads(),
        samples_made: written_samples,
        wall_s,
        samples_per_s: if written_samples > 0 {
            written_samples as f64 / wall_s
        } else {
            0.0
        },
        cpu_s,
        cpu_s_per_sample: cpu_s.filter(|_| written_samples > 0).map(per),
        stage_s_per_sample: StageSeconds {
            render: per(stages.render_s),
            images: per(stages.images_s),
            bev_truth: per(stages.bev_truth_s),
            margin_map: per(stages.margin_map_s),
            perturbations: per(stages.perturbations_s),
        },
        bytes_per_sample: total_bytes as f64 / plan.count as f64,
    };
    let index = DatasetIndex::new(
        source.meta().clone(),
        plan.count,
        plan.shard_size,
        &records,
        run,
    );
    let mut json = serde_json::to_vec_pretty(&index).unwrap_or_default();
    json.push(b'\n');
    write_atomic(&out.join(INDEX_FILE), &json)?;
    Ok(WriteReport {
        index,
        written_shards: written,
        skipped_shards: skipped,
        written_samples,
        redone,
    })
}

/// What a resumed run finds of shard `k`.
enum ShardState {
    /// Complete and made with this plan and fingerprint: kept.
    Complete(ShardRecord),
    /// No sidecar: never finished (or never started); made without comment.
    Absent,
    /// A sidecar, but the shard cannot be kept; the message names the file and says why.
    Redo(String),
}

/// The state of shard `k` on disk. An I/O error other than a missing file (a shard that
/// cannot be read) is an error naming the file, not a silent rewrite.
fn complete_shard(
    out: &Path,
    k: usize,
    first: u64,
    n: usize,
    fingerprint: &str,
) -> Result<ShardState, DatasetError> {
    let sidecar = out.join(sidecar_file_name(k));
    let text = match fs::read(&sidecar) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(ShardState::Absent),
        Err(e) => {
            return Err(DatasetError::Read {
                path: sidecar,
                source: e,
            });
        }
    };
    let record: ShardRecord = match serde_json::from_slice(&text) {
        Ok(r) => r,
        Err(e) => {
            return Ok(ShardState::Redo(format!(
                "{}: unreadable sidecar ({e})",
                sidecar.display()
            )));
        }
    };
    let matches = record.shard == k
        && record.file == shard_file_name(k)
        && record.first_sample == first
        && record.samples == n
        && record.fingerprint == fingerprint;
    if !matches {
        return Ok(ShardState::Redo(format!(
            "{}: made with other settings or another plan",
            sidecar.display()
        )));
    }
    let path = out.join(&record.file);
    let bytes = match fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(ShardState::Redo(format!(
                "{}: missing (its sidecar {} says it was complete)",
                path.display(),
                sidecar_file_name(k)
            )));
        }
        Err(e) => return Err(DatasetError::Read { path, source: e }),
    };
    if bytes.len() as u64 != record.bytes {
        return Ok(ShardState::Redo(format!(
            "{}: {} bytes, its sidecar says {} (truncated or overwritten)",
            path.display(),
            bytes.len(),
            record.bytes
        )));
    }
    if sha256_hex(&bytes) != record.sha256 {
        return Ok(ShardState::Redo(format!(
            "{}: SHA-256 differs from its sidecar's (altered)",
            path.display()
        )));
    }
    Ok(ShardState::Complete(record))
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
    use crate::dataset::images::ImageCodec;
    use crate::dataset::index::{InputFile, MirrorCheck};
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
                margin_range: serde_json::Value::Null,
                lm_classes: vec![],
                lm_shapes: vec![],
                lm_dashes: vec![],
                images: ImageCodec::Png,
                mirror: MirrorCheck {
                    allowed: false,
                    pairs: vec![],
                    reason: "test".into(),
                    tol_px: 1.0,
                    tol_m: 0.0,
                    tol_rad: 0.0,
                },
                lateral_offset_m: 0.3,
                native: false,
                layout,
                places: None,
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
            s.images = vec![(0..12).map(|_| rng.random()).collect()];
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

    /// Every file of the folder by name; `index.json` without its run figures (timings).
    fn read_all(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut files: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                let mut bytes = fs::read(&p).unwrap();
                if name == INDEX_FILE {
                    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                    v.as_object_mut().unwrap().remove("run");
                    bytes = serde_json::to_vec(&v).unwrap();
                }
                (name, bytes)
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
        assert!(
            r.redone[0].contains("shard-00001.safetensors"),
            "{:?}",
            r.redone
        );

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
            s.tensor("images_png").unwrap().data()[i * 12..(i + 1) * 12].to_vec()
        };
        assert_eq!(img(&st, 6), img(&st3, 0));
    }

    #[test]
    fn a_deleted_or_truncated_shard_is_named_and_remade_to_the_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let plan = WritePlan {
            count: 7,
            shard_size: 3,
        };
        let r = write_dataset(&Fake::new(3), plan, dir.path(), &NoProgress).unwrap();
        assert!(r.index.run.samples_made == 7 && r.index.run.samples_per_s > 0.0);
        let first = read_all(dir.path());
        fs::remove_file(dir.path().join(shard_file_name(0))).unwrap();
        let two = dir.path().join(shard_file_name(2));
        let bytes = fs::read(&two).unwrap();
        fs::write(&two, &bytes[..bytes.len() - 5]).unwrap();
        // A half-written temporary file of an interrupted run is simply overwritten.
        fs::write(dir.path().join("shard-00001.safetensors.tmp"), b"half").unwrap();
        let src = Fake::new(3);
        let r = write_dataset(&src, plan, dir.path(), &NoProgress).unwrap();
        assert_eq!((r.written_shards, r.skipped_shards), (2, 1));
        assert_eq!(src.calls.load(Ordering::Relaxed), 4);
        assert_eq!(r.redone.len(), 2, "{:?}", r.redone);
        assert!(
            r.redone[0].contains("shard-00000.safetensors") && r.redone[0].contains("missing"),
            "{}",
            r.redone[0]
        );
        assert!(
            r.redone[1].contains("shard-00002.safetensors") && r.redone[1].contains("truncated"),
            "{}",
            r.redone[1]
        );
        fs::remove_file(dir.path().join("shard-00001.safetensors.tmp")).unwrap();
        assert_eq!(read_all(dir.path()), first);
    }

    #[test]
    fn an_unreadable_shard_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let plan = WritePlan {
            count: 2,
            shard_size: 2,
        };
        write_dataset(&Fake::new(3), plan, dir.path(), &NoProgress).unwrap();
        // A folder where the shard should be: not missing, not a file, cannot be read.
        let shard = dir.path().join(shard_file_name(0));
        fs::remove_file(&shard).unwrap();
        fs::create_dir(&shard).unwrap();
        let err = write_dataset(&Fake::new(3), plan, dir.path(), &NoProgress).unwrap_err();
        assert!(matches!(err, DatasetError::Read { .. }), "{err}");
        assert!(err.to_string().contains("shard-00000.safetensors"), "{err}");
    }

    #[test]
    fn process_cpu_time_is_read_and_grows() {
        let Some(a) = process_cpu_s() else {
            assert!(!Path::new("/proc/self/stat").exists());
            return;
        };
        let mut x = 0u64;
        let t = Instant::now();
        while t.elapsed().as_millis() < 100 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        assert!(process_cpu_s().unwrap() >= a + 0.01);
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
