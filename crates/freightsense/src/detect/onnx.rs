//! What `detect` reads from an `.onnx` file before the runtime loads it:
//! the opset, the operators, the input's shape and Ultralytics' metadata
//! (`names`, `imgsz`, `stride`, `end2end`). Only these fields of ONNX's
//! protobuf are declared; the weights are skipped, not decoded.

use prost::Message;

#[derive(Clone, PartialEq, Message)]
struct ModelProto {
    #[prost(int64, tag = "1")]
    ir_version: i64,
    #[prost(string, tag = "2")]
    producer_name: String,
    #[prost(message, optional, tag = "7")]
    graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "8")]
    opset_import: Vec<OperatorSetIdProto>,
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    node: Vec<NodeProto>,
    #[prost(message, repeated, tag = "11")]
    input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
struct NodeProto {
    #[prost(string, tag = "4")]
    op_type: String,
    #[prost(string, tag = "7")]
    domain: String,
}

#[derive(Clone, PartialEq, Message)]
struct ValueInfoProto {
    #[prost(string, tag = "1")]
    name: String,
    #[prost(message, optional, tag = "2")]
    r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct TypeProto {
    #[prost(message, optional, tag = "1")]
    tensor_type: Option<TensorTypeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    elem_type: i32,
    #[prost(message, optional, tag = "2")]
    shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    dim: Vec<Dimension>,
}

#[derive(Clone, PartialEq, Message)]
struct Dimension {
    #[prost(int64, optional, tag = "1")]
    dim_value: Option<i64>,
    #[prost(string, optional, tag = "2")]
    dim_param: Option<String>,
}

#[derive(Clone, PartialEq, Message)]
struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    domain: String,
    #[prost(int64, tag = "2")]
    version: i64,
}

#[derive(Clone, PartialEq, Message)]
struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    key: String,
    #[prost(string, tag = "2")]
    value: String,
}

/// The parts of an ONNX model `detect` checks and uses.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxInfo {
    /// The default (`ai.onnx`) domain's opset.
    pub opset: Option<i64>,
    /// Every operator type the graph uses, in order of first use.
    pub operators: Vec<String>,
    /// The first input's shape, `None` for a symbolic (dynamic) dimension.
    pub input_shape: Vec<Option<u64>>,
    /// The outputs' names.
    pub outputs: Vec<String>,
    /// Metadata as key and value (Ultralytics writes `names`, `imgsz`,
    /// `stride`, `task`, `end2end`).
    pub metadata: Vec<(String, String)>,
}

impl OnnxInfo {
    /// Reads the model's header fields from the file's bytes; `Err` with the
    /// reason when they are no ONNX model.
    pub fn parse(bytes: &[u8]) -> Result<OnnxInfo, String> {
        let m = ModelProto::decode(bytes).map_err(|e| format!("not an ONNX model ({e})"))?;
        let graph = m.graph.ok_or("not an ONNX model (no graph)")?;
        if m.ir_version <= 0 || graph.input.is_empty() || graph.output.is_empty() {
            return Err("not an ONNX model (no IR version, input or output)".into());
        }
        let opset = m.opset_import.iter().find(|o| o.domain.is_empty() || o.domain == "ai.onnx").map(|o| o.version);
        let mut operators: Vec<String> = Vec::new();
        for n in &graph.node {
            let name = if n.domain.is_empty() { n.op_type.clone() } else { format!("{}.{}", n.domain, n.op_type) };
            if !operators.contains(&name) {
                operators.push(name);
            }
        }
        let input_shape = graph.input[0]
            .r#type
            .as_ref()
            .and_then(|t| t.tensor_type.as_ref())
            .and_then(|t| t.shape.as_ref())
            .map(|s| s.dim.iter().map(|d| d.dim_value.filter(|v| *v > 0).map(|v| v as u64)).collect())
            .unwrap_or_default();
        Ok(OnnxInfo {
            opset,
            operators,
            input_shape,
            outputs: graph.output.iter().map(|o| o.name.clone()).collect(),
            metadata: m.metadata_props.into_iter().map(|p| (p.key, p.value)).collect(),
        })
    }

