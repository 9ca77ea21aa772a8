//! Parquet tables of fixed-shape columns, written with the parquet crate's column writers.
//!
//! Every column is required and holds, per row, either one value or a fixed-shape nested list
//! of values (`observation.state` is a list of 30 floats, an image's per-channel statistic a
//! list of 3 lists of 1 list of 1 double). Lists use parquet's three-level `LIST` layout, so
//! pyarrow reads them as `list<element>` (which LeRobot's loader casts to its fixed-size
//! lists). One row group is written per call of [`TableWriter::write`], for example one per
//! episode.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use parquet::basic::{Compression, LogicalType, Repetition, Type as PhysicalType};
use parquet::column::writer::ColumnWriter;
use parquet::data_type::ByteArray;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};

use crate::ExportError;

/// The values of one column over some rows, flattened row by row.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// 32-bit floats.
    F32(Vec<f32>),
    /// 64-bit floats.
    F64(Vec<f64>),
    /// 64-bit integers.
    I64(Vec<i64>),
    /// Booleans.
    Bool(Vec<bool>),
    /// UTF-8 strings.
    Str(Vec<String>),
}

impl Values {
    fn len(&self) -> usize {
        match self {
            Values::F32(v) => v.len(),
            Values::F64(v) => v.len(),
            Values::I64(v) => v.len(),
            Values::Bool(v) => v.len(),
            Values::Str(v) => v.len(),
        }
    }

    fn physical(&self) -> (PhysicalType, Option<LogicalType>) {
        match self {
            Values::F32(_) => (PhysicalType::FLOAT, None),
            Values::F64(_) => (PhysicalType::DOUBLE, None),
            Values::I64(_) => (PhysicalType::INT64, None),
            Values::Bool(_) => (PhysicalType::BOOLEAN, None),
            Values::Str(_) => (PhysicalType::BYTE_ARRAY, Some(LogicalType::String)),
        }
    }
}

/// One column: its name, the shape of each row's value (empty for a scalar) and the values.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// The column's name (may hold dots and slashes: `stats/action/mean`).
    pub name: String,
    /// Each row's nested-list shape; `[]` for one value per row.
    pub shape: Vec<usize>,
    /// The values, row after row.
    pub values: Values,
}

impl Column {
    /// A column of one value per row.
    pub fn scalar(name: &str, values: Values) -> Self {
        Column {
            name: name.to_string(),
            shape: Vec::new(),
            values,
        }
    }

    /// A column of a nested list of `shape` per row.
    pub fn list(name: &str, shape: &[usize], values: Values) -> Self {
        Column {
            name: name.to_string(),
            shape: shape.to_vec(),
            values,
        }
    }

    fn per_row(&self) -> usize {
        self.shape.iter().product()
    }

    /// The schema field: the leaf, wrapped in one `LIST` group per dimension.
    fn field(&self) -> Result<TypePtr, parquet::errors::ParquetError> {
        let (physical, logical) = self.values.physical();
        let leaf_name = if self.shape.is_empty() {
            self.name.as_str()
        } else {
            "element"
        };
        let mut field = Arc::new(
            Type::primitive_type_builder(leaf_name, physical)
                .with_repetition(Repetition::REQUIRED)
                .with_logical_type(logical)
                .build()?,
        );
        for depth in (0..self.shape.len()).rev() {
            let repeated = Type::group_type_builder("list")
                .with_repetition(Repetition::REPEATED)
                .with_fields(vec![field])
                .build()?;
            let name = if depth == 0 {
                self.name.as_str()
            } else {
                "element"
            };
            field = Arc::new(
                Type::group_type_builder(name)
                    .with_repetition(Repetition::REQUIRED)
                    .with_logical_type(Some(LogicalType::List))
                    .with_fields(vec![Arc::new(repeated)])
                    .build()?,
            );
        }
        Ok(field)
    }

    /// The repetition levels of one row's values: 0 starts a row, level `j` a new element of
    /// the `j`-th list.
    fn repetition_levels(&self, rows: usize) -> Vec<i16> {
        let per_row = self.per_row();
        let mut levels = Vec::with_capacity(rows * per_row);
        for _ in 0..rows {
            for k in 0..per_row {
                if k == 0 {
                    levels.push(0);
                    continue;
                }
                // The outermost dimension whose index changes at flat index k.
                let mut stride = per_row;
                let mut level = 0;
                for (j, &dim) in self.shape.iter().enumerate() {
                    stride /= dim.max(1);
                    if k.is_multiple_of(stride) && !(k / stride).is_multiple_of(dim.max(1)) {
                        level = j + 1;
                        break;
                    }
                }
                levels.push(level as i16);
            }
        }
        levels
    }
}

/// A parquet file being written: its columns are fixed by the first [`TableWriter::write`].
pub struct TableWriter {
    writer: SerializedFileWriter<BufWriter<File>>,
    names: Vec<String>,
    path: std::path::PathBuf,
}

impl TableWriter {
    /// Creates `path` for a table of `schema_of`'s columns (names and shapes; the values are not
    /// written), with `metadata` as the file's key-value metadata (pandas' index, say).
    pub fn create(
        path: &Path,
        schema_of: &[Column],
        metadata: Vec<(String, String)>,
    ) -> Result<Self, ExportError> {
        let bad = |e: parquet::errors::ParquetError| ExportError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let fields = schema_of
            .iter()
            .map(Column::field)
            .collect::<Result<Vec<_>, _>>()
            .map_err(bad)?;
        let schema = Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .map_err(bad)?;
        let metadata = (!metadata.is_empty()).then(|| {
            metadata
                .into_iter()
                .map(|(k, v)| KeyValue::new(k, v))
                .collect()
        });
        let properties = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_key_value_metadata(metadata)
            .build();
        let file = File::create(path).map_err(|e| ExportError::io(path, e))?;
        let writer =
            SerializedFileWriter::new(BufWriter::new(file), Arc::new(schema), Arc::new(properties))
                .map_err(bad)?;
        Ok(TableWriter {
            writer,
            names: schema_of.iter().map(|c| c.name.clone()).collect(),
            path: path.to_path_buf(),
        })
    }

