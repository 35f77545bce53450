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
    /// Appends the rows of `other`, a series of the same columns (false, and nothing
    /// appended, if its columns differ in names or kinds).
    pub fn append(&mut self, other: &Series) -> bool {
        if self.columns.is_empty() {
            self.columns = other.columns.clone();
            return true;
        }
        let same = self.columns.len() == other.columns.len()
            && self
                .columns
                .iter()
                .zip(&other.columns)
                .all(|((a, x), (b, y))| {
                    a == b
                        && matches!(
                            (x, y),
                            (Column::F64(_), Column::F64(_)) | (Column::Bool(_), Column::Bool(_))
                        )
                });
        if !same {
            return false;
        }
        for ((_, mine), (_, theirs)) in self.columns.iter_mut().zip(&other.columns) {
            match (mine, theirs) {
                (Column::F64(a), Column::F64(b)) => a.extend_from_slice(b),
                (Column::Bool(a), Column::Bool(b)) => a.extend_from_slice(b),
                _ => {}
            }
        }
        true
    }
    /// Writes the series as CSV with a header of the column names.
    pub fn write_csv<W: std::io::Write>(&self, w: W) -> csv::Result<()> {
        self.write_csv_rows(w, true)
    }
    /// Writes the series as CSV with a header of the column names and their units,
    /// `t [s]`, `driving_force [N]` ([`unit`]; a flag's name stands alone).
    pub fn write_csv_with_units<W: std::io::Write>(&self, w: W) -> csv::Result<()> {
        let header = self.names().map(|n| match unit(n) {
            Some(u) => format!("{n} [{u}]"),
            None => n.to_string(),
        });
        self.write_csv_header(w, Some(header.collect()))
    }
    /// Writes the rows as CSV, after a header of the column names if `header`: a series
    /// written in pieces is one CSV document when only its first piece has the header.
    pub fn write_csv_rows<W: std::io::Write>(&self, w: W, header: bool) -> csv::Result<()> {
        let names = header.then(|| self.names().map(str::to_string).collect());
        self.write_csv_header(w, names)
    }
    fn write_csv_header<W: std::io::Write>(
        &self,
        w: W,
        header: Option<Vec<String>>,
    ) -> csv::Result<()> {
        let mut out = csv::Writer::from_writer(w);
        if let Some(names) = header {
            out.write_record(names)?;
        }
        for i in 0..self.len() {
            out.write_record(self.columns.iter().map(|(_, c)| c.cell(i)))?;
        }
        out.flush()?;
        Ok(())
    }
}

/// The SI unit of a series column of a run, by name (`None` for the flags `feasible`,
/// `cable_slack`, `latched` and for names a run does not write). Angles are in radians.
pub fn unit(name: &str) -> Option<&'static str> {
    Some(match name {
        "t" => "s",
        "phi" | "actual_phi" | "actual_lead" => "rad",
        "phi_dot" | "actual_phi_dot" => "rad/s",
        "phi_ddot" => "rad/s^2",
        "kinetic_energy"
        | "elastic_energy"
        | "gravity_energy"
        | "dissipated_energy"
        | "drive_work"
        | "actual_kinetic_energy" => "J",
        "generalized_moment" => "N m",
        "driving_force" | "actual_driving_force" => "N",
        "cable_payout" => "m",
        "cable_speed" => "m/s",
        _ => return None,
    })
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

/// A value of a series at one time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Extremum {
    /// The value (unit of the quantity).
    pub value: f64,
    /// When [s].
    pub t: f64,
    /// At which angle [rad].
    pub phi: f64,
}

/// Energies at the end of the motion [J].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Energies {
    pub kinetic: f64,
    pub elastic: f64,
    pub gravity: f64,
    /// Dissipated in the hinges since the start.
    pub dissipated: f64,
    /// Work done by the drive since the start.
    pub drive_work: f64,
}

/// A time interval of the motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Interval {
    /// Start and end [s].
    pub t_start: f64,
    pub t_end: f64,
    /// Angles at start and end [rad].
    pub phi_start: f64,
    pub phi_end: f64,
    /// Least driving force inside [N] (infeasible intervals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_driving_force: Option<f64>,
    /// The schedule's angles at start and end [rad] (slack intervals, whose `phi_start`
    /// and `phi_end` are the truss's actual angles).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scheduled_phi_start: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scheduled_phi_end: Option<f64>,
}

