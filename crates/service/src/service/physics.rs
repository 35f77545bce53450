//! [`PhysicsEngine`]: the service's [`Engine`] over [`meshdeploy_engine`], the engine of
//! `meshdeploy run`, so a job means the same thing on the command line and in the service.
//!
//! - Preparation parses the job once ([`JobSpec::from_json`], JSON-path errors) and
//!   prepares it ([`PreparedJob::new`]: every value checked, a generated net generated);
//!   a job whose `elastic` names a net file (`{"cable_net": {"file": ...}}`) is refused
//!   with its own message, since a file path means nothing to a server on another machine,
//!   and so is a selection of more than [`MAX_HISTORIES`] tension histories.
//! - A job whose estimated memory or result ([`PreparedJob::cost`]) is beyond the
//!   server's [`Budgets`] is refused at submission, naming the field to change.
//! - The parameter hash is [`parameter_hash`] of `JobSpec::normalized()` and
//!   [`MODEL_VERSION`].
//! - The stored summary drops the job's label (`name`): results are shared by every job
//!   with the same hash, whatever its label; the label stays on the job record.

use serde_json::Value;

use super::engine::{
    Computed, Engine, InvalidJob, NetStateFailure, Prepared, RunFailure, RunHooks, parameter_hash,
};
use meshdeploy_engine::cost::{
    ACTUAL_COLUMNS, COLUMNS, Cost, RESULT_PER_VALUE, cost, human_bytes, net_elements_bound,
};
use meshdeploy_engine::net_state::{NetState, NetStateError};
use meshdeploy_engine::spec::{ElasticSpec, MAX_SAMPLES};
use meshdeploy_engine::{
    EngineError, JobError, JobSpec, MODEL_VERSION, PreparedJob, Progress, RunContext,
};

/// The physics engine of `meshdeploy run`, with the budgets a job must fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhysicsEngine {
    budgets: Budgets,
}

impl Default for PhysicsEngine {
    /// The budgets of [`Budgets::for_workers`] for as many workers as cores.
    fn default() -> Self {
        let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(Budgets::for_workers(workers))
    }
}

impl PhysicsEngine {
    pub fn new(budgets: Budgets) -> Self {
        Self { budgets }
    }

    /// Refuses a job whose estimated memory or result (`cost`, see [`PreparedJob::cost`])
    /// is beyond the budgets, naming the field that decides it.
    fn admit(&self, cost: Cost) -> Result<(), InvalidJob> {
        let b = &self.budgets;
        if cost.memory > b.max_job_memory {
            return Err(InvalidJob {
                path: cost.memory_field.into(),
                message: format!(
                    "the job would need about {} of memory, more than this server allows a \
                     job ({}, --max-job-memory): ask for fewer samples, a coarser plan grid or \
                     a smaller net",
                    human_bytes(cost.memory),
                    human_bytes(b.max_job_memory)
                ),
            });
        }
        if cost.result > b.max_result_bytes {
            return Err(InvalidJob {
                path: "samples".into(),
                message: format!(
                    "the result would take about {}, more than this server stores for a job \
                     ({}, --max-result-bytes): ask for fewer samples",
                    human_bytes(cost.result),
                    human_bytes(b.max_result_bytes)
                ),
            });
        }
        Ok(())
    }
}

/// What one job may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Budgets {
    /// Estimated peak memory of a job [bytes].
    pub max_job_memory: u64,
    /// Estimated stored result of a job [bytes].
    pub max_result_bytes: u64,
}

/// The default result budget: the result of the documented maximum of samples with every
/// column (the actual motion's too), and the summary.
pub const DEFAULT_MAX_RESULT_BYTES: u64 =
    RESULT_PER_VALUE * MAX_SAMPLES as u64 * (COLUMNS + ACTUAL_COLUMNS) + (64 << 20);

impl Budgets {
    /// Half the machine's memory shared by `workers` (at least one), and
    /// [`DEFAULT_MAX_RESULT_BYTES`].
    pub fn for_workers(workers: usize) -> Self {
        Self {
            max_job_memory: machine_memory() / 2 / workers.max(1) as u64,
            max_result_bytes: DEFAULT_MAX_RESULT_BYTES,
        }
    }
}

