//! A STREAM-like probe of this machine's memory bandwidth, the yardstick of
//! [`super::bound`].
//!
//! Three kernels over `f64` arrays each at least four times the last-level cache
//! (and at least 64 MiB), so that every pass streams from and to DRAM, on the rayon
//! threads the filter step uses (the global pool), split into 64 KiB chunks:
//!
//! - **copy** `b[i] = a[i]` and **scale** `b[i] = q·a[i]`: 16 bytes per element
//!   counted (one read, one write), as STREAM counts them: the write-allocate read of
//!   `b` that a cached store causes is not counted, here or in the step's byte counts;
//! - **read** `Σ a[i]` (8 partial sums): 8 bytes per element.
//!
//! Each kernel runs once untimed, then `repeats` times; the best time gives its
//! bandwidth (GB/s, 10⁹ bytes per second), as STREAM reports. On a shared or busy
//! machine the probe, like the step, measures what the machine gives at that moment:
//! it is taken in the same process right before the step so that both see the same.

use crate::error::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Elements per parallel chunk (64 KiB of f64: below the size at which `memcpy`
/// switches to non-temporal stores, which the step's passes do not use).
const CHUNK: usize = 8192;
/// Smallest array (bytes).
const MIN_ARRAY_BYTES: u64 = 64 << 20;

/// The probe's result.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Bandwidth {
    /// Rayon threads the kernels ran on.
    pub threads: usize,
    /// Last-level cache size (bytes) as the OS reports it ([`llc_bytes`]); `None` when
    /// unknown (then the arrays are [`MIN_ARRAY_BYTES`]-sized, 64 MiB).
    pub llc_bytes: Option<u64>,
    /// Bytes of each of the two arrays.
    pub array_bytes: u64,
    /// `b[i] = a[i]`, GB/s (16 bytes per element).
    pub copy_gbs: f64,
    /// `b[i] = q·a[i]`, GB/s (16 bytes per element).
    pub scale_gbs: f64,
    /// `Σ a[i]`, GB/s (8 bytes per element).
    pub read_gbs: f64,
}

impl Bandwidth {
    /// The bandwidth of a pass that reads and writes (GB/s): the better of copy and
    /// scale, the two STREAM kernels of that shape.
    pub fn read_write_gbs(&self) -> f64 {
        self.copy_gbs.max(self.scale_gbs)
    }
}

/// A cache size as sysfs writes it (`"32768K"`, `"16M"`, `"512"`), in bytes.
pub fn parse_cache_size(s: &str) -> Option<u64> {
    let s = s.trim();
    let (num, mul) = match s.chars().last()? {
        'K' | 'k' => (&s[..s.len() - 1], 1u64 << 10),
        'M' | 'm' => (&s[..s.len() - 1], 1 << 20),
        'G' | 'g' => (&s[..s.len() - 1], 1 << 30),
        _ => (s, 1),
    };
    num.parse::<u64>().ok()?.checked_mul(mul)
}

/// The largest data or unified cache of CPU 0 (bytes), from
/// `/sys/devices/system/cpu/cpu0/cache/index*/{type,size}` (Linux); `None` elsewhere
/// or when sysfs lists none. One instance's size: on a CPU with several L3 slices
/// (chiplets) that is one slice, the cache one thread's working set competes for.
pub fn llc_bytes() -> Option<u64> {
    let dir = std::fs::read_dir("/sys/devices/system/cpu/cpu0/cache").ok()?;
    let mut best = None;
    for e in dir.flatten() {
        let p = e.path();
        let kind = std::fs::read_to_string(p.join("type")).unwrap_or_default();
        if kind.trim() == "Instruction" {
            continue;
        }
        let size = std::fs::read_to_string(p.join("size"))
            .ok()
            .and_then(|s| parse_cache_size(&s));
        best = best.max(size);
    }
    best
}

/// Best wall time (s) of `repeats` runs of `f` after one untimed run.
fn best_of(repeats: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..repeats.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The sum of `a` in 8 independent partial sums (so that the add latency does not
/// bound it).
fn chunk_sum(a: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut it = a.chunks_exact(8);
    for c in &mut it {
        for (s, v) in acc.iter_mut().zip(c) {
            *s += v;
        }
    }
    acc.iter().sum::<f64>() + it.remainder().iter().sum::<f64>()
}

/// Runs the probe (module docs) with arrays of `max(4·LLC, 64 MiB)` bytes, or
/// `array_bytes` when given (tests use a small one), best of `repeats`.
pub fn probe(repeats: usize, array_bytes: Option<u64>) -> Result<Bandwidth> {
    let llc = llc_bytes();
    let bytes = array_bytes.unwrap_or_else(|| llc.map_or(0, |l| 4 * l).max(MIN_ARRAY_BYTES));
    let n = usize::try_from(bytes / 8)
        .ok()
        .filter(|&n| n >= CHUNK)
        .ok_or_else(|| Error::invalid("bandwidth probe", format!("{bytes} bytes per array")))?;
    let a: Vec<f64> = (0..n).map(|i| (i % 1000) as f64 * 1e-3).collect();
    let mut b = vec![0.0f64; n];
    let copy = best_of(repeats, || {
        b.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK))
            .for_each(|(d, s)| d.copy_from_slice(s));
    });
    let q = std::hint::black_box(1.000_000_1);
    let scale = best_of(repeats, || {
        b.par_chunks_mut(CHUNK)
            .zip(a.par_chunks(CHUNK))
            .for_each(|(d, s)| d.iter_mut().zip(s).for_each(|(x, y)| *x = q * y));
    });
    let mut total = 0.0;
    let read = best_of(repeats, || {
        total = a.par_chunks(CHUNK).map(chunk_sum).sum::<f64>();
    });
    std::hint::black_box((total, &b));
    let gbs = |bytes_per: f64, s: f64| n as f64 * bytes_per / s / 1e9;
    Ok(Bandwidth {
        threads: rayon::current_num_threads(),
        llc_bytes: llc,
        array_bytes: n as u64 * 8,
        copy_gbs: gbs(16.0, copy),
        scale_gbs: gbs(16.0, scale),
        read_gbs: gbs(8.0, read),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_sizes_parse_as_sysfs_writes_them() {
        assert_eq!(parse_cache_size("32768K\n"), Some(32 << 20));
        assert_eq!(parse_cache_size("16M"), Some(16 << 20));
        assert_eq!(parse_cache_size("512"), Some(512));
        assert_eq!(parse_cache_size("K"), None);
        assert_eq!(parse_cache_size("x"), None);
    }

    #[test]
    fn the_probe_reports_positive_bandwidths_for_its_arrays() {
        let b = probe(1, Some(1 << 20)).unwrap();
        assert_eq!(b.array_bytes, 1 << 20);
        for v in [b.copy_gbs, b.scale_gbs, b.read_gbs] {
            assert!(v.is_finite() && v > 0.0, "{b:?}");
        }
        assert_eq!(b.read_write_gbs(), b.copy_gbs.max(b.scale_gbs));
        assert!(probe(1, Some(8)).is_err());
    }

    #[test]
    fn chunk_sum_adds_every_element() {
        let v: Vec<f64> = (1..=21).map(f64::from).collect();
        assert_eq!(chunk_sum(&v), 231.0);
    }
}
