//! The gripper table (docs/CONVENTIONS.md, `grasp`): which grippers a cell
//! has, their opening range, finger length and the shapes each takes; and
//! the choice of one for an object.

use serde::{Deserialize, Serialize};

/// An object's shape as the table and the output name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// A box: rectangular top, straight sides.
    Cuboid,
    /// A cylinder, standing on its end or lying on its side.
    Cylinder,
}

/// How a gripper closes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperKind {
    /// Two fingers closing along one direction.
    Parallel,
    /// Three fingers closing on a centre (120° apart).
    ThreeFinger,
}

/// One gripper of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gripper {
    /// Its name in the output.
    pub name: String,
    /// How it closes.
    pub kind: GripperKind,
    /// Smallest and largest opening between the fingers, metres.
    pub opening_m: [f64; 2],
    /// How far the fingers reach below the palm, metres.
    pub finger_length_m: f64,
    /// The shapes it takes.
    pub shapes: Vec<Shape>,
}

/// The grippers, in the order they are tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperTable {
    /// The grippers.
    pub grippers: Vec<Gripper>,
}

impl Default for GripperTable {
    /// The paper's cell: a three-finger gripper for cylinders (a Robotiq
    /// 3F's 0–155 mm), a parallel one for cuboids (a Robotiq 2F-85's 0–85 mm).
    fn default() -> Self {
        GripperTable {
            grippers: vec![
                Gripper {
                    name: "three_finger".into(),
                    kind: GripperKind::ThreeFinger,
                    opening_m: [0.02, 0.155],
                    finger_length_m: 0.06,
                    shapes: vec![Shape::Cylinder],
                },
                Gripper {
                    name: "parallel".into(),
                    kind: GripperKind::Parallel,
                    opening_m: [0.0, 0.085],
                    finger_length_m: 0.04,
                    shapes: vec![Shape::Cuboid],
                },
            ],
        }
    }
}

impl GripperTable {
    /// Parses a table (the file's text), checking every range.
    pub fn from_json(text: &str) -> std::result::Result<GripperTable, String> {
        let table: GripperTable = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if table.grippers.is_empty() {
            return Err("the table lists no gripper".into());
        }
        for g in &table.grippers {
            let [lo, hi] = g.opening_m;
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo) {
                return Err(format!(
                    "gripper `{}`: opening_m must be [min, max] with 0 ≤ min < max, got {:?}",
                    g.name, g.opening_m
                ));
            }
            if !(g.finger_length_m.is_finite() && g.finger_length_m > 0.0) {
                return Err(format!("gripper `{}`: finger_length_m must be positive", g.name));
            }
            if g.shapes.is_empty() {
                return Err(format!("gripper `{}`: shapes lists no shape", g.name));
            }
        }
        Ok(table)
    }
}

/// What a gripper must do for one object: the shape, the widths it may
/// close across (the narrower first) and how deep below the top the
/// fingers must reach to hold it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Need {
    /// The object's shape.
    pub shape: Shape,
    /// Widths across which it can be closed on, metres, the preferred first.
    pub widths_m: [f64; 2],
    /// Finger reach the hold needs below the top, metres.
    pub depth_m: f64,
}

/// The chosen gripper and the width it closes across (index into `widths_m`).
#[derive(Debug, Clone, PartialEq)]
pub struct Choice<'a> {
    /// The gripper.
    pub gripper: &'a Gripper,
    /// Which of [`Need::widths_m`] it closes across.
    pub across: usize,
    /// The opening it approaches with, metres (the width and the clearance on each side).
    pub opening_m: f64,
}

/// The first gripper of `table` that takes the shape, opens wide enough for
/// a width plus `clearance_m` on each side, and reaches deep enough; or why
/// none does.
pub fn choose<'a>(table: &'a GripperTable, need: &Need, clearance_m: f64) -> std::result::Result<Choice<'a>, String> {
    let mut why = Vec::new();
    for g in &table.grippers {
        if !g.shapes.contains(&need.shape) {
            continue;
        }
        if g.finger_length_m < need.depth_m {
            why.push(format!(
                "{}'s fingers ({:.3} m) are shorter than the hold needs ({:.3} m)",
                g.name, g.finger_length_m, need.depth_m
            ));
            continue;
        }
        let fits = need.widths_m.iter().enumerate().find_map(|(k, &w)| {
            let opening = w + 2.0 * clearance_m;
            (opening <= g.opening_m[1] && w >= g.opening_m[0]).then_some((k, opening))
        });
        let narrowest = need.widths_m.iter().copied().fold(f64::INFINITY, f64::min);
        match fits {
            Some((across, opening_m)) => return Ok(Choice { gripper: g, across, opening_m }),
            // Too narrow even across its widest side: the fingers cannot close on it.
            None if need.widths_m.iter().all(|&w| w < g.opening_m[0]) => why.push(format!(
                "{} closes to {:.3} m at the least, the object is {:.3} m wide",
                g.name, g.opening_m[0], narrowest
            )),
            None => why.push(format!(
                "{} opens {:.3}–{:.3} m, the object needs {:.3} m",
                g.name,
                g.opening_m[0],
                g.opening_m[1],
                narrowest + 2.0 * clearance_m
            )),
        }
    }
    if why.is_empty() {
        let name = match need.shape {
            Shape::Cuboid => "cuboid",
            Shape::Cylinder => "cylinder",
        };
        return Err(format!("no gripper in the table takes a {name}"));
    }
    Err(why.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_gripper_that_fits_is_chosen_and_a_wide_object_is_refused() {
        let table = GripperTable::default();
        let box_need = Need { shape: Shape::Cuboid, widths_m: [0.05, 0.12], depth_m: 0.02 };
        let c = choose(&table, &box_need, 0.01).unwrap();
        assert_eq!((c.gripper.name.as_str(), c.across), ("parallel", 0));
        assert!((c.opening_m - 0.07).abs() < 1e-12);
        // Too wide across its short side as well: refused with the reason.
        let wide = Need { shape: Shape::Cuboid, widths_m: [0.1, 0.2], depth_m: 0.02 };
        let e = choose(&table, &wide, 0.01).unwrap_err();
        assert!(e.contains("parallel opens 0.000–0.085 m, the object needs 0.120 m"), "{e}");
        let can = Need { shape: Shape::Cylinder, widths_m: [0.066, 0.066], depth_m: 0.03 };
        assert_eq!(choose(&table, &can, 0.01).unwrap().gripper.kind, GripperKind::ThreeFinger);
    }

    #[test]
    fn a_table_with_a_misspelt_key_or_a_bad_range_is_refused() {
        let e = GripperTable::from_json(r#"{"grippers": [{"name": "p", "kind": "parallel", "opening": [0, 0.1], "finger_length_m": 0.04, "shapes": ["cuboid"]}]}"#).unwrap_err();
        assert!(e.contains("unknown field `opening`"), "{e}");
        let e = GripperTable::from_json(r#"{"grippers": [{"name": "p", "kind": "parallel", "opening_m": [0.1, 0.05], "finger_length_m": 0.04, "shapes": ["cuboid"]}]}"#).unwrap_err();
        assert!(e.contains("opening_m must be"), "{e}");
        let e = GripperTable::from_json(r#"{"grippers": [{"name": "p", "kind": "suction", "opening_m": [0, 0.1], "finger_length_m": 0.04, "shapes": ["cuboid"]}]}"#).unwrap_err();
        assert!(e.contains("unknown variant `suction`"), "{e}");
    }
}
