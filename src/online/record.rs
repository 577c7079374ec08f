//! `--record DIR`: every input kept as it was received, so that `vtrn nav` on the
//! recording gives the online run's estimates again, bit for bit.
//!
//! - `DIR/frames/`: each navigated frame's bytes as read, and `DIR/frames/frames.csv`
//!   (`frame,t_s`: the time it was navigated at);
//! - `DIR/TELEMETRY.csv`: the readings given to the navigator, one row per time (the
//!   canonical values of [`super::order`], so that they read back exactly);
//! - `DIR/discarded/`: the frames not navigated (dropped, incomplete, out of order,
//!   unreadable), as they were when given up, when they could still be read;
//! - `DIR/arrivals.csv` (`what,name,t_s,arrival_s,outcome,detail`): everything that
//!   arrived with its arrival time (s since the run's start) and what became of it
//!   (`navigated`, `given`, `late`, `refused`, a discard reason, `reset`);
//! - `DIR/nav-command.txt`: the `vtrn nav` options that replay the recording.
//!
//! Files are appended and flushed line by line as the run goes (a recording cut short
//! by a crash keeps what was flushed). A write error (a full disk) stops the
//! recording — said once on stderr and in the summary — and the run navigates on.
//! [`Recorder::with_byte_budget`] injects such an error for tests.

use super::order::{Reading, Value};
use crate::error::{Error, Result};
use crate::nav::telemetry::COLUMNS;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The recorder (module docs).
pub struct Recorder {
    dir: PathBuf,
    start: Instant,
    telemetry: File,
    frames_csv: File,
    arrivals: File,
    /// Bytes that may still be written before an injected "disk full" (tests).
    budget: Option<u64>,
    /// Why recording stopped.
    failed: Option<String>,
}

impl Recorder {
    /// Creates `dir` (which must be empty or missing) and its files; `start` is the
    /// run's start (arrival times are relative to it).
    pub fn create(dir: &Path, start: Instant) -> Result<Recorder> {
        if dir.is_dir()
            && std::fs::read_dir(dir)
                .map_err(|e| Error::io(dir, e))?
                .next()
                .is_some()
        {
            return Err(Error::invalid(
                "--record",
                format!(
                    "{} is not empty: a recording goes into a new directory",
                    dir.display()
                ),
            ));
        }
        for d in [dir.to_path_buf(), dir.join("frames"), dir.join("discarded")] {
            crate::fsio::create_dir(&d)?;
        }
        let open = |p: PathBuf| -> Result<File> {
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(&p)
                .map_err(|e| Error::io(&p, e))
        };
        let mut r = Recorder {
            dir: dir.to_path_buf(),
            start,
            telemetry: open(dir.join("TELEMETRY.csv"))?,
            frames_csv: open(dir.join("frames").join("frames.csv"))?,
            arrivals: open(dir.join("arrivals.csv"))?,
            budget: None,
            failed: None,
        };
        r.put(Target::Telemetry, &format!("{}\n", COLUMNS[..10].join(",")));
        r.put(Target::Frames, "frame,t_s\n");
        r.put(Target::Arrivals, "what,name,t_s,arrival_s,outcome,detail\n");
        match &r.failed {
            Some(why) => Err(Error::invalid("--record", why.clone())),
            None => Ok(r),
        }
    }

    /// Makes every write fail once `bytes` more have been written (a full disk).
    pub fn with_byte_budget(mut self, bytes: u64) -> Recorder {
        self.budget = Some(bytes);
        self
    }

