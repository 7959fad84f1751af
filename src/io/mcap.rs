//! MCAP recordings through the `mcap` crate: what a recording holds.

use super::messages::{Content, Format, decode_camera_info};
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
    /// The first problem met, with how far the file could be read: the
    /// channels above are those before it.
    pub damage: Option<String>,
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

/// Lists the channels of an MCAP file by reading it through (chunks
/// decompressed one at a time, so memory stays bounded by a chunk). A file
/// that is not MCAP is an error; a damaged one gives what was read before the
/// damage, with `damage` saying what went wrong.
pub fn recording_info(path: &Path) -> Result<RecordingInfo> {
    let (_, map) = open_map(path)?;
    let records =
        mcap::read::ChunkFlattener::new(&map).map_err(|e| Error::format(path, format!("not readable as MCAP: {e}")))?;
    let mut info = RecordingInfo::default();
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                info.damage = Some(format!("{e} (after {} messages)", info.message_count));
                break;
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
                let (schema, schema_encoding) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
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
                info.message_count += 1;
                if let Some(c) = channels.get_mut(&header.channel_id) {
                    c.message_count += 1;
                    let t = header.log_time;
                    c.time_range_ns = Some(c.time_range_ns.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
                }
            }
            _ => {}
        }
    }
    info.channels = channels.into_values().collect();
    Ok(info)
}

/// The channels of a recording: from its summary section when it has one
/// (no chunk is decompressed), else by reading it through; and the log time
/// of its first message, when known.
fn channel_list(path: &Path, summary: Option<&mcap::Summary>) -> Result<(Vec<ChannelInfo>, Option<u64>)> {
    if let Some(summary) = summary
        && let Some(stats) = &summary.stats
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
        let start = (stats.message_count > 0).then_some(stats.message_start_time);
        return Ok((list, start));
    }
    let channels = recording_info(path)?.channels;
    let start = channels.iter().filter_map(|c| c.time_range_ns.map(|r| r.0)).min();
    Ok((channels, start))
}

/// Which messages of a channel a batch takes: a time window in seconds from
/// the recording's (or folder's) first message, and every N-th message in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Skip messages before this many seconds after the first one.
    pub start_s: Option<f64>,
    /// Skip messages after this many seconds after the first one.
    pub end_s: Option<f64>,
    /// Keep every N-th message inside the window (1 = all).
    pub every: usize,
}

impl Default for Window {
    fn default() -> Self {
        Window { start_s: None, end_s: None, every: 1 }
    }
}

impl Window {
    /// Whether a message at `t_ns` is inside the window, for a recording that starts at `origin_ns`.
    pub fn contains(&self, t_ns: u64, origin_ns: u64) -> bool {
        let dt = t_ns.saturating_sub(origin_ns) as f64 * 1e-9;
        self.start_s.is_none_or(|s| dt >= s) && self.end_s.is_none_or(|e| dt <= e)
    }

    /// The frames of a folder inside the window (times from the first frame's), every N-th.
    pub fn frames(&self, frames: Vec<super::frames::FrameFile>) -> Vec<super::frames::FrameFile> {
        let origin = frames.iter().filter_map(|f| f.timestamp_ns).min().unwrap_or(0);
        frames
            .into_iter()
            .filter(|f| f.timestamp_ns.is_none_or(|t| self.contains(t, origin)))
            .enumerate()
            .filter(|(k, _)| k.is_multiple_of(self.every.max(1)))
            .map(|(_, f)| f)
            .collect()
    }
}

/// One message of the channels being read: which, its log time and its encoded bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Its channel's place in the channels asked for (0 for a single channel).
    pub stream: usize,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// The message as recorded (CDR for the ROS 2 profile).
    pub data: Vec<u8>,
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
    start_ns: Option<u64>,
}

