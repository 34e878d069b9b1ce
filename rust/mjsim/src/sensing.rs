//! What a closed-loop robot senses of the contact, read from an execution's recorded rows
//! without copying them: the filtered force sensor, the segment's peak, where the contact
//! began and the side load across the button's axis. The NumPy reference is
//! `kmpgym/sim/sensing.py`; the force filter reproduces NumPy's summation order (bitwise),
//! the side load agrees to rounding.

use crate::episode::Traces;

/// How the side load is judged: the force across `axis` (unit) while the travel is past
/// `press_threshold` (m), averaged over a centred window of `window` rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideLoadRule {
    pub axis: [f64; 3],
    pub press_threshold: f64,
    pub window: usize,
}

/// One reading after a segment (see [`read_contact`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactReading {
    /// Mean contact-force norm (N) over the segment's last `filter` rows (0 if it has none).
    pub force: f64,
    /// Mean contact-force vector (N, world) over the same rows.
    pub force_vector: [f64; 3],
    /// Largest contact-force norm of the segment (`None` if it has no rows).
    pub segment_peak: Option<f64>,
    /// The tcp position of the segment's first row whose force norm exceeds the contact
    /// threshold.
    pub first_contact: Option<[f64; 3]>,
    /// The side load of the whole execution so far, when a rule is given.
    pub side_load: Option<f64>,
}

/// NumPy's pairwise sum of a contiguous `f64` array (`np.add.reduce`): sequential below 8
/// values, eight interleaved partial sums up to 128, halves above.
pub fn numpy_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &x in a {
            res += x;
        }
        res
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - n % 8 {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            res += x;
        }
        res
    } else {
        let mut half = n / 2;
        half -= half % 8;
        numpy_sum(&a[..half]) + numpy_sum(&a[half..])
    }
}

/// `np.linalg.norm(v)` of a 3-vector as NumPy computes it along an axis.
fn norm3(v: &[f64; 3]) -> f64 {
    ((v[0] * v[0] + v[1] * v[1]) + v[2] * v[2]).sqrt()
}

/// The contact reading of the rows from `since` on (the last segment), with the force
/// filtered over its last `filter` rows and the contact counted from `threshold` N; with a
/// `side` rule, the side load of all rows.
pub fn read_contact(
    traces: &Traces,
    since: usize,
    filter: usize,
    threshold: f64,
    side: Option<&SideLoadRule>,
) -> ContactReading {
    let rows = &traces.contact_force[since.min(traces.contact_force.len())..];
    let norms: Vec<f64> = rows.iter().map(norm3).collect();
    let last = norms.len().saturating_sub(filter.max(1));
    let (force, force_vector) = if norms.is_empty() {
        (0.0, [0.0; 3])
    } else {
        let count = (norms.len() - last) as f64;
        let mut v = [0.0; 3];
        for row in &rows[last..] {
            for (vk, rk) in v.iter_mut().zip(row) {
                *vk += rk;
            }
        }
        (numpy_sum(&norms[last..]) / count, v.map(|x| x / count))
    };
    let segment_peak = norms.iter().copied().reduce(f64::max);
    let first_contact = norms
        .iter()
        .position(|&f| f > threshold)
        .map(|i| traces.p[since + i]);
    let side_load = side.map(|rule| side_load(&traces.contact_force, &traces.travel, rule));
    ContactReading {
        force,
        force_vector,
        segment_peak,
        first_contact,
        side_load,
    }
}

/// The largest norm (N) of the force across `rule.axis`, averaged over a centred window of
/// `rule.window` rows (`np.convolve(.., "same")`: missing rows count as 0), over the rows
/// whose travel is past the threshold; 0 when none is.
pub fn side_load(contact_force: &[[f64; 3]], travel: &[f64], rule: &SideLoadRule) -> f64 {
    let n = rule.axis;
    let lateral: Vec<[f64; 3]> = contact_force
        .iter()
        .map(|f| {
            let along = (f[0] * n[0] + f[1] * n[1]) + f[2] * n[2];
            [
                f[0] - along * n[0],
                f[1] - along * n[1],
                f[2] - along * n[2],
            ]
        })
        .collect();
    let w = rule.window.max(1);
    let weight = 1.0 / w as f64;
    let centre = (w - 1) / 2;
    let mut best: Option<f64> = None;
    for (i, &t) in travel.iter().enumerate().take(lateral.len()) {
        if t <= rule.press_threshold {
            continue;
        }
        // Output i of the "same" convolution: rows i + centre + 1 − w ..= i + centre.
        let hi = (i + centre).min(lateral.len() - 1);
        let lo = (i + centre + 1).saturating_sub(w);
        let mut s = [0.0; 3];
        for row in &lateral[lo..=hi] {
            for (sk, rk) in s.iter_mut().zip(row) {
                *sk += rk * weight;
            }
        }
        let load = norm3(&s);
        best = Some(best.map_or(load, |b: f64| b.max(load)));
    }
    best.unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_sum_matches_the_plain_sum_of_exact_values() {
        for n in [0usize, 1, 7, 8, 10, 17, 128, 129, 300] {
            let a: Vec<f64> = (0..n).map(|i| i as f64).collect();
            assert_eq!(numpy_sum(&a), (n * n.saturating_sub(1) / 2) as f64);
        }
    }

    #[test]
    fn a_reading_filters_the_last_rows_and_finds_the_first_contact() {
        let mut tr = Traces::default();
        for i in 0..30 {
            let f = if i < 20 { 0.0 } else { 2.0 };
            tr.contact_force.push([0.0, 0.0, f]);
            tr.p.push([i as f64, 0.0, 0.0]);
            tr.travel.push(0.0);
        }
        let r = read_contact(&tr, 5, 10, 1.0, None);
        assert_eq!(r.force, 2.0);
        assert_eq!(r.force_vector, [0.0, 0.0, 2.0]);
        assert_eq!(r.segment_peak, Some(2.0));
        assert_eq!(r.first_contact, Some([20.0, 0.0, 0.0]));
        let empty = read_contact(&tr, 30, 10, 1.0, None);
        assert_eq!((empty.force, empty.segment_peak), (0.0, None));
    }

    #[test]
    fn the_side_load_counts_only_the_force_across_the_axis_while_pressed() {
        let rule = SideLoadRule {
            axis: [0.0, 0.0, 1.0],
            press_threshold: 0.008,
            window: 3,
        };
        let f = vec![[3.0, 4.0, 10.0]; 5];
        assert_eq!(side_load(&f, &[0.0; 5], &rule), 0.0);
        let travel = [0.0, 0.0, 0.01, 0.0, 0.0];
        assert!((side_load(&f, &travel, &rule) - 5.0).abs() < 1e-12);
        // At the first row the window reaches one row past the start (counted as 0).
        let first = [0.01, 0.0, 0.0, 0.0, 0.0];
        assert!((side_load(&f, &first, &rule) - 5.0 * 2.0 / 3.0).abs() < 1e-12);
    }
}
