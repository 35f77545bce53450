//! The net file (JSON, SI units, the truss frame of Eq. 1) and its validation.
//!
//! A net is a set of nodes and two-node cable elements. A node with `attach` is a boundary
//! node that follows batten end `top` (`A_j`) or `bottom` (`B_j`) of batten `j`; every other
//! node is free and its `position` is its deployed (design) position, which is also the
//! solver's first guess. An element is a tension-only spring of constant `k`
//! ([`NetElement::stiffness`], N/m) and rest length `l`: its tension is
//! `t = k max(|C| - l, 0)` (Eq. 24 of the reference).
//!
//! [`Net::compile`] checks a file and turns it into the index form the solver works on;
//! every error names the offending node or element by its JSON path below the net object
//! (`elements[4].rest_length`, `nodes[2].attach.batten`, ...).

use std::collections::HashMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::ranges::{MAX_NET_LENGTH, MAX_STIFFNESS, MAX_TENSION, all_within};
use crate::truss::{End, Masses, NodeRef, Truss, TrussParams};

/// A cable net as stored in a file or inlined in a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NetFile {
    /// The truss geometry the net was made for (written by the generator). Optional; when
    /// present, a job's truss must have the same bays and lengths, and `net formfind` uses
    /// it to place the boundary nodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truss: Option<NetTruss>,
    /// Free and boundary nodes, at least one.
    #[cfg_attr(feature = "openapi", schema(min_items = 1))]
    pub nodes: Vec<NetNode>,
    /// Cable elements, at least one.
    #[cfg_attr(feature = "openapi", schema(min_items = 1))]
    pub elements: Vec<NetElement>,
}

/// Truss geometry recorded in a net file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NetTruss {
    /// Number of bays n (even, >= 4).
    pub bays: usize,
    /// Batten length R1 [m], > 0.
    pub batten_length: f64,
    /// Longeron length R2 [m], > 0.
    pub longeron_length: f64,
}

impl NetTruss {
    /// The geometry of `truss`.
    pub fn of(truss: &Truss) -> Self {
        Self {
            bays: truss.bays(),
            batten_length: truss.r1(),
            longeron_length: truss.r2(),
        }
    }

    /// The truss of this geometry, without masses (the net needs only the geometry).
    pub fn truss(&self) -> Result<Truss, ModelError> {
        Truss::new(TrussParams {
            bays: self.bays,
            batten_length: self.batten_length,
            longeron_length: self.longeron_length,
            masses: Masses {
                batten: 0.0,
                longeron: 0.0,
                diagonal: 0.0,
                hinge_3d: 0.0,
                hinge_5d: 0.0,
                sleeve: 0.0,
            },
        })
    }
}

/// One node of the net.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NetNode {
    /// Identifier, unique among the nodes (any non-negative integer).
    pub id: u64,
    /// Deployed position of a free node [m], in the truss frame of Eq. 1 (B1 at the
    /// origin, y along the battens). Required for free nodes, absent for boundary nodes.
    #[cfg_attr(feature = "openapi", schema(min_items = 3, max_items = 3))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    /// Makes the node a boundary node that follows a batten end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attach: Option<Attach>,
}

/// The batten end a boundary node follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Attach {
    /// Batten index j, 1-based, `1..=bays`.
    pub batten: usize,
    /// `top` (A_j, at +R1 along y) or `bottom` (B_j).
    pub end: End,
}

/// One cable element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NetElement {
    /// Identifier, unique among the elements (any non-negative integer).
    pub id: u64,
    /// The ids of the two nodes it joins (distinct).
    #[cfg_attr(feature = "openapi", schema(min_items = 2, max_items = 2))]
    pub nodes: [u64; 2],
    /// Rest length l [m], > 0. Required to solve; `net formfind` computes it (and ignores
    /// any given value).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_length: Option<f64>,
    /// Spring constant k [N/m], > 0 (the paper's 15 N/mm is 15000).
    pub stiffness: f64,
    /// Free-text group; the generator uses `front`, `rear` and `tie`. Default empty.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub group: String,
    /// Target tension for form finding [N], > 0. Elements without one are free to take
    /// whatever tension equilibrium needs (the generator leaves the ties free).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_tension: Option<f64>,
}

/// An end of an element in index form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeIndex {
    /// Index into the free nodes.
    Free(usize),
    /// Index into the boundary nodes.
    Boundary(usize),
}

