//! Writing MCAP recordings in the ROS 2 profile (CDR `sensor_msgs` messages,
//! zstd chunks): the generator's recordings, which tests and benchmarks read
//! as they would read one from the RealSense wrapper.

use super::messages::{
    FoxgloveCalibration, FoxgloveField, FoxglovePointCloud, FoxgloveRawImage, FoxgloveTime, RosCameraInfo, RosHeader,
    RosRoi, RosTime,
};
use crate::camera::{CameraModel, Distortion};
use crate::depth::DepthImage;
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const HEADER_DEF: &str = "================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

const IMAGE_DEF: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n";

const CAMERA_INFO_DEF: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n\
float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n\
================================================================================\n\
MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n";

const POINT_CLOUD2_DEF: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n\
bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n\
================================================================================\n\
MSG: sensor_msgs/PointField\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n";

/// `std_msgs/msg/Header` with a borrowed frame id.
#[derive(Serialize)]
struct Header<'a> {
    stamp: RosTime,
    frame_id: &'a str,
}

fn stamp(t_ns: u64) -> RosTime {
    RosTime { sec: (t_ns / 1_000_000_000) as i32, nanosec: (t_ns % 1_000_000_000) as u32 }
}

fn header(t_ns: u64, frame_id: &str) -> Header<'_> {
    Header { stamp: stamp(t_ns), frame_id }
}

#[derive(Serialize)]
struct Image<'a> {
    header: Header<'a>,
    height: u32,
    width: u32,
    encoding: &'a str,
    is_bigendian: u8,
    step: u32,
    #[serde(with = "serde_bytes")]
    data: &'a [u8],
}

#[derive(Serialize)]
struct PointField<'a> {
    name: &'a str,
    offset: u32,
    datatype: u8,
    count: u32,
}

#[derive(Serialize)]
struct PointCloud2<'a> {
    header: Header<'a>,
    height: u32,
    width: u32,
    fields: Vec<PointField<'a>>,
    is_bigendian: bool,
    point_step: u32,
    row_step: u32,
    #[serde(with = "serde_bytes")]
    data: &'a [u8],
    is_dense: bool,
}

/// The chunk size asked of the `mcap` writer by default, bytes: below one
/// image, so each image closes its chunk (the `mcap` writer's own default,
/// 1 MiB, puts one frame's depth and the next frame's colour in one chunk,
/// and a reader of either topic then inflates both).
pub const CHUNK_BYTES: u64 = 256 * 1024;

/// How a recording is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// ROS 2 CDR or Foxglove JSON messages.
    pub dialect: Dialect,
    /// A chunk is closed once it holds this many bytes.
    pub chunk_bytes: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions { compression: ChunkCompression::Zstd, dialect: Dialect::Ros2, chunk_bytes: CHUNK_BYTES }
    }
}

/// How a recording's chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// zstd, the MCAP writers' default.
    #[default]
    Zstd,
    /// LZ4: larger files, faster to read.
    Lz4,
    /// Uncompressed chunks.
    None,
}

/// Which messages a recording is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Dialect {
    /// ROS 2 profile, CDR `sensor_msgs` messages (the RealSense wrapper, rosbag2).
    #[default]
    Ros2,
    /// Foxglove schemas in JSON (`foxglove.RawImage`, …), as Foxglove's SDK writes them.
    FoxgloveJson,
}

/// A recording being written: compressed, indexed chunks of ROS 2 CDR or
/// Foxglove JSON messages, and JSON result channels.
pub struct McapWriter {
    path: PathBuf,
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    dialect: Dialect,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
}

impl McapWriter {
    /// Creates (or replaces) the file at `path`: ROS 2 messages, zstd chunks.
    pub fn create(path: &Path) -> Result<McapWriter> {
        McapWriter::create_with(path, &WriterOptions::default())
    }

