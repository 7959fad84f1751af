//! A YOLO output tensor to boxes: the three layouts users export, and
//! class-aware non-maximum suppression as Ultralytics does it.

use crate::error::{Error, Result};

/// How a model's output tensor holds its boxes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Ultralytics YOLOv8/v11: `[1, 4 + C, N]`, rows `cx cy w h` and one
    /// score per class, no objectness.
    Yolov8,
    /// YOLOv5/v7: `[1, N, 5 + C]`, `cx cy w h objectness` and the class
    /// scores, a box's score is objectness × class score.
    Yolov5,
    /// An export with NMS inside (end-to-end): `[1, K, 6]`, `x1 y1 x2 y2
    /// score class`.
    EndToEnd,
}

impl Layout {
    /// The name `--layout` takes.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Yolov8 => "yolov8",
            Layout::Yolov5 => "yolov5",
            Layout::EndToEnd => "end-to-end",
        }
    }

    /// The layout an output of `shape` has. With the class count known (the
    /// model's names or `--classes`), the dimension that holds 4 + C (YOLOv8)
    /// or 5 + C (YOLOv5) channels says it; without, the channels are the
    /// shorter of the last two dimensions. `[1, K, 6]` is an end-to-end export
    /// when the model says so (`end_to_end`: Ultralytics' `end2end` flag or
    /// `nms=True` export argument) or names other than one class; with one
    /// class and no word from the model it fits a YOLOv5 as well, and the
    /// user must say which (`--layout`).
    pub fn infer(shape: &[usize], classes: Option<usize>, end_to_end: Option<bool>) -> Result<Layout> {
        let no_layout = || {
            Error::Invalid(format!(
                "output shape {shape:?} is no YOLO layout (want [1, 4+C, N], [1, N, 5+C] or [1, K, 6])"
            ))
        };
        let [1, a, b] = *shape else {
            return Err(no_layout());
        };
        if b == 6 {
            match (end_to_end, classes) {
                (Some(true), _) => return Ok(Layout::EndToEnd),
                (_, Some(n)) if n != 1 && a != 4 + n => return Ok(Layout::EndToEnd),
                (Some(false), Some(1) | None) if a > 6 => return Ok(Layout::Yolov5),
                (None, Some(1) | None) if a > 6 => {
                    return Err(Error::Invalid(format!(
                        "output shape {shape:?} fits a one-class YOLOv5 and an end-to-end export alike; \
                         give --layout yolov5 or --layout end-to-end"
                    )));
                }
                _ => {}
            }
        }
        if let Some(n) = classes {
            return match (a == 4 + n, b == 5 + n) {
                (true, _) => Ok(Layout::Yolov8),
                (false, true) => Ok(Layout::Yolov5),
                (false, false) => Err(Error::Invalid(format!(
                    "output shape {shape:?} holds no {n} classes in any layout ([1, {}, N] or [1, N, {}])",
                    4 + n,
                    5 + n
                ))),
            };
        }
        if a < b && a > 4 {
            Ok(Layout::Yolov8)
        } else if b > 5 && a > b {
            Ok(Layout::Yolov5)
        } else {
            Err(no_layout())
        }
    }

    /// The class count an output of `shape` holds in this layout, `None`
    /// for an end-to-end export (class indices, not one channel each) or a
    /// shape that does not fit.
    pub fn class_count(self, shape: &[usize]) -> Option<usize> {
        match (self, shape) {
            (Layout::Yolov8, [1, a, _]) if *a > 4 => Some(a - 4),
            (Layout::Yolov5, [1, _, b]) if *b > 5 => Some(b - 5),
            _ => None,
        }
    }

    /// True when an output of `shape` fits this layout.
    pub fn fits(self, shape: &[usize]) -> bool {
        match self {
            Layout::EndToEnd => matches!(shape, [1, _, 6]),
            _ => self.class_count(shape).is_some(),
        }
    }
}

/// The thresholds of the decoding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmsParams {
    /// Lowest score a box is kept with (Ultralytics' `conf`).
    pub conf: f32,
    /// Overlap (intersection over union) above which the lower-scored box
    /// of the same class is dropped.
    pub iou: f32,
    /// Most boxes kept, best first.
    pub max_det: usize,
}

impl Default for NmsParams {
    fn default() -> Self {
        // Ultralytics' predict defaults.
        NmsParams { conf: 0.25, iou: 0.7, max_det: 300 }
    }
}

/// A box in the network's input pixels: `[x1, y1, x2, y2]` edges, its score
/// and class index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawBox {
    /// Edges in the letterboxed input, pixels.
    pub xyxy: [f32; 4],
    /// Confidence.
    pub score: f32,
    /// Index into the model's classes.
    pub class: usize,
}

