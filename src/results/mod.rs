//! Writing result tables as Parquet (arrow + parquet crates): zstd, dictionary-encoded strings,
//! an explicit schema, key-value provenance metadata, and atomic replacement (temp file in the
//! same directory, fsync, rename, fsync of the directory) so a crash never leaves a truncated
//! file. Two [`Layout`]s: a run's own tables, and the smaller published copies. Only this module
//! writes result files.

pub mod trajectory;

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::types::Int32Type;
use arrow_array::{
    Array, ArrayRef, BooleanArray, DictionaryArray, Float64Array, RecordBatch, StringArray,
    UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_writer::ArrowWriterOptions;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;

#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    #[error("{file}: {action}: {source}")]
    Io {
        file: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{file}: writing Parquet: {source}")]
    Parquet {
        file: PathBuf,
        source: parquet::errors::ParquetError,
    },
    #[error("building the {table} table: {source}")]
    Arrow {
        table: String,
        source: arrow_schema::ArrowError,
    },
}

/// Builds a record batch column by column, each with an explicit type (and unit in its name).
#[derive(Default)]
pub struct Columns {
    fields: Vec<Field>,
    arrays: Vec<ArrayRef>,
}

impl Columns {
    pub fn new() -> Columns {
        Columns::default()
    }

    fn push(mut self, name: &str, array: ArrayRef) -> Columns {
        self.fields
            .push(Field::new(name, array.data_type().clone(), false));
        self.arrays.push(array);
        self
    }

    pub fn f64(self, name: &str, values: impl IntoIterator<Item = f64>) -> Columns {
        self.push(name, Arc::new(Float64Array::from_iter_values(values)))
    }

    pub fn u32(self, name: &str, values: impl IntoIterator<Item = u32>) -> Columns {
        self.push(name, Arc::new(UInt32Array::from_iter_values(values)))
    }

    pub fn u64(self, name: &str, values: impl IntoIterator<Item = u64>) -> Columns {
        self.push(name, Arc::new(UInt64Array::from_iter_values(values)))
    }

    /// Appends every column of `batch` (same row count), e.g. to prefix a table with keys.
    pub fn columns_of(mut self, batch: &RecordBatch) -> Columns {
        for (field, array) in batch.schema().fields().iter().zip(batch.columns()) {
            self.fields.push(field.as_ref().clone());
            self.arrays.push(array.clone());
        }
        self
    }

    pub fn bool(self, name: &str, values: impl IntoIterator<Item = bool>) -> Columns {
        let values: Vec<bool> = values.into_iter().collect();
        self.push(name, Arc::new(BooleanArray::from(values)))
    }

    /// A dictionary-encoded string column (few distinct values, e.g. modes or section ids).
    pub fn dict<'a>(self, name: &str, values: impl IntoIterator<Item = &'a str>) -> Columns {
        let array: DictionaryArray<Int32Type> = values.into_iter().collect();
        self.push(name, Arc::new(array))
    }

    /// A plain string column.
    pub fn string<'a>(self, name: &str, values: impl IntoIterator<Item = &'a str>) -> Columns {
        let values: Vec<&str> = values.into_iter().collect();
        self.push(name, Arc::new(StringArray::from(values)))
    }

    pub fn into_batch(self, table: &str) -> Result<RecordBatch, ResultsError> {
        RecordBatch::try_new(Arc::new(Schema::new(self.fields)), self.arrays).map_err(|source| {
            ResultsError::Arrow {
                table: table.to_string(),
                source,
            }
        })
    }
}

/// A string column's values, plain or dictionary-encoded (how the tables write low-cardinality
/// columns); `None` for another type. Nulls read as "".
pub fn strings(column: &dyn Array) -> Option<Vec<String>> {
    if let Some(plain) = column.as_any().downcast_ref::<StringArray>() {
        return Some(
            plain
                .iter()
                .map(|v| v.unwrap_or_default().to_string())
                .collect(),
        );
    }
    let dict = column
        .as_any()
        .downcast_ref::<DictionaryArray<Int32Type>>()?;
    let values = dict.values().as_any().downcast_ref::<StringArray>()?;
    Some(
        dict.keys()
            .iter()
            .map(|k| k.map_or_else(String::new, |k| values.value(k as usize).to_string()))
            .collect(),
    )
}

/// How a table's file is laid out; either way a reader gets the same columns and values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// A run's own tables: column statistics and page indexes (for query engines that skip row
    /// groups) and the embedded Arrow schema (readers get dictionary strings back as such).
    Working,
    /// Published copies (`pipeline::publish`), committed for visitors: no statistics, page
    /// indexes or Arrow schema (in a cell's small files these footers were about a third of the
    /// bytes; strings read back as plain strings), floats byte-stream-split before zstd.
    Published,
}

/// Writes `batch` to `path` atomically, with `metadata` as the file's key-value metadata.
pub fn write_parquet_atomic(
    path: &Path,
    batch: &RecordBatch,
    metadata: &[(String, String)],
) -> Result<(), ResultsError> {
    write_parquet_atomic_as(path, batch, metadata, Layout::Working)
}

/// [`write_parquet_atomic`] in the given [`Layout`].
pub fn write_parquet_atomic_as(
    path: &Path,
    batch: &RecordBatch,
    metadata: &[(String, String)],
    layout: Layout,
) -> Result<(), ResultsError> {
    write_atomic(path, |tmp| write_to(tmp, batch, metadata, layout))
}

