//! `--follow`: the frames of a directory as a camera process writes them, in name
//! order, never read half-way.
//!
//! # The writer's convention
//!
//! Write each frame under a temporary name that is not an image name (`f0001.png.tmp`,
//! or a name starting with `.`), then rename it to its final name (`f0001.png`): a
//! rename within one file system is atomic, so a frame seen under its final name is
//! whole, and it is read as soon as it is seen.
//!
//! A writer that writes in place is coped with: a frame is *ready* when its bytes end
//! with the format's end marker (PNG: the `IEND` chunk; JPEG: the `EOI` marker) or,
//! without one (TIFF, or a marker not yet written), once its size and modification
//! time have not changed for [`FollowOptions::settle`]. A ready frame that does not
//! decode is tried again after a further `settle` (at once if it changed), at most
//! [`FollowOptions::retries`] times without a change, then given up with the status `unreadable` (the decoder's message).
//!
//! # Order and what is discarded
//!
//! Frames are taken in file-name order. [`Follower::take`] hands out the *newest* ready
//! frame (or, with `keep_all`, the oldest); the candidates older than it are discarded
//! and reported: `dropped` (ready, but a newer one was taken: the navigator was busy)
//! or `incomplete` (still being written when a newer frame was taken). A file that
//! appears with a name at or before the last frame taken is `out_of_order` (skipped).
//! Memory: the candidates newer than the last frame taken (their names and sizes), the
//! names of the directory's frames at or before it (to tell a late arrival), and one
//! frame's bytes at a time. A scan lists the whole directory (O(files)): a camera that
//! keeps every frame of a long flight should delete frames once taken, or start a new
//! directory now and then.

use crate::error::{Error, Result};
use crate::fsio::{lowercase_extension, IMAGE_EXTENSIONS};
use crate::vision::image::{decode_luminance, Gray};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// How frames are recognised as whole (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowOptions {
    /// Size and modification time unchanged this long make a frame without an end
    /// marker ready; also the wait between decode tries. Default 200 ms.
    pub settle: Duration,
    /// Decode tries of a ready frame before it is given up. Default 5.
    pub retries: u32,
    /// Take the oldest ready frame instead of the newest (never drop: for replays,
    /// where the queue may grow). Default false.
    pub keep_all: bool,
}

impl Default for FollowOptions {
    fn default() -> Self {
        FollowOptions {
            settle: Duration::from_millis(200),
            retries: 5,
            keep_all: false,
        }
    }
}

/// How old the directory's modification time must be before a scan trusts it to
/// mean "nothing new" ([`Follower::scan`]).
pub const QUIET: Duration = Duration::from_millis(100);

/// Why a frame was not navigated (module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Discard {
    Dropped,
    Incomplete,
    OutOfOrder,
    /// Did not decode after the retries (the decoder's message).
    Unreadable(String),
}

impl Discard {
    /// The name written in outputs: `dropped`, `incomplete`, `out_of_order`,
    /// `unreadable`.
    pub fn name(&self) -> &'static str {
        match self {
            Discard::Dropped => "dropped",
            Discard::Incomplete => "incomplete",
            Discard::OutOfOrder => "out_of_order",
            Discard::Unreadable(_) => "unreadable",
        }
    }
}

/// A whole frame, decoded.
#[derive(Debug, Clone)]
pub struct ArrivedFrame {
    /// File name in the directory.
    pub name: String,
    pub path: PathBuf,
    /// When the follower first saw the file under this name.
    pub arrived: Instant,
    /// The bytes read (what `--record` keeps) and the image they decode to.
    pub bytes: Vec<u8>,
    pub image: Gray,
}

/// What a candidate file looked like at the last scan.
#[derive(Debug, Clone)]
struct Candidate {
    first_seen: Instant,
    size: u64,
    mtime: Option<SystemTime>,
    /// Since when size and mtime have not changed.
    stable_since: Instant,
    /// Decode tries that failed, and when the next may be made.
    tries: u32,
    not_before: Instant,
    ended: bool,
}

