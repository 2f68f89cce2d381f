//! Recorded frame sets in a folder: `replay.json` and one file of raw bytes per frame.
//!
//! ```text
//! replay.json   {"format": "bevloc-replay", "version": 1, "streams": [StreamSpec, ...],
//!                "sets": [{"stamp_ns", "initial": [x, y, yaw] | null, "truth": ... | null,
//!                          "frames": [{"file", "stamp_ns"}, ...]}, ...]}
//! 000000_CAM_FRONT.rgb24 ...   the frame's bytes as the camera gave them (RGB24 or YUYV raw,
//!                               MJPEG one JPEG)
//! ```
//! Poses are (x m, y m, yaw rad) in the map frame. Reading checks each camera's stamps advance
//! (a replay with a repeated or out-of-order stamp is an error naming the camera and set).

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::CaptureError;
use crate::frame::{FrameSet, Pose2, StreamSpec};
use crate::source::FrameSource;
use crate::sync::Synchronizer;

pub const INDEX_FILE: &str = "replay.json";
const FORMAT: &str = "bevloc-replay";
const VERSION: u32 = 1;

/// One frame of a recorded set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedFrame {
    pub file: String,
    pub stamp_ns: u64,
}

/// One recorded set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedSet {
    pub stamp_ns: u64,
    /// `world_from_vehicle` as `[x m, y m, yaw rad]`: the file keeps the array form.
    pub initial: Option<[f64; 3]>,
    pub truth: Option<[f64; 3]>,
    pub frames: Vec<RecordedFrame>,
}

/// `replay.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayIndex {
    pub format: String,
    pub version: u32,
    pub streams: Vec<StreamSpec>,
    pub sets: Vec<RecordedSet>,
}

fn replay_err(path: &Path, reason: impl Into<String>) -> CaptureError {
    CaptureError::Replay {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Plays a replay folder back, set by set.
pub struct ReplaySource {
    dir: PathBuf,
    index: ReplayIndex,
    next: usize,
    sync: Synchronizer,
}

impl ReplaySource {
    /// Opens `dir/replay.json` and checks it (format, version, one frame per stream per set).
    pub fn open(dir: &Path) -> Result<ReplaySource, CaptureError> {
        let path = dir.join(INDEX_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| replay_err(&path, e.to_string()))?;
        let index: ReplayIndex =
            serde_json::from_str(&text).map_err(|e| replay_err(&path, e.to_string()))?;
        if index.format != FORMAT || index.version != VERSION {
            return Err(replay_err(
                &path,
                format!(
                    "format {:?} version {}, expected {FORMAT:?} version {VERSION}",
                    index.format, index.version
                ),
            ));
        }
        for s in &index.streams {
            s.validate()?;
        }
        for (i, set) in index.sets.iter().enumerate() {
            // A frame is a file of this folder: a name with a separator, `..` or an absolute
            // path would let an index read any file on the ECU.
            if let Some((c, f)) = set
                .frames
                .iter()
                .enumerate()
                .find(|(_, f)| !is_plain_file_name(&f.file))
            {
                return Err(replay_err(
                    &path,
                    format!(
                        "sets[{i}].frames[{c}].file {:?} is not a file name in the replay folder",
                        f.file
                    ),
                ));
            }
            if set.frames.len() != index.streams.len() {
                return Err(replay_err(
                    &path,
                    format!(
                        "sets[{i}]: {} frames for {} streams",
                        set.frames.len(),
                        index.streams.len()
                    ),
                ));
            }
        }
        Ok(ReplaySource {
            dir: dir.to_path_buf(),
            index,
            next: 0,
            sync: Synchronizer::new(u64::MAX),
        })
    }

    /// The number of recorded sets.
    pub fn len(&self) -> usize {
        self.index.sets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.sets.is_empty()
    }
}

/// One path component naming a file: not empty, no separator, not `.` or `..`.
fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty() && name != "." && name != ".." && !name.contains(['/', '\\', '\0'])
}

impl FrameSource for ReplaySource {
    fn streams(&self) -> &[StreamSpec] {
        &self.index.streams
    }

    fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError> {
        let Some(rec) = self.index.sets.get(self.next) else {
            return Ok(false);
        };
        let i = self.next;
        self.next += 1;
        set.reset();
        if set.slots.len() != rec.frames.len() {
            return Err(CaptureError::CameraCount {
                what: format!("replay set {i}"),
                expected: set.slots.len(),
                actual: rec.frames.len(),
            });
        }
        for (c, (slot, frame)) in set.slots.iter_mut().zip(&rec.frames).enumerate() {
            let path = self.dir.join(&frame.file);
            self.sync.accept(c, &slot.spec.camera, frame.stamp_ns)?;
            let mut f = match File::open(&path) {
                Ok(f) => f,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    // A camera missing from the recording: the set is degraded, not dropped.
                    log::warn!(
                        "replay set {i}: {} missing ({})",
                        slot.spec.camera,
                        path.display()
                    );
                    continue;
                }
                Err(e) => return Err(replay_err(&path, e.to_string())),
            };
            let len = read_into(&mut f, slot.buffer_mut()).map_err(|e| replay_err(&path, e))?;
            slot.commit(len, frame.stamp_ns, i as u64)?;
        }
        set.stamp_ns = rec.stamp_ns;
        set.initial = rec.initial.map(Pose2::from_array);
        set.truth = rec.truth.map(Pose2::from_array);
        Ok(true)
    }
}