impl Recording {
    /// Opens `path`, refusing a file that is not MCAP.
    pub fn open(path: &Path) -> Result<Recording> {
        let (file, map) = open_map(path)?;
        // Only the summary is read through the map; messages are read from the file as pulled.
        let summary = mcap::Summary::read(&map).ok().flatten();
        let (channels, start_ns) = channel_list(path, summary.as_ref())?;
        Ok(Recording { path: path.to_path_buf(), file, len: map.len() as u64, summary, channels, start_ns })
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
        let wanted = |c: &&ChannelInfo| c.format().is_ok_and(|f| contents.contains(&f.content));
        let candidates: Vec<&ChannelInfo> =
            self.channels.iter().filter(|c| c.message_count > 0).filter(wanted).collect();
        let channel = candidates.iter().find(|c| c.topic == want).or(if topic.is_none() && any_without_topic {
            candidates.first()
        } else {
            None
        });
        if let Some(channel) = channel {
            return Ok((channel, channel.format().expect("a candidate's format")));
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
        let names: Vec<&str> = candidates.iter().map(|c| c.topic.as_str()).collect();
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
        let bytes = first.ok_or_else(|| Error::format(path, format!("{}: no message", channel.topic)))?.data;
        decode_camera_info(format, &bytes).map_err(|e| Error::format(path, format!("{}: {e}", channel.topic)))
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
        let source = match self.summary.as_ref().filter(|s| !s.chunk_indexes.is_empty()) {
            Some(summary) => {
                use mcap::sans_io::indexed_reader::{IndexedReader, IndexedReaderOptions};
                let opts = IndexedReaderOptions::new().include_topics(topics.clone());
                let reader = IndexedReader::new_with_options(summary, opts)
                    .map_err(|e| Error::format(&self.path, format!("its chunk index is not readable: {e}")))?;
                Source::Indexed { reader, buf: Vec::new() }
            }
            None => Source::Linear {
                reader: mcap::sans_io::linear_reader::LinearReader::new(),
                offset: 0,
                ids: std::collections::HashMap::new(),
            },
        };
        let ids = channels.iter().enumerate().map(|(k, c)| (c.id, k)).collect();
        Ok(Messages {
            recording: self,
            topics,
            ids,
            window: *window,
            origin: self.start_ns.unwrap_or(0),
            source,
            read: 0,
            seen: 0,
            delivered: 0,
            done: false,
        })
    }
}

enum Source {
    Indexed {
        reader: mcap::sans_io::indexed_reader::IndexedReader,
        buf: Vec<u8>,
    },
    /// `ids`: the file's channel ids of the wanted topics, as their records are met.
    Linear {
        reader: mcap::sans_io::linear_reader::LinearReader,
        offset: u64,
        ids: std::collections::HashMap<u16, usize>,
    },
}

/// The messages of one channel of a [`Recording`], pulled one at a time (see [`Recording::messages`]).
pub struct Messages<'r> {
    recording: &'r Recording,
    topics: Vec<String>,
    /// The summary's channel ids of the wanted topics.
    ids: std::collections::HashMap<u16, usize>,
    window: Window,
    origin: u64,
    source: Source,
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
    /// bytes), before the window is applied.
    fn next_raw(&mut self) -> Result<Option<(usize, u64, Vec<u8>)>> {
        use mcap::sans_io::indexed_reader::IndexedReadEvent;
        use mcap::sans_io::linear_reader::LinearReadEvent;
        use std::os::unix::fs::FileExt;
        let (file, path, len) = (&self.recording.file, &self.recording.path, self.recording.len);
        loop {
            match &mut self.source {
                Source::Indexed { reader, buf } => match reader.next_event() {
                    None => return Ok(None),
                    Some(Err(e)) => return Err(self.damaged(e)),
                    Some(Ok(IndexedReadEvent::Message { header, data })) => {
                        let k = self.ids.get(&header.channel_id).copied().unwrap_or(0);
                        return Ok(Some((k, header.log_time, data.to_vec())));
                    }
                    Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => {
                        if offset.saturating_add(length as u64) > len {
                            return Err(
                                self.damaged(format_args!("a chunk at byte {offset} runs past the end of the file"))
                            );
                        }
                        buf.resize(length, 0);
                        file.read_exact_at(buf, offset).map_err(|e| Error::io(path, e))?;
                        if let Err(e) = reader.insert_chunk_record_data(offset, buf) {
                            return Err(self.damaged(e));
                        }
                    }
                },
                Source::Linear { reader, offset, ids } => match reader.next_event() {
                    None => return Ok(None),
                    Some(Err(e)) => return Err(self.damaged(e)),
                    Some(Ok(LinearReadEvent::ReadRequest(want))) => {
                        let dst = reader.insert(want.max(1 << 16));
                        let got = file.read_at(dst, *offset).map_err(|e| Error::io(path, e))?;
                        *offset += got as u64;
                        reader.notify_read(got);
                    }
                    Some(Ok(LinearReadEvent::Record { data, opcode })) => match mcap::parse_record(opcode, data) {
                        Err(e) => return Err(self.damaged(e)),
                        Ok(mcap::records::Record::Channel(c)) => {
                            if let Some(k) = self.topics.iter().position(|t| *t == c.topic) {
                                ids.insert(c.id, k);
                            }
                        }
                        Ok(mcap::records::Record::Message { header, data }) => {
                            if let Some(&k) = ids.get(&header.channel_id) {
                                return Ok(Some((k, header.log_time, data.into_owned())));
                            }
                        }
                        Ok(_) => {}
                    },
                },
            }
        }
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
                    if self.delivered > 0 {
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
                    if (self.seen - 1).is_multiple_of(self.window.every.max(1)) {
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
            colours: 0,
            latest_ns: 0,
            pending: Default::default(),
            depths: Default::default(),
            done: false,
            error: None,
        }
    }
}

impl<I: Iterator<Item = Result<Message>>> Iterator for Pairs<I> {
    type Item = Result<Pair>;

    fn next(&mut self) -> Option<Result<Pair>> {
        loop {
            if let Some(c) = self.pending.front() {
                let t = c.log_time_ns;
                // No later depth can be nearer once the stream is past t + tolerance.
                if self.done || self.latest_ns > t.saturating_add(self.tolerance_ns) {
                    let colour = self.pending.pop_front().expect("a pending frame");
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
                        if (self.colours - 1).is_multiple_of(self.every) {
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
        let m = |stream, t: u64| Ok(Message { stream, log_time_ns: t, data: Vec::new() });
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
        let info = recording_info(&p).unwrap();
        assert_eq!(info.message_count, 5);
        assert_eq!(info.channels.len(), 1);
        let c = &info.channels[0];
        assert_eq!(
            (c.topic.as_str(), c.schema.as_str(), c.message_encoding.as_str()),
            ("/chatter", "std_msgs/msg/String", "cdr")
        );
        assert_eq!((c.message_count, c.time_range_ns), (5, Some((100, 104))));
        assert!(info.damage.is_none());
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
