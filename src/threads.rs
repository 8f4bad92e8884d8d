//! The pipeline's helper threads: a [`Pool`] started at create runs one task in parts,
//! part 0 on the caller's thread and each other part on a helper, and returns when all
//! are done. The executor hands it every layer's rows, the stages around the model
//! their rows. Nothing is allocated per task: the task is a borrowed closure, and its
//! hand-over one atomic counter per helper.
//!
//! A helper that has finished a part spins for a while before it sleeps on a condition
//! variable: the next part (the next layer's rows, the next stage) usually follows
//! within microseconds, and waking a sleeping thread costs tens of them. The caller's
//! thread waits for the helpers the same way.

use crate::error::Result;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// Rounds a helper spins on the hand-over before it sleeps (about 50 microseconds).
const SPIN_ROUNDS: u32 = 20_000;
/// Spin rounds between the caller's offers of its core while it waits for a helper.
const YIELD_EVERY: u32 = 2_000;

/// One task: a closure called with the part's index.
type Task = *const (dyn Fn(usize) + Sync);

/// The hand-over between the caller's thread and one helper.
struct Shared {
    /// The task of the current round, written by the caller while the helper is idle.
    task: UnsafeCell<Option<(Task, usize)>>,
    /// Rounds handed over; the helper runs one when it is ahead of `finished`.
    started: AtomicU64,
    /// Rounds the helper has finished.
    finished: AtomicU64,
    /// The helper is asleep (or about to be) on `wake`.
    sleeping: AtomicBool,
    quit: AtomicBool,
    panicked: AtomicBool,
    /// The helper runs its loop: the thread's start-up (where the system and the
    /// standard library allocate for a new thread) is over.
    ready: AtomicBool,
    lock: Mutex<()>,
    wake: Condvar,
}

// SAFETY: `task` is written only while the helper is idle (`finished == started`) and
// read only by the helper between `started` moving and `finished` catching up; the
// counters order the two (release and acquire).
unsafe impl Sync for Shared {}
// SAFETY: as above; the task pointer is only dereferenced under that protocol.
unsafe impl Send for Shared {}

/// Helper threads beside the caller's (none for one thread).
pub struct Pool {
    helpers: Vec<Helper>,
}

struct Helper {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Pool {
    /// A pool of `threads` threads, the caller's included: `threads - 1` helpers are
    /// started now (allocates: at create only).
    pub fn new(threads: usize) -> Result<Self> {
        let helpers = (1..threads.max(1))
            .map(|_| Helper::spawn())
            .collect::<Result<Vec<_>>>()?;
        // Returns once every helper has started, so that a thread's start-up never
        // falls after create (on a busy machine a new thread may first run much later).
        for helper in &helpers {
            while !helper.shared.ready.load(Ordering::Acquire) {
                std::thread::yield_now();
            }
        }
        Ok(Self { helpers })
    }

    /// A pool of the caller's thread alone (allocates nothing).
    pub fn none() -> Self {
        Self {
            helpers: Vec::new(),
        }
    }

    /// Threads that run a task's parts, the caller's included.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Runs `task(part)` for every part in `0..parts` (at most [`Pool::threads`]):
    /// part 0 on this thread, the others on the helpers, and returns when all have
    /// returned. A panic in a helper's part panics here once all are done (the C API
    /// turns it into an error status).
    pub fn run(&mut self, parts: usize, task: &(dyn Fn(usize) + Sync)) {
        let parts = parts.clamp(1, self.threads());
        let helpers = &self.helpers[..parts - 1];
        // The task's lifetime is erased for the hand-over; `Waiting` below keeps it
        // borrowed until every helper has finished its part.
        // SAFETY: only the lifetime changes (same fat pointer).
        let erased: Task = unsafe {
            core::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), Task>(task as *const _)
        };
        for (k, helper) in helpers.iter().enumerate() {
            helper.start(erased, k + 1);
        }
        let waiting = Waiting(helpers);
        task(0);
        drop(waiting);
        assert!(
            helpers
                .iter()
                .all(|h| !h.shared.panicked.load(Ordering::Relaxed)),
            "a helper thread panicked"
        );
    }
}

