//! MCAP recordings through the `mcap` crate: what a recording holds.

use super::messages::{Content, Format, decode_camera_info};
use super::shard::{RangeBy, Shard, ShardRange};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// One channel of a recording and its messages.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Schema name (`sensor_msgs/msg/Image`), empty without a schema.
    pub schema: String,
    /// Schema encoding (`ros2msg`, `jsonschema`, …).
    pub schema_encoding: String,
    /// Message encoding (`cdr`, `json`, …).
    pub message_encoding: String,
    /// Messages on it.
    pub message_count: u64,
    /// Log time of its first and last message, ns.
    pub time_range_ns: Option<(u64, u64)>,
}

impl ChannelInfo {
    /// Its content and serialisation, or why they are not ones read here.
    pub fn format(&self) -> std::result::Result<Format, String> {
        Format::of(&self.schema, &self.message_encoding)
    }
}

/// What a recording holds, as far as it could be read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordingInfo {
    /// The header's profile (`ros2`, …).
    pub profile: String,
    /// The header's writer library.
    pub library: String,
    /// Channels by id.
    pub channels: Vec<ChannelInfo>,
    /// Messages in all.
    pub message_count: u64,
    /// Where the file is damaged, in file order: chunks that failed their
    /// CRC (their messages not counted above), then possibly the place where
    /// reading had to stop (the channels above are those before it).
    pub damage: Vec<Damage>,
}

/// The eight bytes every MCAP file starts with.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// True for a file that starts with the MCAP magic.
pub fn is_mcap(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head)).is_ok() && head == MAGIC
}

/// The file and its map into memory, refused when it does not start with the MCAP magic.
fn open_map(path: &Path) -> Result<(std::fs::File, memmap2::Mmap)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // SAFETY: the map is read only; a file changed under it gives wrong bytes, not unsafety in this reader.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
        return Err(Error::format(path, "not an MCAP file (no MCAP magic at its start)"));
    }
    Ok((file, map))
}

/// Whether a reader checks the CRCs a recording carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Crcs {
    /// Check every CRC the file carries (chunks, data section, summary, attachments): the default.
    #[default]
    Verify,
    /// Trust the bytes as they are (`--no-verify`).
    Skip,
}

/// One place where a recording is damaged.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte offset of the record (a chunk, or where reading stopped).
    pub offset: u64,
    /// What is wrong there.
    pub message: String,
    /// For a chunk the reading went on past: the log times of its first and last message, ns.
    pub chunk_ns: Option<(u64, u64)>,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at byte {}: {}", self.offset, self.message)
    }
}

/// Lists the channels of an MCAP file by reading it through (chunks
/// decompressed one at a time, so memory stays bounded by a chunk), checking
/// every CRC it carries unless `crcs` is [`Crcs::Skip`]. A file that is not
/// MCAP is an error. A chunk that fails its CRC or does not decompress is
/// damage and its messages are not counted; reading goes on after it. Any
/// other damage (a truncated file, a record that does not parse, a message
/// on a channel no record declares) ends the reading: the channels are those
/// before it.
pub fn recording_info(path: &Path, crcs: Crcs) -> Result<RecordingInfo> {
    let (file, _) = open_map(path)?;
    let mut info = RecordingInfo::default();
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let mut walk = Walk::new(&file, path, crcs, true);
    while let Some(item) = walk.next() {
        let (at, record) = match item {
            Ok(r) => r,
            Err(d) => {
                info.damage.push(d);
                continue;
            }
        };
        match record {
            mcap::records::Record::Header(h) => {
                info.profile = h.profile;
                info.library = h.library;
            }
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            mcap::records::Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => Some(Default::default()),
                    id => schemas.get(&id).cloned(),
                };
                let Some((schema, schema_encoding)) = schema else {
                    walk.stop(Damage {
                        offset: at,
                        message: format!(
                            "channel {} (`{}`) names schema {}, which no record declares",
                            c.id, c.topic, c.schema_id
                        ),
                        chunk_ns: None,
                    });
                    continue;
                };
                channels.entry(c.id).or_insert(ChannelInfo {
                    id: c.id,
                    topic: c.topic,
                    schema,
                    schema_encoding,
                    message_encoding: c.message_encoding,
                    message_count: 0,
                    time_range_ns: None,
                });
            }
            mcap::records::Record::Message { header, .. } => {
                let Some(c) = channels.get_mut(&header.channel_id) else {
                    walk.stop(undeclared(at, header.channel_id));
                    continue;
                };
                info.message_count += 1;
                c.message_count += 1;
                let t = header.log_time;
                c.time_range_ns = Some(c.time_range_ns.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
            }
            _ => {}
        }
    }
    info.channels = channels.into_values().collect();
    Ok(info)
}

/// The damage of a message on a channel no record declares (the reference reader refuses such a file).
fn undeclared(offset: u64, channel_id: u16) -> Damage {
    let message = format!("a message on channel id {channel_id}, which no channel record declares");
    Damage { offset, message, chunk_ns: None }
}

/// The records of a file in file order, chunks opened, each with the byte
/// offset of the top-level record it came from; read from the file as pulled
/// (one chunk in memory at a time). A chunk that fails its CRC or does not
/// decompress is one `Err` and the walk goes on after it; any other damage
/// is a last `Err`.
struct Walk<'f> {
    file: &'f std::fs::File,
    path: &'f Path,
    reader: mcap::sans_io::linear_reader::LinearReader,
    crcs: Crcs,
    /// Bytes handed to the reader so far.
    fed: u64,
    /// Offset of the next top-level record.
    offset: u64,
    pending: std::collections::VecDeque<(u64, mcap::records::Record<'static>)>,
    done: bool,
    stopped: Option<Damage>,
}

impl<'f> Walk<'f> {
    /// A walk over `file`; `summary_crc`: whether the summary section's CRC is checked too.
    fn new(file: &'f std::fs::File, path: &'f Path, crcs: Crcs, summary_crc: bool) -> Self {
        use mcap::sans_io::linear_reader::{LinearReader, LinearReaderOptions};
        let verify = crcs == Crcs::Verify;
        // No record can be longer than the file: a damaged length is refused, not allocated.
        let len = file.metadata().map_or(u64::MAX, |m| m.len());
        let options = LinearReaderOptions::default()
            .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX))
            .with_emit_chunks(true)
            .with_validate_data_section_crc(verify)
            .with_validate_summary_section_crc(verify && summary_crc);
        Walk {
            file,
            path,
            reader: LinearReader::new_with_options(options),
            crcs,
            fed: 0,
            offset: MAGIC.len() as u64,
            pending: Default::default(),
            done: false,
            stopped: None,
        }
    }

    /// Ends the walk with `damage` as its last item (found by the caller: an undeclared channel, say).
    fn stop(&mut self, damage: Damage) {
        self.pending.clear();
        self.done = true;
        self.stopped = Some(damage);
    }
}