/// One element in index form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Element {
    pub a: NodeIndex,
    pub b: NodeIndex,
    /// Spring constant k [N/m].
    pub stiffness: f64,
    /// Rest length l [m] (NaN while unknown, before form finding).
    pub rest_length: f64,
}

/// A validated net in index form.
#[derive(Debug, Clone, PartialEq)]
pub struct Net {
    /// Node ids of the free nodes, in file order.
    pub free_ids: Vec<u64>,
    /// Deployed positions of the free nodes [m].
    pub free_positions: Vec<Vector3<f64>>,
    /// Node ids of the boundary nodes, in file order.
    pub boundary_ids: Vec<u64>,
    /// The batten end each boundary node follows.
    pub boundary: Vec<NodeRef>,
    /// Elements, in file order.
    pub elements: Vec<Element>,
    /// Element ids, in file order.
    pub element_ids: Vec<u64>,
    /// Element groups, in file order.
    pub groups: Vec<String>,
    /// Target tensions for form finding [N], in file order.
    pub target_tensions: Vec<Option<f64>>,
}

/// Whether [`Net::compile`] insists on rest lengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestLengths {
    /// Every element needs a rest length (for solving).
    Required,
    /// Rest lengths may be missing (form finding computes them).
    Optional,
}

/// Smallest eigenvalue of the mean `u u^T` of a free node's element directions at or below
/// which the elements count as coplanar with the node [-]: an RMS angle out of their best
/// plane of 1e-6 rad, far above rounding (1e-16) and far below any deliberate slope.
pub const COPLANAR_TOLERANCE: f64 = 1e-12;

/// Most ids an error or warning lists before it says how many more there are.
const LISTED_IDS: usize = 10;

/// `ids` as `1, 2, 3` (at most [`LISTED_IDS`], then `and N more`).
fn id_list(ids: impl Iterator<Item = u64>) -> String {
    let ids: Vec<u64> = ids.collect();
    let mut text = ids
        .iter()
        .take(LISTED_IDS)
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > LISTED_IDS {
        text.push_str(&format!(" and {} more", ids.len() - LISTED_IDS));
    }
    text
}

fn finite3(path: String, v: &[f64; 3]) -> Result<(), ModelError> {
    all_within(&path, v, (-MAX_NET_LENGTH, MAX_NET_LENGTH), "m")
}

impl NetFile {
    /// Validates the file against a truss of `bays` bays and compiles it.
    ///
    /// ```
    /// use meshdeploy_model::net::{Attach, NetElement, NetFile, NetNode, RestLengths};
    /// use meshdeploy_model::truss::End;
    ///
    /// // A free node between the tops of battens 1 and 7, one element to each.
    /// let top = |id, batten| NetNode {
    ///     id,
    ///     position: None,
    ///     attach: Some(Attach { batten, end: End::Top }),
    /// };
    /// let element = |id, nodes| NetElement {
    ///     id,
    ///     nodes,
    ///     rest_length: Some(1.0),
    ///     stiffness: 15_000.0,
    ///     group: String::new(),
    ///     target_tension: None,
    /// };
    /// let free = NetNode { id: 3, position: Some([0.0, 1.0, 0.0]), attach: None };
    /// let mut file = NetFile {
    ///     truss: None,
    ///     nodes: vec![top(1, 1), top(2, 7), free],
    ///     elements: vec![element(10, [1, 3]), element(11, [3, 2])],
    /// };
    /// let net = file.compile(12, RestLengths::Required)?;
    /// assert_eq!((net.free_count(), net.boundary.len(), net.elements.len()), (1, 2, 2));
    /// assert_eq!(net.element_ids, [10, 11]);
    ///
    /// // An element to a node that is not there is an error at its path.
    /// file.elements[1].nodes[1] = 4;
    /// let error = file.compile(12, RestLengths::Required).unwrap_err();
    /// assert_eq!(error.path, "elements[1].nodes[1]");
    /// // Batten 7 is not on a 6-bay truss.
    /// file.elements[1].nodes[1] = 2;
    /// assert!(file.compile(6, RestLengths::Required).is_err());
    /// # Ok::<(), meshdeploy_model::ModelError>(())
    /// ```
    pub fn compile(&self, bays: usize, rest: RestLengths) -> Result<Net, ModelError> {
        Net::compile(self, bays, rest)
    }
}

