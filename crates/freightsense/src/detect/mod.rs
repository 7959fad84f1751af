//! `detect`: a user's YOLO model (ONNX) run inside the binary, its boxes in
//! the image's pixels as `height-layers` reads them.
//!
//! The model runs on `rten` (pure Rust, reads `.onnx` directly; chosen over
//! `tract-onnx` by measurement, docs/BENCHMARKS.md). The input is prepared
//! as Ultralytics prepares it ([`letterbox`]), the output decoded in one of
//! the three layouts users export ([`decode::Layout`]), with class-aware NMS.

pub mod decode;
pub mod letterbox;
pub mod onnx;

pub use decode::{Layout, NmsParams, RawBox};
pub use letterbox::Letterbox;
pub use onnx::OnnxInfo;

use crate::error::{Error, Result};
use crate::height_layers::Detection;
use image::RgbImage;
use rten::{Model, RunOptions, ThreadPool};
use rten_tensor::{AsView, Layout as _, NdTensor, Tensor};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Input size when neither the model nor the user gives one (Ultralytics' default).
pub const DEFAULT_IMGSZ: u32 = 640;

/// What the user may say about a model instead of its own metadata.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelOverrides {
    /// The output layout (else from the output's shape and metadata).
    pub layout: Option<Layout>,
    /// Class names by index (else the model's `names`).
    pub classes: Option<Vec<String>>,
    /// Input size, width and height, for a model with a dynamic input
    /// (else its `imgsz`, else 640).
    pub imgsz: Option<(u32, u32)>,
    /// Inference threads (0: one per core).
    pub threads: usize,
}

/// A loaded detector: the model, how its input is sized and its output read.
pub struct Detector {
    model: Model,
    pool: Arc<ThreadPool>,
    path: PathBuf,
    /// The file's header fields.
    pub info: OnnxInfo,
    /// How the output is read.
    pub layout: Layout,
    /// Class names by index.
    pub classes: Vec<String>,
    /// The input's width and height, pixels: a static input's, or the
    /// square a dynamic input's letterbox fits images into.
    pub input: (u32, u32),
    /// Whether the input is dynamic: each image is then padded only to a
    /// multiple of `stride`, as Ultralytics' predictor does.
    pub dynamic: bool,
    /// The model's stride (Ultralytics' `stride` metadata, else 32).
    pub stride: u32,
}

/// One image's detections and where the image went in the input.
#[derive(Debug, Clone, PartialEq)]
pub struct Detections {
    /// Boxes in the image's pixels, best first (an end-to-end export's in its own order).
    pub detections: Vec<Detection>,
    /// The letterbox the image was fed through.
    pub letterbox: Letterbox,
}