impl Iterator for Walk<'_> {
    type Item = std::result::Result<(u64, mcap::records::Record<'static>), Damage>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::records::op;
        use mcap::sans_io::linear_reader::LinearReadEvent;
        use std::os::unix::fs::FileExt;
        loop {
            if let Some(r) = self.pending.pop_front() {
                return Some(Ok(r));
            }
            if let Some(d) = self.stopped.take() {
                return Some(Err(d));
            }
            if self.done {
                return None;
            }
            let fatal = |offset, e: &dyn std::fmt::Display| Damage { offset, message: e.to_string(), chunk_ns: None };
            match self.reader.next_event() {
                None => self.done = true,
                Some(Err(e)) => self.stop(fatal(self.offset, &e)),
                Some(Ok(LinearReadEvent::ReadRequest(want))) => {
                    // At most 1 MiB at a time: the reader asks again for the rest.
                    let dst = self.reader.insert(want.clamp(1 << 16, 1 << 20));
                    match self.file.read_at(dst, self.fed) {
                        Ok(got) => {
                            self.fed += got as u64;
                            self.reader.notify_read(got);
                        }
                        Err(e) => self.stop(fatal(self.fed, &format_args!("{}: {e}", self.path.display()))),
                    }
                }
                Some(Ok(LinearReadEvent::Record { data, opcode })) => {
                    let at = self.offset;
                    self.offset += 9 + data.len() as u64;
                    match opcode {
                        op::CHUNK => match chunk_records(data, self.crcs) {
                            Ok(records) => self.pending.extend(records.into_iter().map(|r| (at, r))),
                            Err((message, times)) => {
                                // Unparsable times still mark the chunk as one the walk went past.
                                let chunk_ns = Some(times.unwrap_or((0, 0)));
                                return Some(Err(Damage { offset: at, message, chunk_ns }));
                            }
                        },
                        // The crate checks an attachment's CRC as it parses it; nothing here reads attachments.
                        op::ATTACHMENT if self.crcs == Crcs::Skip => {}
                        _ => match check_record(opcode, data)
                            .and_then(|()| mcap::parse_record(opcode, data).map_err(|e| e.to_string()))
                        {
                            Ok(r) => return Some(Ok((at, r.into_owned()))),
                            Err(e) => self.stop(fatal(at, &e)),
                        },
                    }
                }
            }
        }
    }
}

/// The largest chunk read, uncompressed, bytes: a damaged size field must not
/// become an allocation; recorders close chunks at a few MiB.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// The records inside one chunk record's body, decompressed here (zstd,
/// lz4 or none) and their CRC checked (unless skipped); `Err` says why the
/// chunk cannot be trusted, with its messages' log-time range when its header
/// could be read.
type ChunkFailure = (String, Option<(u64, u64)>);
fn chunk_records(body: &[u8], crcs: Crcs) -> std::result::Result<Vec<mcap::records::Record<'static>>, ChunkFailure> {
    use mcap::records::{Record, op};
    let parsed =
        check_record(op::CHUNK, body).and_then(|()| mcap::parse_record(op::CHUNK, body).map_err(|e| e.to_string()));
    let (header, data) = match parsed {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err(("a chunk that is not one".into(), None)),
        Err(e) => return Err((format!("a chunk that does not parse: {e}"), None)),
    };
    let times = (header.message_start_time, header.message_end_time);
    let failed =
        |e: String| (format!("a damaged chunk (messages logged {}..{} ns): {e}", times.0, times.1), Some(times));
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_BYTES {
        return Err(failed(format!(
            "it declares {size} bytes uncompressed, more than the {MAX_CHUNK_BYTES} read here"
        )));
    }
    // The records' bytes once decompressed: checked for size and CRC, then split.
    let open = |records: &[u8]| {
        if records.len() as u64 != size {
            return Err(failed(format!("{} bytes uncompressed where its header says {size}", records.len())));
        }
        let saved = header.uncompressed_crc;
        if crcs == Crcs::Verify && saved != 0 {
            let calculated = crc32fast::hash(records);
            if calculated != saved {
                return Err(failed(format!("its CRC fails (saved {saved:#010x}, calculated {calculated:#010x})")));
            }
        }
        records_in(records).map_err(failed)
    };
    // A declared size within a plausible ratio of the compressed bytes is
    // decoded in one call into this thread's reused buffer (no fresh pages
    // per frame, one decoder context); a larger claim is streamed into a
    // buffer that grows only with what the data really holds.
    let plausible = data.len().saturating_mul(64).saturating_add(4096);
    let streamed = |reader: &mut dyn std::io::Read, name: &str| {
        ZSTD.with_borrow_mut(|(_, buf)| {
            buf.clear();
            buf.reserve((size as usize).min(plausible));
            std::io::Read::read_to_end(&mut std::io::Read::take(reader, size + 1), buf)
                .map_err(|e| failed(format!("{name}: {e}")))?;
            open(buf)
        })
    };
    match header.compression.as_str() {
        "" => open(&data),
        "zstd" if size as usize <= plausible => ZSTD.with_borrow_mut(|(decoder, buf)| {
            let decoder = match decoder {
                Some(d) => d,
                None => decoder.insert(zstd::bulk::Decompressor::new().map_err(|e| failed(format!("zstd: {e}")))?),
            };
            buf.clear();
            buf.reserve(size as usize);
            decoder.decompress_to_buffer(&data[..], buf).map_err(|e| failed(format!("zstd: {e}")))?;
            open(buf)
        }),
        "zstd" => {
            let mut d =
                zstd::stream::read::Decoder::with_buffer(&data[..]).map_err(|e| failed(format!("zstd: {e}")))?;
            streamed(&mut d, "zstd")
        }
        "lz4" => {
            let mut d = lz4::Decoder::new(&data[..]).map_err(|e| failed(format!("lz4: {e}")))?;
            streamed(&mut d, "lz4")
        }
        other => Err(failed(format!("compression `{other}` is not read here (zstd, lz4 or none)"))),
    }
}