/// Writes `text` to `path` atomically (state files next to result tables).
pub fn write_text_atomic(path: &Path, text: &str) -> Result<(), ResultsError> {
    write_bytes_atomic(path, text.as_bytes())
}

/// Writes `bytes` to `path` atomically (saved models: `nn::checkpoint`'s safetensors bytes).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), ResultsError> {
    write_atomic(path, |tmp| {
        let io = |action| {
            let file = tmp.to_path_buf();
            move |source| ResultsError::Io {
                file,
                action,
                source,
            }
        };
        let mut file = File::create(tmp).map_err(io("creating a temporary file"))?;
        file.write_all(bytes).map_err(io("writing"))?;
        file.sync_all().map_err(io("syncing"))
    })
}

/// Temporary file in the same directory, `write` fills it (and syncs it), rename into place,
/// sync the directory; the temporary file is removed on failure.
fn write_atomic(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), ResultsError>,
) -> Result<(), ResultsError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let io = |action: &'static str| {
        let file = path.to_path_buf();
        move |source| ResultsError::Io {
            file,
            action,
            source,
        }
    };
    fs::create_dir_all(dir).map_err(io("creating its directory"))?;
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out.parquet".into());
    let tmp = dir.join(format!(".{file_name}{TMP_MARKER}{}", std::process::id()));
    let result = write(&tmp).and_then(|()| {
        fs::rename(&tmp, path).map_err(io("renaming the finished file into place"))?;
        // Make the rename itself durable.
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io("syncing its directory"))
    });
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Marks the temporary files of [`write_parquet_atomic`] / [`write_text_atomic`]; a process
/// killed mid-write leaves one behind, which [`remove_temporaries`] clears.
const TMP_MARKER: &str = ".tmp-";

/// Removes temporary files a killed writer left in `dir` (only ours: hidden, with the marker).
pub fn remove_temporaries(dir: &Path) -> Result<(), ResultsError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(ResultsError::Io {
                file: dir.to_path_buf(),
                action: "listing",
                source,
            })
        }
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(TMP_MARKER) {
            fs::remove_file(entry.path()).map_err(|source| ResultsError::Io {
                file: entry.path(),
                action: "removing a leftover temporary file",
                source,
            })?;
        }
    }
    Ok(())
}

fn write_to(
    tmp: &Path,
    batch: &RecordBatch,
    metadata: &[(String, String)],
    layout: Layout,
) -> Result<(), ResultsError> {
    let parquet_err = |source| ResultsError::Parquet {
        file: tmp.to_path_buf(),
        source,
    };
    let file = File::create(tmp).map_err(|source| ResultsError::Io {
        file: tmp.to_path_buf(),
        action: "creating a temporary file",
        source,
    })?;
    let mut props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("3 is a valid zstd level"),
        ))
        .set_dictionary_enabled(true)
        .set_key_value_metadata(Some(
            metadata
                .iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
                .collect(),
        ));
    if layout == Layout::Published {
        props = props
            .set_statistics_enabled(EnabledStatistics::None)
            .set_offset_index_disabled(true);
        // Measurements rarely repeat: a dictionary does not pay, splitting the bytes of each
        // value into streams (exponents together) lets zstd find the regularity.
        for field in batch.schema().fields() {
            if matches!(field.data_type(), DataType::Float64 | DataType::Float32) {
                let column = ColumnPath::from(field.name().as_str());
                props = props
                    .set_column_dictionary_enabled(column.clone(), false)
                    .set_column_encoding(column, Encoding::BYTE_STREAM_SPLIT);
            }
        }
    }
    let options = ArrowWriterOptions::new()
        .with_properties(props.build())
        .with_skip_arrow_metadata(layout == Layout::Published);
    let mut writer =
        ArrowWriter::try_new_with_options(file, batch.schema(), options).map_err(parquet_err)?;
    writer.write(batch).map_err(parquet_err)?;
    let file = writer.into_inner().map_err(parquet_err)?;
    file.sync_all().map_err(|source| ResultsError::Io {
        file: tmp.to_path_buf(),
        action: "syncing",
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::file::reader::{FileReader, SerializedFileReader};

    #[test]
    fn writes_a_readable_file_with_metadata_and_no_leftovers() {
        let dir = std::env::temp_dir().join(format!("ssa-drl-results-{}", std::process::id()));
        let path = dir.join("t.parquet");
        let batch = Columns::new()
            .u32("step", [0, 1, 2])
            .f64("speed_mps", [0.0, 1.5, 3.0])
            .dict("mode", ["traction", "traction", "coasting"])
            .bool("overspeed", [false, false, true])
            .into_batch("t")
            .unwrap();
        write_parquet_atomic(&path, &batch, &[("section".into(), "up-1".into())]).unwrap();
        let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
        let meta = reader.metadata().file_metadata();
        assert_eq!(meta.num_rows(), 3);
        let kv = meta.key_value_metadata().unwrap();
        assert!(kv
            .iter()
            .any(|k| k.key == "section" && k.value.as_deref() == Some("up-1")));
        let leftovers: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
        fs::remove_dir_all(&dir).unwrap();
    }
}
