//! The file `oga-worker identify` writes and `oga-worker profile merge` reads: the parameters
//! fitted to a recorded trace, per axis, with their intervals and the fit's residuals.

use oga_engine::axis::Axis;
use oga_engine::error::FieldError;
use oga_engine::identify::{AxisFit, Estimate, Parameter, Residuals};
use oga_engine::profile::MachineProfile;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Parameters fitted to one trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identification {
    /// Name of the profile the fit started from (its other fields are not part of this file).
    pub base: String,
    /// The trace the parameters were fitted to.
    pub trace: String,
    /// Per axis name (`y`, `z`, …).
    pub axes: BTreeMap<String, AxisIdentification>,
}

/// The fit of one axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisIdentification {
    /// One per fitted parameter.
    pub estimates: Vec<Estimate>,
    /// Residuals of the fitted profile replaying the trace.
    pub residuals: Residuals,
    /// IPO samples fitted.
    pub samples: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// `base profile` or `current regression`.
    pub start: String,
    /// Parameters the trace does not determine, and similar.
    pub warnings: Vec<String>,
}

impl AxisIdentification {
    pub fn of(fit: &AxisFit, samples: usize) -> Self {
        AxisIdentification {
            estimates: fit.estimates.clone(),
            residuals: fit.residuals,
            samples,
            iterations: fit.iterations,
            start: fit.start.to_string(),
            warnings: fit.warnings.clone(),
        }
    }
}

impl Identification {
    /// Parses a file, naming the offending field of a malformed one.
    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            FieldError::new(
                if path == "." {
                    "identification".into()
                } else {
                    path
                },
                e.inner().to_string(),
            )
        })
    }

    /// Every fitted axis parameter of this file, as `(axis, estimate)`; the machine-wide Coulomb
    /// smoothing is left to [`merge`].
    fn axis_estimates(&self) -> Result<Vec<(Axis, Estimate)>, FieldError> {
        let mut out = Vec::new();
        for (name, fit) in &self.axes {
            let axis = Axis::parse(name).ok_or_else(|| {
                FieldError::new(format!("axes.{name}"), "unknown axis; use x, y, z, a or c")
            })?;
            out.extend(fit.estimates.iter().map(|e| (axis, *e)));
        }
        Ok(out)
    }
}

/// `base` with the fitted parameters of `fits` set, later files overriding earlier ones. The
/// Coulomb smoothing, one value for the whole machine, becomes the inverse-variance mean of every
/// fitted one (the plain mean where one has no interval). A fitted inertia or velocity loop
/// moves the stability bound of KP (docs/model.md §4): a KP range that now reaches beyond it is
/// narrowed to end just inside (two decimals), as the built-in ranges do, and said so in the
/// returned notes; a range whose lower end is already unstable is refused. The result is
/// validated.
pub fn merge(
    base: &MachineProfile,
    fits: &[Identification],
) -> Result<(MachineProfile, Vec<String>), FieldError> {
    let mut profile = base.clone();
    let mut smoothing = Vec::new();
    for (i, fit) in fits.iter().enumerate() {
        for (axis, e) in fit
            .axis_estimates()
            .map_err(|e| e.within(&format!("file {}", i + 1)))?
        {
            if e.parameter == Parameter::CoulombSmoothingRadS {
                smoothing.push(e);
            } else {
                e.parameter.set(&mut profile, axis, e.value);
            }
        }
    }
    if !smoothing.is_empty() {
        let weighted = smoothing
            .iter()
            .all(|e| e.std_error.is_some_and(|s| s > 0.0));
        let weight = |e: &Estimate| match e.std_error {
            Some(s) if weighted => 1.0 / (s * s),
            _ => 1.0,
        };
        let total: f64 = smoothing.iter().map(weight).sum();
        profile.coulomb_smoothing_rad_s =
            smoothing.iter().map(|e| weight(e) * e.value).sum::<f64>() / total;
    }
    profile.validate()?;
    let mut notes = Vec::new();
    for axis in Axis::ALL {
        let bound = oga_engine::stability::PositionLoop::new(&profile, axis).max_admissible_kp();
        let p = &mut profile.axes[axis];
        if p.kp_range[1] <= bound {
            continue;
        }
        let top = (bound * 100.0).floor() / 100.0;
        if top < p.kp_range[0] {
            return Err(FieldError::new(
                format!("axes.{}.kp_range", axis.name()),
                format!(
                    "axis {axis}: the fitted drive is stable only up to KP {bound:.3}, below the                      range's lower end {}",
                    p.kp_range[0]
                ),
            ));
        }
        notes.push(format!(
            "axis {axis}: KP range [{}, {}] narrowed to [{}, {top}]: the fitted drive is              stable-admissible up to KP {bound:.3}",
            p.kp_range[0], p.kp_range[1], p.kp_range[0]
        ));
        p.kp_range[1] = top;
        if p.default_gains.kp > top {
            notes.push(format!(
                "axis {axis}: default KP {} lowered to {top}",
                p.default_gains.kp
            ));
            p.default_gains.kp = top;
        }
    }
    oga_engine::stability::check_ranges(&profile, &Axis::ALL)?;
    profile.validate()?;
    Ok((profile, notes))
}
