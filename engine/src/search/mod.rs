//! Receding-horizon gain search (DESIGN §8).

pub mod options;

pub use options::{Case, SearchOptions};
