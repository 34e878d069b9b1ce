use nalgebra::DMatrix;
use spdkmp::{gmr, GmmParams};
fn main() {
    let mut s = 1u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let data = DMatrix::from_fn(1000, 4, |i, j| ((i % 4) as f64) * 3.0 + next() + j as f64);
    let m = GmmParams::new(4).fit(&data).unwrap().model;
    for nq in [1usize, 200, 2000] {
        let q = DMatrix::from_fn(nq, 1, |i, _| i as f64 / 20.0);
        let t = std::time::Instant::now();
        for _ in 0..1000 {
            let _ = gmr(&m, &q, &[0], &[1, 2, 3]).unwrap();
        }
        println!("{nq}: {:?} per gmr", t.elapsed() / 1000);
    }
}
