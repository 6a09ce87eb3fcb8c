//! A baseline step server that `sinmdm bench step --baseline-cmd` alternates with its own steps
//! (bench/pytorch_pair.py wraps the PyTorch baseline so): each of our steps is compared with the
//! baseline's step next to it in time, so both see the machine at the same moment. On a shared
//! 2-core VM either program's step time moves by a third within minutes; two separate runs of
//! ten steps each, one after the other, then give a ratio that moves as much.
//!
//! Protocol, one line each way: the server prints `ready <description>` once set up; to each
//! request `train N` or `sample N` it answers the median of N such steps in milliseconds. At
//! end of input it exits.

use anyhow::{Context, Result, anyhow, bail};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::Duration;

/// How long the server may take to set up or to answer one request before we give up.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(600);

/// The step a request asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepKind {
    /// Forward + backward + optimizer step.
    Train,
    /// One denoising forward at batch 1.
    Sample,
}

impl StepKind {
    fn word(self) -> &'static str {
        match self {
            StepKind::Train => "train",
            StepKind::Sample => "sample",
        }
    }
}

/// The training shape the server must build (passed as `--batch`… flags).
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    pub batch: usize,
    pub frames: usize,
    pub channels: usize,
    pub width: usize,
    pub threads: usize,
}

/// A running baseline server.
pub struct Baseline {
    command: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<std::io::Result<String>>,
    /// What the server said about itself after `ready`.
    pub description: String,
}

impl Baseline {
    /// Starts `command` through the shell with the shape's flags appended and waits for its
    /// `ready` line.
    pub fn start(command: &str, shape: Shape) -> Result<Self> {
        let full = format!(
            "{command} --batch {} --frames {} --channels {} --width {} --threads {}",
            shape.batch, shape.frames, shape.channels, shape.width, shape.threads
        );
        let mut child = shell(&full)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("--baseline-cmd: cannot start `{full}`"))?;
        let (stdin, stdout) = (child.stdin.take(), child.stdout.take());
        let Some(stdout) = stdout else {
            bail!("--baseline-cmd: no stdout pipe to `{full}`");
        };
        let (tx, lines) = channel();
        // A reader thread, so that a server that hangs times out instead of hanging us.
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let stop = line.is_err();
                if tx.send(line).is_err() || stop {
                    break;
                }
            }
        });
        let mut baseline = Baseline {
            command: full,
            child,
            stdin,
            lines,
            description: String::new(),
        };
        let first = baseline.answer("setting up")?;
        match first.strip_prefix("ready") {
            Some(rest) => baseline.description = rest.trim().to_string(),
            None => bail!(
                "--baseline-cmd `{}`: expected its first line to be `ready …`, got {first:?}",
                baseline.command
            ),
        }
        Ok(baseline)
    }

    /// The server's median time of `n` steps of `kind`, in ms.
    pub fn time(&mut self, kind: StepKind, n: usize) -> Result<f64> {
        let request = format!("{} {n}", kind.word());
        let stdin = self
            .stdin
            .as_mut()
            .ok_or_else(|| anyhow!("--baseline-cmd `{}`: stdin closed", self.command))?;
        writeln!(stdin, "{request}")
            .and_then(|()| stdin.flush())
            .with_context(|| {
                format!(
                    "--baseline-cmd `{}`: cannot send {request:?} (did it exit?)",
                    self.command
                )
            })?;
        let line = self.answer(&request)?;
        match line.trim().parse::<f64>() {
            Ok(ms) if ms.is_finite() && ms > 0.0 => Ok(ms),
            _ => bail!(
                "--baseline-cmd `{}`: expected a step time in ms in answer to {request:?}, got {line:?}",
                self.command
            ),
        }
    }

    /// The next line from the server, or why there is none.
    fn answer(&mut self, waiting_for: &str) -> Result<String> {
        match self.lines.recv_timeout(ANSWER_TIMEOUT) {
            Ok(Ok(line)) => Ok(line),
            Ok(Err(e)) => Err(e).with_context(|| {
                format!(
                    "--baseline-cmd `{}`: reading its answer to {waiting_for:?}",
                    self.command
                )
            }),
            Err(RecvTimeoutError::Timeout) => bail!(
                "--baseline-cmd `{}`: no answer to {waiting_for:?} within {} s",
                self.command,
                ANSWER_TIMEOUT.as_secs()
            ),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
                bail!(
                    "--baseline-cmd `{}`: it exited ({status}) while we waited for its answer to {waiting_for:?}",
                    self.command
                )
            }
        }
    }
}

