//! The KMP's unit tests: block extension against refits, the sparse product against the
//! substitution, parameters and errors.

use super::*;
use std::cell::Cell;

thread_local! {
    /// Makes `Factor::solve_cross` use the substitution (the reference) on this thread.
    pub(super) static FORCE_SUBSTITUTION: Cell<bool> = const { Cell::new(false) };
    /// How many extensions on this thread took the sparse product.
    pub(super) static SPARSE_PRODUCTS: Cell<usize> = const { Cell::new(0) };
    /// Makes `PriorSystem::solve_upper_in_place` use faer's dense solve on this thread.
    pub(super) static FORCE_DENSE_SOLVE: Cell<bool> = const { Cell::new(false) };
    /// Makes `Kmp::append_points` form every append without the append cache on this thread.
    pub(super) static APPEND_CACHE_OFF: Cell<bool> = const { Cell::new(false) };
}

/// A push-button-like prior: 200 points along a 3-D path (approach, then a dwell at the
/// button, as the demonstrated press), 6 outputs (a Cholesky vector), the environment's
/// kernel (5 mm) and output noise.
fn path_prior() -> (RefPoints, KmpParams) {
    let t = 200;
    let inputs = DMatrix::from_fn(t, 3, |i, c| {
        let s = (i as f64 / 120.0).min(1.0);
        [0.4 + 0.1 * s, 0.002 * (1.0 - s), 0.4 - 0.23 * s][c]
    });
    let means = DMatrix::from_fn(t, 6, |i, c| {
        let s = i as f64 / (t - 1) as f64;
        [
            20.0 + 5.0 * s,
            3.0,
            14.0 + 2.0 * s,
            0.5 * s,
            1.0,
            18.0 - 4.0 * s,
        ][c]
    });
    let covariances = (0..t).map(|_| DMatrix::identity(6, 6) * 30.0).collect();
    let params = KmpParams::new()
        .sigma_f2(KernelVariance::Fixed(100.0))
        .r(KernelScale::Fixed(20000.0));
    (
        RefPoints {
            inputs,
            means,
            covariances,
        },
        params,
    )
}

/// A closed loop's decision `d`: a pin at the current path point and a via-point ahead.
fn decision(prior: &RefPoints, d: usize) -> RefPoints {
    let (pin, ahead) = (10 + 15 * d, 22 + 15 * d);
    RefPoints {
        inputs: DMatrix::from_fn(2, 3, |r, c| prior.inputs[([pin, ahead][r], c)]),
        means: DMatrix::from_fn(2, 6, |r, c| {
            prior.means[([pin, ahead][r], c)] * (1.0 + 0.05 * (d as f64 + r as f64).sin())
        }),
        covariances: vec![
            DMatrix::identity(6, 6) * 1e-8,
            DMatrix::identity(6, 6) * 1e-6,
        ],
    }
}

/// Runs `f` on this thread with the substitution forced (or not) and returns its result
/// with the number of extensions that took the sparse product.
fn counting_sparse_products<T>(substitution: bool, f: impl FnOnce() -> T) -> (T, usize) {
    FORCE_SUBSTITUTION.with(|c| c.set(substitution));
    SPARSE_PRODUCTS.with(|c| c.set(0));
    let out = f();
    FORCE_SUBSTITUTION.with(|c| c.set(false));
    (out, SPARSE_PRODUCTS.with(|c| c.get()))
}

/// Inserts and clears `points` until the KMP has inserted a third of its prior's rows
/// (where [`Kmp::sparse_extension`] turns on), counting nothing.
fn warm_up(kmp: &mut Kmp, points: &RefPoints) {
    let rows = kmp.prior.len() * kmp.output_dim();
    while !kmp.sparse_extension() {
        kmp.add_points(points.clone()).unwrap();
        kmp.clear_points();
    }
    assert!(3 * kmp.extended_columns >= rows);
    SPARSE_PRODUCTS.with(|c| c.set(0));
}

