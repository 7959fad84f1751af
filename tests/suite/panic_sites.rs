//! The `expect`/`unwrap`/`unreachable!`/`panic!` sites left in the library,
//! the generator and the binary (outside tests) are exactly those docs/DESIGN.md lists
//! with the invariant that makes each unreachable: a new one, or one
//! removed without the table changing, fails here.

use std::collections::BTreeMap;
use std::path::Path;

/// `(file, site)` → count, where the site is an `expect`'s message, or the code for the other forms.
fn sites(root: &Path) -> BTreeMap<(String, String), usize> {
    let mut out = BTreeMap::new();
    let mut stack: Vec<_> =
        ["src", "crates/freightsense/src", "crates/synth/src"].iter().map(|d| root.join(d)).collect();
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            let text = std::fs::read_to_string(&p).unwrap();
            // Test modules sit at the end of each file.
            let code = text.split("#[cfg(test)]").next().unwrap_or("");
            for line in code.lines() {
                let mut rest = line;
                while let Some(k) = rest.find(".expect(\"") {
                    let msg = &rest[k + 9..];
                    let msg = &msg[..msg.find('"').unwrap_or(msg.len())];
                    *out.entry((rel.clone(), msg.to_string())).or_insert(0) += 1;
                    rest = &rest[k + 9..];
                }
                for form in [".unwrap()", "unreachable!", "panic!(", "todo!", "unimplemented!"] {
                    if line.contains(form) {
                        *out.entry((rel.clone(), line.trim().to_string())).or_insert(0) += 1;
                    }
                }
            }
        }
    }
    out
}

#[test]
fn every_remaining_panic_site_is_listed_with_its_invariant() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let design = std::fs::read_to_string(root.join("docs/DESIGN.md")).unwrap();
    let listed: Vec<(String, String)> = design
        .lines()
        .filter_map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells.len() >= 4 && (cells[1].starts_with("`src/") || cells[1].starts_with("`crates/")))
                .then(|| (cells[1].trim_matches('`').to_string(), cells[2].trim_matches('`').to_string()))
        })
        .collect();
    let found = sites(root);
    let missing: Vec<_> = found.keys().filter(|k| !listed.contains(k)).collect();
    assert!(missing.is_empty(), "sites not in docs/DESIGN.md's table: {missing:#?}");
    let stale: Vec<_> = listed.iter().filter(|k| !found.contains_key(*k)).collect();
    assert!(stale.is_empty(), "rows of docs/DESIGN.md's table with no site left: {stale:#?}");
}
