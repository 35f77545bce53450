//! Nets from tables: a node table and an element table (CSV, a header row naming the
//! columns in any order) into a net file, checked like any net file, every error naming
//! the table, its line and its column.
//!
//! - nodes: `id`, `x`, `y`, `z` [m] (a free node's deployed position), `batten`, `end`
//!   (`top` or `bottom`: the batten end a boundary node follows); a row fills either the
//!   three coordinates or the two attachment cells, and leaves the others empty.
//! - elements: `id`, `node_a`, `node_b`, `stiffness` [N/m], and optionally `rest_length`
//!   [m], `target_tension` [N] (empty cells: none) and `group`.
//!
//! Numbers are read back exactly as written (Rust's shortest round-trip form reads back
//! bit for bit). Lines starting with `#` are comments.

use std::collections::HashMap;

use meshdeploy_model::ModelError;
use meshdeploy_model::net::{Attach, NetElement, NetFile, NetNode, NetTruss, RestLengths};
use meshdeploy_model::truss::End;

/// One table: its name for messages (normally the file's path) and its text.
#[derive(Debug, Clone, Copy)]
pub struct Table<'a> {
    pub name: &'a str,
    pub text: &'a str,
}

/// A bad table: where (table, line, column when one is to blame) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{table}:{line}{}: {message}", column.map(|c| format!(":{c}")).unwrap_or_default())]
pub struct TableError {
    /// The table's name.
    pub table: String,
    /// 1-based line.
    pub line: u64,
    /// 1-based column, when one cell is to blame.
    pub column: Option<usize>,
    /// What is wrong, starting with the column's name when there is one.
    pub message: String,
}

/// The columns of the node table, the first four required.
const NODE_COLUMNS: [&str; 6] = ["id", "x", "y", "z", "batten", "end"];
/// The columns of the element table, the first four required.
const ELEMENT_COLUMNS: [&str; 7] = [
    "id",
    "node_a",
    "node_b",
    "stiffness",
    "rest_length",
    "target_tension",
    "group",
];

/// A table's rows with their header: cells by column name, and each row's line.
struct Rows<'a> {
    table: Table<'a>,
    /// 0-based index of each known column present.
    columns: HashMap<&'static str, usize>,
    /// The rows' cells and lines.
    rows: Vec<(csv::StringRecord, u64)>,
}

impl<'a> Rows<'a> {
    /// Reads `table`, whose header must hold `required` and may hold the rest of `known`.
    fn read(table: Table<'a>, known: &[&'static str], required: usize) -> Result<Self, TableError> {
        let error = |line: u64, column: Option<usize>, message: String| TableError {
            table: table.name.to_string(),
            line,
            column,
            message,
        };
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(table.text.as_bytes());
        let header = reader
            .headers()
            .map_err(|e| error(csv_line(&e), None, e.to_string()))?
            .clone();
        let mut columns = HashMap::new();
        for (i, name) in header.iter().enumerate() {
            let Some(&known_name) = known.iter().find(|k| **k == name) else {
                return Err(error(
                    1,
                    Some(i + 1),
                    format!(
                        "unknown column {name:?}; the columns are {}",
                        known.join(", ")
                    ),
                ));
            };
            if columns.insert(known_name, i).is_some() {
                return Err(error(1, Some(i + 1), format!("column {name:?} twice")));
            }
        }
        if let Some(missing) = known[..required].iter().find(|c| !columns.contains_key(*c)) {
            return Err(error(
                1,
                None,
                format!(
                    "the header has no column {missing:?} (it needs {})",
                    known[..required].join(", ")
                ),
            ));
        }
        let mut rows = Vec::new();
        for record in reader.records() {
            let record = record.map_err(|e| error(csv_line(&e), None, e.to_string()))?;
            let line = record.position().map_or(0, csv::Position::line);
            rows.push((record, line));
        }
        if rows.is_empty() {
            return Err(error(1, None, "no rows below the header".into()));
        }
        Ok(Self {
            table,
            columns,
            rows,
        })
    }

    /// An error at row `row`, in column `column` when the table has it.
    fn error(&self, row: usize, column: Option<&str>, message: String) -> TableError {
        let index = column.and_then(|c| self.columns.get(c));
        TableError {
            table: self.table.name.to_string(),
            line: self.rows.get(row).map_or(1, |(_, line)| *line),
            column: index.map(|i| i + 1),
            message: match column {
                Some(c) => format!("{c}: {message}"),
                None => message,
            },
        }
    }

    /// The cell of row `row` in `column`, `None` when empty or the column is absent.
    fn cell(&self, row: usize, column: &str) -> Option<&str> {
        let i = *self.columns.get(column)?;
        self.rows[row].0.get(i).filter(|c| !c.is_empty())
    }

    /// The cell as a value of type `T`, `None` when empty; an error names what it holds.
    fn parse<T: std::str::FromStr>(
        &self,
        row: usize,
        column: &str,
        what: &str,
    ) -> Result<Option<T>, TableError> {
        self.cell(row, column)
            .map(|c| {
                c.parse::<T>().map_err(|_| {
                    self.error(row, Some(column), format!("must be {what}, got {c:?}"))
                })
            })
            .transpose()
    }

    /// A finite number, `None` when empty.
    fn number(&self, row: usize, column: &str) -> Result<Option<f64>, TableError> {
        match self.parse::<f64>(row, column, "a number")? {
            Some(v) if !v.is_finite() => Err(self.error(
                row,
                Some(column),
                format!("must be a finite number, got {v}"),
            )),
            v => Ok(v),
        }
    }

    /// A cell that must be there.
    fn required<T>(&self, row: usize, column: &str, value: Option<T>) -> Result<T, TableError> {
        value.ok_or_else(|| self.error(row, Some(column), "must not be empty".into()))
    }
}

