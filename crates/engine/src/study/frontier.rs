//! The frontier of a grid study: where a boolean metric (say
//! `summary.feasibility.feasible`) flips along one numeric axis, for each combination of
//! the other axes, located by bisection.
//!
//! A *line* is one combination of the other axes' values. On each line the rows (grid and
//! frontier points alike) are sorted by the frontier axis's value x, each row's metric read
//! as a flag: `true` if the row succeeded and the metric is JSON `true`, else `false` (a
//! failed or cancelled point, a missing metric and any other value count as `false`).
//! Neighbours x_k < x_(k+1) whose flags differ bracket a crossing; a bracket wider than the
//! tolerance gets its midpoint (x_k + x_(k+1)) / 2 as a new point. Each round halves every
//! open bracket, so a bracket of width w closes after ceil(log2(w / tolerance)) rounds.
//!
//! [`StudySpec::frontier_round`] is stateless: the next points follow from the rows alone,
//! so a driver that lost its state (a service restarted mid-study) resumes from its table.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::table::{Row, is_terminal};
use super::{StudySpec, number};

/// A study's frontier: the axis bisected, the boolean metric whose flip it locates and the
/// width at which a bracket counts as located.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrontierSpec {
    /// The axis bisected: the path of one of the study's numeric axes.
    pub axis: String,
    /// A boolean metric (`summary.feasibility.feasible`); any value but `true`, and a
    /// point that did not succeed, counts as `false`.
    pub metric: String,
    /// Width of a located bracket, in the axis's units (> 0).
    pub tolerance: f64,
}

/// The next step of the frontier's bisection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontierRound {
    /// The axis values of the next points to run (at most the budget), line by line.
    pub points: Vec<Vec<Value>>,
    /// Every line with its crossings as the rows stand.
    pub lines: Vec<FrontierLine>,
}

/// One combination of the other axes and the metric's flips along the frontier axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrontierLine {
    /// The other axes' values, in axis order, the frontier axis's slot `null`.
    pub fixed: Vec<Value>,
    /// Each flip, by increasing axis value; empty: no flip on this line.
    pub crossings: Vec<Crossing>,
}

/// A flip of the metric between two neighbouring points of a line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    /// The axis value of the lower neighbour.
    pub below: f64,
    /// The axis value of the upper neighbour.
    pub above: f64,
    /// The crossing's estimate: the bracket's midpoint.
    pub estimate: f64,
    /// The flag at `below`.
    pub from: bool,
    /// The flag at `above`.
    pub to: bool,
    /// Whether the bracket is within the tolerance (`above - below <= tolerance`).
    pub converged: bool,
}

impl StudySpec {
    /// The index of the frontier's axis and of its metric among
    /// [`columns`](StudySpec::columns), for a study with a frontier.
    fn frontier_slots(&self) -> Option<(&FrontierSpec, usize, usize)> {
        let f = self.frontier.as_ref()?;
        let axis = self.axes.iter().position(|a| a.path == f.axis)?;
        let metric = self.columns().iter().position(|c| *c == f.metric)?;
        Some((f, axis, metric))
    }

    /// The lines of the frontier: every combination of the other axes' grid values, in
    /// grid order (first axis slowest), the frontier axis's slot `null`.
    pub fn frontier_lines(&self) -> Vec<Vec<Value>> {
        let Some((_, axis, _)) = self.frontier_slots() else {
            return Vec::new();
        };
        let mut lines: Vec<Vec<Value>> = vec![Vec::new()];
        for i in 0..self.axes.len() {
            let values = if i == axis {
                vec![Value::Null]
            } else {
                self.axis_values(i)
            };
            lines = lines
                .into_iter()
                .flat_map(|line| {
                    values.iter().map(move |v| {
                        let mut line = line.clone();
                        line.push(v.clone());
                        line
                    })
                })
                .collect();
        }
        lines
    }

