//! PLY point clouds through ply-rs: ASCII and binary (both endians), float or
//! double coordinates, extra vertex properties, other elements skipped.
//!
//! ply-rs parses the header, the elements before the vertices and vertices
//! with list properties. Vertices of plain scalars, the layout every point
//! cloud writer uses, are decoded here: in binary from the byte layout the
//! header gives, since ply-rs's per-property `String` keys cost more than the
//! decoding itself; in ASCII because ply-rs's grammar refuses the `nan` PCL
//! writes for invalid points. `read_ply_filtered` keeps only what a map keeps
//! while decoding (see docs/BENCHMARKS.md).

use crate::cloud::{CloudFrame, PointCloud};
use crate::error::{Error, Result};
use ply_rs::parser::Parser;
use ply_rs::ply::{
    Addable, ElementDef, Encoding, Header, Property, PropertyAccess, PropertyDef, PropertyType, ScalarType,
};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

/// Reads a PLY file's `vertex` element (camera frame unless told otherwise).
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    with_file(path, |src| parse_source(src, None::<&NoMap>).map(|(v, _)| v.into_cloud()))
}

/// Maps a finite vertex to the point to keep, or drops it.
pub trait PointMap: Fn(&[f32; 3]) -> Option<[f32; 3]> + Sync {}
impl<F: Fn(&[f32; 3]) -> Option<[f32; 3]> + Sync> PointMap for F {}

/// The map of a plain read (never called).
type NoMap = fn(&[f32; 3]) -> Option<[f32; 3]>;

/// The points of a PLY that `map` keeps, read without holding the whole
/// cloud: a 1280×720 frame has ten times more points than lie above the
/// platform, and only those are wanted.
#[derive(Debug, Clone, PartialEq)]
pub struct FilteredPoints {
    /// The kept points, as `map` returned them.
    pub points: Vec<[f32; 3]>,
    /// Their colours, when the file has them.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Vertices in the file.
    pub input_count: usize,
    /// Vertices with a NaN or infinite coordinate (dropped before `map`).
    pub nonfinite_count: usize,
}

/// Reads a PLY file keeping what `map` keeps, with their colours.
pub fn read_ply_filtered(path: &Path, map: &impl PointMap) -> Result<FilteredPoints> {
    with_file(path, |src| parse_source(src, Some(map)).map(|(v, n)| v.into_filtered(n)))
}

/// [`read_ply_filtered`] from any buffered reader.
pub fn parse_ply_filtered<R: BufRead>(
    reader: &mut R,
    map: &impl PointMap,
) -> std::result::Result<FilteredPoints, String> {
    parse_source(&mut Streamed::new(reader), Some(map)).map(|(v, n)| v.into_filtered(n))
}

/// Reads a PLY from any buffered reader; errors are plain messages.
pub fn parse_ply<R: BufRead>(reader: &mut R) -> std::result::Result<PointCloud, String> {
    parse_source(&mut Streamed::new(reader), None::<&NoMap>).map(|(v, _)| v.into_cloud())
}

/// Runs `parse` over a file: mapped into memory when it is a regular file
/// (the vertex data is then decoded in place, with no copy through a read
/// buffer: a third of the reading time of a full frame), streamed otherwise.
fn with_file<T>(path: &Path, parse: impl FnOnce(&mut dyn VertexSource) -> std::result::Result<T, String>) -> Result<T> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let regular = file.metadata().map(|m| m.is_file() && m.len() > 0).unwrap_or(false);
    // SAFETY: the map is only read while this function runs. Another process
    // truncating or rewriting the file meanwhile could change or fault the
    // bytes under us, the same caveat every mmap reader (ripgrep among them)
    // accepts for files given on the command line.
    let mapped = regular.then(|| unsafe { memmap2::MmapOptions::new().populate().map(&file) }.ok()).flatten();
    let out = match &mapped {
        Some(m) => parse(&mut Mapped(&m[..])),
        None => parse(&mut Streamed::new(BufReader::with_capacity(1 << 20, file))),
    };
    out.map_err(|m| Error::format(path, m))
}

