//! What a result looks like next to its data in Foxglove: outlines, axes
//! and labels on the image (`foxglove.ImageAnnotations`) and boxes in 3-D
//! (`foxglove.SceneUpdate`), in Foxglove's JSON encoding, for `--out-mcap`.

use super::messages::FoxgloveTime;
use crate::camera::CameraModel;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use serde_json::Value;

/// `foxglove.ImageAnnotations`.
pub const IMAGE_ANNOTATIONS: &str = "foxglove.ImageAnnotations";
/// `foxglove.SceneUpdate`.
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// An RGBA colour, each channel 0–1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rgba(pub [f64; 4]);

impl Rgba {
    /// A box outline.
    pub const BOX: Rgba = Rgba([0.1, 0.9, 0.2, 1.0]);
    /// A detected line or tag outline.
    pub const EDGE: Rgba = Rgba([1.0, 0.8, 0.0, 1.0]);
    /// A region the measurement was confined to.
    pub const REGION: Rgba = Rgba([0.3, 0.6, 1.0, 0.8]);
    /// An x axis.
    pub const X: Rgba = Rgba([1.0, 0.1, 0.1, 1.0]);
    /// A y axis.
    pub const Y: Rgba = Rgba([0.1, 1.0, 0.1, 1.0]);
    /// A z axis.
    pub const Z: Rgba = Rgba([0.2, 0.4, 1.0, 1.0]);

    fn color(self) -> Color {
        let [r, g, b, a] = self.0;
        Color { r, g, b, a }
    }
}

/// `foxglove.Color`.
#[derive(Serialize)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

/// `foxglove.Point2`, `foxglove.Vector3`, `foxglove.Point3`, `foxglove.Quaternion` (`w` where it has one).
#[derive(Serialize)]
struct Xyzw {
    x: f64,
    y: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    z: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    w: Option<f64>,
}

/// A repeated field this crate never fills.
type Empty = [u8; 0];

/// `foxglove.PointsAnnotation`.
#[derive(Serialize)]
struct PointsAnnotation {
    timestamp: FoxgloveTime,
    #[serde(rename = "type")]
    kind: u8,
    points: Vec<Xyzw>,
    outline_color: Color,
    outline_colors: Empty,
    fill_color: Color,
    thickness: f64,
}

/// `foxglove.TextAnnotation`.
#[derive(Serialize)]
struct TextAnnotation<'a> {
    timestamp: FoxgloveTime,
    position: Xyzw,
    text: &'a str,
    font_size: f64,
    text_color: Color,
    background_color: Color,
}

/// `foxglove.ImageAnnotations`.
#[derive(Serialize)]
struct ImageAnnotationsMessage<'a> {
    circles: Empty,
    points: Vec<PointsAnnotation>,
    texts: Vec<TextAnnotation<'a>>,
}

/// `foxglove.Pose`.
#[derive(Serialize)]
struct Pose {
    position: Xyzw,
    orientation: Xyzw,
}

/// `foxglove.CubePrimitive`.
#[derive(Serialize)]
struct CubePrimitive {
    pose: Pose,
    size: Xyzw,
    color: Color,
}

/// `foxglove.Duration`.
#[derive(Serialize)]
struct Duration {
    sec: u32,
    nsec: u32,
}

/// `foxglove.SceneEntity`.
#[derive(Serialize)]
struct SceneEntity<'a> {
    timestamp: FoxgloveTime,
    frame_id: &'a str,
    id: &'a str,
    lifetime: Duration,
    frame_locked: bool,
    metadata: Empty,
    arrows: Empty,
    cubes: Vec<CubePrimitive>,
    spheres: Empty,
    cylinders: Empty,
    lines: Empty,
    triangles: Empty,
    texts: Empty,
    models: Empty,
}

/// `foxglove.SceneUpdate`.
#[derive(Serialize)]
struct SceneUpdate<'a> {
    deletions: Empty,
    entities: [SceneEntity<'a>; 1],
}

/// How a polyline's points join (Foxglove's `PointsAnnotation.type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stroke {
    /// Closed: 0–1, 1–2, …, n–0.
    Loop = 2,
    /// Separate segments: 0–1, 2–3, ….
    Segments = 4,
}

/// Points on the image joined as `stroke` says, in the contract's pixel convention.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// How the points join.
    pub stroke: Stroke,
    /// Pixels (`u`, `v`; origin at the centre of the top-left pixel).
    pub points_px: Vec<Point2<f64>>,
    /// Line colour.
    pub color: Rgba,
    /// Line width, pixels.
    pub thickness_px: f64,
}

