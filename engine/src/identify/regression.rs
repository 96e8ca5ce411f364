//! A start for the fit from the measured current alone: the mechanics of docs/model.md §3,
//! `kT·i = J·ω̇ + B·ω + Tc·tanh(ω/ωs) + T_load`, is linear in `J`, `B`, `Tc`, `T_load`, so a
//! linear least-squares fit on `ω`, `ω̇` from central differences of the measured position gives
//! them directly. It ignores the current loop's lag and the 6 ms differences, which is why it
//! only starts the output-error fit.

use super::{AxisRecord, Parameter};
use crate::axis::Axis;
use crate::profile::MachineProfile;
use nalgebra::{DMatrix, DVector};

/// The regression's values for the mechanics, the base profile's for anything else; `None`
/// without a current column.
pub fn initial_guess(
    base: &MachineProfile,
    axis: Axis,
    record: &AxisRecord,
    parameters: &[Parameter],
) -> Option<Vec<f64>> {
    let current = record.currents.as_ref()?;
    let p = &base.axes[axis];
    let c = p.motor_rad_per_unit();
    let ts = base.ipo_period_s;
    let omega_s = base.coulomb_smoothing_rad_s;
    let x = &record.positions;
    let rows = x.len() - 2;
    let mut a = DMatrix::zeros(rows, 4);
    let mut b = DVector::zeros(rows);
    for k in 1..x.len() - 1 {
        let omega = c * (x[k + 1] - x[k - 1]) / (2.0 * ts);
        let alpha = c * (x[k + 1] - 2.0 * x[k] + x[k - 1]) / (ts * ts);
        let row = k - 1;
        a[(row, 0)] = alpha;
        a[(row, 1)] = omega;
        a[(row, 2)] = (omega / omega_s).tanh();
        a[(row, 3)] = 1.0;
        b[row] = p.torque_constant_nm_per_a * current[k];
    }
    let theta = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let fitted = |q: Parameter| match q {
        Parameter::InertiaKgM2 => Some(theta[0]),
        Parameter::ViscousNmsPerRad => Some(theta[1]),
        Parameter::CoulombNm => Some(theta[2]),
        Parameter::LoadTorqueNm => Some(theta[3]),
        _ => None,
    };
    parameters
        .iter()
        .map(|&q| {
            let base_value = q.get(base, axis);
            let lower = q.lower_bound(base_value.abs().max(1e-9));
            match fitted(q) {
                Some(v) if !v.is_finite() => None,
                // The current sampled at the end of an IPO period carries the velocity loop's
                // ripple, which can turn the regression's inertia negative: no start there.
                Some(v) if v < lower && q == Parameter::InertiaKgM2 => Some(base_value),
                Some(v) => Some(v.max(lower)),
                None => Some(base_value),
            }
        })
        .collect()
}
