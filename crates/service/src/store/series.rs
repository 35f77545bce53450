//! Series as the store keeps them: cut into chunks of [`CHUNK_ROWS`] rows, one compressed
//! block per column and chunk (table `series_blocks`), described by a [`SeriesLayout`]
//! (column names and kinds, rows, rows per chunk; the `layout` column of `results`).
//!
//! Why so: no single value comes near a database's size limit (SQLite refuses a value
//! beyond 1 GB, PostgreSQL a field beyond 1 GB, and the documented maximum of 10^7
//! samples of 21 columns is 1.7 GB of numbers), and a reader takes one chunk at a time, so
//! streaming a series to a client holds one chunk in memory, never the whole result.
//!
//! A block is one tag byte and a deflate stream:
//! - `1`, f64 column: the values' little-endian bytes, byte planes first (all the first
//!   bytes, then all the second bytes, ...), which puts the slowly varying sign and
//!   exponent bytes of a smooth series side by side for the compressor;
//! - `2`, bool column: one byte (0 or 1) per value.
//!
//! Decoding gives back the bits that were encoded: a stored series is bit-identical to
//! the computed one.

use std::io::{Read, Write};
use std::ops::Range;

use flate2::Compression;
use flate2::read::DeflateDecoder;
use flate2::write::DeflateEncoder;
use serde::{Deserialize, Serialize};

use meshdeploy_engine::output::{Column, Series};

/// Rows per stored chunk: 2^16, half a megabyte per f64 column before compression.
pub const CHUNK_ROWS: usize = 1 << 16;

const TAG_F64: u8 = 1;
const TAG_BOOL: u8 = 2;

/// What the values of a column are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColumnKind {
    F64,
    Bool,
}

/// One column of a stored series.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ColumnLayout {
    pub name: String,
    pub kind: ColumnKind,
}

/// The shape of a stored series: its columns in order, its rows, and how they are cut.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeriesLayout {
    pub columns: Vec<ColumnLayout>,
    pub rows: usize,
    pub chunk_rows: usize,
}

impl SeriesLayout {
    /// Number of chunks.
    pub fn chunks(&self) -> usize {
        self.rows.div_ceil(self.chunk_rows.max(1))
    }

    /// The rows of chunk `chunk`.
    pub fn chunk_range(&self, chunk: usize) -> Range<usize> {
        let start = (chunk * self.chunk_rows).min(self.rows);
        start..(start + self.chunk_rows).min(self.rows)
    }

    /// A series of these columns and no rows.
    pub fn empty_series(&self) -> Series {
        let mut s = Series::new();
        for c in &self.columns {
            let column = match c.kind {
                ColumnKind::F64 => Column::F64(Vec::new()),
                ColumnKind::Bool => Column::Bool(Vec::new()),
            };
            s.push(c.name.clone(), column);
        }
        s
    }

    /// The layout as the `layout` column holds it (JSON).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Reads the `layout` column.
    pub fn from_json(text: &str) -> Result<Self, CodecError> {
        let layout: Self = serde_json::from_str(text)
            .map_err(|e| CodecError(format!("series layout unreadable: {e}")))?;
        if layout.chunk_rows == 0 && layout.rows > 0 {
            return Err(CodecError("series layout with 0 rows per chunk".into()));
        }
        Ok(layout)
    }
}

/// A stored series that does not decode: the database holds something this version did
/// not write.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct CodecError(pub String);

/// One stored block: column `column` of chunk `chunk`.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub chunk: usize,
    pub column: usize,
    pub data: Vec<u8>,
}

/// A series ready to store: its layout and every block, chunk by chunk, columns in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedSeries {
    pub layout: SeriesLayout,
    pub blocks: Vec<Block>,
}

impl EncodedSeries {
    /// Encodes `series` in chunks of [`CHUNK_ROWS`].
    pub fn encode(series: &Series) -> Self {
        Self::encode_in_chunks(series, CHUNK_ROWS)
    }