thread_local! {
    /// Each reading thread's zstd context and its buffer for a chunk's
    /// records (zstd or lz4), reused chunk after chunk.
    static ZSTD: std::cell::RefCell<(Option<zstd::bulk::Decompressor<'static>>, Vec<u8>)> = const { std::cell::RefCell::new((None, Vec::new())) };
}

/// The records laid one after another in `data` (a chunk's content or the
/// summary section), as (opcode, body), each body's lengths checked before
/// anything parses it; the first record that does not fit ends it with `Err`.
fn record_bodies(data: &[u8]) -> impl Iterator<Item = std::result::Result<(u8, &[u8]), String>> {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        if at >= data.len() {
            return None;
        }
        let Some(head) = data.get(at..at + 9) else {
            let err = format!("a record cut short at byte {at} of the chunk");
            at = data.len();
            return Some(Err(err));
        };
        let len = u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
        let end = usize::try_from(len).ok().and_then(|l| (at + 9).checked_add(l)).filter(|&e| e <= data.len());
        let Some(end) = end else {
            let err = format!("a record at byte {at} of the chunk claims {len} bytes, more than the chunk holds");
            at = data.len();
            return Some(Err(err));
        };
        let (opcode, body) = (head[0], &data[at + 9..end]);
        at = end;
        Some(check_record(opcode, body).map(|()| (opcode, body)))
    })
}

/// The records laid one after another in `data`, checked and parsed.
fn records_in(data: &[u8]) -> std::result::Result<Vec<mcap::records::Record<'static>>, String> {
    record_bodies(data)
        .map(|r| {
            r.and_then(|(op, body)| mcap::parse_record(op, body).map(|r| r.into_owned()).map_err(|e| e.to_string()))
        })
        .collect()
}

/// Checks every length-prefixed string and byte run of a record against its
/// body before the `mcap` crate parses it (the crate allocates a string at
/// the length it claims, up to 4 GiB, before finding it is not there).
fn check_record(opcode: u8, body: &[u8]) -> std::result::Result<(), String> {
    use mcap::records::op;
    /// A field of a record, as far as its length goes.
    #[derive(Clone, Copy)]
    enum F {
        /// So many bytes.
        Fixed(usize),
        /// A u32 length and that many bytes (a string, a blob, a map of numbers).
        Str,
        /// A u32 byte length holding string → string pairs (read pair by
        /// pair until the length is reached, so the last pair may run past it).
        StrMap,
        /// A u32 byte length holding entries of this many bytes (read whole, as `StrMap`).
        IntMap(usize),
        /// A u64 length and that many bytes.
        Blob64,
    }
    use F::*;
    let layout: &[F] = match opcode {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[Fixed(2), Str, Str, Str],
        op::CHANNEL => &[Fixed(4), Str, Str, StrMap],
        op::CHUNK => &[Fixed(28), Str, Blob64],
        op::CHUNK_INDEX => &[Fixed(32), IntMap(10), Fixed(8), Str, Fixed(16)],
        op::ATTACHMENT => &[Fixed(16), Str, Str, Blob64, Fixed(4)],
        op::ATTACHMENT_INDEX => &[Fixed(40), Str, Str],
        op::METADATA => &[Str, StrMap],
        op::METADATA_INDEX => &[Fixed(16), Str],
        _ => return Ok(()),
    };
    fn u32_at(b: &[u8], at: usize) -> Option<usize> {
        Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize)
    }
    let short = || format!("a record (opcode {opcode:#04x}) whose lengths run past its {} bytes", body.len());
    let mut at = 0usize;
    for f in layout {
        at = match *f {
            Fixed(n) => at + n,
            Str => at + 4 + u32_at(body, at).ok_or_else(short)?,
            Blob64 => {
                let n =
                    body.get(at..at + 8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes).ok_or_else(short)?;
                at + 8 + usize::try_from(n).map_err(|_| short())?.min(body.len())
            }
            StrMap => {
                let end = at + 4 + u32_at(body, at).ok_or_else(short)?;
                let mut k = at + 4;
                while k < end {
                    k += 4 + u32_at(body, k).ok_or_else(short)?;
                    k += 4 + u32_at(body, k).ok_or_else(short)?;
                }
                k
            }
            IntMap(entry) => at + 4 + u32_at(body, at).ok_or_else(short)?.div_ceil(entry) * entry,
        };
        if at > body.len() {
            return Err(short());
        }
    }
    Ok(())
}

/// The footer record at its fixed place before the closing magic: (its
/// offset, `summary_start`, `summary_crc`), `None` when none is there.
fn footer(map: &[u8]) -> Option<(usize, u64, u32)> {
    // Opcode, length (20), summary_start u64, summary_offset_start u64, summary_crc u32.
    let at = map.len().checked_sub(MAGIC.len() + 29).filter(|&f| f >= MAGIC.len())?;
    let f = &map[at..at + 29];
    let le64 = |b: &[u8]| b.try_into().map(u64::from_le_bytes).unwrap_or(0);
    if f[0] != mcap::records::op::FOOTER || le64(&f[1..9]) != 20 {
        return None;
    }
    Some((at, le64(&f[9..17]), f[25..29].try_into().map(u32::from_le_bytes).unwrap_or(0)))
}

/// The summary section, `None` without one or when it does not parse; no
/// record in it may claim more bytes than the file holds (the crate's own
/// `Summary::read` allocates what a damaged length says).
fn read_summary(map: &[u8]) -> Option<mcap::Summary> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    // Every record from the footer's summary start to the footer is checked first.
    let (footer_at, start, _) = footer(map)?;
    if start == 0 {
        return None;
    }
    for r in record_bodies(map.get(usize::try_from(start).ok()?..footer_at)?) {
        r.ok()?;
    }
    let options = SummaryReaderOptions::default().with_file_size(map.len() as u64).with_record_length_limit(map.len());
    let mut reader = SummaryReader::new_with_options(options);
    let mut pos = 0usize;
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let n = n.min(map.len().saturating_sub(pos));
                let dst = reader.insert(n);
                dst.copy_from_slice(&map[pos..pos + n]);
                pos += n;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let to = match to {
                    std::io::SeekFrom::Start(o) => o,
                    std::io::SeekFrom::End(o) => (map.len() as u64).checked_add_signed(o)?,
                    std::io::SeekFrom::Current(o) => (pos as u64).checked_add_signed(o)?,
                };
                pos = usize::try_from(to).ok()?.min(map.len());
                reader.notify_seeked(pos as u64);
            }
        }
    }
    reader.finish()
}