/// Predictions after each of 11 decisions and of a pure 12th, with the error of each
/// against a dense refit of all points (an independent factorisation).
fn decisions_then_predictions() -> (Vec<DMatrix<f64>>, Vec<f64>) {
    let (prior, params) = path_prior();
    let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
    warm_up(&mut kmp, &decision(&prior, 0));
    let q = DMatrix::from_fn(50, 3, |i, c| prior.inputs[(4 * i, c)] + 1e-3);
    let (mut out, mut against_refit) = (vec![], vec![]);
    for d in 0..11 {
        kmp.add_points(decision(&prior, d)).unwrap();
        let m = kmp.predict_mean(&q).unwrap();
        let refit = refit_all(params, &kmp).unwrap().predict_mean(&q).unwrap();
        against_refit.push((&refit - &m).amax() / refit.amax());
        out.push(m);
    }
    out.push(kmp.predict_mean_with(&decision(&prior, 11), &q).unwrap());
    (out, against_refit)
}

#[test]
fn the_sparse_product_agrees_with_the_substitution() {
    let ((fast, fast_error), products) =
        counting_sparse_products(false, decisions_then_predictions);
    let ((reference, reference_error), none) =
        counting_sparse_products(true, decisions_then_predictions);
    assert_eq!(none, 0);
    assert!(
        products >= 7,
        "the sparse product was taken {products} of 12 times"
    );
    // While the inserted points are well apart (decisions 0–7), the two agree to
    // rounding; later pins and via-points sit on the demonstration's dwell, where both
    // differ from the dense refit by up to ~1e-7 (the conditioning), and the sparse
    // product must be no less accurate than the substitution there.
    for (d, (a, b)) in fast.iter().zip(&reference).enumerate().take(8) {
        let rel = (a - b).amax() / b.amax();
        assert!(rel <= 1e-12, "decision {d}: relative difference {rel:e}");
    }
    for (d, (f, r)) in fast_error.iter().zip(&reference_error).enumerate() {
        assert!(
            *f <= (10.0 * r).max(1e-13),
            "decision {d}: {f:e} from the refit, the substitution {r:e}"
        );
    }
}

#[test]
fn a_one_off_adaptation_does_not_form_the_inverse() {
    let (prior, params) = path_prior();
    let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
    SPARSE_PRODUCTS.with(|c| c.set(0));
    for d in 0..5 {
        kmp.add_points(decision(&prior, d)).unwrap();
    }
    assert_eq!(SPARSE_PRODUCTS.with(|c| c.get()), 0);
    assert!(kmp.mean_factor.prior.lower_inverse.get().is_none());
    let copy = kmp.clone();
    assert_eq!(
        copy.extended_columns, 60,
        "the history is copied with the KMP"
    );
}

#[test]
fn an_ill_conditioned_prior_falls_back_to_the_substitution() {
    // 400 noise-free points on [0, 1] with a wide kernel: L⁻¹ is far from exact.
    let mut reference = reference(400);
    for c in reference.covariances.iter_mut() {
        *c = DMatrix::identity(2, 2) * 1e-10;
    }
    let params = KmpParams::paper(20.0);
    let q = DMatrix::from_fn(21, 1, |i, _| i as f64 / 20.0);
    let run = |substitution: bool| {
        counting_sparse_products(substitution, || {
            let mut kmp = Kmp::fit(params, reference.clone()).unwrap();
            warm_up(&mut kmp, &via(0.3, [1.0, 0.0]));
            kmp.add_points(via(0.5, [2.0, -1.0])).unwrap();
            kmp.predict_mean(&q).unwrap()
        })
    };
    let ((fast, products), (exact, _)) = (run(false), run(true));
    assert_eq!(products, 0, "an inaccurate inverse was used");
    assert_eq!(fast, exact); // the same code path on one machine: bitwise
}

fn reference(t: usize) -> RefPoints {
    let inputs = DMatrix::from_fn(t, 1, |i, _| i as f64 / (t - 1) as f64);
    let means = DMatrix::from_fn(t, 2, |i, c| {
        let x = i as f64 / (t - 1) as f64;
        if c == 0 {
            (3.0 * x).sin()
        } else {
            x * x + 1.0
        }
    });
    let covariances = (0..t)
        .map(|_| DMatrix::from_row_slice(2, 2, &[0.1, 0.02, 0.02, 0.05]))
        .collect();
    RefPoints {
        inputs,
        means,
        covariances,
    }
}

