//! One loop for every use of the localizer. [`Pipeline::run`] takes each frame set from a
//! [`FrameSource`], its initial pose from an [`InitialPoseSource`], steps the localizers on it
//! and hands the estimates, or the [`Fault`] that stopped the set, to a [`PoseSink`]. What
//! differs between uses is the sink: `bevloc run` sends JSON/UDP records
//! ([`crate::run_loop`]), `bevloc-host demo` prints a table and draws overlays, `bevloc-host
//! eval` gathers statistics over several bundles stepped on the same sets.
//!
//! Every set reaches the sink exactly once, as a pose or as a fault, so no set is lost
//! silently; a sink that cannot go on (the demo at a failed step) returns an error and the
//! run ends with it.

use std::borrow::Cow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bevloc_capture::{CaptureError, FrameSet, FrameSource};
use bevloc_runtime::{Localizer, Pose2, PoseEstimate, StepError};

use crate::clock::{Clock, Pacer};
use crate::pose_in::{Initial, InitialPoses};
use crate::pose_out::Outcome;

/// Where a set's initial pose comes from: the profile's provider ([`InitialPoses`]: the
/// source's own pose, a fixed one, a file, UDP), read on the pipeline's clock.
pub trait InitialPoseSource {
    fn for_set(&mut self, set: &FrameSet, clock: &dyn Clock) -> Initial;
}

impl InitialPoseSource for InitialPoses {
    fn for_set(&mut self, set: &FrameSet, clock: &dyn Clock) -> Initial {
        InitialPoses::for_set(self, set, clock)
    }
}

/// Why a set was not localized. It owns the typed error, so a sink that stops at it keeps
/// the error's kind (and with it the exit code).
#[derive(Debug)]
pub enum Fault {
    /// The source could not deliver the set.
    Source(CaptureError),
    /// Localizer `localizer` (in the pipeline's order) refused or failed the step.
    Step { localizer: usize, error: StepError },
    /// The newest initial pose is too old.
    StaleInitial { age_ms: f64 },
    /// No initial pose for this set.
    NoInitial,
}

impl Fault {
    /// The record's outcome for this fault.
    pub fn outcome(&self) -> Outcome {
        match self {
            Fault::Source(_) | Fault::Step { .. } => Outcome::Error,
            Fault::StaleInitial { .. } => Outcome::StaleInitial,
            Fault::NoInitial => Outcome::NoInitial,
        }
    }

    /// How old the initial pose was, for a stale one.
    pub fn initial_age_ms(&self) -> Option<f64> {
        match self {
            Fault::StaleInitial { age_ms } => Some(*age_ms),
            _ => None,
        }
    }

    /// The record's `error` text.
    pub fn why(&self) -> Cow<'static, str> {
        match self {
            Fault::Source(e) => e.to_string().into(),
            Fault::Step { error, .. } => error.to_string().into(),
            Fault::StaleInitial { .. } => "initial pose older than initial_pose.max_age_ms".into(),
            Fault::NoInitial => "no initial pose for this set".into(),
        }
    }

    /// The fault as the error of a run that stops at it; `what` names the set ("frame 3").
    pub fn into_error(self, what: String) -> anyhow::Error {
        match self {
            Fault::Source(e) => anyhow::Error::new(e).context(what),
            Fault::Step { error, .. } => anyhow::Error::new(error).context(what),
            Fault::StaleInitial { age_ms } => {
                anyhow::anyhow!("{what}: initial pose is {age_ms:.0} ms old")
            }
            Fault::NoInitial => anyhow::anyhow!("{what}: no initial pose"),
        }
    }
}

/// What a run does with each set's outcome.
pub trait PoseSink {
    /// Set `index` (from 0) was localized from `initial`: one estimate per localizer, in the
    /// pipeline's order.
    fn pose(
        &mut self,
        index: u64,
        set: &FrameSet,
        initial: Pose2,
        estimates: &[PoseEstimate],
    ) -> anyhow::Result<()>;

    /// Set `index` was not localized. `set` holds what the source gave (its stamp at least).
    fn fault(&mut self, index: u64, set: &FrameSet, fault: Fault) -> anyhow::Result<()>;
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunEnd {
    /// Sets taken from the source (each reached the sink once).
    pub sets: u64,
    /// True when the stop flag ended it, false when the source did.
    pub stopped: bool,
    /// Sets that started a whole period late (paced runs only).
    pub overruns: u64,
}

/// The loop: localizers, the clock it paces and ages poses on, an optional period and an
/// optional stop flag (the ECU's SIGTERM/SIGINT).
pub struct Pipeline<'a> {
    localizers: &'a mut [Localizer],
    clock: &'a dyn Clock,
    pacer: Option<Pacer>,
    stop: Option<&'a AtomicBool>,
}

