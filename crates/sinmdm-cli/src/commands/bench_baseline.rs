//! A baseline step server that `sinmdm bench step --baseline-cmd` alternates with its own steps
//! (bench/pytorch_pair.py wraps the PyTorch baseline so): each of our steps is compared with the
//! baseline's step next to it in time, so both see the machine at the same moment. On a shared
//! 2-core VM either program's step time moves by a third within minutes; two separate runs of
//! ten steps each, one after the other, then give a ratio that moves as much.
//!
//! Protocol, one line each way: the server prints `ready <description>` once set up; to each
//! request `train N` or `sample N` it runs N such steps, timing each (none untimed), and answers
//! `<request> <median ms>` (e.g. `train 1 812.5`), the request echoed so that a stray line is an
//! error rather than a shifted answer. At end of input it exits.

use anyhow::{Context, Result, anyhow, bail};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::Duration;

/// How long the server may take to set up or to answer one request before we give up.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(600);

/// How long the server may take to exit once its input is closed before it is killed.
const EXIT_TIMEOUT: Duration = Duration::from_secs(5);

/// The step a request asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepKind {
    /// Forward + backward + optimizer step.
    Train,
    /// One denoising forward at batch 1.
    Sample,
}

impl StepKind {
    /// The request's first word.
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
    /// Training batch size.
    pub batch: usize,
    /// Frames per sequence.
    pub frames: usize,
    /// Feature channels.
    pub channels: usize,
    /// Network width.
    pub width: usize,
    /// Threads the server may use (ours: the rayon pool's size).
    pub threads: usize,
}

/// A running baseline server.
pub struct Baseline {
    command: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<std::io::Result<String>>,
    /// How long one answer may take.
    timeout: Duration,
    /// What the server said about itself after `ready`.
    pub description: String,
}

impl Baseline {
    /// Starts `command` through the shell with the shape's flags appended and waits for its
    /// `ready` line.
    pub fn start(command: &str, shape: Shape) -> Result<Self> {
        Self::start_with_timeout(command, shape, ANSWER_TIMEOUT)
    }

    /// [`Baseline::start`] with another limit on each answer (and on setting up).
    fn start_with_timeout(command: &str, shape: Shape, timeout: Duration) -> Result<Self> {
        let full = format!(
            "{command} --batch {} --frames {} --channels {} --width {} --threads {}",
            shape.batch, shape.frames, shape.channels, shape.width, shape.threads
        );
        let mut command = shell(&full);
        // Its own process group, so that stopping it stops what the shell started too.
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut command, 0);
        let mut child = command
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
            timeout,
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
        let ms = line
            .trim()
            .strip_prefix(&request)
            .and_then(|rest| rest.trim().parse::<f64>().ok())
            .filter(|ms| ms.is_finite() && *ms > 0.0);
        match ms {
            Some(ms) => Ok(ms),
            None => bail!(
                "--baseline-cmd `{}`: expected `{request} <ms>` (a positive step time) in answer to {request:?}, got {line:?}",
                self.command
            ),
        }
    }

    /// The next line from the server, or why there is none.
    fn answer(&mut self, waiting_for: &str) -> Result<String> {
        match self.lines.recv_timeout(self.timeout) {
            Ok(Ok(line)) => Ok(line),
            Ok(Err(e)) => Err(e).with_context(|| {
                format!(
                    "--baseline-cmd `{}`: reading its answer to {waiting_for:?}",
                    self.command
                )
            }),
            Err(RecvTimeoutError::Timeout) => bail!(
                "--baseline-cmd `{}`: no answer to {waiting_for:?} within {:.1} s",
                self.command,
                self.timeout.as_secs_f64()
            ),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.stop();
                bail!(
                    "--baseline-cmd `{}`: its output ended ({status}) while we waited for its answer to {waiting_for:?}",
                    self.command
                )
            }
        }
    }

    /// Closes the server's input (it exits at end of input) and waits for it; one that does
    /// not exit within [`EXIT_TIMEOUT`] is killed, with its process group. Says how it ended.
    fn stop(&mut self) -> String {
        self.stdin.take();
        let started = std::time::Instant::now();
        while started.elapsed() < EXIT_TIMEOUT {
            match self.child.try_wait() {
                Ok(Some(status)) => return status.to_string(),
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => return format!("its status unknown: {e}"),
            }
        }
        self.kill_group();
        let _ = self.child.wait();
        format!("killed after {} s", EXIT_TIMEOUT.as_secs())
    }

    /// Kills the server's process group (its shell and what the shell started).
    #[cfg(unix)]
    #[allow(unsafe_code)]
    fn kill_group(&mut self) {
        match i32::try_from(self.child.id()) {
            // SAFETY: killpg takes two integers; the group is the child's own (process_group(0)).
            Ok(pgid) => unsafe {
                libc::killpg(pgid, libc::SIGKILL);
            },
            Err(_) => {
                let _ = self.child.kill();
            }
        }
    }

    /// Kills the server.
    #[cfg(not(unix))]
    fn kill_group(&mut self) {
        let _ = self.child.kill();
    }
}