/// Where the parser reads from: a buffered reader that can also hand out the
/// next `len` bytes of vertex data, in place when the data is in memory.
trait VertexSource: BufRead {
    /// The next `len` bytes, or all that is left when fewer remain.
    fn next_bytes(&mut self, len: usize) -> std::io::Result<&[u8]>;
}

/// Bytes already in memory (a mapped file): vertex data is read in place.
struct Mapped<'a>(&'a [u8]);

impl Read for Mapped<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf)
    }
}

impl BufRead for Mapped<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        Ok(self.0)
    }
    fn consume(&mut self, amount: usize) {
        self.0 = &self.0[amount.min(self.0.len())..];
    }
}

impl VertexSource for Mapped<'_> {
    fn next_bytes(&mut self, len: usize) -> std::io::Result<&[u8]> {
        let (head, rest) = self.0.split_at(len.min(self.0.len()));
        self.0 = rest;
        Ok(head)
    }
}

/// A stream (stdin, a pipe): vertex data is copied into a reused buffer.
struct Streamed<R> {
    inner: R,
    buf: Vec<u8>,
}

impl<R> Streamed<R> {
    fn new(inner: R) -> Self {
        Streamed { inner, buf: Vec::new() }
    }
}

impl<R: BufRead> Read for Streamed<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.inner.read(buf)
    }
}

impl<R: BufRead> BufRead for Streamed<R> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        self.inner.fill_buf()
    }
    fn consume(&mut self, amount: usize) {
        self.inner.consume(amount)
    }
}

