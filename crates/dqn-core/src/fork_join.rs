//! A second thread for the CPU gradient step: fork-join with one helper thread.
//!
//! The step of a small network is a chain of GEMMs of a few µs each, several of them
//! independent (the target network's forward pass and the online network's; each layer's
//! weight gradient and the gradient it passes down). A thread pool entered from outside
//! (rayon's `install`) blocks the caller on a latch and wakes a worker for every job, which
//! at this scale is not small beside the job (not measured here), so [`Helper`] is one thread
//! that waits for the next job spinning for a while (the gap between two gradient steps is an
//! action and an environment step, ~20 µs) and then parks, so that it takes no core while the
//! trainer does something else (a greedy evaluation on every core, say). [`Helper::join`] runs
//! one closure there and one on the calling thread and returns when both are done.
//!
//! Both closures run libtorch's single-threaded CPU kernels on tensors of their own, so the
//! step gives the same bits as on one thread (unit test
//! `agent::tests::cpu_step_is_bit_identical_to_the_tensor_step_on_one_and_two_threads`).

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::thread::{self, JoinHandle};

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const DONE: u8 = 2;
const QUIT: u8 = 3;

/// How many `spin_loop` rounds the helper waits for a job before it parks (≈ 0.5 ms at the
/// 25 ns a round measured on this project's Zen 3 machines).
const SPINS_BEFORE_PARK: u32 = 20_000;

/// How many `spin_loop` rounds the caller of [`Helper::join`] waits for the helper before it
/// yields its core between looks (≈ 100 µs).
const YIELD_AFTER_SPINS: u32 = 4_000;

type Panic = Box<dyn std::any::Any + Send + 'static>;

/// A job: a type-erased `&mut dyn FnMut()` that lives on the poster's stack until the
/// helper reports [`DONE`].
struct Job(*mut (dyn FnMut() + 'static));

struct Shared {
    state: AtomicU8,
    parked: AtomicBool,
    /// Written by the poster while `state == IDLE`, taken by the helper after it saw
    /// `POSTED`; the state's release/acquire pairs order the accesses.
    job: UnsafeCell<Option<Job>>,
    /// A panic of the last job, handed back to the poster.
    panic: UnsafeCell<Option<Panic>>,
}

// SAFETY: `job` and `panic` are only touched by one thread at a time, as ordered by `state`
// (see the field docs and `Helper::join`).
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// Wraps a value to move it into a [`Helper::join`] closure although it is not `Send`
/// (libtorch tensors are `!Sync`, so references to them are `!Send`).
///
/// Sound where the two closures of one `join` touch disjoint tensors, or read the same ones:
/// libtorch's CPU kernels and reference counts are safe to call from several threads on
/// tensors that no thread writes concurrently. Take the value out with
/// [`into_inner`](Self::into_inner) inside the closure, so that the closure captures the whole
/// wrapper and not a field of it.
pub(crate) struct AssertSend<T>(pub(crate) T);

// SAFETY: see the type's docs; every use states why its tensors are disjoint.
unsafe impl<T> Send for AssertSend<T> {}

impl<T> AssertSend<T> {
    pub(crate) fn into_inner(self) -> T {
        self.0
    }
}

/// One helper thread for [`join`](Self::join); stopped and joined on drop.
pub(crate) struct Helper {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Helper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Helper").finish_non_exhaustive()
    }
}

impl Helper {
    /// Starts the helper thread, which runs each job with FTZ/DAZ set as `flush_denormals`
    /// says (MXCSR is per thread), with gradient recording off (also per thread) and with the
    /// calling thread's libtorch thread count: libtorch keeps OpenMP's and MKL's counts per
    /// thread, and a new thread's default (every core) would start an OpenMP team inside
    /// each of its GEMMs (measured: 35 ms a step instead of 0.1).
    pub(crate) fn new(flush_denormals: bool) -> std::io::Result<Self> {
        let torch_threads = tch::get_num_threads();
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            parked: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            panic: UnsafeCell::new(None),
        });
        let s = Arc::clone(&shared);
        let handle = thread::Builder::new()
            .name("dqn-step".into())
            .spawn(move || {
                tch::set_num_threads(torch_threads);
                let _ng = tch::no_grad_guard();
                let _dg = crate::agent::DenormalGuard::new(flush_denormals);
                helper_loop(&s);
            })?;
        Ok(Helper {
            shared,
            handle: Some(handle),
        })
    }

    /// Runs `a` on the helper thread and `b` on this one; returns both results once both are
    /// done. A panic in either is resumed here after both have finished.
    pub(crate) fn join<A, B, RA, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        RA: Send,
        B: FnOnce() -> RB,
    {
        let mut a = Some(a);
        let mut ra: Option<RA> = None;
        let mut run_a = || {
            let f = a.take().expect("a job runs once");
            ra = Some(f());
        };
        let job: &mut dyn FnMut() = &mut run_a;
        // SAFETY: only the lifetime is erased. `run_a` outlives the helper's use of it: this
        // function does not return (or unwind) before it has seen `DONE`, which the helper
        // stores after its last access to the job.
        let job: *mut (dyn FnMut() + 'static) = unsafe { std::mem::transmute(job) };
        let s = &*self.shared;
        debug_assert_eq!(s.state.load(Ordering::Relaxed), IDLE);
        // SAFETY: the helper touches `job` only after it sees `POSTED`, stored below.
        unsafe { *s.job.get() = Some(Job(job)) };
        s.state.store(POSTED, Ordering::SeqCst);
        if s.parked.load(Ordering::SeqCst)
            && let Some(h) = &self.handle
        {
            h.thread().unpark();
        }
        let rb = catch_unwind(AssertUnwindSafe(b));
        let mut spins = 0u32;
        while s.state.load(Ordering::Acquire) != DONE {
            // Past ~100 µs the helper is likely waiting for a core (more busy threads than
            // cores): give this one up rather than spin out the time slice.
            if spins < YIELD_AFTER_SPINS {
                spins += 1;
                std::hint::spin_loop();
            } else {
                thread::yield_now();
            }
        }
        // SAFETY: after `DONE` the helper no longer touches `panic` until the next `POSTED`.
        let pa = unsafe { (*s.panic.get()).take() };
        s.state.store(IDLE, Ordering::Release);
        if let Some(p) = pa {
            resume_unwind(p);
        }
        let rb = rb.unwrap_or_else(|p| resume_unwind(p));
        (ra.expect("the helper ran the job"), rb)
    }
}

