//! The time of each followed frame, on the frames' clock (s), from the first source
//! that applies:
//!
//! 1. **frames.csv** (`--frames-csv`, or `DIR/frames.csv` when it exists at the start):
//!    a `frame,t_s` file the camera process appends one line to per frame (before or
//!    after the frame itself). It is read incrementally: only whole lines (ending in
//!    `\n`) count. A frame without its row yet waits up to [`CSV_WAIT`] for it, then
//!    is given up (`no_time`).
//! 2. **a frame rate** (`--frame-rate`): frame `k` at `k / rate`, `k` counting every
//!    frame name met in name order (taken or discarded), as `vtrn nav` counts a
//!    directory's images.
//! 3. **arrival**: the time since the run started at which the follower first saw the
//!    file (the runner's monotonic clock).

use crate::error::{Error, FormatKind, Location, Result};
use crate::nav::telemetry::TIME_RANGE;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long a frame waits for its frames.csv row.
pub const CSV_WAIT: Duration = Duration::from_secs(1);
/// Most rows held for frames not yet seen (older ones are forgotten first).
pub const CSV_HELD_ROWS: usize = 100_000;

/// Where frame times come from (module docs).
pub enum FrameClock {
    Csv(CsvTail),
    Rate { hz: f64, next: u64 },
    Arrival { start: Instant },
}

/// What the clock says of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameTime {
    At(f64),
    /// Not yet (frames.csv has no row for it yet).
    Wait,
    /// Given up: no row within [`CSV_WAIT`].
    Missing,
}

impl FrameClock {
    /// The name of the source, for the start-up line: `frames.csv`, `rate`, `arrival`.
    pub fn name(&self) -> &'static str {
        match self {
            FrameClock::Csv(_) => "frames.csv",
            FrameClock::Rate { .. } => "rate",
            FrameClock::Arrival { .. } => "arrival",
        }
    }

    /// The time of frame `name`, first seen at `arrived`, asked at `now`.
    pub fn time_of(&mut self, name: &str, arrived: Instant, now: Instant) -> Result<FrameTime> {
        Ok(match self {
            FrameClock::Csv(tail) => {
                tail.read_new()?;
                match tail.times.remove(name) {
                    Some(t) => FrameTime::At(t),
                    None if now.duration_since(arrived) >= CSV_WAIT => FrameTime::Missing,
                    None => FrameTime::Wait,
                }
            }
            FrameClock::Rate { hz, next } => {
                let t = *next as f64 / *hz;
                *next += 1;
                FrameTime::At(t)
            }
            FrameClock::Arrival { start } => {
                FrameTime::At(arrived.saturating_duration_since(*start).as_secs_f64())
            }
        })
    }

    /// A frame name met without being timed (discarded): counts for the rate's `k`;
    /// its frames.csv row is forgotten.
    pub fn skip(&mut self, name: &str) {
        match self {
            FrameClock::Csv(tail) => {
                tail.times.remove(name);
            }
            FrameClock::Rate { next, .. } => *next += 1,
            FrameClock::Arrival { .. } => {}
        }
    }
}

/// A frames.csv read as it grows.
pub struct CsvTail {
    path: PathBuf,
    /// Bytes consumed (whole lines), and the 1-based number of the next line.
    offset: u64,
    line: usize,
    times: HashMap<String, f64>,
    /// Insertion order of `times`, to forget the oldest beyond [`CSV_HELD_ROWS`].
    order: std::collections::VecDeque<String>,
}

impl CsvTail {
    /// Follows `path` (it may not exist yet: no rows until it does).
    pub fn new(path: &Path) -> CsvTail {
        CsvTail {
            path: path.to_path_buf(),
            offset: 0,
            line: 1,
            times: HashMap::new(),
            order: Default::default(),
        }
    }

    /// Reads the whole lines appended since the last call. The header `frame,t_s` is
    /// required on line 1; a row whose time is not a number in range is an error
    /// naming the file and the line.
    pub fn read_new(&mut self) -> Result<()> {
        use std::io::{Read, Seek, SeekFrom};
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            return Ok(());
        };
        let mut buf = Vec::new();
        f.seek(SeekFrom::Start(self.offset))
            .and_then(|_| f.read_to_end(&mut buf))
            .map_err(|e| Error::io(&self.path, e))?;
        let Some(end) = buf.iter().rposition(|b| *b == b'\n') else {
            return Ok(());
        };
        self.offset += end as u64 + 1;
        let text = String::from_utf8_lossy(&buf[..end]).into_owned();
        for l in text.split('\n') {
            self.row(l.trim_end_matches('\r'))?;
            self.line += 1;
        }
        Ok(())
    }

    /// One line of the file.
    fn row(&mut self, l: &str) -> Result<()> {
        if l.trim().is_empty() {
            return Ok(());
        }
        let bad =
            |kind, why: String| Error::format(&self.path, Location::Line(self.line), kind, why);
        if self.line == 1 {
            if l.trim() != "frame,t_s" {
                return Err(bad(
                    FormatKind::Missing,
                    "the header must be `frame,t_s`".into(),
                ));
            }
            return Ok(());
        }
        let Some((name, t)) = l.split_once(',') else {
            return Err(bad(
                FormatKind::BadValue,
                format!("`{l}`: expected frame,t_s"),
            ));
        };
        let t: f64 = t
            .trim()
            .parse()
            .map_err(|_| bad(FormatKind::BadValue, format!("t_s `{t}` is not a number")))?;
        TIME_RANGE.check_at(&self.path, Location::Line(self.line), t)?;
        self.times.insert(name.trim().to_string(), t);
        self.order.push_back(name.trim().to_string());
        while self.order.len() > CSV_HELD_ROWS {
            if let Some(old) = self.order.pop_front() {
                self.times.remove(&old);
            }
        }
        Ok(())
    }
}