fn via(x: f64, y: [f64; 2]) -> RefPoints {
    RefPoints {
        inputs: DMatrix::from_row_slice(1, 1, &[x]),
        means: DMatrix::from_row_slice(1, 2, &y),
        covariances: vec![DMatrix::identity(2, 2) * 1e-6],
    }
}

#[test]
fn a_cached_extension_gives_what_a_fresh_one_does() {
    // The same inputs with other means (the path bent to another button) reuse the
    // extension: bitwise what a KMP that never cached one computes. New inputs, another
    // covariance or inserted points change the key and form the extension anew.
    let fit = || Kmp::fit(KmpParams::paper(20.0), reference(60)).unwrap();
    let q = DMatrix::from_fn(97, 1, |i, _| i as f64 / 96.0);
    let mut kmp = fit();
    let first = kmp.predict_mean_with(&via(0.37, [2.0, -1.0]), &q).unwrap();
    let other_means = via(0.37, [1.0, 0.5]);
    let cached = kmp.predict_mean_with(&other_means, &q).unwrap();
    assert_eq!(cached, fit().predict_mean_with(&other_means, &q).unwrap());
    assert_ne!(cached, first);
    let mut wider = via(0.37, [1.0, 0.5]);
    wider.covariances[0] *= 10.0;
    let moved = via(0.41, [1.0, 0.5]);
    for points in [&wider, &moved, &other_means] {
        let got = kmp.predict_mean_with(points, &q).unwrap();
        assert_eq!(got, fit().predict_mean_with(points, &q).unwrap());
    }
    kmp.add_points(via(0.8, [0.0, 2.0])).unwrap();
    let mut fresh = fit();
    fresh.add_points(via(0.8, [0.0, 2.0])).unwrap();
    let after = kmp.predict_mean_with(&other_means, &q).unwrap();
    assert_eq!(after, fresh.predict_mean_with(&other_means, &q).unwrap());
    assert_ne!(after, cached, "the inserted point must enter the extension");
    let copy = kmp.clone();
    assert_eq!(copy.predict_mean_with(&other_means, &q).unwrap(), after);
}

#[test]
fn fast_exponential_is_within_two_ulp_of_libm() {
    let mut worst: f64 = 0.0;
    for i in 0..200_000 {
        let x = -300.0 * (i as f64 / 200_000.0).powi(2);
        let (a, b) = (exp_nonpositive(x), x.exp());
        worst = worst.max(((a - b) / b).abs());
    }
    assert!(worst <= 2.0 * f64::EPSILON, "relative error {worst:e}");
    assert_eq!(exp_nonpositive(0.0), 1.0);
    assert_eq!(exp_nonpositive(-300.5), 0.0);
    assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
}

#[test]
fn points_appended_decision_by_decision_equal_one_insertion_and_a_refit() {
    let params = KmpParams::paper(20.0).lambda_c(5.0);
    let base = Kmp::fit(params, reference(50)).unwrap();
    let q = DMatrix::from_fn(41, 1, |i, _| i as f64 / 40.0);
    let decisions: Vec<RefPoints> = (0..6)
        .map(|d| via(0.1 + 0.15 * d as f64, [d as f64 - 2.0, 0.5 * d as f64]))
        .collect();
    let mut incremental = base.clone();
    let mut all = RefPoints::empty(1, 2);
    for points in &decisions {
        incremental.add_points(points.clone()).unwrap();
        all.inputs = vstack(&all.inputs, &points.inputs);
        all.means = vstack(&all.means, &points.means);
        all.covariances.extend(points.covariances.iter().cloned());
    }
    let mut at_once = base.clone();
    at_once.add_points(all).unwrap();
    let refit = refit_all(params, &incremental).unwrap();
    let (m_inc, c_inc) = incremental.predict(&q).unwrap();
    let (m_one, _) = at_once.predict(&q).unwrap();
    let (m_ref, c_ref) = refit.predict(&q).unwrap();
    assert!((&m_inc - &m_one).amax() <= 1e-9 * m_one.amax());
    assert!((&m_inc - &m_ref).amax() <= 1e-7 * m_ref.amax());
    for (a, b) in c_inc.iter().zip(&c_ref) {
        assert!((a - b).amax() < 1e-8, "{a} vs {b}");
    }
    // The stored extension holds every point once, in insertion order.
    let (blocks, l22) = incremental.mean_factor.ext.as_ref().unwrap();
    let columns: usize = blocks.iter().map(|x| x.ncols()).sum();
    assert_eq!((blocks.len(), columns, l22.nrows()), (6, 12, 12));
}