    /// Why recording stopped, if it did.
    pub fn failed(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    /// Writes `nav-command.txt` (the offline options that replay this recording).
    pub fn command(&mut self, options: &str) {
        let text = format!(
            "vtrn nav --frames {} --telemetry {} {options}\n",
            self.dir.join("frames").display(),
            self.dir.join("TELEMETRY.csv").display()
        );
        let path = self.dir.join("nav-command.txt");
        self.guarded(|budget| {
            take(budget, text.len())?;
            std::fs::write(&path, &text)
        });
    }

    /// A navigated frame: its bytes, its frames.csv row, its arrival.
    pub fn frame(&mut self, name: &str, t_s: f64, bytes: &[u8], arrived: Instant) {
        let path = self.dir.join("frames").join(name);
        self.guarded(|budget| {
            take(budget, bytes.len())?;
            std::fs::write(&path, bytes)
        });
        self.put(Target::Frames, &format!("{name},{t_s}\n"));
        self.arrival("frame", name, Some(t_s), arrived, "navigated", "");
    }

    /// A frame not navigated: its file kept (when it can still be read) and its arrival.
    pub fn discarded(&mut self, source: &Path, name: &str, why: &str, detail: &str) {
        let to = self.dir.join("discarded").join(name);
        self.guarded(|budget| match std::fs::read(source) {
            Ok(bytes) => {
                take(budget, bytes.len())?;
                std::fs::write(&to, bytes)
            }
            Err(_) => Ok(()),
        });
        self.arrival("frame", name, None, Instant::now(), why, detail);
    }

    /// The readings given to one frame, one TELEMETRY.csv row per time (they come in
    /// time order, and later calls have later times: [`super::order`]).
    pub fn readings(&mut self, readings: &[Reading]) {
        let mut i = 0;
        while i < readings.len() {
            let t = readings[i].t_s;
            let mut cells = vec![String::new(); 10];
            cells[0] = t.to_string();
            while let Some(r) = readings.get(i).filter(|r| r.t_s == t) {
                fill(&mut cells, &r.value);
                self.arrival(r.value.kind_name(), "", Some(t), r.at, "given", "");
                i += 1;
            }
            self.put(Target::Telemetry, &format!("{}\n", cells.join(",")));
        }
    }

    /// One line of arrivals.csv.
    pub fn arrival(
        &mut self,
        what: &str,
        name: &str,
        t_s: Option<f64>,
        at: Instant,
        outcome: &str,
        detail: &str,
    ) {
        let t = t_s.map(|t| t.to_string()).unwrap_or_default();
        let arrival = at.saturating_duration_since(self.start).as_secs_f64();
        let detail = detail.replace([',', '\n', '\r', '"'], " ");
        self.put(
            Target::Arrivals,
            &format!("{what},{name},{t},{arrival},{outcome},{detail}\n"),
        );
    }

    /// Appends `line` to one of the files.
    fn put(&mut self, target: Target, line: &str) {
        let file = match target {
            Target::Telemetry => &mut self.telemetry,
            Target::Frames => &mut self.frames_csv,
            Target::Arrivals => &mut self.arrivals,
        };
        let budget = &mut self.budget;
        if self.failed.is_some() {
            return;
        }
        let r = take(budget, line.len()).and_then(|_| {
            file.write_all(line.as_bytes())?;
            file.flush()
        });
        if let Err(e) = r {
            self.failed = Some(format!("{}: {e}", self.dir.display()));
        }
    }

    /// Runs a write unless recording has stopped; a failure stops it.
    fn guarded(&mut self, f: impl FnOnce(&mut Option<u64>) -> std::io::Result<()>) {
        if self.failed.is_some() {
            return;
        }
        if let Err(e) = f(&mut self.budget) {
            self.failed = Some(format!("{}: {e}", self.dir.display()));
        }
    }
}

#[derive(Clone, Copy)]
enum Target {
    Telemetry,
    Frames,
    Arrivals,
}

/// Spends `n` bytes of an injected budget: an error like a full disk once it is spent.
fn take(budget: &mut Option<u64>, n: usize) -> std::io::Result<()> {
    match budget {
        Some(b) if (*b as usize) < n => {
            *b = 0;
            Err(std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                "no space left on device (injected)",
            ))
        }
        Some(b) => {
            *b -= n as u64;
            Ok(())
        }
        None => Ok(()),
    }
}

/// Puts a reading's cells into a TELEMETRY.csv row ([`COLUMNS`] order, truth left out).
fn fill(cells: &mut [String], v: &Value) {
    match *v {
        Value::Altimeter(a) => cells[1] = a.to_string(),
        Value::Altitude(a) => cells[2] = a.to_string(),
        Value::Euler { deg, .. } => {
            for (i, d) in deg.iter().enumerate() {
                cells[3 + i] = d.to_string();
            }
        }
        Value::Quaternion { raw, .. } => {
            for (i, c) in raw.iter().enumerate() {
                cells[6 + i] = c.to_string();
            }
        }
    }
}
