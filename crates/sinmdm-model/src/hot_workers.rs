//! Keeps the pool's other rayon workers looking for work while one thread runs a training
//! step, instead of letting them fall asleep between its parallel regions.
//!
//! Why: a training step is a chain of a few hundred parallel regions (one per kernel and pass)
//! separated by serial stretches on the thread that runs the autodiff graph. Rayon puts an idle
//! worker to sleep after a short spin; the next region must then wake it (a futex call and, on
//! a virtual machine, an idle vCPU's wake-up) while the thread that split the work starts on it
//! alone. PyTorch's OpenMP threads spin for a while before sleeping for the same reason. At the
//! CPU preset's step (11 × 96 frames, width 128: ~250 regions in ~30 ms) this is worth 4 %
//! (`profile_step`, alternating with and without every step: 0.955–0.970 over 999 pairs, four
//! runs) and 600-step trainings ran 0.73–1.0× the time (8 alternating pairs, 7 faster); at the
//! paper's shape (regions of milliseconds) it is neutral (0.99). A sampling step does not use
//! it: there the workers' own spin already bridges the gaps (1.00–1.04×).
//!
//! The spinners are ordinary rayon jobs, one per other worker (`spawn_broadcast`), that run
//! the step's tasks through `rayon::yield_now` until the step ends, then return. They only
//! spin when the pool has no more threads than the machine has cores, so that they never take
//! a core from the thread they serve. The results do not change: which thread runs a task
//! never does.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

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
    run_counted(f, &Arc::new(AtomicUsize::new(0)))
}

/// [`run`], counting the spinners alive in `live` (for the tests).
fn run_counted<R>(f: impl FnOnce() -> R, live: &Arc<AtomicUsize>) -> R {
    let Some(driver) = rayon::current_thread_index() else {
        return f();
    };
    let threads = rayon::current_num_threads();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if threads < 2 || threads > cores {
        return f();
    }
    let done = Arc::new(AtomicBool::new(false));
    let (flag, count) = (Arc::clone(&done), Arc::clone(live));
    rayon::spawn_broadcast(move |ctx| {
        // The driver's own copy (run whenever it next looks for work) has nothing to do.
        if ctx.index() == driver {
            return;
        }
        count.fetch_add(1, Ordering::AcqRel);
        while !flag.load(Ordering::Acquire) {
            if !matches!(rayon::yield_now(), Some(rayon::Yield::Executed)) {
                // A short pause between looks, so that the driver's deque is not hammered.
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
            }
        }
        count.fetch_sub(1, Ordering::AcqRel);
    });
    // Raised however `f` ends (a panic included), so that no spinner outlives the step.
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
    use std::time::{Duration, Instant};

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
                    // Give the broadcast job time to start on the other worker.
                    let start = Instant::now();
                    while live.load(Ordering::Acquire) == 0
                        && start.elapsed() < Duration::from_secs(5)
                    {
                        std::hint::spin_loop();
                    }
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
            )
        });
        assert_eq!(sum, 49_995_000);
        assert_eq!(spinning, 1, "one spinner for the one other worker");
        assert_eq!(seen, 2, "both workers ran the step's tasks");
        assert!(all_stopped(&live), "the spinner outlived the step");
        // A panicking step stops its spinner too, and the pool stays usable.
        let caught = pool.install(|| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_counted(|| panic!("a failing step"), &live)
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
        assert_eq!(run_counted(|| 3, &live), 3);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let seen = pool(cores + 1).install(|| {
            run_counted(
                || {
                    std::thread::sleep(Duration::from_millis(20));
                    live.load(Ordering::Acquire)
                },
                &live,
            )
        });
        assert_eq!(seen, 0);
        assert_eq!(live.load(Ordering::Acquire), 0);
    }
}
