//! MCAP recordings through the `mcap` crate: what a recording holds.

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

/// The file mapped into memory, refused when it does not start with the MCAP magic.
fn open_map(path: &Path) -> Result<memmap2::Mmap> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // SAFETY: the map is read only; a file changed under it gives wrong bytes, not unsafety in this reader.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
        return Err(Error::format(path, "not an MCAP file (no MCAP magic at its start)"));
    }
    Ok(map)
}

/// Lists the channels of an MCAP file by reading it through (chunks
/// decompressed one at a time, so memory stays bounded by a chunk). A file
/// that is not MCAP is an error; a damaged one gives what was read before the
/// damage, with `damage` saying what went wrong.
pub fn recording_info(path: &Path) -> Result<RecordingInfo> {
    let map = open_map(path)?;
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
/// (no chunk is decompressed), else by reading it through.
fn channel_list(path: &Path, map: &[u8]) -> Result<Vec<ChannelInfo>> {
    if let Ok(Some(summary)) = mcap::Summary::read(map)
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
        return Ok(list);
    }
    Ok(recording_info(path)?.channels)
}

/// The CDR channel of `schema` with messages on `topic`, or without a topic
/// on `default` (or, with `any_without_topic`, the first such channel). An
/// unknown topic is an error listing the topics that carry `schema`.
fn find_channel<'c>(
    path: &Path,
    channels: &'c [ChannelInfo],
    schema: &str,
    topic: Option<&str>,
    default: &str,
    any_without_topic: bool,
) -> Result<&'c ChannelInfo> {
    let candidates: Vec<&ChannelInfo> = channels.iter().filter(|c| c.schema == schema && c.message_count > 0).collect();
    let want = topic.unwrap_or(default);
    let channel = candidates.iter().find(|c| c.topic == want).or(if topic.is_none() && any_without_topic {
        candidates.first()
    } else {
        None
    });
    let Some(channel) = channel else {
        let names: Vec<&str> = candidates.iter().map(|c| c.topic.as_str()).collect();
        return Err(Error::format(
            path,
            format!("no {schema} on `{want}`; the recording has it on: [{}]", names.join(", ")),
        ));
    };
    if channel.message_encoding != "cdr" {
        return Err(Error::format(
            path,
            format!("{}: message encoding `{}`, not cdr", channel.topic, channel.message_encoding),
        ));
    }
    Ok(channel)
}

/// The RealSense ROS 2 wrapper's colour camera_info topic, the default.
pub const DEFAULT_CAMERA_INFO_TOPIC: &str = "/camera/camera/color/camera_info";

#[derive(serde::Deserialize)]
#[allow(dead_code)] // every field is read to keep the CDR alignment; not all are used
struct RosTime {
    sec: i32,
    nanosec: u32,
}

#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct RosHeader {
    stamp: RosTime,
    frame_id: String,
}