    /// One round of the frontier's bisection over `rows` (each terminal, grid and frontier
    /// points alike): the crossings of every line and the midpoints of the brackets wider
    /// than the tolerance, at most `budget` of them, line by line. No points: the frontier
    /// is done (every bracket within the tolerance, or the budget spent: then the open
    /// brackets are `converged: false`). A line that holds a row not yet terminal proposes
    /// no point (its rows are not all known). A study without a frontier has no lines.
    pub fn frontier_round(&self, rows: &[Row], budget: usize) -> FrontierRound {
        let mut round = FrontierRound {
            points: Vec::new(),
            lines: Vec::new(),
        };
        let Some((spec, axis, metric)) = self.frontier_slots() else {
            return round;
        };
        for fixed in self.frontier_lines() {
            let on_line = |row: &&Row| {
                row.values.len() == fixed.len()
                    && row
                        .values
                        .iter()
                        .zip(&fixed)
                        .enumerate()
                        .all(|(i, (v, f))| i == axis || v == f)
            };
            let line_rows: Vec<&Row> = rows.iter().filter(on_line).collect();
            let pending = line_rows.iter().any(|r| !is_terminal(&r.status));
            let mut flags: Vec<(f64, bool)> = line_rows
                .iter()
                .filter(|r| is_terminal(&r.status))
                .filter_map(|r| {
                    let x = r.values[axis].as_f64()?;
                    let flag = r.succeeded() && r.metrics.get(metric) == Some(&Value::Bool(true));
                    Some((x, flag))
                })
                .collect();
            flags.sort_by(|a, b| a.0.total_cmp(&b.0));
            let crossings: Vec<Crossing> = flags
                .windows(2)
                .filter(|w| w[0].1 != w[1].1)
                .map(|w| Crossing {
                    below: w[0].0,
                    above: w[1].0,
                    estimate: 0.5 * (w[0].0 + w[1].0),
                    from: w[0].1,
                    to: w[1].1,
                    converged: w[1].0 - w[0].0 <= spec.tolerance,
                })
                .collect();
            if !pending {
                for c in crossings.iter().filter(|c| !c.converged) {
                    if round.points.len() == budget {
                        break;
                    }
                    let mut values = fixed.clone();
                    values[axis] = number(c.estimate);
                    round.points.push(values);
                }
            }
            round.lines.push(FrontierLine { fixed, crossings });
        }
        round
    }
}

#[cfg(test)]
mod tests {
    use super::super::table::{FAILED, PointKind, SUCCEEDED};
    use super::*;
    use serde_json::json;

    /// A two-axis grid study: `a` in {0, 1} (fixed per line), `x` over 0..=100 in 11
    /// steps (spacing 10), frontier on `x` with tolerance `tol`.
    fn spec(tol: f64) -> StudySpec {
        StudySpec::from_json(
            &json!({
                "base": {"a": 0, "x": 0},
                "axes": [{"path": "a", "values": [0, 1]},
                         {"path": "x", "range": [0, 100], "steps": 11}],
                "metrics": ["summary.ok"],
                "frontier": {"axis": "x", "metric": "summary.ok", "tolerance": tol}
            })
            .to_string(),
        )
        .unwrap()
    }

    /// A terminal row of `values` whose metric is `ok` (`None`: failed).
    fn row(index: usize, kind: PointKind, values: Vec<Value>, ok: Option<bool>) -> Row {
        Row {
            index,
            kind,
            values,
            status: if ok.is_some() { SUCCEEDED } else { FAILED }.into(),
            metrics: vec![ok.map_or(Value::Null, Value::Bool)],
            error: ok.is_none().then(|| "diverged".to_string()),
            warnings: Vec::new(),
            job_id: None,
        }
    }