impl Drop for Baseline {
    /// Closes the server's input (it exits at end of input) and waits for it; one that does
    /// not exit within a few seconds is killed.
    fn drop(&mut self) {
        self.stdin.take();
        for _ in 0..50 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(unix)]
fn shell(command: &str) -> Command {
    let mut c = Command::new("sh");
    c.arg("-c").arg(command);
    c
}

#[cfg(not(unix))]
fn shell(command: &str) -> Command {
    let mut c = Command::new("cmd");
    c.arg("/C").arg(command);
    c
}

/// Summary of a set of ratios: median, quartiles, extremes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub median: f64,
    pub q1: f64,
    pub q3: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// Of a non-empty set of values (None if empty or any value is not finite).
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        // Linear interpolation between the closest ranks.
        let at = |q: f64| {
            let pos = q * (v.len() - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
        };
        Some(Spread {
            median: at(0.5),
            q1: at(0.25),
            q3: at(0.75),
            min: v[0],
            max: v[v.len() - 1],
        })
    }

    /// As a JSON object.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "median": self.median, "q1": self.q1, "q3": self.q3, "min": self.min, "max": self.max,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_known_values() {
        let s = Spread::of(&[4.0, 1.0, 3.0, 2.0, 5.0]).unwrap();
        assert_eq!(
            (s.median, s.q1, s.q3, s.min, s.max),
            (3.0, 2.0, 4.0, 1.0, 5.0)
        );
        let s = Spread::of(&[1.0, 2.0]).unwrap();
        assert_eq!((s.median, s.q1, s.q3), (1.5, 1.25, 1.75));
        assert_eq!(Spread::of(&[]), None);
        assert_eq!(Spread::of(&[1.0, f64::NAN]), None);
    }

    #[cfg(unix)]
    #[test]
    fn talks_to_a_server_and_reports_what_goes_wrong() {
        let shape = Shape {
            batch: 2,
            frames: 8,
            channels: 3,
            width: 4,
            threads: 1,
        };
        // Echoes its --batch flag's value as every answer: the flags arrive.
        let echo = "f() { echo ready fake; while read kind n; do echo \"$2\"; done; }; f";
        let mut b = Baseline::start(echo, shape).unwrap();
        assert_eq!(b.description, "fake");
        assert_eq!(b.time(StepKind::Train, 1).unwrap(), 2.0);
        assert_eq!(b.time(StepKind::Sample, 3).unwrap(), 2.0);
        drop(b);

        let err = |cmd: &str| match Baseline::start(cmd, shape)
            .and_then(|mut b| b.time(StepKind::Train, 1))
        {
            Ok(v) => panic!("`{cmd}` gave {v}"),
            Err(e) => format!("{e:#}"),
        };
        let e = err("echo hello");
        assert!(e.contains("expected its first line to be `ready"), "{e}");
        let e = err("true");
        assert!(e.contains("exited") && e.contains("setting up"), "{e}");
        let e = err("f() { echo ready; read x; echo soon; }; f");
        assert!(
            e.contains("expected a step time") && e.contains("\"soon\""),
            "{e}"
        );
        let e = err("f() { echo ready; exit 3; }; f");
        assert!(e.contains("train 1"), "{e}");
    }
}
