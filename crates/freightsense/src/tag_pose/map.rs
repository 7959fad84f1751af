//! Tags at known places: the tag map (each tag's pose in the world frame), the
//! per-tag sizes, the robot's pose from the tags it sees, and cart docking.

use super::detector::Family;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::collections::BTreeMap;

/// A tag's identity: its family and its id in that family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TagKey {
    /// The family.
    pub family: Family,
    /// The id in the family.
    pub id: u32,
}

/// One tag of the map: where it is and how large.
#[derive(Debug, Clone, PartialEq)]
pub struct MappedTag {
    /// Tag frame → world frame.
    pub tag_to_world: Isometry3<f64>,
    /// The tag's side between the detection corners, metres, if the map says.
    pub size_m: Option<f64>,
}

/// The tags at known places in the plant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TagMap {
    /// Every mapped tag.
    pub tags: BTreeMap<TagKey, MappedTag>,
}

/// A cart's hooking point, at a fixed offset from the cart's tag.
#[derive(Debug, Clone, PartialEq)]
pub struct Cart {
    /// The cart's name, if the file gives one.
    pub name: Option<String>,
    /// The hooking point in the tag frame, metres.
    pub offset_m: Vector3<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMapTag {
    id: u32,
    family: String,
    #[serde(default)]
    size_m: Option<f64>,
    position_m: Vec<f64>,
    rotation_quat_xyzw: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    #[serde(default)]
    schema: Option<String>,
    tags: Vec<RawMapTag>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSize {
    id: u32,
    family: String,
    size_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSizes {
    #[serde(default)]
    schema: Option<String>,
    tags: Vec<RawSize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCart {
    id: u32,
    family: String,
    #[serde(default)]
    name: Option<String>,
    dx_m: f64,
    dy_m: f64,
    dz_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCarts {
    #[serde(default)]
    schema: Option<String>,
    carts: Vec<RawCart>,
}

fn key(family: &str, id: u32, at: &str) -> Result<TagKey, String> {
    let family = family.parse::<Family>().map_err(|e| format!("{at}: {e}"))?;
    Ok(TagKey { family, id })
}

fn positive_size(size: f64, at: &str) -> Result<f64, String> {
    if size.is_finite() && size > 0.0 {
        Ok(size)
    } else {
        Err(format!("{at}: size_m must be a positive length in metres, got {size}"))
    }
}

fn no_duplicate<T>(map: &BTreeMap<TagKey, T>, k: &TagKey, at: &str) -> Result<(), String> {
    if map.contains_key(k) {
        return Err(format!("{at}: {} id {} is listed twice", k.family, k.id));
    }
    Ok(())
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl TagMap {
    /// Parses and validates a tag map (`{"tags": [{"id", "family", "size_m"?,
    /// "position_m", "rotation_quat_xyzw"}]}`), naming the entry at fault.
    pub fn from_json(text: &str) -> Result<TagMap, String> {
        let raw: RawMap = serde_json::from_str(text).map_err(|e| format!("not a valid tag map: {e}"))?;
        let _ = raw.schema;
        let mut tags = BTreeMap::new();
        for (i, t) in raw.tags.iter().enumerate() {
            let at = format!("tags[{i}] (id {})", t.id);
            let k = key(&t.family, t.id, &at)?;
            no_duplicate(&tags, &k, &at)?;
            let size_m = t.size_m.map(|s| positive_size(s, &at)).transpose()?;
            if t.position_m.len() != 3 || !finite(&t.position_m) {
                return Err(format!("{at}: position_m must be three finite numbers in metres"));
            }
            let q = &t.rotation_quat_xyzw;
            if q.len() != 4 || !finite(q) {
                return Err(format!("{at}: rotation_quat_xyzw must be four finite numbers"));
            }
            let quat = Quaternion::new(q[3], q[0], q[1], q[2]);
            if (quat.norm() - 1.0).abs() > 1e-3 {
                return Err(format!("{at}: rotation_quat_xyzw has norm {:.4}, not a unit quaternion", quat.norm()));
            }
            let p = &t.position_m;
            let tag_to_world =
                Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::from_quaternion(quat));
            tags.insert(k, MappedTag { tag_to_world, size_m });
        }
        Ok(TagMap { tags })
    }

    /// The sizes the map gives, for tags it lists with one.
    pub fn sizes(&self) -> BTreeMap<TagKey, f64> {
        self.tags.iter().filter_map(|(k, t)| t.size_m.map(|s| (*k, s))).collect()
    }
}

/// Parses a tag size file (`{"tags": [{"id", "family", "size_m"}]}`).
pub fn sizes_from_json(text: &str) -> Result<BTreeMap<TagKey, f64>, String> {
    let raw: RawSizes = serde_json::from_str(text).map_err(|e| format!("not a valid tag size file: {e}"))?;
    let _ = raw.schema;
    let mut sizes = BTreeMap::new();
    for (i, t) in raw.tags.iter().enumerate() {
        let at = format!("tags[{i}] (id {})", t.id);
        let k = key(&t.family, t.id, &at)?;
        no_duplicate(&sizes, &k, &at)?;
        sizes.insert(k, positive_size(t.size_m, &at)?);
    }
    Ok(sizes)
}

/// Parses a cart file (`{"carts": [{"id", "family", "name"?, "dx_m", "dy_m", "dz_m"}]}`).
pub fn carts_from_json(text: &str) -> Result<BTreeMap<TagKey, Cart>, String> {
    let raw: RawCarts = serde_json::from_str(text).map_err(|e| format!("not a valid cart file: {e}"))?;
    let _ = raw.schema;
    let mut carts = BTreeMap::new();
    for (i, c) in raw.carts.iter().enumerate() {
        let at = format!("carts[{i}] (id {})", c.id);
        let k = key(&c.family, c.id, &at)?;
        no_duplicate(&carts, &k, &at)?;
        if !finite(&[c.dx_m, c.dy_m, c.dz_m]) {
            return Err(format!("{at}: dx_m, dy_m and dz_m must be finite metres"));
        }
        carts.insert(k, Cart { name: c.name.clone(), offset_m: Vector3::new(c.dx_m, c.dy_m, c.dz_m) });
    }
    Ok(carts)
}

/// How the robot pose is made from several mapped tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combine {
    /// The tag whose pose is best determined alone.
    Best,
    /// All mapped tags, weighted by how well each determines the pose.
    Weighted,
}

impl Combine {
    /// The name on the command line and in the output.
    pub fn name(self) -> &'static str {
        match self {
            Combine::Best => "best",
            Combine::Weighted => "weighted",
        }
    }
}

impl std::str::FromStr for Combine {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "best" => Ok(Combine::Best),
            "weighted" => Ok(Combine::Weighted),
            other => Err(format!("`{other}` is not a way to combine tags (best, weighted)")),
        }
    }
}

/// One mapped tag's view of the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct TagFix {
    /// Which tag.
    pub key: TagKey,
    /// Robot frame → world frame, from this tag alone.
    pub robot_to_world: Isometry3<f64>,
    /// The weight it gets: `(f · size / distance²)²`, the inverse square of
    /// the pose's expected position error, which grows with the square of the
    /// distance and shrinks with the tag's size in pixels.
    pub weight: f64,
    /// Whether the tag's planar pose was ambiguous.
    pub ambiguous: bool,
}

