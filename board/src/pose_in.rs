//! The initial pose of each frame set: the source's own, a fixed one, a file of stamped poses,
//! or a UDP stream from the car's GNSS/odometry fusion. A pose that is too old is reported
//! stale, never extrapolated or invented: the set is then reported, not localized.

use std::net::UdpSocket;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use bevloc_capture::{FrameSet, Pose2};
use serde::Deserialize;

use crate::clock::Clock;
use crate::inputs::BadInput;
use crate::profile::InitialPoseProfile;

/// One pose message: a JSON line of the file, or one UDP datagram.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseMsg {
    /// When the pose was valid, nanoseconds on the cameras' clock (needed in a file).
    #[serde(default)]
    pub stamp_ns: Option<u64>,
    pub x: f64,
    pub y: f64,
    pub yaw_deg: f64,
}

impl PoseMsg {
    /// The pose in radians, if every component is finite.
    fn pose(&self) -> Option<Pose2> {
        let p = Pose2::new(self.x, self.y, self.yaw_deg.to_radians());
        p.is_finite().then_some(p)
    }
}

/// Why a pose message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseRejected {
    /// Not a JSON pose object (syntax, a missing or unknown key, a wrong type).
    #[error("{0}")]
    Syntax(String),
    /// x, y or yaw_deg is not finite.
    #[error("x, y and yaw_deg must be finite")]
    NotFinite,
}

/// Decodes one pose message (a UDP datagram, or a line of a pose file): its stamp, if it has
/// one, and the pose in radians; never a pose with a non-finite component.
pub fn decode_pose_message(bytes: &[u8]) -> Result<(Option<u64>, Pose2), PoseRejected> {
    let msg: PoseMsg =
        serde_json::from_slice(bytes).map_err(|e| PoseRejected::Syntax(e.to_string()))?;
    let pose = msg.pose().ok_or(PoseRejected::NotFinite)?;
    Ok((msg.stamp_ns, pose))
}

/// The profile's `max_age_ms` as a time; `check_values` has bounded it, this refuses a
/// profile built without that check.
fn max_age(profile: &InitialPoseProfile) -> Result<Duration, BadInput> {
    profile.max_age().ok_or_else(|| {
        BadInput("initial_pose.max_age_ms: not a time (checked profiles never get here)".into())
    })
}

/// What a set gets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Initial {
    /// `world_from_vehicle` in the map frame.
    Pose(Pose2),
    /// The newest pose is older than the profile's `max_age_ms`.
    Stale { age_ms: f64 },
    /// No pose yet (nothing received, or the file starts after this set).
    Missing,
}

/// Largest UDP datagram read; a pose message is well under 200 bytes.
const DATAGRAM: usize = 1024;

/// The initial-pose provider of a run.
pub enum InitialPoses {
    Source,
    Fixed(Pose2),
    File {
        /// (stamp ns, pose) in stamp order.
        poses: Vec<(u64, Pose2)>,
        max_age_ns: u64,
    },
    Udp {
        socket: UdpSocket,
        /// The newest pose and when it arrived (on the loop's clock).
        latest: Option<(Pose2, Duration)>,
        max_age: Duration,
        buf: Box<[u8; DATAGRAM]>,
        /// Datagrams that were not a pose message.
        rejected: u64,
    },
}

impl InitialPoses {
    /// Opens the provider: reads and checks the file, or binds the socket (non-blocking).
    pub fn open(profile: &InitialPoseProfile) -> anyhow::Result<InitialPoses> {
        Ok(match profile {
            InitialPoseProfile::Source => InitialPoses::Source,
            InitialPoseProfile::Fixed { x, y, yaw_deg } => {
                InitialPoses::Fixed(Pose2::new(*x, *y, yaw_deg.to_radians()))
            }
            InitialPoseProfile::File { path, .. } => InitialPoses::File {
                poses: read_pose_file(path)?,
                max_age_ns: max_age(profile)?.as_nanos() as u64,
            },
            InitialPoseProfile::Udp { bind, .. } => {
                let socket = UdpSocket::bind(bind)
                    .map_err(|e| BadInput(format!("initial_pose.bind: cannot bind {bind}: {e}")))?;
                socket
                    .set_nonblocking(true)
                    .context("initial pose socket: non-blocking")?;
                log::info!("initial poses from udp {bind}");
                InitialPoses::Udp {
                    socket,
                    latest: None,
                    max_age: max_age(profile)?,
                    buf: Box::new([0; DATAGRAM]),
                    rejected: 0,
                }
            }
        })
    }