/// The footer's summary CRC checked against the bytes it covers (the summary
/// section and the footer up to the CRC); `Ok` when it matches, is 0 (none
/// recorded) or the file has no footer where one should be (the reader names that).
fn check_summary_crc(map: &[u8]) -> std::result::Result<(), Damage> {
    let Some((footer_at, summary_start, saved)) = footer(map) else {
        return Ok(());
    };
    if saved == 0 {
        return Ok(());
    }
    let start = if summary_start == 0 { footer_at as u64 } else { summary_start };
    if start > footer_at as u64 {
        let message = format!("the footer puts the summary at byte {start}, past the footer");
        return Err(Damage { offset: footer_at as u64, message, chunk_ns: None });
    }
    let calculated = crc32fast::hash(&map[start as usize..footer_at + 25]);
    if calculated != saved {
        return Err(Damage {
            offset: start,
            message: format!("the summary section fails its CRC (saved {saved:#010x}, calculated {calculated:#010x})"),
            chunk_ns: None,
        });
    }
    Ok(())
}

/// The channels of a recording: from its summary section when it has one
/// (no chunk is decompressed), else by reading it through; and the log time
/// of its first message, when known.
/// The channels, and the first and last message time of the whole recording.
#[allow(clippy::type_complexity)]
fn channel_list(
    path: &Path,
    summary: Option<&mcap::Summary>,
    crcs: Crcs,
) -> Result<(Vec<ChannelInfo>, Option<(u64, u64)>)> {
    // A summary without the channel records its statistics count cannot list them.
    if let Some(summary) = summary
        && let Some(stats) = &summary.stats
        && summary.channels.len() == stats.channel_count as usize
    {
        let mut list: Vec<ChannelInfo> = summary
            .channels
            .values()
            .map(|c| ChannelInfo {
                id: c.id,
                topic: c.topic.clone(),
                schema: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                message_count: stats.channel_message_counts.get(&c.id).copied().unwrap_or(0),
                time_range_ns: None,
            })
            .collect();
        list.sort_by_key(|c| c.id);
        let span = (stats.message_count > 0).then_some((stats.message_start_time, stats.message_end_time));
        return Ok((list, span));
    }
    let channels = recording_info(path, crcs)?.channels;
    let start = channels.iter().filter_map(|c| c.time_range_ns.map(|r| r.0)).min();
    let end = channels.iter().filter_map(|c| c.time_range_ns.map(|r| r.1)).max();
    Ok((channels, start.zip(end)))
}

/// Which messages of a channel a batch takes: a time window in seconds from
/// the recording's (or folder's) first message, every N-th message in it,
/// and of those one shard's time range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Skip messages before this many seconds after the first one.
    pub start_s: Option<f64>,
    /// Skip messages after this many seconds after the first one.
    pub end_s: Option<f64>,
    /// Keep every N-th message inside the window (1 = all).
    pub every: usize,
    /// Keep only this shard's time range of the window (`--shard K/N`).
    pub shard: Option<Shard>,
    /// How far past the shard's range (both sides, ns) messages are still
    /// delivered: what the caller pairs or warms up on, and then cuts to the
    /// range itself with [`ShardRange::contains`]. 0 for a single stream.
    pub lead_ns: u64,
    /// Whether the caller counts the messages from the window's start (it
    /// takes every N-th itself): a shard then delivers everything before its
    /// range too.
    pub counted: bool,
}

impl Default for Window {
    fn default() -> Self {
        Window { start_s: None, end_s: None, every: 1, shard: None, lead_ns: 0, counted: false }
    }
}

impl Window {
    /// Whether a message at `t_ns` is inside the window, for a recording that starts at `origin_ns`.
    pub fn contains(&self, t_ns: u64, origin_ns: u64) -> bool {
        let dt = t_ns.saturating_sub(origin_ns) as f64 * 1e-9;
        self.start_s.is_none_or(|s| dt >= s) && self.end_s.is_none_or(|e| dt <= e)
    }

    /// The window to read two streams through before pairing them (every
    /// message; the pairing takes every N-th colour frame): a shard reaches
    /// `tolerance_ns` past its range for the nearest depth frame, and back to
    /// the window's start when colour frames must be counted from there.
    pub fn for_pairs(&self, tolerance_ns: u64) -> Window {
        Window { every: 1, lead_ns: tolerance_ns, counted: self.every > 1, ..*self }
    }

    /// Whether a shard needs the messages before its range (they are counted).
    fn counts_before(&self) -> bool {
        self.every > 1 || self.counted
    }

    /// The frames of a folder inside the window (times from the first frame's), every N-th.
    pub fn frames(&self, frames: Vec<super::frames::FrameFile>) -> Vec<super::frames::FrameFile> {
        self.select(frames).0
    }

    /// [`Window::frames`], cut to the shard's range (widened by `lead_ns`),
    /// and that range. The range is cut over the window's frames, every N-th
    /// taken first, so the shards together hold exactly the unsharded
    /// selection; by time when every frame has one, else by position.
    pub fn select(&self, frames: Vec<super::frames::FrameFile>) -> (Vec<super::frames::FrameFile>, Option<ShardRange>) {
        let origin = frames.iter().filter_map(|f| f.timestamp_ns).min().unwrap_or(0);
        let selected: Vec<_> = frames
            .into_iter()
            .filter(|f| f.timestamp_ns.is_none_or(|t| self.contains(t, origin)))
            .enumerate()
            .filter(|(k, _)| k.is_multiple_of(self.every.max(1)))
            .map(|(_, f)| f)
            .collect();
        let Some(shard) = self.shard else { return (selected, None) };
        if selected.is_empty() {
            return (selected, None);
        }
        let times: Option<Vec<u64>> = selected.iter().map(|f| f.timestamp_ns).collect();
        let (keys, by, lead) = match times {
            Some(t) => (t, RangeBy::TimestampNs, self.lead_ns),
            None => ((0..selected.len() as u64).collect(), RangeBy::Position, 0),
        };
        let (first, last) = (keys.iter().copied().min().unwrap_or(0), keys.iter().copied().max().unwrap_or(0));
        let range = shard.range(first, last, by);
        let kept = selected.into_iter().zip(keys).filter(|(_, t)| range.reaches(*t, lead)).map(|(f, _)| f).collect();
        (kept, Some(range))
    }
}

/// One message of the channels being read: which, its log time and its encoded bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Its channel's place in the channels asked for (0 for a single channel).
    pub stream: usize,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// The message as recorded (CDR for the ROS 2 profile), or the damage
    /// that lost it (a chunk that failed its CRC).
    pub data: std::result::Result<Vec<u8>, String>,
}

impl Message {
    /// The message's bytes, or the damage that lost them as a format error of `label`.
    pub fn payload(&self, label: &Path) -> Result<&[u8]> {
        self.data.as_deref().map_err(|e| Error::format(label, format!("the recording is damaged here: {e}")))
    }
}

