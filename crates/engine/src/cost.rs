//! What a job will take before it runs: its peak memory and the size of its stored result,
//! estimated from its sizes (samples and series columns, net elements, plan grid), so that
//! a server can refuse a job beyond its budgets at submission, with the field to change,
//! instead of running out of memory or storage while computing it.
//!
//! The figures per item are measured on the release build and rounded up: the paper's job
//! with the actual motion at 10^6 samples (21 columns) peaks at 472 MB of resident memory
//! (22.5 bytes a value: the columns and their JSON text) and writes 325 MB of JSON (15.5
//! bytes a value); generated nets of 967 and 9,967 elements peak at 8.5 and 31 MB (2.5 kB
//! an element).

use crate::spec::{ElasticSpec, JobSpec, MotionSpec};
use crate::{PreparedJob, plan};

/// Memory of one series value while a run assembles and encodes its result [bytes].
pub const MEMORY_PER_VALUE: u64 = 32;

/// Stored size of one series value (JSON text) [bytes].
pub const RESULT_PER_VALUE: u64 = 20;

/// Memory of one net element while the net's deployment curve is solved [bytes].
pub const MEMORY_PER_ELEMENT: u64 = 4096;

/// Memory of one grid point of a `min_time` plan (nodes, sets, motion) [bytes].
pub const MEMORY_PER_PLAN_POINT: u64 = 1024;

/// Memory of one grid point of a `closest` plan: its speed levels with their least and
/// greatest successors and predecessors [bytes].
pub const MEMORY_PER_CLOSEST_POINT: u64 = 4 * 8 * (2 * plan_levels() + 2);

const fn plan_levels() -> u64 {
    meshdeploy_model::plan::LEVELS as u64
}

/// A run's fixed memory: the model, the truss, buffers [bytes].
pub const MEMORY_BASE: u64 = 16 << 20;

/// Series columns of every run (`t` to `feasible`).
pub const COLUMNS: u64 = 14;

/// Series columns the actual motion adds.
pub const ACTUAL_COLUMNS: u64 = 7;

/// A job's estimated peak memory and stored result, and the field that decides each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cost {
    /// Peak memory of the run [bytes].
    pub memory: u64,
    /// The job's field that contributes most to `memory`.
    pub memory_field: &'static str,
    /// The stored result: series and summary [bytes].
    pub result: u64,
}

impl PreparedJob {
    /// The job's estimated cost (see the module documentation).
    pub fn cost(&self) -> Cost {
        cost(self.spec(), self.net().map_or(0, |n| n.elements()))
    }
}

/// The cost of `spec` with a net of `elements` elements (0 without a net).
pub fn cost(spec: &JobSpec, elements: usize) -> Cost {
    let columns = COLUMNS
        + if spec.actual_motion {
            ACTUAL_COLUMNS
        } else {
            0
        };
    let values = spec.samples as u64 * columns;
    let series = values * MEMORY_PER_VALUE;
    let net = elements as u64 * MEMORY_PER_ELEMENT;
    let planning = match &spec.motion {
        MotionSpec::Plan(p) => {
            let points = p.grid.unwrap_or(plan::DEFAULT_GRID) as u64;
            points
                * match p.objective {
                    plan::Objective::MinTime => MEMORY_PER_PLAN_POINT,
                    plan::Objective::Closest => MEMORY_PER_CLOSEST_POINT,
                }
        }
        _ => 0,
    };
    let net_field = match &spec.elastic {
        ElasticSpec::CableNet(n) if n.generate.is_some() => "elastic.cable_net.generate.rings",
        _ => "elastic.cable_net.net.elements",
    };
    let memory_field = [
        (series, "samples"),
        (net, net_field),
        (planning, "motion.plan.grid"),
    ]
    .into_iter()
    .max_by_key(|c| c.0)
    .map_or("samples", |c| c.1);
    // Tension histories: a value per solved angle (some 40) of every element, a bound of
    // any selection.
    let histories = 40 * 24 * elements as u64;
    Cost {
        memory: MEMORY_BASE + series + net + planning,
        memory_field,
        result: values * RESULT_PER_VALUE + histories,
    }
}