impl<R: BufRead> VertexSource for Streamed<R> {
    fn next_bytes(&mut self, len: usize) -> std::io::Result<&[u8]> {
        self.buf.resize(len, 0);
        let mut filled = 0;
        while filled < len {
            match self.inner.read(&mut self.buf[filled..]) {
                Ok(0) => break,
                Ok(k) => filled += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(&self.buf[..filled])
    }
}

/// Header, elements before the vertices, then the vertices (and their count).
fn parse_source<S: VertexSource + ?Sized, M: PointMap>(
    src: &mut S,
    map: Option<&M>,
) -> std::result::Result<(Vertices, usize), String> {
    let header = read_header(src)?;
    let def = seek_vertices(src, &header)?;
    Ok((read_vertices(src, &def, &header, map)?, def.count))
}

/// The longest header read, bytes (a header is a few hundred).
const MAX_HEADER_BYTES: usize = 1 << 16;

/// Reads the header up to `end_header` and checks every number in it fits
/// 64 bits before `ply-rs` parses it (its grammar panics on one that does not).
fn read_header<R: BufRead + ?Sized>(reader: &mut R) -> std::result::Result<Header, String> {
    let mut text = Vec::new();
    loop {
        let start = text.len();
        let n = (&mut *reader)
            .take((MAX_HEADER_BYTES - start) as u64)
            .read_until(b'\n', &mut text)
            .map_err(|e| format!("not a valid PLY header: {e}"))?;
        let line = &text[start..];
        if n == 0 || !line.ends_with(b"\n") {
            let why = if text.len() >= MAX_HEADER_BYTES { "longer than 64 KiB" } else { "no `end_header` line" };
            return Err(format!("not a valid PLY header: {why}"));
        }
        let too_big = line
            .split(|b| !b.is_ascii_digit())
            .find(|run| !run.is_empty() && std::str::from_utf8(run).ok().and_then(|r| r.parse::<u64>().ok()).is_none());
        if let Some(run) = too_big {
            return Err(format!(
                "not a valid PLY header: line {} holds the number {}, past 64 bits",
                text[..start].iter().filter(|&&b| b == b'\n').count() + 1,
                String::from_utf8_lossy(run)
            ));
        }
        if line.trim_ascii() == b"end_header" {
            break;
        }
    }
    Parser::<GeneralVertex>::new()
        .read_header(&mut std::io::Cursor::new(text))
        .map_err(|e| format!("not a valid PLY header: {}", first_line(&e.to_string())))
}

/// Consumes the elements before `vertex` and returns its definition.
fn seek_vertices<R: BufRead + ?Sized>(reader: &mut R, header: &Header) -> std::result::Result<ElementDef, String> {
    for (name, def) in &header.elements {
        if name == "vertex" {
            return Ok(def.clone());
        }
        // Elements before the vertices must be consumed to reach them.
        Parser::<Skip>::new().read_payload_for_element(&mut &mut *reader, def, header).map_err(|e| {
            format!("element `{name}` before the vertices is unreadable: {}", first_line(&e.to_string()))
        })?;
    }
    Err("has no `vertex` element".into())
}

fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or(s)
}

fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Most vertices reserved up front: a header may declare more than the file
/// holds (a truncated or hostile file), and that must end in an error, not an
/// allocation failure.
const MAX_RESERVE: usize = 1 << 20;

const COLOR_NAMES: [[&str; 3]; 3] =
    [["red", "r", "diffuse_red"], ["green", "g", "diffuse_green"], ["blue", "b", "diffuse_blue"]];

/// What the vertex readers return.
struct Vertices {
    points: Vec<[f32; 3]>,
    colors: Option<Vec<[u8; 3]>>,
    nonfinite: usize,
}

impl Vertices {
    fn into_cloud(self) -> PointCloud {
        PointCloud { frame: CloudFrame::Camera, points: self.points, colors: self.colors }
    }
    fn into_filtered(self, input_count: usize) -> FilteredPoints {
        FilteredPoints { points: self.points, colors: self.colors, input_count, nonfinite_count: self.nonfinite }
    }
}

fn read_vertices<S: VertexSource + ?Sized, M: PointMap>(
    reader: &mut S,
    def: &ElementDef,
    header: &Header,
    map: Option<&M>,
) -> std::result::Result<Vertices, String> {
    for axis in ["x", "y", "z"] {
        match def.properties.get(axis) {
            None => return Err(format!("vertex element has no `{axis}` property (needs x y z)")),
            Some(p) if matches!(p.data_type, PropertyType::List(..)) => {
                return Err(format!("vertex property `{axis}` is a list, not a scalar"));
            }
            Some(_) => {}
        }
    }
    let all_scalar = def.properties.iter().all(|(_, p)| matches!(p.data_type, PropertyType::Scalar(_)));
    let big_endian = match header.encoding {
        Encoding::Ascii => None,
        Encoding::BinaryBigEndian => Some(true),
        Encoding::BinaryLittleEndian => Some(false),
    };
    match big_endian {
        Some(be) if all_scalar => read_fixed_binary(reader, def, be, map),
        None if all_scalar => {
            let cloud = read_ascii_scalars(reader, def)?;
            Ok(apply_map(cloud, map))
        }
        _ => {
            let cloud = read_general(reader, def, header)?;
            Ok(apply_map(cloud, map))
        }
    }
}

/// A fully read cloud as [`Vertices`], through `map` when there is one.
fn apply_map<M: PointMap>(cloud: PointCloud, map: Option<&M>) -> Vertices {
    match map {
        None => Vertices { points: cloud.points, colors: cloud.colors, nonfinite: 0 },
        Some(map) => {
            let mut out =
                Vertices { points: Vec::new(), colors: cloud.colors.as_ref().map(|_| Vec::new()), nonfinite: 0 };
            for (i, p) in cloud.points.iter().enumerate() {
                if !p.iter().all(|c| c.is_finite()) {
                    out.nonfinite += 1;
                } else if let Some(q) = map(p) {
                    out.points.push(q);
                    if let (Some(c), Some(all)) = (out.colors.as_mut(), cloud.colors.as_ref()) {
                        c.push(all[i]);
                    }
                }
            }
            out
        }
    }
}

/// ASCII vertices of scalar properties, one line each. ply-rs's grammar
/// refuses `nan` and `inf`, which PCL writes for invalid points, so these
/// lines are split and parsed here (Rust's float parser takes both).
fn read_ascii_scalars<R: BufRead + ?Sized>(
    reader: &mut R,
    def: &ElementDef,
) -> std::result::Result<PointCloud, String> {
    let names: Vec<&str> = def.properties.iter().map(|(n, _)| n.as_str()).collect();
    let col = |n: &str| names.iter().position(|x| *x == n);
    let xyz = [col("x"), col("y"), col("z")].map(|c| c.expect("checked by the caller"));
    let rgb: Option<[usize; 3]> = (|| {
        let mut c = [0; 3];
        for (slot, alts) in c.iter_mut().zip(COLOR_NAMES) {
            *slot = alts.iter().find_map(|n| col(n))?;
        }
        Some(c)
    })();
    let color_is_float: Vec<bool> = def
        .properties
        .iter()
        .map(|(_, p)| matches!(p.data_type, PropertyType::Scalar(ScalarType::Float | ScalarType::Double)))
        .collect();
    let reserve = def.count.min(MAX_RESERVE);
    let mut points = Vec::with_capacity(reserve);
    let mut colors = rgb.map(|_| Vec::with_capacity(reserve));
    let mut line = String::new();
    let mut values: Vec<f64> = Vec::with_capacity(names.len());
    for k in 0..def.count {
        line.clear();
        let got = reader.read_line(&mut line).map_err(|e| format!("cannot read vertex data: {e}"))?;
        if got == 0 {
            return Err(format!("truncated: the header declares {} vertices but the data ends after {k}", def.count));
        }
        values.clear();
        for tok in line.split_ascii_whitespace().take(names.len()) {
            values.push(tok.parse().map_err(|_| format!("vertex {k}: `{tok}` is not a number"))?);
        }
        if values.len() < names.len() {
            return Err(format!("vertex {k} has {} values, the header declares {}", values.len(), names.len()));
        }
        points.push(xyz.map(|c| values[c] as f32));
        if let (Some(c), Some(out)) = (rgb, colors.as_mut()) {
            out.push(c.map(|i| {
                let ty = if color_is_float[i] { ScalarTypeCopy::F64 } else { ScalarTypeCopy::U8 };
                color_u8(values[i], ty)
            }));
        }
    }
    Ok(PointCloud { frame: CloudFrame::Camera, points, colors })
}

#[derive(Clone, Copy)]
struct Field {
    offset: usize,
    ty: ScalarTypeCopy,
}

#[derive(Clone, Copy)]
enum ScalarTypeCopy {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl From<&ScalarType> for ScalarTypeCopy {
    fn from(t: &ScalarType) -> Self {
        match t {
            ScalarType::Char => Self::I8,
            ScalarType::UChar => Self::U8,
            ScalarType::Short => Self::I16,
            ScalarType::UShort => Self::U16,
            ScalarType::Int => Self::I32,
            ScalarType::UInt => Self::U32,
            ScalarType::Float => Self::F32,
            ScalarType::Double => Self::F64,
        }
    }
}

#[inline(always)]
fn decode(bytes: &[u8], f: Field, be: bool) -> f64 {
    let b = &bytes[f.offset..];
    macro_rules! num {
        ($t:ty, $n:expr) => {{
            let a: [u8; $n] = b[..$n].try_into().expect("a field within its stride");
            (if be { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
        }};
    }
    match f.ty {
        ScalarTypeCopy::I8 => b[0] as i8 as f64,
        ScalarTypeCopy::U8 => b[0] as f64,
        ScalarTypeCopy::I16 => num!(i16, 2),
        ScalarTypeCopy::U16 => num!(u16, 2),
        ScalarTypeCopy::I32 => num!(i32, 4),
        ScalarTypeCopy::U32 => num!(u32, 4),
        ScalarTypeCopy::F32 => num!(f32, 4),
        ScalarTypeCopy::F64 => num!(f64, 8),
    }
}

/// Colour channel to 8 bits: integer channels are taken as 0–255, float
/// channels as 0–1 (the two conventions PLY writers use).
fn color_u8(value: f64, ty: ScalarTypeCopy) -> u8 {
    match ty {
        ScalarTypeCopy::F32 | ScalarTypeCopy::F64 => (value * 255.0).round().clamp(0.0, 255.0) as u8,
        _ => value.clamp(0.0, 255.0) as u8,
    }
}

fn read_fixed_binary<S: VertexSource + ?Sized, M: PointMap>(
    src: &mut S,
    def: &ElementDef,
    be: bool,
    map: Option<&M>,
) -> std::result::Result<Vertices, String> {
    let mut offset = 0;
    let mut fields = std::collections::HashMap::new();
    for (name, p) in &def.properties {
        if let PropertyType::Scalar(t) = &p.data_type {
            fields.insert(name.as_str(), Field { offset, ty: t.into() });
            offset += scalar_size(t);
        }
    }
    let stride = offset;
    let xyz = [fields["x"], fields["y"], fields["z"]];
    let color: Option<[Field; 3]> = (|| {
        let mut c = [xyz[0]; 3];
        for (slot, names) in c.iter_mut().zip(COLOR_NAMES) {
            *slot = *names.iter().find_map(|n| fields.get(n))?;
        }
        Some(c)
    })();
    let n = def.count;
    let want = n.checked_mul(stride).ok_or("vertex count overflows")?;
    // Filtered or not, room for every vertex: pages never written are never
    // touched, and a growing vector would copy what it holds at each step.
    let reserve = n.min(MAX_RESERVE);
    let mut out = Vertices {
        points: Vec::with_capacity(reserve),
        colors: color.map(|_| Vec::with_capacity(reserve)),
        nonfinite: 0,
    };
    // A chunk at a time, so a streamed file's bytes never sit in memory whole.
    let chunk_vertices = (1 << 20) / stride.max(1) + 1;
    let mut done = 0usize;
    while done < n {
        let count = chunk_vertices.min(n - done);
        let bytes = src.next_bytes(count * stride).map_err(|e| format!("cannot read vertex data: {e}"))?;
        if bytes.len() < count * stride {
            let have = done * stride + bytes.len();
            return Err(format!(
                "truncated: the header declares {n} vertices ({want} bytes) but the file holds {have} bytes of \
                 vertex data ({} whole vertices)",
                have / stride.max(1)
            ));
        }
        decode_chunk(bytes, stride, &xyz, color.as_ref(), be, map, &mut out);
        done += count;
    }
    Ok(out)
}

/// Decodes whole vertices of `bytes` into `out`, through `map` when given.
fn decode_chunk<M: PointMap>(
    bytes: &[u8],
    stride: usize,
    xyz: &[Field; 3],
    color: Option<&[Field; 3]>,
    be: bool,
    map: Option<&M>,
    out: &mut Vertices,
) {
    let f32_le = !be && xyz.iter().all(|f| matches!(f.ty, ScalarTypeCopy::F32));
    let u8_color = color.is_some_and(|c| c.iter().all(|f| matches!(f.ty, ScalarTypeCopy::U8)));
    let [ox, oy, oz] = [xyz[0].offset, xyz[1].offset, xyz[2].offset];
    // One 4-byte load per coordinate (a slice `try_into`), not four byte loads.
    let at = |v: &[u8], k: usize| f32::from_le_bytes(v[k..k + 4].try_into().expect("4 bytes"));
    let xyz_of = |v: &[u8]| {
        if f32_le {
            [at(v, ox), at(v, oy), at(v, oz)]
        } else {
            [decode(v, xyz[0], be) as f32, decode(v, xyz[1], be) as f32, decode(v, xyz[2], be) as f32]
        }
    };
    let color_of = |v: &[u8], f: &[Field; 3]| -> [u8; 3] {
        if u8_color {
            [v[f[0].offset], v[f[1].offset], v[f[2].offset]]
        } else {
            std::array::from_fn(|k| color_u8(decode(v, f[k], be), f[k].ty))
        }
    };
    match map {
        Some(map) => {
            let mut take = |q: [f32; 3], v: &[u8]| {
                if q.iter().all(|x| x.is_finite()) {
                    if let Some(p) = map(&q) {
                        out.points.push(p);
                        if let (Some(f), Some(c)) = (color, out.colors.as_mut()) {
                            c.push(color_of(v, f));
                        }
                    }
                } else {
                    out.nonfinite += 1;
                }
            };
            // x y z as consecutive little-endian floats (what nearly every
            // writer emits): one 12-byte slice per vertex, no per-field checks.
            if f32_le && oy == ox + 4 && oz == ox + 8 && ox + 12 <= stride {
                for v in bytes.chunks_exact(stride) {
                    let b: &[u8; 12] = v[ox..ox + 12].try_into().expect("12 bytes");
                    let q = [
                        f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                        f32::from_le_bytes([b[4], b[5], b[6], b[7]]),
                        f32::from_le_bytes([b[8], b[9], b[10], b[11]]),
                    ];
                    take(q, v);
                }
            } else {
                bytes.chunks_exact(stride).for_each(|v| take(xyz_of(v), v));
            }
        }
        None => {
            for v in bytes.chunks_exact(stride) {
                out.points.push(xyz_of(v));
                if let (Some(f), Some(c)) = (color, out.colors.as_mut()) {
                    c.push(color_of(v, f));
                }
            }
        }
    }
}

/// A vertex as ply-rs's general (ASCII, list-property) path fills it.
#[derive(Default)]
struct GeneralVertex {
    xyz: [f64; 3],
    rgb: [u8; 3],
    has_rgb: u8,
}

fn prop_f64(p: &Property) -> Option<(f64, bool)> {
    Some(match *p {
        Property::Char(v) => (v as f64, false),
        Property::UChar(v) => (v as f64, false),
        Property::Short(v) => (v as f64, false),
        Property::UShort(v) => (v as f64, false),
        Property::Int(v) => (v as f64, false),
        Property::UInt(v) => (v as f64, false),
        Property::Float(v) => (v as f64, true),
        Property::Double(v) => (v, true),
        _ => return None,
    })
}

impl PropertyAccess for GeneralVertex {
    fn new() -> Self {
        Self::default()
    }
    fn set_property(&mut self, name: String, property: Property) {
        let Some((value, is_float)) = prop_f64(&property) else { return };
        match name.as_str() {
            "x" => self.xyz[0] = value,
            "y" => self.xyz[1] = value,
            "z" => self.xyz[2] = value,
            other => {
                if let Some(ch) = COLOR_NAMES.iter().position(|names| names.contains(&other)) {
                    let ty = if is_float { ScalarTypeCopy::F64 } else { ScalarTypeCopy::U8 };
                    self.rgb[ch] = color_u8(value, ty);
                    self.has_rgb |= 1 << ch;
                }
            }
        }
    }
}

/// An element read only to get past it.
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

fn read_general<R: BufRead + ?Sized>(
    reader: &mut R,
    def: &ElementDef,
    header: &Header,
) -> std::result::Result<PointCloud, String> {
    let verts =
        Parser::<GeneralVertex>::new().read_payload_for_element(&mut &mut *reader, def, header).map_err(|e| {
            let msg = e.to_string();
            if e.kind() == std::io::ErrorKind::UnexpectedEof || msg.contains("found nothing") || msg.contains("''") {
                format!("truncated: the header declares {} vertices but the data ends early", def.count)
            } else {
                format!("malformed vertex data: {}", first_line(&msg))
            }
        })?;
    let points = verts.iter().map(|v| [v.xyz[0] as f32, v.xyz[1] as f32, v.xyz[2] as f32]).collect();
    let colors = (verts.first().map(|v| v.has_rgb) == Some(7)).then(|| verts.iter().map(|v| v.rgb).collect());
    Ok(PointCloud { frame: CloudFrame::Camera, points, colors })
}

/// Writes a binary little-endian PLY: float `x y z`, and `red green blue`
/// when the cloud has colour. A `comment` line records where it came from.
pub fn write_ply(path: &Path, cloud: &PointCloud, comment: &str) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut out = std::io::BufWriter::new(file);
    let mut header = Header::new();
    header.encoding = Encoding::BinaryLittleEndian;
    header.comments.push(comment.replace('\n', " "));
    let mut vertex = ElementDef::new("vertex".to_string());
    vertex.count = cloud.len();
    for name in ["x", "y", "z"] {
        vertex.properties.add(PropertyDef::new(name.to_string(), PropertyType::Scalar(ScalarType::Float)));
    }
    if cloud.colors.is_some() {
        for name in ["red", "green", "blue"] {
            vertex.properties.add(PropertyDef::new(name.to_string(), PropertyType::Scalar(ScalarType::UChar)));
        }
    }
    header.elements.add(vertex);
    if cloud.colors.as_ref().is_some_and(|c| c.len() != cloud.points.len()) {
        return Err(Error::Invalid(format!(
            "{}: a cloud of {} points with another number of colours",
            path.display(),
            cloud.points.len()
        )));
    }
    let write = |out: &mut std::io::BufWriter<std::fs::File>| -> std::io::Result<()> {
        ply_rs::writer::Writer::<GeneralVertex>::new().write_header(out, &header)?;
        for (i, p) in cloud.points.iter().enumerate() {
            for c in p {
                out.write_all(&c.to_le_bytes())?;
            }
            if let Some(colors) = &cloud.colors {
                out.write_all(&colors[i])?;
            }
        }
        out.flush()
    };
    write(&mut out).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(bytes: &[u8]) -> std::result::Result<PointCloud, String> {
        parse_ply(&mut std::io::Cursor::new(bytes))
    }

    #[test]
    fn ascii_with_extra_properties_and_faces() {
        let text = "ply\nformat ascii 1.0\ncomment t\nelement vertex 2\nproperty float x\nproperty float y\n\
                    property float z\nproperty float nx\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
                    element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                    1 2 3 0.5 10 20 30\n-1 -2 -3.5 0 1 2 3\n3 0 1 1\n";
        let c = parse(text.as_bytes()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-1.0, -2.0, -3.5]]);
        assert_eq!(c.colors.unwrap(), vec![[10, 20, 30], [1, 2, 3]]);
    }

