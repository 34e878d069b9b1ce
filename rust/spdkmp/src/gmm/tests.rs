use super::*;
use crate::rng::SplitMix64;

fn two_blobs() -> DMatrix<f64> {
    let mut rng = SplitMix64::new(7);
    DMatrix::from_fn(200, 2, |i, _| {
        let c = if i < 100 { -3.0 } else { 3.0 };
        c + (rng.next_f64() - 0.5)
    })
}

#[test]
fn separates_two_blobs() {
    let fit = GmmParams::new(2)
        .init(GmmInit::KMeansPlusPlus)
        .seed(3)
        .fit(&two_blobs())
        .unwrap();
    let mut m: Vec<f64> = fit.model.means.iter().map(|m| m[0]).collect();
    m.sort_by(f64::total_cmp);
    assert!((m[0] + 3.0).abs() < 0.2 && (m[1] - 3.0).abs() < 0.2);
    assert!(fit.converged);
}

#[test]
fn same_seed_same_model() {
    let p = GmmParams::new(3).init(GmmInit::KMeansPlusPlus).seed(11);
    assert_eq!(
        p.fit(&two_blobs()).unwrap().model,
        p.fit(&two_blobs()).unwrap().model
    );
}

#[test]
fn errors() {
    let data = two_blobs();
    assert!(matches!(
        GmmParams::new(0).fit(&data),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        GmmParams::new(300).fit(&data),
        Err(Error::InvalidParameter { .. })
    ));
    let mut bad = data.clone();
    bad[(5, 1)] = f64::NAN;
    assert!(matches!(
        GmmParams::new(2).fit(&bad),
        Err(Error::NonFinite { .. })
    ));
    // All samples equal and no regularisation: the covariance collapses.
    let flat = DMatrix::from_element(10, 2, 1.0);
    assert!(matches!(
        GmmParams::new(1).reg_covar(0.0).fit(&flat),
        Err(Error::Convergence { .. })
    ));
}
