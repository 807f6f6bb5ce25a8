//! Small helpers over `arrow`/`parquet`: build columns, write one file, read a table back and
//! pull typed rows out of columns whatever numeric list type the writer chose.

use super::{InteropError, Result};
use arrow_array::builder::{BinaryBuilder, StringBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub(crate) fn pq_err(path: &Path) -> impl Fn(String) -> InteropError + '_ {
    move |message| InteropError::Parquet {
        path: path.to_path_buf(),
        message,
    }
}

pub(crate) fn layout(path: &Path, message: impl Into<String>) -> InteropError {
    InteropError::Layout {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Named columns of one table, in order.
#[derive(Default)]
pub(crate) struct Columns {
    fields: Vec<Field>,
    arrays: Vec<ArrayRef>,
}

impl Columns {
    pub(crate) fn push(&mut self, name: &str, array: ArrayRef) {
        self.fields.push(Field::new(
            name,
            array.data_type().clone(),
            array.null_count() > 0 || matches!(array.data_type(), DataType::Struct(_)),
        ));
        self.arrays.push(array);
    }
    pub(crate) fn i64(&mut self, name: &str, v: impl IntoIterator<Item = i64>) {
        self.push(name, Arc::new(Int64Array::from_iter_values(v)));
    }
    pub(crate) fn f32(&mut self, name: &str, v: impl IntoIterator<Item = f32>) {
        self.push(name, Arc::new(Float32Array::from_iter_values(v)));
    }
    pub(crate) fn f64(&mut self, name: &str, v: impl IntoIterator<Item = f64>) {
        self.push(name, Arc::new(Float64Array::from_iter_values(v)));
    }
    pub(crate) fn str<S: AsRef<str>>(&mut self, name: &str, v: impl IntoIterator<Item = S>) {
        let mut b = StringBuilder::new();
        for s in v {
            b.append_value(s.as_ref());
        }
        self.push(name, Arc::new(b.finish()));
    }
    pub(crate) fn binary<B: AsRef<[u8]>>(&mut self, name: &str, v: impl IntoIterator<Item = B>) {
        let mut b = BinaryBuilder::new();
        for s in v {
            b.append_value(s.as_ref());
        }
        self.push(name, Arc::new(b.finish()));
    }
    /// A fixed-size list column (`n` values per row, item field `item` as pyarrow names it).
    pub(crate) fn fixed_f32(&mut self, name: &str, n: usize, flat: Vec<f32>) {
        let item = Arc::new(Field::new("item", DataType::Float32, true));
        let a = FixedSizeListArray::new(item, n as i32, Arc::new(Float32Array::from(flat)), None);
        self.push(name, Arc::new(a));
    }
    pub(crate) fn fixed_f64(&mut self, name: &str, n: usize, flat: Vec<f64>) {
        let item = Arc::new(Field::new("item", DataType::Float64, true));
        let a = FixedSizeListArray::new(item, n as i32, Arc::new(Float64Array::from(flat)), None);
        self.push(name, Arc::new(a));
    }
    /// A list-of-strings column (LeRobot's `tasks` per episode).
    pub(crate) fn str_list(&mut self, name: &str, v: &[Vec<String>]) {
        let mut b = arrow_array::builder::ListBuilder::new(StringBuilder::new());
        for row in v {
            for s in row {
                b.values().append_value(s);
            }
            b.append(true);
        }
        self.push(name, Arc::new(b.finish()));
    }
    /// A Hugging Face `Image()` column: struct `{bytes: binary, path: string}`; `None` = null.
    pub(crate) fn image(&mut self, name: &str, v: &[Option<Vec<u8>>]) {
        let mut bytes = BinaryBuilder::new();
        let mut path = StringBuilder::new();
        for x in v {
            match x {
                Some(b) => bytes.append_value(b),
                None => bytes.append_null(),
            }
            path.append_null();
        }
        let fields = Fields::from(vec![
            Field::new("bytes", DataType::Binary, true),
            Field::new("path", DataType::Utf8, true),
        ]);
        let valid: Vec<bool> = v.iter().map(|x| x.is_some()).collect();
        let nulls = valid
            .iter()
            .any(|x| !x)
            .then(|| arrow_buffer::NullBuffer::from(valid));
        let a = StructArray::new(
            fields,
            vec![Arc::new(bytes.finish()), Arc::new(path.finish())],
            nulls,
        );
        self.push(name, Arc::new(a));
    }

    /// Write as one parquet file (snappy), with optional schema metadata.
    pub(crate) fn write(self, path: &Path, metadata: HashMap<String, String>) -> Result<()> {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(super::io_err(d))?;
        }
        let schema = Arc::new(Schema::new_with_metadata(self.fields, metadata));
        let e = pq_err(path);
        let batch =
            RecordBatch::try_new(schema.clone(), self.arrays).map_err(|x| e(x.to_string()))?;
        let file = std::fs::File::create(path).map_err(super::io_err(path))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .build();
        let mut w =
            ArrowWriter::try_new(file, schema, Some(props)).map_err(|x| e(x.to_string()))?;
        w.write(&batch).map_err(|x| e(x.to_string()))?;
        w.close().map_err(|x| e(x.to_string()))?;
        Ok(())
    }
}

/// A table read back: all record batches of one or more files, concatenated per column.
pub(crate) struct Table {
    pub(crate) path: PathBuf,
    pub(crate) batches: Vec<RecordBatch>,
    pub(crate) rows: usize,
}

impl Table {
    /// Read one parquet file.
    pub(crate) fn read(path: &Path) -> Result<Table> {
        let e = pq_err(path);
        let file = std::fs::File::open(path).map_err(super::io_err(path))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|x| e(x.to_string()))?
            .with_batch_size(8192)
            .build()
            .map_err(|x| e(x.to_string()))?;
        let mut batches = vec![];
        for b in reader {
            batches.push(b.map_err(|x| e(x.to_string()))?);
        }
        let rows = batches.iter().map(|b| b.num_rows()).sum();
        Ok(Table {
            path: path.to_path_buf(),
            batches,
            rows,
        })
    }

    /// Read every `chunk-*/file-*.parquet` under `dir`, in path order.
    pub(crate) fn read_dir(dir: &Path) -> Result<Table> {
        let mut files = vec![];
        let chunks = std::fs::read_dir(dir).map_err(super::io_err(dir))?;
        for c in chunks {
            let c = c.map_err(super::io_err(dir))?.path();
            if !c.is_dir() {
                continue;
            }
            for f in std::fs::read_dir(&c).map_err(super::io_err(&c))? {
                let f = f.map_err(super::io_err(&c))?.path();
                if f.extension().is_some_and(|x| x == "parquet") {
                    files.push(f);
                }
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(layout(dir, "no chunk-*/file-*.parquet files"));
        }
        // Errors in the values name the file they came from: the file itself when the dir
        // holds one (hire's exports do), else the dir.
        let mut out = Table {
            path: match files.as_slice() {
                [one] => one.clone(),
                _ => dir.to_path_buf(),
            },
            batches: vec![],
            rows: 0,
        };
        for f in files {
            let t = Table::read(&f)?;
            out.rows += t.rows;
            out.batches.extend(t.batches);
        }
        Ok(out)
    }

    pub(crate) fn has(&self, name: &str) -> bool {
        self.batches
            .first()
            .is_some_and(|b| b.schema().column_with_name(name).is_some())
    }

    fn columns(&self, name: &str) -> Result<Vec<&ArrayRef>> {
        self.batches
            .iter()
            .map(|b| {
                b.column_by_name(name)
                    .ok_or_else(|| layout(&self.path, format!("no column `{name}`")))
            })
            .collect()
    }

    /// An integer column (int64 or int32).
    pub(crate) fn i64(&self, name: &str) -> Result<Vec<i64>> {
        let mut out = Vec::with_capacity(self.rows);
        for a in self.columns(name)? {
            match a.data_type() {
                DataType::Int64 => {
                    out.extend(a.as_primitive::<Int64Type>().iter().map(|x| x.unwrap_or(0)))
                }
                DataType::Int32 => out.extend(
                    a.as_primitive::<Int32Type>()
                        .iter()
                        .map(|x| x.unwrap_or(0) as i64),
                ),
                t => {
                    return Err(layout(
                        &self.path,
                        format!("column `{name}` is {t}, expected an integer"),
                    ))
                }
            }
        }
        Ok(out)
    }

    /// Column `name` as arrow arrays of type `A` (`what` names the type in the error), each
    /// array's rows taken by `rows`.
    fn typed<A: 'static, T>(
        &self,
        name: &str,
        what: &str,
        rows: impl Fn(&A) -> Vec<T>,
    ) -> Result<Vec<T>> {
        let mut out = Vec::with_capacity(self.rows);
        for a in self.columns(name)? {
            let s = a.as_any().downcast_ref::<A>().ok_or_else(|| {
                layout(
                    &self.path,
                    format!("column `{name}` is {}, expected {what}", a.data_type()),
                )
            })?;
            out.extend(rows(s));
        }
        Ok(out)
    }

    /// A string column.
    pub(crate) fn str(&self, name: &str) -> Result<Vec<String>> {
        self.typed(name, "strings", |s: &StringArray| {
            s.iter()
                .map(|x| x.unwrap_or_default().to_string())
                .collect()
        })
    }

    /// A binary column (null = empty).
    pub(crate) fn binary(&self, name: &str) -> Result<Vec<Vec<u8>>> {
        self.typed(name, "binary", |s: &BinaryArray| {
            s.iter().map(|x| x.unwrap_or_default().to_vec()).collect()
        })
    }

    /// A numeric column, scalar or list (fixed or variable size, float32/float64/int), as one
    /// `f64` vector per row.
    pub(crate) fn f64_rows(&self, name: &str) -> Result<Vec<Vec<f64>>> {
        let mut out = Vec::with_capacity(self.rows);
        for a in self.columns(name)? {
            let bad = || {
                layout(
                    &self.path,
                    format!("column `{name}` is {}, expected numbers", a.data_type()),
                )
            };
            match a.data_type() {
                DataType::FixedSizeList(_, _) => {
                    let l = a.as_fixed_size_list();
                    for i in 0..l.len() {
                        out.push(flat_f64(l.value(i).as_ref()).ok_or_else(bad)?);
                    }
                }
                DataType::List(_) => {
                    let l = a.as_list::<i32>();
                    for i in 0..l.len() {
                        out.push(flat_f64(l.value(i).as_ref()).ok_or_else(bad)?);
                    }
                }
                DataType::LargeList(_) => {
                    let l = a.as_list::<i64>();
                    for i in 0..l.len() {
                        out.push(flat_f64(l.value(i).as_ref()).ok_or_else(bad)?);
                    }
                }
                _ => {
                    let v = flat_f64(a.as_ref()).ok_or_else(bad)?;
                    out.extend(v.into_iter().map(|x| vec![x]));
                }
            }
        }
        Ok(out)
    }

    /// An image column (`{bytes, path}` struct, or plain binary): the PNG/JPEG bytes per row.
    pub(crate) fn image_bytes(&self, name: &str) -> Result<Vec<Option<Vec<u8>>>> {
        let mut out = Vec::with_capacity(self.rows);
        for a in self.columns(name)? {
            match a.data_type() {
                DataType::Struct(_) => {
                    let s = a.as_struct();
                    let b = s
                        .column_by_name("bytes")
                        .and_then(|c| c.as_any().downcast_ref::<BinaryArray>())
                        .ok_or_else(|| {
                            layout(
                                &self.path,
                                format!("image column `{name}` has no binary `bytes` field"),
                            )
                        })?;
                    for i in 0..s.len() {
                        out.push((s.is_valid(i) && b.is_valid(i)).then(|| b.value(i).to_vec()));
                    }
                }
                DataType::Binary => {
                    let b = a.as_binary::<i32>();
                    out.extend(b.iter().map(|x| x.map(|y| y.to_vec())));
                }
                t => return Err(layout(&self.path, format!("image column `{name}` is {t}"))),
            }
        }
        Ok(out)
    }
}

fn flat_f64(a: &dyn Array) -> Option<Vec<f64>> {
    Some(match a.data_type() {
        DataType::Float64 => a
            .as_primitive::<Float64Type>()
            .iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect(),
        DataType::Float32 => a
            .as_primitive::<Float32Type>()
            .iter()
            .map(|x| x.map_or(f64::NAN, |v| v as f64))
            .collect(),
        DataType::Int64 => a
            .as_primitive::<Int64Type>()
            .iter()
            .map(|x| x.unwrap_or(0) as f64)
            .collect(),
        DataType::Int32 => a
            .as_primitive::<Int32Type>()
            .iter()
            .map(|x| x.unwrap_or(0) as f64)
            .collect(),
        _ => return None,
    })
}