/// The follower of one directory (module docs).
pub struct Follower {
    dir: PathBuf,
    opts: FollowOptions,
    candidates: BTreeMap<String, Candidate>,
    last_taken: Option<String>,
    /// The names at or before `last_taken` in the directory at the last scan (taken,
    /// discarded or already reported): a name at or before `last_taken` not among them
    /// is out of order.
    old: HashSet<String>,
    /// Unreadable frames after `last_taken` (not candidates again).
    given_up: HashSet<String>,
    /// The directory's modification time at the last listing.
    dir_mtime: Option<SystemTime>,
    /// Discards not yet collected by [`Follower::discards`].
    discarded: Vec<(String, Discard)>,
}

impl Follower {
    /// Follows `dir` (which must exist: an error naming it otherwise).
    pub fn new(dir: &Path, opts: FollowOptions) -> Result<Follower> {
        if !dir.is_dir() {
            return Err(Error::invalid(
                "--frames",
                format!("{} is not a directory", dir.display()),
            ));
        }
        Ok(Follower {
            dir: dir.to_path_buf(),
            opts,
            candidates: BTreeMap::new(),
            last_taken: None,
            old: HashSet::new(),
            given_up: HashSet::new(),
            dir_mtime: None,
            discarded: Vec::new(),
        })
    }

    /// Looks at the directory: new files become candidates, sizes and times are
    /// compared with the last scan. Returns how many candidates there are.
    /// The listing is skipped when nothing can have changed: no candidate is waiting
    /// and the directory's modification time is the last scan's and more than
    /// [`QUIET`] old (a rename into the directory changes it; the margin covers
    /// coarse file-system clocks).
    pub fn scan(&mut self, now: Instant) -> Result<usize> {
        let mtime = std::fs::metadata(&self.dir).and_then(|m| m.modified()).ok();
        let quiet = mtime
            .is_some_and(|m| m.elapsed().is_ok_and(|age| age > QUIET) && Some(m) == self.dir_mtime);
        if quiet && self.candidates.is_empty() {
            return Ok(0);
        }
        self.dir_mtime = mtime;
        let rd = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let mut old = HashSet::with_capacity(self.old.len() + 1);
        for entry in rd {
            let Ok(entry) = entry else { continue };
            let Some(name) = entry.file_name().to_str().map(str::to_string) else {
                continue;
            };
            if !is_frame_name(&name) {
                continue;
            }
            let Ok(meta) = entry.metadata() else { continue };
            if !meta.is_file() {
                continue;
            }
            if self.given_up.contains(&name) {
                continue;
            }
            if self.last_taken.as_ref().is_some_and(|l| name <= *l) {
                if !self.old.contains(&name) {
                    self.discarded.push((name.clone(), Discard::OutOfOrder));
                }
                old.insert(name);
                continue;
            }
            self.observe(name, meta.len(), meta.modified().ok(), now);
        }
        self.old = old;
        Ok(self.candidates.len())
    }

    /// Registers what a scan saw of `name`.
    fn observe(&mut self, name: String, size: u64, mtime: Option<SystemTime>, now: Instant) {
        let path = self.dir.join(&name);
        let c = self.candidates.entry(name).or_insert_with(|| Candidate {
            first_seen: now,
            size,
            mtime,
            stable_since: now,
            tries: 0,
            not_before: now,
            ended: false,
        });
        if c.size != size || c.mtime != mtime {
            c.size = size;
            c.mtime = mtime;
            c.stable_since = now;
            c.ended = false;
            // Changed: worth reading again at once, with a fresh count of tries.
            c.not_before = now;
            c.tries = 0;
        }
        if !c.ended {
            c.ended = has_end_marker(&path);
        }
    }

    /// Whether a candidate may be read now (module docs).
    fn ready(&self, c: &Candidate, now: Instant) -> bool {
        now >= c.not_before
            && c.size > 0
            && (c.ended || now.duration_since(c.stable_since) >= self.opts.settle)
    }