impl Drop for Baseline {
    /// Stops a server still running (see [`Baseline::stop`]).
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.stop();
        }
    }
}

/// `command` run by the platform's shell.
#[cfg(unix)]
fn shell(command: &str) -> Command {
    let mut c = Command::new("sh");
    c.arg("-c").arg(command);
    c
}

/// `command` run by the platform's shell.
#[cfg(not(unix))]
fn shell(command: &str) -> Command {
    let mut c = Command::new("cmd");
    c.arg("/C").arg(command);
    c
}

#[cfg(test)]
mod tests {
    use super::*;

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
        // Answers with its --batch flag's value: the flags arrive.
        let echo = "f() { echo ready fake; while read kind n; do echo \"$kind $n $2\"; done; }; f";
        let mut b = Baseline::start(echo, shape).unwrap();
        assert_eq!(b.description, "fake");
        assert_eq!(b.time(StepKind::Train, 1).unwrap(), 2.0);
        assert_eq!(b.time(StepKind::Sample, 3).unwrap(), 2.0);
        drop(b);

        let timeout = Duration::from_secs(20);
        let err = |cmd: &str| match Baseline::start_with_timeout(cmd, shape, timeout)
            .and_then(|mut b| b.time(StepKind::Train, 1))
        {
            Ok(v) => panic!("`{cmd}` gave {v}"),
            Err(e) => format!("{e:#}"),
        };
        let e = err("echo hello");
        assert!(e.contains("expected its first line to be `ready"), "{e}");
        let e = err("true");
        assert!(
            e.contains("output ended") && e.contains("setting up"),
            "{e}"
        );
        let e = err("f() { echo ready; read x; echo soon; }; f");
        assert!(
            e.contains("expected `train 1 <ms>`") && e.contains("\"soon\""),
            "{e}"
        );
        // A bare number (an answer without its request) is refused, not taken as the time.
        let e = err("f() { echo ready; read x; echo 12.5; }; f");
        assert!(e.contains("expected `train 1 <ms>`"), "{e}");
        let e = err("f() { echo ready; exit 3; }; f");
        assert!(e.contains("train 1"), "{e}");
        // A server whose output goes elsewhere (the shell replaced by it) ends our pipe at once
        // and then waits for input that never comes: closing its input ends it.
        let started = std::time::Instant::now();
        let e = err("exec sh -c 'read x; echo never' > /dev/null");
        assert!(
            e.contains("output ended") && e.contains("setting up"),
            "{e}"
        );
        assert!(started.elapsed() < timeout, "it waited for the timeout");
        // One that answers nothing times out, with a clear message.
        let quiet = Duration::from_millis(300);
        let e = match Baseline::start_with_timeout("sleep 30; true", shape, quiet) {
            Ok(_) => panic!("`sleep 30` started"),
            Err(e) => format!("{e:#}"),
        };
        assert!(e.contains("no answer to \"setting up\""), "{e}");
    }
}
