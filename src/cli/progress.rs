//! Progress of long commands: a bar on a terminal, else a plain line now and then.
//!
//! On a terminal (stderr) an `indicatif` bar. Otherwise (a log file, `nohup`, CI) a
//! line to stderr, `montecarlo: 50/200 runs (25 %), 14 min 5 s elapsed, about 42 min
//! 15 s left`, first after [`FIRST_LINE`] (so that a job of half a minute, a rendered
//! scenario's, shows it is alive early) and then once per `every` at most; a job
//! shorter than [`FIRST_LINE`] prints none.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often a progress line is written when stderr is not a terminal.
pub const LINE_EVERY: Duration = Duration::from_secs(60);

/// When the first progress line is written when stderr is not a terminal (or after
/// `every`, if that is sooner).
pub const FIRST_LINE: Duration = Duration::from_secs(5);

/// A progress report over `len` items (see the module docs).
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    lines: Option<Mutex<Lines>>,
}

struct Lines {
    what: String,
    unit: String,
    len: usize,
    every: Duration,
    /// Delay of the first line: [`FIRST_LINE`], or `every` if sooner.
    first: Duration,
    started: Instant,
    /// When the last line was written; `None` before the first.
    last: Option<Instant>,
    out: Box<dyn Write + Send>,
}

impl Progress {
    /// A bar on a terminal, else lines to stderr (the first after [`FIRST_LINE`], then
    /// every [`LINE_EVERY`]); `what` names
    /// the command, `unit` the items (plural).
    pub fn new(what: &str, unit: &str, len: usize) -> Progress {
        if std::io::stderr().is_terminal() {
            let b = indicatif::ProgressBar::new(len as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
                "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit}, eta {{eta}}"
            )) {
                b.set_style(style);
            }
            Progress {
                bar: Some(b),
                lines: None,
            }
        } else {
            Progress::lines(what, unit, len, LINE_EVERY, Box::new(std::io::stderr()))
        }
    }

    /// Plain lines to `out`: the first after [`FIRST_LINE`] (or `every` if sooner),
    /// then at most one per `every`.
    pub fn lines(
        what: &str,
        unit: &str,
        len: usize,
        every: Duration,
        out: Box<dyn Write + Send>,
    ) -> Progress {
        let now = Instant::now();
        Progress {
            bar: None,
            lines: Some(Mutex::new(Lines {
                what: what.into(),
                unit: unit.into(),
                len,
                every,
                first: every.min(FIRST_LINE),
                started: now,
                last: None,
                out,
            })),
        }
    }

    /// `done` of the items are done.
    pub fn set(&self, done: usize) {
        if let Some(b) = &self.bar {
            b.set_position(done as u64);
        }
        if let Some(m) = &self.lines {
            let mut l = m.lock().unwrap_or_else(|e| e.into_inner());
            let now = Instant::now();
            let due = match l.last {
                None => now.duration_since(l.started) >= l.first,
                Some(last) => now.duration_since(last) >= l.every,
            };
            if due && done < l.len {
                l.last = Some(now);
                let elapsed = now.duration_since(l.started);
                let left = if done > 0 {
                    elapsed.mul_f64((l.len - done) as f64 / done as f64)
                } else {
                    Duration::ZERO
                };
                let line = format!(
                    "{}: {done}/{} {} ({} %), {} elapsed{}",
                    l.what,
                    l.len,
                    l.unit,
                    100 * done / l.len.max(1),
                    human(elapsed),
                    if done > 0 {
                        format!(", about {} left", human(left))
                    } else {
                        String::new()
                    }
                );
                // A progress line that cannot be written is not worth failing the job.
                let _ = writeln!(l.out, "{line}");
            }
        }
    }

    /// Runs `f` (which writes to stderr) with the bar out of the way.
    pub fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        match &self.bar {
            Some(b) => b.suspend(f),
            None => f(),
        }
    }

    /// Clears the bar (the lines need no ending).
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// `1 h 2 min`, `14 min 5 s` or `42 s`.
fn human(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{} h {} min", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{} min {} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

/// Prints a summary line on stdout, or on stderr when stdout carries an output
/// (`--out -`).
pub fn say(to_stderr: bool, line: String) {
    if to_stderr {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    /// A shared buffer the lines are written to.
    #[derive(Clone, Default)]
    struct Sink(Arc<Mutex<Vec<u8>>>);
    impl Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn lines_say_how_far_and_how_long() {
        let sink = Sink::default();
        let p = Progress::lines(
            "montecarlo",
            "runs",
            200,
            Duration::ZERO,
            Box::new(sink.clone()),
        );
        p.set(50);
        p.set(200); // the end prints nothing: the command's own output follows
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(
            text.starts_with("montecarlo: 50/200 runs (25 %), "),
            "{text}"
        );
        assert!(
            text.contains(" elapsed, about ") && text.trim_end().ends_with(" left"),
            "{text}"
        );
        // Rate-limited: none within `every`.
        let quiet = Sink::default();
        let p = Progress::lines(
            "vo",
            "frames",
            10,
            Duration::from_secs(3600),
            Box::new(quiet.clone()),
        );
        for k in 0..10 {
            p.set(k);
        }
        assert!(quiet.0.lock().unwrap().is_empty());
        // The first line comes early (after `first`), the next only after `every`.
        let early = Sink::default();
        let p = Progress::lines(
            "run",
            "frames",
            10,
            Duration::from_secs(3600),
            Box::new(early.clone()),
        );
        assert_eq!(p.lines.as_ref().unwrap().lock().unwrap().first, FIRST_LINE);
        p.lines.as_ref().unwrap().lock().unwrap().first = Duration::ZERO;
        for k in 1..10 {
            p.set(k);
        }
        let text = String::from_utf8(early.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(text.starts_with("run: 1/10 frames (10 %)"), "{text}");
        assert_eq!(human(Duration::from_secs(3725)), "1 h 2 min");
        assert_eq!(human(Duration::from_secs(845)), "14 min 5 s");
        assert_eq!(human(Duration::from_secs(42)), "42 s");
    }
}