impl Detector {
    /// Loads the model in `bytes` (read from `path`, named in errors), sizes
    /// its input and reads its output's layout and classes; every
    /// disagreement between the model and `overrides` is an input error.
    pub fn load(bytes: Vec<u8>, path: &Path, overrides: &ModelOverrides) -> Result<Detector> {
        let bad = |msg: String| Error::format(path, msg);
        let info = OnnxInfo::parse(&bytes).map_err(bad)?;
        let opset = info.opset.map_or_else(|| "no default-domain opset".to_string(), |v| format!("opset {v}"));
        let model = Model::load(bytes).map_err(|e| bad(format!("the model does not load ({opset}): {e}")))?;
        let (input, dynamic) = input_size(&info, overrides).map_err(bad)?;
        let stride = info.meta("stride").and_then(|v| v.trim().parse::<u32>().ok()).filter(|s| (1..=256).contains(s));
        let stride = stride.unwrap_or(32);
        // Ultralytics' check_imgsz: a dynamic input's size is a multiple of the stride.
        let input =
            if dynamic { (input.0.div_ceil(stride) * stride, input.1.div_ceil(stride) * stride) } else { input };
        let threads = if overrides.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            overrides.threads
        };
        let pool = Arc::new(ThreadPool::with_num_threads(threads));
        let mut det = Detector {
            model,
            pool,
            path: path.to_path_buf(),
            info,
            layout: Layout::Yolov8,
            classes: Vec::new(),
            input,
            dynamic,
            stride,
        };
        // One run on a grey input: the output's shape (a layout needs it)
        // and every operator exercised before the first frame.
        let grey = vec![114.0 / 255.0; 3 * input.0 as usize * input.1 as usize];
        let (shape, _) = det.run(grey, input).map_err(|e| bad(format!("{e} ({opset})")))?;
        let model_classes = det.info.class_names();
        if let (Some(user), Some(model)) = (&overrides.classes, &model_classes)
            && user != model
        {
            return Err(bad(format!(
                "class names disagree: the model names [{}], --classes [{}]",
                model.join(", "),
                user.join(", ")
            )));
        }
        let named = overrides.classes.clone().or(model_classes);
        let layout = match overrides.layout {
            Some(l) if !l.fits(&shape) => {
                return Err(bad(format!("output shape {shape:?} does not fit --layout {}", l.name())));
            }
            Some(l) => l,
            None => Layout::infer(&shape, named.as_ref().map(Vec::len), det.info.end_to_end())
                .map_err(|e| bad(e.to_string()))?,
        };
        let classes = named.unwrap_or_else(|| match layout.class_count(&shape) {
            Some(n) => (0..n).map(|k| format!("class{k}")).collect(),
            None => Vec::new(),
        });
        if let Some(n) = layout.class_count(&shape)
            && n != classes.len()
        {
            return Err(bad(format!(
                "output shape {shape:?} has room for {n} class{} in the {} layout, the class names {} name {}",
                if n == 1 { "" } else { "es" },
                layout.name(),
                if overrides.classes.is_some() { "--classes" } else { "the model" },
                classes.len()
            )));
        }
        det.layout = layout;
        det.classes = classes;
        Ok(det)
    }

    /// Runs the network on an input tensor `[3, H, W]` (RGB in [0, 1]) and
    /// returns the first output's shape and values.
    /// `size` is the input's width and height ([`Detector::input`] for a
    /// static model; a dynamic one takes any).
    pub fn run(&self, input: Vec<f32>, size: (u32, u32)) -> Result<(Vec<usize>, Vec<f32>)> {
        let (w, h) = (size.0 as usize, size.1 as usize);
        if input.len() != 3 * w * h {
            return Err(Error::Invalid(format!("an input of {} values for a 3×{h}×{w} model", input.len())));
        }
        let tensor = NdTensor::from_data([1, 3, h, w], input);
        let opts = RunOptions::default().with_thread_pool(Some(self.pool.clone()));
        let out = self
            .model
            .run_one(tensor.view().into(), Some(opts))
            .map_err(|e| Error::format(&self.path, format!("the model does not run: {e}")))?;
        let out: Tensor<f32> =
            out.try_into().map_err(|_| Error::format(&self.path, "the model's first output is not a float tensor"))?;
        Ok((out.shape().to_vec(), out.to_vec()))
    }

    /// The detections in `img`: letterboxed into the input, run, decoded,
    /// suppressed, mapped back to the image and clipped to it. Boxes are
    /// edges with the origin at the top-left pixel's corner, as Ultralytics
    /// and YOLO labels give them and `height-layers` reads them.
    pub fn detect(&self, img: &RgbImage, params: &NmsParams) -> Result<Detections> {
        if img.width() == 0 || img.height() == 0 {
            return Err(Error::Invalid(format!("the image is {}×{}: nothing to detect in", img.width(), img.height())));
        }
        let lb = self.letterbox(img.width(), img.height());
        let (shape, data) = self.run(lb.tensor(img), lb.input)?;
        Ok(Detections { detections: self.boxes(&shape, &data, &lb, img.width(), img.height(), params)?, letterbox: lb })
    }

    /// How a `width × height` image goes into this model's input: scaled
    /// and padded to the static input, or for a dynamic one to a multiple of
    /// the stride.
    pub fn letterbox(&self, width: u32, height: u32) -> Letterbox {
        if self.dynamic {
            Letterbox::fit_auto(width, height, self.input, self.stride)
        } else {
            Letterbox::fit(width, height, self.input.0, self.input.1)
        }
    }

    /// An output tensor's boxes in the pixels of a `width × height` image
    /// fed through `lb`; an end-to-end model's class index past its names is
    /// an error (the names are then not the model's).
    pub fn boxes(
        &self,
        shape: &[usize],
        data: &[f32],
        lb: &Letterbox,
        width: u32,
        height: u32,
        params: &NmsParams,
    ) -> Result<Vec<Detection>> {
        let (w, h) = (width as f64, height as f64);
        let raw = decode::decode(data, shape, self.layout, params);
        if let Some(b) = raw.iter().find(|b| b.class >= self.classes.len())
            && !self.classes.is_empty()
        {
            return Err(Error::format(
                &self.path,
                format!("the model gave class index {}, past its {} class names", b.class, self.classes.len()),
            ));
        }
        Ok(raw
            .into_iter()
            .map(|b| {
                let (x1, y1) = lb.to_image(b.xyxy[0] as f64, b.xyxy[1] as f64);
                let (x2, y2) = lb.to_image(b.xyxy[2] as f64, b.xyxy[3] as f64);
                Detection {
                    class: self.classes.get(b.class).cloned().unwrap_or_else(|| format!("class{}", b.class)),
                    score: Some(b.score as f64),
                    bbox_px: [x1.clamp(0.0, w), y1.clamp(0.0, h), x2.clamp(0.0, w), y2.clamp(0.0, h)],
                }
            })
            .collect())
    }
}

