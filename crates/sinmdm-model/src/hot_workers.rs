//! Keeps the pool's other rayon workers looking for work while one thread runs a training
//! step, instead of letting them fall asleep between its parallel regions.
//!
//! Why: a training step is a chain of a few hundred parallel regions (one per kernel and pass)
//! separated by serial stretches on the thread that runs the autodiff graph. Rayon puts an idle
//! worker to sleep after a short spin; the next region must then wake it (a futex call and, on
//! a virtual machine, an idle vCPU's wake-up) while the thread that split the work starts on it
//! alone. PyTorch's OpenMP threads spin for a while before sleeping for the same reason. At the
//! CPU preset's step (11 × 96 frames, width 128: ~250 regions in ~30 ms) this is worth 4 %
//! (`profile_step`, alternating with and without every step: 0.954–0.970 over 999 pairs, four
//! runs) and 600-step trainings ran 0.71–1.0× the time (8 alternating pairs, 7 faster); at the
//! paper's shape (regions of milliseconds) it is neutral (0.99). A sampling step does not use
//! it: there the workers' own spin already bridges the gaps (1.00–1.04×).
//!
//! The spinners are ordinary rayon jobs, one per other worker (`spawn_broadcast`), that run
//! whatever work the pool has (the step's tasks) through `rayon::yield_now` until the step ends,
//! then return once the job they are running is done. The step starts only once they run (or a
//! millisecond has passed), so that no worker takes its spinner while waiting inside one of the
//! step's tasks (rayon runs queued jobs while a worker waits): there, a spinner would hold that
//! task's completion until the step ends, and the step would never end. In a pool shared with
//! other work, a spinner may still start inside someone else's task and hold it for the length
//! of the step: the trainer runs its steps in a pool of its own making or the global one, with
//! nothing else in flight. They only spin when the pool has no more threads than the machine has
//! cores, so that they never take a core from the thread they serve, and the trainer only asks
//! for them on the CPU backend (a GPU step would keep a core busy for nothing). The results do
//! not change: which thread runs a task never does.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Runs `f` on the current thread while the pool's other workers spin for its tasks.
///
/// Outside a rayon pool, or in a pool of one thread or of more threads than cores, `f` just
/// runs.
///
/// ```
/// use rayon::prelude::*;
/// let sum = rayon::scope(|_| {
///     sinmdm_model::hot_workers::run(|| (0..1000u64).into_par_iter().sum::<u64>())
/// });
/// assert_eq!(sum, 499_500);
/// ```
pub fn run<R>(f: impl FnOnce() -> R) -> R {
    run_counted(f, &Arc::new(AtomicUsize::new(0)), Duration::from_millis(1))
}

