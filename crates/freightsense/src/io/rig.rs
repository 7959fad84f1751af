//! `rig.json`: one camera mounting (intrinsics, depth scale, and where the
//! camera sits relative to the platform or robot), validated on load, plus ROS
//! `CameraInfo` YAML for intrinsics.

use crate::camera::{CameraModel, Distortion};
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A camera mounting as the contract's `rig.json` describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The camera's intrinsics (depth is registered to this stream).
    pub camera: CameraModel,
    /// Metres per depth unit (RealSense default 0.001).
    pub depth_scale: f64,
    /// `p_platform = T · p_camera`, when the mounting over a platform is known.
    pub camera_to_platform: Option<Isometry3<f64>>,
    /// `p_robot = T · p_camera`, for a camera on a robot.
    pub camera_to_robot: Option<Isometry3<f64>>,
    /// `p_base = T · p_camera`, the base frame of a robot arm that picks
    /// from the platform (`grasp` gives its grasps in it too).
    pub camera_to_base: Option<Isometry3<f64>>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawDistortion {
    model: String,
    coeffs: Vec<f64>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    distortion: Option<RawDistortion>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    camera: RawCamera,
    #[serde(default = "default_depth_scale")]
    depth_scale: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_to_platform: Option<[[f64; 4]; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_to_robot: Option<[[f64; 4]; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_to_base: Option<[[f64; 4]; 4]>,
}

fn default_depth_scale() -> f64 {
    Rig::DEFAULT_DEPTH_SCALE
}

/// A 4×4 row-major homogeneous matrix as the contract stores transforms.
pub fn isometry_to_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, x) in row.iter_mut().enumerate() {
            *x = m[(r, c)];
        }
    }
    rows
}

/// Reads a 4×4 row-major rigid transform, refusing anything that is not one.
pub fn isometry_from_rows(rows: &[[f64; 4]; 4], key: &str) -> std::result::Result<Isometry3<f64>, String> {
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        return Err(format!("`{key}` holds a non-finite number"));
    }
    let bottom = rows[3];
    if bottom[0].abs() > 1e-9 || bottom[1].abs() > 1e-9 || bottom[2].abs() > 1e-9 || (bottom[3] - 1.0).abs() > 1e-9 {
        return Err(format!("`{key}`: the last row must be [0, 0, 0, 1], got {bottom:?}"));
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
    if orth > 1e-4 {
        return Err(format!("`{key}`: the rotation part is not orthonormal (|RᵀR − I| = {orth:.2e}, tolerance 1e-4)"));
    }
    let det = r.determinant();
    if det < 0.0 {
        return Err(format!("`{key}`: the rotation part is a reflection (det = {det:.4}), not a rotation"));
    }
    // The nearest rotation (polar decomposition), so rounding in the file
    // does not leave a slightly non-orthonormal matrix behind.
    let svd = r.svd(true, true);
    let (u, v_t) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    let rot = Rotation3::from_matrix_unchecked(u * v_t);
    let t = Translation3::new(rows[0][3], rows[1][3], rows[2][3]);
    Ok(Isometry3::from_parts(t, UnitQuaternion::from_rotation_matrix(&rot)))
}

impl Rig {
    /// Metres per depth unit when a rig does not say: the RealSense default.
    pub const DEFAULT_DEPTH_SCALE: f64 = 0.001;

    /// A rig with intrinsics only.
    pub fn from_camera(camera: CameraModel) -> Self {
        Rig {
            camera,
            depth_scale: Rig::DEFAULT_DEPTH_SCALE,
            camera_to_platform: None,
            camera_to_robot: None,
            camera_to_base: None,
        }
    }

    /// A camera mounted over a platform, at the RealSense depth scale (1 mm).
    pub fn over_platform(camera: CameraModel, camera_to_platform: Isometry3<f64>) -> Self {
        Rig {
            camera,
            depth_scale: Rig::DEFAULT_DEPTH_SCALE,
            camera_to_platform: Some(camera_to_platform),
            camera_to_robot: None,
            camera_to_base: None,
        }
    }

