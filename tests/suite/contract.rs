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
