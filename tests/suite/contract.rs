//! docs/CONVENTIONS.md's error-kind table is the library's `ErrorKind`: the
//! same names, serialised as written, each at the exit status it gives.

use freightsense::ErrorKind;
use std::path::Path;

/// The rows of the table under `### Error kinds`: (kind, exit status).
fn table() -> Vec<(String, u8)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("docs/CONVENTIONS.md")).unwrap();
    text.lines()
        .skip_while(|l| *l != "### Error kinds")
        .skip_while(|l| !l.starts_with("| kind"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].trim_matches('`').to_string(), cells[2].parse().expect("an exit status"))
        })
        .collect()
}

#[test]
fn the_contracts_error_kinds_are_the_libraries() {
    let documented = table();
    let ours: Vec<(String, u8)> =
        ErrorKind::ALL.iter().map(|k| (k.name().to_string(), if k.is_input() { 2 } else { 1 })).collect();
    assert_eq!(documented, ours, "docs/CONVENTIONS.md's error kinds against freightsense::ErrorKind::ALL");
    for k in ErrorKind::ALL {
        assert_eq!(serde_json::to_value(k).unwrap(), serde_json::json!(k.name()));
    }
}

/// The key output fields docs/CONVENTIONS.md's subcommand table names, by
/// subcommand: the backticked names outside parentheses, `--flags` and
/// `[…]` suffixes left out. `rig`'s row names `rig check`'s extras after
/// "for `check` also".
fn key_fields() -> Vec<(String, Vec<String>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("docs/CONVENTIONS.md")).unwrap();
    let names = |cell: &str| -> Vec<String> {
        // Parenthesised text gives values and details, not fields.
        let mut plain = String::new();
        let mut depth = 0;
        for c in cell.chars() {
            match c {
                '(' => depth += 1,
                ')' => depth -= 1,
                _ if depth == 0 => plain.push(c),
                _ => {}
            }
        }
        plain
            .split('`')
            .skip(1)
            .step_by(2)
            .filter(|t| !t.starts_with('-'))
            .map(|t| t.split('[').next().unwrap_or(t).to_string())
            .collect()
    };
    let mut out = Vec::new();
    for l in text.lines().skip_while(|l| !l.starts_with("| subcommand | required inputs | key output fields |")).skip(2)
    {
        if !l.starts_with('|') {
            break;
        }
        let cells: Vec<&str> = l.split('|').map(str::trim).collect();
        let (sub, fields) = (cells[1], cells[3]);
        if sub.starts_with("`rig fit`") {
            let (both, check) = fields.split_once("for `check` also").expect("the rig row names check's extras");
            out.push(("rig fit".to_string(), names(both)));
            out.push(("rig check".to_string(), [names(both), names(check)].concat()));
        } else {
            out.push((sub.trim_matches('`').to_string(), names(fields)));
        }
    }
    out
}

/// Every key of a JSON value, at any depth.
fn keys(v: &serde_json::Value, out: &mut std::collections::BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                out.insert(k.clone());
                keys(x, out);
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| keys(x, out)),
        _ => {}
    }
}

#[test]
fn every_output_carries_the_fields_the_contract_names() {
    use crate::common::{arg, run};
    let obb = run(
        &["cloud-obb", "--depth", &arg("synth/boxes_0007.depth.png"), "--rig", &arg("synth/boxes_0007.rig.json")],
        None,
    );
    let fused = crate::common::fuse_boxes_0007();
    let (depth, rig, dets) = (
        arg("synth/trailer_6012.depth.png"),
        arg("synth/trailer_6012.rig.json"),
        arg("synth/trailer_6012.detections.json"),
    );
    let trailer = ["--depth", depth.as_str(), "--rig", rig.as_str()];
    let outputs = [
        ("cloud-obb", obb.stdout.clone()),
        ("fuse", fused.stdout.clone()),
        (
            "hough-angle",
            run(
                &[
                    "hough-angle",
                    "--rgb",
                    &arg("synth/boxes_0007.rgb.png"),
                    "--rig",
                    &arg("synth/boxes_0007.rig.json"),
                    "--depth",
                    &arg("synth/boxes_0007.depth.png"),
                ],
                None,
            )
            .stdout,
        ),
        ("height-layers", run(&[&["height-layers", "--detections", &dets][..], &trailer[..]].concat(), None).stdout),
        ("vo-odometry", run(&["vo-odometry", "--frames", &arg("synth/floor_straight_0001")], None).stdout),
        (
            "tag-pose",
            run(
                &[
                    "tag-pose",
                    "--rgb",
                    &arg("synth/tags_9005.rgb.png"),
                    "--rig",
                    &arg("synth/tags_9005.rig.json"),
                    "--family",
                    "tagStandard41h12,tag36h11",
                    "--tag-map",
                    &arg("synth/tags_9005.tagmap.json"),
                ],
                None,
            )
            .stdout,
        ),
        (
            "plan-wheels",
            run(
                &["plan-wheels", "--platform", &arg("platform/paper.json"), "--pose", "-", "--target-yaw-deg", "0"],
                Some(fused.stdout.as_bytes()),
            )
            .stdout,
        ),
        ("rig fit", run(&[&["rig", "fit"][..], &trailer[..]].concat(), None).stdout),
        ("rig check", run(&[&["rig", "check"][..], &trailer[..]].concat(), None).stdout),
    ];
    let scenes = tempfile::tempdir().unwrap();
    let out = scenes.path().to_str().unwrap();
    let r = run(
        &["synth", "obstacles", "--out", out, "--seed", "3", "--width", "848", "--height", "480", "--cameras", "1"],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let cam = scenes.path().join("obstacles_0003");
    let (depth, rig) = (cam.join("front.png"), cam.join("front.rig.json"));
    let grid = run(&["occupancy-grid", "--depth", depth.to_str().unwrap(), "--rig", rig.to_str().unwrap()], None);
    let outputs: Vec<(&str, String)> = outputs.into_iter().chain([("occupancy-grid", grid.stdout)]).collect();
    let contract = key_fields();
    for (sub, stdout) in &outputs {
        let mut found = std::collections::BTreeSet::new();
        for line in stdout.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{sub}: {e}: {line}"));
            keys(&v, &mut found);
        }
        let named = &contract.iter().find(|(s, _)| s == sub).unwrap_or_else(|| panic!("{sub} is not in the table")).1;
        assert!(!named.is_empty(), "{sub}: the table names no field");
        let missing: Vec<&String> = named.iter().filter(|f| !found.contains(*f)).collect();
        assert!(missing.is_empty(), "{sub}: fields the contract names that its output lacks: {missing:?}");
    }
}
