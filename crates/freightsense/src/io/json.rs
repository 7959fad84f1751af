//! JSON in and out: the contract's `schema` field, and upstream JSON read
//! from a file or from stdin (`-`).

use crate::error::{Error, Result};
use serde_json::Value;
use std::io::Read;
use std::path::Path;

/// The schema name of a subcommand's output, `freightsense.<sub>.v1`.
pub fn schema(subcommand: &str) -> String {
    format!("freightsense.{subcommand}.v1")
}

/// The JSON value of one of this crate's output types. Their `Serialize` is
/// derived over numbers, strings, arrays and string-keyed maps, which
/// `serde_json` always serialises (a non-finite number becomes `null`): the
/// one place that invariant is relied on.
pub fn value_of<T: serde::Serialize + ?Sized>(v: &T) -> Value {
    serde_json::to_value(v).expect("derived Serialize over plain fields")
}

/// [`value_of`] as pretty text with a final newline, for files people read.
pub fn pretty<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string_pretty(&value_of(v)).expect("a Value always serialises") + "\n"
}

/// How a path argument is named in messages: `-` is `<stdin>`.
pub fn shown(path: &Path) -> &Path {
    if path == Path::new("-") { Path::new("<stdin>") } else { path }
}

/// The whole text of a file, or of stdin when `path` is `-`.
pub fn read_text(path: &Path) -> Result<String> {
    if path == Path::new("-") {
        let mut s = String::new();
        std::io::stdin().read_to_string(&mut s).map_err(|e| Error::io(Path::new("<stdin>"), e))?;
        Ok(s)
    } else {
        std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
    }
}

/// The first JSON value of a file or of stdin (`-`): a single result.
pub fn read_first(path: &Path) -> Result<Value> {
    read_values(path)?.into_iter().next().ok_or_else(|| Error::format(shown(path), "holds no JSON value"))
}

/// Reads every JSON value in a file or in stdin when `path` is `-`: one
/// object, or JSON Lines (never none: an empty input is an error).
pub fn read_values(path: &Path) -> Result<Vec<Value>> {
    let text = read_text(path)?;
    let shown = shown(path);
    let values: std::result::Result<Vec<Value>, _> = serde_json::Deserializer::from_str(&text).into_iter().collect();
    let values = values.map_err(|e| Error::format(shown, format!("not JSON: {e}")))?;
    if values.is_empty() {
        return Err(Error::format(shown, "holds no JSON value"));
    }
    Ok(values)
}

/// Refuses an upstream object of another schema, naming both.
pub fn expect_schema(value: &Value, want: &str, path: &Path) -> Result<()> {
    match value.get("schema").and_then(Value::as_str) {
        Some(s) if s == want => Ok(()),
        Some(s) => Err(Error::format(path, format!("expected schema `{want}`, got `{s}`"))),
        None => Err(Error::format(path, format!("expected schema `{want}`, got an object without `schema`"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_lines_and_schema_check() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.jsonl");
        std::fs::write(&p, "{\"schema\":\"freightsense.cloud-obb.v1\"}\n{\"schema\":\"x\"}\n").unwrap();
        let v = read_values(&p).unwrap();
        assert_eq!(v.len(), 2);
        expect_schema(&v[0], &schema("cloud-obb"), &p).unwrap();
        let err = expect_schema(&v[1], &schema("cloud-obb"), &p).unwrap_err().to_string();
        assert!(err.contains("expected schema `freightsense.cloud-obb.v1`, got `x`"), "{err}");
    }
}