/// A text on the image.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// Bottom-left of the text, pixels (contract convention).
    pub at_px: Point2<f64>,
    /// What it says.
    pub text: String,
    /// Text colour.
    pub color: Rgba,
}

/// Everything drawn on one image.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImageAnnotations {
    /// Outlines and segments.
    pub lines: Vec<Polyline>,
    /// Texts.
    pub labels: Vec<Label>,
}

/// Foxglove's image coordinates put the origin at the top-left pixel's
/// corner; the contract's at its centre.
fn foxglove_px(p: &Point2<f64>) -> Xyzw {
    Xyzw { x: p.x + 0.5, y: p.y + 0.5, z: None, w: None }
}

fn time(stamp_ns: u64) -> FoxgloveTime {
    FoxgloveTime::from_ns(stamp_ns)
}

impl ImageAnnotations {
    /// Whether nothing is drawn.
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty() && self.labels.is_empty()
    }

    /// A closed outline through `corners_px`.
    pub fn outline(&mut self, corners_px: &[Point2<f64>], color: Rgba) {
        let points_px = corners_px.to_vec();
        self.lines.push(Polyline { stroke: Stroke::Loop, points_px, color, thickness_px: 2.0 });
    }

    /// An axis-parallel rectangle from `min_px` to `max_px`.
    pub fn rectangle(&mut self, min_px: Point2<f64>, max_px: Point2<f64>, color: Rgba) {
        let corners = [min_px, Point2::new(max_px.x, min_px.y), max_px, Point2::new(min_px.x, max_px.y)];
        self.outline(&corners, color);
    }

    /// Separate segments `(start, end)`.
    pub fn segments(&mut self, segments: &[(Point2<f64>, Point2<f64>)], color: Rgba) {
        let points_px = segments.iter().flat_map(|(a, b)| [*a, *b]).collect();
        self.lines.push(Polyline { stroke: Stroke::Segments, points_px, color, thickness_px: 2.0 });
    }

    /// A text with its bottom-left at `at_px`.
    pub fn label(&mut self, at_px: Point2<f64>, text: impl Into<String>, color: Rgba) {
        self.labels.push(Label { at_px, text: text.into(), color });
    }

    /// The twelve edges of a box (`size_m` along its own x, y, z, centred
    /// on `box_to_camera`'s origin) as the camera sees them; an edge with a
    /// corner behind the camera is left out.
    pub fn cuboid(&mut self, camera: &CameraModel, box_to_camera: &Isometry3<f64>, size_m: [f64; 3], color: Rgba) {
        let h = Vector3::from(size_m) / 2.0;
        let corner = |k: usize| {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            camera.project(&(box_to_camera * Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)))
        };
        let mut segments = Vec::with_capacity(12);
        for a in 0..8usize {
            for bit in [1, 2, 4] {
                if a & bit == 0
                    && let (Some(p), Some(q)) = (corner(a), corner(a | bit))
                {
                    segments.push((p, q));
                }
            }
        }
        self.segments(&segments, color);
    }

    /// The x (red), y (green) and z (blue) axes of `frame_to_camera`, `length_m` long.
    pub fn axes(&mut self, camera: &CameraModel, frame_to_camera: &Isometry3<f64>, length_m: f64) {
        let Some(origin) = camera.project(&(frame_to_camera * Point3::origin())) else { return };
        for (axis, color) in [(Vector3::x(), Rgba::X), (Vector3::y(), Rgba::Y), (Vector3::z(), Rgba::Z)] {
            if let Some(tip) = camera.project(&(frame_to_camera * Point3::from(axis * length_m))) {
                self.segments(&[(origin, tip)], color);
            }
        }
    }

    /// The annotations as a `foxglove.ImageAnnotations` message for the image stamped `stamp_ns`.
    pub fn to_json(&self, stamp_ns: u64) -> Value {
        let points = self
            .lines
            .iter()
            .map(|l| PointsAnnotation {
                timestamp: time(stamp_ns),
                kind: l.stroke as u8,
                points: l.points_px.iter().map(foxglove_px).collect(),
                outline_color: l.color.color(),
                outline_colors: [],
                fill_color: Rgba([0.0; 4]).color(),
                thickness: l.thickness_px,
            })
            .collect();
        let texts = self
            .labels
            .iter()
            .map(|t| TextAnnotation {
                timestamp: time(stamp_ns),
                position: foxglove_px(&t.at_px),
                text: &t.text,
                font_size: 14.0,
                text_color: t.color.color(),
                background_color: Rgba([0.0, 0.0, 0.0, 0.6]).color(),
            })
            .collect();
        super::json::value_of(&ImageAnnotationsMessage { circles: [], points, texts })
    }
}