/// Waits for the helpers' parts when dropped (also while the caller's part unwinds),
/// so that no helper outlives the task it reads or the buffers it writes.
struct Waiting<'a>(&'a [Helper]);

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        for helper in self.0 {
            helper.wait();
        }
    }
}

impl Helper {
    fn spawn() -> Result<Self> {
        let shared = Arc::new(Shared {
            task: UnsafeCell::new(None),
            started: AtomicU64::new(0),
            finished: AtomicU64::new(0),
            sleeping: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            ready: AtomicBool::new(false),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        });
        let theirs = shared.clone();
        let thread = std::thread::Builder::new()
            .name("mroi-helper".into())
            // Its frames are small (a kernel's registers, a few indices): firmware
            // budgets stacks, so ask for 256 KiB, not the default 2 MiB.
            .stack_size(256 * 1024)
            .spawn(move || helper_loop(&theirs))
            .map_err(|e| crate::error!(OutOfMemory, "cannot start a helper thread: {e}"))?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    /// Hands part `part` of `task` over (the helper is idle: every earlier round has
    /// been waited for).
    fn start(&self, task: Task, part: usize) {
        let shared = &*self.shared;
        // SAFETY: the helper is idle, so nothing reads `task` now (see `Shared`).
        unsafe { *shared.task.get() = Some((task, part)) };
        shared.started.fetch_add(1, Ordering::SeqCst);
        if shared.sleeping.load(Ordering::SeqCst) {
            let _guard = shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            shared.wake.notify_one();
        }
    }

    /// Waits until the helper has finished the round handed over last.
    fn wait(&self) {
        let shared = &*self.shared;
        let round = shared.started.load(Ordering::Relaxed);
        let mut spins = 0u32;
        while shared.finished.load(Ordering::Acquire) != round {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(YIELD_EVERY) {
                std::thread::yield_now();
            } else {
                core::hint::spin_loop();
            }
        }
    }
}

fn helper_loop(shared: &Shared) {
    shared.ready.store(true, Ordering::Release);
    let mut done = 0u64;
    loop {
        // Spin a while for the next round, then sleep until it comes.
        let mut spins = 0;
        while shared.started.load(Ordering::Acquire) == done && spins < SPIN_ROUNDS {
            if shared.quit.load(Ordering::Relaxed) {
                return;
            }
            core::hint::spin_loop();
            spins += 1;
        }
        if shared.started.load(Ordering::Acquire) == done {
            let mut guard = shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            shared.sleeping.store(true, Ordering::SeqCst);
            while shared.started.load(Ordering::SeqCst) == done
                && !shared.quit.load(Ordering::SeqCst)
            {
                guard = shared.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
            }
            shared.sleeping.store(false, Ordering::SeqCst);
        }
        if shared.quit.load(Ordering::Acquire) {
            return;
        }
        // SAFETY: a round was handed over: the caller wrote the task before `started`
        // moved and keeps it alive until `finished` catches up.
        let (task, part) = unsafe { (*shared.task.get()).expect("a task with its round") };
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            // SAFETY: as above.
            unsafe { (*task)(part) }
        }));
        if result.is_err() {
            shared.panicked.store(true, Ordering::Relaxed);
        }
        done += 1;
        shared.finished.store(done, Ordering::Release);
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        let shared = &*self.shared;
        shared.quit.store(true, Ordering::SeqCst);
        {
            let _guard = shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            shared.wake.notify_one();
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// One value per part of a [`Pool::run`] task (a thread's scratch rows), each reached
/// by that part alone.
pub struct PerPart<T>(Vec<UnsafeCell<T>>);

// SAFETY: a part's value is only reached through `PerPart::get`, whose contract gives
// it to one thread at a time.
unsafe impl<T: Send> Sync for PerPart<T> {}

impl<T> PerPart<T> {
    /// One value per part, made by `make` (allocates: at create only).
    pub fn new(parts: usize, mut make: impl FnMut() -> Result<T>) -> Result<Self> {
        let mut values = Vec::new();
        values
            .try_reserve_exact(parts)
            .map_err(|_| crate::error!(OutOfMemory, "cannot reserve per-thread state"))?;
        for _ in 0..parts {
            values.push(UnsafeCell::new(make()?));
        }
        Ok(Self(values))
    }

    /// Part `part`'s value.
    ///
    /// # Safety
    /// No other reference to this part's value is alive (in a [`Pool::run`] task, each
    /// part reaches only its own).
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get(&self, part: usize) -> &mut T {
        // SAFETY: the caller's contract.
        unsafe { &mut *self.0[part].get() }
    }

    /// Parts with a value.
    pub fn len(&self) -> usize {
        self.0.len()
    }
}

/// A mutable slice whose disjoint ranges the parts of a [`Pool::run`] task write.
pub struct Disjoint<'a, T> {
    start: *mut T,
    len: usize,
    _slice: core::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: the parts reach the slice only through `Disjoint::range`, whose contract keeps
// their ranges apart.
unsafe impl<T: Send> Sync for Disjoint<'_, T> {}

impl<'a, T> Disjoint<'a, T> {
    /// `slice`, borrowed for the task.
    pub fn new(slice: &'a mut [T]) -> Self {
        Self {
            start: slice.as_mut_ptr(),
            len: slice.len(),
            _slice: core::marker::PhantomData,
        }
    }

    /// The elements `range`.
    ///
    /// # Safety
    /// No other reference into `range` is alive (each part takes its own range).
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, range: core::ops::Range<usize>) -> &mut [T] {
        assert!(range.start <= range.end && range.end <= self.len);
        // SAFETY: in bounds (checked), and the caller's contract.
        unsafe { core::slice::from_raw_parts_mut(self.start.add(range.start), range.len()) }
    }
}

