//! Rotary positions in degrees, as CNC programs write them, read and written so that radians
//! survive the round trip bit for bit.
//!
//! Degrees have a coarser binary resolution than radians in some ranges (57.3 times the value,
//! one binade up), so no `f64` of degrees maps to some radian values through `to_radians`. The
//! reader therefore converts the *decimal* it reads, `M · 10^e`, in double-double arithmetic
//! (≈ 106 bits), rounded once to the nearest radian; the writer prints the shortest degree value
//! that reads back exactly, or else a longer decimal that does.

/// `π/180` as a double-double.
const RAD_PER_DEG: (f64, f64) = (0.017453292519943295, 2.9486522708701687e-19);
/// `180/π` as a double-double.
const DEG_PER_RAD: (f64, f64) = (57.29577951308232, -1.9878495670576283e-15);

/// `a · b` exactly, as `(product, error)`.
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// `a + b` exactly, as `(sum, error)`.
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let v = s - a;
    (s, (a - (s - v)) + (b - v))
}

fn dd_mul(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let (p, e) = two_prod(a.0, b.0);
    let e = e + (a.0 * b.1 + a.1 * b.0);
    two_sum(p, e)
}

/// `10^k` for `|k| ≤ 22` as a double-double (exact for `k ≥ 0`).
fn pow10(k: i32) -> Option<(f64, f64)> {
    if k.abs() > 22 {
        return None;
    }
    let t = 10f64.powi(k.abs());
    if k >= 0 {
        return Some((t, 0.0));
    }
    // 1/t with its remainder: q1 + q2 = 1/t to ~2^-106.
    let q1 = 1.0 / t;
    let r = (-q1).mul_add(t, 1.0);
    Some((q1, r / t))
}

/// A decimal `[+-]digits[.digits]` as `(negative, mantissa, exponent)`, `None` for other forms
/// or more than 30 significant digits.
fn decimal(text: &str) -> Option<(bool, u128, i32)> {
    let t = text.trim();
    let (negative, body) = match t.as_bytes().first()? {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    let (int, frac) = body.split_once('.').unwrap_or((body, ""));
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let digits = int.bytes().chain(frac.bytes());
    let mut mantissa: u128 = 0;
    let mut significant = 0;
    for d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        if mantissa > 0 || d != b'0' {
            significant += 1;
        }
        if significant > 30 {
            return None;
        }
        mantissa = mantissa * 10 + u128::from(d - b'0');
    }
    Some((negative, mantissa, -(frac.len() as i32)))
}

/// The radians of a degree value written as `text`, rounded once; `None` if `text` is not a
/// plain decimal (the caller then falls back to `f64::to_radians`).
pub fn radians_of(text: &str) -> Option<f64> {
    let (negative, m, e) = decimal(text)?;
    let hi = m as f64;
    let lo = (m as i128 - hi as i128) as f64;
    let scaled = dd_mul(dd_mul((hi, lo), pow10(e)?), RAD_PER_DEG);
    let rad = scaled.0 + scaled.1;
    Some(if negative { -rad } else { rad })
}

/// A degree value for `rad` that [`radians_of`] reads back to exactly `rad`.
pub fn write(rad: f64) -> String {
    let shortest = format!("{}", rad.to_degrees());
    if radians_of(&shortest) == Some(rad) {
        return shortest;
    }
    // 18 decimals: steps of 1e-18°, far finer than an ulp of `rad`.
    const PLACES: i32 = 18;
    let (h, l) = dd_mul(dd_mul((rad, 0.0), DEG_PER_RAD), (1e18, 0.0));
    if h.abs() >= 1e37 {
        return shortest;
    }
    let n = h.round() as i128 + (l + (h - h.round())).round() as i128;
    for delta in [0, 1, -1, 2, -2, 3, -3] {
        let v = n + delta;
        let digits = format!("{:0>19}", v.unsigned_abs());
        let (int, frac) = digits.split_at(digits.len() - PLACES as usize);
        let frac = frac.trim_end_matches('0');
        let sign = if v < 0 { "-" } else { "" };
        let text = if frac.is_empty() {
            format!("{sign}{int}")
        } else {
            format!("{sign}{int}.{frac}")
        };
        if radians_of(&text) == Some(rad) {
            return text;
        }
    }
    shortest
}