/// The robot's pose in the world frame from the tags it sees.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPose {
    /// Robot frame → world frame.
    pub robot_to_world: Isometry3<f64>,
    /// The robot's heading: the yaw of its `x` axis about world `z`, degrees.
    pub yaw_deg: f64,
    /// The tags used, best weight first.
    pub used: Vec<TagKey>,
    /// The largest distance of one tag's estimate from the combined one, metres.
    pub spread_m: f64,
    /// Whether only ambiguous tags were available.
    pub ambiguous: bool,
}

/// The robot's pose from one tag: `world ← tag ← camera ← robot`.
pub fn robot_from_tag(
    tag_to_world: &Isometry3<f64>,
    tag_to_camera: &Isometry3<f64>,
    camera_to_robot: &Isometry3<f64>,
) -> Isometry3<f64> {
    tag_to_world * tag_to_camera.inverse() * camera_to_robot.inverse()
}

/// The yaw of a frame's `x` axis about the parent's `z`, degrees.
pub fn yaw_deg(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x).to_degrees()
}

/// Combines the per-tag fixes: unambiguous tags when there are any, then the
/// best one or a weighted mean (positions linearly, rotations by the
/// normalised weighted sum of sign-aligned quaternions, which is the weighted
/// rotation mean to first order for rotations this close together).
pub fn combine(fixes: &[TagFix], how: Combine) -> Option<RobotPose> {
    let sure: Vec<&TagFix> = fixes.iter().filter(|f| !f.ambiguous).collect();
    let ambiguous = sure.is_empty();
    let mut pool: Vec<&TagFix> = if ambiguous { fixes.iter().collect() } else { sure };
    pool.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    let first = *pool.first()?;
    if how == Combine::Best {
        pool.truncate(1);
    }
    let total: f64 = pool.iter().map(|f| f.weight).sum();
    let mut position = Vector3::zeros();
    let mut quat = nalgebra::Vector4::zeros();
    let reference = first.robot_to_world.rotation.coords;
    for f in &pool {
        let w = f.weight / total;
        position += w * f.robot_to_world.translation.vector;
        let q = f.robot_to_world.rotation.coords;
        quat += w * if q.dot(&reference) < 0.0 { -q } else { q };
    }
    let rotation = UnitQuaternion::from_quaternion(Quaternion::from(quat));
    let robot_to_world = Isometry3::from_parts(Translation3::from(position), rotation);
    let spread_m = pool.iter().map(|f| (f.robot_to_world.translation.vector - position).norm()).fold(0.0, f64::max);
    Some(RobotPose {
        yaw_deg: yaw_deg(&robot_to_world),
        robot_to_world,
        used: pool.iter().map(|f| f.key).collect(),
        spread_m,
        ambiguous,
    })
}