    /// Loads `rig.json`, or a ROS `CameraInfo` YAML (intrinsics only, depth
    /// scale 0.001) when the file is YAML.
    pub fn load(path: &Path) -> Result<Rig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        if text.trim_start().starts_with('{') {
            Rig::from_json(&text).map_err(|m| Error::format(path, m))
        } else {
            let camera = camera_info_from_yaml(&text).map_err(|m| Error::format(path, m))?;
            Ok(Rig::from_camera(camera))
        }
    }

    /// Parses and validates a `rig.json` text.
    pub fn from_json(text: &str) -> std::result::Result<Rig, String> {
        let raw: RawRig = serde_json::from_str(text).map_err(|e| format!("not a valid rig: {e}"))?;
        let c = &raw.camera;
        if !(1..=MAX_CAMERA_SIDE).contains(&c.width) || !(1..=MAX_CAMERA_SIDE).contains(&c.height) {
            return Err(format!("camera size {}×{} must be 1 to {MAX_CAMERA_SIDE} pixels a side", c.width, c.height));
        }
        for (name, f) in [("fx", c.fx), ("fy", c.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(format!("camera.{name} must be a positive focal length in pixels, got {f}"));
            }
        }
        if !(c.cx.is_finite() && c.cy.is_finite()) {
            return Err("camera.cx/cy must be finite".into());
        }
        let distortion = match &c.distortion {
            None => Distortion::None,
            Some(d) => distortion_from(&d.model, &d.coeffs)?,
        };
        if !(raw.depth_scale.is_finite() && raw.depth_scale > 0.0) {
            return Err(format!("depth_scale must be positive (metres per unit), got {}", raw.depth_scale));
        }
        let camera_to_platform =
            raw.camera_to_platform.as_ref().map(|m| isometry_from_rows(m, "camera_to_platform")).transpose()?;
        let camera_to_robot =
            raw.camera_to_robot.as_ref().map(|m| isometry_from_rows(m, "camera_to_robot")).transpose()?;
        let camera_to_base =
            raw.camera_to_base.as_ref().map(|m| isometry_from_rows(m, "camera_to_base")).transpose()?;
        Ok(Rig {
            camera: CameraModel {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion,
            },
            depth_scale: raw.depth_scale,
            camera_to_platform,
            camera_to_robot,
            camera_to_base,
        })
    }

    /// The rig as the contract's JSON object (only the rig's own keys).
    pub fn to_json(&self) -> serde_json::Value {
        let c = &self.camera;
        let raw = RawRig {
            camera: RawCamera {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: match c.distortion {
                    Distortion::None => None,
                    Distortion::BrownConrady { coeffs } => {
                        Some(RawDistortion { model: "brown_conrady".into(), coeffs: coeffs.to_vec() })
                    }
                },
            },
            depth_scale: self.depth_scale,
            camera_to_platform: self.camera_to_platform.as_ref().map(isometry_to_rows),
            camera_to_robot: self.camera_to_robot.as_ref().map(isometry_to_rows),
            camera_to_base: self.camera_to_base.as_ref().map(isometry_to_rows),
        };
        crate::io::json::value_of(&raw)
    }

    /// Refuses an image whose size is not the rig's.
    pub fn check_size(&self, width: u32, height: u32, image: &Path) -> Result<()> {
        if (width, height) != (self.camera.width, self.camera.height) {
            return Err(Error::Invalid(format!(
                "{}: image is {width}×{height} but the rig's camera is {}×{}",
                image.display(),
                self.camera.width,
                self.camera.height
            )));
        }
        Ok(())
    }
}

fn distortion_from(model: &str, coeffs: &[f64]) -> std::result::Result<Distortion, String> {
    match model {
        "brown_conrady" | "plumb_bob" | "none" => {}
        other => {
            return Err(format!(
                "distortion model `{other}` is not supported (use `brown_conrady`, alias `plumb_bob`)"
            ));
        }
    }
    if coeffs.iter().any(|c| !c.is_finite()) {
        return Err("distortion coefficients must be finite".into());
    }
    if model == "none" || coeffs.iter().all(|&c| c == 0.0) {
        return Ok(Distortion::None);
    }
    // ROS gives 5 (plumb_bob) or sometimes 4 / 8 coefficients; beyond k3 the
    // rational model is not Brown–Conrady, so refuse non-zero extras.
    if coeffs.len() > 5 && coeffs[5..].iter().any(|&c| c != 0.0) {
        return Err(format!("{} distortion coefficients given; brown_conrady takes k1 k2 p1 p2 k3", coeffs.len()));
    }
    let mut k = [0.0; 5];
    for (dst, src) in k.iter_mut().zip(coeffs) {
        *dst = *src;
    }
    Ok(Distortion::BrownConrady { coeffs: k })
}

/// Reads intrinsics from a ROS `CameraInfo` as YAML: either the calibration
/// file of `camera_calibration_parsers` (`image_width`, `camera_matrix.data`, …)
/// or a message dump (`width`, `k`, `d`, `distortion_model`).
pub fn camera_info_from_yaml(text: &str) -> std::result::Result<CameraModel, String> {
    use yaml_rust2::{Yaml, YamlLoader};
    let docs = YamlLoader::load_from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let doc = docs.first().ok_or("empty YAML document")?;
    let num = |y: &Yaml| -> Option<f64> { y.as_f64().or_else(|| y.as_i64().map(|i| i as f64)) };
    let list = |y: &Yaml| -> Option<Vec<f64>> {
        let y = if y["data"].is_badvalue() { y } else { &y["data"] };
        y.as_vec()?.iter().map(num).collect()
    };
    let get_u32 = |keys: &[&str]| keys.iter().find_map(|k| doc[*k].as_i64()).map(|v| u32::try_from(v).unwrap_or(0));
    let width = get_u32(&["image_width", "width"]).ok_or("CameraInfo has no image_width/width")?;
    let height = get_u32(&["image_height", "height"]).ok_or("CameraInfo has no image_height/height")?;
    let k = ["camera_matrix", "k", "K"]
        .iter()
        .find_map(|key| list(&doc[*key]))
        .ok_or("CameraInfo has no camera_matrix/k")?;
    let d = ["distortion_coefficients", "d", "D"].iter().find_map(|key| list(&doc[*key])).unwrap_or_default();
    let model = doc["distortion_model"].as_str().unwrap_or("plumb_bob");
    camera_from_info(width, height, &k, &d, model)
}