fn csv_line(e: &csv::Error) -> u64 {
    e.position().map_or(1, csv::Position::line)
}

/// The net file of a node table and an element table, checked with [`NetFile::compile`]
/// for `truss` (recorded in the file) or, without one, for as many bays as the largest
/// batten index; its errors name the table, line and column of the offending cell.
///
/// ```
/// use meshdeploy_engine::net_table::{Table, net_from_tables};
///
/// let nodes = "id,x,y,z,batten,end\n1,,,,1,top\n2,,,,4,top\n3,,,,7,top\n4,0.9,1.5,0.3,,\n";
/// let elements = "id,node_a,node_b,stiffness,target_tension\n\
///                 1,4,1,15000,20\n2,4,2,15000,20\n3,4,3,15000,20\n";
/// let net = net_from_tables(
///     Table { name: "nodes.csv", text: nodes },
///     Table { name: "elements.csv", text: elements },
///     None,
/// )?;
/// assert_eq!((net.nodes.len(), net.elements.len()), (4, 3));
/// assert_eq!(net.nodes[3].position, Some([0.9, 1.5, 0.3]));
///
/// // A bad cell is named by table, line and column.
/// let bad = elements.replace("3,4,3,15000", "3,4,3,-1");
/// let error = net_from_tables(
///     Table { name: "nodes.csv", text: nodes },
///     Table { name: "elements.csv", text: &bad },
///     None,
/// )
/// .unwrap_err();
/// assert_eq!((error.table.as_str(), error.line, error.column), ("elements.csv", 4, Some(4)));
/// # Ok::<(), meshdeploy_engine::net_table::TableError>(())
/// ```
pub fn net_from_tables(
    nodes: Table<'_>,
    elements: Table<'_>,
    truss: Option<NetTruss>,
) -> Result<NetFile, TableError> {
    let node_rows = Rows::read(nodes, &NODE_COLUMNS, 4)?;
    let element_rows = Rows::read(elements, &ELEMENT_COLUMNS, 4)?;
    let file = NetFile {
        truss,
        nodes: read_nodes(&node_rows)?,
        elements: read_elements(&element_rows)?,
    };
    let bays = truss.map_or_else(
        || {
            file.nodes
                .iter()
                .filter_map(|n| n.attach.map(|a| a.batten))
                .max()
                .unwrap_or(0)
        },
        |t| t.bays,
    );
    file.compile(bays, RestLengths::Optional)
        .map_err(|e| locate(&e, &node_rows, &element_rows))?;
    Ok(file)
}

