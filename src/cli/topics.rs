//! `topics`: what an MCAP recording holds.

use super::emit_output;
use freightsense::io::json::schema;
use freightsense::io::mcap::recording_info;
use freightsense::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// List the channels of an MCAP recording: topic, schema, encodings, message
/// count and time range (log time, ns), read through the whole file.
///
/// Every CRC the file carries is checked (each chunk, the data section, the
/// summary, attachments). A damaged file lists what could be read, with
/// `complete: false` and each damaged place (`damage`: byte offset and what is
/// wrong; a chunk that fails its CRC is skipped, its messages not counted),
/// then fails naming the first (exit 2). A message on a channel that no
/// record declares ends the reading there.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (F.mcap).
    #[arg(value_name = "F.mcap")]
    file: PathBuf,
    /// Do not check CRCs (a file whose CRCs are known to be wrong but whose content is wanted).
    #[arg(long)]
    no_verify: bool,
}

/// The `freightsense.topics.v1` object.
#[derive(Serialize)]
struct TopicsOutput<'a> {
    schema: String,
    file: &'a Path,
    profile: &'a str,
    library: &'a str,
    message_count: u64,
    start_time_ns: Option<u64>,
    end_time_ns: Option<u64>,
    duration_s: Option<f64>,
    channels: Vec<ChannelOutput<'a>>,
    complete: bool,
    damage: Vec<DamageOutput<'a>>,
}

/// One channel of [`TopicsOutput`].
#[derive(Serialize)]
struct ChannelOutput<'a> {
    id: u16,
    topic: &'a str,
    schema: &'a str,
    schema_encoding: &'a str,
    message_encoding: &'a str,
    message_count: u64,
    start_time_ns: Option<u64>,
    end_time_ns: Option<u64>,
}

/// One damaged place of [`TopicsOutput`].
#[derive(Serialize)]
struct DamageOutput<'a> {
    offset_bytes: u64,
    message: &'a str,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let info = recording_info(&a.file, super::crcs(a.no_verify))?;
    let times: Vec<(u64, u64)> = info.channels.iter().filter_map(|c| c.time_range_ns).collect();
    let start = times.iter().map(|t| t.0).min();
    let end = times.iter().map(|t| t.1).max();
    let obj = TopicsOutput {
        schema: schema("topics"),
        file: &a.file,
        profile: &info.profile,
        library: &info.library,
        message_count: info.message_count,
        start_time_ns: start,
        end_time_ns: end,
        duration_s: start.zip(end).map(|(s, e)| (e - s) as f64 * 1e-9),
        channels: info
            .channels
            .iter()
            .map(|c| ChannelOutput {
                id: c.id,
                topic: &c.topic,
                schema: &c.schema,
                schema_encoding: &c.schema_encoding,
                message_encoding: &c.message_encoding,
                message_count: c.message_count,
                start_time_ns: c.time_range_ns.map(|t| t.0),
                end_time_ns: c.time_range_ns.map(|t| t.1),
            })
            .collect(),
        complete: info.damage.is_empty(),
        damage: info.damage.iter().map(|d| DamageOutput { offset_bytes: d.offset, message: &d.message }).collect(),
    };
    emit_output(&obj)?;
    match info.damage.first() {
        None => Ok(ExitCode::SUCCESS),
        Some(d) => {
            let more = match info.damage.len() {
                1 => String::new(),
                n => format!(" (and {} more place{})", n - 1, if n > 2 { "s" } else { "" }),
            };
            Err(Error::format(&a.file, format!("damaged {d}{more}; the channels listed are what could be read")))
        }
    }
}