    /// Encodes `series` in chunks of `chunk_rows` rows (at least 1).
    pub fn encode_in_chunks(series: &Series, chunk_rows: usize) -> Self {
        let layout = SeriesLayout {
            columns: series
                .columns()
                .iter()
                .map(|(name, column)| ColumnLayout {
                    name: name.clone(),
                    kind: kind_of(column),
                })
                .collect(),
            rows: series.len(),
            chunk_rows: chunk_rows.max(1),
        };
        let mut blocks = Vec::with_capacity(layout.chunks() * layout.columns.len());
        for chunk in 0..layout.chunks() {
            let rows = layout.chunk_range(chunk);
            for (column, (_, values)) in series.columns().iter().enumerate() {
                blocks.push(Block {
                    chunk,
                    column,
                    data: encode_block(values, rows.clone()),
                });
            }
        }
        Self { layout, blocks }
    }

    /// Bytes of all blocks.
    pub fn stored_bytes(&self) -> usize {
        self.blocks.iter().map(|b| b.data.len()).sum()
    }
}

fn kind_of(column: &Column) -> ColumnKind {
    match column {
        Column::F64(_) => ColumnKind::F64,
        Column::Bool(_) => ColumnKind::Bool,
    }
}

/// Rows `rows` of `column` as one block.
pub fn encode_block(column: &Column, rows: Range<usize>) -> Vec<u8> {
    let (tag, raw) = match column {
        Column::F64(values) => {
            let values = &values[rows];
            let mut planes = vec![0u8; values.len() * 8];
            let n = values.len();
            for (i, v) in values.iter().enumerate() {
                for (plane, byte) in v.to_le_bytes().into_iter().enumerate() {
                    planes[plane * n + i] = byte;
                }
            }
            (TAG_F64, planes)
        }
        Column::Bool(values) => (
            TAG_BOOL,
            values[rows].iter().map(|&b| u8::from(b)).collect(),
        ),
    };
    let mut out = DeflateEncoder::new(vec![tag], Compression::fast());
    // Writing into a Vec cannot fail.
    let _ = out.write_all(&raw);
    out.finish().unwrap_or_default()
}

/// Decodes a block of `rows` values of kind `kind`.
pub fn decode_block(kind: ColumnKind, rows: usize, data: &[u8]) -> Result<Column, CodecError> {
    let (&tag, body) = data
        .split_first()
        .ok_or_else(|| CodecError("empty series block".into()))?;
    let width = match (kind, tag) {
        (ColumnKind::F64, TAG_F64) => 8,
        (ColumnKind::Bool, TAG_BOOL) => 1,
        _ => {
            return Err(CodecError(format!(
                "series block tagged {tag} where a {kind:?} column was expected"
            )));
        }
    };
    let expected = rows * width;
    let mut raw = Vec::with_capacity(expected);
    DeflateDecoder::new(body)
        .take(expected as u64 + 1)
        .read_to_end(&mut raw)
        .map_err(|e| CodecError(format!("series block does not inflate: {e}")))?;
    if raw.len() != expected {
        return Err(CodecError(format!(
            "series block holds {} bytes, {expected} expected for {rows} rows",
            raw.len()
        )));
    }
    Ok(match kind {
        ColumnKind::F64 => Column::F64(
            (0..rows)
                .map(|i| f64::from_le_bytes(std::array::from_fn(|plane| raw[plane * rows + i])))
                .collect(),
        ),
        ColumnKind::Bool => Column::Bool(raw.into_iter().map(|b| b != 0).collect()),
    })
}

