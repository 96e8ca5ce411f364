//! The joint-space spline `q(s)` over the tool-tip chord length (docs/model.md §10, step 1).

use crate::kinematics::Joints;

/// A cubic spline of the five axis positions over the chord length `s`; its end curvatures come
/// from the data (second divided differences), not zero as in a natural spline.
#[derive(Clone, Debug)]
pub(super) struct JointSpline {
    s: Vec<f64>,
    q: Vec<Joints>,
    /// Second derivatives at the knots.
    m: Vec<Joints>,
}

impl JointSpline {
    pub(super) fn new(s: Vec<f64>, q: Vec<Joints>) -> Self {
        let n = s.len();
        let mut m = vec![[0.0; 5]; n];
        if n > 2 {
            // End curvatures from the second divided differences of the first and last three
            // knots; a natural spline's zero end curvature would inflate q''' near the ends.
            let second_difference = |i: usize| -> Joints {
                let (h0, h1) = (s[i + 1] - s[i], s[i + 2] - s[i + 1]);
                std::array::from_fn(|ax| {
                    2.0 * ((q[i + 2][ax] - q[i + 1][ax]) / h1 - (q[i + 1][ax] - q[i][ax]) / h0)
                        / (h0 + h1)
                })
            };
            m[0] = second_difference(0);
            m[n - 1] = second_difference(n - 3);
            // Thomas algorithm for the interior curvatures, all axes at once; the known end
            // curvatures move to the right-hand side.
            let mut c_prime = vec![0.0; n];
            let mut d_prime = vec![[0.0; 5]; n];
            for i in 1..n - 1 {
                let h0 = s[i] - s[i - 1];
                let h1 = s[i + 1] - s[i];
                let a = if i == 1 { 0.0 } else { h0 / 6.0 };
                let c = if i == n - 2 { 0.0 } else { h1 / 6.0 };
                let denom = (h0 + h1) / 3.0 - a * c_prime[i - 1];
                c_prime[i] = c / denom;
                for ax in 0..5 {
                    let mut rhs = (q[i + 1][ax] - q[i][ax]) / h1 - (q[i][ax] - q[i - 1][ax]) / h0;
                    if i == 1 {
                        rhs -= h0 / 6.0 * m[0][ax];
                    }
                    if i == n - 2 {
                        rhs -= h1 / 6.0 * m[n - 1][ax];
                    }
                    d_prime[i][ax] = (rhs - a * d_prime[i - 1][ax]) / denom;
                }
            }
            for i in (1..n - 1).rev() {
                for ax in 0..5 {
                    let next = if i == n - 2 { 0.0 } else { m[i + 1][ax] };
                    m[i][ax] = d_prime[i][ax] - c_prime[i] * next;
                }
            }
        }
        JointSpline { s, q, m }
    }

    /// The cubic spline through `q` at `s` with the second derivatives `m` at the knots (a
    /// natural spline has zero ones at its ends).
    pub(super) fn from_knots(s: Vec<f64>, q: Vec<Joints>, m: Vec<Joints>) -> Self {
        debug_assert!(s.len() >= 2 && q.len() == s.len() && m.len() == s.len());
        JointSpline { s, q, m }
    }

    pub(super) fn length(&self) -> f64 {
        *self.s.last().expect("spline has knots")
    }

    fn interval(&self, x: f64) -> usize {
        match self.s.binary_search_by(|v| v.total_cmp(&x)) {
            Ok(i) => i.min(self.s.len() - 2),
            Err(i) => i.clamp(1, self.s.len() - 1) - 1,
        }
    }

    /// Position and the first three derivatives with respect to `s` at `x`.
    #[allow(clippy::needless_range_loop)] // four outputs indexed by the same axis
    pub(super) fn eval(&self, x: f64) -> [Joints; 4] {
        let i = self.interval(x);
        let (x0, x1) = (self.s[i], self.s[i + 1]);
        let h = x1 - x0;
        let (a, b) = (x1 - x, x - x0);
        let mut out = [[0.0; 5]; 4];
        for ax in 0..5 {
            let (y0, y1) = (self.q[i][ax], self.q[i + 1][ax]);
            let (m0, m1) = (self.m[i][ax], self.m[i + 1][ax]);
            let c0 = y0 / h - m0 * h / 6.0;
            let c1 = y1 / h - m1 * h / 6.0;
            out[0][ax] = m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + c0 * a + c1 * b;
            out[1][ax] = -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1;
            out[2][ax] = (m0 * a + m1 * b) / h;
            out[3][ax] = (m1 - m0) / h;
        }
        out
    }
}
