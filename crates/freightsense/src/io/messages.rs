//! The messages a recording carries images, calibrations and clouds in:
//! ROS 2 `sensor_msgs` in CDR (the RealSense wrapper, rosbag2) and the
//! Foxglove schemas in JSON or protobuf (Foxglove's SDK and recorders),
//! each decoded into one plain form before its pixels or points are read.

use crate::camera::CameraModel;
use crate::depth::DepthImage;
use base64::Engine as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `sensor_msgs/msg/Image`.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`.
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// `sensor_msgs/msg/CameraInfo`.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// `sensor_msgs/msg/PointCloud2`.
pub const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
/// `foxglove.RawImage`.
pub const FOXGLOVE_RAW_IMAGE: &str = "foxglove.RawImage";
/// `foxglove.CompressedImage`.
pub const FOXGLOVE_COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";
/// `foxglove.CameraCalibration`.
pub const FOXGLOVE_CAMERA_CALIBRATION: &str = "foxglove.CameraCalibration";
/// `foxglove.PointCloud`.
pub const FOXGLOVE_POINT_CLOUD: &str = "foxglove.PointCloud";

/// What a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Content {
    /// Raw pixels (`Image`, `foxglove.RawImage`).
    Image,
    /// An encoded image (`CompressedImage`, `foxglove.CompressedImage`).
    CompressedImage,
    /// Intrinsics (`CameraInfo`, `foxglove.CameraCalibration`).
    CameraInfo,
    /// Points (`PointCloud2`, `foxglove.PointCloud`).
    PointCloud,
}

impl Content {
    /// The ROS 2 and Foxglove schema names of this content.
    pub fn schemas(self) -> [&'static str; 2] {
        match self {
            Content::Image => [IMAGE, FOXGLOVE_RAW_IMAGE],
            Content::CompressedImage => [COMPRESSED_IMAGE, FOXGLOVE_COMPRESSED_IMAGE],
            Content::CameraInfo => [CAMERA_INFO, FOXGLOVE_CAMERA_CALIBRATION],
            Content::PointCloud => [POINT_CLOUD2, FOXGLOVE_POINT_CLOUD],
        }
    }

    /// Whether this is an image of either kind.
    pub fn is_image(self) -> bool {
        matches!(self, Content::Image | Content::CompressedImage)
    }
}

/// How a channel's messages are serialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    /// ROS 2 CDR, little or big endian as its encapsulation header says.
    Cdr,
    /// JSON, byte arrays in base64 (Foxglove's JSON encoding).
    Json,
    /// Protocol buffers (Foxglove's `.proto` schemas).
    Protobuf,
}

/// A channel's content and serialisation: what its decoders need to know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Format {
    /// What it carries.
    pub content: Content,
    /// How.
    pub codec: Codec,
}

impl Format {
    /// The format of a channel with schema `schema` and message encoding
    /// `encoding`, or why it is not one read here (naming both).
    pub fn of(schema: &str, encoding: &str) -> std::result::Result<Format, String> {
        let content = [Content::Image, Content::CompressedImage, Content::CameraInfo, Content::PointCloud]
            .into_iter()
            .find(|c| c.schemas().contains(&schema))
            .ok_or_else(|| {
                let shown = if schema.is_empty() { "no schema".to_string() } else { format!("schema `{schema}`") };
                format!("{shown}: not an image, camera calibration or point cloud schema this reads")
            })?;
        let ros = schema.starts_with("sensor_msgs/");
        let codec = match (ros, encoding) {
            (true, "cdr") => Codec::Cdr,
            (false, "json") => Codec::Json,
            (false, "protobuf") => Codec::Protobuf,
            (true, other) => return Err(format!("`{schema}` in message encoding `{other}`; it is read as cdr")),
            (false, other) => {
                return Err(format!("`{schema}` in message encoding `{other}`; it is read as json or protobuf"));
            }
        };
        Ok(Format { content, codec })
    }
}

// ---- ROS 2 messages (CDR) ---------------------------------------------------

/// `builtin_interfaces/msg/Time`.
#[derive(Deserialize, Serialize)]
pub(crate) struct RosTime {
    pub(crate) sec: i32,
    pub(crate) nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Deserialize, Serialize)]
pub(crate) struct RosHeader {
    pub(crate) stamp: RosTime,
    pub(crate) frame_id: String,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Deserialize, Serialize, Default)]
pub(crate) struct RosRoi {
    pub(crate) x_offset: u32,
    pub(crate) y_offset: u32,
    pub(crate) height: u32,
    pub(crate) width: u32,
    pub(crate) do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo` as CDR lays it out (read here, written by `mcap_write`).
