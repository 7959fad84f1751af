//! PLY point clouds through ply-rs: ASCII and binary (both endians), float or
//! double coordinates, extra vertex properties, other elements skipped.
//!
//! ply-rs parses the header and every general case. For the common layout —
//! a binary `vertex` element of fixed-size scalars — its per-property `String`
//! keys cost more than the decoding itself, so that layout is decoded here
//! from the byte stride ply-rs's header gives (see docs/BENCHMARKS.md).

use crate::cloud::{Frame, PointCloud};
use crate::error::{Error, Result};
use ply_rs::parser::Parser;
use ply_rs::ply::{
    Addable, ElementDef, Encoding, Header, Property, PropertyAccess, PropertyDef, PropertyType, ScalarType,
};
use rayon::prelude::*;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

/// Reads a PLY file's `vertex` element (camera frame unless told otherwise).
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = BufReader::with_capacity(1 << 20, file);
    parse_ply(&mut reader).map_err(|m| Error::format(path, m))
}

/// Reads a PLY from any buffered reader; errors are plain messages.
pub fn parse_ply<R: BufRead>(reader: &mut R) -> std::result::Result<PointCloud, String> {
    let header = Parser::<GeneralVertex>::new()
        .read_header(reader)
        .map_err(|e| format!("not a valid PLY header: {}", first_line(&e.to_string())))?;
    for (name, def) in &header.elements {
        if name == "vertex" {
            return read_vertices(reader, def, &header);
        }
        // Elements before the vertices must be consumed to reach them.
        Parser::<Skip>::new().read_payload_for_element(reader, def, &header).map_err(|e| {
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

const COLOR_NAMES: [[&str; 3]; 3] =
    [["red", "r", "diffuse_red"], ["green", "g", "diffuse_green"], ["blue", "b", "diffuse_blue"]];

fn read_vertices<R: BufRead>(
    reader: &mut R,
    def: &ElementDef,
    header: &Header,
) -> std::result::Result<PointCloud, String> {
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
        Some(be) if all_scalar => read_fixed_binary(reader, def, be),
        _ => read_general(reader, def, header),
    }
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
            let a: [u8; $n] = b[..$n].try_into().unwrap();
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

fn read_fixed_binary<R: Read>(reader: &mut R, def: &ElementDef, be: bool) -> std::result::Result<PointCloud, String> {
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
    let mut points: Vec<[f32; 3]> = Vec::with_capacity(n);
    let mut colors: Option<Vec<[u8; 3]>> = color.map(|_| Vec::with_capacity(n));
    // Decoded a chunk at a time, so the raw bytes never sit in memory whole.
    let chunk_vertices = (1 << 20) / stride.max(1) + 1;
    let mut buf = vec![0u8; chunk_vertices * stride];
    let mut done = 0usize;
    while done < n {
        let count = chunk_vertices.min(n - done);
        let bytes = &mut buf[..count * stride];
        let mut filled = 0;
        while filled < bytes.len() {
            match reader.read(&mut bytes[filled..]) {
                Ok(0) => break,
                Ok(k) => filled += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(format!("cannot read vertex data: {e}")),
            }
        }
        if filled < bytes.len() {
            let have = done * stride + filled;
            return Err(format!(
                "truncated: the header declares {n} vertices ({want} bytes) but the file holds {have} bytes of \
                 vertex data ({} whole vertices)",
                have / stride.max(1)
            ));
        }
        let bytes = &bytes[..];
        decode_chunk(bytes, stride, &xyz, color.as_ref(), be, &mut points, colors.as_mut());
        done += count;
    }
    Ok(PointCloud { frame: Frame::Camera, points, colors })
}

/// Points and colours decoded from one run of vertices.
type DecodedRun = (Vec<[f32; 3]>, Vec<[u8; 3]>);

/// Decodes whole vertices of `bytes` into `points` (and `colors`). Runs of
/// 16k vertices go to rayon; each run is a plain loop, with the layout nearly
/// every writer uses (little-endian float x y z, uchar colour) read without the
/// per-field type dispatch.
fn decode_chunk(
    bytes: &[u8],
    stride: usize,
    xyz: &[Field; 3],
    color: Option<&[Field; 3]>,
    be: bool,
    points: &mut Vec<[f32; 3]>,
    colors: Option<&mut Vec<[u8; 3]>>,
) {
    let f32_le = !be && xyz.iter().all(|f| matches!(f.ty, ScalarTypeCopy::F32));
    let u8_color = color.is_some_and(|c| c.iter().all(|f| matches!(f.ty, ScalarTypeCopy::U8)));
    let run = 16384 * stride;
    let parts: Vec<DecodedRun> = bytes
        .par_chunks(run)
        .map(|part| {
            let n = part.len() / stride;
            let mut p = Vec::with_capacity(n);
            let mut c = Vec::with_capacity(if color.is_some() { n } else { 0 });
            for v in part.chunks_exact(stride) {
                if f32_le {
                    let at = |k: usize| f32::from_le_bytes([v[k], v[k + 1], v[k + 2], v[k + 3]]);
                    p.push([at(xyz[0].offset), at(xyz[1].offset), at(xyz[2].offset)]);
                } else {
                    p.push([decode(v, xyz[0], be) as f32, decode(v, xyz[1], be) as f32, decode(v, xyz[2], be) as f32]);
                }
                if let Some(f) = color {
                    c.push(if u8_color {
                        [v[f[0].offset], v[f[1].offset], v[f[2].offset]]
                    } else {
                        std::array::from_fn(|k| color_u8(decode(v, f[k], be), f[k].ty))
                    });
                }
            }
            (p, c)
        })
        .collect();
    let mut colors = colors;
    for (p, c) in parts {
        points.extend_from_slice(&p);
        if let Some(out) = colors.as_deref_mut() {
            out.extend_from_slice(&c);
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

fn read_general<R: BufRead>(
    reader: &mut R,
    def: &ElementDef,
    header: &Header,
) -> std::result::Result<PointCloud, String> {
    let verts = Parser::<GeneralVertex>::new().read_payload_for_element(reader, def, header).map_err(|e| {
        let msg = e.to_string();
        if e.kind() == std::io::ErrorKind::UnexpectedEof || msg.contains("found nothing") || msg.contains("''") {
            format!("truncated: the header declares {} vertices but the data ends early", def.count)
        } else {
            format!("malformed vertex data: {}", first_line(&msg))
        }
    })?;
    let points = verts.iter().map(|v| [v.xyz[0] as f32, v.xyz[1] as f32, v.xyz[2] as f32]).collect();
    let colors = (verts.first().map(|v| v.has_rgb) == Some(7)).then(|| verts.iter().map(|v| v.rgb).collect());
    Ok(PointCloud { frame: Frame::Camera, points, colors })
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
    fn write_then_read_is_lossless() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        let cloud = PointCloud {
            frame: Frame::Camera,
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
