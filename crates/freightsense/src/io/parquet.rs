//! Parquet output (`--out-parquet F`): a batch's JSON lines as one table
//! that DuckDB, Polars or Spark read without conversion. Each line is a row;
//! every scalar field is a column, a nested object's fields included under
//! dotted names (`plane.camera_height_m`); a list (a frame's boxes, tags,
//! detections) stays a list column of structs, which the engines unnest.
//!
//! The lines are spooled to a file beside the output while the batch runs,
//! so memory stays bounded however long the run; at the end the schema is
//! inferred over every line (a field missing or null in some lines is a
//! nullable column; integers and decimals in one field are decimals) and
//! the table written in row groups.

use crate::error::{Error, Result};
use serde_json::{Map, Value};
use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Rows decoded and written at a time.
const ROW_GROUP: usize = 1024;

/// A Parquet file being gathered: lines spooled, written at [`ParquetSpool::finish`].
pub struct ParquetSpool {
    path: PathBuf,
    spool_path: PathBuf,
    spool: BufWriter<std::fs::File>,
    rows: usize,
}

impl ParquetSpool {
    /// Starts `path` (its spool `path.spool` is made now, so a folder that
    /// cannot be written fails before any frame is measured).
    pub fn create(path: &Path) -> Result<ParquetSpool> {
        let spool_path = PathBuf::from(format!("{}.spool", path.display()));
        let file = std::fs::File::create(&spool_path).map_err(|e| Error::io(&spool_path, e))?;
        Ok(ParquetSpool { path: path.to_path_buf(), spool_path, spool: BufWriter::new(file), rows: 0 })
    }

    /// Adds one line (an object) as a row.
    pub fn push(&mut self, line: &Value) -> Result<()> {
        let text = serde_json::to_string(&flatten(line)).map_err(|e| Error::Invalid(format!("parquet row: {e}")))?;
        writeln!(self.spool, "{text}").map_err(|e| Error::io(&self.spool_path, e))?;
        self.rows += 1;
        Ok(())
    }

    /// Writes the table and removes the spool.
    pub fn finish(mut self) -> Result<()> {
        self.spool.flush().map_err(|e| Error::io(&self.spool_path, e))?;
        let written = self.write();
        let _ = std::fs::remove_file(&self.spool_path);
        written
    }

    fn rows(&self) -> Result<impl Iterator<Item = Result<Value>> + use<>> {
        let path = self.spool_path.clone();
        let file = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
        Ok(std::io::BufReader::new(file).lines().map(move |l| {
            let l = l.map_err(|e| Error::io(&path, e))?;
            serde_json::from_str(&l).map_err(|e| Error::format(&path, e.to_string()))
        }))
    }

    fn write(&self) -> Result<()> {
        use arrow_json::reader::{ReaderBuilder, infer_json_schema_from_iterator};
        let fail = |e: &dyn std::fmt::Display| Error::format(&self.path, format!("cannot write Parquet: {e}"));
        let mut schema = infer_json_schema_from_iterator(
            self.rows()?.map(|r| r.map_err(|e| arrow_schema::ArrowError::ExternalError(Box::new(e)))),
        )
        .map_err(|e| fail(&e))?;
        if schema.fields().is_empty() {
            // No line: a table of no row with the one column every line has.
            schema =
                arrow_schema::Schema::new(vec![arrow_schema::Field::new("frame", arrow_schema::DataType::Utf8, true)]);
        }
        let schema = Arc::new(schema);
        let file = std::fs::File::create(&self.path).map_err(|e| Error::io(&self.path, e))?;
        let props = parquet::file::properties::WriterProperties::builder()
            .set_compression(parquet::basic::Compression::SNAPPY)
            .set_max_row_group_row_count(Some(64 * ROW_GROUP))
            .build();
        let mut writer =
            parquet::arrow::ArrowWriter::try_new(file, schema.clone(), Some(props)).map_err(|e| fail(&e))?;
        let mut decoder = ReaderBuilder::new(schema).build_decoder().map_err(|e| fail(&e))?;
        let mut rows = self.rows()?;
        loop {
            let chunk: Vec<Value> = rows.by_ref().take(ROW_GROUP).collect::<Result<_>>()?;
            if chunk.is_empty() {
                break;
            }
            decoder.serialize(&chunk).map_err(|e| fail(&e))?;
            if let Some(batch) = decoder.flush().map_err(|e| fail(&e))? {
                writer.write(&batch).map_err(|e| fail(&e))?;
            }
        }
        writer.close().map_err(|e| fail(&e))?;
        Ok(())
    }
}

/// `v` with its nested objects' fields lifted to dotted top-level names
/// (lists and what is inside them left as they are).
pub fn flatten(v: &Value) -> Value {
    fn into(out: &mut Map<String, Value>, prefix: &str, v: &Map<String, Value>) {
        for (k, x) in v {
            let name = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match x {
                Value::Object(o) if !o.is_empty() => into(out, &name, o),
                other => {
                    out.insert(name, other.clone());
                }
            }
        }
    }
    match v {
        Value::Object(o) => {
            let mut out = Map::new();
            into(&mut out, "", o);
            Value::Object(out)
        }
        other => other.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn nested_objects_become_dotted_columns_lists_stay() {
        let v = json!({"frame": "1", "plane": {"fit": {"inliers": 3}, "height_m": 1.5}, "boxes": [{"a": {"b": 1}}]});
        assert_eq!(
            flatten(&v),
            json!({"frame": "1", "plane.fit.inliers": 3, "plane.height_m": 1.5, "boxes": [{"a": {"b": 1}}]})
        );
    }

    #[test]
    fn lines_of_different_fields_are_one_table_read_back_as_written() {
        use arrow_array::Array;
        use arrow_array::cast::AsArray;
        use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let mut spool = ParquetSpool::create(&path).unwrap();
        for k in 0..3000u64 {
            let line = if k == 7 {
                json!({"frame": k.to_string(), "timestamp_ns": k, "error": {"kind": "format", "message": "bad"}})
            } else {
                json!({"frame": k.to_string(), "timestamp_ns": k, "plane": {"height_m": k as f64 * 0.5},
                       "boxes": [{"yaw_deg": 1.25, "size_m": [0.1, 0.2, 0.3]}]})
            };
            spool.push(&line).unwrap();
        }
        spool.finish().unwrap();
        assert!(!dir.path().join("t.parquet.spool").exists());
        let reader =
            ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap()).unwrap().build().unwrap();
        let batches: Vec<_> = reader.map(|b| b.unwrap()).collect();
        assert_eq!(batches.iter().map(|b| b.num_rows()).sum::<usize>(), 3000);
        let b = &batches[0];
        let names: Vec<String> = b.schema().fields().iter().map(|f| f.name().clone()).collect();
        for n in ["frame", "timestamp_ns", "plane.height_m", "boxes", "error.kind", "error.message"] {
            assert!(names.iter().any(|x| x == n), "{names:?}");
        }
        let h = b.column_by_name("plane.height_m").unwrap().as_primitive::<arrow_array::types::Float64Type>();
        assert_eq!(h.value(9), 4.5);
        assert!(h.is_null(7));
        let t = b.column_by_name("timestamp_ns").unwrap().as_primitive::<arrow_array::types::Int64Type>();
        assert_eq!(t.value(2999 % b.num_rows()), (2999 % b.num_rows()) as i64);
    }
}