fn helper_loop(s: &Shared) {
    loop {
        let mut spins = 0u32;
        loop {
            match s.state.load(Ordering::Acquire) {
                POSTED => break,
                QUIT => return,
                _ => {}
            }
            if spins < SPINS_BEFORE_PARK {
                spins += 1;
                std::hint::spin_loop();
            } else {
                // Announce the park before the last look at the state; `join` stores
                // `POSTED` before it looks at `parked` (both SeqCst), so one of the two
                // sees the other and no wake-up is lost. `park` may also return spuriously.
                s.parked.store(true, Ordering::SeqCst);
                if s.state.load(Ordering::SeqCst) == IDLE {
                    thread::park();
                }
                s.parked.store(false, Ordering::SeqCst);
                spins = 0;
            }
        }
        // SAFETY: the poster wrote the job before storing `POSTED` and waits for `DONE`.
        let job = unsafe { (*s.job.get()).take() }.expect("a posted job");
        // SAFETY: the closure is alive until `DONE` (see `Helper::join`).
        let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*job.0)() }));
        if let Err(p) = r {
            // SAFETY: the poster reads `panic` only after `DONE`.
            unsafe { *s.panic.get() = Some(p) };
        }
        s.state.store(DONE, Ordering::Release);
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.state.store(QUIT, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

/// Steps per epoch of [`Chooser`]: each starts with [`PROBE`] steps on one thread and
/// [`PROBE`] on two, then runs the rest the faster way.
const EPOCH: u64 = 4096;
/// Probe steps per way and epoch; the first [`PROBE_WARM_UP`] of each are not timed (the
/// helper may have parked, and the caches hold the other way's data).
const PROBE: u64 = 64;
const PROBE_WARM_UP: u64 = 8;

/// Picks, step by step, whether a gradient step uses the [`Helper`]. Two threads are not
/// always faster on these machines: in session 33's `train_all` the two-thread driving step
/// ran in phases of minutes at 82–87 µs and in phases at 134–144 µs a step, where one thread
/// took 111 µs throughout (`episodes.csv` of the recipe's first stage, binned by 100 episodes;
/// likely where the host puts the two virtual CPUs). So every [`EPOCH`] steps it times
/// [`PROBE`] steps each way and runs the rest of the epoch the faster way: at most 64 steps
/// of 4096 the slower way. Which way a step runs changes no bits.
#[derive(Debug, Default, Clone)]
pub(crate) struct Chooser {
    /// Position in the epoch.
    step: u64,
    /// Seconds of the timed probe steps, one thread and two.
    probe_s: [f64; 2],
    use_helper: bool,
    /// Steps that ran on two threads, of all recorded.
    two: u64,
    all: u64,
}

impl Chooser {
    /// Whether the next step uses the helper.
    pub(crate) fn pick(&self) -> bool {
        match self.step {
            s if s < PROBE => false,
            s if s < 2 * PROBE => true,
            _ => self.use_helper,
        }
    }

    /// Records the step just run the way [`pick`](Self::pick) said, `secs` its wall time.
    pub(crate) fn record(&mut self, secs: f64) {
        let s = self.step;
        self.all += 1;
        self.two += u64::from(self.pick());
        if s < 2 * PROBE && s % PROBE >= PROBE_WARM_UP {
            self.probe_s[(s / PROBE) as usize] += secs;
        }
        if s + 1 == 2 * PROBE {
            self.use_helper = self.probe_s[1] < self.probe_s[0];
            self.probe_s = [0.0; 2];
        }
        self.step = (s + 1) % EPOCH;
    }

    /// Steps recorded on two threads, and in all.
    pub(crate) fn counts(&self) -> (u64, u64) {
        (self.two, self.all)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chooser_probes_both_ways_each_epoch_and_keeps_the_faster() {
        for (one, two, faster_is_two) in [(100e-6, 80e-6, true), (100e-6, 140e-6, false)] {
            let mut c = Chooser::default();
            let mut ways = Vec::new();
            for _ in 0..2 * EPOCH {
                let w = c.pick();
                ways.push(w);
                c.record(if w { two } else { one });
            }
            for epoch in ways.chunks(EPOCH as usize) {
                let probe = PROBE as usize;
                assert!(epoch[..probe].iter().all(|&w| !w));
                assert!(epoch[probe..2 * probe].iter().all(|&w| w));
                assert!(epoch[2 * probe..].iter().all(|&w| w == faster_is_two));
            }
            let (n2, n) = c.counts();
            assert_eq!(n, 2 * EPOCH);
            let expect = 2 * if faster_is_two { EPOCH - PROBE } else { PROBE };
            assert_eq!(n2, expect);
        }
    }

    #[test]
    fn join_runs_both_closures_and_returns_their_results() {
        let h = Helper::new(false).unwrap();
        let mut seen = Vec::new();
        for i in 0..10_000u64 {
            let (a, b) = h.join(move || i * 2, || i + 1);
            seen.push((a, b));
        }
        assert!(seen.iter().enumerate().all(|(i, &(a, b))| {
            let i = i as u64;
            a == 2 * i && b == i + 1
        }));
    }

    #[test]
    fn join_works_after_the_helper_has_parked() {
        let h = Helper::new(false).unwrap();
        for i in 0..5u32 {
            std::thread::sleep(std::time::Duration::from_millis(5));
            let (a, b) = h.join(move || i, || i * 3);
            assert_eq!((a, b), (i, i * 3));
        }
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller_and_the_helper_goes_on() {
        let h = Helper::new(false).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| h.join(|| panic!("boom"), || 1)));
        assert!(r.is_err());
        assert_eq!(h.join(|| 7, || 8), (7, 8));
    }

    #[test]
    fn the_helper_writes_into_borrowed_memory() {
        let h = Helper::new(false).unwrap();
        let mut left = vec![0u32; 1000];
        let mut right = vec![0u32; 1000];
        let l = AssertSend(&mut left);
        h.join(
            move || l.into_inner().iter_mut().for_each(|v| *v = 1),
            || right.iter_mut().for_each(|v| *v = 2),
        );
        assert!(left.iter().all(|&v| v == 1) && right.iter().all(|&v| v == 2));
    }
}