/// A recording opened for reading: the file, its channels and its start.
pub struct Recording {
    path: std::path::PathBuf,
    file: std::fs::File,
    /// File length, bytes.
    len: u64,
    /// The summary section, when the file has one.
    summary: Option<mcap::Summary>,
    channels: Vec<ChannelInfo>,
    /// The first and last message time on any topic.
    span_ns: Option<(u64, u64)>,
    crcs: Crcs,
    summary_damage: Option<Damage>,
}

impl Recording {
    /// Opens `path` with every CRC checked, refusing a file that is not MCAP.
    pub fn open(path: &Path) -> Result<Recording> {
        Recording::open_with(path, Crcs::Verify)
    }

    /// Opens `path`, checking CRCs as `crcs` says. A summary that fails its
    /// CRC is not used: the file is then read through as it lies (its chunks
    /// still checked), and [`Recording::summary_damage`] says why.
    pub fn open_with(path: &Path, crcs: Crcs) -> Result<Recording> {
        let (file, map) = open_map(path)?;
        let summary_damage = match crcs {
            Crcs::Verify => check_summary_crc(&map).err(),
            Crcs::Skip => None,
        };
        // Only the summary is read through the map; messages are read from the file as pulled.
        let summary = if summary_damage.is_some() { None } else { read_summary(&map) };
        let (channels, span_ns) = channel_list(path, summary.as_ref(), crcs)?;
        let len = map.len() as u64;
        Ok(Recording { path: path.to_path_buf(), file, len, summary, channels, span_ns, crcs, summary_damage })
    }

    /// Whether messages are read through the chunk index (in log-time
    /// order) rather than through the file as it lies (in file order): a
    /// file without a summary with chunk indexes, or whose summary the
    /// `mcap` crate cannot read, is read through.
    pub fn is_indexed(&self) -> bool {
        self.summary.as_ref().is_some_and(|s| !s.chunk_indexes.is_empty())
    }

    /// Why the summary section was not used, when it failed its CRC.
    pub fn summary_damage(&self) -> Option<&Damage> {
        self.summary_damage.as_ref()
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its channels, by id.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// Whether `topic` carries messages of one of `contents` (in a format read here).
    pub fn has(&self, contents: &[Content], topic: &str) -> bool {
        self.channels
            .iter()
            .any(|c| c.topic == topic && c.message_count > 0 && c.format().is_ok_and(|f| contents.contains(&f.content)))
    }

    /// The channel of one of `contents` on `topic`, or without a topic on
    /// `default` (or, with `any_without_topic`, the first such channel), and
    /// its format. An unknown topic is an error listing the topics that
    /// carry such content; a topic in a schema or encoding not read here is
    /// an error naming them.
    pub fn channel(
        &self,
        contents: &[Content],
        topic: Option<&str>,
        default: &str,
        any_without_topic: bool,
    ) -> Result<(&ChannelInfo, Format)> {
        let path = &self.path;
        let want = topic.unwrap_or(default);
        let candidates: Vec<(&ChannelInfo, Format)> = self
            .channels
            .iter()
            .filter(|c| c.message_count > 0)
            .filter_map(|c| c.format().ok().filter(|f| contents.contains(&f.content)).map(|f| (c, f)))
            .collect();
        let channel = candidates.iter().find(|c| c.0.topic == want).or(if topic.is_none() && any_without_topic {
            candidates.first()
        } else {
            None
        });
        if let Some(&(channel, format)) = channel {
            return Ok((channel, format));
        }
        let what: Vec<&str> = contents.iter().flat_map(|c| c.schemas()).collect();
        if let Some(other) = self.channels.iter().find(|c| c.topic == want) {
            let why = match other.format() {
                Err(e) => format!("is not read as {}: {e}", what.join(" or ")),
                Ok(f) if contents.contains(&f.content) => "has no message".to_string(),
                Ok(_) => format!("is not read as {}: it carries `{}`", what.join(" or "), other.schema),
            };
            return Err(Error::format(path, format!("`{want}` {why}")));
        }
        let names: Vec<&str> = candidates.iter().map(|c| c.0.topic.as_str()).collect();
        Err(Error::format(
            path,
            format!("no {} on `{want}`; the recording has it on: [{}]", what.join(" or "), names.join(", ")),
        ))
    }

    /// The image channel (raw or compressed) on `topic` (default `default`), and its format.
    pub fn image_channel(&self, topic: Option<&str>, default: &str) -> Result<(&ChannelInfo, Format)> {
        self.channel(&[Content::Image, Content::CompressedImage], topic, default, false)
    }

    /// The intrinsics in the first `CameraInfo` or `foxglove.CameraCalibration` on `topic`
    /// (default: the RealSense wrapper's colour camera_info, else the only one).
    pub fn camera_info(&self, topic: Option<&str>) -> Result<crate::camera::CameraModel> {
        let path = &self.path;
        let (channel, format) = self.channel(&[Content::CameraInfo], topic, DEFAULT_CAMERA_INFO_TOPIC, true)?;
        let first = self.messages(channel, &Window::default())?.next().transpose()?;
        let first = first.ok_or_else(|| Error::format(path, format!("{}: no message", channel.topic)))?;
        let bytes = first.payload(path)?;
        decode_camera_info(format, bytes).map_err(|e| Error::format(path, format!("{}: {e}", channel.topic)))
    }

    /// The window's first and last log time that can hold a message inside it
    /// (a nanosecond of slack past each end; all of time for a recording with no message).
    fn window_ns(&self, window: &Window) -> (u64, u64) {
        let Some((start, end)) = self.span_ns else { return (0, u64::MAX) };
        let at = |s: f64| start.saturating_add((s * 1e9) as u64);
        let first = window.start_s.map_or(start, |s| at(s).saturating_sub(1));
        let last = window.end_s.map_or(end, |e| at(e).saturating_add(1));
        (first, last)
    }

    /// The shard's range of the window (`None` without `--shard`, or for a
    /// recording with no message): the window's span in log time, from the
    /// recording's first message on any topic to its last, cut in N.
    pub fn shard_range(&self, window: &Window) -> Option<ShardRange> {
        let (shard, (_, end)) = (window.shard?, self.span_ns?);
        let (first, last) = self.window_ns(window);
        let first = first.min(end);
        let last = last.min(end).max(first);
        Some(shard.range(first, last, RangeBy::TimestampNs))
    }

    /// The messages of `channel` inside `window`, in log-time order (file
    /// order in an unindexed file), read as they are pulled: through the
    /// chunk indexes one chunk at a time, or through the file as it lies, so
    /// a recording of any length is read in bounded memory. A damaged file
    /// yields every message before the damage, then one error naming it; a
    /// window with no message yields an error too.
    pub fn messages<'r>(&'r self, channel: &ChannelInfo, window: &Window) -> Result<Messages<'r>> {
        self.messages_of(&[channel], window)
    }

    /// The messages of several channels together in log-time order, each
    /// with `stream` set to its channel's place in `channels` (see
    /// [`Recording::messages`]; `every` counts the messages of all of them).
    pub fn messages_of<'r>(&'r self, channels: &[&ChannelInfo], window: &Window) -> Result<Messages<'r>> {
        let topics: Vec<String> = channels.iter().map(|c| c.topic.clone()).collect();
        let ids: std::collections::HashMap<u16, usize> = channels.iter().enumerate().map(|(k, c)| (c.id, k)).collect();
        let range = self.shard_range(window);
        let bounds = self.window_ns(window);
        let source = match self.summary.as_ref().filter(|s| !s.chunk_indexes.is_empty()) {
            Some(summary) => {
                // The chunks that may hold a wanted channel (all of them
                // without message indexes), in the order of their first message.
                let mut chunks: Vec<mcap::records::ChunkIndex> = summary
                    .chunk_indexes
                    .iter()
                    .filter(|c| {
                        c.message_index_offsets.is_empty()
                            || c.message_index_offsets.keys().any(|id| ids.contains_key(id))
                    })
                    // Chunks wholly outside the window are never read (`every`
                    // counts from the window's start, so nothing before it counts).
                    .filter(|c| c.message_end_time >= bounds.0 && c.message_start_time <= bounds.1)
                    // A shard skips the chunks wholly outside its reach, those
                    // before it only when nothing is counted (`every` counts
                    // from the window's start, so those chunks must be read).
                    .filter(|c| {
                        range.is_none_or(|r| {
                            (window.counts_before() || c.message_end_time >= r.from.saturating_sub(window.lead_ns))
                                && c.message_start_time < r.to.saturating_add(window.lead_ns)
                        })
                    })
                    .cloned()
                    .collect();
                chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
                MessageSource::Indexed { chunks, next: 0, queue: Default::default(), seq: 0 }
            }
            None => {
                // The summary is not read here: its CRC is the opening's business.
                MessageSource::Linear {
                    walk: Box::new(Walk::new(&self.file, &self.path, self.crcs, false)),
                    ids: Default::default(),
                    declared: Default::default(),
                }
            }
        };
        Ok(Messages {
            recording: self,
            topics,
            ids,
            window: *window,
            origin: self.span_ns.map_or(0, |s| s.0),
            range,
            source,
            read: 0,
            seen: 0,
            delivered: 0,
            done: false,
        })
    }
}