    #[test]
    fn binary_big_endian_double() {
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\nend_header\n".to_vec();
        for v in [0.25f64, -1.5, 2.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(parse(&b).unwrap().points, vec![[0.25, -1.5, 2.0]]);
    }

    #[test]
    fn missing_coordinate_and_truncation_are_named() {
        let no_z = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n";
        assert!(parse(no_z.as_bytes()).unwrap_err().contains("no `z` property"));
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        b.extend_from_slice(&[0u8; 20]);
        let err = parse(&b).unwrap_err();
        assert!(err.contains("truncated") && err.contains("3 vertices") && err.contains("1 whole"), "{err}");
        let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
        assert!(parse(ascii.as_bytes()).unwrap_err().contains("truncated"));
        assert!(parse(b"PNG\x89 not a ply").unwrap_err().contains("not a valid PLY header"));
    }

    #[test]
    fn filtered_reading_keeps_what_the_map_keeps_and_counts_nan() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nend_header\n".to_vec();
        for (p, r) in
            [([0.0f32, 0.0, 1.0], 1u8), ([f32::NAN, 0.0, 2.0], 2), ([0.5, 0.5, 3.0], 3), ([1.0, 1.0, f32::INFINITY], 4)]
        {
            for c in p {
                b.extend_from_slice(&c.to_le_bytes());
            }
            b.push(r);
        }
        let keep = |p: &[f32; 3]| (p[2] > 1.5).then_some([p[0], p[1], -p[2]]);
        let f = parse_ply_filtered(&mut std::io::Cursor::new(&b), &keep).unwrap();
        assert_eq!(
            f,
            FilteredPoints { points: vec![[0.5, 0.5, -3.0]], colors: None, input_count: 4, nonfinite_count: 2 }
        );
        let ascii = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 2\nnan 0 2\n";
        let f = parse_ply_filtered(&mut std::io::Cursor::new(ascii.as_bytes()), &keep).unwrap();
        assert_eq!((f.points.len(), f.nonfinite_count), (1, 1));
        b.truncate(b.len() - 20);
        assert!(parse_ply_filtered(&mut std::io::Cursor::new(&b), &keep).unwrap_err().contains("truncated"));
    }

    #[test]
    fn a_header_declaring_billions_of_vertices_is_a_clean_error() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        b.extend_from_slice(&[0u8; 24]);
        assert!(parse(&b).unwrap_err().contains("truncated"));
        let a = "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
        assert!(parse(a.as_bytes()).unwrap_err().contains("truncated"));
    }

    #[test]
    fn write_then_read_is_lossless() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        let cloud = PointCloud {
            frame: CloudFrame::Camera,
            points: vec![[0.1, 0.2, 0.3], [f32::NAN, 1.0, 2.0]],
            colors: Some(vec![[1, 2, 3], [4, 5, 6]]),
        };
        write_ply(&p, &cloud, "test").unwrap();
        let back = read_ply(&p).unwrap();
        assert_eq!(back.points[0], cloud.points[0]);
        assert!(back.points[1][0].is_nan());
        assert_eq!(back.colors, cloud.colors);
    }
}
