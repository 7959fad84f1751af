//! Detector output: the project's JSON (`{"detections": [{"class", "score",
//! "bbox_px"}]}`) or YOLO text (`class cx cy w h [score]`, normalised to the
//! image size, one object per line).

use crate::error::{Error, Result};
use crate::height_layers::Detection;
use serde_json::Value;
use std::path::Path;

/// Parses detections from `text` (JSON or YOLO, told apart by the first
/// character), naming `path` in errors. YOLO needs the image size and the
/// class names by index.
pub fn parse_detections(
    text: &str,
    path: &Path,
    width: u32,
    height: u32,
    classes: &[String],
) -> Result<Vec<Detection>> {
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') || trimmed.starts_with('[') {
        let v: Value = serde_json::from_str(text).map_err(|e| Error::format(path, format!("not JSON: {e}")))?;
        from_json(&v, path)
    } else {
        parse_yolo(text, path, width, height, classes)
    }
}

/// Detections from a JSON object with `detections`, or a bare array of them.
pub fn from_json(v: &Value, path: &Path) -> Result<Vec<Detection>> {
    let list = match v {
        Value::Array(_) => v,
        Value::Object(o) => {
            o.get("detections").ok_or_else(|| Error::format(path, "JSON detections need a `detections` array"))?
        }
        _ => return Err(Error::format(path, "JSON detections must be an object or an array")),
    };
    let items = list.as_array().ok_or_else(|| Error::format(path, "`detections` must be an array"))?;
    items
        .iter()
        .enumerate()
        .map(|(k, item)| {
            let d: Detection = serde_json::from_value(item.clone()).map_err(|e| {
                Error::format(path, format!("detection {k}: {e} (want class, score, bbox_px [x1,y1,x2,y2])"))
            })?;
            check(&d, k, path)?;
            Ok(d)
        })
        .collect()
}

fn check(d: &Detection, k: usize, path: &Path) -> Result<()> {
    if d.bbox_px.iter().any(|c| !c.is_finite()) || d.score.is_some_and(|s| !s.is_finite()) {
        return Err(Error::format(path, format!("detection {k}: numbers must be finite")));
    }
    Ok(())
}

/// YOLO text: `class cx cy w h [score]` per line, normalised coordinates;
/// `class` is an index into `classes` (or a name). Blank lines and `#`
/// comments are skipped.
pub fn parse_yolo(text: &str, path: &Path, width: u32, height: u32, classes: &[String]) -> Result<Vec<Detection>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = |why: String| Error::format(path, format!("line {}: {why}", n + 1));
        if f.len() != 5 && f.len() != 6 {
            return Err(bad(format!("YOLO wants `class cx cy w h [score]`, got {} fields", f.len())));
        }
        let class = match f[0].parse::<usize>() {
            Ok(i) => classes
                .get(i)
                .cloned()
                .ok_or_else(|| bad(format!("class index {i} but --classes names {}", classes.len())))?,
            Err(_) => f[0].to_string(),
        };
        let num = |s: &str| -> Result<f64> {
            s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(format!("`{s}` is not a number")))
        };
        let (cx, cy, w, h) = (num(f[1])?, num(f[2])?, num(f[3])?, num(f[4])?);
        let score = f.get(5).map(|s| num(s)).transpose()?;
        let (iw, ih) = (width as f64, height as f64);
        out.push(Detection {
            class,
            score,
            bbox_px: [(cx - w / 2.0) * iw, (cy - h / 2.0) * ih, (cx + w / 2.0) * iw, (cy + h / 2.0) * ih],
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_and_yolo_give_the_same_boxes() {
        let classes: Vec<String> = ["basket", "orange", "fullbasket"].iter().map(|s| s.to_string()).collect();
        let p = Path::new("d");
        let j = parse_detections(
            r#"{"detections":[{"class":"fullbasket","score":0.9,"bbox_px":[100,50,300,250]}]}"#,
            p,
            640,
            480,
            &classes,
        )
        .unwrap();
        let y = parse_detections("2 0.3125 0.3125 0.3125 0.4166666666666667 0.9\n", p, 640, 480, &classes).unwrap();
        assert_eq!(j[0].class, y[0].class);
        for (a, b) in j[0].bbox_px.iter().zip(y[0].bbox_px) {
            assert!((a - b).abs() < 1e-9, "{a} {b}");
        }
        let err = parse_detections("7 0.5 0.5 0.1 0.1\n", p, 640, 480, &classes).unwrap_err().to_string();
        assert!(err.contains("line 1") && err.contains("class index 7"), "{err}");
        let err = parse_detections(r#"{"detections":[{"class":"x"}]}"#, p, 640, 480, &classes).unwrap_err().to_string();
        assert!(err.contains("detection 0") && err.contains("bbox_px"), "{err}");
    }
}
