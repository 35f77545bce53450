//! Reading a stored series a chunk at a time ([`crate::store::series`]): as pieces of
//! rows for the event streams, and as JSON, CSV or NDJSON bodies, so that a response of
//! any size holds one stored chunk in memory, never the whole series. Blocks are decoded
//! and formatted on the blocking pool, off the async runtime.

use std::sync::Arc;

use bytes::Bytes;
use futures::Stream;

use super::ServiceError;
use crate::store::Store;
use crate::store::series::{self, SeriesLayout};
use meshdeploy_engine::output::{Column, Series};

/// The series of one stored result.
#[derive(Clone)]
pub struct StoredSeries {
    store: Arc<dyn Store>,
    hash: String,
    layout: SeriesLayout,
}

impl StoredSeries {
    pub(crate) fn new(store: Arc<dyn Store>, hash: String, layout: SeriesLayout) -> Self {
        Self {
            store,
            hash,
            layout,
        }
    }

    pub fn layout(&self) -> &SeriesLayout {
        &self.layout
    }

    fn unreadable(&self, e: impl std::fmt::Display) -> ServiceError {
        ServiceError::Internal(format!(
            "the stored series of {} is unreadable: {e}",
            self.hash
        ))
    }

    /// Every column of stored chunk `chunk`.
    pub async fn chunk(&self, chunk: usize) -> Result<Series, ServiceError> {
        let blocks = self.store.series_chunk(&self.hash, chunk).await?;
        let layout = self.layout.clone();
        tokio::task::spawn_blocking(move || series::decode_chunk(&layout, chunk, &blocks))
            .await
            .map_err(|e| self.unreadable(e))?
            .map_err(|e| self.unreadable(e))
    }

    /// Column `column` of stored chunk `chunk`, as the JSON text of its values separated
    /// by commas.
    async fn column_json(&self, column: usize, chunk: usize) -> Result<Vec<u8>, ServiceError> {
        let block = self
            .store
            .series_block(&self.hash, chunk, column)
            .await?
            .ok_or_else(|| {
                self.unreadable(format!("column {column} of chunk {chunk} is missing"))
            })?;
        let kind = self.layout.columns[column].kind;
        let rows = self.layout.chunk_range(chunk).len();
        tokio::task::spawn_blocking(move || {
            series::decode_block(kind, rows, &block).map(|c| json_values(&c))
        })
        .await
        .map_err(|e| self.unreadable(e))?
        .map_err(|e| self.unreadable(e))
    }