    /// The next frame to navigate, if one is ready (module docs): read and decoded.
    /// A frame that does not decode stays a candidate (tried again after `settle`, at
    /// most `retries` times); the next ready one is tried meanwhile.
    pub fn take(&mut self, now: Instant) -> Option<ArrivedFrame> {
        let mut ready: Vec<String> = self
            .candidates
            .iter()
            .filter(|(_, c)| self.ready(c, now))
            .map(|(n, _)| n.clone())
            .collect();
        if !self.opts.keep_all {
            ready.reverse();
        }
        for name in ready {
            if let Some(frame) = self.read(&name, now) {
                self.discard_before(&name, now);
                self.candidates.remove(&name);
                self.old.insert(name.clone());
                let old = &mut self.old;
                self.given_up
                    .retain(|g| *g > name || !old.insert(g.clone()));
                self.last_taken = Some(name);
                return Some(frame);
            }
        }
        None
    }

    /// Reads and decodes candidate `name`; on failure counts the try (and gives the
    /// frame up after the last).
    fn read(&mut self, name: &str, now: Instant) -> Option<ArrivedFrame> {
        let path = self.dir.join(name);
        let got = crate::fsio::read_bytes(&path)
            .and_then(|bytes| decode_luminance(&bytes, &path).map(|image| (bytes, image)));
        let c = self.candidates.get_mut(name)?;
        match got {
            Ok((bytes, image)) if bytes.len() as u64 == c.size || c.ended => Some(ArrivedFrame {
                name: name.to_string(),
                path,
                arrived: c.first_seen,
                bytes,
                image,
            }),
            Ok(_) => {
                // Changed while read: not settled after all.
                c.stable_since = now;
                None
            }
            Err(e) => {
                c.tries += 1;
                c.not_before = now + self.opts.settle;
                c.ended = false;
                if c.tries >= self.opts.retries.max(1) {
                    self.candidates.remove(name);
                    self.given_up.insert(name.to_string());
                    self.discarded
                        .push((name.to_string(), Discard::Unreadable(e.to_string())));
                }
                None
            }
        }
    }

    /// Discards the candidates before `name`: dropped when ready, else incomplete.
    fn discard_before(&mut self, name: &str, now: Instant) {
        let older: Vec<String> = self
            .candidates
            .range(..name.to_string())
            .map(|(n, _)| n.clone())
            .collect();
        for n in older {
            let c = self.candidates.remove(&n).expect("listed above");
            let why = if self.ready(&c, now) {
                Discard::Dropped
            } else {
                Discard::Incomplete
            };
            self.old.insert(n.clone());
            self.discarded.push((n, why));
        }
    }

    /// The frames given up since the last call, in the order they were given up.
    pub fn discards(&mut self) -> Vec<(String, Discard)> {
        std::mem::take(&mut self.discarded)
    }

    /// The directory followed.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The last frame taken (file name).
    pub fn last_taken(&self) -> Option<&str> {
        self.last_taken.as_deref()
    }
}

/// Whether `name` is a frame's final name: an image extension, not hidden.
pub fn is_frame_name(name: &str) -> bool {
    !name.starts_with('.')
        && IMAGE_EXTENSIONS.contains(&lowercase_extension(Path::new(name)).as_str())
}

/// Whether the file ends with its format's end marker (PNG `IEND` chunk, JPEG `EOI`);
/// `false` for TIFF (no marker) and on any read error.
pub fn has_end_marker(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];
    let ext = lowercase_extension(path);
    let want: &[u8] = match ext.as_str() {
        "png" => &IEND,
        "jpg" | "jpeg" => &[0xFF, 0xD9],
        _ => return false,
    };
    let Ok(mut f) = std::fs::File::open(path) else {
        return false;
    };
    let mut tail = vec![0u8; want.len()];
    f.seek(SeekFrom::End(-(want.len() as i64))).is_ok()
        && f.read_exact(&mut tail).is_ok()
        && tail == want
}
