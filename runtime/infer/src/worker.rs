//! One persistent helper thread that runs a borrowed closure while the caller runs another,
//! with no allocation per call: the second core of the per-camera work and of the head.
//!
//! `std::thread::scope` would allocate a thread (handle, packet, stack) on every frame; this
//! keeps one thread parked on a condition variable (futex-based on Linux, allocation-free)
//! and hands it a pointer to a closure on the caller's stack. The pointer's lifetime is
//! erased, which is sound because [`Worker::join`] does not return, and does not unwind past
//! the borrow, before the helper has finished with it (the same contract as rayon's
//! `StackJob`).

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

type Job = *mut (dyn FnMut() + Send + 'static);

struct JobPtr(Job);
// Safety: the closure is `Send`; the pointer is only dereferenced by the helper while the
// caller waits in `join`.
unsafe impl Send for JobPtr {}

#[derive(Default)]
struct State {
    job: Option<JobPtr>,
    done: bool,
    panicked: bool,
    quit: bool,
}

#[derive(Default)]
struct Shared {
    state: Mutex<State>,
    cv: Condvar,
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    // A panic in a job is caught before the lock is taken again, so poison only means a
    // panic elsewhere while holding it; the state itself is still consistent.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The helper thread.
pub struct Worker {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

/// A job's closure panicked on the helper thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the second-core job panicked")]
pub struct WorkerPanicked;

impl WorkerPanicked {
    /// A panicking job is a defect of the runtime.
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        bevloc_core::ErrorKind::Internal
    }
}

impl Worker {
    /// Starts the helper thread (named, so profilers and `top -H` show it).
    pub fn start(name: &str) -> std::io::Result<Worker> {
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || helper(&s))?;
        Ok(Worker {
            shared,
            handle: Some(handle),
        })
    }

    /// Runs `remote` on the helper and `local` here, and returns when both are done.
    pub fn join<R>(
        &self,
        remote: &mut (dyn FnMut() + Send),
        local: impl FnOnce() -> R,
    ) -> Result<R, WorkerPanicked> {
        // Safety: lifetime erasure only; see the module docs. `Wait` below guarantees the
        // helper is done with `remote` before this frame is left, even on unwind.
        let job: Job =
            unsafe { std::mem::transmute::<*mut (dyn FnMut() + Send + '_), Job>(remote as *mut _) };
        {
            let mut st = lock(&self.shared.state);
            st.job = Some(JobPtr(job));
            st.done = false;
            st.panicked = false;
        }
        self.shared.cv.notify_all();
        struct Wait<'a>(&'a Shared);
        impl Drop for Wait<'_> {
            fn drop(&mut self) {
                let mut st = lock(&self.0.state);
                while !st.done {
                    st = self.0.cv.wait(st).unwrap_or_else(|p| p.into_inner());
                }
            }
        }
        let wait = Wait(&self.shared);
        let r = local();
        drop(wait);
        if lock(&self.shared.state).panicked {
            return Err(WorkerPanicked);
        }
        Ok(r)
    }
}

fn helper(shared: &Shared) {
    loop {
        let job = {
            let mut st = lock(&shared.state);
            loop {
                if st.quit {
                    return;
                }
                if let Some(j) = st.job.take() {
                    break j;
                }
                st = shared.cv.wait(st).unwrap_or_else(|p| p.into_inner());
            }
        };
        // Safety: `join` keeps the closure alive until `done` is set below.
        let f = unsafe { &mut *job.0 };
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).is_ok();
        let mut st = lock(&shared.state);
        st.done = true;
        st.panicked = !ok;
        drop(st);
        shared.cv.notify_all();
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        lock(&self.shared.state).quit = true;
        self.shared.cv.notify_all();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_borrow_the_callers_data() {
        let w = Worker::start("t").unwrap();
        for round in 0..100u64 {
            let mut a = [0u64; 10];
            let mut b = 0u64;
            let r = w
                .join(&mut || a.iter_mut().for_each(|v| *v = round), || {
                    b = round * 2;
                    b + 1
                })
                .unwrap();
            assert_eq!(r, round * 2 + 1);
            assert!(a.iter().all(|&v| v == round));
        }
    }

    #[test]
    fn a_panicking_job_is_reported_not_hung() {
        let w = Worker::start("t").unwrap();
        let r = w.join(&mut || panic!("boom"), || 1);
        assert_eq!(r, Err(WorkerPanicked));
        assert_eq!(w.join(&mut || {}, || 2), Ok(2));
    }
}