#[test]
fn a_failed_append_leaves_the_kmp_as_it_was() {
    let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(30)).unwrap();
    kmp.add_points(via(0.5, [1.0, 1.0])).unwrap();
    let q = DMatrix::from_fn(9, 1, |i, _| i as f64 / 8.0);
    let before = kmp.predict_mean(&q).unwrap();
    let mut bad = via(0.5, [1.0, 1.0]);
    bad.covariances[0] = DMatrix::identity(2, 2) * -1.0;
    assert!(kmp.add_points(bad).is_err());
    assert_eq!(kmp.predict_mean(&q).unwrap(), before);
    assert_eq!(kmp.added.len(), 1);
}

#[test]
fn pure_adapted_prediction_equals_adapt_then_predict() {
    let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(60)).unwrap();
    let q = DMatrix::from_fn(97, 1, |i, _| i as f64 / 96.0);
    let before = kmp.predict_mean(&q).unwrap();
    let pure = kmp.predict_mean_with(&via(0.37, [2.0, -1.0]), &q).unwrap();
    assert_eq!(kmp.predict_mean(&q).unwrap(), before, "the KMP was changed");
    kmp.add_points(via(0.37, [2.0, -1.0])).unwrap();
    let stateful = kmp.predict_mean(&q).unwrap();
    assert!((pure - &stateful).amax() <= 1e-12 * stateful.amax());
    kmp.clear_points();
    assert_eq!(
        kmp.predict_mean(&q).unwrap(),
        before,
        "clearing restores the prior α"
    );
}

#[test]
fn covariance_factor_is_built_on_first_use_only() {
    let params = KmpParams::paper(20.0).lambda_c(5.0);
    let mut kmp = Kmp::fit(params, reference(40)).unwrap();
    let q = DMatrix::from_fn(5, 1, |i, _| i as f64 / 4.0);
    kmp.predict_mean(&q).unwrap();
    assert!(
        kmp.cov_factor.get().is_none(),
        "a mean-only user paid for the λc factor"
    );
    let (_, c1) = kmp.predict(&q).unwrap();
    assert!(kmp.cov_factor.get().is_some());
    kmp.add_points(via(0.5, [0.0, 1.0])).unwrap();
    assert!(
        kmp.cov_factor.get().is_none(),
        "inserting points invalidates it"
    );
    let (_, c2) = kmp.predict(&q).unwrap();
    // Against a refit from scratch with the points as reference points.
    let refit = refit_all(params, &kmp).unwrap();
    let (_, c3) = refit.predict(&q).unwrap();
    for (a, b) in c2.iter().zip(&c3) {
        assert!((a - b).amax() < 1e-8, "{a} vs {b}");
    }
    assert!(
        c1[2][(0, 0)] > c2[2][(0, 0)],
        "a tight via-point lowers the variance there"
    );
}

#[test]
fn passes_through_tight_via_point() {
    let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(50)).unwrap();
    kmp.add_points(via(0.37, [2.0, -1.0])).unwrap();
    let p = kmp
        .predict_mean(&DMatrix::from_row_slice(1, 1, &[0.37]))
        .unwrap();
    assert!(
        (p[(0, 0)] - 2.0).abs() < 1e-3 && (p[(0, 1)] + 1.0).abs() < 1e-3,
        "{p}"
    );
}