    /// Creates (or replaces) the file at `path`, written as `options` say.
    pub fn create_with(path: &Path, options: &WriterOptions) -> Result<McapWriter> {
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let dialect = options.dialect;
        let compression = match options.compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
            ChunkCompression::None => None,
        };
        let profile = if dialect == Dialect::Ros2 { "ros2" } else { "" };
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(options.chunk_bytes))
            .profile(profile)
            .library(concat!("freightsense/", env!("CARGO_PKG_VERSION")))
            .create(std::io::BufWriter::new(file))
            .map_err(|e| Error::format(path, format!("cannot start an MCAP: {e}")))?;
        Ok(McapWriter {
            path: path.to_path_buf(),
            writer,
            dialect,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            sequence: 0,
        })
    }

    fn failed(&self, e: mcap::McapError) -> Error {
        Error::format(&self.path, format!("cannot write the MCAP: {e}"))
    }

    /// The channel on `topic`, made at its first message with a schema
    /// `schema` (`schema_encoding`, text `schema_data`) and messages in `message_encoding`.
    fn channel_of(
        &mut self,
        topic: &str,
        schema: &str,
        schema_encoding: &str,
        schema_data: &str,
        message_encoding: &str,
    ) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(schema) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer
                    .add_schema(schema, schema_encoding, schema_data.as_bytes())
                    .map_err(|e| self.failed(e))?;
                self.schemas.insert(schema.to_string(), id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(|e| self.failed(e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// A ROS 2 channel of `schema`, whose message definition is `def`.
    fn channel(&mut self, topic: &str, schema: &str, def: &str) -> Result<u16> {
        let full = if def.contains("std_msgs/Header header") { format!("{def}{HEADER_DEF}") } else { def.to_string() };
        self.channel_of(topic, schema, "ros2msg", &full, "cdr")
    }

    /// A JSON channel of `schema` (a `jsonschema` titled with its name).
    fn json_channel(&mut self, topic: &str, schema: &str) -> Result<u16> {
        let doc = serde_json::json!({"title": schema, "type": "object"}).to_string();
        self.channel_of(topic, schema, "jsonschema", &doc, "json")
    }

    fn write_bytes(&mut self, channel: u16, t_ns: u64, bytes: &[u8]) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, bytes).map_err(|e| self.failed(e))
    }

    fn write<T: Serialize>(&mut self, channel: u16, t_ns: u64, msg: &T) -> Result<()> {
        let bytes = cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite)
            .map_err(|e| Error::format(&self.path, format!("cannot encode a message: {e}")))?;
        self.write_bytes(channel, t_ns, &bytes)
    }

    fn write_json<T: Serialize>(&mut self, topic: &str, schema: &str, t_ns: u64, msg: &T) -> Result<()> {
        let id = self.json_channel(topic, schema)?;
        let bytes = serde_json::to_vec(msg).expect("a message serialises");
        self.write_bytes(id, t_ns, &bytes)
    }

    /// Raw pixels in the recording's dialect, rows packed.
    fn raw_image(
        &mut self,
        topic: &str,
        t_ns: u64,
        frame_id: &str,
        (width, height): (u32, u32),
        encoding: &str,
        data: &[u8],
    ) -> Result<()> {
        let step = (data.len() / height.max(1) as usize) as u32;
        match self.dialect {
            Dialect::Ros2 => {
                let id = self.channel(topic, super::messages::IMAGE, IMAGE_DEF)?;
                let msg =
                    Image { header: header(t_ns, frame_id), height, width, encoding, is_bigendian: 0, step, data };
                self.write(id, t_ns, &msg)
            }
            Dialect::FoxgloveJson => {
                let msg = FoxgloveRawImage {
                    timestamp: Some(FoxgloveTime::from_ns(t_ns)),
                    frame_id: frame_id.to_string(),
                    width,
                    height,
                    encoding: encoding.to_string(),
                    step,
                    data: data.to_vec(),
                };
                self.write_json(topic, super::messages::FOXGLOVE_RAW_IMAGE, t_ns, &msg)
            }
        }
    }

    /// A depth frame as `16UC1` in millimetres (the ROS convention; other scales are converted).
    pub fn depth(&mut self, topic: &str, t_ns: u64, frame_id: &str, depth: &DepthImage) -> Result<()> {
        let mm: Vec<u16> = if (depth.scale - 0.001).abs() < 1e-12 {
            depth.data.clone()
        } else {
            depth.data.iter().map(|&d| (d as f64 * depth.scale * 1000.0).round().min(65535.0) as u16).collect()
        };
        let data: Vec<u8> = mm.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.raw_image(topic, t_ns, frame_id, (depth.width, depth.height), "16UC1", &data)
    }

    /// A colour frame as `rgb8`.
    pub fn colour(&mut self, topic: &str, t_ns: u64, frame_id: &str, rgb: &image::RgbImage) -> Result<()> {
        self.raw_image(topic, t_ns, frame_id, rgb.dimensions(), "rgb8", rgb.as_raw())
    }

    /// The camera's intrinsics as a `CameraInfo` or `foxglove.CameraCalibration` (`plumb_bob`).
    pub fn camera_info(&mut self, topic: &str, t_ns: u64, frame_id: &str, cam: &CameraModel) -> Result<()> {
        let d = match cam.distortion {
            Distortion::None => vec![0.0; 5],
            Distortion::BrownConrady { coeffs } => coeffs.to_vec(),
        };
        let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
        let k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
        let r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0];
        if self.dialect == Dialect::FoxgloveJson {
            let msg = FoxgloveCalibration {
                timestamp: Some(FoxgloveTime::from_ns(t_ns)),
                frame_id: frame_id.to_string(),
                width: cam.width,
                height: cam.height,
                distortion_model: "plumb_bob".into(),
                d,
                k: k.to_vec(),
                r: r.to_vec(),
                p: p.to_vec(),
            };
            return self.write_json(topic, super::messages::FOXGLOVE_CAMERA_CALIBRATION, t_ns, &msg);
        }
        let id = self.channel(topic, super::messages::CAMERA_INFO, CAMERA_INFO_DEF)?;
        let msg = RosCameraInfo {
            header: RosHeader { stamp: stamp(t_ns), frame_id: frame_id.to_string() },
            height: cam.height,
            width: cam.width,
            distortion_model: "plumb_bob".into(),
            d,
            k,
            r,
            p,
            binning_x: 0,
            binning_y: 0,
            roi: RosRoi::default(),
        };
        self.write(id, t_ns, &msg)
    }

    /// An unorganised cloud of float32 x, y, z (12-byte points) as a
    /// `PointCloud2` or `foxglove.PointCloud`.
    pub fn points(&mut self, topic: &str, t_ns: u64, frame_id: &str, points: &[[f32; 3]]) -> Result<()> {
        let data: Vec<u8> = points.iter().flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes())).collect();
        if self.dialect == Dialect::FoxgloveJson {
            let field = |name: &str, offset| FoxgloveField { name: name.into(), offset, kind: 7 };
            let msg = FoxglovePointCloud {
                timestamp: Some(FoxgloveTime::from_ns(t_ns)),
                frame_id: frame_id.to_string(),
                point_stride: 12,
                fields: vec![field("x", 0), field("y", 4), field("z", 8)],
                data,
            };
            return self.write_json(topic, super::messages::FOXGLOVE_POINT_CLOUD, t_ns, &msg);
        }
        let id = self.channel(topic, super::messages::POINT_CLOUD2, POINT_CLOUD2_DEF)?;
        let field = |name, offset| PointField { name, offset, datatype: 7, count: 1 };
        let msg = PointCloud2 {
            header: header(t_ns, frame_id),
            height: 1,
            width: points.len() as u32,
            fields: vec![field("x", 0), field("y", 4), field("z", 8)],
            is_bigendian: false,
            point_step: 12,
            row_step: 12 * points.len() as u32,
            data: &data,
            is_dense: true,
        };
        self.write(id, t_ns, &msg)
    }

    /// A JSON message (`json` encoding, a `jsonschema` schema named `schema`) on `topic`.
    pub fn json(&mut self, topic: &str, t_ns: u64, schema: &str, value: &serde_json::Value) -> Result<()> {
        self.write_json(topic, schema, t_ns, value)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|e| Error::format(&self.path, format!("cannot finish the MCAP: {e}")))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::mcap::{Recording, Window};
    use crate::io::messages::{Codec, Content, decode_depth, decode_points};

    #[test]
    fn what_is_written_reads_back_in_either_dialect() {
        for (dialect, codec) in [(Dialect::Ros2, Codec::Cdr), (Dialect::FoxgloveJson, Codec::Json)] {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("r.mcap");
            let depth = DepthImage { width: 3, height: 2, data: vec![0, 1000, 2000, 3000, 65535, 7], scale: 0.001 };
            let cam = CameraModel::pinhole(3, 2, 500.0, 501.0, 1.5, 1.0);
            let rgb = image::RgbImage::from_fn(3, 2, |u, v| image::Rgb([u as u8, v as u8, 7]));
            let options = WriterOptions { compression: ChunkCompression::Lz4, dialect, ..Default::default() };
            let mut w = McapWriter::create_with(&p, &options).unwrap();
            for k in 0..3u64 {
                w.camera_info("/c/info", 10 + k, "cam", &cam).unwrap();
                w.depth("/c/depth", 10 + k, "cam", &depth).unwrap();
                w.colour("/c/rgb", 10 + k, "cam", &rgb).unwrap();
                w.points("/c/points", 10 + k, "cam", &[[0.5, -0.25, 1.0], [f32::NAN, 0.0, 1.0]]).unwrap();
            }
            w.finish().unwrap();
            let rec = Recording::open(&p).unwrap();
            assert_eq!(rec.camera_info(Some("/c/info")).unwrap(), cam, "{dialect:?}");
            let (ch, format) = rec.image_channel(Some("/c/depth"), "").unwrap();
            assert_eq!((format.content, format.codec), (Content::Image, codec));
            let mut times = Vec::new();
            for m in rec.messages(ch, &Window { every: 2, ..Window::default() }).unwrap() {
                let m = m.unwrap();
                assert_eq!(decode_depth(format, m.data.as_deref().unwrap(), 0.001).unwrap(), depth);
                let header = crate::io::messages::image_header(format, m.data.as_deref().unwrap());
                assert_eq!((header.stamp_ns, header.frame_id.as_str()), (m.log_time_ns, "cam"));
                times.push(m.log_time_ns);
            }
            assert_eq!(times, [10, 12]);
            let (ch, format) = rec.image_channel(Some("/c/rgb"), "").unwrap();
            let m = rec.messages(ch, &Window::default()).unwrap().next().unwrap().unwrap();
            assert_eq!(crate::io::messages::decode_colour(format, m.data.as_deref().unwrap()).unwrap(), rgb);
            let (ch, format) = rec.channel(&[Content::PointCloud], Some("/c/points"), "", false).unwrap();
            let first = rec.messages(ch, &Window::default()).unwrap().next().unwrap().unwrap();
            let c = decode_points(format, first.data.as_deref().unwrap()).unwrap();
            assert_eq!((c.points, c.input_count, c.nonfinite_count), (vec![[0.5, -0.25, 1.0]], 2, 1));
            let e = rec.image_channel(Some("/nope"), "").unwrap_err().to_string();
            assert!(e.contains("[/c/depth, /c/rgb]"), "{e}");
            let e = rec.image_channel(Some("/c/points"), "").unwrap_err().to_string();
            assert!(e.contains("`/c/points` is not read as") && e.contains("it carries `"), "{e}");
        }
    }
}
