//! Runs every point of the grid on worker threads, each with its own FMU instance (reset
//! between runs), taking the next run from a shared counter (in [`Grid::run_at`]'s order) so
//! no thread idles while runs are left; the calling thread collects the results and draws the
//! progress line.

use super::grid::Grid;
use super::metrics;
use crate::runner::{Instance, Runner, Series};
use std::io::{IsTerminal, Write as _};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

/// Time length of every run.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// End time of each run, s (start is 0).
    pub stop_time: f64,
    /// Communication step, s.
    pub step: f64,
}

/// What was computed from one run, or why it failed.
pub type Outcome<T = Vec<f64>> = std::result::Result<T, String>;

/// Shortest interval between two progress lines on a terminal.
const TTY_EVERY: Duration = Duration::from_millis(250);
/// Shortest interval between two progress lines in a log file.
const LOG_EVERY: Duration = Duration::from_secs(10);

/// One run on `inst` (a fresh or reset instance): `figures` of its outputs or the FMU's error.
fn run_one<T>(
    runner: &Runner,
    inst: &mut Instance,
    grid: &Grid,
    i: usize,
    t: Timing,
    figures: &(dyn Fn(&Series) -> T + Sync),
) -> Outcome<T> {
    let label = grid.describe(i);
    runner
        .simulate(inst, &label, &grid.starts(i), t.stop_time, t.step)
        .map(|s| figures(&s))
        .map_err(|e| e.to_string())
}

/// What one thread works on.
struct Job<'a, T> {
    runner: &'a Runner,
    grid: &'a Grid,
    timing: Timing,
    figures: &'a (dyn Fn(&Series) -> T + Sync),
    next: &'a AtomicUsize,
}

/// The work of one thread: runs taken from `next` until none are left, sent with their index.
fn work<T>(job: &Job<T>, id: usize, done: mpsc::Sender<(usize, Outcome<T>)>) {
    let total = job.grid.len();
    let name = format!("sweep_worker_{id}");
    let mut inst: Option<Instance> = None;
    loop {
        let k = job.next.fetch_add(1, Ordering::Relaxed);
        if k >= total {
            return;
        }
        let i = job.grid.run_at(k);
        let outcome = match inst
            .take()
            .map_or_else(|| job.runner.instantiate(&name), Ok)
        {
            Ok(mut fresh) => {
                let outcome = run_one(job.runner, &mut fresh, job.grid, i, job.timing, job.figures);
                // fmi2Reset returns the instance to its just-instantiated state; after a failed
                // run (or a failed reset) the instance is dropped and the next run makes a new one.
                if outcome.is_ok() && fmi::traits::FmiInstance::reset(&mut fresh).is_ok() {
                    inst = Some(fresh);
                }
                outcome
            }
            Err(e) => Err(e.to_string()),
        };
        if done.send((i, outcome)).is_err() {
            return;
        }
    }
}

/// The progress line: runs done of total, rate and time left.
fn progress_line(done: usize, total: usize, failed: usize, started: Instant) -> String {
    let t = started.elapsed().as_secs_f64();
    let rate = done as f64 / t.max(1e-9);
    let eta = (total - done) as f64 / rate.max(1e-9);
    let failed = if failed > 0 {
        format!(", {failed} failed")
    } else {
        String::new()
    };
    format!(
        "  sweep: {done}/{total} runs{failed}, {rate:.1} runs/s, {t:.1} s elapsed, ~{eta:.1} s left"
    )
}

/// Runs every point of `grid` on `threads` threads; returns the sweep metrics
/// ([`metrics::KEYS`]) of each run in grid order.
pub fn run_all(runner: &Runner, grid: &Grid, timing: Timing, threads: usize) -> Vec<Outcome> {
    run_all_with(runner, grid, timing, threads, &metrics::compute)
}

/// Runs every point of `grid` on `threads` threads; returns `figures` of each run's outputs in
/// grid order.
pub fn run_all_with<T: Send>(
    runner: &Runner,
    grid: &Grid,
    timing: Timing,
    threads: usize,
    figures: &(dyn Fn(&Series) -> T + Sync),
) -> Vec<Outcome<T>> {
    let total = grid.len();
    let next = AtomicUsize::new(0);
    let mut outcomes: Vec<Option<Outcome<T>>> = (0..total).map(|_| None).collect();
    let tty = std::io::stderr().is_terminal();
    let every = if tty { TTY_EVERY } else { LOG_EVERY };
    let started = Instant::now();
    let job = Job {
        runner,
        grid,
        timing,
        figures,
        next: &next,
    };
    thread::scope(|scope| {
        let (tx, rx) = mpsc::channel();
        for id in 0..threads.max(1) {
            let (tx, job) = (tx.clone(), &job);
            scope.spawn(move || work(job, id, tx));
        }
        // Only the workers hold senders now: the channel closes when the last one is done.
        drop(tx);
        let (mut done, mut failed) = (0, 0);
        let mut shown = Instant::now();
        loop {
            match rx.recv_timeout(every) {
                Ok((i, outcome)) => {
                    if let Err(e) = &outcome {
                        failed += 1;
                        eprintln!("{}xtask sweep: {e}", if tty { "\r\n" } else { "" });
                    }
                    outcomes[i] = Some(outcome);
                    done += 1;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
            if shown.elapsed() >= every {
                shown = Instant::now();
                let line = progress_line(done, total, failed, started);
                if tty {
                    eprint!("\r{line} ");
                    let _ = std::io::stderr().flush();
                } else {
                    eprintln!("{line}");
                }
            }
        }
        if tty {
            eprintln!("\r{} ", progress_line(done, total, failed, started));
        }
    });
    outcomes
        .into_iter()
        .enumerate()
        .map(|(i, o)| o.unwrap_or_else(|| Err(format!("run {i}: its worker thread stopped"))))
        .collect()
}