#[test]
fn extension_matches_refit_and_clear_restores_prior() {
    let params = KmpParams::paper(20.0).lambda_c(5.0);
    let mut kmp = Kmp::fit(params, reference(40)).unwrap();
    let q = DMatrix::from_fn(17, 1, |i, _| i as f64 / 16.0);
    let (prior_mean, prior_cov) = kmp.predict(&q).unwrap();
    kmp.add_points(via(0.2, [1.0, 0.0])).unwrap();
    kmp.add_points(via(0.8, [0.0, 3.0])).unwrap();
    let refit = refit_all(params, &kmp).unwrap();
    let (a, ac) = kmp.predict(&q).unwrap();
    let (b, bc) = refit.predict(&q).unwrap();
    assert!((&a - &b).norm() <= 1e-8 * b.norm());
    for (x, y) in ac.iter().zip(&bc) {
        assert!((x - y).norm() <= 1e-8 * y.norm().max(1e-12));
    }
    kmp.clear_points();
    let (c, cc) = kmp.predict(&q).unwrap();
    assert!((&c - &prior_mean).norm() < 1e-12);
    assert!((&cc[3] - &prior_cov[3]).norm() < 1e-12);
}

#[test]
fn rejects_bad_parameters() {
    assert!(matches!(
        Kmp::fit(KmpParams::paper(20.0).lambda(0.0), reference(5)),
        Err(Error::InvalidParameter { .. })
    ));
    let mut bad = reference(5);
    bad.means[(2, 1)] = f64::NAN;
    assert!(matches!(
        Kmp::fit(KmpParams::new(), bad),
        Err(Error::NonFinite { .. })
    ));
}

#[test]
fn the_banded_solve_agrees_with_the_dense_one() {
    let (prior, params) = path_prior();
    let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
    let system = &kmp.mean_factor.prior;
    let band = system
        .band
        .as_ref()
        .expect("a path prior with a 5 mm kernel is banded");
    let n = system.factor.nrows();
    let read = band.columns.stored();
    assert!(
        read < n * (n + 1) / 4,
        "the band reads {read} entries of {n} rows"
    );
    let q = DMatrix::from_fn(60, 3, |i, c| prior.inputs[(3 * i, c)] + 5e-4);
    let mut banded = vec![];
    let mut dense = vec![];
    for d in 0..6 {
        kmp.add_points(decision(&prior, d)).unwrap();
        banded.push((kmp.alpha.clone(), kmp.predict_mean(&q).unwrap()));
        FORCE_DENSE_SOLVE.with(|f| f.set(true));
        let mut copy = Kmp::fit(params, prior.clone()).unwrap();
        for e in 0..=d {
            copy.add_points(decision(&prior, e)).unwrap();
        }
        FORCE_DENSE_SOLVE.with(|f| f.set(false));
        dense.push((copy.alpha.clone(), copy.predict_mean(&q).unwrap()));
    }
    for (d, ((ab, mb), (ad, md))) in banded.iter().zip(&dense).enumerate() {
        let alpha = (ab - ad).amax() / ad.amax();
        let mean = (mb - md).amax() / md.amax();
        assert!(alpha <= 1e-12, "decision {d}: α differs by {alpha:e}");
        assert!(mean <= 1e-12, "decision {d}: the mean differs by {mean:e}");
    }
}

#[test]
fn a_prior_without_order_keeps_the_dense_solve() {
    // Inputs in no order along the rows: no band to exploit.
    let (mut prior, params) = path_prior();
    let t = prior.len();
    let shuffled: Vec<usize> = (0..t).map(|i| (i * 77) % t).collect();
    prior.inputs = DMatrix::from_fn(t, 3, |i, c| prior.inputs[(shuffled[i], c)]);
    let kmp = Kmp::fit(params, prior).unwrap();
    assert!(kmp.mean_factor.prior.band.is_none());
}