/// The node rows: free nodes with `x, y, z`, boundary nodes with `batten, end`.
fn read_nodes(rows: &Rows<'_>) -> Result<Vec<NetNode>, TableError> {
    let mut nodes = Vec::with_capacity(rows.rows.len());
    for row in 0..rows.rows.len() {
        let id = rows.parse::<u64>(row, "id", "a whole number >= 0")?;
        let id = rows.required(row, "id", id)?;
        let coordinates = [
            rows.number(row, "x")?,
            rows.number(row, "y")?,
            rows.number(row, "z")?,
        ];
        let batten = rows.parse::<usize>(row, "batten", "a batten index >= 1")?;
        let end = match rows.cell(row, "end") {
            None => None,
            Some("top") => Some(End::Top),
            Some("bottom") => Some(End::Bottom),
            Some(other) => {
                return Err(rows.error(
                    row,
                    Some("end"),
                    format!("must be \"top\" or \"bottom\", got {other:?}"),
                ));
            }
        };
        let given = coordinates.iter().filter(|c| c.is_some()).count();
        let node = match (given, batten, end) {
            (3, None, None) => NetNode {
                id,
                position: Some(coordinates.map(|c| c.unwrap_or(0.0))),
                attach: None,
            },
            (0, Some(batten), Some(end)) => NetNode {
                id,
                position: None,
                attach: Some(Attach { batten, end }),
            },
            (0, None, None) => {
                return Err(rows.error(
                    row,
                    None,
                    format!(
                        "node {id} needs x, y, z (a free node) or batten and end (a boundary \
                         node)"
                    ),
                ));
            }
            (3, _, _) => {
                let column = if batten.is_some() { "batten" } else { "end" };
                return Err(rows.error(
                    row,
                    Some(column),
                    format!(
                        "node {id} has x, y, z (a free node) and an attachment: leave one empty"
                    ),
                ));
            }
            (_, Some(_), None) => {
                return Err(rows.error(
                    row,
                    Some("end"),
                    format!("node {id}: a boundary node needs its end, top or bottom"),
                ));
            }
            (_, None, Some(_)) => {
                return Err(rows.error(
                    row,
                    Some("batten"),
                    format!("node {id}: a boundary node needs its batten"),
                ));
            }
            (_, _, _) => {
                let column =
                    ["x", "y", "z"][coordinates.iter().position(Option::is_none).unwrap_or(0)];
                return Err(rows.error(
                    row,
                    Some(column),
                    format!("node {id}: a free node needs all three coordinates"),
                ));
            }
        };
        nodes.push(node);
    }
    Ok(nodes)
}

/// The element rows.
fn read_elements(rows: &Rows<'_>) -> Result<Vec<NetElement>, TableError> {
    let mut elements = Vec::with_capacity(rows.rows.len());
    for row in 0..rows.rows.len() {
        let id = rows.parse::<u64>(row, "id", "a whole number >= 0")?;
        let node = |column: &str| -> Result<u64, TableError> {
            let id = rows.parse::<u64>(row, column, "a node id")?;
            rows.required(row, column, id)
        };
        let stiffness = rows.number(row, "stiffness")?;
        elements.push(NetElement {
            id: rows.required(row, "id", id)?,
            nodes: [node("node_a")?, node("node_b")?],
            rest_length: rows.number(row, "rest_length")?,
            stiffness: rows.required(row, "stiffness", stiffness)?,
            group: rows.cell(row, "group").unwrap_or_default().to_string(),
            target_tension: rows.number(row, "target_tension")?,
        });
    }
    Ok(elements)
}