/// A solid box in 3-D.
#[derive(Debug, Clone, PartialEq)]
pub struct Cube {
    /// The box's centre and axes in the scene's frame.
    pub pose: Isometry3<f64>,
    /// Size along its own x, y, z, metres.
    pub size_m: [f64; 3],
    /// Colour (translucent reads best over a cloud).
    pub color: Rgba,
}

/// The boxes of one result in one frame of reference.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// The frame the poses are in (the camera's optical frame id, as the data names it).
    pub frame_id: String,
    /// Boxes.
    pub cubes: Vec<Cube>,
}

impl Scene {
    /// The scene as a `foxglove.SceneUpdate` replacing entity `id` at `stamp_ns`.
    pub fn to_json(&self, stamp_ns: u64, id: &str) -> Value {
        let cubes = self
            .cubes
            .iter()
            .map(|c| {
                let t = c.pose.translation.vector;
                let q = c.pose.rotation.coords;
                CubePrimitive {
                    pose: Pose {
                        position: Xyzw { x: t.x, y: t.y, z: Some(t.z), w: None },
                        orientation: Xyzw { x: q.x, y: q.y, z: Some(q.z), w: Some(q.w) },
                    },
                    size: Xyzw { x: c.size_m[0], y: c.size_m[1], z: Some(c.size_m[2]), w: None },
                    color: c.color.color(),
                }
            })
            .collect();
        let entity = SceneEntity {
            timestamp: time(stamp_ns),
            frame_id: &self.frame_id,
            id,
            lifetime: Duration { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: [],
            arrows: [],
            cubes,
            spheres: [],
            cylinders: [],
            lines: [],
            triangles: [],
            texts: [],
            models: [],
        };
        super::json::value_of(&SceneUpdate { deletions: [], entities: [entity] })
    }
}

/// The pose of a box body whose top face is centred at `top_center_m`
/// (platform frame), `height_m` tall and turned `yaw_deg` about the
/// platform's `z`: the frame [`ImageAnnotations::cuboid`] and [`Cube`] take.
pub fn box_body(top_center_m: [f64; 3], height_m: f64, yaw_deg: f64) -> Isometry3<f64> {
    let [x, y, z] = top_center_m;
    Isometry3::from_parts(
        Translation3::new(x, y, z - height_m / 2.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
    )
}

/// A box measured in the platform frame: its top face's centre, its long
/// side, short side and height (metres), and its yaw (degrees).
pub type PlatformBox = ([f64; 3], [f64; 3], f64);

/// Boxes measured in the platform frame as the camera sees them: each
/// one's edges and its yaw at its top's centre.
pub fn box_outlines(
    camera: &CameraModel,
    camera_to_platform: &Isometry3<f64>,
    boxes: &[PlatformBox],
) -> ImageAnnotations {
    let platform_to_camera = camera_to_platform.inverse();
    let mut image = ImageAnnotations::default();
    for &(top, size, yaw) in boxes {
        image.cuboid(camera, &(platform_to_camera * box_body(top, size[2], yaw)), size, Rgba::BOX);
        if let Some(p) = camera.project(&(platform_to_camera * Point3::from(top))) {
            image.label(p, format!("{yaw:.1}°"), Rgba::BOX);
        }
    }
    image
}

/// Boxes measured in the platform frame as translucent cubes in the camera's frame `frame_id`.
pub fn box_scene(camera_to_platform: &Isometry3<f64>, frame_id: &str, boxes: &[PlatformBox]) -> Scene {
    let platform_to_camera = camera_to_platform.inverse();
    let cubes = boxes
        .iter()
        .map(|&(top, size, yaw)| Cube {
            pose: platform_to_camera * box_body(top, size[2], yaw),
            size_m: size,
            color: Rgba([0.1, 0.9, 0.2, 0.35]),
        })
        .collect();
    Scene { frame_id: frame_id.to_string(), cubes }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_box_below_a_downward_camera_is_outlined_where_it_projects() {
        let camera = CameraModel::pinhole(640, 480, 320.0, 320.0, 319.5, 239.5);
        // Camera 1 m above the platform origin looking down (the contract's example rig).
        let camera_to_platform = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let boxes = [([0.0, 0.0, 0.5], [0.4, 0.2, 0.5], 0.0)];
        let (image, scene) =
            (box_outlines(&camera, &camera_to_platform, &boxes), box_scene(&camera_to_platform, "cam", &boxes));
        assert_eq!(image.lines.len(), 1);
        let seg = &image.lines[0];
        assert_eq!((seg.stroke, seg.points_px.len()), (Stroke::Segments, 24), "twelve edges");
        // The top face is 0.5 m from the camera: its corners at ±0.2 m, ±0.1 m land at ±128, ±64 px.
        let us: Vec<f64> = seg.points_px.iter().map(|p| (p.x - 319.5).abs()).collect();
        assert!(us.iter().any(|u| (u - 128.0).abs() < 1e-9) && us.iter().all(|u| *u <= 128.0 + 1e-9), "{us:?}");
        let msg = image.to_json(1_500_000_000);
        assert_eq!(msg["points"][0]["type"], 4);
        assert_eq!(msg["points"][0]["timestamp"], json!({"sec": 1, "nsec": 500_000_000}));
        assert_eq!(msg["texts"][0]["text"], "0.0°");
        // Foxglove's pixel origin is the top-left pixel's corner.
        let at = &msg["texts"][0]["position"];
        assert!((at["x"].as_f64().unwrap() - 320.0).abs() < 1e-9 && (at["y"].as_f64().unwrap() - 240.0).abs() < 1e-9);
        // In 3-D the body is centred 0.75 m ahead of the camera.
        let c = &scene.cubes[0];
        assert!((c.pose.translation.vector - Vector3::new(0.0, 0.0, 0.75)).norm() < 1e-12);
        let update = scene.to_json(7, "cloud-obb");
        assert_eq!(update["entities"][0]["frame_id"], "cam");
        assert_eq!(update["entities"][0]["cubes"][0]["size"], json!({"x": 0.4, "y": 0.2, "z": 0.5}));
    }

    #[test]
    fn axes_leave_out_what_is_behind_the_camera() {
        let camera = CameraModel::pinhole(640, 480, 320.0, 320.0, 319.5, 239.5);
        let mut a = ImageAnnotations::default();
        a.axes(&camera, &Isometry3::translation(0.0, 0.0, 1.0), 0.1);
        assert_eq!(a.lines.len(), 3);
        assert_eq!(a.lines[0].points_px[1], Point2::new(351.5, 239.5));
        let mut behind = ImageAnnotations::default();
        behind.axes(&camera, &Isometry3::translation(0.0, 0.0, -1.0), 0.1);
        assert!(behind.is_empty());
    }
}

/// The schema name of an occupancy grid's messages.
pub const GRID: &str = "foxglove.Grid";

/// `foxglove.PackedElementField`.
#[derive(Serialize)]
struct PackedElementField {
    name: &'static str,
    offset: u32,
    /// `foxglove.NumericType`: 2 is INT8.
    #[serde(rename = "type")]
    kind: u8,
}

/// `foxglove.Grid` (bytes as base64, as its JSON encoding has them).
#[derive(Serialize)]
struct GridMessage<'a> {
    timestamp: FoxgloveTime,
    frame_id: &'a str,
    pose: Pose,
    column_count: u32,
    cell_size: Xyzw,
    row_stride: u32,
    cell_stride: u32,
    fields: [PackedElementField; 1],
    data: String,
}

/// An occupancy grid as a `foxglove.Grid` message in `frame_id` at `stamp_ns`:
/// one INT8 field `occupancy` per cell (−1 unknown, 0 free, 100 occupied), rows along +y.
pub fn grid_message(grid: &crate::occupancy_grid::Grid, frame_id: &str, stamp_ns: u64) -> Value {
    use base64::Engine;
    let l = &grid.layout;
    let bytes: Vec<u8> = grid.data.iter().map(|&v| v as u8).collect();
    super::json::value_of(&GridMessage {
        timestamp: time(stamp_ns),
        frame_id,
        pose: Pose {
            position: Xyzw { x: l.origin_m[0], y: l.origin_m[1], z: Some(0.0), w: None },
            orientation: Xyzw { x: 0.0, y: 0.0, z: Some(0.0), w: Some(1.0) },
        },
        column_count: l.width as u32,
        cell_size: Xyzw { x: l.resolution_m, y: l.resolution_m, z: None, w: None },
        row_stride: l.width as u32,
        cell_stride: 1,
        fields: [PackedElementField { name: "occupancy", offset: 0, kind: 2 }],
        data: base64::engine::general_purpose::STANDARD.encode(bytes),
    })
}