#[derive(Deserialize, Serialize)]
pub(crate) struct RosCameraInfo {
    pub(crate) header: RosHeader,
    pub(crate) height: u32,
    pub(crate) width: u32,
    pub(crate) distortion_model: String,
    pub(crate) d: Vec<f64>,
    pub(crate) k: [f64; 9],
    pub(crate) r: [f64; 9],
    pub(crate) p: [f64; 12],
    pub(crate) binning_x: u32,
    pub(crate) binning_y: u32,
    pub(crate) roi: RosRoi,
}

/// `sensor_msgs/msg/Image` as CDR lays it out.
#[derive(Deserialize)]
struct RosImage {
    // Read for the layout; `image_header` reads it alone.
    #[allow(dead_code)]
    header: RosHeader,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage` as CDR lays it out.
#[derive(Deserialize)]
struct RosCompressedImage {
    // Read for the layout; `image_header` reads it alone.
    #[allow(dead_code)]
    header: RosHeader,
    format: String,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
}

/// `sensor_msgs/msg/PointField`.
#[derive(Deserialize)]
struct RosPointField {
    name: String,
    offset: u32,
    datatype: u8,
    #[allow(dead_code)]
    count: u32,
}

/// `sensor_msgs/msg/PointCloud2` as CDR lays it out.
#[derive(Deserialize)]
#[allow(dead_code)]
struct RosPointCloud2 {
    header: RosHeader,
    height: u32,
    width: u32,
    fields: Vec<RosPointField>,
    is_bigendian: bool,
    point_step: u32,
    row_step: u32,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
    is_dense: bool,
}

fn ros_stamp_ns(t: &RosTime) -> u64 {
    (t.sec.max(0) as u64).saturating_mul(1_000_000_000).saturating_add(t.nanosec as u64)
}

/// The layout of a CDR message as far as its lengths go: the `cdr` crate
/// allocates a string or byte sequence at the length the message claims
/// before reading it, so every length is checked against the bytes that are
/// there first (a damaged length is an error, not a 4 GiB allocation).
#[derive(Clone, Copy)]
enum Cdr {
    /// A byte or bool.
    U8,
    /// A 4-byte integer.
    U32,
    /// A fixed array of f64.
    F64s(usize),
    /// A string or a sequence of bytes.
    Bytes,
    /// A sequence of f64.
    SeqF64,
    /// A sequence of structs of these fields.
    Seq(&'static [Cdr]),
}

/// `std_msgs/msg/Header`: stamp (sec, nanosec), frame_id.
const CDR_HEADER: [Cdr; 3] = [Cdr::U32, Cdr::U32, Cdr::Bytes];
const CDR_POINT_FIELD: [Cdr; 4] = [Cdr::Bytes, Cdr::U32, Cdr::U8, Cdr::U32];

/// Walks `layout` over a CDR message, checking each length against what is left.
fn check_cdr_lengths(bytes: &[u8], layout: &[&[Cdr]]) -> std::result::Result<(), String> {
    struct Walk<'b> {
        body: &'b [u8],
        pos: usize,
        little: bool,
    }
    impl Walk<'_> {
        fn align(&mut self, n: usize) {
            self.pos = self.pos.div_ceil(n) * n;
        }
        fn take(&mut self, n: usize, what: &str) -> std::result::Result<(), String> {
            match self.pos.checked_add(n) {
                Some(end) if end <= self.body.len() => {
                    self.pos = end;
                    Ok(())
                }
                _ => Err(format!("{what} of {n} bytes runs past the message's {} bytes", self.body.len() + 4)),
            }
        }
        fn u32(&mut self) -> std::result::Result<usize, String> {
            self.align(4);
            let at = self.pos;
            self.take(4, "a length")?;
            let b: [u8; 4] = self.body[at..at + 4].try_into().map_err(|_| "a short length".to_string())?;
            Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) } as usize)
        }
        fn fields(&mut self, fields: &[Cdr]) -> std::result::Result<(), String> {
            for f in fields {
                match *f {
                    Cdr::U8 => self.take(1, "a byte")?,
                    Cdr::U32 => {
                        self.u32()?;
                    }
                    Cdr::F64s(n) => {
                        self.align(8);
                        self.take(8 * n, "a fixed array")?;
                    }
                    Cdr::Bytes => {
                        let n = self.u32()?;
                        self.take(n, "a string or byte sequence")?;
                    }
                    Cdr::SeqF64 => {
                        let n = self.u32()?;
                        self.align(8);
                        self.take(n.saturating_mul(8), "a sequence of numbers")?;
                    }
                    Cdr::Seq(inner) => {
                        let n = self.u32()?;
                        // Every element holds at least one byte: a count past what is left is damage.
                        if n > self.body.len() - self.pos {
                            return Err(format!(
                                "a sequence of {n} elements in a message of {} bytes",
                                self.body.len() + 4
                            ));
                        }
                        for _ in 0..n {
                            self.fields(inner)?;
                        }
                    }
                }
            }
            Ok(())
        }
    }
    let Some((head, body)) = bytes.split_first_chunk::<4>() else {
        return Err("shorter than its 4-byte encapsulation header".into());
    };
    let mut w = Walk { body, pos: 0, little: head[1] & 1 == 1 };
    layout.iter().try_for_each(|part| w.fields(part))
}

/// A CDR message of `layout` decoded as `T`, its lengths checked first; `what` names the type in errors.
fn from_cdr<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
    layout: &[&[Cdr]],
    what: &str,
) -> std::result::Result<T, String> {
    check_cdr_lengths(bytes, layout).map_err(|e| format!("not a CDR {what}: {e}"))?;
    cdr::deserialize(bytes).map_err(|e| format!("not a CDR {what}: {e}"))
}

// ---- Foxglove schemas (JSON and protobuf) -----------------------------------
// One struct per schema serves both encodings: serde reads the JSON
// encoding (byte arrays in base64), prost the protobuf one (the `.proto`
// field numbers). Fields not needed here are left out; both skip them.

/// `google.protobuf.Timestamp`, `{sec, nsec}` in JSON.
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxgloveTime {
    #[prost(int64, tag = "1")]
    #[serde(rename = "sec")]
    pub(crate) seconds: i64,
    #[prost(int32, tag = "2")]
    #[serde(rename = "nsec")]
    pub(crate) nanos: i32,
}

impl FoxgloveTime {
    /// The time `t_ns` nanoseconds after the epoch.
    pub(crate) fn from_ns(t_ns: u64) -> FoxgloveTime {
        FoxgloveTime { seconds: (t_ns / 1_000_000_000) as i64, nanos: (t_ns % 1_000_000_000) as i32 }
    }

    fn ns(&self) -> u64 {
        (self.seconds.max(0) as u64).saturating_mul(1_000_000_000).saturating_add(self.nanos.max(0) as u64)
    }
}

fn from_base64<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Vec<u8>, D::Error> {
    let s = String::deserialize(d)?;
    base64::engine::general_purpose::STANDARD.decode(s.as_bytes()).map_err(serde::de::Error::custom)
}

fn to_base64<S: Serializer>(bytes: &[u8], s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

/// `foxglove.RawImage`.
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxgloveRawImage {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "7")]
    pub(crate) frame_id: String,
    #[prost(fixed32, tag = "2")]
    pub(crate) width: u32,
    #[prost(fixed32, tag = "3")]
    pub(crate) height: u32,
    #[prost(string, tag = "4")]
    pub(crate) encoding: String,
    #[prost(fixed32, tag = "5")]
    pub(crate) step: u32,
    #[prost(bytes = "vec", tag = "6")]
    #[serde(deserialize_with = "from_base64", serialize_with = "to_base64")]
    pub(crate) data: Vec<u8>,
}

/// `foxglove.CompressedImage`.
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxgloveCompressedImage {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "4")]
    pub(crate) frame_id: String,
    #[prost(bytes = "vec", tag = "2")]
    #[serde(deserialize_with = "from_base64", serialize_with = "to_base64")]
    pub(crate) data: Vec<u8>,
    #[prost(string, tag = "3")]
    pub(crate) format: String,
}

/// `foxglove.PackedElementField`; `type` is its `NumericType` (FLOAT32 = 7, FLOAT64 = 8, as in ROS).
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxgloveField {
    #[prost(string, tag = "1")]
    pub(crate) name: String,
    #[prost(fixed32, tag = "2")]
    pub(crate) offset: u32,
    #[prost(int32, tag = "3")]
    #[serde(rename = "type", deserialize_with = "numeric_type")]
    pub(crate) kind: i32,
}

/// A `NumericType` in JSON: its number, or its name as some writers give it.
fn numeric_type<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<i32, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either {
        Number(i32),
        Name(String),
    }
    const NAMES: [&str; 9] = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"];
    match Either::deserialize(d)? {
        Either::Number(n) => Ok(n),
        Either::Name(s) => NAMES
            .iter()
            .position(|n| *n == s)
            .map(|k| k as i32)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown NumericType `{s}`"))),
    }
}

/// `foxglove.PointCloud` (its `pose` is not read: points are taken in `frame_id` as recorded).
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxglovePointCloud {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "2")]
    pub(crate) frame_id: String,
    #[prost(fixed32, tag = "4")]
    pub(crate) point_stride: u32,
    #[prost(message, repeated, tag = "5")]
    pub(crate) fields: Vec<FoxgloveField>,
    #[prost(bytes = "vec", tag = "6")]
    #[serde(deserialize_with = "from_base64", serialize_with = "to_base64")]
    pub(crate) data: Vec<u8>,
}

/// `foxglove.CameraCalibration`.
#[derive(Clone, PartialEq, prost::Message, Deserialize, Serialize)]
#[serde(default)]
pub(crate) struct FoxgloveCalibration {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "9")]
    pub(crate) frame_id: String,
    #[prost(fixed32, tag = "2")]
    pub(crate) width: u32,
    #[prost(fixed32, tag = "3")]
    pub(crate) height: u32,
    #[prost(string, tag = "4")]
    pub(crate) distortion_model: String,
    #[prost(double, repeated, tag = "5")]
    #[serde(rename = "D")]
    pub(crate) d: Vec<f64>,
    #[prost(double, repeated, tag = "6")]
    #[serde(rename = "K")]
    pub(crate) k: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    #[serde(rename = "R")]
    pub(crate) r: Vec<f64>,
    #[prost(double, repeated, tag = "8")]
    #[serde(rename = "P")]
    pub(crate) p: Vec<f64>,
}

/// Reads one message of `T` in a Foxglove encoding (`name` for the error).
fn foxglove<T: prost::Message + Default + for<'de> Deserialize<'de>>(
    codec: Codec,
    bytes: &[u8],
    name: &str,
) -> std::result::Result<T, String> {
    match codec {
        Codec::Json => serde_json::from_slice(bytes).map_err(|e| format!("not a JSON {name}: {e}")),
        Codec::Protobuf => T::decode(bytes).map_err(|e| format!("not a protobuf {name}: {e}")),
        Codec::Cdr => Err(format!("{name} is not read from CDR")),
    }
}

// ---- The plain forms every encoding decodes into ----------------------------

/// Raw pixels as any of the image schemas carries them.
struct RawPixels {
    width: u32,
    height: u32,
    encoding: String,
    big_endian: bool,
    step: u32,
    data: Vec<u8>,
}

/// An encoded image and its format string.
struct Encoded {
    format: String,
    data: Vec<u8>,
}

/// An image message in its plain form.
enum AnyImage {
    Raw(RawPixels),
    Encoded(Encoded),
}

fn image(format: Format, bytes: &[u8]) -> std::result::Result<AnyImage, String> {
    Ok(match (format.content, format.codec) {
        (Content::Image, Codec::Cdr) => {
            let layout = [Cdr::U32, Cdr::U32, Cdr::Bytes, Cdr::U8, Cdr::U32, Cdr::Bytes];
            let m: RosImage = from_cdr(bytes, &[&CDR_HEADER, &layout], "Image")?;
            AnyImage::Raw(RawPixels {
                width: m.width,
                height: m.height,
                encoding: m.encoding,
                big_endian: m.is_bigendian != 0,
                step: m.step,
                data: m.data,
            })
        }
        (Content::Image, codec) => {
            let m: FoxgloveRawImage = foxglove(codec, bytes, FOXGLOVE_RAW_IMAGE)?;
            // Foxglove's 16- and 32-bit encodings are little endian by definition.
            AnyImage::Raw(RawPixels {
                width: m.width,
                height: m.height,
                encoding: m.encoding,
                big_endian: false,
                step: m.step,
                data: m.data,
            })
        }
        (Content::CompressedImage, Codec::Cdr) => {
            let m: RosCompressedImage = from_cdr(bytes, &[&CDR_HEADER, &[Cdr::Bytes, Cdr::Bytes]], "CompressedImage")?;
            AnyImage::Encoded(Encoded { format: m.format, data: m.data })
        }
        (Content::CompressedImage, codec) => {
            let m: FoxgloveCompressedImage = foxglove(codec, bytes, FOXGLOVE_COMPRESSED_IMAGE)?;
            AnyImage::Encoded(Encoded { format: m.format, data: m.data })
        }
        (other, _) => return Err(format!("{other:?} is not an image")),
    })
}

/// When and in which frame an image was taken, as its own message says.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ImageHeader {
    /// The message's stamp (not the recording's log time), ns; 0 when it has none.
    pub stamp_ns: u64,
    /// The camera's frame id (`camera_color_optical_frame`, …), empty when it has none.
    pub frame_id: String,
}

/// The stamp and frame of a Foxglove image message, its pixels skipped
/// (`frame_id` is field 7 of `RawImage`, 4 of `CompressedImage`).
#[derive(Clone, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
struct FoxgloveRawImageHeader {
    #[prost(message, optional, tag = "1")]
    timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "7")]
    frame_id: String,
}

/// See [`FoxgloveRawImageHeader`].
#[derive(Clone, PartialEq, prost::Message, Deserialize)]
#[serde(default)]
struct FoxgloveCompressedImageHeader {
    #[prost(message, optional, tag = "1")]
    timestamp: Option<FoxgloveTime>,
    #[prost(string, tag = "4")]
    frame_id: String,
}

/// The header of an image message, or an empty one when the message does
/// not decode; the pixels are not decoded. Annotations are matched to
/// images by it.
pub fn image_header(format: Format, bytes: &[u8]) -> ImageHeader {
    let of = |t: Option<FoxgloveTime>, frame_id| ImageHeader { stamp_ns: t.map_or(0, |t| t.ns()), frame_id };
    let header = match (format.codec, format.content) {
        // Every ROS image message starts with its header.
        (Codec::Cdr, _) => from_cdr::<RosHeader>(bytes, &[&CDR_HEADER], "Header")
            .map(|h| ImageHeader { stamp_ns: ros_stamp_ns(&h.stamp), frame_id: h.frame_id }),
        (codec, Content::CompressedImage) => {
            foxglove::<FoxgloveCompressedImageHeader>(codec, bytes, FOXGLOVE_COMPRESSED_IMAGE)
                .map(|h| of(h.timestamp, h.frame_id))
        }
        (codec, _) => {
            foxglove::<FoxgloveRawImageHeader>(codec, bytes, FOXGLOVE_RAW_IMAGE).map(|h| of(h.timestamp, h.frame_id))
        }
    };
    header.unwrap_or_default()
}

/// One colour message's image, or why it has none (the frame's error, not the recording's).
pub fn decode_colour(format: Format, bytes: &[u8]) -> std::result::Result<image::RgbImage, String> {
    let img = match image(format, bytes)? {
        AnyImage::Encoded(e) => {
            let img = crate::io::image::decode_bytes(&e.data, None)
                .map_err(|err| format!("compressed image ({}) does not decode: {err}", e.format))?;
            return Ok(img.to_rgb8());
        }
        AnyImage::Raw(r) => r,
    };
    let channels = match img.encoding.as_str() {
        "rgb8" | "bgr8" | "8UC3" => 3,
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

/// Depth in metres above which 32FC1 depth no longer fits 16 bits at 0.1 mm.
const FINE_DEPTH_MAX_M: f32 = 6.5;

/// One depth message's image: `16UC1`/`mono16` (millimetres, the ROS
/// convention, unless `scale_16` says otherwise), `32FC1` (metres; stored
/// at 0.1 mm, or 1 mm when it reaches past 6.5 m), image_transport's
/// `compressedDepth` PNG, or a 16-bit grey PNG. Or why it has none.
pub fn decode_depth(format: Format, bytes: &[u8], scale_16: f64) -> std::result::Result<DepthImage, String> {
    let img = match image(format, bytes)? {
        AnyImage::Encoded(e) => return encoded_depth(&e, scale_16),
        AnyImage::Raw(r) => r,
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let bytes_per = match img.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        other => return Err(format!("depth encoding `{other}`, want 16UC1, mono16 or 32FC1")),
    };
    if w == 0 || h == 0 || step < bytes_per * w || img.data.len() < step * h {
        return Err(format!("{} bytes for {w}×{h} {} at step {step}", img.data.len(), img.encoding));
    }
    let be = img.big_endian;
    let rows = (0..h).map(|v| &img.data[v * step..v * step + bytes_per * w]);
    let (data, scale) = if bytes_per == 2 {
        let mut d = Vec::with_capacity(w * h);
        for r in rows {
            let pairs = r.chunks_exact(2).map(|b| [b[0], b[1]]);
            if be {
                d.extend(pairs.map(u16::from_be_bytes));
            } else {
                d.extend(pairs.map(u16::from_le_bytes));
            }
        }
        (d, scale_16)
    } else {
        let mut m = Vec::with_capacity(w * h);
        for r in rows {
            let quads = r.chunks_exact(4).map(|b| [b[0], b[1], b[2], b[3]]);
            if be {
                m.extend(quads.map(f32::from_be_bytes));
            } else {
                m.extend(quads.map(f32::from_le_bytes));
            }
        }
        let far = m.iter().any(|&z| z.is_finite() && z > FINE_DEPTH_MAX_M);
        let scale = if far { 0.001 } else { 0.0001 };
        let to_units =
            |z: f32| if z.is_finite() && z > 0.0 { (z as f64 / scale).round().min(65535.0) as u16 } else { 0 };
        (m.into_iter().map(to_units).collect(), scale)
    };
    Ok(DepthImage { width: img.width, height: img.height, data, scale })
}

/// Depth in an encoded image: image_transport's `compressedDepth` (a
/// 12-byte header before a 16-bit PNG) or a plain 16-bit grey PNG.
fn encoded_depth(e: &Encoded, scale_16: f64) -> std::result::Result<DepthImage, String> {
    let png = if e.format.contains("compressedDepth") {
        if !e.format.starts_with("16UC1") && !e.format.starts_with("mono16") {
            return Err(format!("compressedDepth `{}`: only 16UC1 (PNG) depth is read", e.format));
        }
        // The ConfigHeader: the format and two quantisation floats (used only for 32-bit depth).
        e.data.get(12..).ok_or("compressedDepth shorter than its 12-byte header")?
    } else {
        &e.data[..]
    };
    let img = crate::io::image::decode_bytes(png, Some(image::ImageFormat::Png))
        .map_err(|err| format!("compressed depth (`{}`) is not a PNG that decodes: {err}", e.format))?;
    let image::DynamicImage::ImageLuma16(g) = img else {
        return Err(format!("compressed depth (`{}`) is not a 16-bit grey PNG", e.format));
    };
    let (w, h) = g.dimensions();
    Ok(DepthImage { width: w, height: h, data: g.into_raw(), scale: scale_16 })
}

/// The camera in one calibration message (`CameraInfo`, `foxglove.CameraCalibration`).
pub fn decode_camera_info(format: Format, bytes: &[u8]) -> std::result::Result<CameraModel, String> {
    let (w, h, k, d, model) = match format.codec {
        Codec::Cdr => {
            use Cdr::*;
            let layout = [U32, U32, Bytes, SeqF64, F64s(9), F64s(9), F64s(12), U32, U32, U32, U32, U32, U32, U8];
            let m: RosCameraInfo = from_cdr(bytes, &[&CDR_HEADER, &layout], "CameraInfo")?;
            (m.width, m.height, m.k.to_vec(), m.d, m.distortion_model)
        }
        codec => {
            let m: FoxgloveCalibration = foxglove(codec, bytes, FOXGLOVE_CAMERA_CALIBRATION)?;
            (m.width, m.height, m.k, m.d, m.distortion_model)
        }
    };
    crate::io::rig::camera_from_info(w, h, &k, &d, &model)
}

/// The points of one point cloud message, camera frame as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudMessage {
    /// Finite points, metres.
    pub points: Vec<[f32; 3]>,
    /// Points in the message (`width × height`).
    pub input_count: usize,
    /// Points dropped for a NaN or infinite coordinate (no return).
    pub nonfinite_count: usize,
    /// The header's frame id.
    pub frame_id: String,
}

/// The x, y, z of one `PointCloud2` (float32 or float64 fields at any
/// offsets and point step, either endianness, organised or not) or
/// `foxglove.PointCloud` (little endian, unorganised) message, or why it has none.
pub fn decode_points(format: Format, bytes: &[u8]) -> std::result::Result<CloudMessage, String> {
    struct Layout {
        fields: Vec<(String, usize, i32)>,
        big_endian: bool,
        step: usize,
        row_step: usize,
        width: usize,
        height: usize,
        data: Vec<u8>,
        frame_id: String,
    }
    let l = match format.codec {
        Codec::Cdr => {
            use Cdr::*;
            let layout = [U32, U32, Seq(&CDR_POINT_FIELD), U8, U32, U32, Bytes, U8];
            let m: RosPointCloud2 = from_cdr(bytes, &[&CDR_HEADER, &layout], "PointCloud2")?;
            Layout {
                fields: m.fields.into_iter().map(|f| (f.name, f.offset as usize, f.datatype as i32)).collect(),
                big_endian: m.is_bigendian,
                step: m.point_step as usize,
                row_step: m.row_step as usize,
                width: m.width as usize,
                height: m.height as usize,
                data: m.data,
                frame_id: m.header.frame_id,
            }
        }
        codec => {
            let m: FoxglovePointCloud = foxglove(codec, bytes, FOXGLOVE_POINT_CLOUD)?;
            let step = m.point_stride as usize;
            if step == 0 {
                return Err("foxglove.PointCloud with point_stride 0".into());
            }
            let n = m.data.len() / step;
            Layout {
                fields: m.fields.into_iter().map(|f| (f.name, f.offset as usize, f.kind)).collect(),
                big_endian: false,
                step,
                row_step: n * step,
                width: n,
                height: 1,
                data: m.data,
                frame_id: m.frame_id,
            }
        }
    };
    let field = |name: &str| -> std::result::Result<(usize, i32), String> {
        let (_, offset, kind) = l.fields.iter().find(|f| f.0 == name).ok_or_else(|| {
            let names: Vec<&str> = l.fields.iter().map(|f| f.0.as_str()).collect();
            format!("point cloud has no `{name}` field (fields: [{}])", names.join(", "))
        })?;
        match kind {
            7 | 8 => Ok((*offset, *kind)),
            t => Err(format!("point cloud field `{name}` has datatype {t}, want FLOAT32 (7) or FLOAT64 (8)")),
        }
    };
    let xyz = [field("x")?, field("y")?, field("z")?];
    let (step, row_step, w, h) = (l.step, l.row_step, l.width, l.height);
    let need = xyz.iter().map(|&(o, t)| o + if t == 7 { 4 } else { 8 }).max().unwrap_or(0);
    if step < need || (h > 0 && row_step < w * step) || l.data.len() < row_step * h.saturating_sub(1) + w * step {
        return Err(format!(
            "point cloud of {w}×{h} points at point step {step}, row step {row_step} does not fit its {} bytes",
            l.data.len()
        ));
    }
    let be = l.big_endian;
    let read = |p: &[u8], (o, t): (usize, i32)| -> f32 {
        if t == 7 {
            let b = [p[o], p[o + 1], p[o + 2], p[o + 3]];
            if be { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) }
        } else {
            let b: [u8; 8] = p[o..o + 8].try_into().expect("8 bytes");
            (if be { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) }) as f32
        }
    };
    let mut points = Vec::with_capacity(w * h);
    let mut nonfinite = 0;
    for v in 0..h {
        for p in l.data[v * row_step..v * row_step + w * step].chunks_exact(step) {
            let q = [read(p, xyz[0]), read(p, xyz[1]), read(p, xyz[2])];
            if q.iter().all(|c| c.is_finite()) {
                points.push(q);
            } else {
                nonfinite += 1;
            }
        }
    }
    Ok(CloudMessage { points, input_count: w * h, nonfinite_count: nonfinite, frame_id: l.frame_id })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixed32(tag: u8, v: u32) -> Vec<u8> {
        let mut b = vec![(tag << 3) | 5];
        b.extend(v.to_le_bytes());
        b
    }

    fn bytes(tag: u8, v: &[u8]) -> Vec<u8> {
        let mut b = vec![(tag << 3) | 2, v.len() as u8];
        b.extend(v);
        b
    }

    const PB: fn(Content) -> Format = |content| Format { content, codec: Codec::Protobuf };
    const JSON: fn(Content) -> Format = |content| Format { content, codec: Codec::Json };

    #[test]
    fn protobuf_messages_are_read_by_the_foxglove_field_numbers() {
        // foxglove.RawImage, encoded by hand from RawImage.proto: 2×1 mono16 depth of 1 m and 2.5 m.
        let pixels = [1000u16.to_le_bytes(), 2500u16.to_le_bytes()].concat();
        let raw =
            [fixed32(2, 2), fixed32(3, 1), bytes(4, b"mono16"), fixed32(5, 4), bytes(6, &pixels), bytes(7, b"cam")]
                .concat();
        let d = decode_depth(PB(Content::Image), &raw, 0.001).unwrap();
        assert_eq!((d.width, d.height, d.data), (2, 1, vec![1000, 2500]));
        assert_eq!(image_header(PB(Content::Image), &raw), ImageHeader { stamp_ns: 0, frame_id: "cam".into() });

        // foxglove.PointCloud: a float32 x, y, z field each (type 7 = FLOAT32), 16-byte stride.
        let field = |name: &[u8], offset| [bytes(1, name), fixed32(2, offset), vec![3 << 3, 7]].concat();
        let mut data = Vec::new();
        for p in [[0.5f32, -1.0, 2.0], [f32::NAN, 0.0, 1.0]] {
            data.extend(p.iter().flat_map(|c| c.to_le_bytes()));
            data.extend([0u8; 4]);
        }
        let cloud = [
            bytes(2, b"cam"),
            fixed32(4, 16),
            bytes(5, &field(b"x", 0)),
            bytes(5, &field(b"y", 4)),
            bytes(5, &field(b"z", 8)),
            bytes(6, &data),
        ]
        .concat();
        let c = decode_points(PB(Content::PointCloud), &cloud).unwrap();
        assert_eq!((c.points, c.input_count, c.nonfinite_count), (vec![[0.5, -1.0, 2.0]], 2, 1));
        assert_eq!(c.frame_id, "cam");

        // foxglove.CameraCalibration: K packed at field 6, D at 5.
        let k = [600.0f64, 0.0, 320.0, 0.0, 601.0, 240.0, 0.0, 0.0, 1.0];
        let packed: Vec<u8> = k.iter().flat_map(|v| v.to_le_bytes()).collect();
        let d: Vec<u8> = [0.1f64, 0.0, 0.0, 0.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let calib =
            [fixed32(2, 640), fixed32(3, 480), bytes(4, b"plumb_bob"), bytes(5, &d), bytes(6, &packed)].concat();
        let cam = decode_camera_info(PB(Content::CameraInfo), &calib).unwrap();
        assert_eq!((cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy), (640, 480, 600.0, 601.0, 320.0, 240.0));
        assert!(matches!(cam.distortion, crate::camera::Distortion::BrownConrady { coeffs } if coeffs[0] == 0.1));

        let e = decode_depth(PB(Content::Image), &[0xff, 0xff], 0.001).unwrap_err();
        assert!(e.starts_with("not a protobuf foxglove.RawImage"), "{e}");
    }

    #[test]
    fn json_messages_carry_bytes_in_base64_and_numeric_types_by_number_or_name() {
        let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
        let rgb = b64(&[255, 0, 0, 0, 0, 255]);
        let msg = format!(
            r#"{{"timestamp": {{"sec": 3, "nsec": 5}}, "frame_id": "c", "width": 2, "height": 1,
                "encoding": "bgr8", "step": 6, "data": "{rgb}"}}"#
        );
        let img = decode_colour(JSON(Content::Image), msg.as_bytes()).unwrap();
        assert_eq!(img.as_raw(), &[0, 0, 255, 255, 0, 0]);
        let header = image_header(JSON(Content::Image), msg.as_bytes());
        assert_eq!(header, ImageHeader { stamp_ns: 3_000_000_005, frame_id: "c".into() });

        let data = b64(&[1.5f64.to_le_bytes(), 2.0f64.to_le_bytes(), 3.0f64.to_le_bytes()].concat());
        let cloud = format!(
            r#"{{"frame_id": "c", "point_stride": 24, "data": "{data}", "fields": [
                {{"name": "x", "offset": 0, "type": 8}}, {{"name": "y", "offset": 8, "type": "FLOAT64"}},
                {{"name": "z", "offset": 16, "type": 8}}]}}"#
        );
        let c = decode_points(JSON(Content::PointCloud), cloud.as_bytes()).unwrap();
        assert_eq!(c.points, vec![[1.5, 2.0, 3.0]]);
        let e = decode_points(JSON(Content::PointCloud), cloud.replace("\"x\"", "\"u\"").as_bytes()).unwrap_err();
        assert!(e.contains("no `x` field (fields: [u, y, z])"), "{e}");

        // A 16-bit grey PNG in a foxglove.CompressedImage reads as depth.
        let g = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 1, vec![1200u16, 0]).unwrap();
        let mut png = Vec::new();
        g.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        let msg =
            format!(r#"{{"format": "png", "frame_id": "d", "timestamp": {{"sec": 1}}, "data": "{}"}}"#, b64(&png));
        let header = image_header(JSON(Content::CompressedImage), msg.as_bytes());
        assert_eq!(header, ImageHeader { stamp_ns: 1_000_000_000, frame_id: "d".into() });
        let d = decode_depth(JSON(Content::CompressedImage), msg.as_bytes(), 0.001).unwrap();
        assert_eq!(d.data, vec![1200, 0]);
        let e = decode_depth(JSON(Content::CompressedImage), br#"{"format": "png", "data": "@@"}"#, 0.001);
        assert!(e.unwrap_err().starts_with("not a JSON foxglove.CompressedImage"));
    }

    #[test]
    fn a_schema_or_encoding_not_read_here_is_named() {
        assert_eq!(Format::of(IMAGE, "cdr").unwrap(), Format { content: Content::Image, codec: Codec::Cdr });
        assert_eq!(Format::of(FOXGLOVE_POINT_CLOUD, "protobuf").unwrap(), PB(Content::PointCloud));
        let e = Format::of(IMAGE, "json").unwrap_err();
        assert_eq!(e, "`sensor_msgs/msg/Image` in message encoding `json`; it is read as cdr");
        let e = Format::of(FOXGLOVE_RAW_IMAGE, "flatbuffer").unwrap_err();
        assert!(e.contains("`flatbuffer`") && e.contains("json or protobuf"), "{e}");
        let e = Format::of("std_msgs/msg/String", "cdr").unwrap_err();
        assert!(e.starts_with("schema `std_msgs/msg/String`: not an image"), "{e}");
    }
}