/// [`run`], counting the spinners alive in `live` (for the tests), waiting up to `wait` for
/// them to start.
fn run_counted<R>(f: impl FnOnce() -> R, live: &Arc<AtomicUsize>, wait: Duration) -> R {
    let Some(driver) = rayon::current_thread_index() else {
        return f();
    };
    let threads = rayon::current_num_threads();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if threads < 2 || threads > cores {
        return f();
    }
    let done = Arc::new(AtomicBool::new(false));
    let accepting = Arc::new(AtomicBool::new(true));
    let started = Arc::new(AtomicUsize::new(0));
    let (flag, open, count, alive) = (
        Arc::clone(&done),
        Arc::clone(&accepting),
        Arc::clone(&started),
        Arc::clone(live),
    );
    rayon::spawn_broadcast(move |ctx| {
        // The driver's own copy (run whenever it next looks for work) has nothing to do. A
        // spinner that starts after the driver stopped waiting for it may have been picked up
        // by a worker waiting inside one of the step's tasks: spinning there until the step
        // ends would keep that task from finishing, and the step with it.
        if ctx.index() == driver || !open.load(Ordering::Acquire) {
            return;
        }
        // Counted alive before started, so that a step that saw it start also sees it alive.
        alive.fetch_add(1, Ordering::AcqRel);
        count.fetch_add(1, Ordering::AcqRel);
        while !flag.load(Ordering::Acquire) {
            if !matches!(rayon::yield_now(), Some(rayon::Yield::Executed)) {
                // A short pause between looks, so that the driver's deque is not hammered.
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
            }
        }
        alive.fetch_sub(1, Ordering::AcqRel);
    });
    // The spinners start before the step does, while this thread queues no task: a worker
    // then never picks its spinner up from inside a task of this step (see above). A worker
    // busy elsewhere gets a millisecond; then the step starts without it.
    let deadline = Instant::now() + wait;
    while started.load(Ordering::Acquire) < threads - 1 && Instant::now() < deadline {
        std::hint::spin_loop();
    }
    accepting.store(false, Ordering::Release);
    // Raised however `f` ends (a panic included), so that the spinners stop with the step.
    struct Stop(Arc<AtomicBool>);
    impl Drop for Stop {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let _stop = Stop(done);
    f()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    /// Waits up to 5 s for `live` to reach 0; false if it did not.
    fn all_stopped(live: &AtomicUsize) -> bool {
        let start = Instant::now();
        while live.load(Ordering::Acquire) != 0 {
            if start.elapsed() > Duration::from_secs(5) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool")
    }

    /// In a two-thread pool (on a machine with two cores or more) the other worker spins
    /// during the step, runs its tasks, and stops when it ends, also after a panic.
    #[test]
    fn the_spinner_runs_tasks_and_stops_with_the_step() {
        if std::thread::available_parallelism().map_or(1, |n| n.get()) < 2 {
            eprintln!("skipped: one core, no spinner is started");
            return;
        }
        let (pool, live) = (pool(2), Arc::new(AtomicUsize::new(0)));
        let (sum, seen, spinning) = pool.install(|| {
            run_counted(
                || {
                    let spinning = live.load(Ordering::Acquire);
                    let threads: std::collections::HashSet<usize> = (0..64)
                        .into_par_iter()
                        .with_max_len(1)
                        .map(|_| {
                            std::thread::sleep(Duration::from_millis(2));
                            rayon::current_thread_index().unwrap_or(usize::MAX)
                        })
                        .collect();
                    let sum: u64 = (0..10_000u64).into_par_iter().sum();
                    (sum, threads.len(), spinning)
                },
                &live,
                Duration::from_secs(5),
            )
        });
        assert_eq!(sum, 49_995_000);
        assert_eq!(spinning, 1, "one spinner for the one other worker");
        assert_eq!(seen, 2, "both workers ran the step's tasks");
        assert!(all_stopped(&live), "the spinner outlived the step");
        // A panicking step stops its spinner too, and the pool stays usable.
        let caught = pool.install(|| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_counted(|| panic!("a failing step"), &live, Duration::from_secs(5))
            }))
        });
        assert!(caught.is_err());
        assert!(all_stopped(&live), "the spinner outlived the failed step");
        assert_eq!(pool.install(|| run(|| 7)), 7);
    }

    /// Outside a pool, and in a pool of more threads than cores, `f` just runs: no spinner.
    #[test]
    fn no_spinner_outside_a_pool_or_when_oversubscribed() {
        let live = Arc::new(AtomicUsize::new(0));
        let wait = Duration::from_secs(1);
        assert_eq!(run_counted(|| 3, &live, wait), 3);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let seen = pool(cores + 1).install(|| {
            run_counted(
                || {
                    std::thread::sleep(Duration::from_millis(20));
                    live.load(Ordering::Acquire)
                },
                &live,
                wait,
            )
        });
        assert_eq!(seen, 0);
        assert_eq!(live.load(Ordering::Acquire), 0);
    }

    /// Thousands of steps that open with nested parallel work (as the trainer's noise draw
    /// does) all finish: a spinner taken up inside one of a step's tasks would hang one.
    #[test]
    fn steps_of_nested_parallel_work_all_finish() {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let pool = pool(2);
            let mut total = 0u64;
            for step in 0..3000u64 {
                // Long enough for the other worker to fall asleep, as between training steps.
                if step % 4 == 0 {
                    std::thread::sleep(Duration::from_micros(300));
                }
                total += pool.install(|| {
                    run(|| {
                        let mut v = vec![0u64; 8192];
                        v.par_chunks_mut(64)
                            .enumerate()
                            .for_each(|(i, c)| c.iter_mut().for_each(|x| *x = i as u64 + step));
                        v.par_iter().sum::<u64>()
                    })
                });
            }
            let _ = tx.send(total);
        });
        let total = rx
            .recv_timeout(Duration::from_secs(120))
            .expect("the steps did not finish: a spinner held a step");
        // Σ over steps of Σ_i 64·(i + step), i < 128.
        let per_step = |s: u64| 64 * (127 * 128 / 2 + 128 * s);
        assert_eq!(total, (0..3000).map(per_step).sum::<u64>());
    }
}
