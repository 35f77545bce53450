//! What a run produces: columnar time series and a summary.

use serde::ser::SerializeMap;
use serde::{Deserialize, Serialize, Serializer};

/// One column of a series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Column {
    F64(Vec<f64>),
    Bool(Vec<bool>),
}

impl Column {
    pub fn len(&self) -> usize {
        match self {
            Self::F64(v) => v.len(),
            Self::Bool(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The values as f64 (bools as 0/1).
    pub fn as_f64(&self) -> Option<&[f64]> {
        match self {
            Self::F64(v) => Some(v),
            Self::Bool(_) => None,
        }
    }
    fn slice(&self, range: std::ops::Range<usize>) -> Column {
        match self {
            Self::F64(v) => Self::F64(v[range].to_vec()),
            Self::Bool(v) => Self::Bool(v[range].to_vec()),
        }
    }
    /// Cell `i` as CSV text.
    pub fn cell(&self, i: usize) -> String {
        match self {
            Self::F64(v) => format!("{}", v[i]),
            Self::Bool(v) => format!("{}", v[i]),
        }
    }
}

/// Named columns of equal length, in a fixed order. Serialises as a JSON object whose keys
/// keep that order: `{"t": [...], "phi": [...], ...}`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    columns: Vec<(String, Column)>,
}

impl Series {
    pub fn new() -> Self {
        Self::default()
    }
    /// Appends a column. Columns must all have the same length.
    pub fn push(&mut self, name: impl Into<String>, column: Column) {
        debug_assert!(self.columns.is_empty() || self.columns[0].1.len() == column.len());
        self.columns.push((name.into(), column));
    }
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.columns.iter().map(|(n, _)| n.as_str())
    }
    pub fn columns(&self) -> &[(String, Column)] {
        &self.columns
    }
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|(n, _)| n == name).map(|(_, c)| c)
    }
    /// f64 column by name.
    pub fn f64(&self, name: &str) -> Option<&[f64]> {
        self.column(name).and_then(Column::as_f64)
    }
    /// Number of samples (rows).
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.len())
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Rows `range` of every column, for streaming in chunks.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Series {
        Series {
            columns: self
                .columns
                .iter()
                .map(|(n, c)| (n.clone(), c.slice(range.clone())))
                .collect(),
        }
    }
    /// Writes the series as CSV with a header of the column names.
    pub fn write_csv<W: std::io::Write>(&self, w: W) -> csv::Result<()> {
        let mut out = csv::Writer::from_writer(w);
        out.write_record(self.names())?;
        for i in 0..self.len() {
            out.write_record(self.columns.iter().map(|(_, c)| c.cell(i)))?;
        }
        out.flush()?;
        Ok(())
    }
}

impl Serialize for Series {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.columns.len()))?;
        for (n, c) in &self.columns {
            map.serialize_entry(n, c)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Series {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Series;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of equal-length columns")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Series, A::Error> {
                let mut s = Series::new();
                while let Some((k, v)) = m.next_entry::<String, Column>()? {
                    if !s.is_empty() && v.len() != s.len() {
                        return Err(serde::de::Error::custom(format!(
                            "column {k} has {} rows, expected {}",
                            v.len(),
                            s.len()
                        )));
                    }
                    s.columns.push((k, v));
                }
                Ok(s)
            }
        }
        d.deserialize_map(V)
    }
}