impl<'a> Pipeline<'a> {
    /// Steps every localizer in `localizers` on each set, flat out.
    pub fn new(localizers: &'a mut [Localizer], clock: &'a dyn Clock) -> Pipeline<'a> {
        Pipeline {
            localizers,
            clock,
            pacer: None,
            stop: None,
        }
    }

    /// Starts one set per `period` (none: as fast as the source gives them).
    pub fn paced(mut self, period: Option<Duration>) -> Pipeline<'a> {
        self.pacer = period.map(|p| Pacer::new(p, self.clock));
        self
    }

    /// Ends the run between sets once `flag` is set.
    pub fn stop_on(mut self, flag: &'a AtomicBool) -> Pipeline<'a> {
        self.stop = Some(flag);
        self
    }

    /// Runs until the source ends, the stop flag is set or the sink returns an error. The
    /// frame set and the estimates are allocated here, once, before the first set.
    pub fn run(
        &mut self,
        source: &mut dyn FrameSource,
        poses: &mut dyn InitialPoseSource,
        sink: &mut dyn PoseSink,
    ) -> anyhow::Result<RunEnd> {
        let mut set = FrameSet::new(source.streams())?;
        let mut estimates: Vec<PoseEstimate> = Vec::with_capacity(self.localizers.len());
        let mut index = 0u64;
        let stopped = |s: &Option<&AtomicBool>| s.is_some_and(|f| f.load(Ordering::Relaxed));
        while !stopped(&self.stop) {
            if let Some(pacer) = &mut self.pacer {
                pacer.wait(self.clock);
            }
            match source.next_set(&mut set) {
                Ok(false) => break,
                Err(e) => sink.fault(index, &set, Fault::Source(e))?,
                Ok(true) => match poses.for_set(&set, self.clock) {
                    Initial::Pose(initial) => match self.step_all(&set, initial, &mut estimates) {
                        Ok(()) => sink.pose(index, &set, initial, &estimates)?,
                        Err(fault) => sink.fault(index, &set, fault)?,
                    },
                    Initial::Stale { age_ms } => {
                        sink.fault(index, &set, Fault::StaleInitial { age_ms })?
                    }
                    Initial::Missing => sink.fault(index, &set, Fault::NoInitial)?,
                },
            }
            index += 1;
        }
        Ok(RunEnd {
            sets: index,
            stopped: stopped(&self.stop),
            overruns: self.pacer.as_ref().map_or(0, |p| p.overruns),
        })
    }

    /// Every localizer on `set`; the first that fails makes the set a fault.
    fn step_all(
        &mut self,
        set: &FrameSet,
        initial: Pose2,
        estimates: &mut Vec<PoseEstimate>,
    ) -> Result<(), Fault> {
        estimates.clear();
        for (localizer, loc) in self.localizers.iter_mut().enumerate() {
            let est = loc
                .step(set, initial)
                .map_err(|error| Fault::Step { localizer, error })?;
            // Within the capacity reserved in run(): no allocation per set.
            estimates.push(est);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use bevloc_capture::{PixelFormat, StreamSpec};

    /// What the fake source gives per set.
    enum Next {
        Set {
            stamp_ns: u64,
            initial: Option<Pose2>,
        },
        Error,
    }

    /// A scripted source of one tiny camera.
    struct Script {
        streams: [StreamSpec; 1],
        next: std::vec::IntoIter<Next>,
    }

    impl Script {
        fn new(next: Vec<Next>) -> Script {
            let spec = StreamSpec {
                camera: "CAM_FRONT".into(),
                width: 4,
                height: 2,
                format: PixelFormat::Rgb24,
            };
            Script {
                streams: [spec],
                next: next.into_iter(),
            }
        }
    }

    impl FrameSource for Script {
        fn streams(&self) -> &[StreamSpec] {
            &self.streams
        }

        fn next_set(&mut self, set: &mut FrameSet) -> Result<bool, CaptureError> {
            match self.next.next() {
                None => Ok(false),
                Some(Next::Error) => Err(CaptureError::CameraCount {
                    what: "scripted".into(),
                    expected: 1,
                    actual: 0,
                }),
                Some(Next::Set { stamp_ns, initial }) => {
                    set.stamp_ns = stamp_ns;
                    set.initial = initial;
                    Ok(true)
                }
            }
        }
    }

    /// Initial poses from the set, but stale for one stamp.
    struct StaleAt(u64);

    impl InitialPoseSource for StaleAt {
        fn for_set(&mut self, set: &FrameSet, clock: &dyn Clock) -> Initial {
            if set.stamp_ns == self.0 {
                return Initial::Stale { age_ms: 250.0 };
            }
            InitialPoses::Source.for_set(set, clock)
        }
    }

    /// Records each call as (index, what, clock time ms); fails at `fail_at`.
    #[derive(Default)]
    struct Log {
        calls: Vec<(u64, String, u128)>,
        fail_at: Option<u64>,
        clock: Option<std::rc::Rc<ManualClock>>,
    }

    impl Log {
        fn note(&mut self, index: u64, what: String) -> anyhow::Result<()> {
            let t = self.clock.as_ref().map_or(0, |c| c.now().as_millis());
            self.calls.push((index, what, t));
            match self.fail_at {
                Some(i) if i == index => anyhow::bail!("sink gave up at {index}"),
                _ => Ok(()),
            }
        }
    }

    impl PoseSink for Log {
        fn pose(
            &mut self,
            index: u64,
            _set: &FrameSet,
            initial: Pose2,
            estimates: &[PoseEstimate],
        ) -> anyhow::Result<()> {
            self.note(
                index,
                format!("pose x {} ({} estimates)", initial.x_m, estimates.len()),
            )
        }

        fn fault(&mut self, index: u64, set: &FrameSet, fault: Fault) -> anyhow::Result<()> {
            let what = format!(
                "{:?} at {} ns: {}",
                fault.outcome(),
                set.stamp_ns,
                fault.why()
            );
            self.note(index, what)
        }
    }

    fn set(stamp_ns: u64, x: Option<f64>) -> Next {
        Next::Set {
            stamp_ns,
            initial: x.map(|x| Pose2::new(x, 0.0, 0.0)),
        }
    }

    #[test]
    fn every_set_reaches_the_sink_once_as_a_pose_or_a_fault() {
        let mut source = Script::new(vec![
            set(10, Some(1.0)),
            set(20, None),
            Next::Error,
            set(40, Some(4.0)),
            set(50, Some(5.0)),
        ]);
        let clock = ManualClock::default();
        let mut sink = Log::default();
        let end = Pipeline::new(&mut [], &clock)
            .run(&mut source, &mut StaleAt(40), &mut sink)
            .unwrap();
        assert_eq!(
            end,
            RunEnd {
                sets: 5,
                stopped: false,
                overruns: 0
            }
        );
        let calls: Vec<(u64, &str)> = sink
            .calls
            .iter()
            .map(|(i, w, _)| (*i, w.as_str()))
            .collect();
        assert_eq!(
            calls,
            [
                (0, "pose x 1 (0 estimates)"),
                (1, "NoInitial at 20 ns: no initial pose for this set"),
                (2, "Error at 20 ns: scripted: 1 cameras expected, 0 given"),
                (
                    3,
                    "StaleInitial at 40 ns: initial pose older than initial_pose.max_age_ms"
                ),
                (4, "pose x 5 (0 estimates)"),
            ]
        );
    }

    #[test]
    fn a_sink_error_ends_the_run_with_it() {
        let mut source = Script::new((0..5).map(|k| set(k, Some(k as f64))).collect());
        let clock = ManualClock::default();
        let mut sink = Log {
            fail_at: Some(2),
            ..Log::default()
        };
        let err = Pipeline::new(&mut [], &clock)
            .run(&mut source, &mut InitialPoses::Source, &mut sink)
            .unwrap_err();
        assert_eq!(err.to_string(), "sink gave up at 2");
        assert_eq!(sink.calls.len(), 3, "no set after the failing one");
    }

    #[test]
    fn the_stop_flag_ends_the_run_between_sets() {
        let mut source = Script::new((0..5).map(|k| set(k, Some(1.0))).collect());
        let clock = ManualClock::default();
        let stop = AtomicBool::new(true);
        let mut sink = Log::default();
        let end = Pipeline::new(&mut [], &clock)
            .stop_on(&stop)
            .run(&mut source, &mut InitialPoses::Source, &mut sink)
            .unwrap();
        assert!(end.stopped);
        assert_eq!(end.sets, 0);
        assert!(sink.calls.is_empty());
    }

    #[test]
    fn a_paced_run_starts_one_set_per_period_on_its_clock() {
        let mut source = Script::new((0..4).map(|k| set(k, Some(1.0))).collect());
        let clock = std::rc::Rc::new(ManualClock::default());
        let mut sink = Log {
            clock: Some(clock.clone()),
            ..Log::default()
        };
        let end = Pipeline::new(&mut [], clock.as_ref())
            .paced(Some(Duration::from_millis(100)))
            .run(&mut source, &mut InitialPoses::Source, &mut sink)
            .unwrap();
        let at: Vec<u128> = sink.calls.iter().map(|c| c.2).collect();
        assert_eq!(at, [0, 100, 200, 300]);
        assert_eq!(end.overruns, 0);
    }
}