/// A net file error (`nodes[i].attach.batten`, `elements[i].stiffness`, ...) at the row
/// and column of the tables it came from.
fn locate(error: &ModelError, nodes: &Rows<'_>, elements: &Rows<'_>) -> TableError {
    let path = error.path.as_str();
    let row_of = |prefix: &str| -> Option<(usize, &str)> {
        let rest = path.strip_prefix(prefix)?;
        let (index, field) = rest.split_once(']')?;
        Some((index.parse().ok()?, field))
    };
    if let Some((row, field)) = row_of("nodes[") {
        let column = match field {
            ".id" => Some("id"),
            ".position[1]" => Some("y"),
            ".position[2]" => Some("z"),
            f if f.starts_with(".position") => Some("x"),
            ".attach.batten" => Some("batten"),
            f if f.starts_with(".attach") => Some("end"),
            _ => None,
        };
        return nodes.error(row, column, error.message.clone());
    }
    if let Some((row, field)) = row_of("elements[") {
        let column = match field {
            ".id" => Some("id"),
            ".nodes[1]" => Some("node_b"),
            f if f.starts_with(".nodes") => Some("node_a"),
            ".stiffness" => Some("stiffness"),
            ".rest_length" => Some("rest_length"),
            ".target_tension" => Some("target_tension"),
            _ => None,
        };
        return elements.error(row, column, error.message.clone());
    }
    let table = if path.starts_with("elements") {
        elements
    } else {
        nodes
    };
    TableError {
        table: table.table.name.to_string(),
        line: 1,
        column: None,
        message: error.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NODES: &str = "id,x,y,z,batten,end\n1,,,,1,top\n2,,,,4,top\n3,,,,7,top\n\
                         4,0.9,1.5,0.3,,\n";
    const ELEMENTS: &str = "id,node_a,node_b,stiffness,target_tension,group\n\
                            1,4,1,15000,20,front\n2,4,2,15000,20,front\n3,4,3,15000,20,front\n";

    fn import(nodes: &str, elements: &str) -> Result<NetFile, TableError> {
        import_for(nodes, elements, None)
    }

    fn import_for(
        nodes: &str,
        elements: &str,
        truss: Option<NetTruss>,
    ) -> Result<NetFile, TableError> {
        net_from_tables(
            Table {
                name: "nodes.csv",
                text: nodes,
            },
            Table {
                name: "elements.csv",
                text: elements,
            },
            truss,
        )
    }

    #[test]
    fn errors_name_the_table_line_and_column() {
        // Nodes, elements, and the table, line, column and message of the error.
        type Case = (
            String,
            String,
            &'static str,
            u64,
            Option<usize>,
            &'static str,
        );
        let cases: Vec<Case> = vec![
            // A cell that is not a number.
            (
                NODES.replace("0.9,1.5", "0.9,abc"),
                ELEMENTS.into(),
                "nodes.csv",
                5,
                Some(3),
                "y: must be a number, got \"abc\"",
            ),
            // A free node missing a coordinate.
            (
                NODES.replace("0.9,1.5,0.3", "0.9,1.5,"),
                ELEMENTS.into(),
                "nodes.csv",
                5,
                Some(4),
                "z: node 4: a free node needs all three coordinates",
            ),
            (
                NODES.replace("7,top", "7,side"),
                ELEMENTS.into(),
                "nodes.csv",
                4,
                Some(6),
                "end: must be \"top\" or \"bottom\"",
            ),
            (
                NODES.replace("x,y", "x,why"),
                ELEMENTS.into(),
                "nodes.csv",
                1,
                Some(3),
                "unknown column \"why\"",
            ),
            // The net file's checks, located: an unknown node, a duplicate id, a
            // negative stiffness.
            (
                NODES.into(),
                ELEMENTS.replace("3,4,3,", "3,4,9,"),
                "elements.csv",
                4,
                Some(3),
                "node_b: element 3: unknown node id 9",
            ),
            (
                NODES.replace("3,,,,7", "2,,,,7"),
                ELEMENTS.into(),
                "nodes.csv",
                4,
                Some(1),
                "id: duplicate node id 2",
            ),
            (
                NODES.into(),
                ELEMENTS.replace("2,4,2,15000", "2,4,2,-5"),
                "elements.csv",
                3,
                Some(4),
                "stiffness: element 2: must be a spring constant above 0",
            ),
            (
                NODES.into(),
                ELEMENTS.replace("id,node_a", "id,node_x"),
                "elements.csv",
                1,
                Some(2),
                "unknown column \"node_x\"",
            ),
        ];
        for (nodes, elements, table, line, column, says) in cases {
            let error = import(&nodes, &elements).unwrap_err();
            assert_eq!(
                (error.table.as_str(), error.line, error.column),
                (table, line, column),
                "{error}"
            );
            assert!(error.message.contains(says), "{error}");
            let text = error.to_string();
            let place = match column {
                Some(c) => format!("{table}:{line}:{c}: "),
                None => format!("{table}:{line}: "),
            };
            assert!(text.starts_with(&place), "{text}");
        }
    }

    #[test]
    fn empty_optional_cells_are_absent() {
        let net = import(NODES, ELEMENTS).unwrap();
        assert!(net.elements.iter().all(|e| e.rest_length.is_none()));
        assert_eq!(net.elements[0].target_tension, Some(20.0));
        assert_eq!(net.elements[0].group, "front");
        assert_eq!(net.nodes[0].attach.map(|a| a.batten), Some(1));
    }

    /// `file` as the two tables, numbers in Rust's shortest round-trip form.
    fn tables(file: &NetFile) -> (String, String) {
        let mut nodes = String::from("id,x,y,z,batten,end\n");
        for n in &file.nodes {
            match (n.position, n.attach) {
                (Some([x, y, z]), _) => nodes.push_str(&format!("{},{x},{y},{z},,\n", n.id)),
                (None, Some(a)) => {
                    let end = if a.end == End::Top { "top" } else { "bottom" };
                    nodes.push_str(&format!("{},,,,{},{end}\n", n.id, a.batten));
                }
                (None, None) => unreachable!("generated nodes are free or attached"),
            }
        }
        let mut elements =
            String::from("group,id,node_a,node_b,stiffness,rest_length,target_tension\n");
        let cell = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        for e in &file.elements {
            elements.push_str(&format!(
                "{},{},{},{},{},{},{}\n",
                e.group,
                e.id,
                e.nodes[0],
                e.nodes[1],
                e.stiffness,
                cell(e.rest_length),
                cell(e.target_tension)
            ));
        }
        (nodes, elements)
    }

    /// The paper's form-found 18-bay net through the tables: the same net file bit for
    /// bit, and so the same equilibria over the deployment (compared at three angles to
    /// 1e-12 of the energy and its slope).
    #[test]
    fn a_generated_net_round_trips_through_the_tables() {
        use meshdeploy_model::net::{
            CurveOptions, EquilibriumSolver, GenerateSpec, NoObserver, SolverOptions,
            equilibria_at, generate_form_found,
        };
        let geometry = NetTruss {
            bays: 18,
            batten_length: 1.6,
            longeron_length: 0.8335,
        };
        let truss = geometry.truss().unwrap();
        let mut spec = GenerateSpec::paper(18);
        spec.edge_cables = meshdeploy_model::net::EdgeCables::Front;
        let (original, _) = generate_form_found(&truss, &spec).unwrap();
        let (nodes, elements) = tables(&original);
        let imported = import_for(&nodes, &elements, Some(geometry)).unwrap();
        assert_eq!(imported, original);
        let solve = |file: &NetFile| {
            let net = file.compile(18, RestLengths::Required).unwrap();
            let mut solver =
                EquilibriumSolver::new(&net, &truss, SolverOptions::default()).unwrap();
            let x: Vec<f64> = net
                .free_positions
                .iter()
                .flat_map(|p| [p.x, p.y, p.z])
                .collect();
            let angles = [85f64, 70.0, 40.0].map(f64::to_radians);
            equilibria_at(
                &mut solver,
                &x,
                &CurveOptions::default(),
                &angles,
                &mut NoObserver,
            )
            .unwrap()
        };
        for ((a, _), (b, _)) in solve(&original).iter().zip(&solve(&imported)) {
            assert!((a.energy - b.energy).abs() <= 1e-12 * a.energy.abs().max(1e-12));
            assert!((a.derivative - b.derivative).abs() <= 1e-12 * a.derivative.abs().max(1e-12));
        }
        // Without rest lengths and with the targets only, form finding gives them back.
        let bare = elements
            .lines()
            .map(|line| {
                let mut cells: Vec<&str> = line.split(',').collect();
                cells.remove(5);
                cells.join(",")
            })
            .collect::<Vec<_>>()
            .join("\n");
        let imported = import_for(&nodes, &bare, Some(geometry)).unwrap();
        assert!(imported.elements.iter().all(|e| e.rest_length.is_none()));
        let net = imported.compile(18, RestLengths::Optional).unwrap();
        let found =
            meshdeploy_model::net::form_find(&net, &truss, std::f64::consts::FRAC_PI_2, None)
                .unwrap();
        for (e, l) in original.elements.iter().zip(&found.rest_lengths) {
            assert!(
                (e.rest_length.unwrap() - l).abs() <= 1e-12,
                "element {}",
                e.id
            );
        }
    }
}