/// A message waiting in log-time order (file order among equal times).
struct Queued {
    log_time_ns: u64,
    seq: u64,
    stream: usize,
    data: std::result::Result<Vec<u8>, String>,
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        (self.log_time_ns, self.seq) == (other.log_time_ns, other.seq)
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.log_time_ns, self.seq).cmp(&(other.log_time_ns, other.seq))
    }
}

enum MessageSource<'r> {
    /// Through the chunk index: chunks read one at a time (more only while
    /// they overlap in time), their messages merged in log-time order.
    Indexed {
        chunks: Vec<mcap::records::ChunkIndex>,
        next: usize,
        queue: std::collections::BinaryHeap<std::cmp::Reverse<Queued>>,
        seq: u64,
    },
    /// Through the file as it lies. `ids`: the file's channel ids of the
    /// wanted topics, as their records are met.
    /// `declared`: every channel id met so far.
    Linear { walk: Box<Walk<'r>>, ids: std::collections::HashMap<u16, usize>, declared: std::collections::HashSet<u16> },
}

/// The messages of one channel of a [`Recording`], pulled one at a time (see [`Recording::messages`]).
pub struct Messages<'r> {
    recording: &'r Recording,
    topics: Vec<String>,
    /// The summary's channel ids of the wanted topics.
    ids: std::collections::HashMap<u16, usize>,
    window: Window,
    origin: u64,
    /// The shard's range, when the window has a shard.
    range: Option<ShardRange>,
    source: MessageSource<'r>,
    /// Messages of the channel read so far.
    read: usize,
    /// Of those, inside the window.
    seen: usize,
    /// Of those, yielded.
    delivered: usize,
    done: bool,
}

impl Messages<'_> {
    fn damaged(&self, what: impl std::fmt::Display) -> Error {
        let on = self.topics.join(" and ");
        Error::format(&self.recording.path, format!("damaged after {} messages on {on}: {what}", self.read))
    }

    /// The next message of the channels in the file (its stream, time and
    /// bytes, or the damage that lost them), before the window is applied.
    #[allow(clippy::type_complexity)]
    fn next_raw(&mut self) -> Result<Option<(usize, u64, std::result::Result<Vec<u8>, String>)>> {
        loop {
            match &mut self.source {
                MessageSource::Indexed { chunks, next, queue, seq } => {
                    let due = queue.peek().map(|q| q.0.log_time_ns);
                    if *next < chunks.len() && due.is_none_or(|t| chunks[*next].message_start_time <= t) {
                        let chunk = &chunks[*next];
                        *next += 1;
                        for (stream, log_time_ns, data) in self.recording.read_chunk(chunk, &self.ids)? {
                            *seq += 1;
                            queue.push(std::cmp::Reverse(Queued { log_time_ns, seq: *seq, stream, data }));
                        }
                        continue;
                    }
                    return Ok(queue.pop().map(|q| (q.0.stream, q.0.log_time_ns, q.0.data)));
                }
                MessageSource::Linear { walk, ids, declared } => match walk.next() {
                    None => return Ok(None),
                    Some(Err(d)) => match d.chunk_ns {
                        // A chunk the walk went past: which messages it held is
                        // not known, so it stands for one of the first stream.
                        Some((start, _)) if !ids.is_empty() => return Ok(Some((0, start, Err(d.to_string())))),
                        Some(_) => {}
                        None => return Err(self.damaged(d)),
                    },
                    Some(Ok((_, mcap::records::Record::Channel(c)))) => {
                        declared.insert(c.id);
                        if let Some(k) = self.topics.iter().position(|t| *t == c.topic) {
                            ids.insert(c.id, k);
                        }
                    }
                    Some(Ok((at, mcap::records::Record::Message { header, data }))) => {
                        if let Some(&k) = ids.get(&header.channel_id) {
                            return Ok(Some((k, header.log_time, Ok(data.into_owned()))));
                        }
                        if !declared.contains(&header.channel_id) {
                            return Err(self.damaged(undeclared(at, header.channel_id)));
                        }
                    }
                    Some(Ok(_)) => {}
                },
            }
        }
    }
}

