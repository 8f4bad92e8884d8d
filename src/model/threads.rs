//! The executor's helper threads: each owns its scratch ([`Work`]), is handed a share
//! of one layer's rows by the caller's thread, computes it while the caller computes its
//! own, and sleeps on a condition variable in between. Started at create, stopped and
//! joined on drop; nothing is allocated per task.

use crate::cpu::CpuLevel;
use crate::error::Result;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// What a helper thread does with its share of a job.
///
/// # Safety
/// Implementations may rely on [`Work::run`]'s contract.
pub(super) unsafe trait Work: Send + 'static {
    /// One layer's work, shared by the threads (read-only while they run).
    type Job;
    /// Computes rows `rows` of `job` with the kernels of `cpu`.
    ///
    /// # Safety
    /// `job`'s destinations hold its output; no other thread writes the same rows; the
    /// CPU has `cpu`.
    unsafe fn run(&mut self, job: &Self::Job, rows: core::ops::Range<usize>, cpu: CpuLevel);
}

/// A helper thread and what it shares with the caller's.
pub(super) struct Helper<W: Work> {
    shared: Arc<Shared<W::Job>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// The hand-over between the caller's thread and one helper.
struct Shared<J> {
    state: Mutex<HelperState<J>>,
    /// Signalled when a task or the request to quit arrives.
    work: Condvar,
    /// Signalled when the task is done.
    done: Condvar,
}

struct HelperState<J> {
    task: Option<Task<J>>,
    done: bool,
    panicked: bool,
    quit: bool,
}

/// A share of one job's rows.
struct Task<J> {
    /// The caller's job, alive until the caller has seen `done`.
    job: *const J,
    rows: (usize, usize),
    cpu: CpuLevel,
}

// SAFETY: the job behind the pointer is only read, and the caller keeps it alive and
// unchanged until the helper reports the task done; the rows it writes are its own.
unsafe impl<J> Send for Task<J> {}

impl<W: Work> Helper<W> {
    /// Starts the thread with its own `work` state (allocates: called at create only).
    pub(super) fn spawn(mut work: W) -> Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(HelperState {
                task: None,
                done: false,
                panicked: false,
                quit: false,
            }),
            work: Condvar::new(),
            done: Condvar::new(),
        });
        let theirs = shared.clone();
        let thread = std::thread::Builder::new()
            .name("mroi-executor".into())
            // Its frames are small (a kernel's registers, a few indices): firmware
            // budgets stacks, so ask for 256 KiB, not the default 2 MiB.
            .stack_size(256 * 1024)
            .spawn(move || helper_loop(&theirs, &mut work))
            .map_err(|e| crate::error!(OutOfMemory, "cannot start an executor thread: {e}"))?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    fn lock(&self) -> MutexGuard<'_, HelperState<W::Job>> {
        self.shared.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Hands rows `rows` of `job` to the helper.
    ///
    /// # Safety
    /// `job` stays alive and unchanged until [`Helper::wait`] returns (see
    /// [`WaitOnDrop`]), and [`Work::run`]'s contract holds for these rows and `cpu`.
    pub(super) unsafe fn start(
        &self,
        job: *const W::Job,
        rows: core::ops::Range<usize>,
        cpu: CpuLevel,
    ) {
        let mut state = self.lock();
        state.task = Some(Task {
            job,
            rows: (rows.start, rows.end),
            cpu,
        });
        state.done = false;
        drop(state);
        self.shared.work.notify_one();
    }

    /// Waits until the helper has finished its task.
    pub(super) fn wait(&self) {
        let mut state = self.lock();
        while !state.done {
            state = self
                .shared
                .done
                .wait(state)
                .unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Whether a task of this helper ever panicked.
    pub(super) fn panicked(&self) -> bool {
        self.lock().panicked
    }
}

fn helper_loop<W: Work>(shared: &Shared<W::Job>, work: &mut W) {
    let lock = || shared.state.lock().unwrap_or_else(|e| e.into_inner());
    loop {
        let task = {
            let mut state = lock();
            loop {
                if state.quit {
                    return;
                }
                if let Some(task) = state.task.take() {
                    break task;
                }
                state = shared.work.wait(state).unwrap_or_else(|e| e.into_inner());
            }
        };
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            // SAFETY: `Task`'s contract: the job is alive, its rows are this thread's,
            // and the caller checked the level against the CPU.
            unsafe { work.run(&*task.job, task.rows.0..task.rows.1, task.cpu) }
        }));
        let mut state = lock();
        state.done = true;
        state.panicked |= result.is_err();
        drop(state);
        shared.done.notify_one();
    }
}

impl<W: Work> Drop for Helper<W> {
    fn drop(&mut self) {
        self.lock().quit = true;
        self.shared.work.notify_one();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Waits for the helpers' tasks when dropped (also while unwinding), so that no helper
/// outlives the job it reads or writes into freed buffers.
pub(super) struct WaitOnDrop<'a, W: Work>(pub(super) &'a [Helper<W>]);

impl<W: Work> Drop for WaitOnDrop<'_, W> {
    fn drop(&mut self) {
        for helper in self.0 {
            helper.wait();
        }
    }
}
