//! A job parsed and checked once, ready to run: [`PreparedJob`].
//!
//! Preparing checks every value of the spec and prepares its cable net (an inline net
//! compiled, a generated net generated; see [`crate::net`]). Whoever runs jobs (the
//! command line, the service's workers) prepares each job once and runs the prepared job,
//! so a job is never parsed, validated or generated twice on its way to a result.

use crate::net::{self, PreparedNet};
use crate::spec::{ElasticSpec, JobSpec};
use crate::{EngineError, JobError, RunContext, RunOutput};
use meshdeploy_model::motion::Motion;

/// A job ready to run: its spec, its motion and its prepared net.
///
/// ```
/// use meshdeploy_engine::{PreparedJob, RunContext};
///
/// let job = PreparedJob::from_json(r#"{
///     "truss": {"bays": 18, "batten_length": 1.6, "longeron_length": 0.8335,
///               "masses": {"batten": 0.168, "longeron": 0.0875, "diagonal": 0.24,
///                          "hinge_3d": 0.36, "hinge_5d": 0.48, "sleeve": 0.1}},
///     "motion": {"three_stage": {"duration": 100}},
///     "samples": 101
/// }"#).unwrap();
/// let out = job.run(&RunContext::silent()).unwrap();
/// assert_eq!(out.summary.samples, 101);
/// // Drive work = change of kinetic energy (no net, damping or gravity here), to the
/// // quadrature's accuracy: the residual [J] is tiny against the peak kinetic energy.
/// let evaluation = out.summary.evaluated().expect("a predesigned motion is evaluated");
/// let peak = evaluation.peak_kinetic_energy.value;
/// assert!(peak > 0.05 && evaluation.energy_balance_residual.abs() < 1e-9 * peak);
/// ```
#[derive(Debug)]
pub struct PreparedJob {
    spec: JobSpec,
    motion: Motion,
    net: Option<PreparedNet>,
}

/// How often a prepared job's net was generated and form-found (each 0 or 1; a test of
/// the service counts them over every job it prepares).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NetCounts {
    /// Calls of the net generator.
    pub generations: usize,
    /// Form findings of a generated net.
    pub form_findings: usize,
}

impl PreparedJob {
    /// Parses and prepares a JSON job. A `file` net reference is refused: the command line
    /// resolves it first ([`JobSpec::resolve_files`]), then calls [`PreparedJob::new`].
    pub fn from_json(json: &str) -> Result<Self, JobError> {
        Self::new(JobSpec::from_json(json)?)
    }

    /// Checks every value of `spec` and prepares its net. Errors name the field by its
    /// JSON path.
    pub fn new(spec: JobSpec) -> Result<Self, JobError> {
        let motion = spec.validate_except_net()?;
        let net = prepare_net(&spec, &motion)?;
        Ok(Self { spec, motion, net })
    }

    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }

    /// The job's predesigned motion.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// The prepared cable net, for a job with one.
    pub fn net(&self) -> Option<&PreparedNet> {
        self.net.as_ref()
    }

    /// How often this job's net was generated and form-found so far.
    pub fn net_counts(&self) -> NetCounts {
        let (generations, form_findings) = self.net.as_ref().map_or((0, 0), PreparedNet::counts);
        NetCounts {
            generations,
            form_findings,
        }
    }

    /// Runs the job (see [`crate::run`] for what a run computes).
    pub fn run(&self, ctx: &RunContext) -> Result<RunOutput, EngineError> {
        crate::run::run_prepared(&self.spec, &self.motion, self.net.as_ref(), ctx)
    }
}

/// The prepared net of a job with a `cable_net`, `None` for other elastic models. A net
/// file reference still unresolved is an error here.
pub(crate) fn prepare_net(
    spec: &JobSpec,
    motion: &Motion,
) -> Result<Option<PreparedNet>, JobError> {
    let ElasticSpec::CableNet(net) = &spec.elastic else {
        return Ok(None);
    };
    match net::prepare(net, &spec.truss, motion)? {
        Some(prepared) => Ok(Some(prepared)),
        None => Err(net::unresolved_file()),
    }
}
