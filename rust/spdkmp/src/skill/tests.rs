//! Unit tests of the skills and their file format.

use nalgebra::{DMatrix, DVector};

use super::*;
use crate::spd;

fn rot(theta: f64) -> DMatrix<f64> {
    DMatrix::from_row_slice(2, 2, &[theta.cos(), -theta.sin(), theta.sin(), theta.cos()])
}

fn demos() -> (Vec<DMatrix<f64>>, Vec<Vec<DMatrix<f64>>>) {
    let t = 50;
    let mut rng = crate::rng::SplitMix64::new(1);
    let mut inputs = vec![];
    let mut spds = vec![];
    for _ in 0..4 {
        inputs.push(DMatrix::from_fn(t, 1, |i, _| i as f64 / (t - 1) as f64));
        spds.push(
            (0..t)
                .map(|i| {
                    let th = std::f64::consts::FRAC_PI_2 * i as f64 / (t - 1) as f64
                        + 0.05 * (rng.next_f64() - 0.5);
                    let r = rot(th);
                    &r * DMatrix::from_diagonal(&DVector::from_vec(vec![500.0, 100.0]))
                        * r.transpose()
                })
                .collect(),
        );
    }
    (inputs, spds)
}

#[test]
fn learns_and_round_trips_both_mappings() {
    let (inputs, spds) = demos();
    for mapping in [SpdMapping::Cholesky, SpdMapping::Riemannian] {
        let mut skill =
            SpdSkill::learn(SkillParams::new(4), mapping, &inputs, &spds, None).unwrap();
        let q = DMatrix::from_fn(11, 1, |i, _| i as f64 / 10.0);
        let target = DMatrix::from_row_slice(2, 2, &[300.0, 0.0, 0.0, 300.0]);
        skill
            .adapt(
                DMatrix::from_row_slice(1, 1, &[0.5]),
                std::slice::from_ref(&target),
                vec![DMatrix::identity(3, 3) * 1e-10],
            )
            .unwrap();
        let p = skill
            .predict(&DMatrix::from_row_slice(1, 1, &[0.5]))
            .unwrap();
        let d = spd::distance(&p[0], &target, spd::Metric::AffineInvariant).unwrap();
        assert!(d < 1e-3, "{mapping:?}: {d} {}", p[0]);
        let back = SpdSkill::from_json(&skill.to_json()).unwrap();
        let a = skill.predict(&q).unwrap();
        let b = back.predict(&q).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).norm() < 1e-8 * x.norm(), "{mapping:?} {x} {y}");
        }
    }
}

#[test]
fn rejects_bad_files() {
    assert!(matches!(SpdSkill::from_json("{"), Err(Error::Format(_))));
    assert!(matches!(
        SpdSkill::from_json(r#"{"format":"kmpgym-skill","version":99,"kind":"spd"}"#),
        Err(Error::Format(_))
    ));
}
