//! docs/GUIDE.md's flag tables are `--help`, rendered: one source for every
//! flag's meaning, unit and default (the doc comments and `*Params::default()`
//! in the code). Every subcommand has a table, every table belongs to a
//! subcommand, and every flag says what it does.

use crate::common::run;
use std::path::Path;

/// One argument of a `--help` page.
#[derive(Debug, PartialEq)]
struct Flag {
    /// `--ply <F>`, `-o, --out <DIR>` or `<SCENE>`, as the page prints it.
    usage: String,
    /// The help text, its lines joined.
    meaning: String,
    /// `[default: …]`, when there is one.
    default: Option<String>,
    /// The values a choice takes, with their own help where they have one.
    values: Vec<String>,
}

/// The arguments every page repeats, documented once in the guide's introduction.
const EVERYWHERE: [&str; 3] = ["--threads", "--help", "--version"];

/// The help page of `freightsense PATH… --help`.
fn help(path: &[&str]) -> String {
    let mut args = path.to_vec();
    args.push("--help");
    let r = run(&args, None);
    assert_eq!(r.code, 0, "freightsense {} --help failed: {}", path.join(" "), r.stderr);
    r.stdout
}

/// The lines of a page's section (`Commands:`, `Options:`, `Arguments:`).
fn section<'a>(page: &'a str, title: &str) -> Vec<&'a str> {
    let mut lines = page.lines().skip_while(|l| *l != title);
    if lines.next().is_none() {
        return Vec::new();
    }
    lines.take_while(|l| l.is_empty() || l.starts_with(' ')).collect()
}

/// Every subcommand path, depth first, in the order `--help` lists them.
fn subcommands(path: &[&str]) -> Vec<Vec<String>> {
    let page = help(path);
    let mut out = Vec::new();
    for line in section(&page, "Commands:") {
        // A command's line starts two spaces in; its wrapped help further in.
        let Some(name) = line.strip_prefix("  ").filter(|l| !l.starts_with(' ')) else { continue };
        let name = name.split_whitespace().next().unwrap_or_default().to_string();
        if name == "help" {
            continue;
        }
        let mut sub: Vec<String> = path.iter().map(|s| s.to_string()).collect();
        sub.push(name);
        out.push(sub.clone());
        let refs: Vec<&str> = sub.iter().map(String::as_str).collect();
        out.extend(subcommands(&refs));
    }
    out
}

/// The arguments of one page, in its order, `EVERYWHERE` left out.
fn flags(page: &str) -> Vec<Flag> {
    let mut out: Vec<Flag> = Vec::new();
    let mut lines = section(page, "Arguments:");
    lines.extend(section(page, "Options:"));
    // Inside an argument's help: the "Possible values:" list, item by item.
    let mut in_values = false;
    for line in lines {
        let indent = line.len() - line.trim_start().len();
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        if indent <= 6 && text.starts_with(['-', '<', '[']) {
            // A short page puts the help on the flag's own line, two spaces on.
            let (usage, inline) = text.split_once("  ").unwrap_or((text, ""));
            out.push(Flag { usage: usage.to_string(), meaning: String::new(), default: None, values: Vec::new() });
            in_values = false;
            add_text(out.last_mut().unwrap(), inline.trim(), &mut in_values);
            continue;
        }
        let flag = out.last_mut().expect("help text follows its flag");
        add_text(flag, text, &mut in_values);
    }
    out.retain(|f| !EVERYWHERE.iter().any(|e| f.usage.split([' ', ',']).any(|w| w == *e)));
    out
}

/// Adds one line of help text to `flag`: a default, a value list, or prose.
fn add_text(flag: &mut Flag, text: &str, in_values: &mut bool) {
    let mut text = text.to_string();
    for (tag, slot) in [("[default: ", 0), ("[possible values: ", 1)] {
        if let Some(at) = text.find(tag) {
            let rest = &text[at + tag.len()..];
            let end = rest.find(']').unwrap_or(rest.len());
            let got = rest[..end].to_string();
            if slot == 0 {
                flag.default = Some(got);
            } else {
                flag.values = got.split(", ").map(|v| format!("`{v}`")).collect();
            }
            text = format!("{}{}", &text[..at], &rest[(end + 1).min(rest.len())..]).trim().to_string();
        }
    }
    if text.is_empty() {
        return;
    }
    if text == "Possible values:" {
        *in_values = true;
        return;
    }
    if *in_values {
        if let Some(item) = text.strip_prefix("- ") {
            let (name, what) = item.split_once(':').unwrap_or((item, ""));
            flag.values.push(format!("`{}` ({})", name.trim(), what.trim()));
        } else if let Some(last) = flag.values.last_mut() {
            // A wrapped value help: back inside its parenthesis.
            last.pop();
            last.push(' ');
            last.push_str(&text);
            last.push(')');
        }
        return;
    }
    if !flag.meaning.is_empty() {
        flag.meaning.push(' ');
    }
    flag.meaning.push_str(&text);
}

