//! Shards: the K-th of N contiguous time ranges of a batch's window, so that
//! N processes (on one machine or many) each take one and their outputs,
//! concatenated in shard order, are the unsharded run's.
//!
//! The ranges are cut in time, not in frame counts, because a process can
//! find its range from the recording's summary alone (start and end time)
//! without reading the other shards' messages. Every process computes the
//! same integer bounds from the same input, so every frame falls in exactly
//! one shard.

use crate::error::{Error, Result};
use serde::Deserialize;
use serde::Serialize;

/// Which shard of how many (`--shard K/N`, K counted from 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 1 ..= `count`.
    pub index: u32,
    /// How many shards the window is cut into.
    pub count: u32,
}

impl Shard {
    /// Parses `K/N` with 1 ≤ K ≤ N (clap value parser).
    pub fn parse(s: &str) -> std::result::Result<Shard, String> {
        let bad = || format!("expected K/N with 1 ≤ K ≤ N (for example 2/8), got `{s}`");
        let (k, n) = s.trim().split_once('/').ok_or_else(bad)?;
        let (index, count) = (k.trim().parse::<u32>().map_err(|_| bad())?, n.trim().parse::<u32>().map_err(|_| bad())?);
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// This shard's range of the window `[first, last]` (inclusive; times in
    /// ns, or positions for a folder without times).
    pub fn range(self, first: u64, last: u64, by: RangeBy) -> ShardRange {
        let bound = |k: u32| -> u64 {
            let span = u128::from(last.saturating_sub(first)) + 1;
            first + (span * u128::from(k) / u128::from(self.count)) as u64
        };
        ShardRange { shard: self, by, from: bound(self.index - 1), to: bound(self.index), window: [first, last] }
    }
}

/// What a shard's range counts: time, or the frame's place in its folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeBy {
    /// Log time (recordings) or the frame's timestamp (folders), ns.
    TimestampNs,
    /// The frame's position in the folder's window (frames with no time).
    Position,
}

/// One shard's half-open range `[from, to)` of the window `[first, last]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardRange {
    /// Which shard.
    pub shard: Shard,
    /// What the bounds count.
    pub by: RangeBy,
    /// The first time (or position) in this shard.
    pub from: u64,
    /// The first time (or position) past it: the next shard's `from`.
    pub to: u64,
    /// The whole window, first and last time (or position), inclusive.
    pub window: [u64; 2],
}

impl ShardRange {
    /// Whether `t` is this shard's.
    pub fn contains(&self, t: u64) -> bool {
        (self.from..self.to).contains(&t)
    }

    /// Whether a frame at time `t` comes before the range (a warm-up frame;
    /// never for a range by position).
    pub fn before(&self, t: u64) -> bool {
        self.by == RangeBy::TimestampNs && t < self.from
    }

    /// Whether a frame at time `t` comes after the range (never for a range by position).
    pub fn after(&self, t: u64) -> bool {
        self.by == RangeBy::TimestampNs && t >= self.to
    }

    /// Whether `t` is in this shard's range widened by `lead` on both sides
    /// (what a reader must deliver for pairing or warm-up).
    pub fn reaches(&self, t: u64, lead: u64) -> bool {
        t >= self.from.saturating_sub(lead) && t < self.to.saturating_add(lead)
    }
}

/// The shard report (`--shard-report F`): what a shard covered and what it
/// did, for `freightsense merge` to check coverage and join carried state.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardReport {
    /// `freightsense.shard.v1`.
    pub schema: String,
    /// The subcommand that ran.
    pub subcommand: String,
    /// The frame folder or recording read.
    pub input: std::path::PathBuf,
    /// The frames picked before the window was cut (`--start`, `--end`, `--every`).
    pub selection: Selection,
    /// The shard and its range (null when the window held no frame).
    pub range: Option<ShardRange>,
    /// Lines written (frames and error records).
    pub lines: usize,
    /// Of those, error records.
    pub errors: usize,
    /// Wall time of the run, seconds.
    pub seconds: f64,
    /// The first and last frame time written, ns.
    pub first_timestamp_ns: Option<u64>,
    /// See `first_timestamp_ns`.
    pub last_timestamp_ns: Option<u64>,
    /// What a stateful subcommand carries into the next shard (see `merge`).
    pub carry: serde_json::Value,
}

/// What picked a batch's frames before the shards cut them: the shards of
/// one run agree on it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// `--start`, seconds.
    pub start_s: Option<f64>,
    /// `--end`, seconds.
    pub end_s: Option<f64>,
    /// `--every`.
    pub every: u64,
}

/// The schema of a shard report.
pub const SHARD_SCHEMA: &str = "freightsense.shard.v1";

/// Writes `report` to `path` (JSON, one object).
pub fn write_report(path: &std::path::Path, report: &ShardReport) -> Result<()> {
    std::fs::write(path, crate::io::json::pretty(report)).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_k_of_n_counted_from_one() {
        assert_eq!(Shard::parse("2/8"), Ok(Shard { index: 2, count: 8 }));
        assert_eq!(Shard::parse(" 1 / 1 "), Ok(Shard { index: 1, count: 1 }));
        for bad in ["0/4", "5/4", "2", "a/b", "1/0", "-1/3"] {
            let e = Shard::parse(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("1 ≤ K ≤ N"), "{e}");
        }
    }

    #[test]
    fn the_ranges_tile_the_window_and_every_time_has_one_shard() {
        let (first, last) = (1_000_000_007u64, 1_000_000_007 + 9_999);
        for n in [1u32, 2, 3, 7, 64, 20_000] {
            let ranges: Vec<ShardRange> =
                (1..=n).map(|k| Shard { index: k, count: n }.range(first, last, RangeBy::TimestampNs)).collect();
            assert_eq!(ranges[0].from, first);
            assert_eq!(ranges[n as usize - 1].to, last + 1);
            for w in ranges.windows(2) {
                assert_eq!(w[0].to, w[1].from);
            }
            for t in (first..=last).step_by(37).chain([first, last]) {
                assert_eq!(ranges.iter().filter(|r| r.contains(t)).count(), 1, "n={n} t={t}");
            }
        }
        // One frame in the window: exactly one of any count of shards has it.
        for n in [1u32, 2, 4, 9] {
            let have = (1..=n).filter(|&k| Shard { index: k, count: n }.range(5, 5, RangeBy::Position).contains(5));
            assert_eq!(have.count(), 1);
        }
    }
}