    /// The initial pose for `set`.
    pub fn for_set(&mut self, set: &FrameSet, clock: &dyn Clock) -> Initial {
        match self {
            InitialPoses::Source => set.initial.map_or(Initial::Missing, Initial::Pose),
            InitialPoses::Fixed(p) => Initial::Pose(*p),
            InitialPoses::File { poses, max_age_ns } => {
                let n = poses.partition_point(|(s, _)| *s <= set.stamp_ns);
                match n.checked_sub(1).map(|i| poses[i]) {
                    None => Initial::Missing,
                    Some((s, p)) if set.stamp_ns - s <= *max_age_ns => Initial::Pose(p),
                    Some((s, _)) => Initial::Stale {
                        age_ms: (set.stamp_ns - s) as f64 / 1e6,
                    },
                }
            }
            InitialPoses::Udp {
                socket,
                latest,
                max_age,
                buf,
                rejected,
            } => {
                drain(socket, latest, &mut buf[..], rejected, clock);
                match *latest {
                    None => Initial::Missing,
                    Some((p, at)) => {
                        let age = clock.now().saturating_sub(at);
                        if age <= *max_age {
                            Initial::Pose(p)
                        } else {
                            Initial::Stale {
                                age_ms: age.as_secs_f64() * 1e3,
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Reads every datagram waiting on the socket; the newest valid pose wins. Staleness is by
/// arrival time: the sender's clock need not be the cameras'.
fn drain(
    socket: &UdpSocket,
    latest: &mut Option<(Pose2, Duration)>,
    buf: &mut [u8],
    rejected: &mut u64,
    clock: &dyn Clock,
) {
    loop {
        match socket.recv_from(buf) {
            Ok((n, from)) => match decode_pose_message(&buf[..n]) {
                Ok((_, pose)) => *latest = Some((pose, clock.now())),
                Err(why) => {
                    *rejected += 1;
                    log::warn!("initial pose from {from}: {why}, ignored ({rejected} so far)");
                }
            },
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return,
            Err(e) => {
                log::warn!("initial pose socket: {e}");
                return;
            }
        }
    }
}

/// Reads a JSON-lines pose file; every line must be a finite, stamped pose, in stamp order.
fn read_pose_file(path: &Path) -> anyhow::Result<Vec<(u64, Pose2)>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    let mut poses = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let at = |why: String| BadInput(format!("{} line {}: {why}", path.display(), i + 1));
        let (stamp, pose) = decode_pose_message(line.as_bytes()).map_err(|e| at(e.to_string()))?;
        let stamp = stamp.ok_or_else(|| at("no stamp_ns".into()))?;
        if poses.last().is_some_and(|(s, _)| *s > stamp) {
            return Err(at(format!("stamp_ns {stamp} is before the line above's")).into());
        }
        poses.push((stamp, pose));
    }
    if poses.is_empty() {
        return Err(BadInput(format!("{}: no pose in the file", path.display())).into());
    }
    Ok(poses)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use bevloc_capture::{PixelFormat, StreamSpec};

    fn set_at(stamp_ns: u64) -> FrameSet {
        let spec = StreamSpec {
            camera: "CAM".into(),
            width: 2,
            height: 2,
            format: PixelFormat::Rgb24,
        };
        let mut set = FrameSet::new(&[spec]).unwrap();
        set.stamp_ns = stamp_ns;
        set
    }

    #[test]
    fn a_file_gives_the_newest_pose_before_the_set_and_flags_old_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses.jsonl");
        std::fs::write(
            &path,
            "{\"stamp_ns\": 100000000, \"x\": 1, \"y\": 2, \"yaw_deg\": 90}\n\
             {\"stamp_ns\": 200000000, \"x\": 3, \"y\": 4, \"yaw_deg\": 0}\n",
        )
        .unwrap();
        let clock = ManualClock::default();
        let mut p = InitialPoses::open(&InitialPoseProfile::File {
            path: path.clone(),
            max_age_ms: 50.0,
        })
        .unwrap();
        assert_eq!(p.for_set(&set_at(50_000_000), &clock), Initial::Missing);
        let Initial::Pose(a) = p.for_set(&set_at(120_000_000), &clock) else {
            panic!()
        };
        assert!((a.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && a.x_m == 1.0);
        assert_eq!(
            p.for_set(&set_at(200_000_000), &clock),
            Initial::Pose(Pose2::new(3.0, 4.0, 0.0))
        );
        assert_eq!(
            p.for_set(&set_at(300_000_000), &clock),
            Initial::Stale { age_ms: 100.0 }
        );
    }

    #[test]
    fn a_bad_pose_file_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses.jsonl");
        for (body, want) in [
            (
                "{\"stamp_ns\": 2, \"x\": 1, \"y\": 2, \"yaw_deg\": 0}\n{\"stamp_ns\": 1, \"x\": 1, \"y\": 2, \"yaw_deg\": 0}",
                "line 2: stamp_ns 1",
            ),
            (
                "{\"x\": 1, \"y\": 2, \"yaw_deg\": 0}",
                "line 1: no stamp_ns",
            ),
            (
                "{\"stamp_ns\": 1, \"x\": 1, \"y\": 2}",
                "line 1: missing field `yaw_deg`",
            ),
            ("", "no pose"),
        ] {
            std::fs::write(&path, body).unwrap();
            let e = InitialPoses::open(&InitialPoseProfile::File {
                path: path.clone(),
                max_age_ms: 50.0,
            })
            .err()
            .unwrap()
            .to_string();
            assert!(e.contains(want), "{e}");
        }
    }

    #[test]
    fn a_pose_message_is_finite_or_refused_with_its_reason() {
        let (stamp, pose) =
            decode_pose_message(br#"{"stamp_ns": 5, "x": 1.0, "y": -2.0, "yaw_deg": 90.0}"#)
                .unwrap();
        assert_eq!(stamp, Some(5));
        assert!((pose.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // JSON has no NaN or infinity: a number past f64 is a syntax error, and the check
        // behind it is for the degrees-to-radians step and the record types.
        let nan = PoseMsg {
            stamp_ns: None,
            x: f64::NAN,
            y: 0.0,
            yaw_deg: 0.0,
        };
        assert_eq!(nan.pose(), None);
        for bad in [
            &b"{}"[..],
            b"",
            b"\xff\xfe",
            br#"{"x":1,"y":2,"yaw_deg":3,"z":4}"#,
            br#"{"x": 1e400, "y": 0, "yaw_deg": 0}"#,
            br#"{"x": NaN, "y": 0, "yaw_deg": 0}"#,
        ] {
            assert!(matches!(
                decode_pose_message(bad),
                Err(PoseRejected::Syntax(_))
            ));
        }
    }

    #[test]
    fn a_udp_stream_that_stops_goes_stale_and_bad_datagrams_are_ignored() {
        let clock = ManualClock::default();
        let mut p = InitialPoses::open(&InitialPoseProfile::Udp {
            bind: "127.0.0.1:0".parse().unwrap(),
            max_age_ms: 100.0,
        })
        .unwrap();
        let InitialPoses::Udp { socket, .. } = &p else {
            panic!()
        };
        let to = socket.local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let set = set_at(0);
        assert_eq!(p.for_set(&set, &clock), Initial::Missing);
        tx.send_to(br#"{"x": 5, "y": 6, "yaw_deg": 0}"#, to)
            .unwrap();
        tx.send_to(b"not json", to).unwrap();
        tx.send_to(br#"{"x": 1e999, "y": 6, "yaw_deg": 0}"#, to)
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            p.for_set(&set, &clock),
            Initial::Pose(Pose2::new(5.0, 6.0, 0.0))
        );
        let InitialPoses::Udp { rejected, .. } = &p else {
            panic!()
        };
        assert_eq!(*rejected, 2);
        // Its age is on the loop's clock: fresh up to max_age_ms, stale after.
        clock.advance(Duration::from_millis(100));
        assert_eq!(
            p.for_set(&set, &clock),
            Initial::Pose(Pose2::new(5.0, 6.0, 0.0))
        );
        clock.advance(Duration::from_millis(50));
        assert_eq!(p.for_set(&set, &clock), Initial::Stale { age_ms: 150.0 });
    }
}