/// Decodes chunk `chunk` from its blocks (columns in order).
pub fn decode_chunk(
    layout: &SeriesLayout,
    chunk: usize,
    blocks: &[Vec<u8>],
) -> Result<Series, CodecError> {
    if blocks.len() != layout.columns.len() {
        return Err(CodecError(format!(
            "chunk {chunk} has {} blocks for {} columns",
            blocks.len(),
            layout.columns.len()
        )));
    }
    let rows = layout.chunk_range(chunk).len();
    let mut series = Series::new();
    for (column, data) in layout.columns.iter().zip(blocks) {
        series.push(column.name.clone(), decode_block(column.kind, rows, data)?);
    }
    Ok(series)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(rows: usize) -> Series {
        let mut s = Series::new();
        s.push(
            "t",
            Column::F64((0..rows).map(|i| i as f64 * 0.01).collect()),
        );
        s.push(
            "f",
            Column::F64((0..rows).map(|i| (i as f64 * 0.37).sin() * 1e3).collect()),
        );
        s.push(
            "taut",
            Column::Bool((0..rows).map(|i| i % 3 == 0).collect()),
        );
        s
    }

    fn decode_all(encoded: &EncodedSeries) -> Series {
        let layout = &encoded.layout;
        let columns = layout.columns.len();
        let mut whole = layout.empty_series();
        for chunk in 0..layout.chunks() {
            let blocks: Vec<Vec<u8>> = encoded.blocks[chunk * columns..(chunk + 1) * columns]
                .iter()
                .map(|b| b.data.clone())
                .collect();
            assert!(whole.append(&decode_chunk(layout, chunk, &blocks).unwrap()));
        }
        whole
    }

    /// Chunk boundaries in the middle, at the end, and a last short chunk.
    #[test]
    fn chunks_cover_every_row_once() {
        let s = sample(10);
        for chunk_rows in [1, 3, 5, 10, 64] {
            let e = EncodedSeries::encode_in_chunks(&s, chunk_rows);
            assert_eq!(e.layout.chunks(), 10usize.div_ceil(chunk_rows));
            assert_eq!(e.blocks.len(), e.layout.chunks() * 3);
            assert_eq!(decode_all(&e), s, "chunk_rows {chunk_rows}");
        }
        let empty = EncodedSeries::encode(&Series::new());
        assert_eq!((empty.layout.rows, empty.layout.chunks()), (0, 0));
    }

    /// A smooth series compresses: the paper's kind of columns (time, a sine) to well
    /// under their 8 bytes per value.
    #[test]
    fn smooth_columns_compress() {
        let s = sample(CHUNK_ROWS);
        let e = EncodedSeries::encode(&s);
        let raw = CHUNK_ROWS * (8 + 8 + 1);
        assert!(
            e.stored_bytes() < raw * 3 / 4,
            "{} of {raw} bytes",
            e.stored_bytes()
        );
    }

    #[test]
    fn damaged_blocks_are_errors_not_panics() {
        let e = EncodedSeries::encode_in_chunks(&sample(8), 8);
        let f = &e.blocks[1].data;
        assert!(decode_block(ColumnKind::F64, 8, &[]).is_err());
        assert!(decode_block(ColumnKind::Bool, 8, f).is_err(), "wrong kind");
        assert!(decode_block(ColumnKind::F64, 9, f).is_err(), "wrong length");
        assert!(decode_block(ColumnKind::F64, 8, &f[..f.len() / 2]).is_err());
        assert!(decode_chunk(&e.layout, 0, std::slice::from_ref(f)).is_err());
        let layout = SeriesLayout::from_json(&e.layout.to_json()).unwrap();
        assert_eq!(layout, e.layout);
        assert!(SeriesLayout::from_json("{\"columns\": 3}").is_err());
    }

    proptest! {
        /// Any f64 bits (NaN payloads, -0, subnormals, infinities) come back as they went
        /// in, whatever the chunking.
        #[test]
        fn blocks_are_bit_exact(bits in prop::collection::vec(any::<u64>(), 0..300),
                                chunk_rows in 1usize..80) {
            let mut s = Series::new();
            s.push("x", Column::F64(bits.iter().map(|&b| f64::from_bits(b)).collect()));
            s.push("b", Column::Bool(bits.iter().map(|&b| b & 1 == 1).collect()));
            let back = decode_all(&EncodedSeries::encode_in_chunks(&s, chunk_rows));
            let got: Vec<u64> = back.f64("x").unwrap().iter().map(|v| v.to_bits()).collect();
            prop_assert_eq!(got, bits);
            prop_assert_eq!(back.column("b"), s.column("b"));
        }
    }
}
