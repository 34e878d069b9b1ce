//! Unit tests of the SPD geometry and the eigen-solvers.

use super::*;
use nalgebra::SymmetricEigen;

#[test]
fn saturation_clips_eigenvalues_and_leaves_inside_matrices_alone() {
    let a = DMatrix::from_row_slice(3, 3, &[200.0, 0.0, 50.0, 0.0, 200.0, 0.0, 50.0, 0.0, 200.0]);
    assert_eq!(saturate_eigenvalues(&a, 10.0, 3000.0).unwrap(), None);
    let b = DMatrix::from_diagonal(&DVector::from_vec(vec![-1.0, 5000.0, 100.0]));
    let s = saturate_eigenvalues(&b, 10.0, 3000.0).unwrap().unwrap();
    let w = sym_eigenvalues(&s);
    assert!((w[0] - 10.0).abs() < 1e-9 && (w[2] - 3000.0).abs() < 1e-9);
    assert!(check_spd(&s, 0).is_ok());
    assert!(saturate_eigenvalues(&a, 0.0, 1.0).is_err());
    assert!(saturate_eigenvalues(&a, 2.0, 1.0).is_err());
}

#[test]
fn small_check_or_saturate_agrees_with_the_general_functions() {
    let cases = [
        [[200.0, 0.0, 50.0], [0.0, 200.0, 0.0], [50.0, 0.0, 200.0]],
        [
            [1.0, 0.999_999, 0.0],
            [0.999_999, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 4.0]],
        [[4000.0, 10.0, 0.0], [10.0, 5.0, 0.0], [0.0, 0.0, 300.0]],
    ];
    for x in cases {
        let d = from_small(&x);
        let checked = check_or_saturate_small(x, None, 7);
        assert_eq!(checked.is_ok(), check_spd(&d, 7).is_ok(), "{d}");
        let (y, sat) = check_or_saturate_small(x, Some((10.0, 3000.0)), 0).unwrap();
        match saturate_eigenvalues(&d, 10.0, 3000.0).unwrap() {
            None => assert!(!sat && y == x),
            Some(z) => assert!(sat && (from_small(&y) - z).amax() < 1e-9),
        }
    }
}

#[test]
fn bounded_exp_map_stays_within_its_eigenvalue_bounds() {
    let p = DMatrix::from_row_slice(3, 3, &[200.0, 0.0, 50.0, 0.0, 200.0, 0.0, 50.0, 0.0, 200.0]);
    let zero = DVector::zeros(6);
    assert!((bounded_exp_map(&p, &zero, 2.5, 2.0).unwrap() - &p).amax() < 1e-9);
    let big = DVector::from_element(6, 1e6);
    let k = bounded_exp_map(&p, &big, 2.5, 2.0).unwrap();
    let w = sym_eigenvalues(&k);
    assert!(w[0] >= 150.0 * (-2.0f64).exp() * (1.0 - 1e-9));
    assert!(w[2] <= 250.0 * 2.0f64.exp() * (1.0 + 1e-9));
    let nan = DVector::from_element(6, f64::NAN);
    assert!(matches!(
        bounded_exp_map(&p, &nan, 2.5, 2.0),
        Err(Error::NonFinite { .. })
    ));
    assert!(bounded_exp_map(&p, &zero, 0.0, 2.0).is_err());
}

fn rot2(theta: f64) -> DMatrix<f64> {
    DMatrix::from_row_slice(2, 2, &[theta.cos(), -theta.sin(), theta.sin(), theta.cos()])
}

#[test]
fn cholesky_vector_convention() {
    // X = AᵀA with A = [[2, 1], [0, 3]] → [a11, a12, a22] = [2, 1, 3].
    let a = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 3.0]);
    let x = a.transpose() * &a;
    let v = chol_vec(&x).unwrap();
    assert!((v - DVector::from_vec(vec![2.0, 1.0, 3.0])).norm() < 1e-12);
}

#[test]
fn mandel_convention() {
    let s = DMatrix::from_row_slice(3, 3, &[1.0, 4.0, 6.0, 4.0, 2.0, 5.0, 6.0, 5.0, 3.0]);
    let v = mandel(&s).unwrap();
    let r = std::f64::consts::SQRT_2;
    let want = [1.0, 2.0, 3.0, r * 4.0, r * 5.0, r * 6.0];
    for (a, b) in v.iter().zip(want) {
        assert!((a - b).abs() < 1e-12);
    }
    assert!((v.norm() - s.norm()).abs() < 1e-12);
    assert_eq!(unmandel(&v).unwrap(), s);
}

#[test]
fn jacobi_matches_nalgebra() {
    let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
    let mut ours = sym_eigenvalues(&a);
    let mut theirs: Vec<f64> = SymmetricEigen::new(a.clone())
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ours.sort_by(f64::total_cmp);
    theirs.sort_by(f64::total_cmp);
    for (x, y) in ours.iter().zip(&theirs) {
        assert!((x - y).abs() < 1e-12);
    }
}

#[test]
fn karcher_of_commuting_matrices_is_geometric_mean() {
    let r = rot2(0.3);
    let xs: Vec<DMatrix<f64>> = [1.0, 4.0, 16.0]
        .iter()
        .map(|&s| &r * DMatrix::from_diagonal(&DVector::from_vec(vec![s, 2.0 * s])) * r.transpose())
        .collect();
    let km = karcher_mean(&xs, 1e-12, 100).unwrap();
    let want = &r * DMatrix::from_diagonal(&DVector::from_vec(vec![4.0, 8.0])) * r.transpose();
    assert!((km.mean - want).norm() < 1e-9);
}

#[test]
fn rejects_bad_input() {
    let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
    assert!(matches!(
        check_spd(&asym, 3),
        Err(Error::NotSymmetric { index: 3, .. })
    ));
    let indef = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    match check_spd(&indef, 1) {
        Err(Error::NotSpd {
            index,
            min_eigenvalue,
        }) => {
            assert_eq!(index, 1);
            assert!((min_eigenvalue + 1.0).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
    let nan = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, f64::NAN, 1.0]);
    assert!(matches!(check_spd(&nan, 0), Err(Error::NonFinite { .. })));
    assert!(unmandel(&DVector::from_vec(vec![1.0, 2.0])).is_err());
}

#[test]
fn nearest_spd_clips() {
    let indef = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    let p = nearest_spd(&indef, 1e-3).unwrap();
    assert!(is_spd(&p));
    assert!((sym_eigenvalues(&p)[0] - 1e-3).abs() < 1e-12);
}