impl Recording {
    /// The wanted messages (`ids`: channel id → stream) of one indexed
    /// chunk: read, its CRC checked, or, when it is damaged, one damaged
    /// message for each one its message indexes list (one for the first
    /// stream when it has none). Only a read error of the file is an `Err`.
    #[allow(clippy::type_complexity)]
    fn read_chunk(
        &self,
        chunk: &mcap::records::ChunkIndex,
        ids: &std::collections::HashMap<u16, usize>,
    ) -> Result<Vec<(usize, u64, std::result::Result<Vec<u8>, String>)>> {
        let at = chunk.chunk_start_offset;
        let records = match self.record_at(at, mcap::records::op::CHUNK, chunk.chunk_length) {
            Ok(Some(body)) => chunk_records(&body, self.crcs).map_err(|(m, _)| m),
            Ok(None) => Err("the chunk index points at no chunk".to_string()),
            Err(e) => return Err(e),
        };
        match records {
            Ok(records) => {
                // Declared in the summary, or by a channel record in this chunk.
                let in_summary = |id: &u16| self.summary.as_ref().is_some_and(|s| s.channels.contains_key(id));
                let mut declared = std::collections::HashSet::new();
                let mut out = Vec::new();
                for r in records {
                    match r {
                        mcap::records::Record::Channel(c) => {
                            declared.insert(c.id);
                        }
                        mcap::records::Record::Message { header, data } => {
                            if let Some(&k) = ids.get(&header.channel_id) {
                                out.push((k, header.log_time, Ok(data.into_owned())));
                            } else if !(in_summary(&header.channel_id) || declared.contains(&header.channel_id)) {
                                let on = format!("in the chunk at byte {at}: {}", undeclared(at, header.channel_id));
                                return Err(Error::format(&self.path, on));
                            }
                        }
                        _ => {}
                    }
                }
                Ok(out)
            }
            Err(why) => {
                let why = format!("at byte {at}: {why}");
                let mut lost = Vec::new();
                for (id, &offset) in &chunk.message_index_offsets {
                    let Some(&k) = ids.get(id) else { continue };
                    let index =
                        self.record_at(offset, mcap::records::op::MESSAGE_INDEX, u64::MAX).ok().flatten().and_then(
                            |body| match mcap::parse_record(mcap::records::op::MESSAGE_INDEX, &body) {
                                Ok(mcap::records::Record::MessageIndex(m)) => Some(m),
                                _ => None,
                            },
                        );
                    match index {
                        Some(m) => lost.extend(m.records.iter().map(|e| (k, e.log_time, Err(why.clone())))),
                        None => lost.push((k, chunk.message_start_time, Err(why.clone()))),
                    }
                }
                if lost.is_empty() {
                    lost.push((0, chunk.message_start_time, Err(why)));
                }
                Ok(lost)
            }
        }
    }

    /// The body of the record of `opcode` at byte `offset` (at most `max_len`
    /// bytes in all), `None` when another record or nothing sensible is there.
    fn record_at(&self, offset: u64, opcode: u8, max_len: u64) -> Result<Option<Vec<u8>>> {
        use std::os::unix::fs::FileExt;
        let mut head = [0u8; 9];
        if offset.saturating_add(9) > self.len {
            return Ok(None);
        }
        self.file.read_exact_at(&mut head, offset).map_err(|e| Error::io(&self.path, e))?;
        let len = u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
        if head[0] != opcode
            || 9u64.saturating_add(len) > max_len
            || offset.saturating_add(9).saturating_add(len) > self.len
        {
            return Ok(None);
        }
        let mut body = vec![0u8; len as usize];
        self.file.read_exact_at(&mut body, offset + 9).map_err(|e| Error::io(&self.path, e))?;
        Ok(Some(body))
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Result<Message>> {
        if self.done {
            return None;
        }
        loop {
            match self.next_raw() {
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
                Ok(None) => {
                    self.done = true;
                    // A shard may hold no frame of the channel: it then writes nothing.
                    if self.delivered > 0 || self.window.shard.is_some() {
                        return None;
                    }
                    let what =
                        if self.window == Window::default() { "no message" } else { "no message inside --start/--end" };
                    let on = self.topics.join(" and ");
                    return Some(Err(Error::format(&self.recording.path, format!("{on}: {what}"))));
                }
                Ok(Some((stream, t, data))) => {
                    self.read += 1;
                    if !self.window.contains(t, self.origin) {
                        continue;
                    }
                    self.seen += 1;
                    if (self.seen - 1).is_multiple_of(self.window.every.max(1))
                        && self.range.is_none_or(|r| {
                            (self.window.counted || t >= r.from.saturating_sub(self.window.lead_ns))
                                && t < r.to.saturating_add(self.window.lead_ns)
                        })
                    {
                        self.delivered += 1;
                        return Some(Ok(Message { stream, log_time_ns: t, data }));
                    }
                }
            }
        }
    }
}

/// A colour message and the depth message nearest it in time, if one lies within the tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    /// The colour message (stream 0).
    pub colour: Message,
    /// The nearest depth message (stream 1), `None` when none is close enough.
    pub depth: Option<Message>,
}

/// Pairs the colour (stream 0) and depth (stream 1) messages of
/// [`Recording::messages_of`] by time, as they stream: each colour message
/// with the nearest depth message within `tolerance_ns`, every `every`-th
/// colour message kept. Memory holds only the messages inside one
/// tolerance of the oldest unpaired colour frame. An error of the stream
/// comes after every pair it allowed.
pub struct Pairs<I> {
    inner: I,
    tolerance_ns: u64,
    every: usize,
    range: Option<ShardRange>,
    colours: usize,
    latest_ns: u64,
    pending: std::collections::VecDeque<Message>,
    depths: std::collections::VecDeque<Message>,
    done: bool,
    error: Option<Error>,
}

impl<I: Iterator<Item = Result<Message>>> Pairs<I> {
    /// Pairs `messages` (colour on stream 0, depth on stream 1).
    pub fn new(messages: I, tolerance_ns: u64, every: usize) -> Self {
        Pairs {
            inner: messages,
            tolerance_ns,
            every: every.max(1),
            range: None,
            colours: 0,
            latest_ns: 0,
            pending: Default::default(),
            depths: Default::default(),
            done: false,
            error: None,
        }
    }

    /// Keeps only the colour frames in a shard's range (counted for `every` all the same).
    pub fn in_range(mut self, range: Option<ShardRange>) -> Self {
        self.range = range;
        self
    }
}

impl<I: Iterator<Item = Result<Message>>> Iterator for Pairs<I> {
    type Item = Result<Pair>;