    /// A metadata value by key.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// Ultralytics' `names` (a Python dict literal, `{0: 'basket', 1: 'orange'}`)
    /// in index order; `None` when absent or not of that form.
    pub fn class_names(&self) -> Option<Vec<String>> {
        let s = self.meta("names")?.trim();
        let inner = s.strip_prefix('{')?.strip_suffix('}')?;
        let mut out: Vec<(usize, String)> = Vec::new();
        // Names are quoted; split on the quotes, not on commas (a name may hold one).
        let mut rest = inner;
        while !rest.trim().is_empty() {
            let (key, after) = rest.split_once(':')?;
            let idx: usize = key.trim().trim_start_matches(',').trim().parse().ok()?;
            let after = after.trim_start();
            let quote = after.chars().next().filter(|c| *c == '\'' || *c == '"')?;
            let body = &after[1..];
            let end = body.find(quote)?;
            out.push((idx, body[..end].to_string()));
            rest = &body[end + 1..];
        }
        out.sort_by_key(|(i, _)| *i);
        if out.iter().enumerate().any(|(k, (i, _))| k != *i) {
            return None;
        }
        Some(out.into_iter().map(|(_, n)| n).collect())
    }

    /// Ultralytics' `imgsz` (`[320, 320]`, height then width).
    pub fn imgsz(&self) -> Option<(u32, u32)> {
        let s = self.meta("imgsz")?.trim();
        let v: Vec<u32> = s
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .map(|p| p.trim().parse().ok())
            .collect::<Option<_>>()?;
        match v[..] {
            [h, w] => Some((h, w)),
            [s] => Some((s, s)),
            _ => None,
        }
    }

    /// Whether the export has NMS inside: Ultralytics' `end2end` flag, or its
    /// `nms=True` export argument (recorded in `args`; such exports say
    /// `end2end: False`); `None` when the model says neither.
    pub fn end_to_end(&self) -> Option<bool> {
        let args_nms = self.meta("args").map(|a| a.contains("'nms': True"));
        let flag = match self.meta("end2end").map(str::trim) {
            Some("True" | "true") => Some(true),
            Some("False" | "false") => Some(false),
            _ => None,
        };
        match (flag, args_nms) {
            (Some(true), _) | (_, Some(true)) => Some(true),
            (Some(false), _) => Some(false),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(meta: &[(&str, &str)]) -> OnnxInfo {
        OnnxInfo {
            opset: Some(17),
            operators: vec![],
            input_shape: vec![],
            outputs: vec![],
            metadata: meta.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect(),
        }
    }

    #[test]
    fn ultralytics_metadata() {
        let i = info(&[("names", "{0: 'basket', 1: \"o, range\", 2: 'fullbasket'}"), ("imgsz", "[320, 416]")]);
        assert_eq!(i.class_names().unwrap(), ["basket", "o, range", "fullbasket"]);
        assert_eq!(i.imgsz(), Some((320, 416)));
        assert_eq!(i.end_to_end(), None);
        let nms = info(&[("end2end", "False"), ("args", "{'batch': 1, 'nms': True, 'half': False}")]);
        assert_eq!(nms.end_to_end(), Some(true));
        assert_eq!(info(&[("end2end", "False")]).end_to_end(), Some(false));
        assert_eq!(info(&[("names", "{1: 'a'}")]).class_names(), None);
        assert_eq!(info(&[("names", "[a]")]).class_names(), None);
    }

    #[test]
    fn not_onnx() {
        assert!(OnnxInfo::parse(b"hello, I am a PNG").is_err());
        assert!(OnnxInfo::parse(&[]).is_err());
    }
}