/// Whether a cable that can only pull can follow the predesigned motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Feasibility {
    /// Driving force >= `min_tension` at every sample.
    pub feasible: bool,
    /// The threshold used [N].
    pub min_tension: f64,
    /// Intervals where the force is below `min_tension` ("ideal but not feasible").
    pub infeasible_intervals: Vec<Interval>,
    /// A sentence for people.
    pub verdict: String,
}

/// The actual motion under a cable that cannot push.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ActualSummary {
    /// When the truss latches [s].
    pub latch_time: f64,
    /// How much earlier than planned [s].
    pub latch_early_by: f64,
    /// Angular speed at latching [rad/s].
    pub latch_phi_dot: f64,
    /// Kinetic energy at latching [J] (what the latches must absorb).
    pub latch_kinetic_energy: f64,
    /// Largest lead over the schedule [rad] and when [s].
    pub max_lead: f64,
    pub max_lead_time: f64,
    /// Intervals with the cable slack: the actual angles (`phi_start`, `phi_end`) and the
    /// schedule's (`scheduled_phi_start`, `scheduled_phi_end`).
    pub slack_intervals: Vec<Interval>,
    /// The cable snapping taut on a truss slower than the schedule.
    pub snaps: Vec<meshdeploy_model::actual::Snap>,
    /// Accepted steps of the adaptive integrator.
    pub integrator_steps: usize,
}

/// The evaluation of a motion: force extremes, energies and feasibility (absent only for
/// a plan that found no motion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Evaluation {
    /// Largest and least driving force [N].
    pub peak_driving_force: Extremum,
    pub min_driving_force: Extremum,
    /// Largest kinetic energy [J].
    pub peak_kinetic_energy: Extremum,
    /// Energies at the end.
    pub final_energies: Energies,
    /// `drive_work - (dT + dE_c + dE_g + dissipated)` at the end [J].
    pub energy_balance_residual: f64,
    /// The same relative to the largest of those terms.
    pub energy_balance_relative: f64,
    /// Feasibility of the predesigned motion.
    pub feasibility: Feasibility,
}

/// The summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Summary {
    /// The job's label, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Engine model version (part of the parameter hash).
    pub model_version: String,
    /// Number of bays n.
    pub bays: usize,
    /// Number of output samples (0 for a plan that found no motion).
    pub samples: usize,
    /// The motion's evaluation; its fields sit at the top level of the summary
    /// (`summary.peak_driving_force`, `summary.feasibility`, ...). The schema leaves them
    /// out (the `Evaluation` schema has them): they are absent for a plan that found no
    /// motion, which a flattened schema cannot say.
    #[cfg_attr(feature = "openapi", schema(ignore))]
    #[serde(flatten)]
    pub evaluation: Option<Evaluation>,
    /// The actual motion, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actual_motion: Option<ActualSummary>,
    /// The cable net (onset and fully taut angles, peak tension, solver figures), when
    /// the job has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cable_net: Option<super::net::NetSummary>,
    /// The plan of a planned motion: corridor, least latch speed, verdict.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<super::plan::PlanSummary>,
    /// Things a designer should know (e.g. an elastic energy that jumps).
    pub warnings: Vec<String>,
}

impl Summary {
    /// The evaluation of the motion, which every job but an infeasible plan has.
    pub fn evaluated(&self) -> Option<&Evaluation> {
        self.evaluation.as_ref()
    }
}

/// What a run produces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunOutput {
    pub summary: Summary,
    pub series: Series,
    /// Element tension histories of a cable net on its solved angles, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub net_tensions: Option<super::net::TensionHistory>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_numeric_column_has_a_unit_and_the_header_carries_it() {
        for name in crate::run::SERIES {
            assert_eq!(unit(name).is_none(), name == "feasible", "{name}");
        }
        let mut s = Series::new();
        s.push("t", Column::F64(vec![0.0, 1000.0]));
        s.push("driving_force", Column::F64(vec![0.1 + 0.2, -2.5e-7]));
        s.push("feasible", Column::Bool(vec![true, false]));
        let mut text = Vec::new();
        s.write_csv_with_units(&mut text).unwrap();
        assert_eq!(
            String::from_utf8(text).unwrap(),
            "t [s],driving_force [N],feasible\n0,0.30000000000000004,true\n1000,-0.00000025,false\n"
        );
        let mut bare = Vec::new();
        s.write_csv_rows(&mut bare, true).unwrap();
        assert!(bare.starts_with(b"t,driving_force,feasible\n"));
    }
}