/// Where the robot docks to a cart, in the robot frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Dock {
    /// The hooking point in the robot frame, metres.
    pub point_robot_m: Point3<f64>,
    /// The yaw the robot turns by to face along the cart: the tag's `z` axis
    /// (into the tag, away from the robot that sees it) projected on the floor;
    /// for a tag lying flat, its `−y` axis (the top of the tag as read).
    pub heading_deg: f64,
}

/// The docking point and heading of a cart whose tag is seen at `tag_to_camera`.
pub fn dock(cart: &Cart, tag_to_camera: &Isometry3<f64>, camera_to_robot: &Isometry3<f64>) -> Dock {
    let tag_to_robot = camera_to_robot * tag_to_camera;
    let point_robot_m = tag_to_robot * Point3::from(cart.offset_m);
    let z = tag_to_robot.rotation * Vector3::z();
    // Within 10° of vertical the normal's floor projection is noise.
    let axis = if z.xy().norm() > 10f64.to_radians().sin() { z } else { tag_to_robot.rotation * -Vector3::y() };
    Dock { point_robot_m, heading_deg: axis.y.atan2(axis.x).to_degrees() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_parses_and_bad_entries_are_named() {
        let m = TagMap::from_json(
            r#"{"tags": [{"id": 3, "family": "tagStandard41h12", "size_m": 0.216,
                "position_m": [1, 2, 0.5], "rotation_quat_xyzw": [0, 0, 0, 1]}]}"#,
        )
        .unwrap();
        let k = TagKey { family: Family::TagStandard41h12, id: 3 };
        assert_eq!(m.tags[&k].size_m, Some(0.216));
        assert_eq!(m.sizes()[&k], 0.216);
        let bad = [
            (
                r#"{"tags": [{"id": 1, "family": "tag99", "position_m": [0,0,0], "rotation_quat_xyzw": [0,0,0,1]}]}"#,
                "tags[0] (id 1): unknown tag family \"tag99\"",
            ),
            (
                r#"{"tags": [{"id": 1, "family": "tag36h11", "position_m": [0,0], "rotation_quat_xyzw": [0,0,0,1]}]}"#,
                "tags[0] (id 1): position_m must be three",
            ),
            (
                r#"{"tags": [{"id": 1, "family": "tag36h11", "position_m": [0,0,0], "rotation_quat_xyzw": [0,0,0,2]}]}"#,
                "not a unit quaternion",
            ),
            (
                r#"{"tags": [{"id": 1, "family": "tag36h11", "size_m": -1, "position_m": [0,0,0], "rotation_quat_xyzw": [0,0,0,1]}]}"#,
                "size_m must be a positive",
            ),
            (
                r#"{"tags": [{"id": 1, "family": "tag36h11", "position_m": [0,0,0], "rotation_quat_xyzw": [0,0,0,1], "yaw": 3}]}"#,
                "unknown field `yaw`",
            ),
        ];
        for (text, want) in bad {
            let e = TagMap::from_json(text).unwrap_err();
            assert!(e.contains(want), "{e}");
        }
        let twice = r#"{"carts": [{"id": 1, "family": "tag36h11", "dx_m": 0, "dy_m": 0, "dz_m": 0},
                                  {"id": 1, "family": "tag36h11", "dx_m": 0, "dy_m": 0, "dz_m": 0}]}"#;
        assert!(carts_from_json(twice).unwrap_err().contains("listed twice"));
        assert!(sizes_from_json(r#"{"tags": [{"id": 1, "family": "tag36h11", "size_m": 0}]}"#).is_err());
    }

    fn iso(t: [f64; 3], rpy_deg: [f64; 3]) -> Isometry3<f64> {
        let [r, p, y] = rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_euler_angles(r, p, y))
    }

    #[test]
    fn the_robot_pose_inverts_the_chain_and_the_weighted_mean_follows_the_weights() {
        // A forward camera 0.3 m ahead of the rotation centre at 0.24 m height.
        let camera_to_robot = Isometry3::from_parts(
            Translation3::new(0.3, 0.0, 0.24),
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
            ))),
        );
        let robot = iso([2.0, 1.0, 0.0], [0.0, 0.0, 30.0]);
        // A wall tag facing the robot: tag z (into the tag) along world −x.
        let tag_to_world = Isometry3::from_parts(
            Translation3::new(4.0, 2.0, 0.5),
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
            ))),
        );
        let tag_to_camera = camera_to_robot.inverse() * robot.inverse() * tag_to_world;
        let est = robot_from_tag(&tag_to_world, &tag_to_camera, &camera_to_robot);
        assert!((est.translation.vector - robot.translation.vector).norm() < 1e-12);
        assert!((yaw_deg(&est) - 30.0).abs() < 1e-9);

        let k = |id| TagKey { family: Family::Tag36h11, id };
        let a =
            TagFix { key: k(1), robot_to_world: iso([2.0, 1.0, 0.0], [0.0, 0.0, 30.0]), weight: 3.0, ambiguous: false };
        let b =
            TagFix { key: k(2), robot_to_world: iso([2.4, 1.0, 0.0], [0.0, 0.0, 34.0]), weight: 1.0, ambiguous: false };
        let c =
            TagFix { key: k(3), robot_to_world: iso([9.0, 9.0, 0.0], [0.0, 0.0, 90.0]), weight: 50.0, ambiguous: true };
        let w = combine(&[a.clone(), b.clone(), c.clone()], Combine::Weighted).unwrap();
        assert_eq!(w.used, vec![k(1), k(2)], "the ambiguous tag is left out while sure ones exist");
        assert!((w.robot_to_world.translation.x - 2.1).abs() < 1e-12);
        assert!((w.yaw_deg - 31.0).abs() < 0.01, "{}", w.yaw_deg);
        assert!((w.spread_m - 0.3).abs() < 1e-12);
        let best = combine(&[a, b, c.clone()], Combine::Best).unwrap();
        assert_eq!((best.used.clone(), best.spread_m), (vec![k(1)], 0.0));
        let only = combine(&[c], Combine::Weighted).unwrap();
        assert!(only.ambiguous);
        assert!(combine(&[], Combine::Weighted).is_none());
    }

    #[test]
    fn the_dock_point_is_the_offset_carried_into_the_robot_frame() {
        let camera_to_robot = Isometry3::from_parts(
            Translation3::new(0.3, 0.0, 0.24),
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
            ))),
        );
        // The tag 1 m straight ahead of the camera, facing it, turned 20° about
        // the vertical (its z into the tag, yawed left in the robot frame).
        let tag_to_camera = iso([0.0, 0.0, 1.0], [0.0, -20.0, 0.0]);
        let cart = Cart { name: None, offset_m: Vector3::new(0.0, 0.1, 0.4) };
        let d = dock(&cart, &tag_to_camera, &camera_to_robot);
        let expect = camera_to_robot * tag_to_camera * Point3::new(0.0, 0.1, 0.4);
        assert!((d.point_robot_m - expect).norm() < 1e-12);
        assert!((d.heading_deg.abs() - 20.0).abs() < 1e-9, "{}", d.heading_deg);
        // Straight on: heading 0.
        let d0 = dock(&cart, &iso([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]), &camera_to_robot);
        assert!(d0.heading_deg.abs() < 1e-9);
    }
}