/// Text for a markdown table cell: pipes escaped, no HTML tags.
fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('<', "&lt;")
}

/// The markdown table of one subcommand's flags.
fn table(flags: &[Flag]) -> String {
    let mut t = String::from("| flag | default | meaning |\n| --- | --- | --- |\n");
    for f in flags {
        let mut meaning = cell(&f.meaning);
        if !f.values.is_empty() {
            if !meaning.ends_with('.') {
                meaning.push('.');
            }
            meaning.push_str(&format!(" One of: {}.", cell(&f.values.join(", "))));
        }
        let default = f.default.as_deref().map(|d| format!("`{d}`")).unwrap_or_default();
        t.push_str(&format!("| `{}` | {} | {} |\n", f.usage, default, meaning.trim()));
    }
    t
}

/// The guide with every flag table regenerated from `--help`.
fn regenerated(guide: &str, tables: &[(String, String)]) -> String {
    let mut out = String::new();
    let mut lines = guide.lines();
    while let Some(line) = lines.next() {
        out.push_str(line);
        out.push('\n');
        let Some(name) = line.strip_prefix("<!-- flags: ").and_then(|l| l.strip_suffix(" -->")) else { continue };
        for skipped in lines.by_ref() {
            if skipped == "<!-- /flags -->" {
                break;
            }
        }
        if let Some((_, t)) = tables.iter().find(|(n, _)| n == name) {
            out.push_str(t);
        }
        out.push_str("<!-- /flags -->\n");
    }
    out
}

#[test]
fn guide_flag_tables_are_the_help_pages() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut tables = Vec::new();
    let mut silent = Vec::new();
    for path in subcommands(&[]) {
        let refs: Vec<&str> = path.iter().map(String::as_str).collect();
        let page = help(&refs);
        let flags = flags(&page);
        for f in &flags {
            if f.meaning.is_empty() {
                silent.push(format!("{}: {}", path.join(" "), f.usage));
            }
        }
        // A subcommand with subcommands of its own gets their tables instead.
        if section(&page, "Commands:").is_empty() {
            tables.push((path.join(" "), table(&flags)));
        }
    }
    assert!(silent.is_empty(), "flags whose --help says nothing: {silent:?}");

    let guide = std::fs::read_to_string(root.join("docs/GUIDE.md")).unwrap();
    let markers: Vec<&str> =
        guide.lines().filter_map(|l| l.strip_prefix("<!-- flags: ").and_then(|l| l.strip_suffix(" -->"))).collect();
    let missing: Vec<&str> = tables.iter().map(|(n, _)| n.as_str()).filter(|n| !markers.contains(n)).collect();
    let unknown: Vec<&&str> = markers.iter().filter(|m| !tables.iter().any(|(n, _)| n == *m)).collect();
    assert!(missing.is_empty(), "docs/GUIDE.md has no flag table for {missing:?}");
    assert!(unknown.is_empty(), "docs/GUIDE.md has flag tables for no subcommand: {unknown:?}");

    let expected = regenerated(&guide, &tables);
    if expected != guide {
        let at = Path::new(env!("CARGO_TARGET_TMPDIR")).join("GUIDE.md");
        std::fs::write(&at, &expected).unwrap();
        let first = guide.lines().zip(expected.lines()).position(|(a, b)| a != b);
        panic!(
            "docs/GUIDE.md's flag tables differ from --help (first at line {}); the regenerated guide is {}: cp {} docs/GUIDE.md",
            first.map_or(0, |i| i + 1),
            at.display(),
            at.display()
        );
    }
}

#[test]
fn help_pages_parse_into_flags() {
    // The parser the guide relies on, on a page of each shape.
    let long = "Options:\n      --k <K>\n          The filter's k: keep matches\n          within μ ± kσ\n          \n          [default: 1]\n\n      --method <METHOD>\n          Motion estimator\n\n          Possible values:\n          - dense:   Dense direct\n            alignment\n          - matches: Tracked corner matches\n          \n          [default: dense]\n\n  -h, --help\n          Print help\n";
    let f = flags(long);
    assert_eq!(f.len(), 2);
    assert_eq!(f[0].usage, "--k <K>");
    assert_eq!(f[0].meaning, "The filter's k: keep matches within μ ± kσ");
    assert_eq!(f[0].default.as_deref(), Some("1"));
    assert_eq!(f[1].values, ["`dense` (Dense direct alignment)", "`matches` (Tracked corner matches)"]);
    assert_eq!(f[1].default.as_deref(), Some("dense"));
    let short = "Options:\n      --plane <P>    Which plane [default: fit] [possible values: rig, fit]\n      --threads <N>  Workers [default: 0]\n";
    let f = flags(short);
    assert_eq!(f.len(), 1);
    assert_eq!(f[0].meaning, "Which plane");
    assert_eq!(f[0].values, ["`rig`", "`fit`"]);
    assert!(table(&f).contains("| `--plane <P>` | `fit` | Which plane. One of: `rig`, `fit`. |"));
}
