//! Property tests of the core (proptest).

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use spdkmp::kmp::refit_all;
use spdkmp::spd::{self, Metric};
use spdkmp::{GmmInit, GmmParams, Kmp, KmpParams, RefPoints};

/// SPD matrices R diag(λ) Rᵀ with eigenvalues in [0.05, 20] from a random symmetric seed.
fn spd_matrix(m: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (
        prop::collection::vec(-1.0f64..1.0, m * m),
        prop::collection::vec(-3.0f64..3.0, m),
    )
        .prop_map(move |(g, logs)| {
            let g = DMatrix::from_vec(m, m, g);
            let q = g.qr().q();
            let d =
                DMatrix::from_diagonal(&DVector::from_iterator(m, logs.iter().map(|l| l.exp())));
            spd::symmetrize(&(&q * d * q.transpose()))
        })
}

fn sym_matrix(m: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(-2.0f64..2.0, m * m)
        .prop_map(move |v| spd::symmetrize(&DMatrix::from_vec(m, m, v)))
}

fn invertible(m: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(-1.0f64..1.0, m * m)
        .prop_map(move |v| DMatrix::from_vec(m, m, v) + DMatrix::identity(m, m) * 2.5)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn exp_of_log_is_identity((p, q) in (1usize..6).prop_flat_map(|m| (spd_matrix(m), spd_matrix(m)))) {
        let h = spd::log_map(&p, &q).unwrap();
        let back = spd::exp_map(&p, &h).unwrap();
        prop_assert!((&back - &q).norm() <= 1e-9 * q.norm());
    }

    #[test]
    fn log_of_exp_is_identity(p in spd_matrix(3), h in sym_matrix(3)) {
        // Keep P^{-1/2} H P^{-1/2} moderate so that expm stays well inside double range.
        let h = h * spd::sym_eigenvalues(&p)[0];
        let q = spd::exp_map(&p, &h).unwrap();
        prop_assert!(spd::is_spd(&q));
        let back = spd::log_map(&p, &q).unwrap();
        prop_assert!((&back - &h).norm() <= 1e-7 * (1.0 + h.norm()));
    }

    #[test]
    fn distances_are_symmetric(a in spd_matrix(3), b in spd_matrix(3)) {
        for metric in [Metric::LogEuclidean, Metric::AffineInvariant, Metric::Jbld, Metric::JbldSquared] {
            let ab = spd::distance(&a, &b, metric).unwrap();
            let ba = spd::distance(&b, &a, metric).unwrap();
            prop_assert!((ab - ba).abs() <= 1e-8 * (1.0 + ab));
            prop_assert!(ab >= 0.0);
            prop_assert!(spd::distance(&a, &a, metric).unwrap() <= 1e-6);
        }
    }

    #[test]
    fn affine_invariance(a in spd_matrix(3), b in spd_matrix(3), g in invertible(3)) {
        let ga = spd::symmetrize(&(&g * &a * g.transpose()));
        let gb = spd::symmetrize(&(&g * &b * g.transpose()));
        for metric in [Metric::AffineInvariant, Metric::Jbld] {
            let d = spd::distance(&a, &b, metric).unwrap();
            let dg = spd::distance(&ga, &gb, metric).unwrap();
            prop_assert!((d - dg).abs() <= 1e-6 * (1.0 + d), "{metric:?}: {d} vs {dg}");
        }
    }

    #[test]
    fn mandel_is_an_isometry(m in 1usize..6, v in prop::collection::vec(-5.0f64..5.0, 36)) {
        let s = spd::symmetrize(&DMatrix::from_fn(m, m, |i, j| v[i * 6 + j]));
        let x = spd::mandel(&s).unwrap();
        prop_assert!((x.norm() - s.norm()).abs() <= 1e-10 * (1.0 + s.norm()));
        prop_assert!((spd::unmandel(&x).unwrap() - &s).norm() <= 1e-12 * (1.0 + s.norm()));
    }

    #[test]
    fn cholesky_vector_round_trips(x in spd_matrix(4)) {
        let v = spd::chol_vec(&x).unwrap();
        prop_assert!((spd::chol_unvec(&v).unwrap() - &x).norm() <= 1e-10 * x.norm());
    }

    #[test]
    fn em_log_likelihood_never_decreases(seed in 0u64..1000, g in 1usize..5) {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = || { s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((s >> 11) as f64) / ((1u64 << 53) as f64) };
        let data = DMatrix::from_fn(120, 3, |i, j| ((i % 3) as f64) * 2.0 + next() + 0.3 * j as f64);
        let fit = GmmParams::new(g).init(GmmInit::KMeansPlusPlus).seed(seed).tol(0.0).max_iter(40).fit(&data).unwrap();
        for w in fit.log_likelihood.windows(2) {
            prop_assert!(w[1] >= w[0] - 1e-9 * w[0].abs().max(1.0), "{:?}", fit.log_likelihood);
        }
    }

    #[test]
    fn kmp_passes_through_tight_via_points_and_extension_equals_refit(
        via_t in prop::collection::vec(0.05f64..0.95, 1..4),
        via_y in prop::collection::vec(-3.0f64..3.0, 6),
        lambda in 0.1f64..10.0,
    ) {
        let t = 30;
        let reference = RefPoints {
            inputs: DMatrix::from_fn(t, 1, |i, _| i as f64 / (t - 1) as f64),
            means: DMatrix::from_fn(t, 2, |i, c| (i as f64 * 0.2 + c as f64).sin()),
            covariances: (0..t).map(|_| DMatrix::identity(2, 2) * 0.05).collect(),
        };
        let params = KmpParams::paper(10.0).lambda(lambda).lambda_c(2.0 * lambda);
        let mut kmp = Kmp::fit(params, reference).unwrap();
        // Via points closer than 0.05 to each other conflict; keep them apart.
        let mut ts: Vec<f64> = vec![];
        for &x in &via_t {
            if ts.iter().all(|&y: &f64| (x - y).abs() > 0.1) { ts.push(x); }
        }
        let k = ts.len();
        let points = RefPoints {
            inputs: DMatrix::from_fn(k, 1, |i, _| ts[i]),
            means: DMatrix::from_fn(k, 2, |i, c| via_y[2 * i + c]),
            covariances: (0..k).map(|_| DMatrix::identity(2, 2) * 1e-8).collect(),
        };
        kmp.add_points(points.clone()).unwrap();
        let at = kmp.predict_mean(&points.inputs).unwrap();
        prop_assert!((&at - &points.means).amax() < 1e-3, "{at} vs {}", points.means);
        let q = DMatrix::from_fn(25, 1, |i, _| i as f64 / 24.0);
        let refit = refit_all(params, &kmp).unwrap();
        let (a, ac) = kmp.predict(&q).unwrap();
        let (b, bc) = refit.predict(&q).unwrap();
        prop_assert!((&a - &b).norm() <= 1e-8 * b.norm());
        // Covariances cancel (k** - k* A⁻¹ k*ᵀ) near tight points: compare on the prior's scale.
        let scale = kmp.len() as f64 / params.lambda_c * kmp.sigma_f2();
        for (x, y) in ac.iter().zip(&bc) {
            prop_assert!((x - y).norm() <= 1e-8 * y.norm().max(scale));
        }
    }
}