/// Calls `f` compiled for the per-frame stages' widest level of `cpu` (AVX2 on x86-64
/// where the CPU has it, as [`crate::Pipeline`] runs them): a part handed to a helper
/// runs outside the AVX2 function its task was written in. Pass `f` as
/// `#[inline(always)] || ...`: the closure is called at two places here, and a closure
/// left out of line is compiled for the baseline level (SSE2 on x86-64) whatever `cpu`
/// says.
#[inline(always)]
pub fn at_level<R>(cpu: crate::cpu::CpuLevel, f: impl FnOnce() -> R) -> R {
    #[cfg(x86_kernels)]
    if cpu >= crate::cpu::CpuLevel::Avx2 {
        // SAFETY: the level is only this high when the CPU has AVX2.
        return unsafe { with_avx2(f) };
    }
    let _ = cpu;
    f()
}

#[cfg(x86_kernels)]
#[target_feature(enable = "avx2")]
unsafe fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// The rows `0..rows` shared into `parts` nearly equal consecutive ranges: part `k`'s.
pub fn share(rows: usize, parts: usize, k: usize) -> core::ops::Range<usize> {
    k * rows / parts..(k + 1) * rows / parts
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_part_runs_once_per_task_and_the_pool_stops_cleanly() {
        for threads in 1..=4 {
            let mut pool = Pool::new(threads).unwrap();
            let counts: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
            for round in 0..1000 {
                let parts = 1 + round % threads;
                pool.run(parts, &|part| {
                    counts[part].fetch_add(1, Ordering::Relaxed);
                });
            }
            let total: usize = counts.iter().map(|c| c.load(Ordering::Relaxed)).sum();
            assert_eq!(total, (0..1000).map(|r| 1 + r % threads).sum::<usize>());
            // A long pause puts the helpers to sleep; the next task still runs.
            std::thread::sleep(std::time::Duration::from_millis(20));
            let ran = AtomicUsize::new(0);
            pool.run(threads, &|_| {
                ran.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(ran.load(Ordering::Relaxed), threads);
        }
    }

    #[test]
    fn a_panicking_part_is_reported_on_the_callers_thread() {
        let mut pool = Pool::new(2).unwrap();
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.run(2, &|part| assert_ne!(part, 1, "part 1 fails"));
        }));
        assert!(caught.is_err());
    }

    #[test]
    fn shares_cover_the_rows_in_order() {
        for rows in [0, 1, 7, 540] {
            for parts in 1..=8 {
                let ranges: Vec<_> = (0..parts).map(|k| share(rows, parts, k)).collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[parts - 1].end, rows);
                assert!(ranges.windows(2).all(|w| w[0].end == w[1].start));
            }
        }
    }
}