/// An upper bound of the net's elements from the job alone, before a generated net is
/// generated: the net's own count, or `21 (R + 1)^2` for `R` rings (the generator's
/// hexagonal front and rear nets and their ties; 1,029 against 967 elements at 6 rings,
/// 44,436 against 44,023 at 45).
pub fn net_elements_bound(spec: &JobSpec) -> usize {
    match &spec.elastic {
        ElasticSpec::CableNet(n) => match (&n.net, &n.generate) {
            (Some(net), _) => net.elements.len(),
            (None, Some(g)) => g.elements_bound(),
            (None, None) => 0,
        },
        _ => 0,
    }
}

/// `bytes` for people: `512 B`, `3.2 MiB`, `8.0 GiB`.
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit < UNITS.len() - 1 {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}

/// Parses a size: bytes, or a number with `K`, `M`, `G`, `T` (powers of 1024, optionally
/// `KiB`, `MB`, ...), e.g. `8GiB`, `512M`, `1.5G`.
pub fn parse_bytes(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let number: f64 = number
        .parse()
        .map_err(|_| format!("{text:?} is not a size (e.g. 8GiB, 512M, 1000000)"))?;
    let power = match unit
        .trim()
        .trim_end_matches(['B', 'b'])
        .trim_end_matches('i')
    {
        "" => 0,
        "K" | "k" => 1,
        "M" | "m" => 2,
        "G" | "g" => 3,
        "T" | "t" => 4,
        _ => return Err(format!("{text:?}: unknown unit {unit:?} (K, M, G or T)")),
    };
    let bytes = number * 1024f64.powi(power);
    if bytes.is_finite() && bytes >= 0.0 && bytes < u64::MAX as f64 {
        Ok(bytes as u64)
    } else {
        Err(format!("{text:?} is not a size in range"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound from the job alone covers the generated net.
    #[test]
    fn the_element_bound_covers_the_generated_net() {
        let path = format!(
            "{}/../../examples/paper-18-bay-net.json",
            env!("CARGO_MANIFEST_DIR")
        );
        let spec: JobSpec = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let bound = net_elements_bound(&spec);
        let job = PreparedJob::new(spec).unwrap();
        let elements = job.net().unwrap().elements();
        assert!(
            elements <= bound && bound <= 2 * elements,
            "{elements} elements, bound {bound}"
        );
    }

    #[test]
    fn sizes_parse_and_print() {
        assert_eq!(parse_bytes("1000"), Ok(1000));
        assert_eq!(parse_bytes("8GiB"), Ok(8 << 30));
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("1.5 G"), Ok(3 << 29));
        assert!(parse_bytes("lots").is_err() && parse_bytes("5 parsecs").is_err());
        assert_eq!(human_bytes(512), "512 B");
        assert_eq!(human_bytes(8 << 30), "8.0 GiB");
    }

    /// The estimate covers what a run really takes: the series the paper's job produces,
    /// encoded as the service stores them, is within the estimated result size.
    #[test]
    fn the_estimate_covers_the_result() {
        let path = format!(
            "{}/../../examples/paper-18-bay.json",
            env!("CARGO_MANIFEST_DIR")
        );
        let mut spec: JobSpec =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        spec.samples = 20_001;
        spec.actual_motion = true;
        let job = PreparedJob::new(spec).unwrap();
        let cost = job.cost();
        let out = job.run(&crate::RunContext::silent()).unwrap();
        let stored = serde_json::to_string(&out.series).unwrap().len() as u64
            + serde_json::to_string(&out.summary).unwrap().len() as u64;
        assert_eq!(out.series.columns().len() as u64, COLUMNS + ACTUAL_COLUMNS);
        assert!(
            stored <= cost.result && cost.result <= 3 * stored,
            "{stored} bytes against {}",
            cost.result
        );
        assert_eq!(cost.memory_field, "samples");
    }
}