    fn next(&mut self) -> Option<Result<Pair>> {
        loop {
            if let Some(t) = self.pending.front().map(|c| c.log_time_ns) {
                // No later depth can be nearer once the stream is past t + tolerance.
                if (self.done || self.latest_ns > t.saturating_add(self.tolerance_ns))
                    && let Some(colour) = self.pending.pop_front()
                {
                    while self.depths.front().is_some_and(|d| d.log_time_ns.saturating_add(self.tolerance_ns) < t) {
                        self.depths.pop_front();
                    }
                    let depth = self
                        .depths
                        .iter()
                        .filter(|d| d.log_time_ns.abs_diff(t) <= self.tolerance_ns)
                        .min_by_key(|d| d.log_time_ns.abs_diff(t))
                        .cloned();
                    return Some(Ok(Pair { colour, depth }));
                }
            }
            if self.done {
                return self.error.take().map(Err);
            }
            match self.inner.next() {
                Some(Ok(m)) => {
                    self.latest_ns = self.latest_ns.max(m.log_time_ns);
                    if m.stream == 0 {
                        self.colours += 1;
                        if (self.colours - 1).is_multiple_of(self.every)
                            && self.range.is_none_or(|r| r.contains(m.log_time_ns))
                        {
                            self.pending.push_back(m);
                        }
                    } else {
                        self.depths.push_back(m);
                        // Later colour frames are no earlier than the oldest pending one or than now.
                        let horizon = self.pending.front().map_or(self.latest_ns, |c| c.log_time_ns);
                        while self
                            .depths
                            .front()
                            .is_some_and(|d| d.log_time_ns.saturating_add(self.tolerance_ns) < horizon)
                        {
                            self.depths.pop_front();
                        }
                    }
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.error = Some(e);
                }
                None => self.done = true,
            }
        }
    }
}

/// The RealSense ROS 2 wrapper's colour camera_info topic, the default.
pub const DEFAULT_CAMERA_INFO_TOPIC: &str = "/camera/camera/color/camera_info";
/// The RealSense ROS 2 wrapper's aligned depth topic, the default.
pub const DEFAULT_DEPTH_TOPIC: &str = "/camera/camera/aligned_depth_to_color/image_raw";
/// The RealSense ROS 2 wrapper's colour topic, the default.
pub const DEFAULT_COLOUR_TOPIC: &str = "/camera/camera/color/image_raw";
/// The RealSense ROS 2 wrapper's point cloud topic (its pointcloud filter), the default.
pub const DEFAULT_POINTS_TOPIC: &str = "/camera/camera/depth/color/points";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_frames_pair_with_the_nearest_depth_within_the_tolerance() {
        let m = |stream, t: u64| Ok(Message { stream, log_time_ns: t, data: Ok(Vec::new()) });
        // Colour at 0, 100, 200, 300 ms; depth 4 ms late, none for 200, two near 300.
        let ms = 1_000_000u64;
        let stream = vec![
            m(0, 0),
            m(1, 4 * ms),
            m(0, 100 * ms),
            m(1, 104 * ms),
            m(0, 200 * ms),
            m(1, 290 * ms),
            m(0, 300 * ms),
            m(1, 302 * ms),
        ];
        let pairs: Vec<Pair> = Pairs::new(stream.into_iter(), 20 * ms, 1).map(|p| p.unwrap()).collect();
        let got: Vec<(u64, Option<u64>)> =
            pairs.iter().map(|p| (p.colour.log_time_ns / ms, p.depth.as_ref().map(|d| d.log_time_ns / ms))).collect();
        assert_eq!(got, [(0, Some(4)), (100, Some(104)), (200, None), (300, Some(302))]);
        let every: Vec<u64> = Pairs::new(vec![m(0, 0), m(0, 10), m(0, 20)].into_iter(), 0, 2)
            .map(|p| p.unwrap().colour.log_time_ns)
            .collect();
        assert_eq!(every, [0, 20]);
        // A stream error comes after the pairs before it.
        let broken = vec![m(0, 0), m(1, 0), Err(Error::Invalid("cut".into()))];
        let out: Vec<_> = Pairs::new(broken.into_iter(), 0, 1).collect();
        assert!(out[0].is_ok() && out[1].is_err() && out.len() == 2);
    }

    #[test]
    fn a_recording_written_here_lists_its_channels() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.mcap");
        {
            let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&p).unwrap())).unwrap();
            let schema = w.add_schema("std_msgs/msg/String", "ros2msg", b"string data").unwrap();
            let ch = w.add_channel(schema, "/chatter", "cdr", &BTreeMap::new()).unwrap();
            for k in 0..5u64 {
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k as u32,
                    log_time: 100 + k,
                    publish_time: 100 + k,
                };
                w.write_to_known_channel(&header, &[0, 1, 0, 0, 2, 0, 0, 0, b'h', 0]).unwrap();
            }
            w.finish().unwrap();
        }
        let info = recording_info(&p, Crcs::Verify).unwrap();
        assert_eq!(info.message_count, 5);
        assert_eq!(info.channels.len(), 1);
        let c = &info.channels[0];
        assert_eq!(
            (c.topic.as_str(), c.schema.as_str(), c.message_encoding.as_str()),
            ("/chatter", "std_msgs/msg/String", "cdr")
        );
        assert_eq!((c.message_count, c.time_range_ns), (5, Some((100, 104))));
        assert!(info.damage.is_empty());
    }

    #[test]
    fn a_topic_without_messages_or_of_another_schema_is_named_as_such() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.mcap");
        {
            let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&p).unwrap())).unwrap();
            let image = w.add_schema(crate::io::messages::IMAGE, "ros2msg", b"").unwrap();
            w.add_channel(image, "/empty", "cdr", &BTreeMap::new()).unwrap();
            let text = w.add_schema("std_msgs/msg/String", "ros2msg", b"string data").unwrap();
            let ch = w.add_channel(text, "/chatter", "cdr", &BTreeMap::new()).unwrap();
            let header = mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 1, publish_time: 1 };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 2, 0, 0, 0, b'h', 0]).unwrap();
            w.finish().unwrap();
        }
        let rec = Recording::open(&p).unwrap();
        let e = rec.image_channel(Some("/empty"), "").unwrap_err().to_string();
        assert!(e.ends_with("`/empty` has no message"), "{e}");
        let e = rec.image_channel(Some("/chatter"), "").unwrap_err().to_string();
        assert!(e.contains("`/chatter` is not read as sensor_msgs/msg/Image or foxglove.RawImage"), "{e}");
        assert!(e.contains("schema `std_msgs/msg/String`: not an image"), "{e}");
    }
}