#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct RosRoi {
    x_offset: u32,
    y_offset: u32,
    height: u32,
    width: u32,
    do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo` as CDR lays it out.
#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct RosCameraInfo {
    header: RosHeader,
    height: u32,
    width: u32,
    distortion_model: String,
    d: Vec<f64>,
    k: [f64; 9],
    r: [f64; 9],
    p: [f64; 12],
    binning_x: u32,
    binning_y: u32,
    roi: RosRoi,
}

/// The intrinsics in the first `sensor_msgs/msg/CameraInfo` (CDR) on `topic`
/// (default: the RealSense wrapper's colour camera_info). An unknown topic is
/// an error that lists the CameraInfo topics the recording has.
pub fn camera_info(path: &Path, topic: Option<&str>) -> Result<crate::camera::CameraModel> {
    let map = open_map(path)?;
    let channels = channel_list(path, &map)?;
    let channel = find_channel(path, &channels, "sensor_msgs/msg/CameraInfo", topic, DEFAULT_CAMERA_INFO_TOPIC, true)?;
    let stream =
        mcap::MessageStream::new(&map).map_err(|e| Error::format(path, format!("not readable as MCAP: {e}")))?;
    for m in stream {
        let m = m.map_err(|e| Error::format(path, format!("damaged before a CameraInfo on {}: {e}", channel.topic)))?;
        if m.channel.id != channel.id {
            continue;
        }
        let msg: RosCameraInfo = cdr::deserialize(&m.data)
            .map_err(|e| Error::format(path, format!("{}: not a CDR CameraInfo: {e}", channel.topic)))?;
        return crate::rig::camera_from_info(msg.width, msg.height, &msg.k, &msg.d, &msg.distortion_model)
            .map_err(|e| Error::format(path, format!("{}: {e}", channel.topic)));
    }
    Err(Error::format(path, format!("{}: no message", channel.topic)))
}

/// The RealSense ROS 2 wrapper's aligned depth topic, the default.
pub const DEFAULT_DEPTH_TOPIC: &str = "/camera/camera/aligned_depth_to_color/image_raw";

/// `sensor_msgs/msg/Image` as CDR lays it out.
#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct RosImage {
    header: RosHeader,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: Vec<u8>,
}

/// Every depth frame (`sensor_msgs/msg/Image`, `16UC1` or `mono16`, CDR) on
/// `topic` (default: the RealSense wrapper's aligned depth), with its log
/// time in ns, at `scale` metres per unit.
pub fn depth_frames(path: &Path, topic: Option<&str>, scale: f64) -> Result<Vec<(u64, crate::depth::DepthImage)>> {
    let map = open_map(path)?;
    let channels = channel_list(path, &map)?;
    let channel = find_channel(path, &channels, "sensor_msgs/msg/Image", topic, DEFAULT_DEPTH_TOPIC, false)?;
    let want = channel.topic.as_str();
    let stream =
        mcap::MessageStream::new(&map).map_err(|e| Error::format(path, format!("not readable as MCAP: {e}")))?;
    let mut out = Vec::new();
    for m in stream {
        let m = m.map_err(|e| Error::format(path, format!("damaged after {} depth frames: {e}", out.len())))?;
        if m.channel.id != channel.id {
            continue;
        }
        let img: RosImage =
            cdr::deserialize(&m.data).map_err(|e| Error::format(path, format!("{want}: not a CDR Image: {e}")))?;
        let at = format!("{want} at {} ns", m.log_time);
        if img.encoding != "16UC1" && img.encoding != "mono16" {
            return Err(Error::format(path, format!("{at}: depth encoding `{}`, want 16UC1 or mono16", img.encoding)));
        }
        let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
        if step < 2 * w || img.data.len() < step * h {
            return Err(Error::format(path, format!("{at}: {} bytes for {w}×{h} at step {step}", img.data.len())));
        }
        let data = (0..h)
            .flat_map(|v| {
                let row = &img.data[v * step..v * step + 2 * w];
                row.chunks_exact(2).map(|b| {
                    if img.is_bigendian != 0 {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    }
                })
            })
            .collect();
        out.push((m.log_time, crate::depth::DepthImage { width: img.width, height: img.height, data, scale }));
    }
    if out.is_empty() {
        return Err(Error::format(path, format!("{want}: no message")));
    }
    Ok(out)
}

/// The RealSense ROS 2 wrapper's colour topic, the default.
pub const DEFAULT_COLOUR_TOPIC: &str = "/camera/camera/color/image_raw";

/// How a colour topic's messages carry their image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourKind {
    /// `sensor_msgs/msg/Image` (rgb8, bgr8, rgba8, bgra8, mono8).
    Raw,
    /// `sensor_msgs/msg/CompressedImage` (JPEG or PNG).
    Compressed,
}

/// `sensor_msgs/msg/CompressedImage` as CDR lays it out.
#[derive(serde::Deserialize)]
#[allow(dead_code)]
struct RosCompressedImage {
    header: RosHeader,
    format: String,
    data: Vec<u8>,
}

/// One colour message's image, or why it has none (the frame's error, not the recording's).
pub fn decode_colour(kind: ColourKind, bytes: &[u8]) -> std::result::Result<image::RgbImage, String> {
    match kind {
        ColourKind::Compressed => {
            let msg: RosCompressedImage =
                cdr::deserialize(bytes).map_err(|e| format!("not a CDR CompressedImage: {e}"))?;
            let img = image::load_from_memory(&msg.data)
                .map_err(|e| format!("CompressedImage ({}) does not decode: {e}", msg.format))?;
            Ok(img.to_rgb8())
        }
        ColourKind::Raw => {
            let img: RosImage = cdr::deserialize(bytes).map_err(|e| format!("not a CDR Image: {e}"))?;
            let channels = match img.encoding.as_str() {
                "rgb8" | "bgr8" => 3,
                "rgba8" | "bgra8" => 4,
                "mono8" | "8UC1" => 1,
                other => return Err(format!("colour encoding `{other}`, want rgb8, bgr8, rgba8, bgra8 or mono8")),
            };
            let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
            if w == 0 || h == 0 || step < channels * w || img.data.len() < step * h {
                return Err(format!("{} bytes for {w}×{h} {} at step {step}", img.data.len(), img.encoding));
            }
            let swap = img.encoding.starts_with("bgr");
            let mut rgb = Vec::with_capacity(w * h * 3);
            for v in 0..h {
                for px in img.data[v * step..v * step + channels * w].chunks_exact(channels) {
                    match (channels, swap) {
                        (1, _) => rgb.extend_from_slice(&[px[0]; 3]),
                        (_, true) => rgb.extend_from_slice(&[px[2], px[1], px[0]]),
                        _ => rgb.extend_from_slice(&px[..3]),
                    }
                }
            }
            Ok(image::RgbImage::from_raw(w as u32, h as u32, rgb).expect("sized"))
        }
    }
}

/// Streams the colour messages on `topic` (default: the RealSense wrapper's
/// colour topic; an Image or a CompressedImage topic) in chunks of at most
/// `chunk` messages, each `(log_time_ns, raw CDR bytes)`, in log-time order
/// (file order in an unindexed file), so a recording of any length is read in
/// bounded memory. Returns the number of messages.
pub fn stream_colour(
    path: &Path,
    topic: Option<&str>,
    chunk: usize,
    mut f: impl FnMut(ColourKind, &[(u64, Vec<u8>)]) -> Result<()>,
) -> Result<usize> {
    let map = open_map(path)?;
    let channels = channel_list(path, &map)?;
    let compressed =
        topic.is_some_and(|t| channels.iter().any(|c| c.topic == t && c.schema == "sensor_msgs/msg/CompressedImage"));
    let (schema, kind) = if compressed {
        ("sensor_msgs/msg/CompressedImage", ColourKind::Compressed)
    } else {
        ("sensor_msgs/msg/Image", ColourKind::Raw)
    };
    let channel = find_channel(path, &channels, schema, topic, DEFAULT_COLOUR_TOPIC, false)?;
    let (mut batch, mut total) = (Vec::with_capacity(chunk), 0usize);
    let mut push = |t: u64, data: Vec<u8>, batch: &mut Vec<(u64, Vec<u8>)>| -> Result<()> {
        batch.push((t, data));
        if batch.len() >= chunk.max(1) {
            f(kind, batch)?;
            batch.clear();
        }
        Ok(())
    };
    // Frame order is log-time order: an indexed file is read through its
    // chunk indexes in that order (recorders may write out of order); an
    // unindexed one can only be read as it lies.
    let summary = mcap::Summary::read(&map).ok().flatten().filter(|s| !s.chunk_indexes.is_empty());
    if let Some(summary) = summary {
        use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
        let opts = IndexedReaderOptions::new().include_topics([channel.topic.clone()]);
        let mut reader = IndexedReader::new_with_options(&summary, opts)
            .map_err(|e| Error::format(path, format!("its chunk index is not readable: {e}")))?;
        let damaged =
            |e: mcap::McapError, n: usize| Error::format(path, format!("damaged after {n} colour frames: {e}"));
        loop {
            let request = match reader.next_event() {
                None => break,
                Some(Err(e)) => return Err(damaged(e, total)),
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => (offset, length),
                Some(Ok(IndexedReadEvent::Message { header, data })) => {
                    total += 1;
                    let owned = data.to_vec();
                    push(header.log_time, owned, &mut batch)?;
                    continue;
                }
            };
            let (offset, length) = request;
            let start = offset as usize;
            let bytes = map.get(start..start.saturating_add(length)).ok_or_else(|| {
                Error::format(path, format!("a chunk at byte {offset} runs past the end of the file"))
            })?;
            reader.insert_chunk_record_data(offset, bytes).map_err(|e| damaged(e, total))?;
        }
    } else {
        let stream =
            mcap::MessageStream::new(&map).map_err(|e| Error::format(path, format!("not readable as MCAP: {e}")))?;
        for m in stream {
            let m = m.map_err(|e| Error::format(path, format!("damaged after {total} colour frames: {e}")))?;
            if m.channel.id != channel.id {
                continue;
            }
            total += 1;
            push(m.log_time, m.data.into_owned(), &mut batch)?;
        }
    }
    if !batch.is_empty() {
        f(kind, &batch)?;
    }
    if total == 0 {
        return Err(Error::format(path, format!("{}: no message", channel.topic)));
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