    /// Writes `rows` rows of `columns` (in the order the table was created with) as one row
    /// group.
    pub fn write(&mut self, rows: usize, columns: &[Column]) -> Result<(), ExportError> {
        let names: Vec<&String> = columns.iter().map(|c| &c.name).collect();
        if names != self.names.iter().collect::<Vec<_>>() {
            return Err(self.error(format!(
                "columns {names:?} do not match the table's {:?}",
                self.names
            )));
        }
        for c in columns {
            if c.values.len() != rows * c.per_row() {
                return Err(self.error(format!(
                    "column `{}` holds {} values for {rows} rows of shape {:?}",
                    c.name,
                    c.values.len(),
                    c.shape
                )));
            }
        }
        let path = self.path.clone();
        let bad = move |e: parquet::errors::ParquetError| ExportError::Write {
            path: path.clone(),
            message: e.to_string(),
        };
        let mut group = self.writer.next_row_group().map_err(&bad)?;
        for column in columns {
            let Some(mut writer) = group.next_column().map_err(&bad)? else {
                break;
            };
            let depth = column.shape.len() as i16;
            let def = (depth > 0).then(|| vec![depth; column.values.len()]);
            let rep = (depth > 0).then(|| column.repetition_levels(rows));
            let (def, rep) = (def.as_deref(), rep.as_deref());
            match (writer.untyped(), &column.values) {
                (ColumnWriter::FloatColumnWriter(w), Values::F32(v)) => {
                    w.write_batch(v, def, rep).map_err(&bad)?;
                }
                (ColumnWriter::DoubleColumnWriter(w), Values::F64(v)) => {
                    w.write_batch(v, def, rep).map_err(&bad)?;
                }
                (ColumnWriter::Int64ColumnWriter(w), Values::I64(v)) => {
                    w.write_batch(v, def, rep).map_err(&bad)?;
                }
                (ColumnWriter::BoolColumnWriter(w), Values::Bool(v)) => {
                    w.write_batch(v, def, rep).map_err(&bad)?;
                }
                (ColumnWriter::ByteArrayColumnWriter(w), Values::Str(v)) => {
                    let bytes: Vec<ByteArray> =
                        v.iter().map(|s| ByteArray::from(s.as_str())).collect();
                    w.write_batch(&bytes, def, rep).map_err(&bad)?;
                }
                _ => {
                    return Err(ExportError::Write {
                        path: self.path.clone(),
                        message: format!("column `{}` changed its type", column.name),
                    });
                }
            }
            writer.close().map_err(&bad)?;
        }
        group.close().map_err(&bad)?;
        Ok(())
    }

    /// Finishes the file (its footer) and flushes it to disk.
    pub fn finish(self) -> Result<(), ExportError> {
        let path = self.path.clone();
        let file = self
            .writer
            .into_inner()
            .map_err(|e| ExportError::Write {
                path: path.clone(),
                message: e.to_string(),
            })?
            .into_inner()
            .map_err(|e| ExportError::io(&path, e.into_error()))?;
        file.sync_all().map_err(|e| ExportError::io(&path, e))
    }

    fn error(&self, message: String) -> ExportError {
        ExportError::Write {
            path: self.path.clone(),
            message,
        }
    }
}

/// Writes a whole table of `rows` rows in one row group.
pub fn write_table(
    path: &Path,
    rows: usize,
    columns: &[Column],
    metadata: Vec<(String, String)>,
) -> Result<(), ExportError> {
    let mut table = TableWriter::create(path, columns, metadata)?;
    table.write(rows, columns)?;
    table.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repetition_levels_mark_each_lists_new_elements() {
        let c = Column::list("x", &[3, 1, 1], Values::F64(vec![0.0; 6]));
        assert_eq!(c.repetition_levels(2), vec![0, 1, 1, 0, 1, 1]);
        let c = Column::list("x", &[2, 2], Values::F64(vec![0.0; 4]));
        assert_eq!(c.repetition_levels(1), vec![0, 2, 1, 2]);
        let c = Column::list("x", &[3], Values::F32(vec![0.0; 3]));
        assert_eq!(c.repetition_levels(1), vec![0, 1, 1]);
    }

    #[test]
    fn a_table_reads_back_with_its_rows_and_lists() {
        use parquet::file::reader::{FileReader, SerializedFileReader};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let columns = vec![
            Column::scalar("index", Values::I64(vec![0, 1])),
            Column::list(
                "observation.state",
                &[2],
                Values::F32(vec![1.0, 2.0, 3.0, 4.0]),
            ),
            Column::scalar("phase", Values::Str(vec!["fail".into(), "recover".into()])),
        ];
        write_table(&path, 2, &columns, vec![]).unwrap();
        let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
        assert_eq!(reader.metadata().file_metadata().num_rows(), 2);
        let rows: Vec<String> = reader
            .get_row_iter(None)
            .unwrap()
            .map(|r| r.unwrap().to_string())
            .collect();
        assert_eq!(
            rows,
            vec![
                r#"{index: 0, observation.state: [1.0, 2.0], phase: "fail"}"#,
                r#"{index: 1, observation.state: [3.0, 4.0], phase: "recover"}"#
            ]
        );
    }
}
