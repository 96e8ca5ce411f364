//! # OGA wire types
//!
//! The serde types that cross a process boundary: the job spec a CAM post-processor submits and
//! the reports the worker prints. Every object rejects unknown fields; [`JobSpec::from_json`]
//! names the offending field of a malformed document, and [`JobSpec::validate`] every
//! out-of-range value.
//!
//! ## Layout
//! - [`spec`]: the job spec (machine, tool, trajectory, search options, reference gains).

pub mod spec;

pub use spec::{JobSpec, MachineSpec, PartialAxes, TrajectorySpec};