/// Reads a whole file into `buf`; a file longer than the buffer is an error.
fn read_into(f: &mut File, buf: &mut [u8]) -> Result<usize, String> {
    let mut n = 0;
    loop {
        if n == buf.len() {
            let mut probe = [0u8; 1];
            return match f.read(&mut probe) {
                Ok(0) => Ok(n),
                Ok(_) => Err(format!(
                    "frame file is longer than the {} bytes a frame may take",
                    buf.len()
                )),
                Err(e) => Err(e.to_string()),
            };
        }
        match f.read(&mut buf[n..]) {
            Ok(0) => return Ok(n),
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.to_string()),
        }
    }
}

/// Writes a replay folder set by set; [`ReplayWriter::finish`] writes the index.
pub struct ReplayWriter {
    dir: PathBuf,
    index: ReplayIndex,
}

impl ReplayWriter {
    pub fn create(dir: &Path, streams: &[StreamSpec]) -> Result<ReplayWriter, CaptureError> {
        std::fs::create_dir_all(dir).map_err(|e| replay_err(dir, e.to_string()))?;
        Ok(ReplayWriter {
            dir: dir.to_path_buf(),
            index: ReplayIndex {
                format: FORMAT.into(),
                version: VERSION,
                streams: streams.to_vec(),
                sets: Vec::new(),
            },
        })
    }

    /// Appends the present frames of `set`.
    pub fn push(&mut self, set: &FrameSet) -> Result<(), CaptureError> {
        let n = self.index.sets.len();
        let mut frames = Vec::new();
        for slot in &set.slots {
            let file = format!("{n:06}_{}.{}", slot.spec.camera, slot.spec.format.key());
            if slot.present {
                let path = self.dir.join(&file);
                std::fs::write(&path, slot.bytes())
                    .map_err(|e| replay_err(&path, e.to_string()))?;
            }
            frames.push(RecordedFrame {
                file,
                stamp_ns: slot.stamp_ns,
            });
        }
        self.index.sets.push(RecordedSet {
            stamp_ns: set.stamp_ns,
            initial: set.initial.map(Pose2::to_array),
            truth: set.truth.map(Pose2::to_array),
            frames,
        });
        Ok(())
    }

    /// Writes `replay.json`.
    pub fn finish(self) -> Result<PathBuf, CaptureError> {
        let path = self.dir.join(INDEX_FILE);
        let text = serde_json::to_string_pretty(&self.index)
            .map_err(|e| replay_err(&path, e.to_string()))?;
        std::fs::write(&path, text).map_err(|e| replay_err(&path, e.to_string()))?;
        Ok(path)
    }
}