/// The machine's memory [bytes] (`MemTotal` of `/proc/meminfo`; 8 GiB where there is
/// none).
pub fn machine_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find_map(|l| l.strip_prefix("MemTotal:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or(8 << 30, |kb| kb * 1024)
}

fn invalid(e: JobError) -> InvalidJob {
    InvalidJob {
        path: e.path,
        message: e.message,
    }
}

/// Refuses net files: the server cannot read the client's files.
fn reject_net_file(spec: &JobSpec) -> Result<(), InvalidJob> {
    match &spec.elastic {
        ElasticSpec::CableNet(net) if net.file.is_some() => Err(InvalidJob {
            path: "elastic.cable_net.file".into(),
            message: "a net file can only be read by `meshdeploy run` on the machine that has \
                      it; the service needs the net inline in the job"
                .into(),
        }),
        _ => Ok(()),
    }
}

/// Most element tension histories a job's summary carries in the service: with about 30-40
/// solved angles, some 10 MB of JSON. (`"all"` on a 1e5-element net would be about 300 MB
/// in one stored summary, over the gRPC message limit.) `meshdeploy run` has no limit.
pub const MAX_HISTORIES: usize = 20_000;

/// Memory of a prepared net per element, for [`Engine::size_hint`] [bytes]: the net file's
/// element and node, and the compiled net's element, free node and index entries.
const BYTES_PER_ELEMENT: usize = 400;

/// Refuses a tension selection of more than [`MAX_HISTORIES`] elements.
fn limit_histories(job: &PreparedJob) -> Result<(), InvalidJob> {
    let Some(net) = job.net() else {
        return Ok(());
    };
    let n = net.selected_elements();
    if n > MAX_HISTORIES {
        return Err(InvalidJob {
            path: "elastic.cable_net.tensions".into(),
            message: format!(
                "selects the tension histories of {n} elements; the service returns at most \
                 {MAX_HISTORIES} in a job's summary: select a group or ids, or run the job \
                 with `meshdeploy run`"
            ),
        });
    }
    Ok(())
}

impl Engine for PhysicsEngine {
    type Job = PreparedJob;

    fn prepare(&self, job_json: &str) -> Result<Prepared<PreparedJob>, InvalidJob> {
        let spec = JobSpec::from_json(job_json).map_err(invalid)?;
        reject_net_file(&spec)?;
        // Before a generated net is generated, with a bound of its size; then exactly.
        self.admit(cost(&spec, net_elements_bound(&spec)))?;
        let job = PreparedJob::new(spec).map_err(invalid)?;
        limit_histories(&job)?;
        self.admit(job.cost())?;
        let normalized = serde_json::to_value(job.spec().normalized()).map_err(|e| InvalidJob {
            path: String::new(),
            message: format!("the job cannot be normalised: {e}"),
        })?;
        Ok(Prepared {
            hash: parameter_hash(&normalized, MODEL_VERSION),
            name: job.spec().name.clone(),
            job,
        })
    }

    fn run(&self, job: &PreparedJob, hooks: &RunHooks) -> Result<Computed, RunFailure> {
        let progress = |p: Progress| (hooks.progress)(p.phase, p.fraction);
        let ctx = RunContext {
            progress: &progress,
            cancel: hooks.cancel,
        };
        match job.run(&ctx) {
            Ok(mut out) => {
                out.summary.name = None;
                let encoding =
                    |e: serde_json::Error| RunFailure::Failed(format!("encoding the summary: {e}"));
                let mut summary = serde_json::to_value(&out.summary).map_err(encoding)?;
                // The service's one JSON result is the summary: the net's tension
                // histories (asked for by `elastic.cable_net.tensions`) go in it.
                if let (Some(h), Value::Object(map)) = (&out.net_tensions, &mut summary) {
                    map.insert(
                        "net_tensions".into(),
                        serde_json::to_value(h).map_err(encoding)?,
                    );
                }
                Ok(Computed {
                    summary,
                    series: out.series,
                })
            }
            Err(EngineError::Cancelled) => Err(RunFailure::Cancelled),
            Err(e) => Err(RunFailure::Failed(e.to_string())),
        }
    }

    fn size_hint(&self, job: &PreparedJob) -> usize {
        job.net()
            .map_or(0, |net| net.elements() * BYTES_PER_ELEMENT)
    }

    fn net_state(
        &self,
        job: &PreparedJob,
        phi_deg: f64,
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Result<NetState, NetStateFailure> {
        let ctx = RunContext {
            progress: &|_| {},
            cancel,
        };
        job.net_state(phi_deg, &ctx).map_err(|e| match e {
            NetStateError::NoNet(_) => NetStateFailure::NoNet(e.to_string()),
            NetStateError::Angle(e) => NetStateFailure::Angle(invalid(e)),
            NetStateError::Engine(EngineError::Cancelled) => NetStateFailure::Cancelled,
            NetStateError::Engine(e) => NetStateFailure::Failed(e.to_string()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/paper-18-bay.json"
        ))
        .expect("example file")
    }

    #[test]
    fn hash_ignores_label_and_damping_unit_spelling() {
        let e = PhysicsEngine::default();
        let a = e.prepare(&paper()).unwrap();
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        v["name"] = Value::String("another label".into());
        // 1 N*m/(deg/s) = 180/pi N*m*s/rad: the same damping in SI.
        v["damping"] =
            serde_json::json!({"hinge": 180.0 / std::f64::consts::PI, "unit": "N*m*s/rad"});
        let b = e.prepare(&v.to_string()).unwrap();
        assert_eq!(a.hash, b.hash);
        assert_eq!(b.name.as_deref(), Some("another label"));
        v["samples"] = Value::from(1002);
        assert_ne!(e.prepare(&v.to_string()).unwrap().hash, a.hash);
    }

    #[test]
    fn a_net_jobs_tension_histories_are_in_its_summary() {
        let job = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/paper-12-bay-net.json"
        ))
        .expect("example file");
        let mut v: Value = serde_json::from_str(&job).unwrap();
        v["elastic"]["cable_net"]["tensions"] = serde_json::json!({"ids": [1, 61]});
        v["samples"] = Value::from(101);
        let e = PhysicsEngine::default();
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let hooks = RunHooks {
            progress: &|_, _| {},
            cancel: &cancel,
        };
        let with = e
            .run(&e.prepare(&v.to_string()).unwrap().job, &hooks)
            .unwrap();
        let h = &with.summary["net_tensions"];
        let phi = h["phi"].as_array().unwrap();
        let solved = with.summary["cable_net"]["solved_angles"].as_u64().unwrap();
        assert_eq!(phi.len() as u64, solved);
        assert_eq!(h["t"].as_array().unwrap().len(), phi.len());
        let elements = h["elements"].as_object().unwrap();
        assert_eq!(elements.keys().collect::<Vec<_>>(), ["1", "61"]);
        for series in elements.values() {
            let series = series.as_array().unwrap();
            assert_eq!(series.len(), phi.len());
            assert!(series.iter().all(|t| t.as_f64().unwrap() >= 0.0));
        }
        // At 90 deg (the last angle) the tensions are the form-found ones: taut.
        assert!(elements["1"][phi.len() - 1].as_f64().unwrap() > 0.0);
        // The selection is part of the parameters: a job without it hashes differently
        // and its summary has no histories.
        let plain = v.clone();
        v["elastic"]["cable_net"]["tensions"] = Value::from("none");
        assert_ne!(
            e.prepare(&plain.to_string()).unwrap().hash,
            e.prepare(&v.to_string()).unwrap().hash
        );
        let without = e
            .run(&e.prepare(&v.to_string()).unwrap().job, &hooks)
            .unwrap();
        assert!(without.summary.get("net_tensions").is_none());
    }

    /// A selection of more histories than a summary may carry is refused at submission,
    /// by field; a group of the same net within the limit is accepted. The 34,933-element
    /// net of 40 rings (246 bays) is generated, not form-found, to count.
    #[test]
    fn too_many_tension_histories_are_refused() {
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        let bays = 246;
        v["truss"]["bays"] = Value::from(bays);
        v["truss"]["longeron_length"] =
            Value::from(4.8 * (std::f64::consts::PI / bays as f64).sin());
        v["elastic"] = serde_json::json!({"cable_net": {
            "generate": {"rings": 40, "focal_length": 1.5}, "tensions": "all"}});
        let e = PhysicsEngine::default()
            .prepare(&v.to_string())
            .unwrap_err();
        assert_eq!(e.path, "elastic.cable_net.tensions");
        assert!(e.message.contains("34933 elements"), "{e}");
        v["elastic"]["cable_net"]["tensions"] = serde_json::json!({"group": "tie"});
        PhysicsEngine::default().prepare(&v.to_string()).unwrap();
        // A misspelt group of a generated net is refused at submission too, before any
        // form finding.
        v["elastic"]["cable_net"]["tensions"] = serde_json::json!({"group": "ties"});
        let e = PhysicsEngine::default()
            .prepare(&v.to_string())
            .unwrap_err();
        assert_eq!(e.path, "elastic.cable_net.tensions.group");
    }

    #[test]
    fn net_files_and_bad_fields_are_refused_by_name() {
        let e = PhysicsEngine::default();
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        v["elastic"] = serde_json::json!({"cable_net": {"file": "net.json"}});
        assert_eq!(
            e.prepare(&v.to_string()).unwrap_err().path,
            "elastic.cable_net.file"
        );
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        v["truss"]["bays"] = Value::from(17);
        assert_eq!(e.prepare(&v.to_string()).unwrap_err().path, "truss.bays");
    }

    /// A job beyond the budgets is refused at submission with the field that decides it and
    /// the budget named; the default result budget admits the documented maximum of samples.
    #[test]
    fn jobs_beyond_the_budgets_are_refused_by_cost() {
        let small = PhysicsEngine::new(Budgets {
            max_job_memory: 32 << 20,
            max_result_bytes: 32 << 20,
        });
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        small.prepare(&v.to_string()).expect("the paper's job fits");
        v["samples"] = Value::from(5_000_000);
        let e = small.prepare(&v.to_string()).unwrap_err();
        assert_eq!(e.path, "samples");
        assert!(e.message.contains("--max-job-memory"), "{}", e.message);
        let roomy = PhysicsEngine::new(Budgets {
            max_job_memory: u64::MAX,
            max_result_bytes: 32 << 20,
        });
        let e = roomy.prepare(&v.to_string()).unwrap_err();
        assert_eq!(e.path, "samples");
        assert!(e.message.contains("--max-result-bytes"), "{}", e.message);
        // A big generated net: the rings decide.
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        v["truss"]["bays"] = Value::from(132);
        v["truss"]["longeron_length"] = Value::from(4.8 * (std::f64::consts::PI / 132.0).sin());
        v["elastic"] = serde_json::json!({"cable_net": {"generate": {
            "rings": 21, "focal_length": 3.0}}});
        let Err(e) = small.prepare(&v.to_string()) else {
            panic!("a 9,967-element net is beyond 32 MiB");
        };
        assert_eq!(e.path, "elastic.cable_net.generate.rings", "{}", e.message);
        // The documented maximum of samples, every column, fits the default result budget.
        let mut v: Value = serde_json::from_str(&paper()).unwrap();
        v["samples"] = Value::from(MAX_SAMPLES);
        v["actual_motion"] = Value::from(true);
        let spec = JobSpec::from_json(&v.to_string()).unwrap();
        let estimate = cost(&spec, 0);
        assert!(estimate.result <= DEFAULT_MAX_RESULT_BYTES);
        assert!(estimate.result > DEFAULT_MAX_RESULT_BYTES / 2);
    }
}