#[test]
fn predictions_leave_out_only_inputs_out_of_reach() {
    let (prior, params) = path_prior();
    let mut kmp = Kmp::fit(params, prior.clone()).unwrap();
    kmp.add_points(decision(&prior, 3)).unwrap();
    let inputs = vstack(&kmp.prior.inputs, &kmp.added.inputs);
    // Queries along a stretch of the path, off it by up to 2 cm, and one block far away.
    let near = DMatrix::from_fn(300, 3, |i, c| {
        prior.inputs[((i / 3) % prior.len(), c)]
            + 0.02 * ((i % 3) as f64 - 1.0) * [1.0, 0.5, 0.2][c]
    });
    let far = DMatrix::from_fn(10, 3, |i, c| [1.0, -1.0, 2.0][c] + 1e-3 * i as f64);
    for queries in [near, far] {
        let fast = kernel_times(kmp.sigma_f2, kmp.r, &queries, &inputs, &kmp.alpha);
        let kq = kernel_matrix(kmp.sigma_f2, kmp.r, &queries, &inputs);
        let dense = &kq * &kmp.alpha;
        let scale = kmp.alpha.amax() * kmp.sigma_f2;
        let diff = (&fast - &dense).amax();
        assert!(
            diff <= 1e-13 * scale,
            "differs by {diff:e} (scale {scale:e})"
        );
    }
}

/// Factors the append cache keeps.
fn kept_factors(kmp: &Kmp) -> usize {
    kmp.append_cache
        .lock()
        .iter()
        .filter(|c| c.factor.is_some())
        .count()
}

#[test]
fn replayed_appends_give_what_fresh_ones_do() {
    // Episodes that append at the same inputs with other means (a closed loop indexed by
    // time): from the third on the appends take the kept factors, bitwise what the same
    // history computes without the cache, also once the history has turned the sparse
    // product on; a copy shares them. Inputs that move every episode keep no factor.
    let q = DMatrix::from_fn(97, 1, |i, _| i as f64 / 96.0);
    let episode = |kmp: &mut Kmp, e: usize, shift: f64| -> Vec<DMatrix<f64>> {
        kmp.clear_points();
        (0..5)
            .map(|d| {
                let x = 0.1 + 0.15 * d as f64 + shift;
                let y = [(e + d) as f64 * 0.3 - 1.0, 0.5 + 0.1 * e as f64];
                kmp.add_points(via(x, y)).unwrap();
                kmp.predict_mean(&q).unwrap()
            })
            .collect()
    };
    let history = |shift: f64, cache: bool| -> (Vec<Vec<DMatrix<f64>>>, Kmp) {
        APPEND_CACHE_OFF.with(|c| c.set(!cache));
        let mut kmp = Kmp::fit(KmpParams::paper(20.0), reference(60)).unwrap();
        let mut out: Vec<_> = (0..6)
            .map(|e| episode(&mut kmp, e, shift * e as f64))
            .collect();
        let mut copy = kmp.clone();
        out.push(episode(&mut copy, 7, 0.0));
        APPEND_CACHE_OFF.with(|c| c.set(false));
        (out, kmp)
    };
    let (cached, kmp) = history(0.0, true);
    let (reference_runs, _) = history(0.0, false);
    assert!(
        kmp.sparse_extension(),
        "the history must reach the sparse product"
    );
    assert_eq!(cached, reference_runs);
    assert_eq!(kept_factors(&kmp), 10); // 5 non-sparse and 5 sparse appends
    let (moving, moving_kmp) = history(0.01, true);
    assert_eq!(moving[..6], history(0.01, false).0[..6]);
    assert_eq!(kept_factors(&moving_kmp), 0); // no key recurs (the copy is sparse by then)
                                              // Another covariance is another key: formed anew, as without the cache.
    let mut wider = via(0.25, [1.0, 1.0]);
    wider.covariances[0] *= 10.0;
    let mut a = kmp.clone();
    a.clear_points();
    a.add_points(wider.clone()).unwrap();
    APPEND_CACHE_OFF.with(|c| c.set(true));
    let mut b = kmp.clone();
    b.clear_points();
    b.add_points(wider).unwrap();
    APPEND_CACHE_OFF.with(|c| c.set(false));
    assert_eq!(a.predict_mean(&q).unwrap(), b.predict_mean(&q).unwrap());
}