/// The largest camera side read, pixels (the image decoders' bound too).
pub const MAX_CAMERA_SIDE: u32 = 16384;

/// The camera of a ROS `CameraInfo`'s fields (from YAML or a recorded message).
pub fn camera_from_info(
    width: u32,
    height: u32,
    k: &[f64],
    d: &[f64],
    model: &str,
) -> std::result::Result<CameraModel, String> {
    if k.len() != 9 {
        return Err(format!("camera matrix has {} entries, want 9", k.len()));
    }
    let distortion = distortion_from(model, d)?;
    let cam = CameraModel { width, height, fx: k[0], fy: k[4], cx: k[2], cy: k[5], distortion };
    let side = 1..=MAX_CAMERA_SIDE;
    if !(cam.fx > 0.0 && cam.fy > 0.0 && side.contains(&width) && side.contains(&height)) {
        return Err(format!("CameraInfo intrinsics are not valid: {width}×{height}, fx {} fy {}", cam.fx, cam.fy));
    }
    Ok(cam)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{
      "camera": {"width": 1280, "height": 720, "fx": 640.0, "fy": 640.0, "cx": 639.5, "cy": 359.5,
                 "distortion": {"model": "brown_conrady", "coeffs": [0.01, 0, 0, 0, 0]}},
      "depth_scale": 0.001,
      "camera_to_platform": [[1,0,0,0],[0,-1,0,0],[0,0,-1,1.2],[0,0,0,1]]
    }"#;

    #[test]
    fn the_contract_example_loads_and_round_trips() {
        let rig = Rig::from_json(GOOD).unwrap();
        assert_eq!(rig.camera.width, 1280);
        let t = rig.camera_to_platform.unwrap();
        let p = t * nalgebra::Point3::new(0.0, 0.0, 1.2);
        assert!(p.coords.norm() < 1e-12, "a point 1.2 m ahead of the camera lies on the platform origin");
        let again = Rig::from_json(&rig.to_json().to_string()).unwrap();
        assert_eq!(again.camera, rig.camera);
        let (a, b) = (again.camera_to_platform.unwrap().to_homogeneous(), t.to_homogeneous());
        assert!((a - b).abs().max() < 1e-12);
    }

    #[test]
    fn a_misspelt_key_is_refused_by_name() {
        let bad = GOOD.replace("camera_to_platform", "camera_to_platfrom");
        let err = Rig::from_json(&bad).unwrap_err();
        assert!(err.contains("camera_to_platfrom"), "{err}");
    }

    #[test]
    fn non_orthonormal_and_reflected_rotations_are_refused() {
        let scaled = GOOD.replace("[1,0,0,0],[0,-1,0,0]", "[1.1,0,0,0],[0,-1,0,0]");
        assert!(Rig::from_json(&scaled).unwrap_err().contains("not orthonormal"));
        let mirror = GOOD.replace("[0,0,-1,1.2]", "[0,0,1,1.2]");
        assert!(Rig::from_json(&mirror).unwrap_err().contains("reflection"));
    }

    #[test]
    fn focal_lengths_must_be_positive() {
        let bad = GOOD.replace("\"fx\": 640.0", "\"fx\": -640.0");
        assert!(Rig::from_json(&bad).unwrap_err().contains("camera.fx"));
    }

    #[test]
    fn camera_info_yaml_both_dialects() {
        let calib = "image_width: 640\nimage_height: 480\ncamera_name: d455\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [600.0, 0, 320.5, 0, 601.0, 240.5, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.2, 0.0, 0.0, 0.0]\n";
        let cam = camera_info_from_yaml(calib).unwrap();
        assert_eq!((cam.width, cam.fx, cam.fy, cam.cx, cam.cy), (640, 600.0, 601.0, 320.5, 240.5));
        assert!(matches!(cam.distortion, Distortion::BrownConrady { coeffs } if coeffs[0] == 0.1));
        let msg = "height: 720\nwidth: 1280\ndistortion_model: plumb_bob\nd: [0.0, 0.0, 0.0, 0.0, 0.0]\nk: [640.0, 0.0, 639.5, 0.0, 640.0, 359.5, 0.0, 0.0, 1.0]\n";
        let cam = camera_info_from_yaml(msg).unwrap();
        assert_eq!((cam.width, cam.height, cam.distortion), (1280, 720, Distortion::None));
    }
}
