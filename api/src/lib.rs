//! # OGA wire types
//!
//! The serde types that cross a process boundary: the job spec a CAM post-processor submits and
//! the reports the worker prints. Every object rejects unknown fields; [`JobSpec::from_json`]
//! names the offending field of a malformed document, and [`JobSpec::validate`] every
//! out-of-range value.
//!
//! ## Layout
//! - [`spec`]: the job spec (machine, tool, trajectory, search options, reference gains).
//! - [`wire`]: the HTTP API's bodies (jobs, leases, heartbeats, problems).
//! - [`report`]: the typed report of a job, written by the verify task, read by everything else.
//! - `client` (feature `client`): a blocking HTTP client of the API, for workers, tools and
//!   tests; the server does not link it.
//! - [`figures`]: the per-sample series of a finished job that its plots show.
//! - [`export`]: schedule exports (CSV, LinuxCNC halstreamer + HAL) and their readers.
//! - [`workflow`]: the job's task graph as a pure function, which the server's store and
//!   `oga-worker run` both walk.
//! - [`identification`]: drive parameters fitted to a recorded trace, and their merge into a
//!   machine profile.

#[cfg(feature = "client")]
pub mod client;
pub mod export;
pub mod figures;
pub mod identification;
pub mod report;
pub mod spec;
pub mod wire;
pub mod workflow;

pub use spec::{JobSpec, MachineSpec, PartialAxes, TrajectorySpec};