impl Net {
    /// Validates `file` for a truss of `bays` bays: ids unique and known, no self-loops,
    /// positive finite stiffness and rest length, batten indices in `1..=bays`, free nodes
    /// with finite positions, every free node reached by at least two elements, and every
    /// free node joined to a boundary node through the elements (else a part of the net
    /// floats free). [`Net::stability_warnings`] adds what depends on the geometry.
    pub fn compile(file: &NetFile, bays: usize, rest: RestLengths) -> Result<Net, ModelError> {
        if file.nodes.is_empty() {
            return Err(ModelError::new("nodes", "a net needs at least one node"));
        }
        if file.elements.is_empty() {
            return Err(ModelError::new(
                "elements",
                "a net needs at least one element",
            ));
        }
        let mut index: HashMap<u64, (usize, NodeIndex)> = HashMap::with_capacity(file.nodes.len());
        let mut net = Net {
            free_ids: Vec::new(),
            free_positions: Vec::new(),
            boundary_ids: Vec::new(),
            boundary: Vec::new(),
            elements: Vec::with_capacity(file.elements.len()),
            element_ids: Vec::with_capacity(file.elements.len()),
            groups: Vec::with_capacity(file.elements.len()),
            target_tensions: Vec::with_capacity(file.elements.len()),
        };
        for (i, node) in file.nodes.iter().enumerate() {
            let ix = match (&node.attach, &node.position) {
                (Some(_), Some(_)) => {
                    return Err(ModelError::new(
                        format!("nodes[{i}].position"),
                        format!(
                            "node {} is attached to a batten end, which gives its position; \
                             remove `position`",
                            node.id
                        ),
                    ));
                }
                (None, None) => {
                    return Err(ModelError::new(
                        format!("nodes[{i}]"),
                        format!(
                            "node {} needs a `position` (free node) or an `attach` (boundary node)",
                            node.id
                        ),
                    ));
                }
                (Some(att), None) => {
                    if att.batten < 1 || att.batten > bays {
                        return Err(ModelError::new(
                            format!("nodes[{i}].attach.batten"),
                            format!(
                                "node {}: batten index must be in 1..={bays}, got {}",
                                node.id, att.batten
                            ),
                        ));
                    }
                    net.boundary_ids.push(node.id);
                    net.boundary.push(NodeRef {
                        batten: att.batten,
                        end: att.end,
                    });
                    NodeIndex::Boundary(net.boundary.len() - 1)
                }
                (None, Some(p)) => {
                    finite3(format!("nodes[{i}].position"), p)?;
                    net.free_ids.push(node.id);
                    net.free_positions.push(Vector3::new(p[0], p[1], p[2]));
                    NodeIndex::Free(net.free_positions.len() - 1)
                }
            };
            if let Some((first, _)) = index.insert(node.id, (i, ix)) {
                return Err(ModelError::new(
                    format!("nodes[{i}].id"),
                    format!("duplicate node id {} (also nodes[{first}])", node.id),
                ));
            }
        }
        let mut element_index: HashMap<u64, usize> = HashMap::with_capacity(file.elements.len());
        let mut reached = vec![false; net.free_ids.len()];
        for (i, el) in file.elements.iter().enumerate() {
            if let Some(first) = element_index.insert(el.id, i) {
                return Err(ModelError::new(
                    format!("elements[{i}].id"),
                    format!("duplicate element id {} (also elements[{first}])", el.id),
                ));
            }
            let mut ends = [NodeIndex::Free(0); 2];
            for (s, id) in el.nodes.iter().enumerate() {
                match index.get(id) {
                    Some(&(_, ix)) => ends[s] = ix,
                    None => {
                        return Err(ModelError::new(
                            format!("elements[{i}].nodes[{s}]"),
                            format!("element {}: unknown node id {id}", el.id),
                        ));
                    }
                }
            }
            if el.nodes[0] == el.nodes[1] {
                return Err(ModelError::new(
                    format!("elements[{i}].nodes"),
                    format!("element {} joins node {} to itself", el.id, el.nodes[0]),
                ));
            }
            if !(el.stiffness > 0.0 && el.stiffness <= MAX_STIFFNESS) {
                return Err(ModelError::new(
                    format!("elements[{i}].stiffness"),
                    format!(
                        "element {}: must be a spring constant above 0 and at most \
                         {MAX_STIFFNESS} N/m, got {:?}",
                        el.id, el.stiffness
                    ),
                ));
            }
            let rest_length = match (el.rest_length, rest) {
                (Some(l), _) if l > 0.0 && l <= MAX_NET_LENGTH => l,
                (Some(l), RestLengths::Required) => {
                    return Err(ModelError::new(
                        format!("elements[{i}].rest_length"),
                        format!(
                            "element {}: must be a length above 0 and at most \
                             {MAX_NET_LENGTH} m, got {l:?}",
                            el.id
                        ),
                    ));
                }
                (None, RestLengths::Required) => {
                    return Err(ModelError::new(
                        format!("elements[{i}].rest_length"),
                        format!(
                            "element {}: missing (run `meshdeploy net formfind` to compute rest lengths)",
                            el.id
                        ),
                    ));
                }
                (_, RestLengths::Optional) => f64::NAN,
            };
            if let Some(t) = el.target_tension
                && !(t > 0.0 && t <= MAX_TENSION)
            {
                return Err(ModelError::new(
                    format!("elements[{i}].target_tension"),
                    format!(
                        "element {}: must be a tension above 0 and at most {MAX_TENSION} N, \
                         got {t:?}",
                        el.id
                    ),
                ));
            }
            for ix in ends {
                if let NodeIndex::Free(f) = ix {
                    reached[f] = true;
                }
            }
            net.elements.push(Element {
                a: ends[0],
                b: ends[1],
                stiffness: el.stiffness,
                rest_length,
            });
            net.element_ids.push(el.id);
            net.groups.push(el.group.clone());
            net.target_tensions.push(el.target_tension);
        }
        if let Some(f) = reached.iter().position(|r| !r) {
            let id = net.free_ids[f];
            let (i, _) = index[&id];
            return Err(ModelError::new(
                format!("nodes[{i}]"),
                format!("free node {id} is reached by no element"),
            ));
        }
        let node_path = |f: usize| format!("nodes[{}]", index[&net.free_ids[f]].0);
        net.check_single_elements().map_err(|f| {
            let id = net.free_ids[f];
            let element = net
                .elements
                .iter()
                .zip(&net.element_ids)
                .find(|(e, _)| e.a == NodeIndex::Free(f) || e.b == NodeIndex::Free(f))
                .map_or(0, |(_, &id)| id);
            ModelError::new(
                node_path(f),
                format!(
                    "free node {id} has one element ({element}): no tension can hold it (its \
                     element must be slack, and then nothing fixes its position); give it at \
                     least two more elements or remove it"
                ),
            )
        })?;
        net.check_connected().map_err(|loose| {
            ModelError::new(
                node_path(loose[0]),
                format!(
                    "free nodes {} are joined to no boundary node through the elements: \
                     nothing holds them in place; connect them to a batten end or remove them",
                    id_list(loose.iter().map(|&f| net.free_ids[f]))
                ),
            )
        })?;
        Ok(net)
    }