    /// The rows from `from` on, in contiguous pieces of `per` rows (the last may be
    /// shorter), each with the index of its first row.
    pub fn rows(
        self,
        from: usize,
        per: usize,
    ) -> impl Stream<Item = Result<(usize, Series), ServiceError>> + Send + 'static {
        let per = per.max(1);
        async_stream::try_stream! {
            let rows = self.layout.rows;
            let chunk_rows = self.layout.chunk_rows.max(1);
            let mut offset = from.min(rows);
            let mut loaded: Option<(usize, Series)> = None;
            while offset < rows {
                let end = (offset + per).min(rows);
                let mut piece = Series::new();
                let mut at = offset;
                while at < end {
                    let chunk = at / chunk_rows;
                    if loaded.as_ref().map(|l| l.0) != Some(chunk) {
                        loaded = Some((chunk, self.chunk(chunk).await?));
                    }
                    let range = self.layout.chunk_range(chunk);
                    let upto = end.min(range.end);
                    if let Some((_, data)) = &loaded {
                        piece.append(&data.slice(at - range.start..upto - range.start));
                    }
                    at = upto;
                }
                yield (offset, piece);
                offset = end;
            }
        }
    }

    /// The series as JSON columns, `{"t":[...],...}`: the text `serde_json` writes for
    /// the whole series, written a column's chunk at a time.
    pub fn json(self) -> impl Stream<Item = Result<Bytes, ServiceError>> + Send + 'static {
        async_stream::try_stream! {
            let mut head = b"{".to_vec();
            for (k, column) in self.layout.columns.iter().enumerate() {
                if k > 0 {
                    head.push(b',');
                }
                head.extend_from_slice(serde_json::Value::String(column.name.clone()).to_string().as_bytes());
                head.extend_from_slice(b":[");
                for chunk in 0..self.layout.chunks() {
                    if chunk > 0 {
                        head.push(b',');
                    }
                    let mut text = std::mem::take(&mut head);
                    text.extend_from_slice(&self.column_json(k, chunk).await?);
                    yield Bytes::from(text);
                }
                head.push(b']');
            }
            head.push(b'}');
            yield Bytes::from(head);
        }
    }

    /// The series as CSV, a header of the column names then a line per sample.
    pub fn csv(self) -> impl Stream<Item = Result<Bytes, ServiceError>> + Send + 'static {
        self.formatted(|series, first| {
            let mut out = Vec::new();
            series
                .write_csv_rows(&mut out, first)
                .map(|()| out)
                .map_err(|e| e.to_string())
        })
    }

    /// The series as NDJSON, one object per sample, columns as keys in series order.
    pub fn ndjson(self) -> impl Stream<Item = Result<Bytes, ServiceError>> + Send + 'static {
        self.formatted(|series, _| Ok(ndjson(series)))
    }

    /// Every stored chunk formatted by `format` (told whether it is the first) on the
    /// blocking pool.
    fn formatted(
        self,
        format: fn(&Series, bool) -> Result<Vec<u8>, String>,
    ) -> impl Stream<Item = Result<Bytes, ServiceError>> + Send + 'static {
        async_stream::try_stream! {
            // An empty series is still a CSV document with its header.
            let chunks = self.layout.chunks().max(1);
            for chunk in 0..chunks {
                let data = if chunk < self.layout.chunks() {
                    self.chunk(chunk).await?
                } else {
                    self.layout.empty_series()
                };
                let text = tokio::task::spawn_blocking(move || format(&data, chunk == 0))
                    .await
                    .map_err(|e| self.unreadable(e))?
                    .map_err(|e| ServiceError::Internal(format!("writing the series: {e}")))?;
                yield Bytes::from(text);
            }
        }
    }
}

/// The values of a column as JSON, separated by commas.
fn json_values(column: &Column) -> Vec<u8> {
    let mut out = Vec::with_capacity(column.len() * 20);
    match column {
        Column::F64(values) => {
            for (i, v) in values.iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                // Writing into a Vec cannot fail.
                let _ = serde_json::to_writer(&mut out, v);
            }
        }
        Column::Bool(values) => {
            for (i, v) in values.iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                out.extend_from_slice(if *v { b"true" } else { b"false" });
            }
        }
    }
    out
}

/// One JSON object per sample, columns as keys in series order.
pub fn ndjson(series: &Series) -> Vec<u8> {
    let keys: Vec<String> = series
        .names()
        .map(|n| serde_json::Value::String(n.to_string()).to_string())
        .collect();
    let mut out = Vec::new();
    for i in 0..series.len() {
        out.push(b'{');
        for (k, (_, column)) in series.columns().iter().enumerate() {
            if k > 0 {
                out.push(b',');
            }
            out.extend_from_slice(keys[k].as_bytes());
            out.push(b':');
            match column {
                Column::F64(v) => {
                    let _ = serde_json::to_writer(&mut out, &v[i]);
                }
                Column::Bool(v) => out.extend_from_slice(if v[i] { b"true" } else { b"false" }),
            }
        }
        out.extend_from_slice(b"}\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The streamed JSON is the text serde_json writes for the whole series.
    #[test]
    fn column_values_are_serde_json_text() {
        let values = vec![0.0, 0.5, -1e-7, 1e300, 123456.789, -0.0];
        let text = String::from_utf8(json_values(&Column::F64(values.clone()))).unwrap();
        let whole = serde_json::to_string(&values).unwrap();
        assert_eq!(format!("[{text}]"), whole);
        let flags = vec![true, false, true];
        let text = String::from_utf8(json_values(&Column::Bool(flags.clone()))).unwrap();
        assert_eq!(format!("[{text}]"), serde_json::to_string(&flags).unwrap());
    }
}