/// Ultralytics' candidate cap before NMS (`max_nms`).
const MAX_NMS: usize = 30_000;
/// Offset between classes so that NMS never compares two classes' boxes
/// (Ultralytics' `max_wh`).
const CLASS_OFFSET_PX: f32 = 7680.0;

/// Boxes out of `data`, the row-major output tensor of `shape` in `layout`:
/// the best class of each candidate above `conf`, then class-aware NMS
/// (end-to-end outputs are already suppressed: only `conf` and `max_det`).
pub fn decode(data: &[f32], shape: &[usize], layout: Layout, params: &NmsParams) -> Vec<RawBox> {
    let mut cands = Vec::new();
    match (layout, shape) {
        (Layout::Yolov8, &[1, ch, n]) if ch > 4 && data.len() == ch * n => {
            let at = |c: usize, i: usize| data[c * n + i];
            for i in 0..n {
                let (class, score) = best(4..ch, |c| at(c, i));
                if score > params.conf {
                    cands.push(RawBox { xyxy: xywh_to_xyxy([at(0, i), at(1, i), at(2, i), at(3, i)]), score, class });
                }
            }
        }
        (Layout::Yolov5, &[1, n, ch]) if ch > 5 && data.len() == ch * n => {
            for row in data.chunks_exact(ch) {
                let obj = row[4];
                // Ultralytics' YOLOv5 NMS: objectness first, then obj × class.
                if obj <= params.conf {
                    continue;
                }
                let (class, score) = best(5..ch, |c| row[c] * obj);
                if score > params.conf {
                    cands.push(RawBox { xyxy: xywh_to_xyxy([row[0], row[1], row[2], row[3]]), score, class });
                }
            }
        }
        (Layout::EndToEnd, &[1, k, 6]) if data.len() == 6 * k => {
            let mut out: Vec<RawBox> = data
                .chunks_exact(6)
                .filter(|r| r[4] > params.conf && r[5] >= 0.0 && r[..4].iter().chain(&r[5..]).all(|v| v.is_finite()))
                .map(|r| RawBox { xyxy: [r[0], r[1], r[2], r[3]], score: r[4], class: r[5] as usize })
                .collect();
            out.truncate(params.max_det);
            return out;
        }
        _ => return Vec::new(),
    }
    // A model that overflowed gives no box rather than a NaN one.
    cands.retain(|c| c.xyxy.iter().all(|v| v.is_finite()));
    nms(cands, params)
}

fn best(range: std::ops::Range<usize>, score: impl Fn(usize) -> f32) -> (usize, f32) {
    let start = range.start;
    let mut best = (0, f32::NEG_INFINITY);
    for c in range {
        let s = score(c);
        if s > best.1 {
            best = (c - start, s);
        }
    }
    best
}

fn xywh_to_xyxy([cx, cy, w, h]: [f32; 4]) -> [f32; 4] {
    [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0]
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    inter / (area(a) + area(b) - inter)
}