/// Largest input side: past any detector's (Ultralytics' go to 1536), and
/// small enough that the input tensor (3 · side² floats, 200 MB) and a
/// detector's first activations fit in a machine's memory.
pub const MAX_INPUT_PX: u64 = 4096;

fn fits(side: u64) -> bool {
    (1..=MAX_INPUT_PX).contains(&side)
}

/// The input's width and height: a static input's own, else `--imgsz`,
/// else the model's `imgsz`, else 640, and whether the input is dynamic; a
/// static input `--imgsz` disagrees with is refused.
fn input_size(info: &OnnxInfo, overrides: &ModelOverrides) -> std::result::Result<((u32, u32), bool), String> {
    let shape = &info.input_shape;
    if shape.len() != 4 || shape[1].is_some_and(|c| c != 3) || shape[0].is_some_and(|n| n != 1) {
        let dims: Vec<String> = shape.iter().map(|d| d.map_or("?".into(), |v| v.to_string())).collect();
        return Err(format!("the input is [{}], not an image batch [1, 3, H, W]", dims.join(", ")));
    }
    let from_model = info.imgsz().map(|(h, w)| (w, h)).filter(|&(w, h)| fits(w as u64) && fits(h as u64));
    if let Some((w, h)) = overrides.imgsz
        && !(fits(w as u64) && fits(h as u64))
    {
        return Err(format!("--imgsz {w}×{h} is outside 1–{MAX_INPUT_PX} px"));
    }
    match (shape[3], shape[2]) {
        (Some(w), Some(h)) => {
            if !(fits(w) && fits(h)) {
                return Err(format!("the input is a static {w}×{h}, past the {MAX_INPUT_PX} px this reads"));
            }
            let (w, h) = (w as u32, h as u32);
            if let Some((uw, uh)) = overrides.imgsz
                && (uw, uh) != (w, h)
            {
                return Err(format!("the model's input is a static {w}×{h}; --imgsz {uw}×{uh} does not fit it"));
            }
            Ok(((w, h), false))
        }
        _ => Ok((overrides.imgsz.or(from_model).unwrap_or((DEFAULT_IMGSZ, DEFAULT_IMGSZ)), true)),
    }
}