    /// Runs the bisection to its end with the metric of `truth(a, x)`; returns the rows,
    /// the number of rounds that proposed points and the last round.
    fn drive(
        s: &StudySpec,
        truth: impl Fn(f64, f64) -> Option<bool>,
        max_points: usize,
    ) -> (Vec<Row>, usize, FrontierRound) {
        let eval = |v: &[Value]| truth(v[0].as_f64().unwrap(), v[1].as_f64().unwrap());
        let mut rows: Vec<Row> = s
            .point_values(max_points)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(k, v)| {
                let ok = eval(&v);
                row(k, PointKind::Grid, v, ok)
            })
            .collect();
        let mut rounds = 0;
        loop {
            let round = s.frontier_round(&rows, max_points - rows.len());
            if round.points.is_empty() {
                return (rows, rounds, round);
            }
            rounds += 1;
            for v in round.points {
                let ok = eval(&v);
                rows.push(row(rows.len(), PointKind::Frontier, v, ok));
            }
        }
    }

    #[test]
    fn the_bisection_locates_a_step_within_the_tolerance_in_ceil_log2_rounds() {
        // Line a=0: feasible from x >= 37.3; line a=1: never feasible.
        let step = 37.3;
        let truth = |a: f64, x: f64| Some(a == 0.0 && x >= step);
        for tol in [0.5, 0.3, 2.5, 10.0, 0.01] {
            let s = spec(tol);
            let (rows, rounds, last) = drive(&s, truth, 10_000);
            // The grid's bracket is [30, 40], width 10.
            let want_rounds = (10.0 / tol).log2().ceil().max(0.0) as usize;
            assert_eq!(rounds, want_rounds, "tol {tol}");
            assert_eq!(rows.len(), 22 + want_rounds, "tol {tol}");
            assert_eq!(last.lines.len(), 2);
            assert_eq!(last.lines[0].fixed, [json!(0), Value::Null]);
            assert_eq!(last.lines[1].fixed, [json!(1), Value::Null]);
            let [c] = last.lines[0].crossings[..] else {
                panic!("one crossing: {:?}", last.lines[0]);
            };
            assert!(c.converged && !c.from && c.to, "{c:?}");
            assert!(c.below < step && step <= c.above, "{c:?}");
            assert!(c.above - c.below <= tol, "{c:?}");
            assert!((c.estimate - step).abs() <= tol / 2.0, "{c:?}");
            assert!(last.lines[1].crossings.is_empty(), "no flip on a=1");
            assert!(
                rows[22..]
                    .iter()
                    .all(|r| r.kind == PointKind::Frontier && r.values[0] == json!(0))
            );
        }
    }

    #[test]
    fn a_failed_point_counts_as_false_and_every_flip_of_a_line_is_bisected() {
        // Line a=0: feasible on [22, 71); the point at x=80 fails (false as well). Line
        // a=1: every point fails: no flip.
        let truth = |a: f64, x: f64| {
            if a == 1.0 || x == 80.0 {
                None
            } else {
                Some((22.0..71.0).contains(&x))
            }
        };
        let (_, rounds, last) = drive(&spec(1.0), truth, 10_000);
        assert_eq!(rounds, 4); // 10 -> 5 -> 2.5 -> 1.25 -> 0.625
        let crossings = &last.lines[0].crossings;
        assert_eq!(crossings.len(), 2, "{crossings:?}");
        assert!(!crossings[0].from && crossings[0].to);
        assert!(crossings[1].from && !crossings[1].to);
        assert!(crossings[0].below < 22.0 && 22.0 <= crossings[0].above);
        assert!(crossings[1].below < 71.0 && 71.0 <= crossings[1].above);
        assert!(
            crossings
                .iter()
                .all(|c| c.converged && c.above - c.below <= 1.0)
        );
        assert!(last.lines[1].crossings.is_empty());
    }

    #[test]
    fn a_spent_budget_leaves_the_crossings_unconverged() {
        let step = 37.3;
        let truth = |_: f64, x: f64| Some(x >= step);
        // 22 grid points, room for 3 more: both lines' brackets [30, 40] get one midpoint
        // in round 1 (2 points), then one of round 2's two fits.
        let (rows, rounds, last) = drive(&spec(0.5), truth, 25);
        assert_eq!(rows.len(), 25);
        assert_eq!(rounds, 2);
        for line in &last.lines {
            let [c] = line.crossings[..] else {
                panic!("{line:?}")
            };
            assert!(!c.converged, "{c:?}");
            assert!(c.below < step && step <= c.above, "{c:?}");
        }
        assert_eq!(
            last.lines[0].crossings[0].above - last.lines[0].crossings[0].below,
            2.5
        );
        assert_eq!(
            last.lines[1].crossings[0].above - last.lines[1].crossings[0].below,
            5.0
        );
    }

    #[test]
    fn a_line_with_a_pending_row_proposes_no_point() {
        let s = spec(0.5);
        let mut rows: Vec<Row> = s
            .point_values(100)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(k, v)| {
                let ok = v[1].as_f64().unwrap() >= 37.3;
                row(k, PointKind::Grid, v, Some(ok))
            })
            .collect();
        rows[0].status = "running".into();
        let round = s.frontier_round(&rows, 100);
        assert_eq!(round.points, [vec![json!(1), json!(35)]]);
    }

    #[test]
    fn the_round_serialises_with_its_field_names() {
        let round = FrontierRound {
            points: vec![vec![json!(1), json!(35)]],
            lines: vec![FrontierLine {
                fixed: vec![json!(1), Value::Null],
                crossings: vec![Crossing {
                    below: 30.0,
                    above: 40.0,
                    estimate: 35.0,
                    from: false,
                    to: true,
                    converged: false,
                }],
            }],
        };
        let json = serde_json::to_value(&round).unwrap();
        assert_eq!(
            json,
            json!({"points": [[1, 35]], "lines": [{"fixed": [1, null], "crossings": [
                {"below": 30.0, "above": 40.0, "estimate": 35.0, "from": false, "to": true,
                 "converged": false}]}]})
        );
        assert_eq!(
            serde_json::from_value::<FrontierRound>(json).unwrap(),
            round
        );
    }
}