/// Greedy NMS, class-aware by offsetting each class's boxes apart, best
/// score first, as torchvision's `nms` does it.
fn nms(mut cands: Vec<RawBox>, params: &NmsParams) -> Vec<RawBox> {
    if params.max_det == 0 {
        return Vec::new();
    }
    // Best first; equal scores keep their order (a stable sort), so the
    // result does not depend on the sort's implementation.
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    cands.truncate(MAX_NMS);
    let shifted: Vec<[f32; 4]> = cands
        .iter()
        .map(|c| {
            let o = c.class as f32 * CLASS_OFFSET_PX;
            [c.xyxy[0] + o, c.xyxy[1] + o, c.xyxy[2] + o, c.xyxy[3] + o]
        })
        .collect();
    let mut dropped = vec![false; cands.len()];
    let mut keep = Vec::new();
    for i in 0..cands.len() {
        if dropped[i] {
            continue;
        }
        keep.push(cands[i]);
        if keep.len() == params.max_det {
            break;
        }
        for j in i + 1..cands.len() {
            if !dropped[j] && iou(&shifted[i], &shifted[j]) > params.iou {
                dropped[j] = true;
            }
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_from_shapes() {
        assert_eq!(Layout::infer(&[1, 84, 8400], None, None).unwrap(), Layout::Yolov8);
        assert_eq!(Layout::infer(&[1, 25200, 85], None, None).unwrap(), Layout::Yolov5);
        assert_eq!(Layout::infer(&[1, 300, 6], Some(3), None).unwrap(), Layout::EndToEnd);
        assert!(Layout::infer(&[1, 300, 6], Some(1), None).unwrap_err().to_string().contains("--layout"));
        assert_eq!(Layout::infer(&[1, 300, 6], Some(1), Some(false)).unwrap(), Layout::Yolov5);
        // An 80-class YOLOv8 at a small input has fewer candidates than channels.
        assert_eq!(Layout::infer(&[1, 84, 21], Some(80), None).unwrap(), Layout::Yolov8);
        assert_eq!(Layout::infer(&[1, 84, 84], Some(80), None).unwrap(), Layout::Yolov8);
        assert_eq!(Layout::infer(&[1, 5, 6], None, Some(true)).unwrap(), Layout::EndToEnd);
        assert_eq!(Layout::infer(&[1, 21, 85], Some(80), None).unwrap(), Layout::Yolov5);
        assert!(Layout::infer(&[1, 84, 8400], Some(3), None).unwrap_err().to_string().contains("3 classes"));
        assert_eq!(Layout::infer(&[1, 300, 6], Some(1), Some(true)).unwrap(), Layout::EndToEnd);
        // Ultralytics' nms=True exports say end2end False; 80 named classes still mean indices.
        assert_eq!(Layout::infer(&[1, 300, 6], Some(80), Some(false)).unwrap(), Layout::EndToEnd);
        let e = Layout::infer(&[1, 300, 6], None, None).unwrap_err().to_string();
        assert!(e.contains("--layout"), "{e}");
        assert!(Layout::infer(&[1, 3, 3], None, None).is_err());
        assert!(Layout::infer(&[84, 8400], None, None).is_err());
        assert_eq!(Layout::Yolov8.class_count(&[1, 7, 2100]), Some(3));
        assert_eq!(Layout::Yolov5.class_count(&[1, 6300, 8]), Some(3));
    }

    /// Two overlapping boxes of one class keep the better; the same box in
    /// another class survives; a low score is dropped.
    #[test]
    fn class_aware_nms() {
        // [1, 4 + 2, 4]: columns are candidates.
        let cols = [
            [50.0, 50.0, 20.0, 20.0, 0.9, 0.1],
            [51.0, 50.0, 20.0, 20.0, 0.8, 0.1],
            [50.0, 50.0, 20.0, 20.0, 0.1, 0.7],
            [10.0, 10.0, 4.0, 4.0, 0.2, 0.1],
        ];
        let mut data = vec![0f32; 6 * 4];
        for (i, c) in cols.iter().enumerate() {
            for (ch, v) in c.iter().enumerate() {
                data[ch * 4 + i] = *v;
            }
        }
        let out = decode(&data, &[1, 6, 4], Layout::Yolov8, &NmsParams::default());
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!((out[0].class, out[0].score), (0, 0.9));
        assert_eq!(out[0].xyxy, [40.0, 40.0, 60.0, 60.0]);
        assert_eq!((out[1].class, out[1].score), (1, 0.7));
        let one = decode(&data, &[1, 6, 4], Layout::Yolov8, &NmsParams { max_det: 1, ..NmsParams::default() });
        assert_eq!(one.len(), 1);
        assert!(
            decode(&data, &[1, 6, 4], Layout::Yolov8, &NmsParams { max_det: 0, ..NmsParams::default() }).is_empty()
        );
    }

    #[test]
    fn a_non_finite_box_is_dropped() {
        // [1, 5, 2]: one class; the first candidate's centre is NaN, the second's width infinite.
        let data = [f32::NAN, 10.0, 10.0, 10.0, 5.0, f32::INFINITY, 5.0, 5.0, 0.9, 0.9];
        assert!(decode(&data, &[1, 5, 2], Layout::Yolov8, &NmsParams::default()).is_empty());
        let e2e = [1.0, 2.0, f32::NAN, 4.0, 0.9, 0.0];
        assert!(decode(&e2e, &[1, 1, 6], Layout::EndToEnd, &NmsParams::default()).is_empty());
    }

    #[test]
    fn yolov5_multiplies_objectness() {
        // Objectness 0.5 × class 0.6 = 0.3 passes 0.25; 0.4 × 0.6 = 0.24 does not.
        let data = [20.0, 20.0, 10.0, 10.0, 0.5, 0.6, 0.1, 60.0, 60.0, 10.0, 10.0, 0.4, 0.1, 0.6];
        let out = decode(&data, &[1, 2, 7], Layout::Yolov5, &NmsParams::default());
        assert_eq!(out.len(), 1);
        assert!((out[0].score - 0.3).abs() < 1e-6 && out[0].class == 0);
    }

    #[test]
    fn end_to_end_keeps_rows_above_conf() {
        let data = [1.0, 2.0, 30.0, 40.0, 0.9, 2.0, 5.0, 5.0, 9.0, 9.0, 0.1, 0.0];
        let out = decode(&data, &[1, 2, 6], Layout::EndToEnd, &NmsParams::default());
        assert_eq!(out, vec![RawBox { xyxy: [1.0, 2.0, 30.0, 40.0], score: 0.9, class: 2 }]);
    }
}