    /// The first free node with exactly one element, as an error.
    fn check_single_elements(&self) -> Result<(), usize> {
        let mut degree = vec![0usize; self.free_count()];
        for e in &self.elements {
            for end in [e.a, e.b] {
                if let NodeIndex::Free(f) = end {
                    degree[f] += 1;
                }
            }
        }
        match degree.iter().position(|&d| d == 1) {
            Some(f) => Err(f),
            None => Ok(()),
        }
    }

    /// The free nodes no path of elements joins to a boundary node, as an error (their
    /// indices, in file order).
    fn check_connected(&self) -> Result<(), Vec<usize>> {
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); self.free_count()];
        let mut held = vec![false; self.free_count()];
        let mut queue = Vec::new();
        for e in &self.elements {
            match (e.a, e.b) {
                (NodeIndex::Free(a), NodeIndex::Free(b)) => {
                    neighbours[a].push(b);
                    neighbours[b].push(a);
                }
                (NodeIndex::Free(f), NodeIndex::Boundary(_))
                | (NodeIndex::Boundary(_), NodeIndex::Free(f)) => {
                    if !held[f] {
                        held[f] = true;
                        queue.push(f);
                    }
                }
                (NodeIndex::Boundary(_), NodeIndex::Boundary(_)) => {}
            }
        }
        while let Some(f) = queue.pop() {
            for &g in &neighbours[f] {
                if !held[g] {
                    held[g] = true;
                    queue.push(g);
                }
            }
        }
        let loose: Vec<usize> = (0..self.free_count()).filter(|&f| !held[f]).collect();
        if loose.is_empty() { Ok(()) } else { Err(loose) }
    }

    /// Warnings about free nodes whose elements all lie in one plane through them (every
    /// node with two elements, and flat stars) with the boundary nodes at
    /// `boundary_positions` (normally the design angle's): such a node is held across that
    /// plane by the tension of its elements alone (geometric stiffness `sum t/L`), none
    /// while they are slack, so it is in stable equilibrium only while they are taut.
    /// Coplanar means the smallest eigenvalue of the mean of `u u^T` over its element
    /// directions is at most [`COPLANAR_TOLERANCE`]. Empty when no node is.
    pub fn stability_warnings(&self, boundary_positions: &[Vector3<f64>]) -> Vec<String> {
        let position = |end: NodeIndex| match end {
            NodeIndex::Free(f) => self.free_positions[f],
            NodeIndex::Boundary(b) => boundary_positions[b],
        };
        let mut spread = vec![(nalgebra::Matrix3::<f64>::zeros(), 0usize); self.free_count()];
        for e in &self.elements {
            let span = position(e.b) - position(e.a);
            let length = span.norm();
            if length <= 0.0 {
                continue;
            }
            let u = span / length;
            for end in [e.a, e.b] {
                if let NodeIndex::Free(f) = end {
                    spread[f].0 += u * u.transpose();
                    spread[f].1 += 1;
                }
            }
        }
        let flat: Vec<u64> = spread
            .iter()
            .enumerate()
            .filter(|(_, (m, count))| {
                *count > 0
                    && (m / *count as f64)
                        .symmetric_eigenvalues()
                        .iter()
                        .fold(f64::INFINITY, |a, &b| a.min(b))
                        <= COPLANAR_TOLERANCE
            })
            .map(|(f, _)| self.free_ids[f])
            .collect();
        if flat.is_empty() {
            return Vec::new();
        }
        vec![format!(
            "free nodes {}: the elements of each lie in one plane through it, so only their \
             tension holds it across that plane (it has no stiffness there while they are \
             slack)",
            id_list(flat.into_iter())
        )]
    }

    /// Number of free nodes.
    pub fn free_count(&self) -> usize {
        self.free_ids.len()
    }

    /// Writes rest lengths (in element order) back into a file with the same elements.
    pub fn write_rest_lengths(file: &mut NetFile, rest: &[f64]) {
        for (el, &l) in file.elements.iter_mut().zip(rest) {
            el.rest_length = Some(l);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> NetFile {
        serde_json::from_str(
            r#"{"nodes": [{"id": 0, "position": [0.0, 1.0, 0.0]},
                          {"id": 101, "attach": {"batten": 1, "end": "top"}},
                          {"id": 102, "attach": {"batten": 2, "end": "bottom"}}],
                "elements": [{"id": 1, "nodes": [0, 101], "rest_length": 0.7865,
                              "stiffness": 15000.0, "group": "front"},
                             {"id": 2, "nodes": [0, 102], "rest_length": 0.5,
                              "stiffness": 15000.0}]}"#,
        )
        .unwrap()
    }

    #[test]
    fn compiles_a_good_net() {
        let net = small().compile(4, RestLengths::Required).unwrap();
        assert_eq!(net.free_count(), 1);
        assert_eq!(net.boundary.len(), 2);
        assert_eq!(net.elements[0].a, NodeIndex::Free(0));
        assert_eq!(net.elements[1].b, NodeIndex::Boundary(1));
        assert_eq!(net.groups[0], "front");
    }

    #[test]
    fn names_the_bad_field() {
        type Edit = Box<dyn Fn(&mut NetFile)>;
        let cases: Vec<(Edit, &str)> = vec![
            (Box::new(|f| f.nodes[2].id = 101), "nodes[2].id"),
            (Box::new(|f| f.elements[1].id = 1), "elements[1].id"),
            (
                Box::new(|f| f.elements[1].nodes[1] = 7),
                "elements[1].nodes[1]",
            ),
            (
                Box::new(|f| f.elements[1].nodes = [0, 0]),
                "elements[1].nodes",
            ),
            (
                Box::new(|f| f.elements[0].rest_length = Some(0.0)),
                "elements[0].rest_length",
            ),
            (
                Box::new(|f| f.elements[0].rest_length = None),
                "elements[0].rest_length",
            ),
            (
                Box::new(|f| f.elements[1].stiffness = -1.0),
                "elements[1].stiffness",
            ),
            (
                Box::new(|f| f.elements[1].stiffness = f64::INFINITY),
                "elements[1].stiffness",
            ),
            (
                Box::new(|f| f.nodes[1].attach.as_mut().unwrap().batten = 5),
                "nodes[1].attach.batten",
            ),
            (
                Box::new(|f| f.nodes[1].attach.as_mut().unwrap().batten = 0),
                "nodes[1].attach.batten",
            ),
            (
                Box::new(|f| f.nodes[0].position = Some([0.0, f64::NAN, 0.0])),
                "nodes[0].position[1]",
            ),
            (
                Box::new(|f| {
                    f.nodes.push(NetNode {
                        id: 9,
                        position: Some([0.0; 3]),
                        attach: None,
                    })
                }),
                "nodes[3]",
            ),
        ];
        for (edit, path) in cases {
            let mut f = small();
            edit(&mut f);
            let err = f.compile(4, RestLengths::Required).unwrap_err();
            assert_eq!(err.path, path, "{err}");
        }
    }

    /// A free node between two batten ends, plus `extra` elements.
    fn with(extra: &str, nodes: &str) -> NetFile {
        serde_json::from_str(&format!(
            r#"{{"nodes": [{{"id": 0, "position": [0.0, 1.0, 0.0]}},
                          {{"id": 101, "attach": {{"batten": 1, "end": "top"}}}},
                          {{"id": 102, "attach": {{"batten": 2, "end": "bottom"}}}}{nodes}],
                "elements": [{{"id": 1, "nodes": [0, 101], "rest_length": 0.5,
                               "stiffness": 15000.0}},
                             {{"id": 2, "nodes": [0, 102], "rest_length": 0.5,
                               "stiffness": 15000.0}}{extra}]}}"#
        ))
        .unwrap()
    }

    #[test]
    fn a_free_node_with_one_element_is_refused_naming_it() {
        let f = with(
            r#", {"id": 3, "nodes": [7, 101], "rest_length": 0.5, "stiffness": 1.0}"#,
            r#", {"id": 7, "position": [1.0, 1.0, 0.0]}"#,
        );
        let e = f.compile(4, RestLengths::Required).unwrap_err();
        assert_eq!(e.path, "nodes[3]");
        assert!(
            e.message.starts_with("free node 7 has one element (3)"),
            "{e}"
        );
    }

    #[test]
    fn a_part_joined_to_no_boundary_node_is_refused_naming_its_nodes() {
        // A triangle of free nodes 7, 8, 9 floating beside the net.
        let element = |id: u64, a: u64, b: u64| {
            format!(
                r#", {{"id": {id}, "nodes": [{a}, {b}], "rest_length": 0.5, "stiffness": 1.0}}"#
            )
        };
        let f = with(
            &[element(3, 7, 8), element(4, 8, 9), element(5, 9, 7)].concat(),
            r#", {"id": 7, "position": [1.0, 1.0, 0.0]}, {"id": 8, "position": [1.0, 2.0, 0.0]},
                {"id": 9, "position": [2.0, 1.0, 0.0]}"#,
        );
        let e = f.compile(4, RestLengths::Required).unwrap_err();
        assert_eq!(e.path, "nodes[3]");
        assert!(
            e.message
                .starts_with("free nodes 7, 8, 9 are joined to no boundary node"),
            "{e}"
        );
    }

    #[test]
    fn coplanar_free_nodes_are_warned_about_by_id() {
        let f = with("", "");
        let net = f.compile(4, RestLengths::Required).unwrap();
        // Node 0 has two elements: always in one plane through it.
        let boundary = [Vector3::new(1.0, 1.6, 0.0), Vector3::new(-1.0, 0.0, 0.3)];
        let warnings = net.stability_warnings(&boundary);
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].starts_with("free nodes 0: "), "{warnings:?}");
        // A third element out of that plane: no warning.
        let f = with(
            r#", {"id": 3, "nodes": [0, 103], "rest_length": 0.5, "stiffness": 1.0}"#,
            r#", {"id": 103, "attach": {"batten": 3, "end": "top"}}"#,
        );
        let net = f.compile(4, RestLengths::Required).unwrap();
        let mut boundary = boundary.to_vec();
        boundary.push(Vector3::new(0.0, 1.0, 1.0));
        assert!(net.stability_warnings(&boundary).is_empty());
        // ... and one in it (the plane through node 0 spanned by the first two): warned.
        let (a, b) = (
            boundary[0] - Vector3::new(0.0, 1.0, 0.0),
            boundary[1] - Vector3::new(0.0, 1.0, 0.0),
        );
        boundary[2] = Vector3::new(0.0, 1.0, 0.0) + 0.7 * a - 0.2 * b;
        let warnings = net.stability_warnings(&boundary);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
    }
}
