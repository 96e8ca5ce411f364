//! The five machine axes of a table-table five-axis machine, a container holding one value per
//! axis, and the position-loop gains of one axis.

use crate::error::FieldError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::{Index, IndexMut};

/// A machine axis. `X Y Z` are linear (positions in mm), `A C` rotary (positions in rad).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    X,
    Y,
    Z,
    A,
    C,
}

impl Axis {
    /// All axes in the fixed order used for arrays of axis positions `[X, Y, Z, A, C]`.
    pub const ALL: [Axis; 5] = [Axis::X, Axis::Y, Axis::Z, Axis::A, Axis::C];

    /// Position of the axis in `[X, Y, Z, A, C]`.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether the axis turns (positions in rad) rather than translates (positions in mm).
    pub fn is_rotary(self) -> bool {
        matches!(self, Axis::A | Axis::C)
    }

    /// Lower-case name, as used in JSON keys and CSV headers.
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
            Axis::Z => "z",
            Axis::A => "a",
            Axis::C => "c",
        }
    }

    /// Parses `x`/`X` … `c`/`C`.
    pub fn parse(s: &str) -> Option<Axis> {
        Axis::ALL
            .into_iter()
            .find(|a| a.name().eq_ignore_ascii_case(s))
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Axis::X => "X",
            Axis::Y => "Y",
            Axis::Z => "Z",
            Axis::A => "A",
            Axis::C => "C",
        })
    }
}

/// One value per machine axis, serialised as an object with keys `x y z a c`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerAxis<T> {
    pub x: T,
    pub y: T,
    pub z: T,
    pub a: T,
    pub c: T,
}

impl<T> PerAxis<T> {
    /// Builds the container from a function of the axis.
    pub fn from_fn(mut f: impl FnMut(Axis) -> T) -> Self {
        PerAxis {
            x: f(Axis::X),
            y: f(Axis::Y),
            z: f(Axis::Z),
            a: f(Axis::A),
            c: f(Axis::C),
        }
    }

    /// Applies `f` to every value.
    pub fn map<U>(&self, mut f: impl FnMut(Axis, &T) -> U) -> PerAxis<U> {
        PerAxis::from_fn(|a| f(a, &self[a]))
    }

    /// Axis and value pairs in `[X, Y, Z, A, C]` order.
    pub fn iter(&self) -> impl Iterator<Item = (Axis, &T)> {
        Axis::ALL.into_iter().map(move |a| (a, &self[a]))
    }
}

impl<T> Index<Axis> for PerAxis<T> {
    type Output = T;
    fn index(&self, axis: Axis) -> &T {
        match axis {
            Axis::X => &self.x,
            Axis::Y => &self.y,
            Axis::Z => &self.z,
            Axis::A => &self.a,
            Axis::C => &self.c,
        }
    }
}

impl<T> IndexMut<Axis> for PerAxis<T> {
    fn index_mut(&mut self, axis: Axis) -> &mut T {
        match axis {
            Axis::X => &mut self.x,
            Axis::Y => &mut self.y,
            Axis::Z => &mut self.z,
            Axis::A => &mut self.a,
            Axis::C => &mut self.c,
        }
    }
}

/// Position-loop gains of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Proportional gain `KP`, (m/min)/mm for linear axes, (rad/min)/mrad for rotary axes.
    pub kp: f64,
    /// Velocity feed-forward gain `KF`, dimensionless (1 = full feed-forward).
    pub kf: f64,
}

impl Gains {
    /// Checks both gains against admissible ranges (Eq. 20); the error names `kp` or `kf`.
    pub fn validate_in(&self, kp_range: [f64; 2], kf_range: [f64; 2]) -> Result<(), FieldError> {
        for (field, v, r) in [("kp", self.kp, kp_range), ("kf", self.kf, kf_range)] {
            if !v.is_finite() {
                return Err(FieldError::new(
                    field,
                    format!("must be a finite number, got {v}"),
                ));
            }
            if v < r[0] - 1e-12 || v > r[1] + 1e-12 {
                return Err(FieldError::new(
                    field,
                    format!("{v} lies outside the admissible range [{}, {}]", r[0], r[1]),
                ));
            }
        }
        Ok(())
    }
}

/// Largest coordinate of a tool-tip position or a linear machine axis, mm (100 m, far beyond any
/// machine's travel: it only keeps the planner's fine grid finite).
pub const MAX_COORDINATE_MM: f64 = 100_000.0;
